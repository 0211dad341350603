"""Object relocation by tracking the planner's trajectories (paper §4, §6–7; SPEC §5).

``RelocationEnv`` is the second task on the hand-task core (``control.tracking.HandTaskEnv``):
same scene builder, guarded step, action filter and fingertip contact distances as the grip
maneuvers. ``reset(key, tasks, start)`` and ``step(state, action, tasks)`` are pure and take the
task bank as data (``Tasks``), so one compiled program trains on any set of planned tasks, and
``Trainer`` of ``control/ppo.py`` trains it unchanged (a start of the bank plays the part of a
maneuver).

* Scene: arm + hand + sticks + table + one object (type and sizes fixed per compiled scene;
  tasks vary its start, yaw and goal), noslip 10 and hand kv 0.5 as the grip maneuvers, a
  stiffer hand (kp 18) pressing 24 mm (``RelocationConfig.hand_kp``, ``press``).
* Targets: the arm's servos follow the planned arm angles with velocity feed-forward,
  q*(t) = q_plan(t) + (kv/kp)·q̇_plan(t) (a position servo with damping kv lags a ramp by
  kv/kp: 0.1 s on the shoulder); the hand's targets are the pressed grip pose plus the open-loop
  drive that opens the sticks by the plan's φ(t) (the grip stage's physical opening direction v,
  δq = v·φ(t + lead)/φ̄_max; or, measured in this scene, δq = s(φ̂)·v + (φ̂ − φ)/span·w with φ̂ the
  widest φ so far, s the calibrated scale and w the closing direction: ``search_drive_direction``,
  ``calibrate_drive_scale``, ``search_close_direction``), plus the policy's action δq through
  the low-pass filter (hand, optionally arm, optionally a closing action a·w: the fingers
  close the sticks together along w, ``RelocationConfig.close_action_scale``). The
  policy is residual on the planned targets: zero action replays the plan open-loop (the
  baseline of the evaluation), a choice of ours (the paper adds δq to the grip pose q*).
* Reward r = mean_k exp(reward/k) (``RelocationConfig.reward_form`` "terms"; "product":
  exp(Σ_k reward/k), the paper's), reward/k = −scale_k · error_k (``RelocationConfig.reward_scales``,
  SPEC §5): hand ‖q_hand − q̃_hand‖, chop_pos Σ_i ‖p_i − p̃_i‖, chop_rot Σ_i Θ_i (stick axes, as
  the maneuvers), obj_pos ‖p_obj − p̃_obj‖, obj_rot Θ(o_obj, õ_obj) (full quaternion angle;
  from the plan's first carry step on, õ_obj is replanned on the object as grasped:
  ``RelocationConfig.object_rot_reference``), contact Σ_i d_i; all in the world frame.
* Observation: arm and hand angles against the plan and their speeds; both sticks' and the
  object's pose and velocity in the palm frame (sensors); the object's shape t_obj; fingertip
  contact distances; fingertip and stick-tip normal forces; the planned sticks, object and hand
  for 6 frames 0.05 s apart (palm frame, from the arm's forward kinematics); the filter state;
  the plan's phase; the time in the plan.
* Episodes start at random times of random tasks from the planned state (reference state
  initialization: arm, hand, sticks and object placed where the plan has them); they end when a
  stick leaves the hand's reach of its plan, the object is ``object_lost_distance`` from its
  plan (early termination, off with None), the physics is unstable, or after
  ``Tasks.episode_len`` steps (the curriculum's current length, data: no recompile) or at the
  plan's end.
"""
from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import State

from mjx_chop.control.tracking import HandTaskEnv, axis_angle
from mjx_chop.errors import ConfigError, out_of_range
from mjx_chop.planner.arm_ik import forward as arm_forward
from mjx_chop.planner.grasp import KINDS, make_shape, rest_height, shape_features
from mjx_chop.planner.plan import PHASES
from mjx_chop.rotations import mat_to_quat, quat_angle, quat_conj, quat_mul
from mjx_chop.scene import ObjectSpec, SceneConfig
from mjx_chop.scene.builder import STICK_NAMES
from mjx_chop.sim.params import PhysicsParams

# error → scale (SPEC §5): hand 10 (rad), chop_pos 40 (m), chop_rot 10 (rad), obj_pos 40 (m),
# obj_rot 10 (rad), contact 10 (m).
REWARD_SCALES = {"hand": 10.0, "chop_pos": 40.0, "chop_rot": 10.0, "obj_pos": 40.0, "obj_rot": 10.0, "contact": 10.0}
# ``judge``: a task's object counts as carried (not pushed) when, at the plan's highest point of the
# carry, it is up by at least this share of the planned lift; judged where the plan lifts ≥ 3 mm.
CARRIED_SHARE_OF_LIFT = 0.5
CARRY_JUDGED_LIFT = 0.003  # m
OBJECT_ROT_REFERENCES = ("plan", "grasp")  # ``RelocationConfig.object_rot_reference``
REWARD_FORMS = ("product", "terms")  # ``RelocationConfig.reward_form``
CARRY_PHASE = PHASES.index("relocate")
IDENTITY_QUAT = (1.0, 0.0, 0.0, 0.0)
# Where the object waits while the grip settles (a table corner, far from the hand).
PARK_XY = (0.45, 0.35)


