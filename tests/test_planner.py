"""The motion planner (issue 5): grasp metric, PSO, Euler bins, both shipped networks on
held-out data, planned relocations checked in native MuJoCo at 1 ms, throws, bad input,
determinism and one compile for every query."""
from __future__ import annotations

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_chop.errors import ConfigError
from mjx_chop.planner import networks as N
from mjx_chop.planner.datasets import (PlannerDataConfig, config_net_topk_hits, grasp_setup, label_objects,
                                       label_poses, reach_metrics)
from mjx_chop.planner.grasp import (EULER_LOWER, EULER_UPPER, EulerGrid, ObjectShape, PSOConfig, grasp_cost,
                                    make_shape, optimize_grasps, pso, surface_along)
from mjx_chop.planner.plan import GRAVITY, PHASES, STATUS, Planner, make_query
from mjx_chop.planner.run import start_state
from mjx_chop.rotations import euler_zyx_to_mat, mat_to_euler_zyx, mat_to_quat, quat_to_mat

TOP10_GOAL = 0.90  # issue 5: top-10 holds a bin within one bin of the PSO optimum
REACH_GOAL = 0.95  # issue 5: reachability net agrees with the arm IK
THROW_TOL = 0.02  # m, issue 5
FK_TOL = 1e-4  # m, arm FK of the planned arm angles against the planned palm pose
OBSTACLE_CENTRE, OBSTACLE_RADIUS = [0.07, 0.09, 0.015], 0.015
FAR_CENTRE = [-0.3, -0.4, 0.015]


@pytest.fixture(scope="module")
def planner() -> Planner:
    return Planner.from_shipped()


@pytest.fixture(scope="module")
def start(planner: Planner):
    return start_state(planner)


def _query(planner, start, obstacle: bool = False, **kw):
    """The test query; every query has one obstacle so that all plans share one compile: another
    object (a 3-cm ball resting on the table) on the straight line to the target, or far away."""
    pos, quat, q = start
    shape = kw.pop("shape", make_shape("box", (0.015, 0.012, 0.018)))
    centre = OBSTACLE_CENTRE if obstacle else FAR_CENTRE
    extra = dict(obstacle_centres=[centre], obstacle_radii=[OBSTACLE_RADIUS])
    return make_query(shape, kw.pop("at", (0.12, 0.02)), kw.pop("yaw", 0.3), kw.pop("target", (0.02, 0.16)),
                      pos, quat, q, **extra, **kw)


# ------------------------------------------------------------------ geometry and optimizers
def test_rotation_helpers_match_mujoco() -> None:
    euler = jax.random.uniform(jax.random.key(0), (50, 3), minval=-1.4, maxval=1.4)
    r = euler_zyx_to_mat(euler)
    np.testing.assert_allclose(mat_to_euler_zyx(r), euler, atol=1e-5)
    q = mat_to_quat(r)
    np.testing.assert_allclose(quat_to_mat(q), r, atol=1e-5)
    for ri, qi in zip(np.asarray(r, float), np.asarray(q)):
        ref = np.zeros(4)
        mujoco.mju_mat2Quat(ref, ri.reshape(-1))
        np.testing.assert_allclose(qi * np.sign(qi[0]), ref * np.sign(ref[0]), atol=1e-5)


def test_surface_distances_and_normals() -> None:
    sphere, capsule, box = make_shape("sphere", (0.008,)), make_shape("capsule", (0.006, 0.03)), \
        make_shape("box", (0.01, 0.016, 0.02))
    x, y = jnp.array([1.0, 0.0, 0.0]), jnp.array([0.0, 1.0, 0.0])
    diag = jnp.array([1.0, 1.0, 0.0]) / jnp.sqrt(2.0)
    s, n = surface_along(sphere, diag)
    assert abs(float(s) - 0.008) < 1e-7 and np.allclose(n, diag)
    s, n = surface_along(capsule, x)  # along the axis: half length + cap radius
    assert abs(float(s) - 0.021) < 1e-6 and np.allclose(n, x, atol=1e-6)
    s, n = surface_along(capsule, y)
    assert abs(float(s) - 0.006) < 1e-6 and np.allclose(n, y, atol=1e-6)
    s, n = surface_along(box, y)
    assert abs(float(s) - 0.008) < 1e-7 and np.allclose(n, y)
    s, n = surface_along(box, diag)  # leaves through the nearer (x) face
    assert abs(float(s) - 0.005 * np.sqrt(2.0)) < 1e-6 and np.allclose(n, x)


