"""Grip-pose IK: geometry against MuJoCo, the 17 styles' poses, no recompiles, refusals."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_chop.errors import ConfigError
from mjx_chop.grip.geometry import capsule_distance
from mjx_chop.grip.ik import GripIK
from mjx_chop.grip.pose import HOLD_BOUND, solve_styles
from mjx_chop.grip.styles import enumerate_styles, parse_style
from mjx_chop.scene import build, reduced_config

DIST_ATOL = 1e-5  # m, float32 capsule distance vs mj_geomDistance
FK_ATOL = 1e-5  # m, capsule end points vs mj_forward
RESIDUAL_MAX = 0.001  # m, reachable targets
PENETRATION_MAX = 0.0005  # m
FREE_CLEARANCE_MIN = 0.005  # m, fingers whose style entry is 0


@pytest.fixture(scope="module")
def scene():
    return build(reduced_config())


@pytest.fixture(scope="module")
def ik(scene):
    m, info = scene
    return GripIK(m, info)


@pytest.fixture(scope="module")
def all_styles(ik):
    styles = enumerate_styles(5)
    return styles, solve_styles(ik, styles)


def test_capsule_distance_matches_mujoco() -> None:
    xml = """<mujoco><worldbody>
      <body name="a"><freejoint/><geom name="ga" type="capsule" size="0.008 0.012"/></body>
      <body name="b"><freejoint/><geom name="gb" type="capsule" size="0.004 0.13"/></body>
    </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    ours, theirs = [], []
    for _ in range(200):
        for j in range(2):
            q = rng.normal(size=4)
            d.qpos[7 * j:7 * j + 7] = np.r_[rng.uniform(-0.04, 0.04, 3), q / np.linalg.norm(q)]
        mujoco.mj_kinematics(m, d)
        seg = []
        for g in (0, 1):
            axis = d.geom_xmat[g].reshape(3, 3)[:, 2]
            seg.append((d.geom_xpos[g] - m.geom_size[g, 1] * axis, d.geom_xpos[g] + m.geom_size[g, 1] * axis))
        ours.append(float(capsule_distance(*map(jnp.asarray, seg[0]), m.geom_size[0, 0],
                                           *map(jnp.asarray, seg[1]), m.geom_size[1, 0])))
        theirs.append(mujoco.mj_geomDistance(m, d, 0, 1, 1.0, None))
    np.testing.assert_allclose(ours, theirs, atol=DIST_ATOL)
    assert min(theirs) < 0 < max(theirs)  # both penetrating and separated pairs were tested


def test_forward_kinematics_matches_mj_forward(scene, ik) -> None:
    m, info = scene
    d = mujoco.MjData(m)
    rng = np.random.default_rng(1)
    palm = m.body("palm").id
    fk = jax.jit(ik.kin.capsule_segments)
    for _ in range(5):
        q = rng.uniform(ik.kin.lower, ik.kin.upper)
        for name, v in zip(ik.kin.joint_names, q):
            d.joint(name).qpos = v
        mujoco.mj_kinematics(m, d)
        a, b = (np.asarray(v) for v in fk(jnp.asarray(q, jnp.float32)))
        rot, pos = d.xmat[palm].reshape(3, 3), d.xpos[palm]
        for k, g in enumerate(ik.kin.capsules):
            gid = m.geom(g).id
            axis = d.geom_xmat[gid].reshape(3, 3)[:, 2]
            end_a = rot.T @ (d.geom_xpos[gid] - m.geom_size[gid, 1] * axis - pos)
            end_b = rot.T @ (d.geom_xpos[gid] + m.geom_size[gid, 1] * axis - pos)
            np.testing.assert_allclose(a[k], end_a, atol=FK_ATOL, err_msg=g)
            np.testing.assert_allclose(b[k], end_b, atol=FK_ATOL, err_msg=g)