@dataclasses.dataclass(frozen=True)
class RelocationConfig:
    """Everything that changes the relocation task."""

    object_type: str = "box"
    object_sizes: tuple[float, ...] = (0.015, 0.015, 0.015)  # m, as in the shape table (full lengths)
    noslip_iterations: int = 10  # MJX-JAX has none: pass 0 with impl 'jax'
    # The arm's damped servos and the held grip: with "implicitfast" the sticks crept 6 mm through
    # the fingers in the first second of a planned approach and 7 of 8 open-loop tasks lost a stick
    # by step 200; "discrete" solves the contacts in the servos' damped metric: 1.3 mm, 1 of 8
    # (notes of issue 12). MJX has no "discrete": pass "implicitfast" with impl 'jax'.
    integrator: str = "discrete"
    # kg·m² (and kg) on the object's free joint: the 1.5 cm box (1.7 g, 6e-8 kg·m²) spun past the
    # divergence guard between the sticks in 11 of 47 open-loop tasks; 1e-5 (150× its rotational
    # inertia, +0.6 % mass): none, open-loop success 3 → 7 of 47 (1e-6: none, 3 of 47).
    object_armature: float = 1e-5
    impl: str | None = None
    nthread: int | None = None
    episode_steps: int = 100  # the curriculum's first length (paper: 100 control steps)
    n_starts: int = 256  # start states in the bank the trainer resets to (redrawn by the job)
    start_at_zero: float = 0.25  # share of the starts at the beginning of a task
    # Share of the other starts taken from simulated states (``with_simulated_states``: the
    # open-loop plan played in physics from t = 0, every ``simulated_stride`` steps) instead of
    # the plan's own state. The plan's state mid-task is not one the physics reaches: placed at
    # the plan's opening or closing, the sticks left the hand within 0.1–0.3 s in 7 of 8 held-out
    # tasks (notes of issue 12), while the evaluation plays every task from t = 0.
    simulated_starts: float = 0.0
    simulated_stride: int = 5  # control steps between the simulated states kept
    lookahead_frames: int = 6
    lookahead_stride: int = 5  # control steps (0.05 s)
    action_scale: float = 0.05  # rad of δq per unit action (as the grip maneuvers)
    action_limit: float = 7.0
    action_filter: float = 0.1
    # rad of arm servo target per unit action: > 0 gives the policy the arm's 7 targets too, after
    # the hand's (the paper's δq covers "the whole hand-and-arm structure", §4); 0: the hand only.
    arm_action_scale: float = 0.0
    # > 0 adds one more action after the others: a coordinated closing of the sticks, δq_hand +=
    # a·``close_action_scale``·w along the grip's measured closing direction w (one unit of w
    # closes the opened sticks by the plan's span; ``Tasks.close_direction``). Per-joint Gaussian
    # exploration rarely moves the fingers together, and the open-loop drive leaves the tips
    # 28 mm apart where the plan asks 20 (notes of issue 12). 0: no such action.
    close_action_scale: float = 0.0
    reward_scales: dict[str, float] = dataclasses.field(default_factory=lambda: dict(REWARD_SCALES))
    # The object's orientation reference from the grasp on. "plan": the planner's õ(t) (the
    # object turned with the planned tips from its start pose). "grasp": replanned at the grasp,
    # õ(t)·õ(t_g)⁻¹·o(t_g) with t_g the plan's first carry step and o(t_g) the orientation the
    # object has then in physics: the planned turn applied to the object as it was grasped (the
    # planner's object follows the tips). The squeeze turns the box 0.3–0.4 rad as it closes, so
    # with "plan" a carried box scores obj_rot ≈ −4 per step and the carry's reward is as small
    # carried as dropped (notes of issue 12).
    object_rot_reference: str = "grasp"
    # "product": r = exp(Σ_k reward/k), the paper's; "terms": r = mean_k exp(reward/k) (each term
    # pays on its own, as DeepMimic's sum of exponentials). With the product the carry pays
    # ~0.01–0.05 per step whether the box is carried or left on the table, against 0.4–0.6 in
    # the approach, and PPO trades the grasp for approach tracking: at the cpu budget the
    # policy's relocations on the training tasks fell 0.39 → 0.11 in 40 epochs; with "terms"
    # 0.39 → 0.47 at epoch 80; held out, the selected policy 18 → 22 of 50 (carried 17 → 27), the
    # last one 5 → 12 (notes of issue 12).
    reward_form: str = "terms"
    lost_grip_distance: float = 0.04  # m, a stick centre from its planned place in the palm
    lost_grip_angle: float = 0.5  # rad, a stick axis from its planned direction in the palm
    object_lost_distance: float | None = 0.05  # m, object from its plan → done; None: never
    max_qvel: float = 200.0
    touch_scale: float = 0.1  # 1/N
    # The hand's servos and press. With the grip stage's kp 6 N·m/rad and 12 mm of press the
    # standard grip dropped a stick in 5 of 6 tasks when the arm turned, slowly (3 s), from the
    # start pose to the plan's grasp pose; kp 18 with 24 mm held all 6 (≤ 4 mm drift; notes of
    # issue 12). The opening search of the relocation job runs with the same hand.
    hand_kp: float = 18.0  # N·m/rad
    hand_kv: float = 0.5  # N·m·s/rad (the grip maneuvers')
    press: float = 0.024  # m
    # rad the finger targets may pass the joint ranges (``SceneConfig.hand_ctrl_margin``). With 0
    # the refined closing drive asks 10 of the 30 finger joints past their ranges at the grasp
    # (index_palm_flex by 0.2 rad), so its squeeze is clipped away: one stick stops 3–6 mm short
    # of its planned contact and the box, touched by the other, slides out (stick–box normal
    # force 0.02–0.2 N). Open loop on 24 held-out tasks (notes of issue 12): 0 → 5 relocated, 6
    # carried; 0.25 → 13, 13; 0.5 → 0 (another grip is chosen and its drive does not close).
    hand_ctrl_margin: float = 0.25
    drive_lead_steps: int = 3  # the hand's drive leads φ(t) (filter and servo lag)
    settle_steps: int = 50  # control steps after the plan's end before success is judged (0.5 s)
    success_distance: float = 0.02  # m, object centre from its goal
    rest_height_tolerance: float = 0.005  # m, object centre height from its resting height
    rest_speed: float = 0.05  # m/s: slower counts as resting

    @property
    def scene(self) -> SceneConfig:
        return SceneConfig(table=True, objects=(ObjectSpec(self.object_type, tuple(self.object_sizes), PARK_XY),),
                           contact_set="tips", noslip_iterations=self.noslip_iterations, hand_kp=self.hand_kp,
                           hand_kv=self.hand_kv, integrator=self.integrator,
                           object_armature=self.object_armature, hand_ctrl_margin=self.hand_ctrl_margin)

    def validate(self) -> None:
        self.scene.validate()
        for name in ("episode_steps", "n_starts", "lookahead_frames", "lookahead_stride"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}={getattr(self, name)} must be ≥ 1")
        if not 0.0 <= self.start_at_zero <= 1.0:
            raise out_of_range("start_at_zero", self.start_at_zero, 0.0, 1.0)
        if not 0.0 <= self.simulated_starts <= 1.0:
            raise out_of_range("simulated_starts", self.simulated_starts, 0.0, 1.0)
        if self.simulated_stride < 1:
            raise ConfigError(f"simulated_stride={self.simulated_stride} must be ≥ 1 (control steps)")
        if not 0.0 < self.action_filter <= 1.0:
            raise ConfigError(f"action_filter={self.action_filter!r} is out of range; allowed: (0, 1] (1 = no filter)")
        if not self.arm_action_scale >= 0:
            raise ConfigError(f"arm_action_scale={self.arm_action_scale!r} must be ≥ 0 (rad per unit action; 0: hand only)")
        if not self.close_action_scale >= 0:
            raise ConfigError(f"close_action_scale={self.close_action_scale!r} must be ≥ 0 (closing drives per unit action; "
                              "0: no closing action)")
        if self.object_rot_reference not in OBJECT_ROT_REFERENCES:
            raise ConfigError(f"object_rot_reference={self.object_rot_reference!r} is not allowed; allowed: "
                              f"{', '.join(OBJECT_ROT_REFERENCES)}")
        if self.reward_form not in REWARD_FORMS:
            raise ConfigError(f"reward_form={self.reward_form!r} is not allowed; allowed: {', '.join(REWARD_FORMS)}")
        if set(self.reward_scales) != set(REWARD_SCALES):
            raise ConfigError(f"reward_scales has terms {sorted(self.reward_scales)}; allowed: exactly {sorted(REWARD_SCALES)}")
        for k, v in self.reward_scales.items():
            if not v >= 0:
                raise ConfigError(f"reward_scales[{k!r}]={v!r} must be ≥ 0")
        if self.object_lost_distance is not None and not self.object_lost_distance > 0:
            raise ConfigError(f"object_lost_distance={self.object_lost_distance!r} must be > 0 (or None: off)")
        if self.settle_steps < 0 or self.drive_lead_steps < 0:
            raise ConfigError(f"settle_steps={self.settle_steps} and drive_lead_steps={self.drive_lead_steps} must be ≥ 0")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Tasks:
    """A bank of N planned tasks at the control rate, L steps each (past a plan's ``n_steps``
    every entry repeats its last one), and S start states. World frame, m / rad.

    ``arm_q`` (N, L, 7) planned arm angles; ``arm_target`` (N, L, 7) the arm's servo targets
    (with velocity feed-forward); ``arm_vel`` (N, L, 7) rad/s; ``stick_pos`` (N, L, 2, 3),
    ``stick_quat`` (N, L, 2, 4) both sticks (0 upper); ``object_pos`` (N, L, 3), ``object_quat``
    (N, L, 4); ``stick_vel`` (N, L, 2, 6) free-joint velocities (world linear m/s, body angular
    rad/s), ``object_vel`` (N, L, 6) the same for the object; ``stick_pos_palm`` (N, L, 2, 3),
    ``stick_quat_palm`` (N, L, 2, 4) the planned sticks in the planned palm frame (what "held"
    means); ``phase`` (N, L) index into ``planner.plan.PHASES``; ``q_hand_ref`` (N, L, n_hand)
    q̃_hand = settled + φ(t)·dq/dφ, ``hand_vel`` its rate (rad/s);
    ``drive`` (N, L, n_hand) the hand's open-loop target offsets; ``n_steps`` (N,); ``goal``
    (N, 3); ``rest_z`` (N,) the object's resting centre height; ``shape`` (N, 6) t_obj;
    ``base_qpos`` (nq,) the settled grip at the planner's start; ``ctrl_base`` (nu,) its PD targets
    (pressed); ``contact_local`` (F, 3), ``contact_stick`` (F,), ``contact_mask`` (F,) as ``Grip``;
    ``start_task`` (S,), ``start_t`` (S,) the bank of starts; ``episode_len`` () steps.
    Optional (``with_simulated_states``): ``sim_qpos`` (N, K, nq), ``sim_qvel`` (N, K, nv) the
    physics state of each task's open-loop play at t = k·``simulated_stride``, and ``start_sim``
    (S,) 1 where a start begins from it instead of the plan's state. ``close_direction``
    (n_hand,) rad: the grip's closing direction w (zeros without one), what the closing action
    moves along. ``task_logits`` (N,) or None: the start tasks are drawn with these logits
    (``draw_starts``; the job's task importance sampling) instead of uniformly.
    """

    arm_q: jax.Array
    arm_target: jax.Array
    arm_vel: jax.Array
    stick_pos: jax.Array
    stick_quat: jax.Array
    object_pos: jax.Array
    object_quat: jax.Array
    stick_vel: jax.Array
    object_vel: jax.Array
    stick_pos_palm: jax.Array
    stick_quat_palm: jax.Array
    phase: jax.Array
    q_hand_ref: jax.Array
    hand_vel: jax.Array
    drive: jax.Array
    n_steps: jax.Array
    goal: jax.Array
    rest_z: jax.Array
    shape: jax.Array
    base_qpos: jax.Array
    ctrl_base: jax.Array
    contact_local: jax.Array
    contact_stick: jax.Array
    contact_mask: jax.Array
    start_task: jax.Array
    start_t: jax.Array
    episode_len: jax.Array
    sim_qpos: jax.Array | None = None
    sim_qvel: jax.Array | None = None
    start_sim: jax.Array | None = None
    close_direction: jax.Array | None = None
    task_logits: jax.Array | None = None

    @property
    def n_tasks(self) -> int:
        return int(self.n_steps.shape[0])


@dataclasses.dataclass(frozen=True)
class RelocationGrip:
    """The grip a relocation policy holds the sticks with (host side, numpy): the settled state
    at the planner's start pose, its targets, where the sticks sit in the palm, the contact
    targets, and the hand's opening (dq/dφ for q̃_hand, the searched direction v for the drive,
    ``phi_scale`` = φ̄_max of the maneuvers it was searched on)."""

    qpos: np.ndarray
    ctrl: np.ndarray
    stick_pos_palm: np.ndarray
    stick_quat_palm: np.ndarray
    contact_local: np.ndarray
    contact_stick: np.ndarray
    contact_mask: np.ndarray
    dq_dphi: np.ndarray
    direction: np.ndarray
    phi_scale: float
    # the drive's scale s(φ) along ``direction``, interpolated (``calibrate_drive_scale``);
    # None: s = φ/φ̄ (the maneuvers' normalization)
    drive_phi: np.ndarray | None = None
    drive_scale: np.ndarray | None = None
    # The closing drive (``search_close_direction``): the hand's targets that close the opened
    # sticks (n_hand,) rad per unit, and the planned φ decrease (rad) one unit makes. Pulling the
    # opening drive back does not close them (the fingers let the upper stick go); with a closing
    # direction the drive is s(max φ so far)·v + c·w, c = (max φ so far − φ)/close_span.
    close_direction: np.ndarray | None = None
    close_span: float = 1.0
    # The hand's settled displacement (n_hand,) rad that one unit of the closing drive makes
    # (measured with ``close_direction``): the hand reference while closing is q̃ = settled +
    # (max φ so far)·dq/dφ + c·close_dq. None: q̃ = settled + φ·dq/dφ, which while closing is the
    # opening branch run back, 0.27 rad (norm) from the closed hand (notes of issue 12).
    close_dq: np.ndarray | None = None