def test_pso_finds_known_minimum() -> None:
    target = jnp.array([0.3, -0.7, 1.1])
    best, value = jax.jit(lambda k: pso(k, lambda v: jnp.sum((v - target) ** 2) + 0.1 * jnp.sum(1 - jnp.cos(6 * (v - target))),
                                        EULER_LOWER, EULER_UPPER, PSOConfig(particles=32, iterations=150)))(
        jax.random.key(0))
    np.testing.assert_allclose(best, target, atol=1e-3)
    assert float(value) < 1e-5


def test_box_grasp_squeezes_the_narrow_faces_and_is_deterministic() -> None:
    geom, _ = grasp_setup()
    shapes = ObjectShape(jnp.array([2, 2], jnp.int32), jnp.array([[0.012, 0.02, 0.015], [0.02, 0.012, 0.015]]))
    f = jax.jit(lambda k: optimize_grasps(k, shapes, geom))
    euler, cost = f(jax.random.key(3))
    euler2, _ = f(jax.random.key(3))
    np.testing.assert_array_equal(euler, euler2)
    for i, narrow in enumerate((0, 1)):  # box 0 is narrow along x, box 1 along y
        d = euler_zyx_to_mat(euler[i]) @ jnp.asarray(geom.tip_dir)
        assert abs(float(d[narrow])) > 0.98, (i, d)
        rot = euler_zyx_to_mat(euler[i])
        assert float(rot[2, 0]) < -0.3  # sticks point down towards the tips
        # the optimum beats the same pose turned by 90° about z (the wide faces)
        turned = euler[i] + jnp.array([np.pi / 2, 0.0, 0.0])
        assert float(cost[i]) < float(grasp_cost(turned, ObjectShape(shapes.kind[i], shapes.sizes[i]), geom))


def test_euler_grid_round_trip_and_neighbours() -> None:
    grid = EulerGrid()
    assert grid.size == 2000
    idx = jnp.arange(grid.size)
    np.testing.assert_array_equal(grid.index(grid.centre(idx)), idx)
    assert bool(grid.neighbours(jnp.asarray(0), jnp.asarray(grid.index(grid.centre(jnp.asarray(0)) +
                                                                          jnp.array([-2 * np.pi / 20, 0.0, 0.0])))))
    assert not bool(grid.neighbours(jnp.asarray(0), jnp.asarray(3)))


# ------------------------------------------------------------------ shipped networks
def test_configuration_net_top10_on_heldout_objects() -> None:
    cfg = PlannerDataConfig()
    geom, _ = grasp_setup()
    held = label_objects(jax.random.key(2024), 60, geom, cfg)  # never seen in training (seed 0 data)
    params = N.load(N.CONFIG_NET, os.path.join(N.DATA_DIR, "config_net.msgpack"))
    hits = config_net_topk_hits(params, cfg.grid, ObjectShape(jnp.asarray(held["kind"]), jnp.asarray(held["sizes"])),
                                held["bin"])
    assert hits.mean() >= TOP10_GOAL, hits.mean()


def test_reachability_net_agrees_with_arm_ik() -> None:
    _, frame = grasp_setup()
    held = label_poses(jax.random.key(2025), 2000, frame)
    params = N.load(N.REACH_NET, os.path.join(N.DATA_DIR, "reach_net.msgpack"))
    m = reach_metrics(params, held["pos"], held["rot"], held["reachable"])
    assert m["agreement"] >= REACH_GOAL, m
    assert m["agreement"] > m["always_unreachable_baseline"], m


