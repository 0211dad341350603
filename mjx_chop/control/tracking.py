"""The tracking task of the grip evaluation: follow an open-close maneuver with a candidate grip.

Paper §4 and Appendix A (SPEC §5), without the object terms. ``TrackingEnv`` holds static
structure; ``reset(key, grip)`` and ``step(state, action, grip)`` are pure and take the
candidate grip as data (a ``Grip`` pytree), so one compiled program trains any grip and vmaps
over a batch of them.

* Action a (n_hand,), clipped to ±``action_limit``: δq (rad, × ``action_scale``) added to the hand's PD targets q*
  (the IK pose plus the fingertip press), clipped to the joint ranges. The arm's servos hold the
  maneuver's static pose (paper §5.1: the arm is static in this stage).
* Reward r = exp(Σ_k reward/k), reward/k = −scale_k · error_k (``TrackingConfig.reward_scales``):
  hand ‖q_hand − q̃_hand‖, chop_pos Σ_i ‖p_i − p̃_i‖, chop_rot Σ_i Θ(o_i, õ_i), contact Σ_i d_i
  (Θ here: the angle between stick axes, see ``axis_angle``)
  (d_i: distance of touching fingertip i to its desired contact point on its stick).
* Done when the grip is lost (a stick centre ``lost_grip_distance`` from its reference or a
  stick axis ``lost_grip_angle`` off), the physics is unstable, or at the episode's end
  (``info["truncation"]`` = 1 then, for bootstrapping).
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env as BraxEnv, State

from mjx_chop.rotations import quat_conj, quat_rotate, quat_x_axis
from mjx_chop.grip.maneuvers import DEFAULT_MANEUVERS, Maneuver
from mjx_chop.errors import ConfigError
from mjx_chop.grip.geometry import HandKinematics, closest_on_segment
from mjx_chop.scene import SceneConfig, build_spec_with_key
from mjx_chop.scene.builder import STICK_NAMES
from mjx_chop.scene.layout import default_stick_layout
from mjx_chop.sim.env import ChopsticksEnv, EnvConfig
from mjx_chop.sim.params import PhysicsParams


def axis_angle(quat: jax.Array, ref_quat: jax.Array) -> jax.Array:
    """Angle (rad) between the stick axes of two orientations (..., 4). A capsule is symmetric
    about its axis, so its roll is not tracked: measured with the full quaternion angle Θ, the
    free roll alone exceeded the lost-grip angle within a few steps under 0.005 rad of action
    noise while the stick stayed in the hand."""
    dot = jnp.sum(quat_x_axis(quat) * quat_x_axis(ref_quat), axis=-1)
    return jnp.arccos(jnp.clip(dot, -1.0, 1.0))


def maneuver_scene(noslip_iterations: int = 10) -> SceneConfig:
    """Arm + hand + sticks, no table and no objects (the grip evaluation has none).

    Grip robustness (``make bench-robustness``, experiments/results/grip_robustness.json): with
    noslip 10, hand kv 0.5 N·m·s/rad (5× the scene default) and the env's action filter
    α 0.1, every held grip kept both sticks for 1 s under 0.01 rad of PD-target noise per
    10 ms; without noslip none did at 0.005 rad. MJX-JAX has no noslip: for impl 'jax' pass
    ``maneuver_scene(0)`` (the env refuses noslip there rather than dropping it)."""
    return SceneConfig(table=False, objects=(), contact_set="tips", noslip_iterations=noslip_iterations, hand_kv=0.5)


# m: the presses the grip task settles every candidate grip at, keeping the one that holds it
# closest to the layout (``TrackingConfig.press_candidates``, ``choose_press``). No single press
# holds every style and hand: at the default x the standard style's sticks settle 14/5 mm from the
# layout at 12 mm and 3/2 mm at 3 mm; the forsaken-pinky's lower stick and the tri-finger's upper
# one leave the hand at 12 mm (notes of issue 13).
GRIP_PRESSES = (0.0, 0.003, 0.006, 0.012)


# error → scale: hand ‖q_hand − q̃_hand‖ (rad), chop_pos Σ_i ‖p_i − p̃_i‖ (m), chop_rot Σ_i Θ_i (rad),
# contact Σ_i d_i (m). SPEC §5: 10, 40, 10, 10.
REWARD_SCALES = {"hand": 10.0, "chop_pos": 40.0, "chop_rot": 10.0, "contact": 10.0}


@dataclasses.dataclass(frozen=True)
class TrackingConfig:
    """Everything that changes the tracking task. Weights and thresholds from SPEC §5."""

    scene: SceneConfig = dataclasses.field(default_factory=maneuver_scene)
    impl: str | None = None  # None → default_impl(): native on CPU, MJX on GPU
    nthread: int | None = None
    maneuvers: tuple[Maneuver, ...] = DEFAULT_MANEUVERS
    episode_steps: int = 100  # control steps (1 s at 100 Hz)
    lookahead_frames: int = 6  # planned frames in the observation
    lookahead_stride: int = 5  # control steps between them (0.05 s)
    action_scale: float = 0.05  # rad of δq per unit action: σ 0.1 ↔ 0.005 rad of exploration. The
    # grips creep out under target noise (measured, zero-mean Gaussian actions for 1 s: 0.02 rad →
    # most envs lose the grip; 0.005 rad → 64 %; none with zero actions)
    action_limit: float = 7.0  # |a| clip: δq up to ±0.35 rad (the physical opening's search found
    # directions at the old ±0.2 bound)
    action_filter: float = 0.1  # α of the first-order low-pass on δq: δ_t = δ_{t-1} + α (a_t·scale − δ_{t-1}); 1 = off
    # Reward r = exp(−Σ_k scale_k · error_k) (paper weights); each term is logged as reward/<k>.
    reward_scales: dict[str, float] = dataclasses.field(default_factory=lambda: dict(REWARD_SCALES))
    lost_grip_distance: float = 0.04  # m, stick centre from its reference
    lost_grip_angle: float = 0.5  # rad, stick orientation from its reference
    max_qvel: float = 200.0
    touch_scale: float = 0.1  # observation scale of touch forces (1/N)
    press: float = 0.012  # m the PD targets push each fingertip into its stick (the default of the
    # tracking-learns, sweep and grip-robustness runs; the grip BO chooses per grip, below)
    press_candidates: tuple[float, ...] = ()  # m; non-empty: each grip settles at each of these
    # presses and keeps the one whose worst stick-centre offset from the layout (over the
    # maneuvers) is smallest, instead of ``press`` (``choose_press``)
    settle_grip: bool = True  # True: start from the grip settled passively (weld + soft release)
    # in native MuJoCo; False: start from the IK pose itself, the policy has to establish the grip

    def validate(self) -> None:
        self.scene.validate()
        if self.episode_steps < 1:
            raise ConfigError(f"episode_steps={self.episode_steps} must be ≥ 1")
        if not self.maneuvers:
            raise ConfigError("maneuvers is empty; give at least one Maneuver")
        for name in ("lookahead_frames", "lookahead_stride"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}={getattr(self, name)} must be ≥ 1")
        if not 0.0 < self.action_filter <= 1.0:
            raise ConfigError(f"action_filter={self.action_filter!r} is out of range; allowed: (0, 1] (1 = no filter)")
        if set(self.reward_scales) != set(REWARD_SCALES):
            raise ConfigError(f"reward_scales has terms {sorted(self.reward_scales)}; allowed: exactly "
                              f"{sorted(REWARD_SCALES)}")
        for k, v in self.reward_scales.items():
            if not v >= 0:
                raise ConfigError(f"reward_scales[{k!r}]={v!r} must be ≥ 0")
        if not self.press >= 0 or not all(p >= 0 for p in self.press_candidates):
            raise ConfigError(f"press={self.press!r}, press_candidates={self.press_candidates!r}: presses are "
                              "m into the stick and must be ≥ 0")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["scene"] = self.scene.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TrackingConfig":
        """The config ``to_dict`` wrote (JSON lists back to tuples)."""
        d = dict(d)
        scene = SceneConfig.from_dict(d.pop("scene"))
        maneuvers = tuple(Maneuver(**{**m, "arm_offset": tuple(m["arm_offset"])}) for m in d.pop("maneuvers"))
        d["press_candidates"] = tuple(d.get("press_candidates", ()))
        return cls(scene=scene, maneuvers=maneuvers, **d)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Grip:
    """A candidate grip as data. M maneuvers, F fingers.

    ``init_qpos`` (M, nq): settled start state of each maneuver; ``ctrl_base`` (M, nu): PD
    targets q* (rad); ``q_hand_ref`` (M, T+pad, n_hand): q̃_hand(t) (rad), the settled grip pose
    moved by φ(t)·dq/dφ (the grip IK's opening motion, ``grip/opening.py``; 0 → a static hand);
    ``ref_stick_pos`` (M, T+pad, 2, 3) m / ``ref_stick_quat`` (M, T+pad, 2, 4): the maneuver
    applied to the settled pair (palm frame); ``valid`` (M,): 0 where the sticks fell out while
    the grip settled (such a start ends at once with reward 0);
    ``contact_local`` (F, 3): desired contact point of each finger in its stick's frame (m);
    ``contact_stick`` (F,) int: 0 = upper, 1 = lower; ``contact_mask`` (F,): 1 where touching;
    ``drive`` (M, T+pad, n_hand): δq(t) rad, the hand PD-target offsets of an open-loop motion that
    opens the sticks (the physical opening's search, ``control/opening.py``); the trainer's
    imitation warm start demonstrates it (``PPOConfig.imitation_steps``). Zeros: no drive;
    ``press`` () m: the fingertip press the grip settled at in every maneuver (``choose_press``).
    """

    init_qpos: jax.Array
    ctrl_base: jax.Array
    q_hand_ref: jax.Array
    ref_stick_pos: jax.Array
    ref_stick_quat: jax.Array
    valid: jax.Array
    contact_local: jax.Array
    contact_stick: jax.Array
    contact_mask: jax.Array
    drive: jax.Array
    press: jax.Array


class HandTaskEnv:
    """What every hand task on the env core shares (host side): the scene's model and indices,
    the fingertip capsules, the hand's actuators, the action's low-pass filter and the fingertip
    contact distances. ``TrackingEnv`` (grip maneuvers) and ``control.relocation.RelocationEnv``
    (object relocation) are built on it; both step through ``ChopsticksEnv.guarded_step``."""

    def __init__(self, config):
        """``config``: the task's config (validated here), with ``scene``, ``impl``, ``nthread``,
        ``max_qvel`` and the action's ``action_scale``, ``action_limit``, ``action_filter``."""
        config.validate()
        self.config = config
        scene = config.scene
        self.base = ChopsticksEnv(EnvConfig(scene=scene, impl=config.impl, nthread=config.nthread,
                                            max_qvel=config.max_qvel))
        self.mj_model, self.info = self.base.mj_model, self.base.scene_info
        self.impl = self.base.impl
        self.layout = default_stick_layout(self.info)
        self.kin = HandKinematics.from_model(self.mj_model, self.info)
        fingers = self.info.hand.finger_names
        self.tip_capsules = np.array([self.kin.capsules.index(f"{f}_distal_capsule") for f in fingers])
        self.n_fingers = len(fingers)
        m = self.mj_model
        self.arm_qadr = np.asarray([m.jnt_qposadr[m.joint(j).id] for j in self.info.arm_joints], np.int32)
        hand = set(m.joint(j).id for j in self.info.hand_joints)
        self.hand_actuators = np.asarray([a for a in range(m.nu) if int(m.actuator_trnid[a, 0]) in hand], np.int32)
        arm = set(m.joint(j).id for j in self.info.arm_joints)
        self.arm_actuators = np.asarray([a for a in range(m.nu) if int(m.actuator_trnid[a, 0]) in arm], np.int32)
        self._scene = scene
        self._action = (config.action_scale, config.action_limit, config.action_filter)

    def spec_with_key(self):
        """The scene's MjSpec (with keyframe), built once (for the native settling of grips)."""
        if not hasattr(self, "_spec"):
            self._spec = build_spec_with_key(self._scene)
        return self._spec

    @property
    def n_hand(self) -> int:
        """Hand actuators (the hand's PD targets the drives and searches move)."""
        return len(self.hand_actuators)

    @property
    def action_size(self) -> int:
        return len(self.hand_actuators)

    def sticks(self, p) -> tuple[jax.Array, jax.Array]:
        """Both sticks' centres (2, 3) m and quaternions (2, 4) in the palm frame."""
        pos = jnp.stack([self.base.sensor(p, f"{s}_pos") for s in STICK_NAMES], axis=-2)
        quat = jnp.stack([self.base.sensor(p, f"{s}_quat") for s in STICK_NAMES], axis=-2)
        return pos, quat

    def contact_distances(self, p, grip) -> jax.Array:
        """(F,) distance (m) of each fingertip capsule surface to its desired contact point
        (0 for non-touching fingers). ``grip``: anything with ``contact_local`` (F, 3) m in its
        stick's frame, ``contact_stick`` (F,) and ``contact_mask`` (F,)."""
        q_hand = p.qpos[self.base.hand_qadr]
        a, b = self.kin.capsule_segments(q_hand)
        tip = jnp.asarray(self.tip_capsules)
        pos, quat = self.sticks(p)
        sp, sq = pos[grip.contact_stick], quat[grip.contact_stick]
        target = sp + quat_rotate(sq, grip.contact_local)
        c = closest_on_segment(target, a[tip], b[tip])
        dist = jnp.abs(jnp.linalg.norm(target - c, axis=-1) - jnp.asarray(self.kin.cap_radius)[tip])
        return dist * grip.contact_mask

    def touch(self, p) -> jax.Array:
        """(F,) fingertip pad normal forces (N)."""
        return jnp.stack([self.base.sensor(p, f"{f}_touch")[0] for f in self.info.hand.finger_names])

    def filtered_delta(self, action: jax.Array, delta: jax.Array) -> jax.Array:
        """δq (rad, (n_hand,)) after this action: the clipped, scaled action through the low-pass."""
        scale, limit, alpha = self._action
        a = jnp.clip(action, -limit, limit) * scale
        return delta + alpha * (a - delta)

    def action_for(self, target: jax.Array, delta: jax.Array) -> jax.Array:
        """The action (n_hand,) whose filtered δq moves from ``delta`` onto ``target`` (rad) in one
        step, clipped at the action limit (the inverse of ``filtered_delta``)."""
        scale, limit, alpha = self._action
        a = (target - (1.0 - alpha) * delta) / (alpha * scale)
        return jnp.clip(a, -limit, limit)


class TrackingEnv(HandTaskEnv):
    """Host-side structure of the tracking task (model, indices, maneuver arm poses)."""

    def __init__(self, config: TrackingConfig = TrackingConfig()):
        super().__init__(config)
        # Static arm pose of each maneuver (M, 7) rad; references are per grip (``Grip``), sampled
        # for the episode plus the look-ahead.
        self.arm_q = jnp.asarray(np.stack([m.arm_pose() for m in config.maneuvers]), jnp.float32)
        self.n_ref = config.episode_steps + config.lookahead_frames * config.lookahead_stride + 1
        self.n_maneuvers = len(config.maneuvers)
        self._half = float(config.scene.stick_half_length)

    # ------------------------------------------------------------------ sizes
    @property
    def observation_size(self) -> int:
        """Width of the observation, from the traced shape of ``reset`` (no hand counting)."""
        if not hasattr(self, "_obs_size"):
            grip = jax.eval_shape(lambda: self._placeholder_grip())
            obs = jax.eval_shape(lambda g: self.reset(jax.random.key(0), g, 0).obs, grip)
            self._obs_size = int(obs.shape[-1])
        return self._obs_size

    def _placeholder_grip(self) -> "Grip":
        m, f, n = self.n_maneuvers, self.n_fingers, self.n_ref
        z = jnp.zeros
        return Grip(init_qpos=z((m, self.mj_model.nq)), ctrl_base=z((m, self.mj_model.nu)),
                    q_hand_ref=z((m, n, len(self.info.hand_joints))), ref_stick_pos=z((m, n, 2, 3)),
                    ref_stick_quat=z((m, n, 2, 4)), valid=z((m,)), contact_local=z((f, 3)),
                    contact_stick=z((f,), jnp.int32), contact_mask=z((f,)),
                    drive=z((m, n, len(self.info.hand_joints))), press=z(()))

    # ------------------------------------------------------------------ pure pieces
    @staticmethod
    def _reference(grip: Grip, maneuver: jax.Array, t: jax.Array) -> tuple[jax.Array, jax.Array]:
        return grip.ref_stick_pos[maneuver, t], grip.ref_stick_quat[maneuver, t]

    def _terms(self, p, grip: Grip, maneuver: jax.Array, t: jax.Array) -> dict[str, jax.Array]:
        """Errors, scaled reward terms (``reward/<k>`` = −scale_k · error_k), lost flag."""
        c = self.config
        pos, quat = self.sticks(p)
        ref_pos, ref_quat = self._reference(grip, maneuver, t)
        pos_err = jnp.linalg.norm(pos - ref_pos, axis=-1)
        rot_err = axis_angle(quat, ref_quat)
        d = self.contact_distances(p, grip)
        errors = {"hand": jnp.linalg.norm(p.qpos[self.base.hand_qadr] - grip.q_hand_ref[maneuver, t]),
                  "chop_pos": jnp.sum(pos_err), "chop_rot": jnp.sum(rot_err), "contact": jnp.sum(d)}
        terms = {f"reward/{k}": -c.reward_scales[k] * e for k, e in errors.items()}
        lost = (jnp.any(pos_err > c.lost_grip_distance) | jnp.any(rot_err > c.lost_grip_angle)
                | (grip.valid[maneuver] < 0.5))
        return {**terms, "r_hand": terms["reward/hand"], "r_chop": terms["reward/chop_pos"] + terms["reward/chop_rot"],
                "r_contact": terms["reward/contact"], "stick_pos_error": errors["chop_pos"],
                "stick_rot_error": errors["chop_rot"], "contact_distance": errors["contact"],
                "lost": lost.astype(jnp.float32), "_d": d}

    def _observe(self, p, grip: Grip, maneuver: jax.Array, t: jax.Array, d: jax.Array,
                 delta: jax.Array) -> jax.Array:
        c = self.config
        q = p.qpos[self.base.joint_qadr]
        q_ref = jnp.concatenate([self.arm_q[maneuver], grip.q_hand_ref[maneuver, t]])
        parts = [q - q_ref, p.qvel[self.base.joint_dofadr] * 0.1]
        for s in STICK_NAMES:
            for k in ("pos", "quat", "linvel", "angvel"):
                parts.append(self.base.sensor(p, f"{s}_{k}"))
        parts.append(d * 100.0)
        parts.append(self.touch(p) * c.touch_scale)
        future = t + c.lookahead_stride * (1 + jnp.arange(c.lookahead_frames))
        fp, fq = self._reference(grip, maneuver, future)
        parts += [fp.reshape(-1), fq.reshape(-1)]
        # planned hand frames, as the way still to go from the current hand pose (rad)
        parts.append((grip.q_hand_ref[maneuver, future] - p.qpos[self.base.hand_qadr]).reshape(-1))
        # the low-pass filter's state δq in action units: without it the state is not Markov
        # (the same observation follows different filtered targets)
        parts.append(delta / c.action_scale)
        parts.append(jnp.reshape(t / c.episode_steps, (1,)))
        parts.append(jax.nn.one_hot(maneuver, self.n_maneuvers))
        return jnp.concatenate(parts).astype(jnp.float32)

    # ------------------------------------------------------------------ env API
    def reset(self, key: jax.Array, grip: Grip, maneuver: jax.Array | None = None,
              params: PhysicsParams | None = None) -> State:
        """Start of a maneuver (uniform over the M maneuvers unless given). Pure; vmap over keys."""
        if maneuver is None:
            maneuver = jax.random.randint(key, (), 0, self.n_maneuvers)
        maneuver = jnp.asarray(maneuver, jnp.int32)
        qpos = grip.init_qpos[maneuver]
        ctrl = grip.ctrl_base[maneuver]
        physics = self.base.backend.init(qpos, jnp.zeros(self.mj_model.nv, qpos.dtype), ctrl, params)
        t = jnp.zeros((), jnp.int32)
        terms = self._terms(physics, grip, maneuver, t)
        d = terms.pop("_d")
        zero = jnp.zeros(())
        metrics = {k: zero for k in terms} | {"unstable": zero}
        return State(
            pipeline_state=physics,
            obs=self._observe(physics, grip, maneuver, t, d, jnp.zeros(self.action_size)),
            reward=zero,
            done=1.0 - grip.valid[maneuver],
            metrics=metrics,
            info={"t": t, "maneuver": maneuver, "truncation": zero, "delta": jnp.zeros(self.action_size)},
        )

    def drive_action(self, state: State, grip: Grip) -> jax.Array:
        """The action that plays the grip's open-loop ``drive`` from ``state`` (its next step's δq)."""
        t = jnp.minimum(state.info["t"] + 1, self.n_ref - 1)
        return self.action_for(grip.drive[state.info["maneuver"], t], state.info["delta"])

    def ctrl(self, delta: jax.Array, grip: Grip, maneuver: jax.Array) -> jax.Array:
        """PD targets (rad, (nu,)): q* of the maneuver plus δq on the hand, clipped to the ranges."""
        target = grip.ctrl_base[maneuver].at[self.hand_actuators].add(delta)
        return jnp.clip(target, self.base.ctrl_lo, self.base.ctrl_hi)

    def step(self, state: State, action: jax.Array, grip: Grip, params: PhysicsParams | None = None) -> State:
        """One control step; ``params``: optional per-env physics (``PhysicsParams``)."""
        maneuver, t = state.info["maneuver"], state.info["t"] + 1
        delta = self.filtered_delta(action, state.info["delta"])
        physics, ok = self.base.guarded_step(state.pipeline_state, self.ctrl(delta, grip, maneuver), params)
        terms = self._terms(physics, grip, maneuver, t)
        d = terms.pop("_d")
        log_reward = sum(v for k, v in terms.items() if k.startswith("reward/"))
        reward = jnp.where(ok, jnp.exp(log_reward), 0.0)
        failed = jnp.logical_not(ok) | (terms["lost"] > 0)
        truncated = jnp.logical_and(t >= self.config.episode_steps, jnp.logical_not(failed))
        done = failed | truncated
        metrics = {**state.metrics, **terms, "unstable": jnp.logical_not(ok).astype(jnp.float32)}
        return state.replace(
            pipeline_state=physics,
            obs=self._observe(physics, grip, maneuver, jnp.minimum(t, self.config.episode_steps), d, delta),
            reward=reward,
            done=done.astype(jnp.float32),
            metrics=metrics,
            info={**state.info, "t": t, "maneuver": maneuver, "truncation": truncated.astype(jnp.float32),
                  "delta": delta},
        )


class BraxTrackingEnv(BraxEnv):
    """The tracking task with one fixed grip behind Brax's ``Env`` interface (for stock
    ``brax.training.agents.ppo.train``). Episode ends are reported through ``done``; wrap with
    Brax's ``EpisodeWrapper``/``AutoResetWrapper`` as usual."""

    def __init__(self, env: TrackingEnv, grip: Grip):
        self.env, self.grip = env, grip

    def reset(self, rng: jax.Array) -> State:
        return self.env.reset(rng, self.grip)

    def step(self, state: State, action: jax.Array) -> State:
        return self.env.step(state, action, self.grip)

    @property
    def observation_size(self) -> int:
        return self.env.observation_size

    @property
    def action_size(self) -> int:
        return self.env.action_size

    @property
    def backend(self) -> str:
        return "mjx" if self.env.impl != "c" else "mujoco"


# ---------------------------------------------------------------------------------- grips
def make_grip(env: TrackingEnv, style, q_hand: np.ndarray, contact_points_palm: np.ndarray,
              hand_opening: np.ndarray | None = None) -> Grip:
    """Host-side: turn an IK solution into a ``Grip``. For each maneuver the arm is set to its
    static pose, the hand to ``q_hand`` (PD targets: plus the fingertip press), the sticks to the
    grip layout; with ``settle_grip`` the grip is then settled in native MuJoCo the way the
    scene keyframe is (weld, soft release). The maneuver's reference is the open-close motion
    applied to the pair as it sits in the settled hand; q̃_hand is the settled hand pose.

    ``contact_points_palm`` (F, 3): the IK's target contact points p_i(x) in the palm frame;
    ``hand_opening`` (n_hand,): dq/dφ (rad/rad) of the grip IK (``grip.opening.hand_opening``),
    so q̃_hand(t) = settled pose + φ(t)·dq/dφ; None → a static hand reference.
    """
    from mjx_chop.scene.chopsticks import ChopsticksKinematics, frame_quat
    from mjx_chop.grip.maneuvers import opening_angles, pair_trajectory

    c = env.config
    layout_pos = np.stack([env.layout.centre(k) for k in range(2)])
    n_ref = env.n_ref
    settled = choose_press(env, style, q_hand)
    init, ctrl_base, q_ref, ref_pos, ref_quat, valid = [], [], [], [], [], []
    for man, qpos, ctrl, pos, quat, offset in zip(c.maneuvers, settled.qpos, settled.ctrl, settled.stick_pos,
                                                  settled.stick_quat, settled.offsets):
        ok = bool(np.all(offset < c.lost_grip_distance))
        if not ok:  # keep finite, harmless references; the start is marked invalid
            pos = layout_pos
            quat = np.stack([frame_quat(env.layout.axis[k], np.array([0.0, 0.0, 1.0])) for k in range(2)])
        kin = ChopsticksKinematics.from_poses(pos, quat, c.scene.stick_half_length)
        phi = opening_angles(man, n_ref, c.scene.ctrl_dt, c.episode_steps * c.scene.ctrl_dt)
        p, q = pair_trajectory(kin, pos[1], quat[1], phi)
        init.append(qpos)
        ctrl_base.append(ctrl)
        q_settled = qpos[np.asarray(env.base.hand_qadr)]
        opening = np.zeros_like(q_settled) if hand_opening is None else np.asarray(hand_opening)
        q_ref.append(q_settled[None] + phi[:, None] * opening[None])
        ref_pos.append(np.asarray(p))
        ref_quat.append(np.asarray(q))
        valid.append(float(ok))
    local, stick, mask = contact_targets(env, style, contact_points_palm)
    f32 = jnp.float32
    return Grip(
        init_qpos=jnp.asarray(np.stack(init), f32),
        ctrl_base=jnp.asarray(np.stack(ctrl_base), f32),
        q_hand_ref=jnp.asarray(np.stack(q_ref), f32),
        ref_stick_pos=jnp.asarray(np.stack(ref_pos), f32),
        ref_stick_quat=jnp.asarray(np.stack(ref_quat), f32),
        valid=jnp.asarray(valid, f32),
        contact_local=jnp.asarray(local, f32),
        contact_stick=jnp.asarray(stick, jnp.int32),
        contact_mask=jnp.asarray(mask, f32),
        drive=jnp.zeros((len(c.maneuvers), n_ref, len(q_hand)), f32),
        press=jnp.asarray(settled.press, f32),
    )


@dataclasses.dataclass(frozen=True)
class SettledGrip:
    """A grip settled in every maneuver's arm pose at one press (host-side numpy, M maneuvers).

    ``press`` m; ``qpos`` (M, nq); ``ctrl`` (M, nu) PD targets (rad); ``stick_pos`` (M, 2, 3) m and
    ``stick_quat`` (M, 2, 4): the settled sticks' centres and frames (world); ``offsets`` (M, 2) m:
    each stick centre's distance from the layout (inf where the state is not finite); ``tried``:
    (press, worst offset) of every press ``choose_press`` settled."""

    press: float
    qpos: np.ndarray
    ctrl: np.ndarray
    stick_pos: np.ndarray
    stick_quat: np.ndarray
    offsets: np.ndarray
    tried: tuple[tuple[float, float], ...] = ()

    @property
    def worst_offset(self) -> float:
        return float(np.max(self.offsets))


def settle_maneuvers(env: HandTaskEnv, style, q_hand: np.ndarray, press: float) -> SettledGrip:
    """Host-side: ``settle_grip`` of the IK hand pose ``q_hand`` (n_hand,) rad in each maneuver's
    arm pose (``env.arm_q``) at ``press`` m, with the settled sticks measured."""
    m = env.mj_model
    d = mujoco.MjData(m)
    layout_pos = np.stack([env.layout.centre(k) for k in range(2)])
    out = {k: [] for k in ("qpos", "ctrl", "stick_pos", "stick_quat", "offsets")}
    for arm_q in np.asarray(env.arm_q):
        qpos, ctrl = settle_grip(env, style, q_hand, arm_q, press, env.config.settle_grip)
        d.qpos[:] = qpos
        mujoco.mj_forward(m, d)
        pos = np.stack([d.sensor(f"{s}_pos").data.copy() for s in STICK_NAMES])
        offsets = np.linalg.norm(pos - layout_pos, axis=1)
        out["qpos"].append(qpos)
        out["ctrl"].append(ctrl)
        out["stick_pos"].append(pos)
        out["stick_quat"].append(np.stack([d.sensor(f"{s}_quat").data.copy() for s in STICK_NAMES]))
        out["offsets"].append(np.where(np.isfinite(offsets), offsets, np.inf))
    return SettledGrip(press=float(press), **{k: np.stack(v) for k, v in out.items()})


def choose_press(env: HandTaskEnv, style, q_hand: np.ndarray) -> SettledGrip:
    """Host-side: the grip settled at ``env.config.press``, or, where ``press_candidates`` is
    non-empty, at the candidate whose worst stick-centre offset over the maneuvers is smallest
    (ties: the earlier candidate). Which press holds a grip depends on the style and the pose: at
    the standard hand's default x, 12 mm leaves the standard style's sticks 14/5 mm from the
    layout and 3 mm 3/2 mm (and its 16-epoch score rose from 0.28 to 0.44), while 3–12 mm push the
    forsaken-pinky's lower stick out of the hand (notes of issue 13)."""
    c = env.config
    if not c.press_candidates:
        return settle_maneuvers(env, style, q_hand, c.press)
    tried = [settle_maneuvers(env, style, q_hand, p) for p in c.press_candidates]
    best = min(tried, key=lambda g: g.worst_offset)  # min keeps the first of equals
    return dataclasses.replace(best, tried=tuple((g.press, g.worst_offset) for g in tried))


def settle_grip(env: HandTaskEnv, style, q_hand: np.ndarray, arm_q: np.ndarray, press: float,
                settle: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Host-side: qpos (nq,) and PD targets (nu,) of the IK hand pose ``q_hand`` (n_hand,) rad
    holding the sticks at the grip layout, the arm at ``arm_q`` (7,) rad, each touching fingertip
    pressed ``press`` m into its stick; with ``settle`` the grip is then settled in native MuJoCo
    the way the scene keyframe is (weld, soft release)."""
    from mjx_chop.scene.keyframe import grip_qpos, press_targets, soft_release

    spec, info = env.spec_with_key()
    q_named = dict(zip(info.hand_joints, map(float, q_hand)))
    qpos = grip_qpos(env.mj_model, info, env.layout, q_named, arm_q=arm_q)
    ctrl = press_targets(env.mj_model, info, qpos, style.contacts, press)
    return (soft_release(spec, qpos, ctrl) if settle else qpos), ctrl


def contact_targets(env: HandTaskEnv, style, contact_points_palm: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each finger's desired contact point in its stick's frame (F, 3) m (from the IK's targets
    in the palm frame at the grip layout), its stick (F,) (0 upper, 1 lower) and mask (F,)."""
    from mjx_chop.scene.chopsticks import frame_quat

    contacts = np.asarray(style.contacts)
    stick = np.maximum(contacts - 1, 0)
    local = np.zeros((len(contacts), 3))
    for i, k in enumerate(stick):
        qk = frame_quat(env.layout.axis[k], np.array([0.0, 0.0, 1.0]))
        local[i] = np.asarray(quat_rotate(quat_conj(jnp.asarray(qk)), jnp.asarray(contact_points_palm[i] - env.layout.centre(k))))
    return local, stick, (contacts > 0).astype(np.float32)


def stack_grips(grips: list[Grip]) -> Grip:
    """Batch grips along a new leading axis (for vmapped training)."""
    return jax.tree.map(lambda *a: jnp.stack(a), *grips)