class RelocationEnv(HandTaskEnv):
    """Host-side structure of the relocation task."""

    def __init__(self, config: RelocationConfig = RelocationConfig()):
        super().__init__(config)
        m = self.mj_model
        obj = self.info.object_names[0]
        self.object_qadr = int(m.jnt_qposadr[m.joint(f"{obj}_free").id])
        self.object_dofadr = int(m.jnt_dofadr[m.joint(f"{obj}_free").id])
        self.stick_qadr = np.asarray([m.jnt_qposadr[m.joint(f"{s}_free").id] for s in STICK_NAMES], np.int32)
        self.stick_dofadr = np.asarray([m.jnt_dofadr[m.joint(f"{s}_free").id] for s in STICK_NAMES], np.int32)
        self.arm_dofadr = np.asarray([m.jnt_dofadr[m.joint(j).id] for j in self.info.arm_joints], np.int32)
        self.hand_dofadr = np.asarray([m.jnt_dofadr[m.joint(j).id] for j in self.info.hand_joints], np.int32)
        self.object_name = obj
        self.n_maneuvers = config.n_starts  # the trainer's name for "start states to reset to"
        self.shape = make_shape(config.object_type, tuple(config.object_sizes))
        self.rest_z = float(rest_height(self.shape))
        kp = np.asarray(m.actuator_gainprm[self.arm_actuators, 0])
        kv = -np.asarray(m.actuator_biasprm[self.arm_actuators, 2])
        self.arm_lag_s = kv / kp  # (7,) s: a damped position servo's lag behind a ramp
        self.arm_actions = config.arm_action_scale > 0
        self.close_actions = config.close_action_scale > 0
        if self.arm_actions or self.close_actions:  # δq = (hand (n_hand,), arm (7,), closing (1,)), own scales
            scale = np.concatenate([np.full(self.n_hand, config.action_scale),
                                    np.full(7 if self.arm_actions else 0, config.arm_action_scale),
                                    np.full(1 if self.close_actions else 0, config.close_action_scale)])
            self._action = (scale.astype(np.float32), config.action_limit, config.action_filter)

    @property
    def action_size(self) -> int:
        """The hand's targets, then (``arm_action_scale`` > 0) the arm's, then (``close_action_scale``
        > 0) the amount of closing drive."""
        return self.n_hand + (7 if self.arm_actions else 0) + (1 if self.close_actions else 0)

    @property
    def action_channels(self) -> dict[str, np.ndarray]:
        """Name → boolean mask (action_size,) of each part of the action present: "hand" (the
        n_hand joint targets), "arm" (7 servo targets), "close" (the closing drive)."""
        sizes = {"hand": self.n_hand, "arm": 7 if self.arm_actions else 0, "close": 1 if self.close_actions else 0}
        index, out, start = np.arange(self.action_size), {}, 0
        for name, size in sizes.items():
            if size:
                out[name] = (index >= start) & (index < start + size)
            start += size
        return out

    # ------------------------------------------------------------------ world-frame reads
    def stick_world(self, p) -> tuple[jax.Array, jax.Array]:
        """Both sticks' centres (2, 3) and quaternions (2, 4) in the world (free-joint qpos)."""
        q = jnp.stack([p.qpos[a:a + 7] for a in self.stick_qadr])
        return q[:, :3], q[:, 3:]

    def object_world(self, p) -> tuple[jax.Array, jax.Array, jax.Array]:
        """The object's centre (3,), quaternion (4,) and linear velocity (3,) in the world."""
        q = p.qpos[self.object_qadr:self.object_qadr + 7]
        return q[:3], q[3:], p.qvel[self.object_dofadr:self.object_dofadr + 3]

    def palm_pose(self, p) -> tuple[jax.Array, jax.Array]:
        """Palm position (3,) and rotation (3, 3) from the arm's angles (forward kinematics)."""
        return arm_forward(p.qpos[self.arm_qadr])

    # ------------------------------------------------------------------ pure pieces
    @staticmethod
    def _at(a: jax.Array, task: jax.Array, t: jax.Array) -> jax.Array:
        return a[task, jnp.clip(t, 0, a.shape[1] - 1)]

    @staticmethod
    def grasp_step(tasks: Tasks, task: jax.Array) -> jax.Array:
        """() int32: the plan's first carry step of ``task`` (−1 for a plan without one)."""
        carry = tasks.phase[task] == CARRY_PHASE
        return jnp.where(jnp.any(carry), jnp.argmax(carry), -1).astype(jnp.int32)

    def object_ref_quat(self, tasks: Tasks, task: jax.Array, t: jax.Array, offset: jax.Array) -> jax.Array:
        """The object's orientation reference (…, 4) at step(s) t: the plan's õ(t)·``offset``
        (``offset`` (4,): identity before the grasp or with ``object_rot_reference`` "plan")."""
        ref = self._at(tasks.object_quat, task, t)
        return quat_mul(ref, jnp.broadcast_to(offset, ref.shape))

    def grasped_offset(self, tasks: Tasks, task: jax.Array, t: jax.Array, o_quat: jax.Array) -> jax.Array:
        """(4,) õ(t)⁻¹·o: the object's orientation ``o_quat`` (4,) against the plan's at step t."""
        return quat_mul(quat_conj(self._at(tasks.object_quat, task, t)), o_quat)

    def latch_offset(self, p, tasks: Tasks, task: jax.Array, t: jax.Array, offset: jax.Array) -> jax.Array:
        """(4,) the orientation offset after step t: at the plan's first carry step (with
        ``object_rot_reference`` "grasp") õ(t)⁻¹·o(t), the object's orientation in physics
        against the plan's; otherwise ``offset`` unchanged."""
        if self.config.object_rot_reference != "grasp":
            return offset
        _, o_quat, _ = self.object_world(p)
        return jnp.where(t == self.grasp_step(tasks, task), self.grasped_offset(tasks, task, t, o_quat), offset)

    def _terms(self, p, tasks: Tasks, task: jax.Array, t: jax.Array, offset: jax.Array | None = None) -> dict[str, jax.Array]:
        c = self.config
        offset = jnp.asarray(IDENTITY_QUAT, jnp.float32) if offset is None else offset
        pos, quat = self.stick_world(p)
        ref_pos, ref_quat = self._at(tasks.stick_pos, task, t), self._at(tasks.stick_quat, task, t)
        pos_err = jnp.linalg.norm(pos - ref_pos, axis=-1)
        rot_err = axis_angle(quat, ref_quat)
        o_pos, o_quat, _ = self.object_world(p)
        obj_err = jnp.linalg.norm(o_pos - self._at(tasks.object_pos, task, t))
        d = self.contact_distances(p, tasks)
        errors = {"hand": jnp.linalg.norm(p.qpos[self.base.hand_qadr] - self._at(tasks.q_hand_ref, task, t)),
                  "chop_pos": jnp.sum(pos_err), "chop_rot": jnp.sum(rot_err), "obj_pos": obj_err,
                  "obj_rot": quat_angle(o_quat, self.object_ref_quat(tasks, task, t, offset)), "contact": jnp.sum(d)}
        terms = {f"reward/{k}": -c.reward_scales[k] * e for k, e in errors.items()}
        # the grip is lost when a stick leaves its planned place in the hand (palm frame), not when
        # the arm lags the plan
        palm_pos, palm_quat = self.sticks(p)
        grip_err = jnp.linalg.norm(palm_pos - self._at(tasks.stick_pos_palm, task, t), axis=-1)
        grip_rot = axis_angle(palm_quat, self._at(tasks.stick_quat_palm, task, t))
        lost = jnp.any(grip_err > c.lost_grip_distance) | jnp.any(grip_rot > c.lost_grip_angle)
        if c.object_lost_distance is not None:
            lost = lost | (obj_err > c.object_lost_distance)
        return {**terms, "r_hand": terms["reward/hand"], "r_chop": terms["reward/chop_pos"] + terms["reward/chop_rot"],
                "r_obj": terms["reward/obj_pos"] + terms["reward/obj_rot"], "r_contact": terms["reward/contact"],
                "object_error": obj_err, "stick_pos_error": errors["chop_pos"], "grip_error": jnp.sum(grip_err), "lost": lost.astype(jnp.float32),
                "_d": d}

    def reward(self, terms: dict[str, jax.Array]) -> jax.Array:
        """The step's reward from its terms (``reward/k`` = −scale_k·error_k): "product"
        exp(Σ_k reward/k) (the paper's), or "terms" the mean over k of exp(reward/k)."""
        logs = [terms[f"reward/{k}"] for k in REWARD_SCALES]
        if self.config.reward_form == "terms":
            return sum(jnp.exp(v) for v in logs) / len(logs)
        return jnp.exp(sum(logs))

    def _observe(self, p, tasks: Tasks, task: jax.Array, t: jax.Array, d: jax.Array, delta: jax.Array,
                 offset: jax.Array) -> jax.Array:
        c = self.config
        q = p.qpos[self.base.joint_qadr]
        q_ref = jnp.concatenate([self._at(tasks.arm_q, task, t), self._at(tasks.q_hand_ref, task, t)])
        parts = [q - q_ref, p.qvel[self.base.joint_dofadr] * 0.1]
        for body in (*STICK_NAMES, self.object_name):
            for k in ("pos", "quat", "linvel", "angvel"):
                parts.append(self.base.sensor(p, f"{body}_{k}"))
        parts.append(tasks.shape[task])
        parts.append(d * 100.0)
        parts.append(self.touch(p) * c.touch_scale)
        parts.append(jnp.stack([self.base.sensor(p, f"{s}_tip_touch")[0] for s in STICK_NAMES]) * c.touch_scale)
        # the plan ahead, in the palm frame
        palm_pos, palm_rot = self.palm_pose(p)
        palm_quat_inv = quat_conj(mat_to_quat(palm_rot))
        future = t + c.lookahead_stride * (1 + jnp.arange(c.lookahead_frames))
        sp, sq = self._at(tasks.stick_pos, task, future), self._at(tasks.stick_quat, task, future)  # (K, 2, ·)
        op, oq = self._at(tasks.object_pos, task, future), self.object_ref_quat(tasks, task, future, offset)
        parts.append(((sp - palm_pos) @ palm_rot).reshape(-1))
        parts.append(quat_mul(jnp.broadcast_to(palm_quat_inv, sq.shape), sq).reshape(-1))
        parts.append(((op - palm_pos) @ palm_rot).reshape(-1))
        parts.append(quat_mul(jnp.broadcast_to(palm_quat_inv, oq.shape), oq).reshape(-1))
        parts.append((self._at(tasks.q_hand_ref, task, future) - p.qpos[self.base.hand_qadr]).reshape(-1))
        parts.append((self._at(tasks.arm_q, task, future) - p.qpos[self.arm_qadr]).reshape(-1))
        parts.append(delta / self._action[0])
        parts.append(jax.nn.one_hot(self._at(tasks.phase, task, t), len(PHASES)))
        parts.append(jnp.reshape(t / tasks.n_steps[task], (1,)))
        return jnp.concatenate(parts).astype(jnp.float32)

    def ctrl(self, delta: jax.Array, tasks: Tasks, task: jax.Array, t: jax.Array) -> jax.Array:
        """PD targets (nu,) rad at step t: the arm's planned targets (plus the arm part of δq),
        the hand's pressed pose plus the drive plus the hand part of δq (plus the closing action
        times the closing direction), clipped to the ranges."""
        h = self.n_hand
        arm = self._at(tasks.arm_target, task, t) + (delta[h:h + 7] if self.arm_actions else 0.0)
        target = tasks.ctrl_base.at[self.arm_actuators].set(arm)
        hand = self._at(tasks.drive, task, t) + delta[:h]
        if self.close_actions:
            hand = hand + delta[-1] * tasks.close_direction
        target = target.at[self.hand_actuators].add(hand)
        return jnp.clip(target, self.base.ctrl_lo, self.base.ctrl_hi)

    def planned_qpos(self, tasks: Tasks, task: jax.Array, t: jax.Array) -> jax.Array:
        """(nq,) the plan's state at step t: arm, hand reference, both sticks and the object."""
        q = tasks.base_qpos.at[self.arm_qadr].set(self._at(tasks.arm_q, task, t))
        q = q.at[self.base.hand_qadr].set(self._at(tasks.q_hand_ref, task, t))
        sp, sq = self._at(tasks.stick_pos, task, t), self._at(tasks.stick_quat, task, t)
        for i, a in enumerate(self.stick_qadr):
            q = q.at[a:a + 3].set(sp[i]).at[a + 3:a + 7].set(sq[i])
        a = self.object_qadr
        return q.at[a:a + 3].set(self._at(tasks.object_pos, task, t)).at[a + 3:a + 7].set(self._at(tasks.object_quat, task, t))

    def planned_qvel(self, tasks: Tasks, task: jax.Array, t: jax.Array) -> jax.Array:
        """(nv,) the plan's velocities at step t (arm, hand, both sticks, object; 0 elsewhere)."""
        v = jnp.zeros(self.mj_model.nv, jnp.float32)
        v = v.at[self.arm_dofadr].set(self._at(tasks.arm_vel, task, t))
        v = v.at[self.hand_dofadr].set(self._at(tasks.hand_vel, task, t))
        sv = self._at(tasks.stick_vel, task, t)
        for i, a in enumerate(self.stick_dofadr):
            v = v.at[a:a + 6].set(sv[i])
        return v.at[self.object_dofadr:self.object_dofadr + 6].set(self._at(tasks.object_vel, task, t))

    # ------------------------------------------------------------------ env API
    def reset(self, key: jax.Array, tasks: Tasks, start: jax.Array | None = None,
              params: PhysicsParams | None = None) -> State:
        """Start ``start`` of the bank (uniform if None): its task at its time, from the plan's
        state, moving as planned (reference state initialization). Pure; vmap over keys."""
        if start is None:
            start = jax.random.randint(key, (), 0, tasks.start_task.shape[0])
        task = tasks.start_task[start]
        t = tasks.start_t[start]
        qpos, qvel = self.planned_qpos(tasks, task, t), self.planned_qvel(tasks, task, t)
        offset = jnp.asarray(IDENTITY_QUAT, jnp.float32)  # the plan's own state is as planned
        if tasks.sim_qpos is not None:  # a simulated start: t is a multiple of the stride (draw_starts)
            stride = self.config.simulated_stride
            k = jnp.clip(t // stride, 0, tasks.sim_qpos.shape[1] - 1)
            use = tasks.start_sim[start] > 0
            qpos = jnp.where(use, tasks.sim_qpos[task, k], qpos)
            qvel = jnp.where(use, tasks.sim_qvel[task, k], qvel)
            if self.config.object_rot_reference == "grasp":  # past the grasp: the offset of the first kept state from it on
                t_g = self.grasp_step(tasks, task)
                k_g = jnp.clip((t_g + stride - 1) // stride, 0, tasks.sim_qpos.shape[1] - 1)
                a = self.object_qadr
                grasped = self.grasped_offset(tasks, task, k_g * stride, tasks.sim_qpos[task, k_g, a + 3:a + 7])
                offset = jnp.where(use & (t_g >= 0) & (t > t_g), grasped, offset)
        return self._start(tasks, task, t, start, qpos, qvel, params, offset)

    def reset_to(self, tasks: Tasks, task: jax.Array, qpos: jax.Array, qvel: jax.Array,
                 params: PhysicsParams | None = None) -> State:
        """Task ``task`` from its first step with the physics at ``qpos`` (nq,), ``qvel`` (nv,)
        (a simulated state, e.g. where the previous relocation of a sequence ended). Pure."""
        return self._start(tasks, task, jnp.zeros((), jnp.int32), task, qpos, qvel, params,
                           jnp.asarray(IDENTITY_QUAT, jnp.float32))

    def _start(self, tasks: Tasks, task: jax.Array, t: jax.Array, start: jax.Array, qpos: jax.Array, qvel: jax.Array,
               params: PhysicsParams | None, offset: jax.Array) -> State:
        delta = jnp.zeros(self.action_size)
        physics = self.base.backend.init(qpos, qvel, self.ctrl(delta, tasks, task, t), params)
        offset = self.latch_offset(physics, tasks, task, t, offset)
        terms = self._terms(physics, tasks, task, t, offset)
        d = terms.pop("_d")
        zero = jnp.zeros(())
        return State(pipeline_state=physics, obs=self._observe(physics, tasks, task, t, d, delta, offset), reward=zero,
                     done=zero, metrics={k: zero for k in terms} | {"unstable": zero},
                     info={"t": t, "t0": t, "task": task, "maneuver": start, "truncation": zero, "delta": delta,
                           "object_offset": offset})

    def step(self, state: State, action: jax.Array, tasks: Tasks, params: PhysicsParams | None = None) -> State:
        task, t = state.info["task"], state.info["t"] + 1
        delta = self.filtered_delta(action, state.info["delta"])
        physics, ok = self.base.guarded_step(state.pipeline_state, self.ctrl(delta, tasks, task, t), params)
        offset = self.latch_offset(physics, tasks, task, t, state.info["object_offset"])
        terms = self._terms(physics, tasks, task, t, offset)
        d = terms.pop("_d")
        reward = jnp.where(ok, self.reward(terms), 0.0)
        failed = jnp.logical_not(ok) | (terms["lost"] > 0)
        ended = (t - state.info["t0"] >= tasks.episode_len) | (t >= tasks.n_steps[task] - 1)
        truncated = ended & jnp.logical_not(failed)
        metrics = {**state.metrics, **terms, "unstable": jnp.logical_not(ok).astype(jnp.float32)}
        return state.replace(
            pipeline_state=physics, obs=self._observe(physics, tasks, task, t, d, delta, offset), reward=reward,
            done=(failed | truncated).astype(jnp.float32), metrics=metrics,
            info={**state.info, "t": t, "truncation": truncated.astype(jnp.float32), "delta": delta,
                  "object_offset": offset})

    @property
    def observation_size(self) -> int:
        if not hasattr(self, "_obs_size"):
            tasks = jax.eval_shape(lambda: placeholder_tasks(self))
            obs = jax.eval_shape(lambda tk: self.reset(jax.random.key(0), tk, 0).obs, tasks)
            self._obs_size = int(obs.shape[-1])
        return self._obs_size


# ---------------------------------------------------------------------------------- host side
def placeholder_tasks(env: RelocationEnv, n: int = 1, length: int = 8) -> Tasks:
    """Zeros of the right shapes (for shapes and tests)."""
    m, f, h, s = env.mj_model, env.n_fingers, env.n_hand, env.config.n_starts
    z = jnp.zeros
    return Tasks(arm_q=z((n, length, 7)), arm_target=z((n, length, 7)), arm_vel=z((n, length, 7)),
                 stick_pos=z((n, length, 2, 3)), stick_quat=z((n, length, 2, 4)).at[..., 0].set(1.0),
                 object_pos=z((n, length, 3)), object_quat=z((n, length, 4)).at[..., 0].set(1.0),
                 stick_vel=z((n, length, 2, 6)), object_vel=z((n, length, 6)), stick_pos_palm=z((n, length, 2, 3)),
                 stick_quat_palm=z((n, length, 2, 4)).at[..., 0].set(1.0), phase=z((n, length), jnp.int32),
                 q_hand_ref=z((n, length, h)), hand_vel=z((n, length, h)), drive=z((n, length, h)), n_steps=jnp.full((n,), length, jnp.int32),
                 goal=z((n, 3)), rest_z=z((n,)), shape=z((n, 6)), base_qpos=jnp.asarray(m.qpos0, jnp.float32),
                 ctrl_base=z((m.nu,)), contact_local=z((f, 3)), contact_stick=z((f,), jnp.int32),
                 contact_mask=z((f,)), start_task=z((s,), jnp.int32), start_t=z((s,), jnp.int32),
                 episode_len=jnp.asarray(env.config.episode_steps, jnp.int32), close_direction=z((h,)))


def make_relocation_grip(env: RelocationEnv, style, q_hand: np.ndarray, contact_points_palm: np.ndarray,
                         dq_dphi: np.ndarray, direction: np.ndarray, phi_scale: float) -> RelocationGrip:
    """Host-side: settle the IK grip in the relocation scene with the arm at the planner's start
    pose (``scene.keyframe.ARM_KEYFRAME``) and read where the sticks sit in the palm."""
    from mjx_chop.control.tracking import contact_targets, settle_grip
    from mjx_chop.scene.keyframe import ARM_KEYFRAME

    qpos, ctrl = settle_grip(env, style, q_hand, np.asarray(ARM_KEYFRAME), env.config.press)
    d = mujoco.MjData(env.mj_model)
    d.qpos[:] = qpos
    mujoco.mj_forward(env.mj_model, d)
    pos = np.stack([d.sensor(f"{s}_pos").data.copy() for s in STICK_NAMES])
    quat = np.stack([d.sensor(f"{s}_quat").data.copy() for s in STICK_NAMES])
    if not np.all(np.isfinite(pos)) or np.max(np.linalg.norm(pos - np.stack([env.layout.centre(k) for k in range(2)]), axis=1)) > 0.02:
        raise ConfigError("the grip dropped a stick while settling in the relocation scene; "
                          f"stick centres in the palm {pos.round(4).tolist()} m")
    local, stick, mask = contact_targets(env, style, contact_points_palm)
    return RelocationGrip(qpos=qpos, ctrl=ctrl, stick_pos_palm=pos, stick_quat_palm=quat, contact_local=local,
                          contact_stick=stick, contact_mask=mask, dq_dphi=np.asarray(dq_dphi),
                          direction=np.asarray(direction), phi_scale=float(phi_scale))


class GripCheck(NamedTuple):
    """How a settled grip holds its sticks (native MuJoCo, after ``hold_steps`` more steps):
    ``held`` both stick centres within 2 cm of the layout's in the palm, ``realized`` style
    contacts made by the finger on its own stick, ``wrong_stick`` touching fingers that touch the
    other stick, ``stick_overlap_m`` the deepest stick–stick penetration (≥ 0), ``tip_gap_m`` the
    distance of the two tips' centres."""

    held: bool
    realized: int
    wrong_stick: int
    stick_overlap_m: float
    tip_gap_m: float

    def rank(self, n_touching: int) -> tuple:
        """Sort key, smaller is better: every contact made on its own stick, the sticks not
        pressed into each other (≤ 1 mm), then the smallest tip gap (the planner's φ = 0: an
        object wider than it is grasped by closing back towards the rest, which the hand's
        drive can do; a narrower one needs the tips closed past the rest)."""
        return (not self.held, n_touching - self.realized + self.wrong_stick, self.stick_overlap_m > 1e-3, self.tip_gap_m)


def check_settled_grip(env: HandTaskEnv, style, qpos: np.ndarray, ctrl: np.ndarray, hold_steps: int = 100) -> GripCheck:
    """``GripCheck`` of the grip ``qpos`` (nq,) held with targets ``ctrl`` (nu,) for
    ``hold_steps`` control steps."""
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    d.ctrl[:] = ctrl
    mujoco.mj_forward(m, d)
    for _ in range(hold_steps * int(round(env.config.scene.ctrl_dt / m.opt.timestep))):
        mujoco.mj_step(m, d)
    sticks = [m.geom(f"{s}_capsule").id for s in STICK_NAMES]
    tips = {m.geom(f"{f}_distal_capsule").id: i for i, f in enumerate(env.info.hand.finger_names)}
    touching = np.zeros((len(tips), 2), bool)
    overlap = 0.0
    for c in d.contact[:d.ncon]:
        pair = (int(c.geom1), int(c.geom2))
        if set(pair) == set(sticks):
            overlap = max(overlap, -float(c.dist))
        for g, other in (pair, pair[::-1]):
            if g in tips and other in sticks:
                touching[tips[g], sticks.index(other)] = True
    contacts = np.asarray(style.contacts)
    own = [(f, c - 1) for f, c in enumerate(contacts) if c > 0]
    ends = []
    for s in STICK_NAMES:
        a = int(m.jnt_qposadr[m.joint(f"{s}_free").id])
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, d.qpos[a + 3:a + 7])
        ends.append(d.qpos[a:a + 3] + env.config.scene.stick_half_length * rot.reshape(3, 3)[:, 0])
    palm = np.stack([d.sensor(f"{s}_pos").data for s in STICK_NAMES])
    layout = np.stack([env.layout.centre(k) for k in range(2)])
    held = bool(np.all(np.isfinite(palm)) and np.max(np.linalg.norm(palm - layout, axis=1)) < 0.02)
    return GripCheck(held=held, realized=int(sum(touching[f, k] for f, k in own)), wrong_stick=int(sum(touching[f, 1 - k] for f, k in own)),
                     stick_overlap_m=overlap, tip_gap_m=float(np.linalg.norm(ends[0] - ends[1])))


def full_state(m: mujoco.MjModel, qpos: np.ndarray, ctrl: np.ndarray, qvel: np.ndarray | None = None) -> np.ndarray:
    """The full physics state (``mjSTATE_FULLPHYSICS``, what ``mujoco.rollout`` starts from) at
    ``qpos`` (nq,) with targets ``ctrl`` (nu,), at rest or moving at ``qvel`` (nv,)."""
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    if qvel is not None:
        d.qvel[:] = qvel
    d.ctrl[:] = ctrl
    mujoco.mj_forward(m, d)
    state = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state, spec)
    return state