def test_seventeen_styles_reach_their_contacts(ik, all_styles) -> None:
    styles, r = all_styles
    residual, pen, clear = (np.asarray(v) for v in (r.residual, r.penetration, r.clearance))
    q = np.asarray(r.q)
    unreached = []
    for i, s in enumerate(styles):
        touching = np.asarray(s.contacts) > 0
        print(f"{s}: residual mm {np.round(1000 * residual[i][touching], 2)}, "
              f"penetration mm {np.round(1000 * pen[i][touching], 2)}, "
              f"free clearance mm {np.round(1000 * clear[i][~touching], 1)}")
        if residual[i][touching].max() >= RESIDUAL_MAX:
            unreached.append(str(s))
        assert pen[i].max() < PENETRATION_MAX, s
        assert np.all(clear[i][~touching] > FREE_CLEARANCE_MIN), s
        assert np.all(q[i] >= ik.kin.lower - 1e-6) and np.all(q[i] <= ik.kin.upper + 1e-6)
    assert unreached == []


def test_one_compile_serves_every_style(ik, all_styles) -> None:
    styles, first = all_styles
    assert ik.solve_batch._cache_size() == 1
    shuffled = styles[::-1]
    x = np.stack([ik.default_x(s) for s in shuffled]) - 0.002
    second = solve_styles(ik, shuffled, x)
    jax.block_until_ready(second)
    assert ik.solve_batch._cache_size() == 1  # new styles and x: no recompilation
    again = solve_styles(ik, styles)
    np.testing.assert_array_equal(np.asarray(again.q), np.asarray(first.q))  # same input, same pose


def test_bad_x_and_style_are_refused(ik) -> None:
    style = parse_style("standard")
    x = ik.default_x(style)
    with pytest.raises(ConfigError, match="x has 4 entries per candidate; the hand has 5 fingers"):
        ik.check_x(style, x[:4])
    bad = x.copy()
    bad[1] = np.nan
    with pytest.raises(ConfigError, match="NaN"):
        ik.check_x(style, bad)
    bad[1] = 0.2
    with pytest.raises(ConfigError, match=r"x=0.2 m is out of range; allowed: \[0.02, 0.13\] m"):
        ik.check_x(style, bad)
    bad[1], bad[4] = x[1], np.nan  # the little finger does not touch in this style: ignored
    ik.check_x(style, bad)
    with pytest.raises(ConfigError, match="the standard hand has 5 fingers"):
        ik.style_arrays(parse_style("1,1,2", 3))


HOLD_SECONDS = 2.0
SEARCH_SEEDS = 3


def test_ik_poses_hold_the_sticks(ik, all_styles) -> None:
    """Physical check (native MuJoCo): pressed PD targets + soft release, then 2 s of holding."""
    from mjx_chop.grip.pose import hold_drift, scene_qpos
    from mjx_chop.scene import build_spec

    m, _ = build(reduced_config())
    spec, _ = build_spec(reduced_config())
    styles, r = all_styles
    drifts = {}
    for s, q in zip(styles, np.asarray(r.q)):
        drifts[str(s)] = hold_drift(spec, m, ik.info, scene_qpos(m, ik, q), s, HOLD_SECONDS).max()
    print({k: round(1000 * v, 1) for k, v in drifts.items()})
    held = [k for k, v in drifts.items() if v < HOLD_BOUND]
    assert "1,1,1,2,0" in held  # measured at default x: all but (1,0,1,0,2), (1,1,1,1,2), (1,1,2,2,2)
    # The styles that drop a stick at default x hold with a reached IK pose close by.
    from mjx_chop.grip.pose import hold_search

    # (whether a pose holds flips with sub-millimetre changes, and so with the CPU's float
    # rounding; the search may draw up to SEARCH_SEEDS sets of nearby candidates, same compile;
    # on an AMD EPYC the first 17 candidates of (1,1,1,1,2) held none, 3 reached; on an
    # Intel Xeon (1,0,0,1,2) ended 0.05 mm past the bound after 3 seeds: at most one style may
    # stay unrescued, as in experiments/results/poses_standard.txt, 16 of 17)
    unrescued = {}
    for s in styles:
        if str(s) not in held:
            for seed in range(SEARCH_SEEDS):
                found = hold_search(ik, spec, m, s, n_candidates=len(styles), seconds=HOLD_SECONDS,
                                    bound=HOLD_BOUND, seed=seed)
                if found["held"]:
                    break
            if found["held"]:
                assert found["residual_m"] < RESIDUAL_MAX
            else:
                unrescued[str(s)] = (found["drift_m"], found["tried"])
    assert len(unrescued) <= 1, unrescued


