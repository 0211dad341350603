"""The default grip keyframe: the T-pose arm with the sticks in the hand.

The fingers are put in a pre-grip pose (``PREGRIP``, fractions of each flexion range); the
sticks get a designed pose relative to the palm (``stick_poses_in_palm``: stick 1 from over the
index knuckle to between the thumb and index tips, stick 2 from under the web to ahead of the
ring tip). With the sticks held in place the fingers then close until they meet them, the PD
targets become the reached angles plus ``SQUEEZE`` on the fingers that touch, the sticks are
released and a short native-MuJoCo settle gives the keyframe ``grip``. Build-time only.
The shipped keyframes start from the grip IK's pose instead when ``scene/data/grip_<hand>.json``
exists (``mjx-chop keyframes``); the helpers here (``grip_qpos``, ``press_targets``,
``soft_release``) also settle the tracking task's grips.
"""
from __future__ import annotations

import dataclasses
import json
import os

import mujoco
import numpy as np

from mjx_chop.errors import ConfigError
from mjx_chop.scene.layout import StickLayout, default_stick_layout

from mjx_chop.scene.builder import ARM_JOINTS, ARM_KEYFRAME, STICK_NAMES, SceneInfo, quat_from_x_axis


# Which hand capsule touches which stick in the default (standard, 1,1,1,2,0) grip.
STANDARD_CONTACTS = (
    ("thumb_distal_capsule", 0),
    ("thumb_proximal_capsule", 1),
    ("index_distal_capsule", 0),
    ("middle_distal_capsule", 0),
    ("ring_distal_capsule", 1),
)
TRIFINGER_CONTACTS = (
    ("thumb_distal_capsule", 0),
    ("index_distal_capsule", 0),
    ("middle_distal_capsule", 1),
)




@dataclasses.dataclass(frozen=True)
class StickPose:
    """A stick's centre position (m) and orientation quaternion (w, x, y, z) in the palm frame."""

    pos: np.ndarray
    quat: np.ndarray
    axis: np.ndarray  # unit vector rear → tip


# Pre-grip flexion, as a fraction of each flexion joint's range: thumb and index tips about
# 1.5 cm apart, ring curled under the palm. The sticks are placed into this open hand.
PREGRIP = {"thumb": 0.3, "index": 0.28, "middle": 0.28, "ring": 0.5, "little": 0.4}
PREGRIP_TRIFINGER = {"thumb": 0.3, "index": 0.3, "middle": 0.3}
CLOSE_DELTA = 0.25  # fraction of range the touching fingers are driven past the pre-grip
SQUEEZE = 0.1  # rad past the reached angle, held as the PD target: the grip's press
# Rear support points (palm frame, standard hand, m): stick 1 over the index knuckle,
# stick 2 under the thumb–index web.
REAR_POINTS = ((0.06, 0.045, -0.004), (0.046, 0.03, -0.022))
REAR_POINTS_TRIFINGER = ((0.03, 0.01, -0.03), (0.03, -0.012, -0.035))
FRONT1_OFFSET = (0.0, -0.006, 0.0)  # m, palm frame, added to the thumb–index midpoint
FRONT2_OFFSET = (0.0, 0.0, 0.0)  # m, palm frame, added to the point ahead of the ring tip
REAR_OVERHANG = 0.07  # m the rear end sticks out behind the rear point (standard hand)


def is_flexion(jname: str) -> bool:
    """True for a finger joint that curls the finger (flexion, PIP, DIP, thumb IP), by name."""
    return "palm" not in jname and any(k in jname for k in ("flex", "pip", "dip", "_ip"))