def test_weight_files_are_checked(tmp_path) -> None:
    bad = tmp_path / "bad.msgpack"
    bad.write_bytes(b"\x93not msgpack at all")
    with pytest.raises(ConfigError, match="corrupt|do not match"):
        N.load(N.CONFIG_NET, str(bad))
    with pytest.raises(ConfigError, match="do not match"):
        N.load(N.CONFIG_NET, os.path.join(N.DATA_DIR, "reach_net.msgpack"))
    with pytest.raises(ConfigError, match="not found"):
        N.load(N.CONFIG_NET, str(tmp_path / "missing.msgpack"))


# ------------------------------------------------------------------ planning
def test_relocation_plan_is_consistent(planner, start) -> None:
    query = _query(planner, start)
    res = planner.plan(query)
    assert STATUS[int(res.status)] == "ok"
    tr = res.trajectory
    n = int(tr.n_steps)
    np.testing.assert_allclose(np.diff(np.asarray(tr.time[:n])), planner.config.dt, atol=1e-6)
    np.testing.assert_allclose(tr.stick_pos[0, 1], query.stick_pos, atol=1e-6)
    np.testing.assert_allclose(tr.object_pos[n - 1], query.target_pos, atol=1e-5)
    np.testing.assert_allclose(tr.object_pos[0], query.object_pos, atol=1e-6)
    phase = np.asarray(tr.phase[:n])
    assert np.all(np.diff(phase) >= 0) and set(phase) == {0, 1, 2, 4}  # no throw phase
    assert np.all(np.asarray(tr.contact[:n])[phase == 2])
    assert not np.any(np.asarray(tr.contact[:n])[phase == 0])
    # The arm angles put the palm where the lower stick needs it.
    from mjx_chop.planner.arm_ik import forward

    pos, rot = jax.vmap(forward)(tr.arm_q[:n])
    want_pos, want_rot = jax.vmap(planner.frame.palm_pose)(tr.stick_pos[:n, 1], quat_to_mat(tr.stick_quat[:n, 1]))
    assert float(jnp.max(jnp.linalg.norm(pos - want_pos, axis=-1))) < FK_TOL
    assert float(jnp.max(jnp.abs(rot - want_rot))) < 1e-3
    assert float(jnp.max(jnp.abs(jnp.diff(tr.arm_q[:n], axis=0)))) < 0.1  # continuity: no swivel jumps
    # Tips hold the object: its CoM stays on the tips' line while relocating.
    tips = tr.stick_pos[:n] + planner.kin.half_length * quat_to_mat(tr.stick_quat[:n])[..., 0]
    rel = phase == 2
    a, b = np.asarray(tips[rel, 0]), np.asarray(tips[rel, 1])
    c = np.asarray(tr.object_pos[:n])[rel]
    line_dist = np.linalg.norm(np.cross(c - b, a - b), axis=-1) / np.linalg.norm(a - b, axis=-1)
    assert line_dist.max() < 0.003, line_dist.max()


def _slerp_np(a, b, t):
    if np.dot(a, b) < 0:
        b = -b
    th = np.arccos(np.clip(np.dot(a, b), -1, 1))
    return a if th < 1e-6 else (np.sin((1 - t) * th) * a + np.sin(t * th) * b) / np.sin(th)


