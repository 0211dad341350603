"""The batched simulation core in the MuJoCo Playground shape.

``ChopsticksEnv(config)`` holds static structure only (model, indices resolved by name once,
backend); ``reset(key)`` and ``step(state, action)`` are pure, jittable and vmappable for every
backend. Control runs at ``1 / ctrl_dt`` = 100 Hz with ``n_substeps`` physics steps each.

Action: a ∈ [-1, 1]^nu, PD targets q̂ = q_key + action_scale · a, clipped to the joint ranges
(q_key: the keyframe's targets). Observation ``state`` (see ``observation_layout``): hand+arm
joint angles and velocities, both sticks' position, quaternion, linear and angular velocity in
the palm frame (framepos/framequat/framelinvel/frameangvel sensors), fingertip touch forces.

Safety: after every control step the physics state is checked; a non-finite value or a joint
speed above ``max_qvel`` marks the env ``done`` and the previous (finite) state is kept, so one
diverged environment never poisons — or stalls — a vmapped batch.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from mjx_chop.errors import ConfigError
from mjx_chop.scene import SceneConfig, build
from mjx_chop.scene.builder import STICK_NAMES
from mjx_chop.rotations import quat_x_axis
from mjx_chop.sim.backends import Backend, Physics, default_impl, make_backend
from mjx_chop.sim.params import PhysicsParams


@struct.dataclass
class State:
    """Env state: physics, observation dict, reward, done flag, logged metrics, info."""

    physics: Physics
    obs: dict[str, jax.Array]
    reward: jax.Array
    done: jax.Array
    metrics: dict[str, jax.Array]
    info: dict[str, jax.Array]


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Env settings on top of the scene. ``impl`` None → ``default_impl()``."""

    scene: SceneConfig = SceneConfig()
    impl: str | None = None
    nthread: int | None = None  # native backend threads (default: all cores)
    action_scale: float = 0.3  # rad of PD-target offset per unit action
    reset_noise: float = 0.0  # rad, uniform noise on hand joint angles at reset
    max_qvel: float = 200.0  # rad/s or m/s: above this the env is marked done
    drop_distance: float = 0.05  # m: a stick centre this far from its keyframe pose in the palm → done
    hold_reward_scale: float = 40.0  # reward = exp(-scale · Σ stick-tip displacement in the palm frame)


def _ids(m: mujoco.MjModel, objtype: mujoco.mjtObj, names: tuple[str, ...]) -> np.ndarray:
    out = []
    for n in names:
        i = mujoco.mj_name2id(m, objtype, n)
        if i < 0:
            raise ConfigError(f"the model has no {objtype.name[6:].lower()} named {n!r}")
        out.append(i)
    return np.asarray(out, dtype=np.int32)


