"""The relocation task env (issue 12): stepping against native MuJoCo, reward terms on a known
state, the reference state's velocities, the curriculum, the success rule, one compile for any
task bank, refusals. A synthetic plan (the arm turning its wrist over a box on the table) keeps
it free of the planner and the grip IK."""
from __future__ import annotations

import dataclasses
import json
import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_chop.control.relocation import (DriveDoesNotOpen, RelocationConfig, RelocationEnv, RelocationGrip, body_rates,
                                         curriculum, draw_starts, judge, make_tasks, with_episode_len)
from mjx_chop.errors import ConfigError
from mjx_chop.planner.arm_ik import forward
from mjx_chop.planner.grasp import KINDS
from mjx_chop.planner.plan import PHASES
from mjx_chop.rotations import mat_to_quat, quat_mul
from mjx_chop.scene.builder import STICK_NAMES

L = 30  # plan steps
NATIVE_TOL = 1e-6  # qpos, env step vs MjData stepped with the same targets
BOX = (0.015, 0.015, 0.015)
ARCCOS_F32 = 1e-3  # rad: arccos of a float32 dot product of equal unit vectors is ~3e-4, not 0


@pytest.fixture(scope="module")
def env() -> RelocationEnv:
    return RelocationEnv(RelocationConfig(n_starts=4, impl="c", nthread=1, settle_steps=5))


def _grip(env: RelocationEnv) -> RelocationGrip:
    """The scene keyframe's grip (no IK): sticks where the keyframe holds them, no contacts."""
    m = env.mj_model
    key = m.key("grip")
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, key.id)
    mujoco.mj_forward(m, d)
    pos = np.stack([d.sensor(f"{s}_pos").data.copy() for s in STICK_NAMES])
    quat = np.stack([d.sensor(f"{s}_quat").data.copy() for s in STICK_NAMES])
    f = env.n_fingers
    return RelocationGrip(qpos=key.qpos.copy(), ctrl=key.ctrl.copy(), stick_pos_palm=pos, stick_quat_palm=quat,
                          contact_local=np.zeros((f, 3)), contact_stick=np.zeros(f, int), contact_mask=np.zeros(f),
                          dq_dphi=np.zeros(env.n_hand), direction=np.zeros(env.n_hand), phi_scale=0.13)


def _plans(env: RelocationEnv, grip: RelocationGrip, n: int = 2) -> dict[str, np.ndarray]:
    """n plans: the wrist turns at 0.3 rad/s from the keyframe arm; sticks follow the palm; the
    box rests on the table at (0.05, 0.01·i)."""
    arm0 = grip.qpos[env.arm_qadr]
    t = np.arange(L) * 0.01
    out = {k: [] for k in ("arm_q", "stick_pos", "stick_quat", "object_pos", "object_quat", "phi", "phase")}
    for i in range(n):
        arm = np.repeat(arm0[None], L, axis=0)
        arm[:, 6] += 0.3 * (1 + i) * t
        p, r = jax.vmap(forward)(jnp.asarray(arm, jnp.float32))
        p, r = np.asarray(p), np.asarray(r)
        out["arm_q"].append(arm)
        out["stick_pos"].append(p[:, None] + np.einsum("lij,kj->lki", r, grip.stick_pos_palm))
        pq = np.asarray(mat_to_quat(jnp.asarray(r)))
        out["stick_quat"].append(np.asarray(quat_mul(jnp.asarray(np.repeat(pq[:, None], 2, 1)),
                                                     jnp.asarray(np.broadcast_to(grip.stick_quat_palm, (L, 2, 4))))))
        out["object_pos"].append(np.tile([0.05, 0.01 * i, env.rest_z], (L, 1)))
        out["object_quat"].append(np.tile([1.0, 0, 0, 0], (L, 1)))
        out["phi"].append(np.zeros(L))
        out["phase"].append(np.zeros(L, int))
    plans = {k: np.asarray(v) for k, v in out.items()}
    plans |= {"n_steps": np.full(n, L), "object_kind": np.full(n, KINDS.index("box")),
              "object_sizes": np.tile(BOX, (n, 1)), "target_pos": np.tile([0.08, 0.02, env.rest_z], (n, 1))}
    return plans


@pytest.fixture(scope="module")
def tasks(env):
    grip = _grip(env)
    return make_tasks(env, grip, _plans(env, grip), jax.random.key(0))


def test_step_matches_native_mujoco(env, tasks) -> None:
    """The env's steps are MuJoCo's: replaying its PD targets on an MjData from the same start
    gives the same states; the arm's targets are the plan's with velocity feed-forward."""
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    s = reset(jax.random.key(0), tasks, 0)
    task = int(s.info["task"])
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(s.pipeline_state.qpos)
    d.qvel[:] = np.asarray(s.pipeline_state.qvel)
    np.testing.assert_allclose(d.qvel[env.arm_dofadr], np.asarray(tasks.arm_vel[task, int(s.info["t"])]), atol=1e-6)
    rng = np.random.default_rng(0)
    for k in range(6):
        s = step(s, jnp.asarray(rng.normal(size=env.action_size), jnp.float32), tasks)
        ctrl = np.asarray(s.pipeline_state.ctrl)
        t = int(s.info["t"])
        np.testing.assert_allclose(ctrl[env.arm_actuators], np.clip(np.asarray(tasks.arm_target[task, t]),
                                   m.actuator_ctrlrange[env.arm_actuators, 0], m.actuator_ctrlrange[env.arm_actuators, 1]), atol=1e-6)
        d.ctrl[:] = ctrl
        for _ in range(env.config.scene.n_substeps):
            mujoco.mj_step(m, d)
        np.testing.assert_allclose(np.asarray(s.pipeline_state.qpos), d.qpos, atol=NATIVE_TOL)
    assert float(s.done) == 0.0  # the slow wrist turn keeps the grip


def test_reward_terms_on_a_known_state(env, tasks) -> None:
    """At the planned state every error is 0; moving the box 1 cm costs 40 · 0.01 on obj_pos
    alone, moving a stick 1 cm costs 40 · 0.01 on chop_pos; a stick 5 cm out of the hand is lost."""
    s = jax.jit(env.reset)(jax.random.key(0), tasks, 0)
    task, t = s.info["task"], s.info["t"]
    p = s.pipeline_state
    terms = env._terms(p, tasks, task, t)
    for k in ("reward/hand", "reward/chop_pos", "reward/obj_pos"):
        assert abs(float(terms[k])) < 1e-5, (k, float(terms[k]))
    for k in ("reward/chop_rot", "reward/obj_rot"):  # 10 · Θ, Θ from a float32 arccos near 1
        assert abs(float(terms[k])) < 10 * ARCCOS_F32, (k, float(terms[k]))
    q = p.qpos.at[env.object_qadr].add(0.01)
    moved = env._terms(p.replace(qpos=q), tasks, task, t)
    assert float(moved["reward/obj_pos"]) == pytest.approx(-0.4, abs=1e-4)
    assert abs(float(moved["reward/chop_pos"])) < 1e-5 and float(moved["lost"]) == 0.0
    q = p.qpos.at[env.stick_qadr[1] + 2].add(0.01)
    moved = env._terms(p.replace(qpos=q), tasks, task, t)
    assert float(moved["reward/chop_pos"]) == pytest.approx(-0.4, abs=1e-4)
    # "lost" reads the palm-frame sensors: a stick 5 cm out of the hand after a forward pass
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(p.qpos)
    d.qpos[env.stick_qadr[1] + 2] -= 0.05
    mujoco.mj_forward(m, d)
    far = p.replace(qpos=jnp.asarray(d.qpos, jnp.float32), sensordata=jnp.asarray(d.sensordata, jnp.float32))
    assert float(env._terms(far, tasks, task, t)["lost"]) == 1.0
    assert s.obs.shape == (env.observation_size,) and bool(jnp.all(jnp.isfinite(s.obs)))
    # the two reward forms on the moved box's terms: exp of the sum, or the mean of the exps
    moved = env._terms(p.replace(qpos=p.qpos.at[env.object_qadr].add(0.01)), tasks, task, t)
    logs = np.array([float(moved[f"reward/{k}"]) for k in ("hand", "chop_pos", "chop_rot", "obj_pos", "obj_rot", "contact")])
    assert env.config.reward_form == "terms"
    assert float(env.reward(moved)) == pytest.approx(np.mean(np.exp(logs)), rel=1e-5)
    assert float(env.reward(moved)) == pytest.approx((5 + np.exp(-0.4)) / 6, abs=1e-3)
    product_env = RelocationEnv(dataclasses.replace(env.config, reward_form="product"))
    assert float(product_env.reward(moved)) == pytest.approx(np.exp(logs.sum()), rel=1e-5)