def test_planned_paths_avoid_table_and_obstacle_in_mujoco(planner, start) -> None:
    """At 1 ms resolution in native MuJoCo: sticks clear of the table and the other object, the
    carried object clear of the other object, and neither stick touches the object before the
    grasp phase closes them onto it (then both touch it, pressed by the plan's squeeze)."""
    query = _query(planner, start, obstacle=True)
    res = planner.plan(query)
    assert STATUS[int(res.status)] == "ok"
    tr = {k: np.asarray(v) for k, v in res.trajectory._asdict().items()}
    n = int(tr["n_steps"])
    spec = mujoco.MjSpec()
    world = spec.worldbody
    world.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.01])
    world.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[OBSTACLE_RADIUS, 0, 0], pos=OBSTACLE_CENTRE)
    half = planner.kin.half_length
    for i in range(2):
        body = world.add_body(name=f"stick{i}", mocap=True)
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[-half, 0, 0, half, 0, 0], size=[0.004, 0, 0])
    obj = world.add_body(name="object", mocap=True)
    obj.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.0075, 0.006, 0.009])
    m = spec.compile()
    d = mujoco.MjData(m)
    fromto = np.zeros(6)
    worst = {"sticks-table": np.inf, "sticks-obstacle": np.inf, "object-obstacle": np.inf,
             "sticks-object approaching": np.inf}
    for k in range(n - 1):
        for j in range(10):  # 1 ms
            u = j / 10.0
            for i in range(2):
                d.mocap_pos[i] = (1 - u) * tr["stick_pos"][k, i] + u * tr["stick_pos"][k + 1, i]
                d.mocap_quat[i] = _slerp_np(tr["stick_quat"][k, i], tr["stick_quat"][k + 1, i], u)
            d.mocap_pos[2] = (1 - u) * tr["object_pos"][k] + u * tr["object_pos"][k + 1]
            d.mocap_quat[2] = tr["object_quat"][k]
            mujoco.mj_kinematics(m, d)
            for g in (2, 3):
                worst["sticks-table"] = min(worst["sticks-table"], mujoco.mj_geomDistance(m, d, g, 0, 0.05, fromto))
                worst["sticks-obstacle"] = min(worst["sticks-obstacle"], mujoco.mj_geomDistance(m, d, g, 1, 0.05, fromto))
            worst["object-obstacle"] = min(worst["object-obstacle"], mujoco.mj_geomDistance(m, d, 4, 1, 0.05, fromto))
            if tr["phase"][k + 1] == 0:
                worst["sticks-object approaching"] = min([worst["sticks-object approaching"]] + [
                    mujoco.mj_geomDistance(m, d, g, 4, 0.05, fromto) for g in (2, 3)])
    assert all(v > 0 for v in worst.values()), worst
    closed = int(np.nonzero(tr["phase"] == 2)[0][0])  # first relocating step: the grasp has closed
    for i in range(2):
        d.mocap_pos[i], d.mocap_quat[i] = tr["stick_pos"][closed, i], tr["stick_quat"][closed, i]
    d.mocap_pos[2], d.mocap_quat[2] = tr["object_pos"][closed], tr["object_quat"][closed]
    mujoco.mj_kinematics(m, d)
    gaps = [mujoco.mj_geomDistance(m, d, g, 4, 0.05, fromto) for g in (2, 3)]
    # touching (≤ 1 mm off) or pressed in by the plan's squeeze (its 0.01 rad closes the tips ~2 mm)
    assert all(-3e-3 < x < 1e-3 for x in gaps), gaps
    straight = np.linalg.norm(np.asarray(query.target_pos - query.object_pos))
    assert float(res.path_length[1]) > straight + 0.01  # it went over the ball, not through it


def test_throw_lands_on_target(planner, start) -> None:
    target = np.array([-0.2, 0.3, 0.0])
    query = _query(planner, start, target=(float(target[0]), float(target[1])), target_z=0.0)
    res = planner.plan(query, throw=True)
    assert STATUS[int(res.status)] == "ok"
    tr = {k: np.asarray(v) for k, v in res.trajectory._asdict().items()}
    n = int(tr["n_steps"])
    phase = tr["phase"][:n]
    release = int(np.argmax(phase == PHASES.index("release")))
    p, v = tr["object_pos"][release], tr["object_vel"][release]
    np.testing.assert_allclose(v, np.asarray(res.release_velocity), atol=1e-4)
    # The swing is a rotation (paper: move to the release position, then rotate): the lower stick
    # turns by at least throw_swing_angle.
    swing = np.flatnonzero(phase == PHASES.index("throw"))
    assert len(swing) >= 2
    q_lower = tr["stick_quat"][:, 1]
    turned = 2 * np.arccos(min(1.0, abs(float(np.dot(q_lower[swing[0]], q_lower[release])))))
    assert turned >= planner.config.throw_swing_angle - 1e-3, turned
    # The sampled positions carry that velocity: the backward difference at the release is within
    # half a step of the sampled acceleration (Taylor; 30 % slack for its growth over the step).
    dt = planner.config.dt
    x = tr["object_pos"]
    fd = (x[release] - x[release - 1]) / dt
    accel = np.linalg.norm(x[release] - 2 * x[release - 1] + x[release - 2]) / dt ** 2
    assert np.linalg.norm(fd - v) <= 0.65 * accel * dt, (fd, v, accel)
    # Projectile without drag from the release state down to the target height.
    vz, dz = v[2], p[2] - target[2]
    t_land = (vz + np.sqrt(vz ** 2 + 2 * GRAVITY * dz)) / GRAVITY
    landing = p[:2] + v[:2] * t_land
    assert np.linalg.norm(landing - target[:2]) < THROW_TOL, landing
    assert np.linalg.norm(tr["object_pos"][n - 1] - target) < THROW_TOL