def _closest_points(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest points of segments [a0, a1] and [b0, b1] (dense sampling; build-time helper)."""
    s = np.linspace(0.0, 1.0, 41)[:, None]
    pa, pb = a0 + s * (a1 - a0), b0 + s * (b1 - b0)
    dist = np.linalg.norm(pa[:, None] - pb[None], axis=2)
    i, j = np.unravel_index(np.argmin(dist), dist.shape)
    return pa[i], pb[j]


def _capsule(m: mujoco.MjModel, d: mujoco.MjData, name: str) -> tuple[np.ndarray, np.ndarray, float]:
    gid = m.geom(name).id
    half = m.geom_size[gid, 1]
    axis = d.geom_xmat[gid].reshape(3, 3)[:, 2]
    return d.geom_xpos[gid] - half * axis, d.geom_xpos[gid] + half * axis, float(m.geom_size[gid, 0])


class _Hand:
    """Host-side helper that poses the fingers by flexion fraction (build time only)."""

    def __init__(self, m: mujoco.MjModel, info: SceneInfo):
        self.m, self.info = m, info
        self.joint_of = [m.joint(m.actuator_trnid[i, 0]).name for i in range(m.nu)]
        self.qadr = np.array([m.jnt_qposadr[m.actuator_trnid[i, 0]] for i in range(m.nu)])
        joint_range = m.jnt_range[m.actuator_trnid[:, 0]]  # not the ctrl range: it may pass it
        self.lo, self.hi = joint_range[:, 0], joint_range[:, 1]
        self.flex = np.array([is_flexion(j) for j in self.joint_of])
        self.finger = [j.split("_")[0] for j in self.joint_of]

    def targets(self, base: np.ndarray, fractions: dict[str, float]) -> np.ndarray:
        out = base.copy()
        for i, f in enumerate(self.finger):
            if self.flex[i] and f in fractions:
                out[i] = self.lo[i] + fractions[f] * (self.hi[i] - self.lo[i])
        return out


def stick_poses_in_palm(m: mujoco.MjModel, info: SceneInfo) -> tuple[StickPose, StickPose]:
    """Default poses of stick 1 (upper) and stick 2 (lower) relative to the palm (the T-pose grip).

    The hand is put in its pre-grip pose. Stick 1 runs from over the index knuckle to the
    midpoint between the thumb and index fingertips; stick 2 from under the web to just ahead of
    the ring fingertip along its closing direction (middle fingertip on the tri-finger hand).
    """
    d = mujoco.MjData(m)
    hand = _Hand(m, info)
    tri = info.hand.name == "trifinger"
    size = info.hand.palm_radius / 0.012 if not tri else 1.0
    pre = PREGRIP_TRIFINGER if tri else PREGRIP
    d.qpos[hand.qadr] = hand.targets(d.qpos[hand.qadr], pre)
    mujoco.mj_kinematics(m, d)
    palm_pos, palm_mat = d.body("palm").xpos.copy(), d.body("palm").xmat.reshape(3, 3).copy()

    def to_palm(p: np.ndarray) -> np.ndarray:
        return palm_mat.T @ (p - palm_pos)

    thumb = _capsule(m, d, "thumb_distal_capsule")
    index = _capsule(m, d, "index_distal_capsule")
    pt, pi = _closest_points(thumb[0], thumb[1], index[0], index[1])
    front1 = to_palm(0.5 * (pt + pi)) + np.asarray(FRONT1_OFFSET)
    lower = "middle" if tri else "ring"
    pad_now = to_palm(d.geom_xpos[m.geom(f"{lower}_distal_capsule").id].copy())
    d.qpos[hand.qadr] = hand.targets(d.qpos[hand.qadr], {lower: pre[lower] + 0.05})
    mujoco.mj_kinematics(m, d)
    pad_next = to_palm(d.geom_xpos[m.geom(f"{lower}_distal_capsule").id].copy())
    closing = (pad_next - pad_now) / np.linalg.norm(pad_next - pad_now)
    r_lower = float(m.geom_size[m.geom(f"{lower}_distal_capsule").id, 0])
    front2 = pad_now + (r_lower + info.config.stick_radius + 0.004) * closing + np.asarray(FRONT2_OFFSET)
    rears = REAR_POINTS_TRIFINGER if tri else REAR_POINTS
    h = info.config.stick_half_length
    poses = []
    for rear, front in zip(rears, (front1, front2)):
        a = size * np.asarray(rear)
        axis = (front - a) / np.linalg.norm(front - a)
        centre = a + (h - size * REAR_OVERHANG) * axis
        poses.append(StickPose(centre, quat_from_x_axis(axis, np.array([0.0, 0.0, 1.0])), axis))
    return poses[0], poses[1]


def grip_keyframe(m: mujoco.MjModel, info: SceneInfo, close_s: float = 0.4, settle_s: float = 0.6) -> tuple[np.ndarray, np.ndarray]:
    """Compute the ``grip`` keyframe: returns (qpos, ctrl) for model ``m``.

    1. Arm at ``ARM_KEYFRAME``, fingers at the pre-grip pose, sticks at ``stick_poses_in_palm``
       and held there.
    2. ``close_s`` seconds: every finger's flexion servos drive ``CLOSE_DELTA`` of their range
       past the pre-grip; fingers stop where they meet a stick.
    3. The targets become the reached angles plus ``SQUEEZE`` on the fingers that touch; the
       sticks are released and everything settles for ``settle_s`` seconds.
    """
    d = mujoco.MjData(m)
    mujoco.mj_resetData(m, d)
    hand = _Hand(m, info)
    tri = info.hand.name == "trifinger"
    pre = PREGRIP_TRIFINGER if tri else PREGRIP
    for name, angle in zip(info.arm_joints, ARM_KEYFRAME):
        d.joint(name).qpos = angle
    d.qpos[hand.qadr] = hand.targets(d.qpos[hand.qadr], pre)
    mujoco.mj_kinematics(m, d)
    palm_pos = d.body("palm").xpos.copy()
    palm_mat = d.body("palm").xmat.reshape(3, 3).copy()
    stick_qpos = []
    for name, pose in zip(STICK_NAMES, stick_poses_in_palm(m, info)):
        q = np.zeros(4)
        mujoco.mju_mulQuat(q, d.body("palm").xquat.copy(), pose.quat)
        stick_qpos.append(np.r_[palm_pos + palm_mat @ pose.pos, q])
    stick_adr = [m.jnt_qposadr[m.joint(f"{s}_free").id] for s in STICK_NAMES]
    stick_dof = [m.jnt_dofadr[m.joint(f"{s}_free").id] for s in STICK_NAMES]

    def hold_sticks() -> None:
        for adr, dof, qp in zip(stick_adr, stick_dof, stick_qpos):
            d.qpos[adr:adr + 7] = qp
            d.qvel[dof:dof + 6] = 0.0

    d.ctrl[:] = hand.targets(d.qpos[hand.qadr], {f: v + CLOSE_DELTA for f, v in pre.items()})
    hold_sticks()
    for _ in range(int(round(close_s / m.opt.timestep))):
        mujoco.mj_step(m, d)
        hold_sticks()
    mujoco.mj_forward(m, d)
    touching = set()
    for c in d.contact[: d.ncon]:
        for g in (c.geom1, c.geom2):
            touching.add(m.geom(g).name.split("_")[0])
    ctrl = d.qpos[hand.qadr].copy()
    for i, f in enumerate(hand.finger):
        if hand.flex[i] and f in touching:
            ctrl[i] += SQUEEZE
    ctrl = np.clip(ctrl, hand.lo, hand.hi)
    d.ctrl[:] = ctrl
    d.qvel[:] = 0.0
    for _ in range(int(round(settle_s / m.opt.timestep))):
        mujoco.mj_step(m, d)
    return d.qpos.copy(), ctrl


# ----------------------------------------------------------------------------------------------
# Keyframe from a shipped IK grip (mjx_chop/scene/data/grip_<morphology>.json, made by
# `mjx-chop keyframes`): the hand pose of a style solved by the grip IK, with the sticks at the
# default layout. Morphologies without such a file use ``grip_keyframe`` above.
DATA_DIR = os.path.join(os.path.dirname(__file__), "data")
PRESS = 0.003  # m: PD targets push each touching fingertip this far into its stick
RAMP_S, RELEASE_S, SETTLE_S = 0.5, 1.5, 2.0  # s: press ramp, weld fade-out, free settle


def grip_data_path(morphology: str) -> str:
    return os.path.join(DATA_DIR, f"grip_{morphology}.json")


def load_grip_data(morphology: str) -> dict | None:
    """The shipped IK grip of ``morphology`` (JSON), or None if there is none."""
    path = grip_data_path(morphology)
    if not os.path.exists(path):
        return None
    with open(path) as f:
        data = json.load(f)
    for key in ("style", "q_rad"):
        if key not in data:
            raise ConfigError(f"{path} is not a grip file: missing {key!r}")
    return data


def grip_qpos(m: mujoco.MjModel, info: SceneInfo, layout: StickLayout, q_hand: dict[str, float],
              arm_q: np.ndarray | None = None) -> np.ndarray:
    """qpos with the arm at ``arm_q`` (default ``ARM_KEYFRAME``), the hand at ``q_hand`` (joint
    name → rad) and both sticks at ``layout`` relative to the palm."""
    d = mujoco.MjData(m)
    mujoco.mj_resetData(m, d)
    for (name, _, _), angle in zip(ARM_JOINTS, ARM_KEYFRAME if arm_q is None else arm_q):
        if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name) >= 0:  # absent in the reduced scene
            d.joint(name).qpos = angle
    for name, angle in q_hand.items():
        d.joint(name).qpos = angle
    mujoco.mj_kinematics(m, d)
    palm = d.body("palm")
    rot = palm.xmat.reshape(3, 3)
    for k, stick in enumerate(STICK_NAMES):
        quat = np.zeros(4)
        mujoco.mju_mulQuat(quat, palm.xquat.copy(), quat_from_x_axis(layout.axis[k], np.array([0.0, 0.0, 1.0])))
        d.joint(f"{stick}_free").qpos = np.r_[palm.xpos + rot @ layout.centre(k), quat]
    return d.qpos.copy()


def press_targets(m: mujoco.MjModel, info: SceneInfo, qpos: np.ndarray, contacts: tuple[int, ...],
                  press: float = PRESS) -> np.ndarray:
    """PD targets (nu,): the pose's angles, plus for each touching finger the joint offset
    (pseudo-inverse of its fingertip Jacobian) that moves its contact point ``press`` m into
    its stick along the contact normal."""
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    hand_ids = [m.joint(j).id for j in info.hand_joints]
    dofs = m.jnt_dofadr[hand_ids]
    target = qpos[m.jnt_qposadr[hand_ids]].copy()
    fromto = np.zeros(6)
    for finger, stick in zip(info.hand.finger_names, contacts):
        if stick == 0:
            continue
        gid = m.geom(f"{finger}_distal_capsule").id
        mujoco.mj_geomDistance(m, d, gid, m.geom(f"{STICK_NAMES[stick - 1]}_capsule").id, 0.3, fromto)
        normal = fromto[3:] - fromto[:3]
        normal /= np.linalg.norm(normal) + 1e-12
        jacp = np.zeros((3, m.nv))
        mujoco.mj_jac(m, d, jacp, None, fromto[:3].copy(), m.geom_bodyid[gid])
        own = np.array([j.startswith(f"{finger}_") and "palm" not in j for j in info.hand_joints], float)
        target += np.linalg.pinv(jacp[:, dofs] * own, rcond=1e-3) @ (press * normal)
    ctrl = qpos[m.jnt_qposadr[m.actuator_trnid[:, 0]]].copy()
    index = {jid: i for i, jid in enumerate(hand_ids)}
    for a in range(m.nu):
        jid = int(m.actuator_trnid[a, 0])
        if jid in index:
            ctrl[a] = target[index[jid]]
    return np.clip(ctrl, m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1])


def soft_release(spec: mujoco.MjSpec, qpos: np.ndarray, ctrl: np.ndarray) -> np.ndarray:
    """Settle a grip without an impulse: each stick is welded to the palm, the press is ramped
    in over ``RAMP_S``, the welds fade out over ``RELEASE_S`` (solref time constant 0.02 → 1 s),
    then everything moves freely for ``SETTLE_S``. Returns the settled qpos."""
    work = spec.copy()
    for stick in STICK_NAMES:
        work.add_equality(name=f"{stick}_pin", type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                          name1=stick, name2="palm", solref=[0.02, 1.0])
    m = work.compile()
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    for stick in STICK_NAMES:  # weld reference = the current relative pose (palm in stick frame)
        e = m.equality(f"{stick}_pin").id
        b1, b2 = d.body(stick), d.body("palm")
        inv = np.zeros(4)
        mujoco.mju_negQuat(inv, b1.xquat)
        rel = np.zeros(4)
        mujoco.mju_mulQuat(rel, inv, b2.xquat)
        m.eq_data[e, 0:3] = 0.0
        m.eq_data[e, 3:6] = b1.xmat.reshape(3, 3).T @ (b2.xpos - b1.xpos)
        m.eq_data[e, 6:10] = rel
        m.eq_data[e, 10] = 1.0
    start = qpos[m.jnt_qposadr[m.actuator_trnid[:, 0]]]
    n_ramp, n_release, n_settle = (int(round(t / m.opt.timestep)) for t in (RAMP_S, RELEASE_S, SETTLE_S))
    for k in range(n_ramp):
        a = (k + 1) / n_ramp
        d.ctrl[:] = (1 - a) * start + a * ctrl
        mujoco.mj_step(m, d)
    for k in range(n_release):
        m.eq_solref[:, 0] = 0.02 * 50.0 ** ((k + 1) / n_release)
        mujoco.mj_step(m, d)
    d.eq_active[:] = 0
    for _ in range(n_settle):
        mujoco.mj_step(m, d)
    return d.qpos.copy()


def ik_grip_keyframe(spec: mujoco.MjSpec, m: mujoco.MjModel, info: SceneInfo, data: dict) -> tuple[np.ndarray, np.ndarray]:
    """(qpos, ctrl) of the keyframe made from a shipped IK grip: press targets + soft release."""
    contacts = tuple(int(c) for c in str(data["style"]).split(","))
    qpos = grip_qpos(m, info, default_stick_layout(info), data["q_rad"])
    ctrl = press_targets(m, info, qpos, contacts)
    return soft_release(spec, qpos, ctrl), ctrl
