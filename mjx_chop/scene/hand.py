"""Procedural hand models (SPEC §2): the 30-DoF human hand and its morphologies.

Palm frame (the ``palm`` body, origin at the wrist centre) for a right hand:
x distal (towards the fingertips), y radial (towards the thumb), z dorsal (back of the hand).
Finger flexion rotates a finger's x axis towards -z (the palm side), i.e. about +y.

Joint tree (Ye et al. 2012): four palm bones (metacarpals) from the wrist to the bases of the
index, middle, ring and little finger, 2 DoF each (flexion, abduction); each of those fingers
has MCP flexion + abduction, PIP and DIP (4 DoF); the thumb has CMC flexion, abduction and roll,
MCP flexion and abduction, and IP (6 DoF). 8 + 16 + 6 = 30 DoF. All collision shapes are
capsules; the thumb–index web ("union valley") is a capsule fixed to the palm.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import mujoco
import numpy as np

from mjx_chop.errors import ConfigError, unknown

Vec3 = tuple[float, float, float]

# Joint limits in rad. Flexion > 0 curls towards the palm.
FINGER_RANGES = {
    "mcp_flex": (-0.35, 1.6),
    "mcp_abd": (-0.35, 0.35),
    "pip": (0.0, 1.8),
    "dip": (0.0, 1.4),
}
PALM_BONE_RANGES = {"palm_flex": (-0.15, 0.3), "palm_abd": (-0.12, 0.12)}
THUMB_RANGES = {
    "cmc_flex": (-0.6, 1.2),
    "cmc_abd": (-0.6, 0.9),
    "cmc_roll": (-0.9, 0.9),
    "mcp_flex": (-0.3, 1.1),
    "mcp_abd": (-0.4, 0.4),
    "ip": (-0.3, 1.5),
}


@dataclasses.dataclass(frozen=True)
class FingerGeometry:
    """One finger in the palm frame. Lengths and radii in m.

    ``base``: where the finger's first movable bone starts (the palm-bone root for the four
    long fingers, the CMC joint for the thumb). ``direction``: the finger's x axis when all its
    joints are 0. ``flex_direction``: where the tip moves under positive flexion (made
    orthogonal to ``direction``). ``bones``: segment lengths from proximal to distal, the first
    being the palm bone (long fingers) or thumb metacarpal. ``radii``: one per bone.
    """

    name: str
    base: Vec3
    direction: Vec3
    flex_direction: Vec3
    bones: tuple[float, ...]
    radii: tuple[float, ...]
    kind: str  # "finger" (palm bone + 3 phalanges), "thumb" (3 bones), "claw" (3 phalanges)


@dataclasses.dataclass(frozen=True)
class HandGeometry:
    """A whole hand: its fingers (thumb first) and the web capsule, in the palm frame."""

    name: str
    fingers: tuple[FingerGeometry, ...]
    web_from: Vec3 | None
    web_to: Vec3 | None
    web_radius: float
    palm_radius: float  # radius of the wrist/palm root capsule
    mass_density: float = 1100.0  # kg/m^3, soft tissue + bone

    @property
    def finger_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fingers)


def _standard_geometry() -> HandGeometry:
    long = []
    # name, root y, metacarpal, proximal, middle, distal, fan angle about z (rad)
    table = [
        ("index", 0.021, 0.082, 0.043, 0.025, 0.021, 0.06),
        ("middle", 0.007, 0.080, 0.047, 0.029, 0.022, 0.0),
        ("ring", -0.007, 0.076, 0.044, 0.027, 0.021, -0.06),
        ("little", -0.021, 0.070, 0.035, 0.020, 0.019, -0.13),
    ]
    for name, y, meta, prox, mid, dist, fan in table:
        direction = (float(np.cos(fan)), float(np.sin(fan)), 0.0)
        long.append(
            FingerGeometry(
                name=name,
                base=(0.0, y, 0.0),
                direction=direction,
                flex_direction=(0.0, 0.0, -1.0),
                bones=(meta, prox, mid, dist),
                radii=(0.0085, 0.0085, 0.008, 0.0075),
                kind="finger",
            )
        )
    thumb = FingerGeometry(
        name="thumb",
        base=(0.02, 0.024, -0.014),
        direction=(0.75, 0.5, -0.45),
        flex_direction=(0.1, -1.0, 0.1),
        bones=(0.046, 0.034, 0.028),
        radii=(0.0105, 0.0095, 0.0085),
        kind="thumb",
    )
    return HandGeometry(
        name="standard",
        fingers=(thumb, *long),
        web_from=(0.026, 0.030, -0.010),
        web_to=(0.066, 0.030, -0.004),
        web_radius=0.0065,
        palm_radius=0.012,
    )


def _scaled(geom: HandGeometry, name: str, finger_scale: float, hand_scale: float) -> HandGeometry:
    """Scale finger lengths by ``finger_scale`` (phalanges only) and everything by ``hand_scale``."""

    def s(v: Sequence[float]) -> Vec3:
        return tuple(float(hand_scale * c) for c in v)  # type: ignore[return-value]

    fingers = []
    for f in geom.fingers:
        n_palm = 1 if f.kind in ("finger", "thumb") else 0
        bones = tuple(
            hand_scale * b * (finger_scale if i >= n_palm else 1.0) for i, b in enumerate(f.bones)
        )
        fingers.append(
            dataclasses.replace(
                f, base=s(f.base), bones=bones, radii=tuple(hand_scale * r for r in f.radii)
            )
        )
    return dataclasses.replace(
        geom,
        name=name,
        fingers=tuple(fingers),
        web_from=s(geom.web_from) if geom.web_from else None,
        web_to=s(geom.web_to) if geom.web_to else None,
        web_radius=hand_scale * geom.web_radius,
        palm_radius=hand_scale * geom.palm_radius,
    )


def _trifinger_geometry() -> HandGeometry:
    """Arcade-claw hand: three identical 3-phalanx fingers 120° apart around the palm axis."""
    fingers = []
    names = ("thumb", "index", "middle")
    for name, angle in zip(names, (np.pi / 2, np.pi / 2 + 2 * np.pi / 3, np.pi / 2 - 2 * np.pi / 3)):
        radial = np.array([0.0, np.sin(angle), -np.cos(angle)])  # angle measured from -z (palm)
        base = np.array([0.075, 0.0, -0.005]) + 0.022 * radial
        fingers.append(
            FingerGeometry(
                name=name,
                base=tuple(float(c) for c in base),
                direction=(1.0, 0.0, 0.0),
                flex_direction=tuple(float(c) for c in -radial),
                bones=(0.045, 0.03, 0.024),
                radii=(0.0085, 0.008, 0.0075),
                kind="claw",
            )
        )
    return HandGeometry(
        name="trifinger",
        fingers=tuple(fingers),
        web_from=None,
        web_to=None,
        web_radius=0.0,
        palm_radius=0.025,
    )


def hand_geometry(morphology: str) -> HandGeometry:
    """The geometry of a named morphology (SPEC §2, §7.4)."""
    if morphology not in MORPHOLOGIES:
        raise unknown("morphology", morphology, MORPHOLOGIES)
    return MORPHOLOGIES[morphology]()


MORPHOLOGIES = {
    "standard": _standard_geometry,
    "long": lambda: _scaled(_standard_geometry(), "long", finger_scale=2.0, hand_scale=1.0),
    "large": lambda: _scaled(_standard_geometry(), "large", finger_scale=1.0, hand_scale=2.0),
    "trifinger": _trifinger_geometry,
}


def _unit(v: Sequence[float]) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    n = np.linalg.norm(a)
    if n < 1e-12:
        raise ConfigError(f"zero-length direction {tuple(v)}")
    return a / n


def finger_frame(f: FingerGeometry) -> np.ndarray:
    """Rotation matrix (columns x, y, z) of a finger's zero pose in the palm frame.

    x along the finger; y the flexion axis (x × flex_direction), so that +flexion moves the tip
    towards ``flex_direction``; z = x × y.
    """
    x = _unit(f.direction)
    fd = np.asarray(f.flex_direction, dtype=float)
    fd = _unit(fd - fd.dot(x) * x)
    y = np.cross(x, fd)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=1)


def _mat2quat(mat: np.ndarray) -> list[float]:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(mat).reshape(-1))
    return q.tolist()


def _capsule(body: mujoco.MjsBody, name: str, length: float, radius: float, rgba: Sequence[float], density: float) -> None:
    body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=[0, 0, 0, length, 0, 0],
        size=[radius, 0, 0],
        rgba=list(rgba),
        density=density,
        contype=0,
        conaffinity=0,
    )


SKIN = (0.85, 0.68, 0.58, 1.0)
PALM_SKIN = (0.8, 0.62, 0.52, 1.0)


def add_hand(
    palm: mujoco.MjsBody,
    geom: HandGeometry,
    joint_armature: float,
    joint_damping: float,
) -> dict[str, list[str]]:
    """Add the hand's bones, joints, capsules and fingertip sites under ``palm``.

    Returns ``{"joints": [...], "contact_geoms": [...], "tip_sites": [...]}`` with names in
    tree order; ``contact_geoms`` are the capsules that may touch the chopsticks.
    """
    joints: list[str] = []
    contact_geoms: list[str] = []
    tip_sites: list[str] = []
    palm.add_geom(
        name="palm_root",
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=[0, -geom.palm_radius, 0, 0, geom.palm_radius, 0],
        size=[geom.palm_radius, 0, 0],
        rgba=list(PALM_SKIN),
        density=geom.mass_density,
        contype=0,
        conaffinity=0,
    )
    if geom.web_from is not None and geom.web_to is not None:
        palm.add_geom(
            name="web",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[*geom.web_from, *geom.web_to],
            size=[geom.web_radius, 0, 0],
            rgba=list(PALM_SKIN),
            density=geom.mass_density,
            contype=0,
            conaffinity=0,
        )
        contact_geoms.append("web")

    def add_joint(body: mujoco.MjsBody, name: str, axis: Sequence[float], rng: tuple[float, float]) -> None:
        body.add_joint(
            name=name,
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=list(axis),
            range=list(rng),
            armature=joint_armature,
            damping=joint_damping,
        )
        joints.append(name)

    for f in geom.fingers:
        frame = finger_frame(f)
        if f.kind == "finger":
            bone_names = ["metacarpal", "proximal", "middle", "distal"]
            joint_spec: list[list[tuple[str, tuple[float, float, float], tuple[float, float]]]] = [
                [("palm_flex", (0, 1, 0), PALM_BONE_RANGES["palm_flex"]),
                 ("palm_abd", (0, 0, 1), PALM_BONE_RANGES["palm_abd"])],
                [("mcp_flex", (0, 1, 0), FINGER_RANGES["mcp_flex"]),
                 ("mcp_abd", (0, 0, 1), FINGER_RANGES["mcp_abd"])],
                [("pip", (0, 1, 0), FINGER_RANGES["pip"])],
                [("dip", (0, 1, 0), FINGER_RANGES["dip"])],
            ]
        elif f.kind == "thumb":
            bone_names = ["metacarpal", "proximal", "distal"]
            joint_spec = [
                [("cmc_flex", (0, 1, 0), THUMB_RANGES["cmc_flex"]),
                 ("cmc_abd", (0, 0, 1), THUMB_RANGES["cmc_abd"]),
                 ("cmc_roll", (1, 0, 0), THUMB_RANGES["cmc_roll"])],
                [("mcp_flex", (0, 1, 0), THUMB_RANGES["mcp_flex"]),
                 ("mcp_abd", (0, 0, 1), THUMB_RANGES["mcp_abd"])],
                [("ip", (0, 1, 0), THUMB_RANGES["ip"])],
            ]
        elif f.kind == "claw":
            bone_names = ["proximal", "middle", "distal"]
            joint_spec = [
                [("mcp_flex", (0, 1, 0), FINGER_RANGES["mcp_flex"]),
                 ("mcp_abd", (0, 0, 1), FINGER_RANGES["mcp_abd"])],
                [("pip", (0, 1, 0), FINGER_RANGES["pip"])],
                [("dip", (0, 1, 0), FINGER_RANGES["dip"])],
            ]
        else:
            raise unknown("finger kind", f.kind, ("finger", "thumb", "claw"))
        parent = palm
        pos = list(f.base)
        quat = _mat2quat(frame)
        for i, (bone, jspec) in enumerate(zip(bone_names, joint_spec)):
            body = parent.add_body(name=f"{f.name}_{bone}", pos=pos, quat=quat)
            for jname, axis, rng in jspec:
                add_joint(body, f"{f.name}_{jname}", axis, rng)
            gname = f"{f.name}_{bone}_capsule"
            _capsule(body, gname, f.bones[i], f.radii[i], SKIN if bone != "metacarpal" else PALM_SKIN, geom.mass_density)
            if bone != "metacarpal":
                contact_geoms.append(gname)
            parent, pos, quat = body, [f.bones[i], 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]
        # Fingertip site at the centre of the distal capsule's end cap; a slightly larger
        # touch volume around the distal pad for the touch sensor.
        tip = f"{f.name}_tip"
        parent.add_site(name=tip, pos=[f.bones[-1], 0, 0], size=[0.002, 0, 0], rgba=[1, 0, 0, 1])
        parent.add_site(
            name=f"{f.name}_pad",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[0.0, 0, 0, f.bones[-1], 0, 0],
            size=[f.radii[-1] * 1.35, 0, 0],
            rgba=[0, 0, 0, 0],
        )
        tip_sites.append(tip)
    return {"joints": joints, "contact_geoms": contact_geoms, "tip_sites": tip_sites}
