"""Scene configuration: every value that changes the physics, with its default and unit.

The defaults are the measured choices of issue 2 (see README "Simulation settings"); each
field's comment says why. ``SceneConfig`` is a frozen dataclass so that it can key caches and be
saved with a run (``to_dict`` / ``from_dict``).
"""
from __future__ import annotations

import dataclasses
from typing import Any

from mjx_chop.errors import ConfigError, out_of_range, unknown

OBJECT_TYPES = ("sphere", "capsule", "box")
# Paper Table geom_range, m: sphere radius; capsule radius and length; box width/length/height.
OBJECT_SIZE_RANGES: dict[str, tuple[tuple[float, float], ...]] = {
    "sphere": ((0.005, 0.01),),
    "capsule": ((0.005, 0.01), (0.02, 0.04)),
    "box": ((0.01, 0.02), (0.01, 0.02), (0.01, 0.02)),
}
SOLVERS = ("newton", "cg")
CONES = ("elliptic", "pyramidal")
CONTACT_SETS = ("all", "tips")
INTEGRATORS = ("implicitfast", "discrete", "euler")


@dataclasses.dataclass(frozen=True)
class ObjectSpec:
    """One free object on the table. ``sizes`` in m as in OBJECT_SIZE_RANGES (full lengths)."""

    type: str = "box"
    sizes: tuple[float, ...] = (0.015, 0.015, 0.015)
    position: tuple[float, float] = (0.12, 0.02)  # x, y on the table top (m)

    def validate(self) -> None:
        if self.type not in OBJECT_TYPES:
            raise unknown("object type", self.type, OBJECT_TYPES)
        ranges = OBJECT_SIZE_RANGES[self.type]
        if len(self.sizes) != len(ranges):
            raise ConfigError(
                f"object {self.type!r} takes {len(ranges)} size(s) "
                f"({', '.join(f'[{lo}, {hi}] m' for lo, hi in ranges)}), got {self.sizes!r}"
            )
        for i, (s, (lo, hi)) in enumerate(zip(self.sizes, ranges)):
            if not lo <= s <= hi:
                raise out_of_range(f"{self.type} size[{i}]", s, lo, hi, "m")