def hold_offsets(env: HandTaskEnv, qpos: np.ndarray, ctrl: np.ndarray, offsets: np.ndarray, ramp_steps: int = 40,
                 hold_steps: int = 60) -> np.ndarray:
    """Final qpos (K, nq) of the grip ``qpos`` (nq,) when the hand's targets ramp from ``ctrl``
    (nu,) to ``ctrl + offset`` (offsets (K, n_hand) rad, clipped to the action range) over
    ``ramp_steps`` control steps and hold ``hold_steps`` (native MuJoCo, ``mujoco.rollout``)."""
    from mujoco import rollout

    m = env.mj_model
    bound = env.config.action_limit * env.config.action_scale
    nsub = int(round(env.config.scene.ctrl_dt / m.opt.timestep))
    steps = (ramp_steps + hold_steps) * nsub
    ramp = np.minimum(np.arange(1, steps + 1) / (ramp_steps * nsub), 1.0)
    u = np.repeat(np.asarray(ctrl, np.float64)[None, None], len(offsets), 0).repeat(steps, 1)
    u[:, :, np.asarray(env.hand_actuators)] += ramp[None, :, None] * np.clip(offsets, -bound, bound)[:, None]
    start = full_state(m, qpos, ctrl)
    state, _ = rollout.rollout(m, [mujoco.MjData(m) for _ in range(2)], start[None], u)
    return state[:, -1, 1:1 + m.nq]


