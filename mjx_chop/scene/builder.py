"""Assemble the full scene with ``mujoco.MjSpec``: arm, hand, chopsticks, objects, table.

World frame: z up, table top at z = 0. The shoulder is fixed at ``SHOULDER_POS``; with all arm
joints at 0 the arm points along world +x and the palm frame equals the world frame.

Contacts are explicit ``<pair>``s only (every geom has contype = conaffinity = 0), so MJX tests
exactly the pairs that matter: hand capsules ↔ sticks, stick ↔ stick, sticks ↔ table,
sticks ↔ objects, objects ↔ table.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import mujoco
import numpy as np

from mjx_chop.scene.config import SceneConfig
from mjx_chop.scene.hand import HandGeometry, add_hand, hand_geometry

SHOULDER_POS = (-0.5, -0.12, 0.36)  # m, world
UPPER_ARM = 0.3  # m
FOREARM = 0.3  # m
ARM_JOINTS = (
    ("shoulder_yaw", (0, 0, 1), (-1.6, 1.6)),
    ("shoulder_pitch", (0, 1, 0), (-1.6, 1.6)),
    ("shoulder_roll", (1, 0, 0), (-1.6, 1.6)),
    ("elbow", (0, 1, 0), (-2.5, 0.1)),
    ("wrist_roll", (1, 0, 0), (-1.0, 2.6)),
    ("wrist_pitch", (0, 1, 0), (-1.2, 1.2)),
    ("wrist_yaw", (0, 0, 1), (-0.8, 0.8)),
)
# Keyframe arm angles (rad), in ARM_JOINTS order: hand in front of the body, thumb up,
# sticks pointing forward and down towards the table.
ARM_KEYFRAME = (0.25, 0.55, 0.0, -0.95, 1.35, 0.25, 0.0)
STICK_NAMES = ("stick1", "stick2")  # 1 = upper, 2 = lower (SPEC §1)
TABLE_CENTRE = (0.1, 0.0, -0.02)  # m: table box centre (its top at z = 0)
TABLE_HALF_SIZE = (0.45, 0.45, 0.02)  # m
TABLE_XY = tuple((c - h, c + h) for c, h in zip(TABLE_CENTRE[:2], TABLE_HALF_SIZE[:2]))  # top's x, y extent (m)
STICK_RGBA = ((0.55, 0.33, 0.16, 1.0), (0.75, 0.5, 0.25, 1.0))


@dataclasses.dataclass(frozen=True)
class SceneInfo:
    """Names resolved while building; the env turns them into indices once."""

    config: SceneConfig
    hand: HandGeometry
    hand_joints: tuple[str, ...]
    arm_joints: tuple[str, ...]
    hand_contact_geoms: tuple[str, ...]
    tip_sites: tuple[str, ...]
    object_names: tuple[str, ...]
    n_pairs: int


def _stick_geom_name(i: int) -> str:
    return f"{STICK_NAMES[i]}_capsule"


def _add_stick(world: mujoco.MjsBody, i: int, cfg: SceneConfig) -> None:
    name = STICK_NAMES[i]
    body = world.add_body(name=name, pos=[0.0, 0.1 * i, 0.5])
    fj = body.add_freejoint(name=f"{name}_free")
    fj.armature = cfg.stick_armature
    h, r = cfg.stick_half_length, cfg.stick_radius
    body.add_geom(
        name=_stick_geom_name(i),
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=[-h, 0, 0, h, 0, 0],
        size=[r, 0, 0],
        density=cfg.stick_density,
        rgba=list(STICK_RGBA[i]),
        contype=0,
        conaffinity=0,
    )
    # The stick's +x end is the working tip; -x is the rear end.
    body.add_site(name=f"{name}_tip", pos=[h, 0, 0], size=[0.003, 0, 0], rgba=[0.2, 0.2, 1, 1])
    body.add_site(name=f"{name}_rear", pos=[-h, 0, 0], size=[0.003, 0, 0], rgba=[0.2, 0.2, 1, 1])
    if cfg.objects:  # the volume of the tip's touch sensor (objects only touch near the tips)
        body.add_site(name=f"{name}_tip_zone", pos=[h - 0.006, 0, 0], size=[0.014, 0, 0], rgba=[0, 0, 0, 0])
    body.add_site(name=f"{name}_com", pos=[0, 0, 0], size=[0.001, 0, 0], rgba=[0, 0, 0, 0])


def _object_geom(body: mujoco.MjsBody, name: str, obj_type: str, sizes: Sequence[float]) -> float:
    """Add the object's geom; returns the half-height it rests on (m)."""
    if obj_type == "sphere":
        body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[sizes[0], 0, 0])
        rest = sizes[0]
    elif obj_type == "capsule":
        r, length = sizes
        body.add_geom(
            name=name, type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[-length / 2, 0, 0, length / 2, 0, 0], size=[r, 0, 0]
        )
        rest = r
    else:
        body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=[s / 2 for s in sizes])
        rest = sizes[2] / 2
    g = body.geoms[-1]
    g.contype, g.conaffinity, g.density = 0, 0, 500.0
    g.rgba = [0.2, 0.6, 0.3, 1.0]
    return rest