@dataclasses.dataclass(frozen=True)
class SceneConfig:
    """What to build and how to simulate it.

    Physics defaults were chosen by measurement on the standard scene (README, issue 2 note).
    """

    morphology: str = "standard"
    arm: bool = True  # False: the palm is welded to the world (reduced scene for tests)
    table: bool = True
    objects: tuple[ObjectSpec, ...] = (ObjectSpec(),)
    contact_set: str = "all"  # "all": every phalanx + web vs sticks; "tips": distal + web only
    # --- timing: control at 100 Hz, physics sub-steps of sim_dt
    ctrl_dt: float = 0.01  # s
    sim_dt: float = 0.0025  # s; 4 sub-steps per control step
    # "implicitfast" integrates the servos' damping kv implicitly but solves the contacts in the
    # plain mass matrix, so a damped arm moving with a held grip pushes the sticks through the
    # fingers (6 mm in 1 s at 0.1 m/s with the arm's kv 200). "discrete" (MuJoCo ≥ 4.0, native
    # only) solves the contacts in the same damped metric (1.3 mm; notes of issue 12).
    integrator: str = "implicitfast"
    # --- solver
    solver: str = "newton"
    iterations: int = 4
    ls_iterations: int = 6
    cone: str = "elliptic"  # elliptic cones slip less than pyramidal ones (no noslip in MJX)
    impratio: float = 2.0  # >1 makes friction stiffer than normal force: less creep
    noslip_iterations: int = 0  # native MuJoCo only (the original code used 100); impl 'jax' refuses > 0
    # --- contact parameters of the explicit pairs
    friction: tuple[float, float, float] = (1.0, 0.005, 0.0001)  # sliding, torsional, rolling (original)
    condim: int = 4  # sliding + torsional friction, as the original code
    # Hand ↔ stick pairs: a capsule–capsule contact is one point, while a finger pad touches the
    # stick over a patch that resists twisting and rolling. Torsional 0.1 m and rolling 0.01 m
    # friction stand in for the patch (and for the noslip solver MJX lacks): with the original
    # (0.005, 1e-4) every IK grip dropped a stick within 2 s; with these the standard grip holds.
    pad_friction: tuple[float, float, float] = (1.0, 0.1, 0.01)
    pad_condim: int = 6
    solref: tuple[float, float] = (0.02, 1.0)
    # Stiffer than the paper's best (0.9, 0.95, 0.001): without noslip, soft contacts let the
    # sticks creep out of a still hand; (0.95, 0.99) halves the creep in the hold test.
    solimp: tuple[float, float, float] = (0.95, 0.99, 0.001)
    # --- chopsticks
    stick_half_length: float = 0.13  # m (26 cm stick)
    stick_radius: float = 0.004  # m
    stick_density: float = 1000.0  # kg/m^3
    stick_armature: float = 1e-4  # on the free joints, as the original: conditions the mass matrix
    # kg·m² (and kg) on the objects' free joints. A 1.5 cm box of 1.7 g has 6e-8 kg·m² of inertia:
    # squeezed between the sticks it spun past 200 rad/s (the divergence guard) in 11 of 47
    # open-loop relocations (notes of issue 12).
    object_armature: float = 0.0
    # --- PD servos (position actuators, damping kv integrated implicitly)
    arm_kp: float = 2000.0  # N·m/rad, shoulder + elbow
    arm_kv: float = 200.0  # N·m·s/rad
    arm_force: float = 300.0  # N·m
    wrist_kp: float = 500.0
    wrist_kv: float = 30.0
    wrist_force: float = 100.0
    hand_kp: float = 6.0  # N·m/rad per finger joint: 3 mm of press gives ~1 N of grip
    hand_kv: float = 0.1
    hand_force: float = 6.0  # N·m
    # rad the finger servos' targets may pass their joint's range (0: the range itself). A
    # target at the range's edge stops pressing once the finger reaches it; past the edge the
    # servo keeps pushing a finger that a stick holds short of it (the joint limit still holds
    # the joint itself).
    hand_ctrl_margin: float = 0.0
    hand_armature: float = 2e-4  # kg·m², keeps explicit kp stable at sim_dt
    arm_armature: float = 0.02

    def validate(self) -> None:
        from mjx_chop.scene.hand import MORPHOLOGIES

        if self.morphology not in MORPHOLOGIES:
            raise unknown("morphology", self.morphology, MORPHOLOGIES)
        if self.solver not in SOLVERS:
            raise unknown("solver", self.solver, SOLVERS)
        if self.cone not in CONES:
            raise unknown("cone", self.cone, CONES)
        if self.integrator not in INTEGRATORS:
            raise unknown("integrator", self.integrator, INTEGRATORS)
        if self.contact_set not in CONTACT_SETS:
            raise unknown("contact set", self.contact_set, CONTACT_SETS)
        if not 0 < self.sim_dt <= self.ctrl_dt:
            raise ConfigError(f"sim_dt={self.sim_dt} s must be in (0, ctrl_dt={self.ctrl_dt}] s")
        n = self.ctrl_dt / self.sim_dt
        if abs(n - round(n)) > 1e-6:
            raise ConfigError(f"ctrl_dt={self.ctrl_dt} s is not a whole multiple of sim_dt={self.sim_dt} s")
        for name in ("iterations", "ls_iterations"):
            if getattr(self, name) < 1:
                raise out_of_range(name, getattr(self, name), 1, 1000)
        if not self.object_armature >= 0:
            raise ConfigError(f"object_armature={self.object_armature!r} must be ≥ 0 (kg·m²)")
        if not self.hand_ctrl_margin >= 0:
            raise ConfigError(f"hand_ctrl_margin={self.hand_ctrl_margin!r} must be ≥ 0 (rad past the joint ranges)")
        for name in ("stick_half_length", "stick_radius", "stick_density", "impratio"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"{name}={getattr(self, name)!r} must be > 0")
        if self.noslip_iterations < 0 or int(self.noslip_iterations) != self.noslip_iterations:
            raise ConfigError(f"noslip_iterations={self.noslip_iterations!r} must be an integer ≥ 0")
        for name in ("condim", "pad_condim"):
            if getattr(self, name) not in (1, 3, 4, 6):
                raise unknown(name, getattr(self, name), (1, 3, 4, 6))
        for obj in self.objects:
            obj.validate()

    @property
    def n_substeps(self) -> int:
        return int(round(self.ctrl_dt / self.sim_dt))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "SceneConfig":
        d = dict(d)
        known = {f.name for f in dataclasses.fields(cls)}
        extra = set(d) - known
        if extra:
            raise ConfigError(f"unknown scene config keys {sorted(extra)}; allowed: {sorted(known)}")
        if "objects" in d:
            d["objects"] = tuple(
                ObjectSpec(type=o["type"], sizes=tuple(o["sizes"]), position=tuple(o["position"]))
                for o in d["objects"]
            )
        for k, v in d.items():
            if isinstance(v, list):
                d[k] = tuple(v)
        return cls(**d)

    def replace(self, **changes: Any) -> "SceneConfig":
        return dataclasses.replace(self, **changes)


def reduced_config(**changes: Any) -> SceneConfig:
    """The reduced test scene: hand welded to the world, two sticks, fingertip + web pairs only."""
    base = SceneConfig(arm=False, table=False, objects=(), contact_set="tips")
    return dataclasses.replace(base, **changes)