def test_bad_queries_are_refused_or_reported(planner, start) -> None:
    with pytest.raises(ConfigError, match="not finite"):
        planner.plan(_query(planner, start, yaw=float("nan")))
    with pytest.raises(ConfigError, match="off the table"):
        planner.plan(_query(planner, start, target=(0.9, 0.0)))
    with pytest.raises(ConfigError, match="out of range"):
        make_shape("sphere", (0.03,))
    far = planner.plan(_query(planner, start, target=(0.5, 0.4)))  # on the table, 1 m from the shoulder
    assert STATUS[int(far.status)] == "target unreachable"


def test_same_key_same_plan_and_one_compile(planner, start) -> None:
    q1 = _query(planner, start)
    q2 = _query(planner, start, shape=make_shape("capsule", (0.007, 0.03)), at=(0.08, 0.0), target=(0.0, 0.12))
    a = planner.plan(q1, jax.random.key(5))
    b = planner.plan(q1, jax.random.key(5))
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    before = planner.plan_jitted._cache_size()
    planner.plan(q2, jax.random.key(6))
    assert planner.plan_jitted._cache_size() == before


def test_cli_plan_and_refusal(tmp_path) -> None:
    cmd = [sys.executable, "-m", "mjx_chop.cli", "plan", "--object", "sphere", "--sizes", "0.008", "--at", "0.1,0.0",
           "--target", "0.0,0.12", "--repeat", "1", "--no-breakdown", "--out", str(tmp_path)]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "latency" in out.stdout and (tmp_path / "plan_00.npz").exists() and (tmp_path / "plan_00.png").exists()
    from mjx_chop.planner.output import load_trajectory

    traj = load_trajectory(str(tmp_path / "plan_00.npz"))
    assert traj["arm_q"].shape[1] == 7
    bad = subprocess.run(cmd[:7] + ["0.05"] + cmd[8:], capture_output=True, text=True, timeout=600)
    assert bad.returncode == 2 and "out of range" in bad.stderr and "Traceback" not in bad.stderr


# ------------------------------------------------------------------ batched task generation
def test_task_queries_follow_the_distribution() -> None:
    from mjx_chop.planner.tasks import TaskDistribution, sample_queries

    dist = TaskDistribution()
    start = (jnp.zeros(3), jnp.array([1.0, 0, 0, 0]), jnp.zeros(7))
    q = sample_queries(jax.random.key(3), 200, start, dist)
    for name, region in (("object_pos", dist.object_region), ("target_pos", dist.target_region)):
        p = np.asarray(getattr(q, name))
        assert np.all((p[:, 0] >= region[0][0]) & (p[:, 0] <= region[0][1]))
        assert np.all((p[:, 1] >= region[1][0]) & (p[:, 1] <= region[1][1]))
    move = np.linalg.norm(np.asarray(q.target_pos - q.object_pos)[:, :2], axis=1)
    assert np.mean(move >= dist.min_move) > 0.99
    # objects rest on the table: CoM height = rest height of each shape
    from mjx_chop.planner.grasp import rest_height

    np.testing.assert_allclose(np.asarray(q.object_pos[:, 2]), np.asarray(rest_height(q.shape)))
    again = sample_queries(jax.random.key(3), 200, start, dist)
    np.testing.assert_array_equal(np.asarray(again.target_pos), np.asarray(q.target_pos))
    with pytest.raises(ConfigError, match="not a rectangle on the table"):
        TaskDistribution(object_region=((0.1, 0.05), (0.0, 0.1))).validate()