def build_spec(cfg: SceneConfig) -> tuple[mujoco.MjSpec, SceneInfo]:
    """Build the scene described by ``cfg`` (no keyframe yet: see ``scene.keyframe``)."""
    cfg.validate()
    geom = hand_geometry(cfg.morphology)
    spec = mujoco.MjSpec()
    spec.modelname = f"chopsticks_{cfg.morphology}"
    opt = spec.option
    opt.timestep = cfg.sim_dt
    opt.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{cfg.integrator.upper()}")
    opt.solver = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG}[cfg.solver]
    opt.cone = {"elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC, "pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL}[cfg.cone]
    opt.iterations = cfg.iterations
    opt.ls_iterations = cfg.ls_iterations
    opt.impratio = cfg.impratio
    opt.noslip_iterations = int(cfg.noslip_iterations)
    spec.compiler.autolimits = True
    spec.compiler.degree = False  # all angles in rad
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    world = spec.worldbody
    world.add_light(name="key_light", pos=[0.2, -0.6, 1.2], dir=[-0.2, 0.5, -1.0], diffuse=[0.8, 0.8, 0.8])
    world.add_light(name="fill_light", pos=[-0.5, 0.6, 1.0], dir=[0.5, -0.5, -1.0], diffuse=[0.4, 0.4, 0.4])
    world.add_camera(name="front", pos=[0.45, -0.35, 0.45], xyaxes=[0.6, 0.8, 0, -0.35, 0.26, 0.9])

    if cfg.table:
        world.add_geom(
            name="table",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=list(TABLE_CENTRE),
            size=list(TABLE_HALF_SIZE),
            rgba=[0.55, 0.55, 0.6, 1.0],
            contype=0,
            conaffinity=0,
        )

    arm_joints: list[str] = []
    if cfg.arm:
        palm, arm_joints = add_arm(world, cfg.arm_armature)
    else:
        # Reduced scene: the palm is fixed in the world where the keyframe's arm puts it.
        pos, quat = keyframe_palm_pose()
        palm = world.add_body(name="palm", pos=list(pos), quat=list(quat))
    hand_names = add_hand(palm, geom, cfg.hand_armature, 0.0)
    if cfg.contact_set == "tips":
        hand_contacts = [g for g in hand_names["contact_geoms"] if g == "web" or g.endswith("_distal_capsule")]
    else:
        hand_contacts = hand_names["contact_geoms"]

    for i in range(2):
        _add_stick(world, i, cfg)
    object_names: list[str] = []
    for k, obj in enumerate(cfg.objects):
        name = f"object{k}"
        body = world.add_body(name=name, pos=[obj.position[0], obj.position[1], 0.05])
        body.add_freejoint(name=f"{name}_free").armature = cfg.object_armature
        rest = _object_geom(body, f"{name}_geom", obj.type, obj.sizes)
        body.pos = [obj.position[0], obj.position[1], rest]
        object_names.append(name)

    # Explicit contact pairs.
    def pair(g1: str, g2: str, friction=cfg.friction, condim: int = cfg.condim) -> None:
        spec.add_pair(
            name=f"{g1}__{g2}",
            geomname1=g1,
            geomname2=g2,
            condim=condim,
            friction=[friction[0], friction[0], friction[1], friction[2], friction[2]],
            solref=list(cfg.solref),
            solimp=[*cfg.solimp, 0.5, 2.0],
        )

    sticks = [_stick_geom_name(0), _stick_geom_name(1)]
    for g in hand_contacts:
        for s in sticks:
            pair(g, s, cfg.pad_friction, cfg.pad_condim)
    pair(sticks[0], sticks[1])
    if cfg.table:
        for s in sticks:
            pair(s, "table")
    for name in object_names:
        for s in sticks:
            pair(s, f"{name}_geom")
        if cfg.table:
            pair(f"{name}_geom", "table")

    # PD servos on every joint: position actuators, damping kv handled implicitly by implicitfast.
    def servo(jname: str, kp: float, kv: float, force: float, margin: float = 0.0) -> None:
        j = spec.joint(jname)
        act = spec.add_actuator(name=jname, target=jname, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=kp, kv=kv)
        act.ctrlrange = [j.range[0] - margin, j.range[1] + margin]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-force, force]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE

    for jname in arm_joints:
        if jname.startswith("wrist"):
            servo(jname, cfg.wrist_kp, cfg.wrist_kv, cfg.wrist_force)
        else:
            servo(jname, cfg.arm_kp, cfg.arm_kv, cfg.arm_force)
    for jname in hand_names["joints"]:
        servo(jname, cfg.hand_kp, cfg.hand_kv, cfg.hand_force, cfg.hand_ctrl_margin)

    # Sensors: stick and object poses/velocities in the palm frame, fingertip touch.
    for body in [*STICK_NAMES, *object_names]:
        for stype, suffix in (
            (mujoco.mjtSensor.mjSENS_FRAMEPOS, "pos"),
            (mujoco.mjtSensor.mjSENS_FRAMEQUAT, "quat"),
            (mujoco.mjtSensor.mjSENS_FRAMELINVEL, "linvel"),
            (mujoco.mjtSensor.mjSENS_FRAMEANGVEL, "angvel"),
        ):
            spec.add_sensor(
                name=f"{body}_{suffix}",
                type=stype,
                objtype=mujoco.mjtObj.mjOBJ_XBODY,  # the body frame (mjOBJ_BODY would be the inertial frame)
                objname=body,
                reftype=mujoco.mjtObj.mjOBJ_XBODY,
                refname="palm",
            )
    if object_names:  # f_chop of SPEC §5: the normal force on each stick's last 2 cm (N)
        for stick in STICK_NAMES:
            spec.add_sensor(name=f"{stick}_tip_touch", type=mujoco.mjtSensor.mjSENS_TOUCH,
                            objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"{stick}_tip_zone")
    for f in geom.finger_names:
        spec.add_sensor(name=f"{f}_touch", type=mujoco.mjtSensor.mjSENS_TOUCH, objtype=mujoco.mjtObj.mjOBJ_SITE,
                        objname=f"{f}_pad")
    info = SceneInfo(
        config=cfg,
        hand=geom,
        hand_joints=tuple(hand_names["joints"]),
        arm_joints=tuple(arm_joints),
        hand_contact_geoms=tuple(hand_contacts),
        tip_sites=tuple(hand_names["tip_sites"]),
        object_names=tuple(object_names),
        n_pairs=len(spec.pairs),
    )
    return spec, info


