"""Scene builders: counts per morphology, names, contact pairs, MJCF export, bad input."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mjx_chop.errors import ConfigError
from mjx_chop.scene import MORPHOLOGIES, ObjectSpec, SceneConfig, build, export_mjcf, reduced_config

EXPECTED_HAND_DOF = {"standard": 30, "long": 30, "large": 30, "trifinger": 12}


@pytest.mark.parametrize("morphology", list(MORPHOLOGIES))
def test_dof_counts(morphology: str) -> None:
    m, info = build(SceneConfig(morphology=morphology))
    hand = EXPECTED_HAND_DOF[morphology]
    assert len(info.hand_joints) == hand
    assert len(info.arm_joints) == 7
    assert m.nu == hand + 7  # a PD servo on every hinge
    n_free = 2 + 1  # two sticks + one object
    assert m.nq == hand + 7 + 7 * n_free
    assert m.nv == hand + 7 + 6 * n_free
    assert m.npair == info.n_pairs
    # no automatic collisions: only explicit pairs
    assert np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)


@pytest.mark.parametrize("morphology", list(MORPHOLOGIES))
def test_everything_named(morphology: str) -> None:
    m, _ = build(SceneConfig(morphology=morphology))
    for objtype, count in (
        (mujoco.mjtObj.mjOBJ_BODY, m.nbody),
        (mujoco.mjtObj.mjOBJ_JOINT, m.njnt),
        (mujoco.mjtObj.mjOBJ_GEOM, m.ngeom),
        (mujoco.mjtObj.mjOBJ_SITE, m.nsite),
        (mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu),
        (mujoco.mjtObj.mjOBJ_SENSOR, m.nsensor),
    ):
        start = 1 if objtype == mujoco.mjtObj.mjOBJ_BODY else 0  # body 0 is the world
        names = [mujoco.mj_id2name(m, objtype, i) for i in range(start, count)]
        assert all(names), f"unnamed {objtype.name}"
        assert len(set(names)) == len(names)


def test_sizes_scale_with_morphology() -> None:
    std, _ = build(SceneConfig())
    large, _ = build(SceneConfig(morphology="large"))
    long, _ = build(SceneConfig(morphology="long"))
    g = "index_proximal_capsule"
    assert large.geom(g).size[0] == pytest.approx(2 * std.geom(g).size[0])
    assert long.geom(g).size[1] == pytest.approx(2 * std.geom(g).size[1])
    assert long.geom(g).size[0] == pytest.approx(std.geom(g).size[0])


def test_stick_geometry_and_inertia() -> None:
    cfg = SceneConfig()
    m, _ = build(cfg)
    g = m.geom("stick1_capsule")
    assert g.size[0] == pytest.approx(0.004) and g.size[1] == pytest.approx(0.13)
    tip, rear = m.site("stick1_tip").pos, m.site("stick1_rear").pos
    assert np.linalg.norm(tip - rear) == pytest.approx(0.26)
    dof = m.jnt_dofadr[m.joint("stick1_free").id]
    assert np.all(m.dof_armature[dof:dof + 6] == pytest.approx(cfg.stick_armature))


def test_fingertip_sites_and_web() -> None:
    m, info = build(SceneConfig())
    assert info.tip_sites == ("thumb_tip", "index_tip", "middle_tip", "ring_tip", "little_tip")
    assert m.geom("web").type == mujoco.mjtGeom.mjGEOM_CAPSULE
    pairs = {(m.geom(m.pair_geom1[i]).name, m.geom(m.pair_geom2[i]).name) for i in range(m.npair)}
    assert ("web", "stick2_capsule") in pairs and ("stick1_capsule", "stick2_capsule") in pairs


def test_mjcf_export_loads_alone(tmp_path) -> None:
    path = export_mjcf(reduced_config(), str(tmp_path / "scene.xml"))
    m = mujoco.MjModel.from_xml_path(path)
    ref, _ = build(reduced_config())
    assert (m.nq, m.nv, m.nu, m.npair, m.nkey) == (ref.nq, ref.nv, ref.nu, ref.npair, 1)
    np.testing.assert_allclose(m.key_qpos[0], ref.key_qpos[0], rtol=1e-5, atol=1e-6)  # MJCF keeps ~6 digits


@pytest.mark.parametrize(
    "cfg, message",
    [
        (SceneConfig(morphology="octopus"), "unknown morphology 'octopus'; allowed: standard, long, large, trifinger"),
        (SceneConfig(objects=(ObjectSpec("sphere", (-0.01,)),)), "sphere size[0]=-0.01 m is out of range"),
        (SceneConfig(objects=(ObjectSpec("box", (0.05, 0.01, 0.01)),)), "allowed: [0.01, 0.02] m"),
        (SceneConfig(objects=(ObjectSpec("cylinder", (0.01,)),)), "unknown object type 'cylinder'"),
        (SceneConfig(objects=(ObjectSpec("capsule", (0.01,)),)), "takes 2 size(s)"),
        (SceneConfig(stick_radius=-0.004), "stick_radius=-0.004"),
        (SceneConfig(sim_dt=0.003), "not a whole multiple"),
        (SceneConfig(solver="pgs"), "unknown solver 'pgs'"),
        (SceneConfig(integrator="rk4"), "unknown integrator 'rk4'; allowed: implicitfast, discrete, euler"),
        (SceneConfig(hand_ctrl_margin=-0.1), "hand_ctrl_margin=-0.1 must be ≥ 0"),
    ],
)
def test_bad_scene_input(cfg: SceneConfig, message: str) -> None:
    with pytest.raises(ConfigError) as e:
        cfg.validate()
    assert message in str(e.value)


def test_hand_ctrl_margin_lets_the_finger_servos_push_past_their_range() -> None:
    """The hand's targets may pass the joint range by the margin (the arm's may not): a finger
    held at its range's edge with its target 0.1 rad past it pushes with kp·0.1, where the
    range-limited servo (MuJoCo clamps ctrl to ctrlrange) pushes with nothing."""
    margin, kp = 0.1, 6.0
    forces = {}
    for m_ in (0.0, margin):
        cfg = reduced_config().replace(hand_ctrl_margin=m_, hand_kp=kp)
        m, _ = build(cfg)
        hand = [i for i in range(m.nu) if m.joint(int(m.actuator_trnid[i, 0])).name.split("_")[0] in
                ("thumb", "index", "middle", "ring", "little")]
        joints = m.actuator_trnid[:, 0]
        grow = np.zeros(m.nu)
        grow[hand] = m_
        np.testing.assert_allclose(m.actuator_ctrlrange[:, 0], m.jnt_range[joints, 0] - grow, atol=1e-12)
        np.testing.assert_allclose(m.actuator_ctrlrange[:, 1], m.jnt_range[joints, 1] + grow, atol=1e-12)
        i = hand[1]
        d = mujoco.MjData(m)
        d.qpos[m.jnt_qposadr[joints[i]]] = m.jnt_range[joints[i], 1]
        d.ctrl[i] = m.jnt_range[joints[i], 1] + margin
        mujoco.mj_forward(m, d)
        forces[m_] = float(d.actuator_force[i])
    assert abs(forces[0.0]) < 1e-9
    np.testing.assert_allclose(forces[margin], kp * margin, rtol=1e-6)


def test_config_round_trip() -> None:
    cfg = SceneConfig(objects=(ObjectSpec("capsule", (0.006, 0.03), (0.1, 0.0)),), impratio=3.0)
    assert SceneConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ConfigError, match="unknown scene config keys"):
        SceneConfig.from_dict({"bogus": 1})


@pytest.mark.parametrize("morphology", ["standard", "long", "large", "trifinger"])
def test_ik_grip_keyframe_holds(morphology: str) -> None:
    """Every morphology ships an IK grip (scene/data/grip_<m>.json) whose keyframe holds both
    sticks in the full scene: native MuJoCo, PD targets of the keyframe, 5 s; measured 5-s tip
    drifts (mm): standard 2.5 / 12.4, long 1.7 / 0.9, large 4.4 / 2.1, trifinger 0.7 / 0.8
    (before its searched layout, its finger-closing keyframe dropped a stick within 5 s)."""
    from mjx_chop.scene.keyframe import load_grip_data

    assert load_grip_data(morphology) is not None
    m, _ = build(SceneConfig(morphology=morphology))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    tips0 = np.array([d.site(f"{s}_tip").xpos.copy() for s in ("stick1", "stick2")])
    for _ in range(int(round(5.0 / m.opt.timestep))):
        mujoco.mj_step(m, d)
    tips = np.array([d.site(f"{s}_tip").xpos for s in ("stick1", "stick2")])
    assert np.all(np.linalg.norm(tips - tips0, axis=1) < 0.02)