def stick_tips(env: HandTaskEnv, qpos: np.ndarray) -> np.ndarray:
    """(..., 2, 3) m: both sticks' tips (world) in qpos (..., nq)."""
    out = []
    for name in STICK_NAMES:
        a = int(env.mj_model.jnt_qposadr[env.mj_model.joint(f"{name}_free").id])
        out.append(_tips(qpos[..., a:a + 3], qpos[..., a + 3:a + 7], env.config.scene.stick_half_length))
    return np.stack(out, axis=-2)


def planned_tips(env: HandTaskEnv, tasks: Tasks) -> np.ndarray:
    """(N, L, 2, 3) m: both sticks' planned tips (world) of every task's reference."""
    return _tips(np.asarray(tasks.stick_pos, np.float64), np.asarray(tasks.stick_quat, np.float64),
                 env.config.scene.stick_half_length)


def _tips(pos: np.ndarray, quat: np.ndarray, half_length: float) -> np.ndarray:
    """(..., 3) m: the tip (centre + half length along the local x axis) of sticks at centre
    ``pos`` (..., 3) with orientation ``quat`` (..., 4) (w, x, y, z)."""
    w, x, y, z = (quat[..., i] for i in range(4))
    axis = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], axis=-1)
    return pos + half_length * axis


def search_drive_direction(env: HandTaskEnv, qpos: np.ndarray, ctrl: np.ndarray, opening_m: float = 0.03,
                           search=None, progress: bool = False) -> np.ndarray:
    """The hand's target offset v (n_hand,) rad that opens the settled grip's tips by
    ``opening_m`` with the lower tip kept in place: the cross-entropy method
    (``control.opening.cross_entropy_maximize``, ``search`` an ``OpeningSearch``) on the held
    targets (``hold_offsets``), score −(|gap increase − opening_m| + lower-tip displacement), m.
    The maneuvers' search (``search_opening``) is scored on tracking open-close maneuvers under arm
    motion; on grips whose tips touch it found nothing better than a still hand."""
    from mjx_chop.control.opening import OpeningSearch, cross_entropy_maximize

    search = search or OpeningSearch(iterations=10, population=32, elite=6, init_std=0.05)
    rest = stick_tips(env, hold_offsets(env, qpos, ctrl, np.zeros((1, env.n_hand))))[0]
    gap_rest = np.linalg.norm(rest[0] - rest[1])

    def score(v: np.ndarray) -> np.ndarray:
        tips = stick_tips(env, hold_offsets(env, qpos, ctrl, v.reshape(-1, v.shape[-1]))).reshape(v.shape[:2] + (2, 3))
        err = np.abs(np.linalg.norm(tips[..., 0, :] - tips[..., 1, :], axis=-1) - gap_rest - opening_m)
        err = err + np.linalg.norm(tips[..., 1, :] - rest[1], axis=-1)
        return -np.where(np.isfinite(err), err, 1.0)

    bound = env.config.action_limit * env.config.action_scale
    best, _, _, _ = cross_entropy_maximize(score, 1, env.n_hand, bound, search,
                                           "drive direction (−m)" if progress else None)
    return best[0]


