"""The motion planner: grasp selection → chopstick paths → 100 Hz trajectory with the arm IK
(paper §6, §7.2.2; SPEC §6). One jitted program per (config, throw) answers a query.

World frame: z up, table top z = 0 (scene/builder.py). A query holds the object (shape, CoM
position, yaw), the target CoM position, the current lower-stick pose and arm angles, and other
objects as sphere obstacles. Phases (``PHASES``):

0 approach — Bézier path from the current lower-stick pose to the grasp pose (tips open);
1 grasp    — tips close on the object (φ → φ_grasp) in ``close_s``;
2 relocate — Bézier path carrying the object to the target (or, for a throw, to the wind-up);
3 throw    — (throws only) the sticks rotate about a pivot near the wrist with constant angular
             acceleration from rest, so the object reaches the release velocity at the release;
4 release  — the tips open (φ → φ_open); a thrown object flies as a projectile, no drag.

Grasp selection: configuration network → top-k bins (object frame) → world poses by the
object's yaw → reachability network × continuity exp(−5 Θ) × p_config; the best candidate whose
grasp and final poses the analytic arm IK confirms is planned, otherwise the result says
``unreachable``. Every step's arm angles come from the arm IK with the previous step as
reference (continuity); a step the IK cannot reach makes the plan ``unreachable``.
"""
from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from mjx_chop.errors import ConfigError
from mjx_chop.planner import networks as N
from mjx_chop.planner.grasp import (EulerGrid, GraspGeometry, ObjectShape, check_shape, grasp_cost, rest_height, shape_features,
                                    surface_along)
from mjx_chop.planner.reach import GripFrame, reach_features
from mjx_chop.planner.trajectory import Obstacles, bezier, clearance, plan_path
from mjx_chop.rotations import euler_zyx_to_mat, mat_to_quat, quat_to_mat, rot_axis_angle, rot_z
from mjx_chop.scene.builder import TABLE_XY
from mjx_chop.rotations import quat_angle, quat_conj, quat_mul, quat_slerp

PHASES = ("approach", "grasp", "relocate", "throw", "release")
STATUS = ("ok", "no reachable grasp", "target unreachable", "path leaves the arm's reach", "trajectory too long",
          "non-finite result", "path collides")
STATUS_CODE = {name: code for code, name in enumerate(STATUS)}  # PlanResult.status ↔ its message
GRAVITY = 9.81  # m/s²
SYMMETRY_YAWS = (0.0, 0.5 * np.pi, np.pi, -0.5 * np.pi)  # candidate copies about the vertical (index 0, 2: half turn)


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """Everything that changes a plan (saved with it)."""

    # n_c candidates from the configuration network (the paper's 10), × len(SYMMETRY_YAWS) copies;
    # the arm IK checks the reach_candidates best-scored of them. Measured on 512 task-distribution
    # queries (grid line search, 128 per call): n_c 10, all checked: 92.8 % plan, 166–197 plans/s;
    # 20 all: 97.3 %, 121/s; 30 all: 98.6 %, 126/s; 30 with 40 checked: 98.6 %, 176/s; 30/20:
    # 98.4 %, 223/s; 30/12: 97.3 %, 272/s; 20/12: 96.5 %, 269/s. The failures at n_c 10 were
    # mostly "no reachable grasp" and "target unreachable": the right grasp was there, ranked lower.
    top_k: int = 30
    continuity_gain: float = 5.0  # ξ = exp(−gain Θ) (paper)
    refine_steps: int = 10  # Adam steps from each candidate bin's centre on the grasp metric
    refine_lr: float = 0.05  # rad
    reach_checks: int = 4  # arm-IK checks along each candidate's straight approach and relocation
    reach_candidates: int | None = 16  # how many of the best-scored candidates get those checks (None: all)
    speed: float = 0.25  # m/s along the paths (paper)
    # rad/s: the approach also lasts at least its turn ÷ this (None: no bound). A held grip slips
    # when the hand turns fast (measured: the standard grip lost 2–8 cm of stick in 0.5 s with one
    # arm joint at 1.5 rad/s; the relocation tasks set a bound).
    max_turn_rate: float | None = None
    min_phase_s: float = 0.2  # shortest approach/relocate (s)
    close_s: float = 0.2
    # The approach ends at a pre-grasp clear of the object (below); False: at the grasp pose, where
    # the lower stick touches the object — the approach then sweeps it through the object's side
    # (5.7 mm in plan_00) — as before 2026-12-17. The relocation controller succeeded more without
    # it: trained policy 10 of 50 held-out tasks (open loop 7) at 287bd49, with the older planner
    # and no pre-grasp; 2 of 50 (open loop 2) with it (notes of issue 12).
    pregrasp: bool = True
    release_s: float = 0.3
    # m the sticks rise after the release has opened them, over retreat_s more seconds (0: they
    # stay where they let go, as the paper). A sequence's next approach starts from there: with
    # the tips still around the object just placed, the approach (which keeps clear of that
    # object) began inside it — 11 of 19 second plans "path collides"; 2 cm up: none (notes of
    # issue 12).
    retreat_height: float = 0.0
    retreat_s: float = 0.3
    open_extra: float = 0.08  # rad of opening beyond the object's width while approaching/releasing
    # s: the approach keeps the sticks' opening until late and opens them over open_s, done
    # open_hold_s before it ends (an approach too short for both opens by the middle of it);
    # None: the opening spreads over the whole approach. The approach path is checked with the
    # sticks open all along. A held grip opened slowly over a 4-s approach did not close again
    # (tips 41 mm apart where the plan asked 20), one opened over 0.6 s did (20 mm; notes of issue 12).
    open_s: float | None = None
    open_hold_s: float = 0.4
    squeeze: float = 0.01  # rad closed beyond touching (the tracker presses)
    dt: float = 0.01  # s, 100 Hz
    max_steps: int = 600  # fixed trajectory length (6 s); longer plans are refused
    # Path optimization budget. Defaults are the real-time setting measured on the 2-core CPU
    # (bench-plan: 20 queries with an obstacle each); ``FINE`` is the thorough one (cost sampled at
    # ≤10 ms, 8 starts). The grid line search (10 step sizes at once per L-BFGS iteration) ends
    # where the zoom (strong Wolfe) one ends — 64 task-distribution queries: costs within 6e-8,
    # the same statuses on 256 — and batches: vmapped over 64 queries the paths cost 1.6 ms per
    # query vs 9.5 with zoom, whose while loops run until the slowest path of the batch is done
    # (one query alone: 4.4 ms with zoom). Armijo backtracking, once the float32
    # cost stops decreasing near the optimum, failed every trial and spent its 8 steps in each of
    # the last iterations (twice the time, and 1 more of 20 bench queries collided). 2, 3 and 4
    # starts gave the same statuses on 80 random queries with an obstacle (60 ok, 3 collide), but
    # in a 10-plan sequence (`mjx-chop plan --sequence 10`, seed 0) both of 2 starts found a 1.3-m
    # detour for one approach ("trajectory too long") where 3 and 4 found the 8-cm path.
    path_samples: int = 48  # cost integration points per path
    path_starts: int = 3
    # 10 L-BFGS iterations with the grid line search: the same statuses as 14 and 20 on 512
    # task-distribution queries (97.5 % plan) and on 100 bench queries with a ball beside the move
    # (89 ok, 7 collide, 2 no grasp, 2 leave the reach); 269 vs 218 vs 151 plans/s batched.
    path_iterations: int = 10
    path_linesearch: str = "grid"
    margin: float = 0.01  # m, clog barrier margin
    relocate_lift: float = 0.04  # m: the relocate path's starts lift the object off the table first
    # m: the carried object keeps above carry_height · 4s(1 − s) over the table along the relocate
    # path (s its parameter); 0: only above the table, where the shortest path slides it along the
    # table 3–10 mm up and physics drags it off the sticks (notes of issue 12)
    carry_height: float = 0.0
    barrier_weight: float = 10.0  # weight of the mean clog term against the path length (m); 1 let a
    # relocate path graze the table by 0.5 mm past an obstacle in 15 iterations
    n_swivel: int = 32  # arm IK swivel samples for the candidates' checks
    trajectory_swivel: int = 16  # along the trajectory (plus the fine grid around the last step's swivel)
    throw_lift: float = 0.12  # m, release point above the grasp point
    throw_swing_angle: float = 0.5  # rad the sticks turn (at least) while spinning up to the release