def add_arm(world: mujoco.MjsBody, armature: float) -> tuple[mujoco.MjsBody, list[str]]:
    """Shoulder (3 hinges), elbow, and the ``palm`` body carrying the 3 wrist hinges.

    Returns the palm body and the arm joint names in ARM_JOINTS order.
    """
    names: list[str] = []

    def joints(body: mujoco.MjsBody, spec_rows, arm: float) -> None:
        for jname, axis, rng in spec_rows:
            body.add_joint(name=jname, axis=list(axis), range=list(rng), armature=arm)
            names.append(jname)

    upper = world.add_body(name="upper_arm", pos=list(SHOULDER_POS))
    joints(upper, ARM_JOINTS[:3], armature)
    upper.add_geom(name="upper_arm_capsule", type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, UPPER_ARM, 0, 0],
                   size=[0.035, 0, 0], density=1000.0, rgba=[0.4, 0.45, 0.55, 1], contype=0, conaffinity=0)
    fore = upper.add_body(name="forearm", pos=[UPPER_ARM, 0, 0])
    joints(fore, ARM_JOINTS[3:4], armature)
    fore.add_geom(name="forearm_capsule", type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, FOREARM - 0.03, 0, 0],
                  size=[0.028, 0, 0], density=1000.0, rgba=[0.4, 0.45, 0.55, 1], contype=0, conaffinity=0)
    palm = fore.add_body(name="palm", pos=[FOREARM, 0, 0])
    joints(palm, ARM_JOINTS[4:], armature / 4)
    return palm, names


def keyframe_palm_pose() -> tuple[np.ndarray, np.ndarray]:
    """World position (m) and quaternion of the palm when the arm is at ``ARM_KEYFRAME``."""
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.compiler.autolimits = True
    palm, _ = add_arm(spec.worldbody, 0.0)
    palm.add_geom(size=[0.01, 0, 0])
    m = spec.compile()
    d = mujoco.MjData(m)
    d.qpos[:] = ARM_KEYFRAME
    mujoco.mj_kinematics(m, d)
    return d.body("palm").xpos.copy(), d.body("palm").xquat.copy()


def quat_from_x_axis(x_axis: np.ndarray, up_hint: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a frame whose x axis is ``x_axis``, y ⟂ x towards ``up_hint``."""
    x = x_axis / np.linalg.norm(x_axis)
    y = up_hint - up_hint.dot(x) * x
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.stack([x, y, z], axis=1).reshape(-1))
    return q