def search_close_direction(env: HandTaskEnv, qpos: np.ndarray, ctrl: np.ndarray, direction: np.ndarray, scale: float,
                           closing_m: float, search=None, progress: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The hand's target change w (n_hand,) rad that closes the sticks opened by the drive
    ``scale``·``direction`` (targets ramped over 0.6 s, held 0.2 s) by ``closing_m`` in 0.2 s with
    the lower tip kept in place: cross-entropy search as ``search_drive_direction``, score
    −(|gap decrease − closing_m| + lower-tip displacement), m. Returns w and the hand's settled
    displacement (n_hand,) rad from the opened pose that w makes (``RelocationGrip.close_dq``)."""
    from mujoco import rollout

    from mjx_chop.control.opening import OpeningSearch, cross_entropy_maximize

    search = search or OpeningSearch(iterations=16, population=32, elite=6, init_std=0.05)
    m = env.mj_model
    hand = np.asarray(env.hand_actuators)
    bound = env.config.action_limit * env.config.action_scale
    nsub = int(round(env.config.scene.ctrl_dt / m.opt.timestep))
    opened = np.clip(scale * np.asarray(direction), -bound, bound)
    ramp_open = np.minimum(np.arange(1, 80 * nsub + 1) / (60 * nsub), 1.0)
    u = np.repeat(np.asarray(ctrl, np.float64)[None], len(ramp_open), 0)
    u[:, hand] += ramp_open[:, None] * opened[None]
    start = full_state(m, qpos, ctrl)
    datas = [mujoco.MjData(m) for _ in range(2)]
    state, _ = rollout.rollout(m, datas, start[None], u[None])
    open_state = state[0, -1]
    open_tips = stick_tips(env, open_state[1:1 + m.nq])
    want_gap = np.linalg.norm(open_tips[0] - open_tips[1]) - closing_m
    ramp = np.minimum(np.arange(1, 60 * nsub + 1) / (20 * nsub), 1.0)

    def closed(flat: np.ndarray) -> np.ndarray:
        uu = np.repeat(np.asarray(ctrl, np.float64)[None, None], len(flat), 0).repeat(len(ramp), 1)
        uu[:, :, hand] += np.clip(opened[None, None] + ramp[None, :, None] * flat[:, None], -bound, bound)
        st, _ = rollout.rollout(m, datas, open_state[None], uu)
        return st[:, -1, 1:1 + m.nq]

    def score(w: np.ndarray) -> np.ndarray:
        tips = stick_tips(env, closed(w.reshape(-1, w.shape[-1])))
        err = np.abs(np.linalg.norm(tips[:, 0] - tips[:, 1], axis=-1) - want_gap) + np.linalg.norm(tips[:, 1] - open_tips[1], axis=-1)
        return -np.where(np.isfinite(err), err, 1.0).reshape(w.shape[:2])

    best, _, _, _ = cross_entropy_maximize(score, 1, env.n_hand, 2 * bound, search,
                                           "closing direction (−m)" if progress else None)
    hand_q = np.asarray(env.base.hand_qadr)
    return best[0], closed(best[:1])[0, hand_q] - open_state[1:1 + m.nq][hand_q]


class ClosingRefinement(NamedTuple):
    """What ``refine_close_direction`` found: the closing direction w (n_hand,) rad, the hand's
    displacement (n_hand,) rad one unit of it makes in the tasks (``RelocationGrip.close_dq``),
    and the score's parts before (the given w) and after: median tip gap (m) and object error (m)
    at the end of the horizon, and the mean score (−m)."""

    close_direction: np.ndarray
    close_dq: np.ndarray
    record: dict


class GraspWindow(NamedTuple):
    """Each planned task's grasp, ready to replay with another closing direction (host side):
    ``start_qpos`` (N, nq), ``start_qvel`` (N, nv) the open-loop play's state at t = g0 − 1 (g0
    the grasp's first step); over the window t = g0 … g0 + H − 1: ``base`` (N, H, nu) the targets
    without the hand's drive (arm servos as planned, hand at the pressed grip), ``opening``
    (N, H, n_hand) and ``closing`` (N, H) the drive's parts (``drive_parts``); ``want_gap`` (N,) m
    the plan's tip gap, ``want_object`` (N, 3) m its object and ``want_tips`` (N, 2, 3) m its
    stick tips at the window's end; ``carry_step`` (N,) the window's step where the carry starts."""

    start_qpos: np.ndarray
    start_qvel: np.ndarray
    base: np.ndarray
    opening: np.ndarray
    closing: np.ndarray
    want_gap: np.ndarray
    want_object: np.ndarray
    carry_step: np.ndarray
    want_tips: np.ndarray


def grasp_window(env: RelocationEnv, grip: RelocationGrip, plans: dict[str, np.ndarray], gap0: float,
                 gap_per_rad: float, horizon: int) -> GraspWindow:
    """The ``GraspWindow`` of every plan (leading N): the plan played open loop in physics from
    t = 0 up to its grasp, then its targets over ``horizon`` control steps. ``gap0``,
    ``gap_per_rad``: the planner's tip geometry (gap = gap0 + φ·gap_per_rad)."""
    c = env.config
    tasks = make_tasks(env, grip, plans, jax.random.key(0))
    phase = np.asarray(tasks.phase)
    grasp_start = np.argmax(phase == PHASES.index("grasp"), axis=1)
    if np.any(grasp_start < 2) or np.any(grasp_start + horizon > phase.shape[1]):
        raise ConfigError(f"every plan needs an approach and {horizon} steps after its grasp starts "
                          f"(grasps start at steps {grasp_start.tolist()} of {phase.shape[1]})")
    played = jax.jit(lambda tk: play_tasks(env, tk, None, int(np.max(grasp_start))))(tasks)
    n = tasks.n_tasks
    rows = np.arange(n)
    window = grasp_start[:, None] + np.arange(horizon)[None]  # (N, H) control steps
    phi = np.asarray(plans["phi"], np.float64)
    phi = np.concatenate([phi, np.repeat(phi[:, -1:], horizon + c.drive_lead_steps, axis=1)], axis=1)
    opening, closing = drive_parts(grip, led_openings(phi, c.drive_lead_steps))
    if closing is None:
        raise ConfigError("the grip has no closing direction (search_close_direction) to replay")
    base = np.repeat(np.asarray(grip.ctrl, np.float64)[None, None], n, 0).repeat(horizon, 1)
    base[..., np.asarray(env.arm_actuators)] = np.asarray(tasks.arm_target)[rows[:, None], window]
    carry_start = np.argmax(phase == PHASES.index("relocate"), axis=1)
    # played step j holds t = j + 1: index g0 − 2 is t = g0 − 1, from which the targets of t = g0 on play
    return GraspWindow(np.asarray(played["qpos"], np.float64)[grasp_start - 2, rows],
                       np.asarray(played["qvel"], np.float64)[grasp_start - 2, rows], base,
                       opening[rows[:, None], window], closing[rows[:, None], window],
                       gap0 + gap_per_rad * phi[rows, window[:, -1]],
                       np.asarray(tasks.object_pos, np.float64)[rows, window[:, -1]],
                       np.clip(carry_start - grasp_start, 0, horizon - 1),
                       planned_tips(env, tasks)[rows, window[:, -1]])


def window_controls(env: HandTaskEnv, win: GraspWindow, w: np.ndarray) -> np.ndarray:
    """(P, N, H, nu) the targets of every task's grasp window with closing directions ``w``
    (P, n_hand): what ``RelocationEnv.ctrl`` sets at zero action with w as the grip's."""
    u = np.repeat(win.base[None], len(w), 0)
    u[..., np.asarray(env.hand_actuators)] += drive_offsets(env, win.opening[None], win.closing[None],
                                                            np.asarray(w)[:, None, None, :])
    m = env.mj_model
    return np.clip(u, m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1])


CLOSING_TARGETS = ("tips", "gap")
CLOSING_ERROR_CAP = 0.2  # m: a task's closing error at most (a lost stick scores it)


def closing_errors(tips: np.ndarray, obj: np.ndarray, win: GraspWindow) -> dict[str, np.ndarray]:
    """The parts of the closing error of sticks with tips ``tips`` (..., N, 2, 3) m and the object
    at ``obj`` (..., N, 3) m against the plan at ``win``'s end: ``gap`` (..., N) the tip gap (m),
    ``gap_error`` |gap − the plan's|, ``object`` ‖object − the plan's object‖ and
    ``tips_about_object`` the mean over both sticks of ‖(tip − object) − (the plan's tip − the
    plan's object)‖ (m)."""
    gap = np.linalg.norm(tips[..., 0, :] - tips[..., 1, :], axis=-1)
    rel = (tips - obj[..., None, :]) - (win.want_tips - win.want_object[:, None])
    return {"gap": gap, "gap_error": np.abs(gap - win.want_gap), "object": np.linalg.norm(obj - win.want_object, axis=-1),
            "tips_about_object": np.linalg.norm(rel, axis=-1).mean(-1)}


def closing_score(errors: dict[str, np.ndarray], target: str) -> np.ndarray:
    """Per task (m, capped at ``CLOSING_ERROR_CAP``, non-finite → the cap): the object's error plus
    the sticks' (``target`` "tips": ``tips_about_object``; "gap": ``gap_error``)."""
    err = errors["object"] + errors["tips_about_object" if target == "tips" else "gap_error"]
    return np.where(np.isfinite(err), np.minimum(err, CLOSING_ERROR_CAP), CLOSING_ERROR_CAP)


def refine_close_direction(env: RelocationEnv, grip: RelocationGrip, plans: dict[str, np.ndarray], gap0: float,
                           gap_per_rad: float, horizon: int = 60, search=None, progress: bool = False,
                           target: str = "tips") -> ClosingRefinement:
    """The closing direction w searched where the relocation uses it: each planned task's grasp
    window (``grasp_window``: the open-loop play's state at its grasp, object between the opened
    sticks, arm at the grasp pose; then ``horizon`` control steps of the plan's own targets, the
    closing and the start of the carry) replayed with the drive's closing part along w (native
    MuJoCo, ``mujoco.rollout``). Score per task, m (capped at 0.2; a lost stick scores the cap), at
    the window's end: ``target`` "tips": the mean over both sticks of ‖(tip − object) − (the
    plan's tip − the plan's object)‖ + ‖object − the plan's object‖ (the sticks where the plan
    has them around the object); "gap": |tip gap − the plan's gap| + ‖object − the plan's
    object‖ (blind to a pair that closes beside the object). The mean over
    the tasks is maximized by cross-entropy (``search``, an ``OpeningSearch``) from the grip's w.
    ``search_close_direction`` searches from one static grip at the planner's start pose: there
    its w closed the tips to the plan's 22 mm, in the tasks to 30–37 mm (notes of issue 12)."""
    from mujoco import rollout

    from mjx_chop.control.opening import OpeningSearch, cross_entropy_maximize

    if target not in CLOSING_TARGETS:
        raise ConfigError(f"target={target!r} is not allowed; allowed: {', '.join(CLOSING_TARGETS)}")
    search = search or OpeningSearch(iterations=24, population=24, elite=5, init_std=0.05)
    win = grasp_window(env, grip, plans, gap0, gap_per_rad, horizon)
    m = env.mj_model
    nsub = int(round(env.config.scene.ctrl_dt / m.opt.timestep))
    n = len(win.want_gap)
    rows = np.arange(n)
    starts = np.stack([full_state(m, q, win.base[k, 0], qvel=v) for k, (q, v) in enumerate(zip(win.start_qpos, win.start_qvel))])
    datas = [mujoco.MjData(m) for _ in range(2)]

    def play(w: np.ndarray) -> np.ndarray:  # (P, n_hand) → qpos (P, N, H, nq) after each control step
        u = window_controls(env, win, w).repeat(nsub, axis=2).reshape(len(w) * n, horizon * nsub, m.nu)
        st, _ = rollout.rollout(m, datas, np.tile(starts, (len(w), 1)), u)
        return st[:, nsub - 1::nsub, 1:1 + m.nq].reshape(len(w), n, horizon, m.nq)

    def parts(q_end: np.ndarray) -> dict[str, np.ndarray]:
        return closing_errors(stick_tips(env, q_end), q_end[..., env.object_qadr:env.object_qadr + 3], win)

    def task_scores(q_end: np.ndarray) -> np.ndarray:
        return closing_score(parts(q_end), target)

    def score(w: np.ndarray) -> np.ndarray:
        return -task_scores(play(w.reshape(-1, w.shape[-1]))[:, :, -1]).mean(axis=1).reshape(w.shape[:2])

    w0 = np.asarray(grip.close_direction, np.float64)
    bound = env.config.action_limit * env.config.action_scale
    best, _, _, _ = cross_entropy_maximize(lambda v: score(v + w0), 1, env.n_hand, 2 * bound, search,
                                           "closing in the tasks (−m)" if progress else None)
    w = best[0] + w0
    record: dict = {"tasks": n, "horizon_steps": horizon, "target": target,
                    "plan_tip_gap_m": float(np.median(win.want_gap))}
    for name, direction in (("before", w0), ("after", w)):
        q = play(direction[None])[0]
        err = parts(q[:, -1])
        gap = err["gap"]
        record[name] = {"score_m": float(-task_scores(q[:, -1]).mean()), "median_tip_gap_m": float(np.median(gap)),
                        "median_object_error_m": float(np.median(err["object"])),
                        "median_tips_about_object_error_m": float(np.median(err["tips_about_object"]))}
    # the hand's motion from the opened grip to where the closing drive is full (c = 1), over the
    # tasks whose tips end within 2 cm of the plan's gap
    hand_q = np.asarray(env.base.hand_qadr)
    held = np.isfinite(gap) & (np.abs(gap - win.want_gap) < 0.02)
    moved = q[rows, win.carry_step][:, hand_q] - win.start_qpos[:, hand_q]
    close_dq = np.median(moved[held], axis=0) if held.any() else (
        np.zeros(env.n_hand) if grip.close_dq is None else np.asarray(grip.close_dq))
    record["close_dq_tasks"] = int(held.sum())
    return ClosingRefinement(w, close_dq, record)