FINE = PlannerConfig(path_samples=120, path_starts=8, path_iterations=60, path_linesearch="zoom", n_swivel=64)
BUDGETS = {"fast": PlannerConfig(), "fine": FINE}


class PlanQuery(NamedTuple):
    shape: ObjectShape
    object_pos: jax.Array  # (3,) m, CoM
    object_yaw: jax.Array  # () rad
    target_pos: jax.Array  # (3,) m, CoM target (landing point for throws)
    stick_pos: jax.Array  # (3,) m, current lower-stick centre
    stick_quat: jax.Array  # (4,) current lower-stick orientation
    stick_phi: jax.Array  # () rad, current opening
    arm_q: jax.Array  # (7,) rad, current arm angles
    obstacles: Obstacles  # other objects (spheres) and the table


class Trajectory(NamedTuple):
    """Fixed length L = max_steps at dt; entries past ``n_steps`` repeat the last valid one."""

    time: jax.Array  # (L,) s
    arm_q: jax.Array  # (L, 7) rad
    arm_reachable: jax.Array  # (L,) bool
    stick_pos: jax.Array  # (L, 2, 3) m, centres (0 upper, 1 lower)
    stick_quat: jax.Array  # (L, 2, 4)
    phi: jax.Array  # (L,) rad opening
    object_pos: jax.Array  # (L, 3) m
    object_quat: jax.Array  # (L, 4)
    object_vel: jax.Array  # (L, 3) m/s
    phase: jax.Array  # (L,) int32 index into PHASES
    contact: jax.Array  # (L, 2) bool, tips on the object (upper, lower)
    n_steps: jax.Array  # () int32


class GraspCandidates(NamedTuple):
    """Stage 1's ranked grasp configurations in the world (k·S of them: the top-k bins of the
    configuration network, S sampled copies each)."""

    bins: jax.Array  # (k,) configuration-network bins
    p_config: jax.Array  # (k,) its probabilities
    p_reach: jax.Array  # (k,) reachability-network probabilities
    continuity: jax.Array  # (k,) closeness to the current grip
    score: jax.Array  # (k·S,) ranking score
    pos: jax.Array  # (k·S, 3) m lower-stick position at the grasp
    quat: jax.Array  # (k·S, 4) its orientation
    phi_touch: jax.Array  # (k·S,) rad opening at which both tips touch the object
    phi_grasp: jax.Array  # (k·S,) rad opening while holding it (pressed)
    grasp_ok: jax.Array  # (k·S,) bool: grasp pose reachable along the approach and collision-free
    final_ok: jax.Array  # (k·S,) bool: final pose reachable and collision-free


class Swing(NamedTuple):
    """A throw's swing (``Planner.swing``); zeros (and the relocation's end pose) for a placement."""

    pivot: jax.Array  # (3,) m
    axis: jax.Array  # (3,) unit rotation axis
    omega: jax.Array  # () rad/s at the release
    angle: jax.Array  # () rad swept
    swing_s: jax.Array  # () s
    release_pos: jax.Array  # (3,) m lower stick at the release
    windup_pos: jax.Array  # (3,) m lower stick where the swing starts
    windup_quat: jax.Array  # (4,) its orientation