def test_batched_planning_matches_single_plans_and_saves(planner, start, tmp_path) -> None:
    """Plans of a vmapped batch equal the one-query planner's on the same queries and keys; the
    saved tasks hold only the ok plans, in the planner's fixed length."""
    from mjx_chop.planner.tasks import TaskDistribution, generate, sample_queries, save_tasks

    batch = generate(planner, 3, seed=0, chunk=2)  # 2 calls of 2 (the second padded): one compile
    assert batch["compiles"] == 1 and len(batch["results"].status) == 3
    q = sample_queries(jax.random.fold_in(jax.random.key(0), 0), 3, start)
    keys = jax.random.split(jax.random.fold_in(jax.random.key(0), 1), 3)
    for i in (0, 2):
        single = planner.plan_jitted(planner.params, jax.tree.map(lambda a: a[i], q), keys[i])
        assert int(single.status) == int(batch["results"].status[i])
        np.testing.assert_allclose(np.asarray(single.trajectory.stick_pos),
                                   np.asarray(batch["results"].trajectory.stick_pos[i]), atol=2e-4)
    ok = int(np.sum(np.asarray(batch["results"].status) == 0))
    if ok:
        npz, index = save_tasks(str(tmp_path), batch, TaskDistribution(), 0)
        with np.load(npz, allow_pickle=False) as z:
            assert z["arm_q"].shape == (ok, planner.config.max_steps, 7) and z["n_steps"].shape == (ok,)
        import json

        meta = json.load(open(index))
        assert meta["planned"] == ok and len(meta["tasks"]) == ok and "provenance" in meta


def test_turn_rate_bound_lengthens_the_approach(planner, start) -> None:
    """With ``max_turn_rate`` the approach lasts at least its turn ÷ the rate (the relocation
    tasks plan slower turns: a held grip slips when the hand turns fast)."""
    import dataclasses

    from mjx_chop.rotations import quat_angle

    rate = 0.5
    slow = Planner(planner.geom, planner.frame, *planner.params,
                   dataclasses.replace(planner.config, max_turn_rate=rate, max_steps=1200))
    query = _query(planner, start)
    fast_res, slow_res = planner.plan(query), slow.plan(query)
    assert STATUS[int(slow_res.status)] == "ok"
    tr = slow_res.trajectory
    n_app = int(np.sum(np.asarray(tr.phase[:int(tr.n_steps)]) == 0))
    grasp_quat = tr.stick_quat[n_app, 1]
    turn = float(quat_angle(query.stick_quat, grasp_quat))
    assert float(slow_res.durations[0]) >= turn / rate - planner.config.dt
    assert float(slow_res.durations[0]) > float(fast_res.durations[0])


def test_carry_height_lifts_the_carried_object(planner, start) -> None:
    """With ``carry_height`` the relocate path lifts the object mid-way; without it the shortest
    path keeps it near the table."""
    import dataclasses

    lifted = Planner(planner.geom, planner.frame, *planner.params, dataclasses.replace(planner.config, carry_height=0.03))
    query = _query(planner, start)
    rest = float(query.object_pos[2])
    heights = []
    for p in (planner, lifted):
        res = p.plan(query)
        assert STATUS[int(res.status)] == "ok"
        tr = res.trajectory
        carried = np.asarray(tr.object_pos[:int(tr.n_steps), 2])[np.asarray(tr.phase[:int(tr.n_steps)]) == 2]
        heights.append(float(carried.max()) - rest)
    # the floor is 0.03 · 4s(1 − s): 3 cm at the middle (within the barrier's softness)
    assert heights[1] >= 0.025 > heights[0]