class DriveDoesNotOpen(ConfigError):
    """The grip's measured drive does not open its sticks (``calibrate_drive_scale``): the
    relocation cannot use that grip."""


def calibrate_drive_scale(env: HandTaskEnv, qpos: np.ndarray, ctrl: np.ndarray, direction: np.ndarray, gap0: float,
                          gap_per_rad: float, scales: np.ndarray = np.linspace(0.0, 3.0, 13)
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The opening the hand's drive s·v produces, measured (``hold_offsets``): φ = (tip gap −
    gap0)/gap_per_rad (the planner's geometry). Returns (φ (K,) rad, s (K,)) on the monotone
    branch from s = 0 up to the first s whose opening does not grow or whose sticks leave the
    hand (> 2 cm), extended below φ = 0 by the first segment's slope (closing past the rest is not
    measured), and dq/dφ (n_hand,) rad/rad, the hand's settled motion along that branch (least
    squares through the rest)."""
    hand = np.asarray(env.base.hand_qadr)
    q = hold_offsets(env, qpos, ctrl, np.asarray(scales)[:, None] * np.asarray(direction)[None])
    tips = stick_tips(env, q)
    phi = (np.linalg.norm(tips[:, 0] - tips[:, 1], axis=-1) - gap0) / gap_per_rad
    centres = np.stack([q[:, a:a + 3] - qpos[a:a + 3] for a in
                        (int(env.mj_model.jnt_qposadr[env.mj_model.joint(f"{n}_free").id]) for n in STICK_NAMES)])
    held = np.max(np.linalg.norm(centres, axis=-1), axis=0) < 0.02
    keep = 1
    while keep < len(scales) and held[keep] and np.isfinite(phi[keep]) and phi[keep] > phi[keep - 1] + 1e-4:
        keep += 1
    if keep < 2:
        raise DriveDoesNotOpen(f"the hand's drive does not open the sticks (φ at s = {np.round(scales[:3], 2).tolist()}: "
                          f"{np.round(phi[:3], 4).tolist()} rad); the grip cannot relocate")
    phi, s = phi[:keep] - phi[0], np.asarray(scales, np.float64)[:keep]
    dq = q[:keep, hand] - q[:1, hand]
    dq_dphi = dq.T @ phi / np.sum(phi ** 2)
    slope = (s[1] - s[0]) / (phi[1] - phi[0])
    return np.concatenate([[-1.0], phi]), np.concatenate([[-slope], s]), dq_dphi


def led_openings(phi: np.ndarray, lead_steps: int) -> np.ndarray:
    """(N, L) the openings the hand's drive plays at each step: φ ``lead_steps`` control steps
    ahead (the filter and the servos lag), the last one held."""
    return phi[:, np.minimum(np.arange(phi.shape[1]) + lead_steps, phi.shape[1] - 1)]


def widest_and_closing(grip: RelocationGrip, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, L) the widest φ so far (rad) and the closing drive's coefficient c = (widest − φ)/span
    (≥ 0) of the plans' openings ``phi`` (N, L)."""
    widest = np.maximum.accumulate(phi, axis=1)
    return widest, np.clip((widest - phi) / grip.close_span, 0.0, None)