CARRY_FROM = 10  # the synthetic plans' first carry step in the orientation-reference test
YAW = 0.3  # rad the box is turned about the vertical against its plan


def test_object_orientation_reference_is_replanned_at_the_grasp(env, tasks) -> None:
    """With ``object_rot_reference`` "grasp" the box turned 0.3 rad on the table before the
    plan's first carry step costs nothing from that step on (the offset is latched there and
    kept), and a start from a simulated state past the grasp takes the offset of the kept state
    at the grasp; with "plan" the same states cost 10 · 0.3 on obj_rot. Before the grasp both
    read the plan."""
    yaw = np.array([np.cos(YAW / 2), 0.0, 0.0, np.sin(YAW / 2)], np.float32)
    phase = np.asarray(tasks.phase).copy()
    phase[:, CARRY_FROM:] = PHASES.index("relocate")
    carrying = dataclasses.replace(tasks, phase=jnp.asarray(phase))
    a = env.object_qadr
    plan_env = RelocationEnv(dataclasses.replace(env.config, object_rot_reference="plan"))
    for e, cost_after in ((env, 0.0), (plan_env, -10 * YAW)):
        reset, step = jax.jit(e.reset), jax.jit(e.step)
        bank = dataclasses.replace(carrying, start_task=jnp.zeros(4, jnp.int32), start_t=jnp.full(4, CARRY_FROM - 3))
        s = reset(jax.random.key(0), bank, 0)
        turned = s.pipeline_state.qpos.at[a + 3:a + 7].set(jnp.asarray(quat_mul(jnp.asarray(yaw), s.pipeline_state.qpos[a + 3:a + 7])))
        s = s.replace(pipeline_state=e.base.backend.init(turned, s.pipeline_state.qvel, s.pipeline_state.ctrl, None))
        costs = []
        for _ in range(6):  # t = CARRY_FROM − 2 … CARRY_FROM + 3
            s = step(s, jnp.zeros(e.action_size), bank)
            costs.append(float(s.metrics["reward/obj_rot"]))
        assert costs[0] == pytest.approx(-10 * YAW, abs=0.05), (e.config.object_rot_reference, costs)
        assert all(c == pytest.approx(cost_after, abs=0.05) for c in costs[2:]), (e.config.object_rot_reference, costs)
        # a simulated start past the grasp: every kept state holds the box turned
        stride = e.config.simulated_stride
        sim_q = jnp.stack([e.planned_qpos(carrying, 0, k * stride) for k in range(L // stride + 1)])
        sim_q = sim_q.at[:, a + 3:a + 7].set(jnp.asarray(yaw))
        sim_bank = dataclasses.replace(carrying, sim_qpos=jnp.stack([sim_q, sim_q]),
                                       sim_qvel=jnp.zeros((2, sim_q.shape[0], e.mj_model.nv), jnp.float32),
                                       start_sim=jnp.ones(4, jnp.float32), start_task=jnp.zeros(4, jnp.int32),
                                       start_t=jnp.asarray([0, CARRY_FROM - 5, CARRY_FROM + 5, CARRY_FROM + 10], jnp.int32))
        cost = [float(e._terms(r.pipeline_state, sim_bank, 0, r.info["t"], r.info["object_offset"])["reward/obj_rot"])
                for r in (reset(jax.random.key(0), sim_bank, i) for i in range(4))]
        assert cost[1] == pytest.approx(-10 * YAW, abs=0.05) and cost[2] == pytest.approx(cost_after, abs=0.05), cost
        assert cost[3] == pytest.approx(cost_after, abs=0.05), cost


def test_reference_state_velocities_integrate_to_the_next_pose() -> None:
    """The body angular velocity given to a free joint at reset turns it onto the plan's next
    orientation in one control step (MuJoCo's own integrator)."""
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    angles = 0.02 * np.arange(5)
    quat = np.stack([np.r_[np.cos(a / 2), np.sin(a / 2) * axis] for a in angles])
    base = np.array([0.9, 0.1, -0.3, 0.3]) / np.linalg.norm([0.9, 0.1, -0.3, 0.3])
    quat = np.asarray(quat_mul(jnp.asarray(np.broadcast_to(base, quat.shape)), jnp.asarray(quat)))
    w = body_rates(quat, 0.01)
    m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body><freejoint/><geom size="0.1"/></body></worldbody></mujoco>')
    qpos = np.r_[0.0, 0.0, 0.0, quat[1]].astype(float)
    mujoco.mj_integratePos(m, qpos, np.r_[0.0, 0.0, 0.0, w[1]].astype(float), 0.01)
    np.testing.assert_allclose(qpos[3:], quat[2], atol=1e-6)


def test_curriculum_schedule() -> None:
    """Paper: 100 steps for the first 5000 epochs, then +100 every 500."""
    assert [curriculum(e, 100, 5000, 500, 100, 10 ** 6) for e in (0, 4999, 5000, 5499, 5500, 6000)] == \
        [100, 100, 200, 200, 300, 400]
    assert curriculum(10 ** 5, 100, 50, 10, 100, 400) == 400


def test_success_rule(env, tasks) -> None:
    """Judged settle_steps after the plan's end: near the goal and resting → success; near but
    moving, or far, → not."""
    goal = np.asarray(tasks.goal)
    steps = L + env.config.settle_steps
    pos = np.repeat(goal[None], steps, axis=0).copy()
    speed = np.zeros((steps, 2))
    pos[:, 1] += [0.03, 0.0, 0.0]  # task 1 ends 3 cm off
    played = {"object_pos": pos, "object_speed": speed, "reward": np.ones((steps, 2))}
    v = judge(env, tasks, played)
    assert v["success"].tolist() == [True, False]
    speed[:, 0] = 0.2
    assert judge(env, tasks, played)["success"].tolist() == [False, False]


def _lifting_plans(env: RelocationEnv, grip: RelocationGrip, lift: float) -> dict[str, np.ndarray]:
    """``_plans`` with phases (approach to step 10, grasp to 15, then the carry) and the object
    raised by ``lift`` m at step 20 of the carry (a triangle from 15 to 25)."""
    plans = _plans(env, grip)
    phase = np.full(L, PHASES.index("relocate"))
    phase[:10], phase[10:15] = PHASES.index("approach"), PHASES.index("grasp")
    plans["phase"] = np.tile(phase, (2, 1))
    up = lift * np.clip(1.0 - np.abs(np.arange(L) - 20) / 5.0, 0.0, None)
    plans["object_pos"] = plans["object_pos"].copy()
    plans["object_pos"][:, :, 2] += up
    return plans


def test_carried_rule(env) -> None:
    """Carried: at the plan's highest point of the carry the object is up by at least half the
    planned lift; not judged where the plan lifts it less than 3 mm."""
    from mjx_chop.control.relocation import CARRIED_SHARE_OF_LIFT, CARRY_JUDGED_LIFT

    grip = _grip(env)
    steps = L + env.config.settle_steps
    for lift, judged in ((0.01, True), (0.5 * CARRY_JUDGED_LIFT, False)):
        bank = make_tasks(env, grip, _lifting_plans(env, grip, lift), jax.random.key(0))
        planned = np.asarray(bank.object_pos)[:, 1:steps + 1].swapaxes(0, 1)  # step j holds t = j + 1
        pos = planned.copy()
        pos[:, 1, 2] = env.rest_z + (CARRIED_SHARE_OF_LIFT - 0.1) * lift  # task 1 stays low (pushed)
        played = {"object_pos": pos, "object_speed": np.zeros((steps, 2)), "reward": np.ones((steps, 2))}
        v = judge(env, bank, played)
        assert v["carry_judged"].tolist() == [judged, judged]
        assert v["carried"].tolist() == ([True, False] if judged else [False, False])
        if judged:
            np.testing.assert_allclose(v["planned_carry_height_m"], lift, rtol=1e-4)
            np.testing.assert_allclose(v["carry_height_m"], [lift, (CARRIED_SHARE_OF_LIFT - 0.1) * lift], rtol=1e-4)


def test_grasp_window_replays_the_env_targets(env) -> None:
    """The closing refinement's replay (``grasp_window`` + ``window_controls``) sets what the env
    sets at zero action over each grasp, starts where the open-loop play is at the grasp's
    first step, and moves only the closing part when w changes."""
    from mjx_chop.control.relocation import grasp_window, play_tasks, stick_tips, window_controls

    rng = np.random.default_rng(1)
    w = rng.normal(0, 0.01, env.action_size)
    grip = dataclasses.replace(_grip(env), direction=rng.normal(0, 0.01, env.action_size),
                               drive_phi=np.array([-1.0, 0.0, 0.1]), drive_scale=np.array([-10.0, 0.0, 1.0]),
                               close_direction=w, close_span=0.04)
    plans = _lifting_plans(env, grip, 0.01)
    phi = np.concatenate([np.linspace(0.0, 0.1, 11), np.linspace(0.1, 0.06, 5)[1:], np.full(L - 15, 0.06)])
    plans["phi"] = np.tile(phi, (2, 1))
    horizon = 12
    win = grasp_window(env, grip, plans, 0.007, 0.2, horizon)
    bank = make_tasks(env, grip, plans, jax.random.key(0))
    ctrl = jax.vmap(lambda k, t: env.ctrl(jnp.zeros(env.action_size), bank, k, t))
    k, t = np.meshgrid(np.arange(2), 10 + np.arange(horizon), indexing="ij")
    want = np.asarray(ctrl(jnp.asarray(k.ravel()), jnp.asarray(t.ravel()))).reshape(2, horizon, -1)
    same = window_controls(env, win, w[None])[0]
    np.testing.assert_allclose(same, want, atol=1e-5)
    other = window_controls(env, win, 3.0 * w[None])[0]
    hand = np.asarray(env.hand_actuators)
    lo, hi = env.mj_model.actuator_ctrlrange[hand, 0], env.mj_model.actuator_ctrlrange[hand, 1]
    free = (other[..., hand] > lo) & (other[..., hand] < hi) & (same[..., hand] > lo) & (same[..., hand] < hi)
    assert free.mean() > 0.8  # (a few keyframe targets sit at their range)
    np.testing.assert_allclose(((other - same)[..., hand])[free], (win.closing[..., None] * 2.0 * w)[free], atol=1e-5)
    assert np.all(other[..., np.asarray(env.arm_actuators)] == same[..., np.asarray(env.arm_actuators)])
    assert win.closing[:, -1].tolist() == pytest.approx([1.0, 1.0])  # (0.1 − 0.06) / span
    played = jax.jit(lambda tk: play_tasks(env, tk, None, 9))(bank)
    np.testing.assert_allclose(win.start_qpos, np.asarray(played["qpos"])[8], atol=1e-7)
    assert win.carry_step.tolist() == [5, 5]
    np.testing.assert_allclose(win.want_gap, 0.007 + 0.2 * 0.06)
    # the planned tips at the window's end are the sticks' tips of the planned state there
    end = jnp.full(2, 10 + horizon - 1)
    planned = np.asarray(jax.vmap(env.planned_qpos, in_axes=(None, 0, 0))(bank, jnp.arange(2), end))
    np.testing.assert_allclose(win.want_tips, stick_tips(env, planned), atol=1e-6)
    with pytest.raises(ConfigError, match="steps after its grasp"):
        grasp_window(env, grip, plans, 0.007, 0.2, 1000)


def test_closing_score_sees_a_pair_closed_beside_the_object() -> None:
    """``closing_score``: sticks at the plan's gap but beside the object cost their offset under
    "tips" and nothing under "gap"; the whole grasp moved with the object costs the object's
    error only under "tips"; a lost stick (NaN) costs the cap."""
    from mjx_chop.control.relocation import CLOSING_ERROR_CAP, GraspWindow, closing_errors, closing_score

    want_tips = np.array([[[0.30, 0.0105, 0.01], [0.30, -0.0105, 0.01]]])  # (1, 2, 3): 21 mm apart about the object
    want_obj = np.array([[0.30, 0.0, 0.0075]])
    win = GraspWindow(*([None] * 5), want_gap=np.array([0.021]), want_object=want_obj, carry_step=np.array([0]),
                      want_tips=want_tips)
    beside = want_tips + np.array([0.0, 0.015, 0.0])  # the pair 15 mm to the side, object in place
    np.testing.assert_allclose(closing_score(closing_errors(beside, want_obj, win), "gap"), [0.0], atol=1e-12)
    np.testing.assert_allclose(closing_score(closing_errors(beside, want_obj, win), "tips"), [0.015], atol=1e-12)
    moved = np.array([0.004, 0.0, 0.003])  # everything 5 mm off the plan, object still held as planned
    err = closing_errors(want_tips + moved, want_obj + moved, win)
    np.testing.assert_allclose(err["tips_about_object"], [0.0], atol=1e-12)
    np.testing.assert_allclose(closing_score(err, "tips"), [0.005], atol=1e-12)
    lost = np.full_like(want_tips, np.nan)
    assert closing_score(closing_errors(lost, want_obj, win), "tips").tolist() == [CLOSING_ERROR_CAP]
    far = closing_errors(want_tips + 1.0, want_obj, win)
    assert closing_score(far, "tips").tolist() == [CLOSING_ERROR_CAP]


def test_one_compile_for_any_bank_and_curriculum(env, tasks) -> None:
    """Other starts, another episode length and other plans are data: one compile."""
    step = jax.jit(env.step)
    s = env.reset(jax.random.key(0), tasks, 0)
    step(s, jnp.zeros(env.action_size), tasks)
    other = with_episode_len(draw_starts(env, tasks, jax.random.key(5)), 300)
    other = dataclasses.replace(other, arm_target=other.arm_target + 0.01)
    out = step(s, jnp.zeros(env.action_size), other)
    assert step._cache_size() == 1
    assert bool(jnp.all(jnp.isfinite(out.obs)))


def test_refusals(env) -> None:
    grip = _grip(env)
    plans = _plans(env, grip, 1)
    plans["object_kind"] = np.full(1, KINDS.index("sphere"))
    with pytest.raises(ConfigError, match="other objects"):
        make_tasks(env, grip, plans, jax.random.key(0))
    with pytest.raises(ConfigError):
        RelocationConfig(object_type="cone").validate()
    with pytest.raises(ConfigError):
        RelocationConfig(object_sizes=(0.05, 0.015, 0.015)).validate()
    from mjx_chop.jobs.relocate import RelocateRunConfig

    with pytest.raises(ConfigError, match="budget"):
        RelocateRunConfig(budget="huge").validate()
    with pytest.raises(ConfigError, match="num_epochs=0 must be ≥ 1"):
        RelocateRunConfig(num_epochs=0).validate()
    with pytest.raises(ConfigError):
        RelocateRunConfig(style="no-such-style").validate()
    with pytest.raises(ConfigError, match="max_joint_speed=0"):
        RelocateRunConfig(max_joint_speed=0).validate()
    # a run folder written before the integrator, armature and re-timing fields existed is read
    # as it ran, not with today's defaults
    old = RelocateRunConfig().to_dict()
    for k in ("opening_init_std", "max_joint_speed", "carry_height", "grip_candidates", "calibrate_drive", "open_s",
              "close_refine_tasks", "close_refine_iterations", "close_refine_horizon", "close_refine_target", "grip_source",
              "select_every_calls",
              "eval_replays", "eval_noise", "task_sampling_temperature", "sigma_start", "sigma_end"):
        old.pop(k)
    for k in ("integrator", "object_armature", "arm_action_scale", "simulated_starts", "simulated_stride",
              "close_action_scale", "hand_ctrl_margin", "object_rot_reference"):
        old["env"].pop(k)
    legacy = RelocateRunConfig.from_dict(old)
    assert (legacy.env.integrator, legacy.env.object_armature, legacy.max_joint_speed, legacy.opening_init_std,
            legacy.carry_height) == ("implicitfast", 0.0, None, 0.08, 0.0)
    assert (legacy.grip_candidates, legacy.calibrate_drive, legacy.open_s, legacy.env.arm_action_scale) == (0, False, None, 0.0)
    assert (legacy.env.simulated_starts, legacy.env.simulated_stride, legacy.env.close_action_scale) == (0.0, 5, 0.0)
    assert (legacy.close_refine_tasks, legacy.close_refine_horizon, legacy.env.hand_ctrl_margin) == (0, 60, 0.0)
    assert legacy.close_refine_target == "gap"
    assert legacy.grip_source == "search" and RelocateRunConfig().grip_source == "auto"
    assert legacy.env.object_rot_reference == "plan" and legacy.select_every_calls == 0
    assert legacy.eval_replays == 1 and legacy.task_sampling_temperature is None
    assert (legacy.ppo().sigma_start, legacy.ppo().sigma_end) == (0.2, 0.05)
    assert (RelocateRunConfig().ppo().sigma_start, RelocateRunConfig(budget="paper").ppo().sigma_start) == (0.05, 0.1)
    assert legacy.ppo().mean_cost == 0.0 and legacy.selection_gains == (1.0,)
    for budget in ("cpu", "paper"):
        assert RelocateRunConfig(budget=budget, policy_mean_cost=0.5).ppo().mean_cost == 0.5
    with pytest.raises(ConfigError, match="policy_mean_cost=-1"):
        RelocateRunConfig(policy_mean_cost=-1.0).validate()
    with pytest.raises(ConfigError, match="sigma_start=0 and sigma_end=0.02 must be > 0"):
        RelocateRunConfig(sigma_start=0).validate()
    with pytest.raises(ConfigError, match=r"sequence_retreat=-0.01 must be in \[0, 0.1\] m"):
        RelocateRunConfig(sequence_retreat=-0.01).validate()
    with pytest.raises(ConfigError, match="hand_ctrl_margin=-0.1"):
        RelocationConfig(hand_ctrl_margin=-0.1).validate()
    with pytest.raises(ConfigError, match="object_rot_reference='tips' is not allowed; allowed: plan, grasp"):
        RelocationConfig(object_rot_reference="tips").validate()
    with pytest.raises(ConfigError, match="reward_form='sum' is not allowed; allowed: product, terms"):
        RelocationConfig(reward_form="sum").validate()
    with pytest.raises(ConfigError, match="select_every_calls=-1 must be an integer ≥ 0"):
        RelocateRunConfig(select_every_calls=-1).validate()
    with pytest.raises(ConfigError, match="close_refine_tasks=-1"):
        RelocateRunConfig(close_refine_tasks=-1).validate()
    with pytest.raises(ConfigError, match="close_refine_horizon=0"):
        RelocateRunConfig(close_refine_horizon=0).validate()
    with pytest.raises(ConfigError, match="close_refine_target='gaps' is not allowed; allowed: tips, gap"):
        RelocateRunConfig(close_refine_target="gaps").validate()
    with pytest.raises(ConfigError, match="close_refine_iterations=0"):
        RelocateRunConfig(close_refine_iterations=0).validate()
    with pytest.raises(ConfigError, match="needs calibrate_drive"):
        RelocateRunConfig(calibrate_drive=False).validate()
    RelocateRunConfig(calibrate_drive=False, close_refine_tasks=0).validate()
    with pytest.raises(ConfigError, match="eval_replays=0 must be an integer ≥ 1"):
        RelocateRunConfig(eval_replays=0).validate()
    with pytest.raises(ConfigError, match="eval_noise=-0.1 must be ≥ 0"):
        RelocateRunConfig(eval_noise=-0.1).validate()
    with pytest.raises(ConfigError, match="task_sampling_temperature=0.1 must be > 0 with select_every_calls > 0"):
        RelocateRunConfig(task_sampling_temperature=0.1, select_every_calls=0).validate()
    with pytest.raises(ConfigError, match="task_sampling_temperature=0 must be > 0"):
        RelocateRunConfig(task_sampling_temperature=0).validate()
    assert RelocateRunConfig.from_dict(RelocateRunConfig().to_dict()) == RelocateRunConfig()
    # a removed option reads when it held its no-op value, and is refused otherwise
    removed = RelocateRunConfig().to_dict()
    removed["env"]["squeeze_gain"] = 1.0
    assert RelocateRunConfig.from_dict(removed) == RelocateRunConfig()
    removed["env"]["squeeze_gain"] = 3.0
    with pytest.raises(ConfigError, match="squeeze_gain"):
        RelocateRunConfig.from_dict(removed)


def tiny_relocation_run(env: RelocationEnv | None = None):
    """(env, run config, setup function) of a two-task relocation run with a tiny trainer (the
    synthetic setup above: no planning, no IK); shared with the two-process test's worker."""
    from mjx_chop.jobs.relocate import RelocateRunConfig

    env = env or RelocationEnv(RelocationConfig(n_starts=4, impl="c", nthread=1, settle_steps=5))
    grip = _grip(env)
    plans = _plans(env, grip, 2)

    def fake_setup(config, progress):
        return {"env": env, "grip": grip, "train_plans": plans, "eval_plans": plans, "throw_plans": {}, "timings_s": {},
                "planned_share": 1.0, "status_counts": {"ok": 2}, "opening": {}}

    tiny = (("num_envs", 4), ("unroll_length", 8), ("minibatch_size", 16), ("updates_per_epoch", 1),
            ("epochs_per_call", 1), ("num_epochs", 2), ("stagger_starts", False))
    cfg = RelocateRunConfig(train_tasks=2, eval_tasks=2, throw_tasks=0, env=env.config, ppo_changes=tiny, curriculum_first_epochs=1,
                            curriculum_every=1, curriculum_step=10, curriculum_longest=300)
    return env, cfg, fake_setup


def test_task_importance_sampling_draws_the_low_reward_tasks(env, tasks) -> None:
    """``task_logits`` from a selection row's per-task rewards: P ∝ exp(−r/τ); ``draw_starts``
    draws the start tasks with them (a task 10 τ better-rewarded is ~e^10 times rarer)."""
    from mjx_chop.jobs.relocate import task_logits

    logits = task_logits({"task_reward_per_step": [0.8, 0.3]}, 0.05)
    np.testing.assert_allclose(np.asarray(logits), [-10.0, 0.0], atol=1e-5)
    big = RelocationEnv(dataclasses.replace(env.config, n_starts=512))
    drawn = np.asarray(draw_starts(big, dataclasses.replace(tasks, task_logits=logits), jax.random.key(0)).start_task)
    assert (drawn == 1).all()  # P(task 0) = 4.5e-5 per draw
    even = np.asarray(draw_starts(big, dataclasses.replace(tasks, task_logits=jnp.zeros(2)), jax.random.key(0)).start_task)
    assert 0.4 < (even == 0).mean() < 0.6


def test_mean_gain_scales_the_residual_before_its_soft_bound_and_nothing_else() -> None:
    """``with_mean_gain``: the policy mean becomes m·(g·x)/(1+|g·x|) for the unscaled pre-squash
    x; σ and the value net are untouched; gain 1 is the same parameters."""
    from brax.training.agents.ppo import losses as ppo_losses
    from brax.training.agents.ppo import networks as ppo_networks

    from mjx_chop.jobs.relocate import with_mean_gain

    m = 7.0
    net = ppo_networks.make_ppo_networks(5, 3, policy_hidden_layer_sizes=(16,), value_hidden_layer_sizes=(16,),
                                         distribution_type="normal", noise_std_type="scalar", init_noise_std=0.05,
                                         mean_clip_scale=m)
    k1, k2, k3 = jax.random.split(jax.random.key(0), 3)
    params = ppo_losses.PPONetworkParams(policy=net.policy_network.init(k1), value=net.value_network.init(k2))
    obs = 3.0 * jax.random.normal(k3, (64, 5))
    mean, std = net.policy_network.apply(None, params.policy, obs)
    x = mean / (m - jnp.abs(mean))  # invert μ = m·x/(1+|x|)
    assert float(jnp.max(jnp.abs(x))) > 0.1  # not only the linear range
    for g in (0.5, 1.5):
        scaled = with_mean_gain(params, g)
        mean_g, std_g = net.policy_network.apply(None, scaled.policy, obs)
        np.testing.assert_allclose(np.asarray(mean_g), np.asarray(m * g * x / (1 + jnp.abs(g * x))), rtol=1e-4, atol=1e-6)
        np.testing.assert_array_equal(np.asarray(std_g), np.asarray(std))
        assert jax.tree.all(jax.tree.map(lambda a, b: bool((a == b).all()), scaled.value, params.value))
    assert with_mean_gain(params, 1.0) is params
    # one part of the action: only its outputs change, to exactly zero with gain 0
    channels = np.array([False, True, False])
    off = with_mean_gain(params, 0.0, channels)
    mean_off, std_off = net.policy_network.apply(None, off.policy, obs)
    np.testing.assert_array_equal(np.asarray(mean_off[:, 1]), 0.0)
    np.testing.assert_array_equal(np.asarray(mean_off[:, ::2]), np.asarray(mean[:, ::2]))
    np.testing.assert_array_equal(np.asarray(std_off), np.asarray(std))


def test_action_channels_split_the_action_in_order(env) -> None:
    """``action_channels``: hand, arm, closing, in the order the env reads the action, covering it
    once; absent parts absent."""
    both = RelocationEnv(dataclasses.replace(env.config, arm_action_scale=0.01, close_action_scale=0.25))
    parts = both.action_channels
    assert list(parts) == ["hand", "arm", "close"]
    assert [np.flatnonzero(m).tolist() for m in parts.values()] == [
        list(range(both.n_hand)), list(range(both.n_hand, both.n_hand + 7)), [both.n_hand + 7]]
    assert sum(m.astype(int) for m in parts.values()).tolist() == [1] * both.action_size
    assert list(env.action_channels) == ["hand"] and env.action_channels["hand"].all()


def test_relocate_job_resumes_to_the_same_result_and_plays(env, tmp_path) -> None:
    """A run stopped after one call and resumed ends where an uninterrupted one does (with task
    importance sampling); the saved policy reloads (``mjx-chop play``); the held-out evaluation
    is the mean over its replays, the first deterministic, the others perturbed; a folder of
    another config is refused."""
    from mjx_chop.jobs.relocate import play, run_relocate

    _, cfg, fake_setup = tiny_relocation_run(env)
    cfg = dataclasses.replace(cfg, task_sampling_temperature=0.05, eval_replays=3, eval_noise=0.05,
                              selection_gains=(1.0, 0.5))
    a, b = tmp_path / "a", tmp_path / "b"
    assert run_relocate(cfg, str(a), str(a / "res"), progress=False, stop_after=1, make_setup=fake_setup, sequences=0) == \
        {"stopped_after_calls": 1}
    resumed = run_relocate(cfg, str(a), str(a / "res"), progress=False, make_setup=fake_setup, sequences=0)
    straight = run_relocate(cfg, str(b), str(b / "res"), progress=False, make_setup=fake_setup, sequences=0)
    assert [r["reward_per_step"] for r in resumed["history"]] == [r["reward_per_step"] for r in straight["history"]]
    assert [r["episode_len"] for r in straight["history"]] == [100, 110]
    assert resumed["policy"]["reward_per_step"] == straight["policy"]["reward_per_step"]
    assert len(straight["selection"][0]["task_reward_per_step"]) == 2
    rep = straight["policy"]["replays"]
    assert rep["count"] == 3 and rep["success_rates"][0] == straight["policy"]["success_rate"]
    assert straight["policy_success"] == pytest.approx(np.mean(rep["success_rates"]))
    assert straight["policy_success_deterministic"] == straight["policy"]["success_rate"]
    assert rep["mean_reward_per_step"][0] == pytest.approx(straight["policy"]["mean_reward_per_step"])
    assert len(set(rep["mean_reward_per_step"])) == 3  # each replay perturbed by its own draws
    assert straight["open_loop"]["replays"] == resumed["open_loop"]["replays"]
    assert (a / "res" / "eval.json").exists() and (a / "res" / "rollout.gif").exists()
    # policy selection: the initial and the last policy evaluated on the training tasks (here the
    # held-out plans too), the best kept — its held-out reward is its selection reward
    assert [q["epoch"] for q in straight["selection"]] == [0, 2] and resumed["selection"] == straight["selection"]
    best = max(straight["selection"], key=lambda q: (q["success"], q["reward_per_step"]))
    assert straight["selected_epoch"] == best["epoch"] and straight["selected_gain"] == best["gain"]
    for q in straight["selection"]:  # each selection played the policy at every gain, kept the best
        assert [g["gain"] for g in q["by_gain"]] == list(cfg.selection_gains) == [1.0, 0.5]
        top = max(q["by_gain"], key=lambda g: (g["success"], g["reward_per_step"]))
        assert (q["gain"], q["reward_per_step"]) == (top["gain"], top["reward_per_step"])
    assert len({g["reward_per_step"] for g in straight["selection"][-1]["by_gain"]}) == 2  # the gain changed the play
    assert straight["policy"]["mean_reward_per_step"] == pytest.approx(best["reward_per_step"], rel=1e-6)
    assert (b / "final_policy.msgpack").exists() and (b / "policy.msgpack").exists()
    played = play(str(b), str(tmp_path / "play.gif"), 1)
    assert os.path.exists(played["gif"]) and played["distance_m"] == straight["policy"]["distance_m"][1]
    with pytest.raises(ConfigError, match="another config"):
        run_relocate(dataclasses.replace(cfg, seed=1), str(a), str(a / "res"), progress=False, make_setup=fake_setup)
    # a run trained with other PPO settings (a budget default changed since) is refused too
    import json

    stored = json.loads((a / "config.json").read_text())
    stored["ppo"]["sigma_start"] = 0.5
    (a / "config.json").write_text(json.dumps(stored))
    with pytest.raises(ConfigError, match="another config"):
        run_relocate(cfg, str(a), str(a / "res"), progress=False, make_setup=fake_setup)


def test_relocate_job_keeps_the_policy_with_its_arm_actions_off_where_that_relocates_more(env, tmp_path) -> None:
    """``select_arm_off``: after training the kept policy is played on the training tasks as
    trained and with its arm outputs zeroed; the better one (``selection_score``) is the saved
    and evaluated policy, and a rerun of the finished run keeps the same choice and result."""
    from mjx_chop.jobs.relocate import POLICY, load_policy, relocation_program, run_relocate, selection_score

    arm_env = RelocationEnv(dataclasses.replace(env.config, n_starts=4, impl="c", nthread=1, settle_steps=5,
                                                arm_action_scale=0.01))
    _, cfg, fake_setup = tiny_relocation_run(arm_env)
    cfg = dataclasses.replace(cfg, eval_replays=1)
    out = run_relocate(cfg, str(tmp_path / "a"), str(tmp_path / "res"), progress=False, make_setup=fake_setup, sequences=0)
    chosen = out["arm_selection"]
    assert chosen["arm_off_kept"] == (selection_score(chosen["arm_off"]) > selection_score(chosen["as_trained"]))
    kept = "arm_off" if chosen["arm_off_kept"] else "as_trained"
    # the training tasks are the held-out ones here: the held-out play is the kept variant's play
    assert out["policy"]["mean_reward_per_step"] == pytest.approx(chosen[kept]["reward_per_step"], rel=1e-6)
    assert chosen["as_trained"]["reward_per_step"] != chosen["arm_off"]["reward_per_step"]  # the arm outputs mattered
    tr = relocation_program(arm_env, cfg.ppo())[0]
    head = load_policy(str(tmp_path / "a" / POLICY), arm_env, tr)[1].policy["params"]["Dense_0"]
    arm = arm_env.action_channels["arm"]
    assert (not np.any(np.asarray(head["kernel"])[:, arm])) == chosen["arm_off_kept"]
    again = run_relocate(cfg, str(tmp_path / "a"), str(tmp_path / "res"), progress=False, make_setup=fake_setup, sequences=0)
    assert again["arm_selection"] == chosen and again["policy"]["success"] == out["policy"]["success"]
    assert again["policy"]["mean_reward_per_step"] == out["policy"]["mean_reward_per_step"]
    off = run_relocate(dataclasses.replace(cfg, select_arm_off=False), str(tmp_path / "b"), str(tmp_path / "res_b"),
                       progress=False, make_setup=fake_setup, sequences=0)
    assert off["arm_selection"] is None
    assert off["policy"]["mean_reward_per_step"] == pytest.approx(chosen["as_trained"]["reward_per_step"], rel=1e-6)


def test_grip_check_and_held_targets_on_the_keyframe_grip(env) -> None:
    """``check_settled_grip`` tells a held grip from a dropped one (and ranks it first);
    ``hold_offsets`` with zero offsets is MjData stepped with the same targets; the drive
    calibration refuses a drive that does not open the sticks."""
    from mjx_chop.control.relocation import (GripCheck, calibrate_drive_scale, check_settled_grip, hold_offsets,
                                             stick_tips)
    from mjx_chop.grip.styles import parse_style

    grip = _grip(env)
    style = parse_style("standard")
    held = check_settled_grip(env, style, grip.qpos, grip.ctrl, hold_steps=20)
    assert held.held and held.realized <= 4 and held.stick_overlap_m >= 0.0
    moved = grip.qpos.copy()
    moved[env.stick_qadr[0] + 2] += 0.05  # the upper stick 5 cm above the hand
    dropped = check_settled_grip(env, style, moved, grip.ctrl, hold_steps=20)
    assert not dropped.held
    assert held.rank(4) < dropped.rank(4)
    assert GripCheck(True, 4, 0, 0.0, 0.01).rank(4) < GripCheck(True, 3, 0, 0.0, 0.001).rank(4)  # contacts before gap

    steps = 10
    q = hold_offsets(env, grip.qpos, grip.ctrl, np.zeros((1, env.action_size)), ramp_steps=5, hold_steps=steps - 5)[0]
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = grip.qpos
    d.ctrl[:] = grip.ctrl
    mujoco.mj_forward(m, d)
    for _ in range(steps * int(round(env.config.scene.ctrl_dt / m.opt.timestep))):
        mujoco.mj_step(m, d)
    np.testing.assert_allclose(q, d.qpos, atol=1e-9)
    mujoco.mj_forward(m, d)  # body poses of the final qpos
    tips = stick_tips(env, d.qpos)
    for k, s in enumerate(STICK_NAMES):
        body = d.body(s)
        np.testing.assert_allclose(tips[k], body.xpos + env.config.scene.stick_half_length * body.xmat.reshape(3, 3)[:, 0],
                                   atol=1e-9)
    with pytest.raises(DriveDoesNotOpen, match="does not open"):
        calibrate_drive_scale(env, grip.qpos, grip.ctrl, np.zeros(env.action_size), 0.03, 0.2,
                              scales=np.array([0.0, 1.0, 2.0]))


def test_a_grip_whose_drive_does_not_open_is_passed_over() -> None:
    """``pick_grip`` tries the ranked grips in order: a grip whose drive does not open is passed
    over (and recorded), the first ``wanted`` that open are returned in rank order, the record's
    ``chosen`` / ``check`` the first of them; when none of the first ``max_tries`` opens, a
    ConfigError names the reason. ``best_trial`` keeps the most open-loop relocations, then the
    higher reward, then the better rank."""
    from mjx_chop.jobs.relocate import best_trial, pick_grip

    choices = [(7, np.full(5, 0.1), np.zeros(30), np.zeros((5, 3))), (3, np.full(5, 0.11), np.ones(30), np.zeros((5, 3))),
               (5, np.full(5, 0.12), np.ones(30), np.zeros((5, 3))), (9, np.full(5, 0.13), np.ones(30), np.zeros((5, 3)))]
    record = {"chosen": 7, "check": {"tip_gap_m": 0.007}, "_checks": {7: {"tip_gap_m": 0.007}, 3: {"tip_gap_m": 0.009},
                                                                       5: {"tip_gap_m": 0.012}, 9: {"tip_gap_m": 0.02}}}
    tried = []

    def opens_from_011(x, q_hand, points):
        tried.append(float(x[0]))
        if x[0] < 0.105:
            raise DriveDoesNotOpen("the hand's drive does not open the sticks")
        return f"drive {x[0]:.2f}"

    opened, rec = pick_grip(choices, dict(record), opens_from_011)
    assert [(c[0], out) for c, out in opened] == [(3, "drive 0.11")] and tried == [0.1, 0.11]
    assert opened[0][0][2][0] == 1.0 and rec["chosen"] == 3 and rec["check"] == {"tip_gap_m": 0.009}
    assert [r["candidate"] for r in rec["drive_rejected"]] == [7]
    tried.clear()
    opened, rec = pick_grip(choices, dict(record), opens_from_011, wanted=2)
    assert [c[0] for c, _ in opened] == [3, 5] and tried == [0.1, 0.11, 0.12]  # stops once it has two
    opened, rec = pick_grip(choices[1:], dict(record), opens_from_011, wanted=5)
    assert [c[0] for c, _ in opened] == [3, 5, 9] and rec["drive_rejected"] == []

    def never(x, q_hand, points):
        tried.append(1)
        raise DriveDoesNotOpen("the hand's drive does not open the sticks")

    tried.clear()
    with pytest.raises(ConfigError, match="none of the 2 best-ranked grips"):
        pick_grip(choices, dict(record), never, max_tries=2)
    assert len(tried) == 2

    def broken(x, q_hand, points):
        raise ValueError("not a drive failure")

    with pytest.raises(ValueError):  # only a drive that does not open moves on
        pick_grip(choices, dict(record), broken)

    scores = [{"open_loop_success": 0.1, "reward_per_step": 0.7}, {"open_loop_success": 0.3, "reward_per_step": 0.5},
              {"open_loop_success": 0.3, "reward_per_step": 0.6}]
    assert best_trial(scores) == 2 and best_trial(scores[:2]) == 1 and best_trial([scores[1], scores[1]]) == 0


def test_drive_table_and_closing_drive_in_the_tasks(env) -> None:
    """The tasks' hand drive: s(φ)·v from the calibrated table (linear in between); with a closing
    direction w, s(max φ so far)·v + (max φ so far − φ)/span·w."""
    grip = _grip(env)
    rng = np.random.default_rng(0)
    v, w = rng.normal(0, 0.01, env.action_size), rng.normal(0, 0.01, env.action_size)
    table = dict(direction=v, drive_phi=np.array([-1.0, 0.0, 0.05, 0.1]), drive_scale=np.array([-10.0, 0.0, 0.5, 2.0]))
    plans = _plans(env, grip, n=1)
    phi = np.concatenate([np.linspace(0.0, 0.1, 11), np.linspace(0.1, 0.06, 5)[1:], np.full(L - 15, 0.06)])
    plans["phi"] = phi[None]
    lead = env.config.drive_lead_steps
    led = phi[np.minimum(np.arange(L) + lead, L - 1)]
    opened = make_tasks(env, dataclasses.replace(grip, **table), plans, jax.random.key(0))
    want = np.interp(led, table["drive_phi"], table["drive_scale"])[:, None] * v
    np.testing.assert_allclose(np.asarray(opened.drive)[0, :L], want, atol=1e-6)
    assert np.isclose(np.interp(0.075, table["drive_phi"], table["drive_scale"]), 1.25)
    closing = make_tasks(env, dataclasses.replace(grip, **table, close_direction=w, close_span=0.08), plans,
                         jax.random.key(0))
    widest = np.maximum.accumulate(led)
    want = (np.interp(widest, table["drive_phi"], table["drive_scale"])[:, None] * v
            + ((widest - led) / 0.08)[:, None] * w)
    np.testing.assert_allclose(np.asarray(closing.drive)[0, :L], want, atol=1e-6)
    assert np.allclose(np.asarray(closing.drive)[0, L - 1], 2.0 * v + 0.5 * w, atol=1e-6)
    # the hand reference: the opening branch while opening, then the closing drive's measured hand motion
    q0 = grip.qpos[np.asarray(env.base.hand_qadr)]
    np.testing.assert_allclose(np.asarray(closing.q_hand_ref)[0, :L], q0 + phi[:, None] * grip.dq_dphi, atol=1e-5)
    close_dq = rng.normal(0, 0.01, env.action_size)
    with_dq = make_tasks(env, dataclasses.replace(grip, **table, close_direction=w, close_span=0.08, close_dq=close_dq),
                         plans, jax.random.key(0))
    widest_ref = np.maximum.accumulate(phi)
    want_ref = q0 + widest_ref[:, None] * grip.dq_dphi + ((widest_ref - phi) / 0.08)[:, None] * close_dq
    np.testing.assert_allclose(np.asarray(with_dq.q_hand_ref)[0, :L], want_ref, atol=1e-5)
    np.testing.assert_allclose(np.asarray(with_dq.q_hand_ref)[0, L - 1], q0 + 0.1 * grip.dq_dphi + 0.5 * close_dq, atol=1e-5)
    np.testing.assert_allclose(np.asarray(with_dq.drive), np.asarray(closing.drive), atol=1e-7)  # the drive is unchanged


def test_shipped_grip_is_used_where_it_fits(env, tmp_path, monkeypatch) -> None:
    """``grip_source``: "auto" takes the hand's stored grip where it is of the run's style (and
    no ``grip_x`` asks the IK), "search" never, "shipped" always or refuses; ``grip_choices``
    then offers that grip alone, settled and checked, its hand pose as stored."""
    from mjx_chop.control.shipped_grip import ShippedGrip, save_relocation_grip
    from mjx_chop.grip.styles import parse_style
    from mjx_chop.jobs import relocate
    from mjx_chop.jobs.relocate import RelocateRunConfig
    from mjx_chop.scene.keyframe import load_grip_data

    q = load_grip_data("standard")["q_rad"]  # the keyframe's IK pose as a stand-in
    joints = env.kin.joint_names
    stored = ShippedGrip("1,1,1,2,0", np.full(5, 0.12), np.array([q[j] for j in joints]), np.zeros((5, 3)),
                         {"candidate": 3})
    path = str(tmp_path / "relocation_grip_standard.json")
    monkeypatch.setattr(relocate, "relocation_grip_path", lambda hand: path)
    standard, claws = parse_style("standard"), parse_style("dino-claws")
    assert relocate.shipped_grip(RelocateRunConfig(), env, standard) is None  # no file
    with pytest.raises(ConfigError, match="does not exist; use grip_source='search'"):
        relocate.shipped_grip(RelocateRunConfig(grip_source="shipped"), env, standard)
    save_relocation_grip(path, stored, "standard", joints)
    assert relocate.shipped_grip(RelocateRunConfig(), env, standard)[0] == path
    assert relocate.shipped_grip(RelocateRunConfig(grip_source="search"), env, standard) is None
    assert relocate.shipped_grip(RelocateRunConfig(grip_x=(0.11,) * 5), env, standard) is None
    assert relocate.shipped_grip(RelocateRunConfig(style="dino-claws"), env, claws) is None
    with pytest.raises(ConfigError, match="holds style 1,1,1,2,0, not dino-claws"):
        relocate.shipped_grip(RelocateRunConfig(style="dino-claws", grip_source="shipped"), env, claws)
    choices, rec = relocate.grip_choices(RelocateRunConfig(), env, None, standard)  # no IK needed
    assert [c[0] for c in choices] == [relocate.SHIPPED_CANDIDATE]
    assert np.array_equal(choices[0][2], stored.q_hand) and np.array_equal(choices[0][1], stored.x)
    assert (rec["source"], rec["shipped"], rec["chosen"]) == ("shipped", {"candidate": 3}, relocate.SHIPPED_CANDIDATE)
    assert rec["check"]["held"] and rec["_checks"] == {relocate.SHIPPED_CANDIDATE: rec["check"]}
    with pytest.raises(ConfigError, match="grip_source='stored' is not allowed; allowed: auto, shipped, search"):
        RelocateRunConfig(grip_source="stored").validate()
    with pytest.raises(ConfigError, match="cannot go with grip_source='shipped'"):
        RelocateRunConfig(grip_source="shipped", grip_x=(0.11,) * 5).validate()


def test_export_grip_keeps_the_runs_grip_or_refuses(env, tmp_path) -> None:
    """``export_grip`` re-solves a run's grip candidates and stores the chosen one only where it
    settles to the run's grip exactly; the stored file then loads as that candidate's IK pose."""
    from mjx_chop.control.relocation import make_relocation_grip
    from mjx_chop.control.shipped_grip import load_relocation_grip
    from mjx_chop.grip.styles import parse_style
    from mjx_chop.jobs import relocate
    from mjx_chop.jobs.relocate import RelocateRunConfig, choose_grip

    config = RelocateRunConfig(grip_candidates=3, grip_source="search")
    style = parse_style("standard")
    _, ik = relocate.grip_tracking_and_ik(config)
    choices, _ = choose_grip(config, env, ik, style)
    zeros = np.zeros(env.n_hand)
    for i, x, q, pts in choices[::-1]:  # the last-ranked that holds: the export takes the run's, whichever it is
        try:
            grip = make_relocation_grip(env, style, q, pts, zeros, zeros, 0.1)
            break
        except ConfigError:  # a candidate that drops a stick is no run's grip
            continue
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps(config.to_dict()))
    record = {"source": "search", "chosen": i, "x_m": np.round(x, 5).tolist(), "check": {"held": True}}
    relocate.save_setup(str(run / relocate.SETUP), {"grip": grip, "grip_choice": record})
    out = str(tmp_path / "grip.json")
    got = relocate.export_grip(str(run), out)
    assert got["candidate"] == i
    back = load_relocation_grip(out, "standard", env.kin.joint_names, 5)
    assert np.array_equal(back.q_hand, np.asarray(q, np.float64)) and np.array_equal(back.x, np.asarray(x, np.float64))
    assert back.style == "1,1,1,2,0" and back.record["candidate"] == i and back.record["grip_choice"]["check"] == {"held": True}
    moved = dataclasses.replace(grip, qpos=grip.qpos + 1e-6)
    relocate.save_setup(str(run / relocate.SETUP), {"grip": moved, "grip_choice": record})
    with pytest.raises(ConfigError, match="away from the run's grip"):
        relocate.export_grip(str(run), out)
    relocate.save_setup(str(run / relocate.SETUP), {"grip": grip, "grip_choice": record | {"source": "shipped"}})
    with pytest.raises(ConfigError, match="used the shipped grip already"):
        relocate.export_grip(str(run), out)
    with pytest.raises(ConfigError, match="holds no set-up relocation run"):
        relocate.export_grip(str(tmp_path / "nothing"), out)


def test_the_shipped_grip_settles_as_when_it_was_chosen(env) -> None:
    """The package's relocation grip settles in the relocation scene (native MuJoCo, from the
    stored pose: no IK) into the grip its run checked: the same contacts made, on the same
    sticks, the tips as far apart — on whatever CPU this runs."""
    from mjx_chop.control.relocation import check_settled_grip
    from mjx_chop.control.shipped_grip import load_relocation_grip, relocation_grip_path
    from mjx_chop.control.tracking import settle_grip
    from mjx_chop.grip.styles import parse_style
    from mjx_chop.scene.keyframe import ARM_KEYFRAME

    grip = load_relocation_grip(relocation_grip_path("standard"), "standard", env.kin.joint_names, 5)
    assert grip is not None and grip.style == "1,1,1,2,0"
    style = parse_style(grip.style)
    check = check_settled_grip(env, style, *settle_grip(env, style, grip.q_hand, np.asarray(ARM_KEYFRAME),
                                                        env.config.press))._asdict()
    recorded = grip.record["grip_choice"]["check"]
    assert check["held"] and (check["realized"], check["wrong_stick"]) == (recorded["realized"], recorded["wrong_stick"])
    assert check["tip_gap_m"] == pytest.approx(recorded["tip_gap_m"], abs=1e-5)
    assert check["stick_overlap_m"] == pytest.approx(recorded["stick_overlap_m"], abs=1e-5)


def test_choose_grip_takes_the_best_ranked_candidate(env) -> None:
    """``grip_candidates`` 0 → the style's default x; 3 → the candidates whose IK reaches every
    contact, in the order their settled grips rank, the first the record's ``chosen``; a given
    ``grip_x`` is used as is."""
    from mjx_chop.control.tracking import TrackingConfig, TrackingEnv
    from mjx_chop.grip.ik import GripIK
    from mjx_chop.grip.styles import parse_style
    from mjx_chop.jobs.relocate import RelocateRunConfig, choose_grip

    style = parse_style("standard")
    ik = GripIK(TrackingEnv(TrackingConfig()).mj_model, env.info)
    choices0, rec0 = choose_grip(RelocateRunConfig(grip_candidates=0), env, ik, style)
    assert len(choices0) == 1 and choices0[0][0] == 0
    np.testing.assert_allclose(choices0[0][1], ik.default_x(style), atol=1e-6)
    assert rec0["candidates"] == 1 and rec0["chosen"] == 0
    choices3, rec3 = choose_grip(RelocateRunConfig(grip_candidates=3), env, ik, style)
    i3, x3, q3, pts = choices3[0]
    assert rec3["candidates"] == 3 and q3.shape == (env.action_size,) and pts.shape == (5, 3) and x3.shape == (5,)
    assert [c["candidate"] for c in rec3["checks"]] == [c[0] for c in choices3] and i3 == rec3["chosen"]
    assert set(rec3["_checks"]) == {c[0] for c in choices3}
    chosen = rec3["check"]  # the chosen grip settled again: the check the ranking saw
    assert (not chosen["held"], chosen["tip_gap_m"]) == (rec3["checks"][0]["dropped"], pytest.approx(rec3["checks"][0]["tip_gap_m"], abs=1e-5))
    given = (0.11, 0.12, 0.12, 0.12, 0.13)
    choices_g, _ = choose_grip(RelocateRunConfig(grip_x=given), env, ik, style)
    np.testing.assert_allclose(choices_g[0][1], given, atol=1e-6)
    with pytest.raises(ConfigError, match="grip_x has 2"):
        RelocateRunConfig(grip_x=(0.1, 0.1)).validate()


def test_arm_actions_move_the_arm_targets_by_their_own_scale(env, tasks) -> None:
    """With ``arm_action_scale`` the policy's last 7 actions shift the arm's servo targets
    (filtered, ``arm_action_scale`` rad per unit), the first n_hand the hand's as before; zero
    action gives the hand-only env's targets."""
    arm_env = RelocationEnv(dataclasses.replace(env.config, arm_action_scale=0.01))
    assert arm_env.action_size == env.action_size + 7 and arm_env.n_hand == env.action_size
    s0, s1 = env.reset(jax.random.key(0), tasks, 0), arm_env.reset(jax.random.key(0), tasks, 0)
    assert s1.obs.shape[-1] == s0.obs.shape[-1] + 7 == arm_env.observation_size
    task, t = s1.info["task"], s1.info["t"] + 1
    zero = arm_env.filtered_delta(jnp.zeros(arm_env.action_size), s1.info["delta"])
    np.testing.assert_allclose(arm_env.ctrl(zero, tasks, task, t), env.ctrl(zero[:env.n_hand], tasks, task, t), atol=1e-7)
    action = jnp.zeros(arm_env.action_size).at[env.n_hand + 2].set(3.0).at[0].set(1.0)
    delta = arm_env.filtered_delta(action, s1.info["delta"])
    moved = np.asarray(arm_env.ctrl(delta, tasks, task, t) - arm_env.ctrl(zero, tasks, task, t))
    alpha = env.config.action_filter
    want = np.zeros_like(moved)
    want[env.arm_actuators[2]] = alpha * 3.0 * 0.01
    want[env.hand_actuators[0]] = alpha * 1.0 * env.config.action_scale
    np.testing.assert_allclose(moved, want, atol=1e-6)
    with pytest.raises(ConfigError, match="arm_action_scale"):
        RelocationConfig(arm_action_scale=-0.01).validate()


def test_closing_action_moves_the_hand_along_the_closing_direction(env, tasks) -> None:
    """With ``close_action_scale`` the policy's last action adds that many closing drives w
    (``Tasks.close_direction``, filtered like the rest) to the hand's targets, after the arm's
    7; zero action gives the hand-only env's targets."""
    close_env = RelocationEnv(dataclasses.replace(env.config, arm_action_scale=0.01, close_action_scale=0.25))
    assert close_env.action_size == env.action_size + 8
    w = jnp.linspace(-0.02, 0.03, env.n_hand)
    bank = dataclasses.replace(tasks, close_direction=w)
    s1 = close_env.reset(jax.random.key(0), bank, 0)
    assert s1.obs.shape[-1] == close_env.observation_size
    task, t = s1.info["task"], s1.info["t"] + 1
    zero = close_env.filtered_delta(jnp.zeros(close_env.action_size), s1.info["delta"])
    np.testing.assert_allclose(close_env.ctrl(zero, bank, task, t), env.ctrl(zero[:env.n_hand], bank, task, t), atol=1e-7)
    delta = close_env.filtered_delta(jnp.zeros(close_env.action_size).at[-1].set(2.0), s1.info["delta"])
    moved = np.asarray(close_env.ctrl(delta, bank, task, t) - close_env.ctrl(zero, bank, task, t))
    want = np.zeros_like(moved)
    want[env.hand_actuators] = env.config.action_filter * 2.0 * 0.25 * np.asarray(w)
    np.testing.assert_allclose(moved, want, atol=1e-6)
    # make_tasks fills the grip's closing direction (zeros for a grip without one)
    np.testing.assert_array_equal(np.asarray(tasks.close_direction), np.zeros(env.n_hand))
    with pytest.raises(ConfigError, match="close_action_scale"):
        RelocationConfig(close_action_scale=-1.0).validate()


def test_reset_to_a_given_state_continues_the_physics(env, tasks) -> None:
    """``reset_to`` starts a task's first step from a given physics state: from the plan's own
    first state it is ``reset``'s start, and ``play_tasks`` with those states as ``initial``
    plays exactly what it plays without; a given velocity is kept."""
    from mjx_chop.control.relocation import play_tasks

    bank = dataclasses.replace(tasks, start_task=jnp.arange(2, dtype=jnp.int32), start_t=jnp.zeros(2, jnp.int32))
    ref = env.reset(jax.random.key(0), bank, 1)
    qpos, qvel = env.planned_qpos(bank, 1, 0), env.planned_qvel(bank, 1, 0)
    mine = env.reset_to(bank, jnp.asarray(1, jnp.int32), qpos, qvel)
    np.testing.assert_allclose(np.asarray(mine.obs), np.asarray(ref.obs), atol=1e-7)
    np.testing.assert_allclose(np.asarray(mine.pipeline_state.qvel), np.asarray(ref.pipeline_state.qvel), atol=1e-7)
    moving = env.reset_to(bank, jnp.asarray(1, jnp.int32), qpos, qvel.at[0].set(0.3))
    assert float(moving.pipeline_state.qvel[0]) == pytest.approx(0.3)
    initial = (jax.vmap(env.planned_qpos, in_axes=(None, 0, None))(bank, jnp.arange(2), 0),
               jax.vmap(env.planned_qvel, in_axes=(None, 0, None))(bank, jnp.arange(2), 0))
    a, b = play_tasks(env, tasks, None, 6), play_tasks(env, tasks, None, 6, initial=initial)
    np.testing.assert_allclose(np.asarray(a["qpos"]), np.asarray(b["qpos"]), atol=1e-9)
    np.testing.assert_allclose(np.asarray(a["final_qvel"]), np.asarray(b["final_qvel"]), atol=1e-9)


def test_simulated_starts_begin_where_the_open_loop_play_is(env) -> None:
    """With ``simulated_starts`` the bank keeps the open-loop play's state every stride steps; a
    start drawn from it resets to exactly that state at a multiple of the stride (never t = 0),
    and one step from it with zero action lands where the play went next; the other starts keep
    the plan's state."""
    from mjx_chop.control.relocation import play_tasks, with_simulated_states

    stride = 4
    sim_env = RelocationEnv(dataclasses.replace(env.config, n_starts=64, simulated_starts=0.5, simulated_stride=stride,
                                                start_at_zero=0.1))
    grip = _grip(sim_env)
    tasks = make_tasks(sim_env, grip, _plans(sim_env, grip), jax.random.key(0))
    assert tasks.sim_qpos is None and draw_starts(sim_env, tasks, jax.random.key(1)).start_sim is None
    played = play_tasks(sim_env, tasks, None, L)
    bank = with_simulated_states(sim_env, tasks, played)
    kept = L // stride
    assert bank.sim_qpos.shape == (2, 1 + kept, sim_env.mj_model.nq) and bank.sim_qvel.shape == (2, 1 + kept, sim_env.mj_model.nv)
    np.testing.assert_array_equal(np.asarray(bank.sim_qpos[:, 1:]),
                                  np.swapaxes(np.asarray(played["qpos"])[stride - 1::stride][:kept], 0, 1).astype(np.float32))
    np.testing.assert_allclose(np.asarray(bank.sim_qpos[1, 0]), np.asarray(sim_env.planned_qpos(tasks, 1, 0)), atol=1e-7)
    bank = draw_starts(sim_env, bank, jax.random.key(3))
    t, sim = np.asarray(bank.start_t), np.asarray(bank.start_sim) > 0
    # a draw at t < stride rounds down to the kept t = 0 state, the plan's first state
    assert np.all(t[sim] % stride == 0)
    assert 0.25 < sim[(t > 0) | sim].mean() < 0.75  # 0.5 of the starts past t = 0 (binomial, ~58 draws)
    reset, step = jax.jit(sim_env.reset), jax.jit(sim_env.step)
    s_sim, s_plan = int(np.flatnonzero(sim & (t > 0))[0]), int(np.flatnonzero(~sim & (t > 0))[0])
    start = reset(jax.random.key(0), bank, s_sim)
    task, k = int(bank.start_task[s_sim]), int(t[s_sim]) // stride
    np.testing.assert_array_equal(np.asarray(start.pipeline_state.qpos), np.asarray(bank.sim_qpos[task, k]))
    nxt = step(start, jnp.zeros(sim_env.action_size), bank)
    np.testing.assert_allclose(np.asarray(nxt.pipeline_state.qpos), np.asarray(played["qpos"])[int(t[s_sim]), task], atol=1e-5)
    plan_start = reset(jax.random.key(0), bank, s_plan)
    np.testing.assert_allclose(np.asarray(plan_start.pipeline_state.qpos),
                               np.asarray(sim_env.planned_qpos(bank, int(bank.start_task[s_plan]), int(t[s_plan]))), atol=1e-7)
    for bad in ({"simulated_starts": 1.5}, {"simulated_starts": -0.1}, {"simulated_stride": 0}):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            dataclasses.replace(env.config, **bad).validate()