class Selection(NamedTuple):
    """Stage 1's output (``Planner.select``): the chosen grasp, the throw or placement, and the
    two path problems (leading axis 2: approach, relocate) that stage 2 solves."""

    candidates: GraspCandidates
    usable: jax.Array  # (k·S,) bool: grasp_ok and (final_ok or a throw)
    chosen: jax.Array  # () index into the candidates
    grasp_pos: jax.Array  # (3,) m
    grasp_quat: jax.Array  # (4,)
    pregrasp_pos: jax.Array  # (3,) m where the approach ends (object centred between the open tips)
    approach_obstacles: Any  # Obstacles of the approach (the object's core added with the pre-grasp)
    phi_grasp: jax.Array  # () rad
    phi_touch: jax.Array  # () rad
    phi_open: jax.Array  # () rad opening at the pre-grasp
    obj_in_stick: jax.Array  # (3,) m object CoM in the grasp frame
    release_com: jax.Array  # (3,) m object CoM at the release (the target when placing)
    release_vel: jax.Array  # (3,) m/s
    flight: jax.Array  # () s of ballistic flight (0 when placing)
    swing: Swing
    relocate_end: jax.Array  # (3,) m lower stick at the relocation's end
    relocate_quat: jax.Array  # (4,)
    starts: jax.Array  # (2, 3) m path starts
    ends: jax.Array  # (2, 3) m path ends
    q_starts: jax.Array  # (2, 4)
    q_ends: jax.Array  # (2, 4)
    offsets: jax.Array  # (2, 5, 3) m carried points in the stick frame
    radii: jax.Array  # (2, 5) m their radii against obstacles
    table_radii: jax.Array  # (2, 5) m and against the table


class PlanResult(NamedTuple):
    trajectory: Trajectory
    status: jax.Array  # () int32 index into STATUS
    candidate_bins: jax.Array  # (k,)
    p_config: jax.Array  # (k,)
    p_reach: jax.Array  # (k,)
    continuity: jax.Array  # (k,)
    ik_ok: jax.Array  # (k,) bool: grasp and final pose reachable by the arm IK
    chosen: jax.Array  # () index into the candidates
    durations: jax.Array  # (5,) s per phase
    path_length: jax.Array  # (2,) m: approach, relocate
    path_clearance: jax.Array  # (2,) m: least clearance of the carried points (sticks; object when relocating)
    release_velocity: jax.Array  # (3,) m/s (zeros unless throw)


def bounding_radius(shape: ObjectShape) -> jax.Array:
    """Radius (m) of the smallest centred sphere holding the object."""
    sizes = shape.sizes
    return jnp.select([shape.kind == 0, shape.kind == 1],
                      [sizes[0], 0.5 * sizes[1] + sizes[0]], 0.5 * jnp.linalg.norm(sizes))


def _yaw_quat(yaw: jax.Array) -> jax.Array:
    return jnp.stack([jnp.cos(0.5 * yaw), 0.0 * yaw, 0.0 * yaw, jnp.sin(0.5 * yaw)])


def _smooth(u: jax.Array) -> jax.Array:
    return u * u * (3.0 - 2.0 * u)