class ChopsticksEnv:
    """Hand + arm + two free sticks (+ objects), one ``impl`` switch for the physics."""

    def __init__(self, config: EnvConfig = EnvConfig()):
        config.scene.validate()
        self.config = config
        self.mj_model, self.scene_info = build(config.scene)
        self.impl = config.impl or default_impl()
        self.backend: Backend = make_backend(self.mj_model, config.scene.n_substeps, self.impl, config.nthread)
        m = self.mj_model
        key = m.key("grip")
        self._key_qpos = jnp.asarray(key.qpos, jnp.float32)
        self._key_ctrl = jnp.asarray(key.ctrl, jnp.float32)
        joints = self.scene_info.arm_joints + self.scene_info.hand_joints
        jids = _ids(m, mujoco.mjtObj.mjOBJ_JOINT, joints)
        self.joint_qadr = jnp.asarray(m.jnt_qposadr[jids])
        self.joint_dofadr = jnp.asarray(m.jnt_dofadr[jids])
        self.hand_qadr = jnp.asarray(m.jnt_qposadr[_ids(m, mujoco.mjtObj.mjOBJ_JOINT, self.scene_info.hand_joints)])
        self.ctrl_lo = jnp.asarray(m.actuator_ctrlrange[:, 0], jnp.float32)
        self.ctrl_hi = jnp.asarray(m.actuator_ctrlrange[:, 1], jnp.float32)
        self._sensor = {}
        for i in range(m.nsensor):
            adr, dim = int(m.sensor_adr[i]), int(m.sensor_dim[i])
            self._sensor[m.sensor(i).name] = (adr, dim)
        self._stick_sensors = [f"{s}_{k}" for s in STICK_NAMES for k in ("pos", "quat", "linvel", "angvel")]
        self._touch_sensors = [f"{f}_touch" for f in self.scene_info.hand.finger_names]
        self.tip_site_ids = _ids(m, mujoco.mjtObj.mjOBJ_SITE, tuple(f"{s}_tip" for s in STICK_NAMES))
        # Keyframe stick poses in the palm frame: the reference of "held".
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, key.id)
        mujoco.mj_forward(m, d)
        self._key_stick_pos = jnp.asarray(
            np.concatenate([d.sensordata[slice(*self._span(f"{s}_pos"))] for s in STICK_NAMES]).reshape(2, 3),
            jnp.float32,
        )
        self._key_stick_quat = jnp.asarray(
            np.concatenate([d.sensordata[slice(*self._span(f"{s}_quat"))] for s in STICK_NAMES]).reshape(2, 4),
            jnp.float32,
        )
        self._half = float(config.scene.stick_half_length)

    # ----------------------------------------------------------------- structure
    def _span(self, name: str) -> tuple[int, int]:
        adr, dim = self._sensor[name]
        return adr, adr + dim

    def sensor(self, physics: Physics, name: str) -> jax.Array:
        """Read a named sensor from ``physics.sensordata`` (any leading batch shape)."""
        a, b = self._span(name)
        return physics.sensordata[..., a:b]

    @property
    def action_size(self) -> int:
        return self.mj_model.nu

    @property
    def dt(self) -> float:
        return self.config.scene.ctrl_dt

    def observation_layout(self) -> dict[str, int]:
        """Name → width of each block of ``obs["state"]``, in order."""
        layout = {"joint_pos": len(self.joint_qadr), "joint_vel": len(self.joint_dofadr)}
        for n in self._stick_sensors:
            layout[n] = self._sensor[n][1]
        for n in self._touch_sensors:
            layout[n] = 1
        return layout

    @property
    def observation_size(self) -> int:
        obs = jax.eval_shape(self.reset, jax.random.key(0)).obs["state"]
        return int(obs.shape[-1])

    # ----------------------------------------------------------------- pure functions
    def _observe(self, p: Physics) -> dict[str, jax.Array]:
        parts = [p.qpos[..., self.joint_qadr], p.qvel[..., self.joint_dofadr]]
        parts += [self.sensor(p, n) for n in self._stick_sensors]
        parts += [self.sensor(p, n) for n in self._touch_sensors]
        return {"state": jnp.concatenate(parts, axis=-1).astype(jnp.float32)}

    def stick_tips_in_palm(self, p: Physics) -> jax.Array:
        """(2, 3) stick tip positions in the palm frame (m)."""
        pos = jnp.stack([self.sensor(p, f"{s}_pos") for s in STICK_NAMES], axis=-2)
        quat = jnp.stack([self.sensor(p, f"{s}_quat") for s in STICK_NAMES], axis=-2)
        return pos + self._half * quat_x_axis(quat)

    def _key_tips(self) -> jax.Array:
        return self._key_stick_pos + self._half * quat_x_axis(self._key_stick_quat)

    def _reward_done(self, p: Physics) -> tuple[jax.Array, jax.Array, dict[str, jax.Array]]:
        tip_err = jnp.linalg.norm(self.stick_tips_in_palm(p) - self._key_tips(), axis=-1)
        centre = jnp.stack([self.sensor(p, f"{s}_pos") for s in STICK_NAMES], axis=-2)
        centre_err = jnp.linalg.norm(centre - self._key_stick_pos, axis=-1)
        dropped = jnp.any(centre_err > self.config.drop_distance, axis=-1)
        reward = jnp.exp(-self.config.hold_reward_scale * jnp.sum(tip_err, axis=-1))
        metrics = {"tip_error": jnp.sum(tip_err, axis=-1), "dropped": dropped.astype(jnp.float32)}
        return reward, dropped, metrics

    def reset(self, key: jax.Array, params: PhysicsParams | None = None) -> State:
        """Keyframe ``grip`` state (+ ``reset_noise`` on the hand joints). Pure; vmap over keys."""
        qpos = self._key_qpos
        if self.config.reset_noise > 0:
            noise = jax.random.uniform(key, (len(self.hand_qadr),), minval=-1.0, maxval=1.0)
            qpos = qpos.at[self.hand_qadr].add(self.config.reset_noise * noise)
        qvel = jnp.zeros(self.mj_model.nv, jnp.float32)
        physics = self.backend.init(qpos, qvel, self._key_ctrl, params)
        reward, done, metrics = self._reward_done(physics)
        metrics = {**metrics, "unstable": jnp.zeros(())}
        return State(
            physics=physics,
            obs=self._observe(physics),
            reward=reward,
            done=jnp.zeros(()),
            metrics=metrics,
            info={"step": jnp.zeros((), jnp.int32), "rng": key},
        )

    def ctrl_from_action(self, action: jax.Array) -> jax.Array:
        """PD targets (rad) for a normalized action in [-1, 1]^nu."""
        a = jnp.clip(action, -1.0, 1.0)
        return jnp.clip(self._key_ctrl + self.config.action_scale * a, self.ctrl_lo, self.ctrl_hi)

    def guarded_step(self, physics: Physics, ctrl: jax.Array, params: PhysicsParams | None = None,
                     ) -> tuple[Physics, jax.Array]:
        """One control step of the backend with the divergence guard every task uses: returns
        (physics, ok). Where the new state is non-finite or a speed exceeds ``max_qvel``, ``ok``
        is False and the previous state is kept."""
        new = self.backend.step(physics, ctrl, params)
        ok = is_stable(new, self.config.max_qvel)
        return jax.tree.map(lambda a, b: jnp.where(_bcast(ok, a), a, b), new, physics), ok

    def step(self, state: State, action: jax.Array, params: PhysicsParams | None = None) -> State:
        """One control step. ``params``: optional per-env ``PhysicsParams`` (every backend)."""
        physics, ok = self.guarded_step(state.physics, self.ctrl_from_action(action), params)
        reward, dropped, metrics = self._reward_done(physics)
        done = jnp.logical_or(jnp.logical_not(ok), dropped)
        metrics = {**metrics, "unstable": jnp.logical_not(ok).astype(jnp.float32)}
        reward = jnp.where(ok, reward, 0.0)
        return state.replace(
            physics=physics,
            obs=self._observe(physics),
            reward=reward,
            done=done.astype(jnp.float32),
            metrics=metrics,
            info={**state.info, "step": state.info["step"] + 1},
        )


def is_stable(p: Physics, max_qvel: float) -> jax.Array:
    """True where the state is finite and every speed is below ``max_qvel`` (rad/s or m/s)."""
    return _finite(p) & (jnp.max(jnp.abs(p.qvel), axis=-1) < max_qvel)


def _finite(p: Physics) -> jax.Array:
    return jnp.all(jnp.isfinite(p.qpos), axis=-1) & jnp.all(jnp.isfinite(p.qvel), axis=-1)


def _bcast(ok: jax.Array, leaf: jax.Array) -> jax.Array:
    return jnp.reshape(ok, ok.shape + (1,) * (jnp.ndim(leaf) - jnp.ndim(ok)))