def test_hand_stick_penetration_is_what_mujoco_collides(ik, all_styles) -> None:
    """``hand_stick_penetration`` on the full scene (every phalanx and the web collide with the
    sticks) equals the deepest hand–stick contact MuJoCo's own collision finds at that pose; the
    fingertip-only IK leaves a proximal thumb inside a stick for some styles (issue 13)."""
    from mjx_chop.grip.pose import hand_stick_penetration, pose_record, scene_qpos
    from mjx_chop.scene import SceneConfig
    from mjx_chop.scene.builder import STICK_NAMES

    m, _ = build(SceneConfig())
    styles, result = all_styles
    sticks = {m.geom(f"{s}_capsule").id for s in STICK_NAMES}
    depths = []
    for i in (0, 5):  # (1,0,0,1,2) and (1,1,0,0,2)
        rec = pose_record(ik, styles[i], ik.default_x(styles[i]), result, i)
        qpos = scene_qpos(m, ik, [rec["q_rad"][j] for j in ik.kin.joint_names])
        pen = hand_stick_penetration(m, qpos)
        d = mujoco.MjData(m)
        d.qpos[:] = qpos
        mujoco.mj_forward(m, d)
        hand = [c.dist for c in d.contact[:d.ncon] if (c.geom1 in sticks) != (c.geom2 in sticks)
                and "stick" not in m.geom(int(c.geom1 if c.geom2 in sticks else c.geom2)).name
                and m.geom(int(c.geom1 if c.geom2 in sticks else c.geom2)).name not in ("table",)]
        assert pen["pairs_measured"] > 0
        assert pen["max_segment_penetration_m"] == pytest.approx(max(0.0, -min(hand)), abs=1e-6)
        depths.append(pen["max_segment_penetration_m"])
    assert max(depths) > 0.005, depths


def test_default_x_is_the_shipped_grip_where_one_solves_the_style(ik) -> None:
    """The tri-finger grip's chosen x (its T-pose projection drops a stick) is the BO's first
    candidate and the pool's centre; the five-finger files were solved at the projection (not
    ``x_chosen``), so their default stays it; an IK on another layout ignores the shipped x."""
    import dataclasses
    import json

    from mjx_chop.scene.keyframe import grip_data_path

    style = parse_style("1,1,1,2,0")
    c = np.asarray(style.contacts)
    assert np.array_equal(ik.default_x(style), ik.x_default[np.arange(5), np.maximum(c - 1, 0)])

    m3, info3 = build(reduced_config(morphology="trifinger"))
    ik3 = GripIK(m3, info3)
    tri = parse_style("1,1,2", 3)
    with open(grip_data_path("trifinger")) as f:
        shipped = json.load(f)["x_m"]
    expected = np.array([shipped[f] for f in ik3.fingers])
    np.testing.assert_array_equal(ik3.default_x(tri), expected)
    projection = ik3.x_default[np.arange(3), np.maximum(np.asarray(tri.contacts) - 1, 0)]
    assert np.max(np.abs(projection - expected)) > 0.01  # the search moved it: the test would see a fallback
    res = ik3.solve_batch(jnp.asarray(expected[None], jnp.float32),
                          jax.tree.map(lambda a: a[None], ik3.style_arrays(tri)))
    assert float(np.max(res.residual)) < RESIDUAL_MAX

    moved = dataclasses.replace(ik3.layout, rear=ik3.layout.rear + np.array([0.0, 0.0, 0.002]))
    ik_moved = GripIK(m3, info3, layout=moved)
    np.testing.assert_array_equal(ik_moved.default_x(tri), ik_moved.x_default[np.arange(3), np.maximum(
        np.asarray(tri.contacts) - 1, 0)])