class Planner:
    """Static planner structure (geometry, grid, network weights) and its jitted programs."""

    def __init__(self, geom: GraspGeometry, frame: GripFrame, config_params: Any, reach_params: Any,
                 config: PlannerConfig = PlannerConfig(), grid: EulerGrid = EulerGrid()):
        self.geom, self.frame, self.config, self.grid = geom, frame, config, grid
        self.params = (config_params, reach_params)
        self.kin = geom.kinematics
        self.plan_jitted = jax.jit(self._plan_impl, static_argnames=("throw",))  # (params, query, key, throw=)
        self._stages = {"grasp": jax.jit(self.select, static_argnames=("throw",)),
                        "paths": jax.jit(self.optimize_paths),
                        "trajectory": jax.jit(self.assemble, static_argnames=("throw",))}

    @classmethod
    def from_shipped(cls, config: PlannerConfig = PlannerConfig(), morphology: str = "standard",
                     weights_dir: str = N.DATA_DIR, grip: tuple[GraspGeometry, GripFrame] | None = None) -> "Planner":
        """The shipped networks; ``grip`` (geometry, frame) replaces the morphology's default
        layout (``datasets.grasp_setup_from_poses``: plan for the pair as a grip holds it)."""
        from mjx_chop.planner.datasets import grasp_setup

        geom, frame = grip if grip is not None else grasp_setup(morphology)
        import os

        c = N.load(N.CONFIG_NET, os.path.join(weights_dir, "config_net.msgpack"))
        r = N.load(N.REACH_NET, os.path.join(weights_dir, "reach_net.msgpack"))
        return cls(geom, frame, c, r, config)

    # ------------------------------------------------------------ stages (pure)
    def stick_offsets(self, phi: jax.Array) -> jax.Array:
        """(4, 3) points carried by the lower stick's frame: both tips and 4 cm behind them."""
        pos, quat = self.kin.sticks(jnp.zeros(3), jnp.array([1.0, 0.0, 0.0, 0.0]), phi)
        axes = quat_to_mat(quat)[:, :, 0]
        tips = pos + self.kin.half_length * axes
        return jnp.concatenate([tips, tips - 0.04 * axes])

    def refine(self, euler: jax.Array, shape: ObjectShape) -> jax.Array:
        """A bin centre moved to the grasp metric's local optimum (Adam steps on ``grasp_cost``),
        so a candidate is its bin's best grasp rather than the centre, which can be 18° off."""
        cfg = self.config
        grad = jax.grad(lambda e: grasp_cost(e, shape, self.geom))
        opt = optax.adam(cfg.refine_lr)

        def step(carry, _):
            e, state = carry
            g = grad(e)
            updates, state = opt.update(jnp.where(jnp.isfinite(g), g, 0.0), state)
            return (optax.apply_updates(e, updates), state), None

        (refined, _), _ = jax.lax.scan(step, (euler, opt.init(euler)), None, length=cfg.refine_steps)
        better = grasp_cost(refined, shape, self.geom) <= grasp_cost(euler, shape, self.geom)
        return jnp.where(better & jnp.all(jnp.isfinite(refined)), refined, euler)

    def grasp_candidates(self, params, query: PlanQuery, throw: bool = False) -> GraspCandidates:
        """Top-k configurations in the world with their scores and IK checks."""
        cfg = self.config
        config_params, reach_params = params
        probs = N.apply(N.CONFIG_NET, config_params, shape_features(query.shape))
        p_config, bins = jax.lax.top_k(probs, cfg.top_k)
        euler = jax.vmap(lambda e: self.refine(e, query.shape))(self.grid.centre(bins))
        # The objects' symmetries about the vertical give equally good grasps: boxes and capsules
        # are unchanged by a half turn, spheres by any; every candidate comes in SYMMETRY_YAWS
        # copies, those that are not symmetries of this object masked out.
        sym = jnp.asarray(SYMMETRY_YAWS, jnp.float32)
        half_turn = jnp.isin(jnp.arange(len(SYMMETRY_YAWS)), jnp.array([0, 2]))
        # A box turned a quarter squeezes its other pair of faces: still antipodal, wider; allowed
        # at a tenth of the probability. A capsule turned a quarter would be squeezed end to end.
        sym_ok = jnp.where(query.shape.kind == 1, half_turn, True)
        sym_logp = jnp.where((query.shape.kind == 2) & ~half_turn, jnp.log(0.1), 0.0)
        p_config = jnp.repeat(p_config, len(SYMMETRY_YAWS)) * jnp.exp(jnp.tile(sym_logp, cfg.top_k))
        bins = jnp.repeat(bins, len(SYMMETRY_YAWS))
        valid = jnp.tile(sym_ok, cfg.top_k)
        rot_obj = euler_zyx_to_mat(jnp.repeat(euler, len(SYMMETRY_YAWS), axis=0))  # (k·S, 3, 3), object frame
        yaws = jnp.tile(sym, cfg.top_k)
        rot = rot_z(query.object_yaw + yaws) @ rot_obj
        d_obj = rot_z(yaws) @ rot_obj @ jnp.asarray(self.geom.tip_dir)  # tip line in the object frame
        s, _ = jax.vmap(surface_along, in_axes=(None, 0))(query.shape, d_obj)
        phi_touch = self.geom.opening(2.0 * s)
        phi_grasp = phi_touch - cfg.squeeze
        tips = jax.vmap(lambda p: self.kin.tips(jnp.zeros(3), jnp.array([1.0, 0.0, 0.0, 0.0]), p))(phi_touch)
        mid = 0.5 * (tips[:, 0] + tips[:, 1])  # (k, 3) tips' midpoint in the lower frame
        pos = query.object_pos - jnp.einsum("kij,kj->ki", rot, mid)
        shift = query.target_pos - query.object_pos
        p_reach = N.apply(N.REACH_NET, reach_params, reach_features(pos, rot))
        quat = mat_to_quat(rot)
        continuity = jnp.exp(-cfg.continuity_gain * quat_angle(quat, query.stick_quat[None]))
        # p_config · p_reach · ξ, ranked in logs so that tiny factors do not underflow to ties at 0.
        score = (jnp.log(jnp.maximum(p_config, 1e-30)) + jnp.log(jnp.maximum(p_reach, 1e-30))
                 - cfg.continuity_gain * quat_angle(quat, query.stick_quat[None]))
        # Arm IK on the straight approach (position lerp + slerp from the current pose) and the
        # straight relocation: a candidate whose way there leaves the workspace is not usable.
        u = jnp.linspace(0.0, 1.0, cfg.reach_checks)

        def reachable_along(p, q, r):
            app_pos = query.stick_pos + u[:, None] * (p - query.stick_pos)
            app_rot = quat_to_mat(quat_slerp(jnp.broadcast_to(query.stick_quat, (cfg.reach_checks, 4)),
                                             jnp.broadcast_to(q, (cfg.reach_checks, 4)), u))
            rel_pos = p + u[:, None] * shift

            def ok(pp, rr):
                return self.frame.arm_solution(pp, rr, n_swivel=cfg.n_swivel).reachable
            grasp = jnp.all(jax.vmap(ok)(app_pos, app_rot))
            final = jnp.all(jax.vmap(ok, in_axes=(0, None))(rel_pos, r))
            return grasp, final

        # The arm IK checks only the best-scored candidates among the copies allowed for this object:
        # the networks rank, the IK verifies.
        n_all = score.shape[0]
        n_check = n_all if cfg.reach_candidates is None else min(cfg.reach_candidates, n_all)
        _, check = jax.lax.top_k(jnp.where(valid, score, -jnp.inf), n_check)
        checked_grasp, checked_final = jax.vmap(reachable_along)(pos[check], quat[check], rot[check])
        grasp_ok = jnp.zeros(n_all, bool).at[check].set(checked_grasp)
        final_ok = jnp.zeros(n_all, bool).at[check].set(checked_final)
        # The open sticks at the grasp and the closed ones at the target must not touch other objects.
        open_pts = jax.vmap(self.stick_offsets)(phi_touch + cfg.open_extra)  # (k·S, 4, 3)
        shut_pts = jax.vmap(self.stick_offsets)(phi_grasp)
        at_grasp = pos[:, None] + jnp.einsum("kij,kpj->kpi", rot, open_pts)
        at_target = pos[:, None] + shift + jnp.einsum("kij,kpj->kpi", rot, shut_pts)
        r_stick = self.geom.stick_radius
        free = (jnp.min(clearance(at_grasp, query.obstacles, r_stick), axis=-1) > 0) & \
            ((jnp.min(clearance(at_target, query.obstacles, r_stick), axis=-1) > 0) | throw)
        grasp_ok = grasp_ok & valid & free
        return GraspCandidates(bins=bins, p_config=p_config, p_reach=p_reach, continuity=continuity, score=score,
                               pos=pos, quat=quat, phi_touch=phi_touch, phi_grasp=phi_grasp, grasp_ok=grasp_ok,
                               final_ok=final_ok)

    def _release_state(self, query: PlanQuery, grasp_pos: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Throw: release CoM position, release velocity (45° launch), flight time."""
        release = query.object_pos + jnp.array([0.0, 0.0, self.config.throw_lift])
        delta = query.target_pos - release
        horizontal = jnp.linalg.norm(delta[:2])
        # 45°: v_z = v_h, range R = v_h T, Δz = v_h T − g T²/2  ⇒  T = sqrt(2 (R − Δz) / g)
        flight = jnp.sqrt(2.0 * jnp.maximum(horizontal - delta[2], 1e-6) / GRAVITY)
        v_h = horizontal / flight
        direction = delta[:2] / jnp.maximum(horizontal, 1e-9)
        velocity = jnp.concatenate([v_h * direction, v_h[None]])
        return release, velocity, flight

    def swing(self, release_pos: jax.Array, release_quat: jax.Array, release_com: jax.Array,
              release_vel: jax.Array) -> Swing:
        """Throw swing (paper §7.2.2: move to the release position, then rotate to reach the release
        velocity): a rotation of the sticks about a fixed pivot with constant angular acceleration
        from rest, ending at the release pose (lower stick at ``release_pos`` / ``release_quat``,
        object CoM at ``release_com``) with the object moving at ``release_vel`` (3,) m/s.

        The pivot is the palm origin shifted along the release velocity until the lever from the
        pivot to the object is perpendicular to it (a rotation cannot add radial speed), so the
        wrist flicks the sticks: ω = |v| / lever about lever × v̂. The swing lasts whole control
        steps, at least ``throw_swing_angle``; returns the pivot (3,) m, unit axis (3,), ω rad/s at
        the release, total angle rad, duration s and the wind-up pose (lower stick position, quat)."""
        cfg = self.config
        palm, _ = self.frame.palm_pose(release_pos, quat_to_mat(release_quat))
        speed = jnp.linalg.norm(release_vel)
        v_hat = release_vel / jnp.maximum(speed, 1e-9)
        lever = release_com - palm
        lever = lever - jnp.dot(lever, v_hat) * v_hat  # ⟂ v
        length = jnp.maximum(jnp.linalg.norm(lever), 1e-3)
        pivot = release_com - lever
        axis = jnp.cross(lever, v_hat) / length
        omega = speed / length
        swing_s = jnp.ceil(2.0 * cfg.throw_swing_angle / jnp.maximum(omega, 1e-6) / cfg.dt) * cfg.dt
        angle = 0.5 * omega * swing_s  # constant angular acceleration omega / swing_s from rest
        back = rot_axis_angle(axis, -angle)
        return Swing(pivot=pivot, axis=axis, omega=omega, angle=angle, swing_s=swing_s, release_pos=release_pos,
                     windup_pos=pivot + back @ (release_pos - pivot), windup_quat=quat_mul(mat_to_quat(back), release_quat))

    def _opening_progress(self, local: jax.Array, approach_s: jax.Array) -> jax.Array:
        """(L,) in [0, 1]: how far the sticks have opened at ``local`` s into an approach of
        ``approach_s`` s (``PlannerConfig.open_s``, ``open_hold_s``)."""
        cfg = self.config
        if cfg.open_s is None:
            return jnp.clip(local / jnp.maximum(approach_s, 1e-9), 0.0, 1.0)
        end = jnp.maximum(approach_s - cfg.open_hold_s, 0.5 * approach_s)
        begin = jnp.maximum(end - cfg.open_s, 0.0)
        return jnp.clip((local - begin) / jnp.maximum(end - begin, 1e-9), 0.0, 1.0)

    def select(self, params, query: PlanQuery, throw: bool = False) -> Selection:
        """Stage 1: grasp selection and the two path problems (approach, relocate)."""
        cfg = self.config
        cand = self.grasp_candidates(params, query, throw)
        usable = cand.grasp_ok & (cand.final_ok | throw)
        chosen = jnp.argmax(jnp.where(usable, cand.score, -jnp.inf))
        grasp_pos, grasp_quat = cand.pos[chosen], cand.quat[chosen]
        phi_grasp, phi_touch = cand.phi_grasp[chosen], cand.phi_touch[chosen]
        phi_open = phi_touch + cfg.open_extra
        obj_in_stick = quat_to_mat(grasp_quat).T @ (query.object_pos - grasp_pos)  # CoM in the grasp frame
        # The approach ends at the pre-grasp: the object (about) centred between the open tips, so neither
        # stick touches it (at the grasp pose the lower stick does: only the upper one opens); the
        # grasp phase then closes both onto it. The approach path keeps its carried points out of
        # the object's core (a sphere of the half width the tips squeeze; the open tips clear it by
        # half the extra opening).
        identity = jnp.array([1.0, 0.0, 0.0, 0.0])
        tips_touch = self.kin.tips(jnp.zeros(3), identity, phi_touch)
        tips_open = self.kin.tips(jnp.zeros(3), identity, phi_open)
        centring = quat_to_mat(grasp_quat) @ (0.5 * (tips_touch[0] + tips_touch[1]) - 0.5 * (tips_open[0] + tips_open[1]))
        # never below the grasp: a low object's tips are near the table (capsules touched it by 0.4 mm)
        pregrasp_pos = grasp_pos + centring.at[2].set(jnp.maximum(centring[2], 0.0)) if cfg.pregrasp else grasp_pos
        core_radius = 0.5 * jnp.linalg.norm(tips_touch[1] - tips_touch[0]) - self.geom.stick_radius

        if throw:
            release_com, release_vel, flight = self._release_state(query, grasp_pos)
            release_stick = grasp_pos + (release_com - query.object_pos)  # grasp orientation at the release
            swing = self.swing(release_stick, grasp_quat, release_com, release_vel)
            relocate_end, relocate_quat = swing.windup_pos, swing.windup_quat
        else:
            release_vel, flight = jnp.zeros(3), jnp.zeros(())
            release_com = query.target_pos
            relocate_end = grasp_pos + (query.target_pos - query.object_pos)
            relocate_quat = grasp_quat
            swing = Swing(pivot=jnp.zeros(3), axis=jnp.zeros(3), omega=jnp.zeros(()), angle=jnp.zeros(()),
                          swing_s=jnp.zeros(()), release_pos=relocate_end, windup_pos=relocate_end, windup_quat=grasp_quat)

        # Paths: approach (sticks open, table + other objects) and relocate (object carried), vmapped.
        r_stick = self.geom.stick_radius
        open_pts = self.stick_offsets(phi_open)
        open_pts = jnp.concatenate([open_pts, open_pts[1:2]])  # padded to the relocate's 5 points
        carry_pts = jnp.concatenate([self.stick_offsets(phi_grasp), obj_in_stick[None]])
        # The carried object: its bounding sphere against other objects, its resting height against
        # the table (it starts and ends resting there).
        radii = jnp.stack([jnp.full(5, r_stick), jnp.full(5, r_stick).at[4].set(bounding_radius(query.shape))])
        table_radii = jnp.stack([jnp.full(5, r_stick), jnp.full(5, r_stick).at[4].set(rest_height(query.shape))])
        offsets = jnp.stack([open_pts, carry_pts])
        starts = jnp.stack([query.stick_pos, grasp_pos])
        ends = jnp.stack([pregrasp_pos, relocate_end])
        # The approach also avoids the object's core (the relocate carries the object).
        approach_obstacles = Obstacles(query.obstacles.table_z,
                                       jnp.concatenate([query.obstacles.centres, query.object_pos[None]]),
                                       jnp.concatenate([query.obstacles.radii, core_radius[None]])) \
            if cfg.pregrasp else query.obstacles
        q_starts = jnp.stack([query.stick_quat, grasp_quat])
        q_ends = jnp.stack([grasp_quat, relocate_quat])

        return Selection(candidates=cand, usable=usable, chosen=chosen, grasp_pos=grasp_pos, grasp_quat=grasp_quat,
                         pregrasp_pos=pregrasp_pos, approach_obstacles=approach_obstacles, phi_grasp=phi_grasp,
                         phi_touch=phi_touch, phi_open=phi_open, obj_in_stick=obj_in_stick, release_com=release_com,
                         release_vel=release_vel, flight=flight, swing=swing, relocate_end=relocate_end,
                         relocate_quat=relocate_quat, starts=starts, ends=ends, q_starts=q_starts, q_ends=q_ends,
                         offsets=offsets, radii=radii, table_radii=table_radii)

    def optimize_paths(self, sel: Selection, query: PlanQuery, key: jax.Array):
        """Stage 2: both Bézier paths (PathResult with a leading axis of 2: approach, relocate), each
        against its own obstacles (not vmapped together: the approach has one sphere more, and a
        sphere costs more than the rest of a path's cost)."""
        cfg = self.config

        def one_path(k, p0, p3, q0, q3, off, rad, lift, soft, t_rad, obstacles):
            return plan_path(k, p0, p3, q0, q3, off, obstacles, rad, cfg.margin, cfg.path_samples,
                             cfg.path_starts, cfg.path_iterations, cfg.barrier_weight,
                             linesearch=cfg.path_linesearch, base_lift=lift, soft_table=soft, table_radius=t_rad,
                             carry_height=cfg.carry_height)

        lifts = jnp.array([0.0, cfg.relocate_lift])
        soft = jnp.zeros((2, 5), bool).at[1, 4].set(True)  # the carried object vs the table
        keys = jax.random.split(key, 2)
        paths = [one_path(keys[i], sel.starts[i], sel.ends[i], sel.q_starts[i], sel.q_ends[i],
                          sel.offsets[i], sel.radii[i], lifts[i], soft[i], sel.table_radii[i], obstacles)
                 for i, obstacles in enumerate((sel.approach_obstacles, query.obstacles))]
        return jax.tree.map(lambda *a: jnp.stack(a), *paths)

    def assemble(self, sel: Selection, paths, query: PlanQuery, throw: bool = False) -> PlanResult:
        """Stage 3: the 100 Hz trajectory, the object, contacts and the arm IK along it."""
        cfg = self.config
        cand, usable, chosen = sel.candidates, sel.usable, sel.chosen
        grasp_pos, grasp_quat = sel.grasp_pos, sel.grasp_quat
        phi_grasp, phi_open, obj_in_stick = sel.phi_grasp, sel.phi_open, sel.obj_in_stick
        release_com, release_vel, flight = sel.release_com, sel.release_vel, sel.flight
        swing = sel.swing
        swing_s = swing.swing_s
        relocate_end = sel.relocate_end
        lengths = paths.length
        approach_s = jnp.maximum(lengths[0] / cfg.speed, cfg.min_phase_s)
        if cfg.max_turn_rate is not None:
            approach_s = jnp.maximum(approach_s, quat_angle(query.stick_quat, grasp_quat) / cfg.max_turn_rate)
        raw = jnp.stack([
            approach_s, jnp.asarray(cfg.close_s),
            jnp.maximum(lengths[1] / cfg.speed, cfg.min_phase_s), swing_s,
            jnp.asarray(cfg.release_s + (cfg.retreat_s if cfg.retreat_height > 0 else 0.0)) + (flight if throw else 0.0),
        ])
        # Whole control steps per phase, so every phase boundary (the release above all) is a sample.
        phase_steps = jnp.ceil(raw / cfg.dt - 1e-3).astype(jnp.int32)
        durations = phase_steps * cfg.dt
        edges = jnp.concatenate([jnp.zeros(1, jnp.int32), jnp.cumsum(phase_steps)])
        n_steps = edges[-1] + 1

        step = jnp.arange(cfg.max_steps)
        time = step * cfg.dt
        k = jnp.minimum(step, edges[-1])
        phase = jnp.clip(jnp.searchsorted(edges, k, side="right") - 1, 0, 4)  # empty phases are skipped
        local = (k - edges[phase]) * cfg.dt
        u = jnp.clip(local / jnp.maximum(durations[phase], 1e-9), 0.0, 1.0)

        pos_app = bezier(paths.control[0], u)
        pos_rel = bezier(paths.control[1], u)
        q_app = quat_slerp(jnp.broadcast_to(query.stick_quat, (cfg.max_steps, 4)),
                           jnp.broadcast_to(grasp_quat, (cfg.max_steps, 4)), u)
        q_grasp = jnp.broadcast_to(grasp_quat, (cfg.max_steps, 4))
        q_rel = quat_slerp(q_grasp, jnp.broadcast_to(sel.relocate_quat, (cfg.max_steps, 4)), u)
        if throw:
            # Rotation about the pivot, angle θ(t) − angle with θ = ½ α t² (0 at the release).
            spin = swing.omega / jnp.maximum(swing_s, 1e-9)  # α, rad/s²
            turn = jax.vmap(rot_axis_angle, in_axes=(None, 0))(swing.axis, 0.5 * spin * local ** 2 - swing.angle)
            release_stick = swing.release_pos
            pos_throw = swing.pivot + jnp.einsum("lij,j->li", turn, release_stick - swing.pivot)
            q_throw = quat_mul(mat_to_quat(turn), q_grasp)
        else:
            pos_throw = jnp.broadcast_to(relocate_end, (cfg.max_steps, 3))
            q_throw = q_grasp
            release_stick = relocate_end
        by_phase = lambda a, b, c, d, e: jnp.select(  # noqa: E731
            [phase[:, None] == 0, phase[:, None] == 1, phase[:, None] == 2, phase[:, None] == 3], [a, b, c, d], e)
        closing = sel.pregrasp_pos + (grasp_pos - sel.pregrasp_pos) * _smooth(u)[:, None]  # with φ
        rise = _smooth(jnp.clip((local - cfg.release_s) / max(cfg.retreat_s, 1e-9), 0.0, 1.0)) * cfg.retreat_height
        retreat = release_stick + rise[:, None] * jnp.array([0.0, 0.0, 1.0])
        lower_pos = by_phase(pos_app, closing, pos_rel, pos_throw, retreat)
        lower_quat = by_phase(q_app, q_grasp, q_rel, q_throw, q_grasp)
        phi_now = query.stick_phi
        phi = jnp.select([phase == 0, phase == 1, phase == 4],
                         [phi_now + (phi_open - phi_now) * _smooth(self._opening_progress(local, durations[0])), phi_open + (phi_grasp - phi_open) * _smooth(u),
                          phi_grasp + (phi_open - phi_grasp) * _smooth(jnp.clip(local / cfg.release_s, 0.0, 1.0))],
                         phi_grasp)
        stick_pos, stick_quat = self.kin.sticks(lower_pos, lower_quat, phi)

        # Object: at rest until grasped, carried by the lower stick, then at the target / in flight.
        carried = lower_pos + jnp.einsum("lij,j->li", quat_to_mat(lower_quat), obj_in_stick)
        obj_quat0 = _yaw_quat(query.object_yaw)
        if throw:
            tf = jnp.clip(local, 0.0, flight)[:, None]
            flying = release_com + release_vel * tf + 0.5 * jnp.array([0.0, 0.0, -GRAVITY]) * tf ** 2
            fly_vel = jnp.where(local[:, None] < flight, release_vel + jnp.array([0.0, 0.0, -GRAVITY]) * tf, 0.0)
            after = flying
            omega_t = spin * local[:, None] * swing.axis  # (L, 3) rad/s
            throw_vel = jnp.cross(omega_t, carried - swing.pivot)
        else:
            after = jnp.broadcast_to(query.target_pos, (cfg.max_steps, 3))
            fly_vel = jnp.zeros((cfg.max_steps, 3))
            throw_vel = jnp.zeros((cfg.max_steps, 3))
        object_pos = by_phase(jnp.broadcast_to(query.object_pos, carried.shape), jnp.broadcast_to(query.object_pos, carried.shape),
                         carried, carried, after)
        fd_vel = jnp.concatenate([jnp.diff(carried, axis=0) / cfg.dt, jnp.zeros((1, 3))])
        object_vel = by_phase(jnp.zeros_like(carried), jnp.zeros_like(carried), fd_vel, throw_vel, fly_vel)
        # The carried object turns with the sticks (only a throw's relocation and swing turn them).
        carried_quat = quat_mul(lower_quat, quat_mul(quat_conj(grasp_quat), obj_quat0))
        held = ((phase == 2) | (phase == 3))[:, None]
        object_quat = jnp.where(held, carried_quat, jnp.broadcast_to(obj_quat0, (cfg.max_steps, 4)))
        in_contact = (phase == 2) | (phase == 3) | ((phase == 1) & (u >= 1.0))
        contact = jnp.stack([in_contact, in_contact], axis=-1)

        # Arm along the path, continuity through the previous step's solution.
        rots = quat_to_mat(lower_quat)

        # Swivel grid centred on the previous step's swivel, so the arm continues smoothly. The
        # loop runs over the plan's own steps only (a while loop, not a scan over max_steps: a
        # typical plan is under half of it); later entries repeat the last step.
        n_valid = jnp.minimum(n_steps, cfg.max_steps)

        def arm_step(i, carry):
            q_prev, qs, oks = carry
            res = self.frame.arm_solution(lower_pos[i], rots[i], q_prev, cfg.trajectory_swivel)
            return jnp.where(res.reachable, res.q, q_prev), qs.at[i].set(res.q), oks.at[i].set(res.reachable)

        init = (query.arm_q, jnp.zeros((cfg.max_steps, 7)), jnp.zeros(cfg.max_steps, bool))
        _, arm_q, arm_ok = jax.lax.fori_loop(0, n_valid, arm_step, init)
        valid = jnp.arange(cfg.max_steps) < n_steps
        arm_q = jnp.where(valid[:, None], arm_q, arm_q[n_valid - 1])
        arm_ok = jnp.where(valid, arm_ok, arm_ok[n_valid - 1])
        all_reach = jnp.all(arm_ok | ~valid)
        finite = jnp.all(jnp.isfinite(stick_pos)) & jnp.all(jnp.isfinite(arm_q)) & jnp.all(jnp.isfinite(lengths))
        status = jnp.select(
            [~jnp.any(cand.grasp_ok), ~jnp.any(usable), n_steps > cfg.max_steps, ~finite, ~all_reach,
             jnp.any(paths.min_clearance < 0.0)],
            [STATUS_CODE[s] for s in ("no reachable grasp", "target unreachable", "trajectory too long",
                                      "non-finite result", "path leaves the arm's reach", "path collides")],
            STATUS_CODE["ok"]).astype(jnp.int32)
        traj = Trajectory(time=time, arm_q=arm_q, arm_reachable=arm_ok, stick_pos=stick_pos, stick_quat=stick_quat,
                          phi=phi, object_pos=object_pos, object_quat=object_quat, object_vel=object_vel,
                          phase=phase.astype(jnp.int32), contact=contact, n_steps=jnp.minimum(n_steps, cfg.max_steps))
        stick_clear = paths.min_clearance
        return PlanResult(trajectory=traj, status=status, candidate_bins=cand.bins, p_config=cand.p_config,
                          p_reach=cand.p_reach, continuity=cand.continuity, ik_ok=usable, chosen=chosen,
                          durations=durations, path_length=lengths, path_clearance=stick_clear,
                          release_velocity=release_vel)

    def _plan_impl(self, params, query: PlanQuery, key: jax.Array, throw: bool = False) -> PlanResult:
        sel = self.select(params, query, throw)
        return self.assemble(sel, self.optimize_paths(sel, query, key), query, throw)

    def stage_functions(self) -> dict[str, Any]:
        """The three stages jitted separately (for the latency breakdown): grasp, paths, trajectory.
        Built once per planner, so a sequence of queries compiles each stage once."""
        return self._stages

    # ------------------------------------------------------------ host API
    def plan(self, query: PlanQuery, key: jax.Array | None = None, throw: bool = False) -> PlanResult:
        """Plan one query (validated first); the result's ``status`` says whether it is usable."""
        validate_query(query, throw)
        key = jax.random.key(0) if key is None else key
        return self.plan_jitted(self.params, query, key, throw=throw)


def validate_query(query: PlanQuery, throw: bool = False) -> None:
    """Refuse NaN poses, objects outside the size table, objects or targets off the table."""
    check_shape(query.shape)
    for name in ("object_pos", "object_yaw", "target_pos", "stick_pos", "stick_quat", "stick_phi", "arm_q"):
        value = np.asarray(getattr(query, name))
        if not np.all(np.isfinite(value)):
            raise ConfigError(f"{name}={value.tolist()} is not finite")
    (x0, x1), (y0, y1) = TABLE_XY
    for name in ("object_pos",) + (() if throw else ("target_pos",)):
        p = np.asarray(getattr(query, name))
        if not (x0 <= p[0] <= x1 and y0 <= p[1] <= y1):
            raise ConfigError(f"{name}={p.tolist()} is off the table; allowed x ∈ [{x0}, {x1}], y ∈ [{y0}, {y1}] m")
    if throw:
        p, t = np.asarray(query.object_pos), np.asarray(query.target_pos)
        if np.linalg.norm((t - p)[:2]) < 0.1:
            raise ConfigError(f"throw target {t.tolist()} is within 0.1 m of the object; move it instead")
    if abs(np.linalg.norm(np.asarray(query.stick_quat)) - 1.0) > 1e-3:
        raise ConfigError(f"stick_quat={np.asarray(query.stick_quat).tolist()} is not a unit quaternion")


def make_query(shape: ObjectShape, object_xy: tuple[float, float], object_yaw: float, target_xy: tuple[float, float],
               stick_pos: np.ndarray, stick_quat: np.ndarray, arm_q: np.ndarray, stick_phi: float = 0.0,
               obstacle_centres: np.ndarray | None = None, obstacle_radii: np.ndarray | None = None,
               target_z: float | None = None) -> PlanQuery:
    """A query with the object resting on the table at ``object_xy`` and the target CoM at
    ``target_xy`` (at the object's rest height unless ``target_z`` is given)."""
    h = float(rest_height(shape))
    centres = np.zeros((0, 3), np.float32) if obstacle_centres is None else np.asarray(obstacle_centres, np.float32)
    radii = np.zeros((0,), np.float32) if obstacle_radii is None else np.asarray(obstacle_radii, np.float32)
    return PlanQuery(shape=shape, object_pos=jnp.array([*object_xy, h], jnp.float32),
                     object_yaw=jnp.asarray(object_yaw, jnp.float32),
                     target_pos=jnp.array([*target_xy, h if target_z is None else target_z], jnp.float32),
                     stick_pos=jnp.asarray(stick_pos, jnp.float32), stick_quat=jnp.asarray(stick_quat, jnp.float32),
                     stick_phi=jnp.asarray(stick_phi, jnp.float32), arm_q=jnp.asarray(arm_q, jnp.float32),
                     obstacles=Obstacles(jnp.asarray(0.0), jnp.asarray(centres), jnp.asarray(radii)))