def drive_parts(grip: RelocationGrip, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """The hand's open-loop drive for openings ``phi`` (N, L) rad, in two parts: the opening
    offsets (N, L, n_hand) rad (along v) and the closing coefficient (N, L) that multiplies the
    closing direction w (None for a grip without one: its drive follows φ back along v)."""
    if grip.drive_phi is None and grip.close_direction is None:
        return phi[..., None] * grip.direction / grip.phi_scale, None  # (the maneuvers' drive, as runs before the tables)
    scale = (lambda f: f / grip.phi_scale) if grip.drive_phi is None else (
        lambda f: np.interp(f, grip.drive_phi, grip.drive_scale))
    if grip.close_direction is None:
        return scale(phi)[..., None] * grip.direction, None
    widest, closing = widest_and_closing(grip, phi)
    return scale(widest)[..., None] * grip.direction, closing


def drive_offsets(env: HandTaskEnv, opening: np.ndarray, closing: np.ndarray | None, w: np.ndarray | None) -> np.ndarray:
    """(…, n_hand) rad: the drive's hand-target offsets, opening + closing·w, clipped to the
    action range (``drive_parts``)."""
    drive = opening if closing is None else opening + closing[..., None] * np.asarray(w)
    bound = env.config.action_limit * env.config.action_scale
    return np.clip(drive, -bound, bound)


def make_tasks(env: RelocationEnv, grip: RelocationGrip, plans: dict[str, np.ndarray], key: jax.Array,
               episode_len: int | None = None) -> Tasks:
    """The bank from planned trajectories (``planner.tasks.save_tasks`` arrays, leading N, all
    with this env's object) and a grip; draws the S starts with ``key``."""
    c = env.config
    kinds = np.asarray(plans["object_kind"])
    if np.any(kinds != KINDS.index(c.object_type)) or not np.allclose(
            np.asarray(plans["object_sizes"])[:, :len(c.object_sizes)], c.object_sizes, atol=1e-6):
        raise ConfigError(f"the plans are for other objects than this scene's {c.object_type} {tuple(c.object_sizes)} m")
    pad = c.lookahead_frames * c.lookahead_stride + c.settle_steps + max(c.drive_lead_steps, 1) + 1
    edge = lambda a: np.concatenate([a, np.repeat(a[:, -1:], pad, axis=1)], axis=1)  # noqa: E731
    arm_q = edge(np.asarray(plans["arm_q"], np.float64))
    dt = c.scene.ctrl_dt
    arm_vel = np.gradient(arm_q, dt, axis=1)
    arm_target = arm_q + env.arm_lag_s * arm_vel
    phi = edge(np.asarray(plans["phi"], np.float64))
    opening, closing = drive_parts(grip, led_openings(phi, c.drive_lead_steps))
    drive = drive_offsets(env, opening, closing, grip.close_direction)
    q_settled = grip.qpos[np.asarray(env.base.hand_qadr)]
    if grip.close_direction is not None and grip.close_dq is not None:
        widest, closing = widest_and_closing(grip, phi)
        q_hand_ref = q_settled + widest[..., None] * grip.dq_dphi + closing[..., None] * grip.close_dq
    else:
        q_hand_ref = q_settled + phi[..., None] * grip.dq_dphi
    hand_vel = np.gradient(q_hand_ref, dt, axis=1)
    stick_pos, stick_quat = edge(np.asarray(plans["stick_pos"])), edge(np.asarray(plans["stick_quat"]))
    object_pos, object_quat = edge(np.asarray(plans["object_pos"])), edge(np.asarray(plans["object_quat"]))
    stick_vel = np.concatenate([np.gradient(stick_pos, dt, axis=1),
                                body_rates(stick_quat.swapaxes(1, 2), dt).swapaxes(1, 2)], axis=-1)
    object_vel = np.concatenate([np.gradient(object_pos, dt, axis=1), body_rates(object_quat, dt)], axis=-1)
    palm_pos, palm_rot = jax.jit(jax.vmap(jax.vmap(arm_forward)))(jnp.asarray(arm_q, jnp.float32))
    palm_pos, palm_rot = np.asarray(palm_pos), np.asarray(palm_rot)
    sp_palm = np.einsum("nlji,nlkj->nlki", palm_rot, stick_pos - palm_pos[:, :, None])
    palm_inv = np.asarray(quat_conj(mat_to_quat(jnp.asarray(palm_rot))))
    sq_palm = np.asarray(quat_mul(jnp.asarray(np.repeat(palm_inv[:, :, None], 2, axis=2)), jnp.asarray(stick_quat)))
    n = len(kinds)
    feats = np.asarray(shape_features(jax.tree.map(lambda a: jnp.broadcast_to(a, (n,) + a.shape), env.shape)))
    f32, i32 = jnp.float32, jnp.int32
    tasks = Tasks(
        arm_q=jnp.asarray(arm_q, f32), arm_target=jnp.asarray(arm_target, f32), arm_vel=jnp.asarray(arm_vel, f32),
        stick_pos=jnp.asarray(stick_pos, f32), stick_quat=jnp.asarray(stick_quat, f32),
        object_pos=jnp.asarray(object_pos, f32), object_quat=jnp.asarray(object_quat, f32),
        stick_vel=jnp.asarray(stick_vel, f32), object_vel=jnp.asarray(object_vel, f32),
        stick_pos_palm=jnp.asarray(sp_palm, f32), stick_quat_palm=jnp.asarray(sq_palm, f32),
        phase=jnp.asarray(edge(plans["phase"]), i32), q_hand_ref=jnp.asarray(q_hand_ref, f32),
        hand_vel=jnp.asarray(hand_vel, f32),
        drive=jnp.asarray(drive, f32), n_steps=jnp.asarray(plans["n_steps"], i32),
        goal=jnp.asarray(plans["target_pos"], f32), rest_z=jnp.full((n,), env.rest_z, f32), shape=jnp.asarray(feats, f32),
        base_qpos=jnp.asarray(grip.qpos, f32), ctrl_base=jnp.asarray(grip.ctrl, f32),
        contact_local=jnp.asarray(grip.contact_local, f32), contact_stick=jnp.asarray(grip.contact_stick, i32),
        contact_mask=jnp.asarray(grip.contact_mask, f32), start_task=jnp.zeros(c.n_starts, i32),
        start_t=jnp.zeros(c.n_starts, i32), episode_len=jnp.asarray(episode_len or c.episode_steps, i32),
        close_direction=jnp.asarray(np.zeros(env.n_hand) if grip.close_direction is None else grip.close_direction, f32))
    return draw_starts(env, tasks, key)


def body_rates(quat: np.ndarray, dt: float) -> np.ndarray:
    """(…, L, 3) body-frame angular velocity (rad/s) of an orientation track (…, L, 4) (forward
    differences, the last step repeated): what a free joint's qvel[3:6] holds."""
    q = jnp.asarray(quat, jnp.float32)
    rel = quat_mul(quat_conj(q[..., :-1, :]), q[..., 1:, :])
    rel = rel * jnp.where(rel[..., :1] < 0, -1.0, 1.0)  # the short way round
    vec = rel[..., 1:]
    norm = jnp.linalg.norm(vec, axis=-1, keepdims=True)
    angle = 2.0 * jnp.arctan2(norm, rel[..., :1])
    w = np.asarray(jnp.where(norm > 1e-9, vec / jnp.maximum(norm, 1e-12) * angle, 2.0 * vec)) / dt
    return np.concatenate([w, w[..., -1:, :]], axis=-2)


def draw_starts(env: RelocationEnv, tasks: Tasks, key: jax.Array) -> Tasks:
    """New S starts: tasks uniform (or drawn with ``tasks.task_logits``); a share
    ``start_at_zero`` at t = 0, the rest uniform over the plan's steps; of those, where the bank
    holds simulated states, a share ``simulated_starts`` from them (t rounded down to a kept
    state). Pure (jittable)."""
    c = env.config
    s = c.n_starts
    k_task, k_t, k_zero, k_sim = jax.random.split(key, 4)
    if tasks.task_logits is None:
        task = jax.random.randint(k_task, (s,), 0, tasks.n_steps.shape[0])
    else:
        task = jax.random.categorical(k_task, tasks.task_logits, shape=(s,))
    t = jnp.floor(jax.random.uniform(k_t, (s,)) * (tasks.n_steps[task] - 1)).astype(jnp.int32)
    t = jnp.where(jax.random.uniform(k_zero, (s,)) < c.start_at_zero, 0, t)
    out = dataclasses.replace(tasks, start_task=task.astype(jnp.int32), start_t=t)
    if tasks.sim_qpos is None:
        return out
    sim = (jax.random.uniform(k_sim, (s,)) < c.simulated_starts) & (t > 0)
    kept = jnp.minimum(t // c.simulated_stride, tasks.sim_qpos.shape[1] - 1) * c.simulated_stride
    return dataclasses.replace(out, start_t=jnp.where(sim, kept, t).astype(jnp.int32), start_sim=sim.astype(jnp.float32))


def with_simulated_states(env: RelocationEnv, tasks: Tasks, played: dict) -> Tasks:
    """The bank with the states of its open-loop play (``play_tasks`` of this bank with no
    policy: ``qpos`` (T, N, nq), ``qvel`` (T, N, nv), step j holding t = j + 1) kept every
    ``simulated_stride`` steps from t = 0 (the plan's first state) up to the longest plan, and its
    starts redrawn."""
    stride = env.config.simulated_stride
    n = tasks.n_tasks
    t0 = jax.vmap(env.reset, in_axes=(None, None, 0))(jax.random.key(0), dataclasses.replace(
        tasks, start_task=jnp.arange(n, dtype=jnp.int32), start_t=jnp.zeros(n, jnp.int32)), jnp.arange(n)).pipeline_state
    last = int(np.max(np.asarray(tasks.n_steps)))
    idx = np.arange(stride, min(last, played["qpos"].shape[0]) + 1, stride) - 1
    qpos = jnp.concatenate([t0.qpos[:, None], jnp.swapaxes(jnp.asarray(played["qpos"])[idx], 0, 1)], axis=1)
    qvel = jnp.concatenate([t0.qvel[:, None], jnp.swapaxes(jnp.asarray(played["qvel"])[idx], 0, 1)], axis=1)
    bank = dataclasses.replace(tasks, sim_qpos=qpos.astype(jnp.float32), sim_qvel=qvel.astype(jnp.float32),
                               start_sim=jnp.zeros(env.config.n_starts, jnp.float32))
    return draw_starts(env, bank, jax.random.key(0))


def with_episode_len(tasks: Tasks, steps: int) -> Tasks:
    return dataclasses.replace(tasks, episode_len=jnp.asarray(steps, jnp.int32))


def curriculum(epoch: int, first_len: int, first_epochs: int, every: int, step: int, longest: int) -> int:
    """Episode length (control steps) at ``epoch``: ``first_len`` for ``first_epochs`` epochs, then
    ``step`` more every ``every`` epochs, at most ``longest`` (paper: 100 for 5000 epochs, then
    +100 every 500)."""
    if epoch < first_epochs:
        return first_len
    return int(min(first_len + step * (1 + (epoch - first_epochs) // every), longest))


# ---------------------------------------------------------------------------------- evaluation
def play_tasks(env: RelocationEnv, tasks: Tasks, policy, steps: int, params: PhysicsParams | None = None,
               initial: tuple[jax.Array, jax.Array] | None = None,
               noise: tuple[jax.Array, jax.Array] | None = None):
    """Every task of the bank from its start (t = 0) for ``steps`` control steps, without resets
    (the physics runs on after a lost grip: the evaluation looks where the object ends).
    ``policy``: obs (N, obs) → action (N, act), or None for the open-loop plan (zero action).
    ``initial``: (qpos (N, nq), qvel (N, nv)) to start from instead of each plan's first state.
    ``noise``: (key, std) adds Gaussian noise of std (action units) to every action of every
    step (the evaluation's perturbed replays); None: none.
    Returns per step (steps, N): object centre (…, 3), speed, reward, done; qpos (steps, N, nq),
    qvel (steps, N, nv); and ``final_qvel`` (N, nv)."""
    n = tasks.n_tasks
    bank = dataclasses.replace(tasks, start_task=jnp.arange(n, dtype=jnp.int32), start_t=jnp.zeros(n, jnp.int32),
                               episode_len=jnp.asarray(10 ** 6, jnp.int32))
    if initial is None:
        start = jax.vmap(env.reset, in_axes=(None, None, 0, None))(jax.random.key(0), bank, jnp.arange(n), params)
    else:
        start = jax.vmap(env.reset_to, in_axes=(None, 0, 0, 0, None))(bank, jnp.arange(n), initial[0], initial[1], params)
    step = jax.vmap(env.step, in_axes=(0, 0, None, None))

    def body(s, key):
        action = jnp.zeros((n, env.action_size)) if policy is None else policy(s.obs)
        if noise is not None:
            action = action + noise[1] * jax.random.normal(key, action.shape)
        nxt = step(s, action, bank, params)
        pos, _, vel = jax.vmap(env.object_world)(nxt.pipeline_state)
        return nxt, (pos, jnp.linalg.norm(vel, axis=-1), nxt.reward, nxt.done, nxt.pipeline_state.qpos,
                     nxt.pipeline_state.qvel)

    keys = None if noise is None else jax.random.split(noise[0], steps)
    last, (pos, speed, reward, done, qpos, qvel) = jax.lax.scan(body, start, keys, length=steps)
    return {"object_pos": pos, "object_speed": speed, "reward": reward, "done": done, "qpos": qpos, "qvel": qvel,
            "final_qvel": last.pipeline_state.qvel}


def judge(env: RelocationEnv, tasks: Tasks, played: dict, distance: float | None = None) -> dict[str, np.ndarray]:
    """The success rule (README "Relocation success"): ``settle_steps`` after its plan's end, the
    object's centre is within ``success_distance`` of the goal and rests on the table (height
    within ``rest_height_tolerance`` of its resting height, speed below ``rest_speed``). Also:
    the final distance (m) and the mean reward per step until the plan's end. ``distance``
    replaces ``success_distance`` (throws: 5 cm)."""
    c = env.config
    n_steps = np.asarray(tasks.n_steps)
    end = np.minimum(n_steps - 1 + c.settle_steps, played["object_pos"].shape[0]) - 1  # index of the judged step
    idx = np.arange(len(n_steps))
    pos = np.asarray(played["object_pos"])[end, idx]
    speed = np.asarray(played["object_speed"])[end, idx]
    dist = np.linalg.norm(pos - np.asarray(tasks.goal), axis=-1)
    resting = (np.abs(pos[:, 2] - np.asarray(tasks.rest_z)) < c.rest_height_tolerance) & (speed < c.rest_speed)
    success = (dist < (c.success_distance if distance is None else distance)) & resting
    reward = np.asarray(played["reward"])
    mask = np.arange(reward.shape[0])[:, None] < (n_steps - 1)[None]
    # carried: at the plan's highest point of the carry the object is up by at least a share of
    # the planned lift (judged where the plan lifts it ≥ CARRY_JUDGED_LIFT; pushed along the table
    # it ends on its goal too)
    rest_z = np.asarray(tasks.rest_z)
    planned_lift = np.where(np.asarray(tasks.phase) == PHASES.index("relocate"),
                            np.asarray(tasks.object_pos)[..., 2] - rest_z[:, None], -np.inf)
    peak = np.argmax(planned_lift, axis=1)
    peak_lift = planned_lift[idx, peak]
    heights = np.asarray(played["object_pos"])[np.clip(peak - 1, 0, reward.shape[0] - 1), idx, 2] - rest_z  # step j holds t = j + 1
    judged = peak_lift >= CARRY_JUDGED_LIFT
    return {"success": success, "distance_m": dist, "resting": resting,
            "reward_per_step": np.sum(reward * mask, axis=0) / np.maximum(n_steps - 1, 1),
            "carried": judged & (heights >= CARRIED_SHARE_OF_LIFT * peak_lift), "carry_judged": judged,
            "carry_height_m": np.where(judged, heights, np.nan), "planned_carry_height_m": np.where(judged, peak_lift, np.nan)}