def test_late_opening_keeps_the_sticks_shut_until_the_end_of_the_approach(planner, start) -> None:
    """With ``open_s`` the approach holds the sticks' opening, opens them over its last
    open_s + open_hold_s and holds them open for open_hold_s; without it they open from its start."""
    import dataclasses

    late = Planner(planner.geom, planner.frame, *planner.params,
                   dataclasses.replace(planner.config, open_s=0.3, open_hold_s=0.2))
    query = _query(planner, start)
    profiles, opened = [], []
    for p in (planner, late):
        res = p.plan(query)
        assert STATUS[int(res.status)] == "ok"
        tr = res.trajectory
        phi, phase = np.asarray(tr.phi[:int(tr.n_steps)]), np.asarray(tr.phase[:int(tr.n_steps)])
        profiles.append(phi[phase == 0])
        opened.append(float(phi[np.flatnonzero(phase == 1)[0]]))  # the grasp phase starts fully open
    early, shut = profiles
    assert opened[0] == pytest.approx(opened[1], abs=1e-6) and len(early) == len(shut)
    phi_now, phi_open = float(query.stick_phi), opened[0]
    dt = planner.config.dt
    n = len(shut)
    assert n * dt > 1.0  # the test query's approach is long enough for the late opening
    begin, end = n - int(round(0.5 / dt)), n - int(round(0.2 / dt))
    assert np.allclose(shut[:begin], phi_now, atol=1e-6)
    assert np.all(np.diff(shut[begin:end + 1]) >= -1e-7) and shut[end + 1] == pytest.approx(phi_open, abs=1e-4)
    assert np.allclose(shut[end + 1:], phi_open, atol=1e-4)
    assert early[n // 3] > phi_now + 0.2 * (phi_open - phi_now)


def test_sequence_queries_start_where_the_arm_is(planner, start) -> None:
    """A sequence's next query puts the lower stick where the grip frame holds it at the given
    arm angles (at the keyframe arm: the planner's start state), the object and goal at its resting
    height, and draws goals at least ``min_move`` from the object."""
    import jax.numpy as jnp

    from mjx_chop.planner.grasp import rest_height
    from mjx_chop.planner.tasks import TaskDistribution, sequence_queries, targets_away

    pos, quat, q = start
    shape = make_shape("box", (0.015, 0.015, 0.015))
    xy = jnp.array([[0.05, 0.01], [0.06, 0.02], [0.0, 0.0]])
    goals = targets_away(jax.random.key(3), xy, TaskDistribution())
    assert np.all(np.linalg.norm(np.asarray(goals) - np.asarray(xy), axis=-1) >= TaskDistribution().min_move)
    arm = jnp.stack([q, q, q.at[0].add(0.2)])
    qs = sequence_queries(planner, shape, xy, jnp.array([0.1, -0.2, 0.0]), goals, arm, jnp.array([0.0, 0.1, 0.2]))
    np.testing.assert_allclose(np.asarray(qs.stick_pos[0]), np.asarray(pos), atol=1e-6)
    assert abs(float(jnp.dot(qs.stick_quat[0], quat))) == pytest.approx(1.0, abs=1e-6)
    assert float(jnp.linalg.norm(qs.stick_pos[2] - qs.stick_pos[0])) > 0.01  # another arm pose moves the stick
    h = float(rest_height(shape))
    np.testing.assert_allclose(np.asarray(qs.object_pos[:, 2]), h, atol=1e-7)
    np.testing.assert_allclose(np.asarray(qs.target_pos[:, :2]), np.asarray(goals), atol=1e-7)
    np.testing.assert_allclose(np.asarray(qs.stick_phi), [0.0, 0.1, 0.2], atol=1e-7)
    assert qs.obstacles.centres.shape == (3, 0, 3)


def test_ik_on_the_best_scored_candidates_picks_what_checking_all_picks(planner, start) -> None:
    """The arm IK verifies only the ``reach_candidates`` best-scored candidates; when that finds a
    usable grasp it is the one checking every candidate finds (every better-scored candidate was
    among those checked), so only the share of failures can differ."""
    import dataclasses

    from mjx_chop.planner.tasks import sample_queries

    q = sample_queries(jax.random.key(5), 12, start)
    every = Planner(planner.geom, planner.frame, planner.params[0], planner.params[1],
                    dataclasses.replace(planner.config, reach_candidates=None))
    chosen = {}
    for name, p in (("some", planner), ("every", every)):
        sel = jax.jit(jax.vmap(p.select, in_axes=(None, 0)))(p.params, q)
        chosen[name] = (np.asarray(sel.chosen), np.asarray(jnp.any(sel.usable, axis=-1)),
                        int(np.sum(np.asarray(sel.candidates.grasp_ok | sel.candidates.final_ok))))
    assert planner.config.reach_candidates < 4 * planner.config.top_k
    found = chosen["some"][1]
    assert found.sum() >= 10  # most of these queries have a usable grasp among the checked ones
    np.testing.assert_array_equal(chosen["some"][0][found], chosen["every"][0][found])
    assert np.all(chosen["every"][1][found])
    assert chosen["some"][2] < chosen["every"][2]  # fewer candidates were checked at all


def test_without_the_pregrasp_the_approach_ends_at_the_grasp(planner, start) -> None:
    """``pregrasp=False`` (the plans before it): the approach path ends at the grasp pose itself;
    with it, the pre-grasp sits off the grasp by about half the extra opening, never lower."""
    import dataclasses

    query = _query(planner, start)
    sel = {flag: jax.jit(Planner(planner.geom, planner.frame, *planner.params,
                                 dataclasses.replace(planner.config, pregrasp=flag)).select)(planner.params, query)
           for flag in (True, False)}
    np.testing.assert_allclose(sel[False].ends[0], sel[False].grasp_pos, atol=1e-7)
    offset = np.asarray(sel[True].ends[0] - sel[True].grasp_pos)
    assert 1e-3 < np.linalg.norm(offset) < 0.03 and offset[2] >= 0.0, offset
    # the same grasp either way: the two flags compile two programs, whose fusions may round the
    # network-scored candidates differently (2e-7 m seen), far below the pre-grasp's offset
    assert int(sel[True].chosen) == int(sel[False].chosen)
    np.testing.assert_allclose(sel[True].grasp_pos, sel[False].grasp_pos, atol=1e-6)


def test_retreat_lifts_the_opened_sticks_after_the_release(planner, start) -> None:
    """With ``retreat_height`` the plan is the same up to the end of the release, then lasts
    ``retreat_s`` longer while the lower stick rises straight up by that height (arm IK along)."""
    import dataclasses

    height = 0.02
    up = Planner(planner.geom, planner.frame, *planner.params, dataclasses.replace(planner.config, retreat_height=height))
    query = _query(planner, start)
    base, lifted = planner.plan(query), up.plan(query)
    assert STATUS[int(base.status)] == STATUS[int(lifted.status)] == "ok"
    a, b = base.trajectory, lifted.trajectory
    n = int(a.n_steps)
    assert int(b.n_steps) == n + round(up.config.retreat_s / up.config.dt)
    np.testing.assert_allclose(np.asarray(b.stick_pos[:n]), np.asarray(a.stick_pos[:n]), atol=1e-6)
    np.testing.assert_allclose(np.asarray(b.phi[:n]), np.asarray(a.phi[:n]), atol=1e-6)
    end = int(b.n_steps) - 1
    rise = np.asarray(b.stick_pos[end, 0]) - np.asarray(a.stick_pos[n - 1, 0])
    np.testing.assert_allclose(rise, [0.0, 0.0, height], atol=1e-5)
    assert np.all(np.diff(np.asarray(b.stick_pos[n - 1:end + 1, 0, 2])) >= -1e-7)  # only upwards
    np.testing.assert_allclose(np.asarray(b.stick_quat[end]), np.asarray(a.stick_quat[n - 1]), atol=1e-6)
    assert bool(np.all(np.asarray(b.arm_reachable[:end + 1])))
    np.testing.assert_allclose(np.asarray(b.object_pos[end]), np.asarray(query.target_pos), atol=1e-6)
