"""Grasp configurations of the chopsticks for a primitive object (paper §6.1, SPEC §6).

Object frame: origin at the object's CoM, z up, the object resting on the table in its canonical
pose (sphere; capsule lying along x; box with its height along z). Sizes are full lengths in m
as in ``scene.config.OBJECT_SIZE_RANGES``: sphere (r), capsule (r, cylinder length), box
(w, l, h); ``ObjectShape`` pads them to 3.

A grasp configuration is the lower stick's orientation o (Euler Z-Y-X, (yaw, pitch, roll) rad)
in the object frame. The grasp assumption fixes the rest: the line through both tips passes
through the CoM, with the tips' midpoint on it (all three primitives are centrally symmetric,
so the two contacts are ±s·d from the CoM, d the tip-line direction), and φ opens the tips to
the object's extent along d.

``grasp_cost`` (lower is better) follows the grasp quality of Zhao et al. 2013 — contacts whose
surface normals are aligned with the tip line (antipodal, sticks squeeze along the normals) and
the tip-line centre at the CoM (exact here by construction) — plus the terms that make a
kinematically sensible chopsticks grasp on a table: tips below the rear (sticks come from
above), both tips above the table, a small grasp width, and a preference for the nominal
orientation (so that symmetric objects have one optimum). ``pso`` is a particle swarm in JAX
(vmapped over objects); ``EulerGrid`` is the N_c = 2000-bin discretization.
"""
from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.errors import ConfigError
from mjx_chop.rotations import euler_zyx_to_mat, mat_to_quat
from mjx_chop.scene.chopsticks import ChopsticksKinematics
from mjx_chop.rotations import quat_angle
from mjx_chop.scene.config import OBJECT_SIZE_RANGES, OBJECT_TYPES, ObjectSpec

KINDS = OBJECT_TYPES  # index = ObjectShape.kind


class ObjectShape(NamedTuple):
    """A primitive object: ``kind`` () int32 index into KINDS, ``sizes`` (3,) m (padded with 0)."""

    kind: jax.Array
    sizes: jax.Array


def make_shape(kind: str, sizes: tuple[float, ...]) -> ObjectShape:
    """Validated shape from a type name and its sizes (m); out-of-table sizes are refused."""
    ObjectSpec(type=kind, sizes=tuple(float(s) for s in sizes)).validate()
    padded = np.zeros(3, np.float32)
    padded[: len(sizes)] = sizes
    return ObjectShape(jnp.asarray(KINDS.index(kind), jnp.int32), jnp.asarray(padded))


def sample_shapes(key: jax.Array, n: int) -> ObjectShape:
    """n objects: type uniform over KINDS, each size uniform in its paper range. Batched (n,)."""
    k_kind, k_size = jax.random.split(key)
    kind = jax.random.randint(k_kind, (n,), 0, len(KINDS))
    u = jax.random.uniform(k_size, (n, 3))
    lo = np.zeros((len(KINDS), 3), np.float32)
    hi = np.zeros((len(KINDS), 3), np.float32)
    for i, name in enumerate(KINDS):
        for j, (a, b) in enumerate(OBJECT_SIZE_RANGES[name]):
            lo[i, j], hi[i, j] = a, b
    sizes = jnp.asarray(lo)[kind] + u * (jnp.asarray(hi) - jnp.asarray(lo))[kind]
    return ObjectShape(kind.astype(jnp.int32), sizes)


def shape_features(shape: ObjectShape) -> jax.Array:
    """Network input t_obj (..., 6): one-hot type (3) and sizes / 2 cm (3)."""
    return jnp.concatenate([jax.nn.one_hot(shape.kind, len(KINDS)), shape.sizes / 0.02], axis=-1)


def rest_height(shape: ObjectShape) -> jax.Array:
    """Height (m) of the CoM above the table when the object rests in its canonical pose."""
    return jnp.where(shape.kind == 2, 0.5 * shape.sizes[..., 2], shape.sizes[..., 0])


def surface_along(shape: ObjectShape, d: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Where the ray from the CoM along unit d (3,) leaves the object: distance s (m) and the
    outward unit normal (3,) there. Single object (vmap for batches)."""
    kind, sizes = shape.kind, shape.sizes
    # sphere
    s_sph, n_sph = sizes[0], d
    # capsule: radius r around the segment ±a·x
    r, a = sizes[0], 0.5 * sizes[1]
    dx = jnp.abs(d[0])
    side = 1.0 - dx ** 2
    s_side = r / jnp.sqrt(jnp.maximum(side, 1e-12))
    on_side = s_side * dx <= a
    s_cap = a * dx + jnp.sqrt(jnp.maximum(a ** 2 * dx ** 2 - a ** 2 + r ** 2, 0.0))
    s_cap_ = jnp.where(on_side, s_side, s_cap)
    axis_pt = jnp.where(on_side, jnp.clip(s_side * d[0], -a, a), a * jnp.sign(d[0]))
    n_cap = s_cap_ * d - jnp.array([1.0, 0.0, 0.0]) * axis_pt
    n_cap = n_cap / jnp.maximum(jnp.linalg.norm(n_cap), 1e-12)
    # box with half extents h
    h = 0.5 * sizes
    ratios = h / jnp.maximum(jnp.abs(d), 1e-12)
    face = jnp.argmin(ratios)
    s_box = ratios[face]
    n_box = jax.nn.one_hot(face, 3) * jnp.sign(d[face])
    s = jnp.select([kind == 0, kind == 1], [s_sph, s_cap_], s_box)
    n = jnp.select([kind == 0, kind == 1], [n_sph, n_cap], n_box)
    return s, n


@dataclasses.dataclass(frozen=True)
class GraspGeometry:
    """Static chopsticks geometry for grasping (host side, numpy constants).

    ``tip_dir``: unit direction lower tip → upper tip in the lower stick's frame; ``tip_mid``:
    the tips' midpoint in the lower stick's frame at the reference opening; ``gap0`` and
    ``gap_per_rad``: tip-centre separation (m) at φ = 0 and its growth per rad of φ (linear fit);
    ``stick_radius`` m; ``nominal_euler``: the preferred orientation (object frame).
    """

    tip_dir: np.ndarray
    tip_mid: np.ndarray
    gap0: float
    gap_per_rad: float
    stick_radius: float
    nominal_euler: np.ndarray
    kinematics: ChopsticksKinematics

    @classmethod
    def from_kinematics(cls, kin: ChopsticksKinematics, stick_radius: float,
                        nominal_pitch: float = 0.7) -> "GraspGeometry":
        ident, zero = jnp.array([1.0, 0.0, 0.0, 0.0]), jnp.zeros(3)
        phis = np.linspace(0.0, 0.3, 7)
        tips = np.stack([np.asarray(kin.tips(zero, ident, jnp.asarray(p))) for p in phis])
        gaps = np.linalg.norm(tips[:, 0] - tips[:, 1], axis=-1)
        slope, intercept = np.polyfit(phis, gaps, 1)
        ref = tips[3]
        tip_dir = (ref[0] - ref[1]) / np.linalg.norm(ref[0] - ref[1])
        # Nominal: sticks pointing forward (+x) and down by nominal_pitch, rolled so the tip line is
        # horizontal (roll found on a grid; two solutions, the one with the upper tip to the left).
        rolls = np.linspace(-np.pi, np.pi, 3601)
        eul = np.stack([np.zeros_like(rolls), np.full_like(rolls, nominal_pitch), rolls], -1)
        d = np.asarray(euler_zyx_to_mat(jnp.asarray(eul)) @ jnp.asarray(tip_dir, jnp.float32))
        score = np.abs(d[:, 2]) - 1e-3 * (d[:, 1] > 0)
        best = rolls[np.argmin(score + 10.0 * (d[:, 1] <= 0))]
        nominal = np.array([0.0, nominal_pitch, best])
        return cls(tip_dir.astype(np.float32), (0.5 * (ref[0] + ref[1])).astype(np.float32), float(intercept),
                   float(slope), float(stick_radius), nominal.astype(np.float32), kin)

    def opening(self, width: jax.Array) -> jax.Array:
        """φ (rad) whose tip-centre gap holds an object of ``width`` m (surfaces just touching)."""
        return (width + 2.0 * self.stick_radius - self.gap0) / self.gap_per_rad


@dataclasses.dataclass(frozen=True)
class GraspWeights:
    """Weights of ``grasp_cost`` (dimensionless; widths in units of 2 cm)."""

    antipodal: float = 1.0
    width: float = 0.5
    approach: float = 5.0  # penalty when the stick axis points less than ``min_descent`` downwards
    min_descent: float = 0.35  # sin of the least downward tilt of the sticks
    table: float = 2000.0  # per m of a tip closer to the table top than its radius + table_margin
    table_margin: float = 0.003  # m of air kept under the tips (bin snapping and the path barrier eat into it)
    nominal: float = 0.05  # per π rad from the nominal orientation (breaks ties between equal grasps)


def grasp_cost(euler: jax.Array, shape: ObjectShape, geom: GraspGeometry,
               weights: GraspWeights = GraspWeights()) -> jax.Array:
    """Cost () of the lower-stick orientation ``euler`` (3,) for one object (lower is better)."""
    rot = euler_zyx_to_mat(euler)
    d = rot @ jnp.asarray(geom.tip_dir)
    s, n = surface_along(shape, d)
    antipodal = 2.0 * (1.0 - jnp.abs(jnp.dot(n, d)))
    width = 2.0 * s / 0.02
    axis_z = rot[2, 0]
    approach = jax.nn.relu(axis_z + weights.min_descent)
    lowest_tip = -(s + geom.stick_radius) * jnp.abs(d[2])
    below = jax.nn.relu(geom.stick_radius + weights.table_margin - (rest_height(shape) + lowest_tip))
    nominal = quat_angle(mat_to_quat(rot), mat_to_quat(euler_zyx_to_mat(jnp.asarray(geom.nominal_euler)))) / jnp.pi
    return (weights.antipodal * antipodal + weights.width * width + weights.approach * approach
            + weights.table * below + weights.nominal * nominal)


# ---------------------------------------------------------------- Euler bins
@dataclasses.dataclass(frozen=True)
class EulerGrid:
    """Uniform grid of (yaw, pitch, roll) bins: yaw, roll periodic (shifted by half a bin so that 0
    is a bin centre, not an edge), pitch ∈ [−π/2, π/2].
    Bin index = (i_yaw · n_pitch + i_pitch) · n_roll + i_roll. Default 20 × 10 × 10 = 2000 (N_c)."""

    n_yaw: int = 20
    n_pitch: int = 10
    n_roll: int = 10

    @property
    def size(self) -> int:
        return self.n_yaw * self.n_pitch * self.n_roll

    @property
    def _lo(self) -> np.ndarray:
        return np.array([-np.pi - np.pi / self.n_yaw, -0.5 * np.pi, -np.pi - np.pi / self.n_roll])

    @property
    def _width(self) -> np.ndarray:
        return np.array([2 * np.pi / self.n_yaw, np.pi / self.n_pitch, 2 * np.pi / self.n_roll])

    def cells(self, euler: jax.Array) -> jax.Array:
        """(..., 3) int32 cell indices of Euler angles (periodic axes wrapped)."""
        counts = jnp.array([self.n_yaw, self.n_pitch, self.n_roll])
        raw = jnp.floor((euler - jnp.asarray(self._lo, euler.dtype)) / jnp.asarray(self._width, euler.dtype))
        raw = raw.astype(jnp.int32)
        wrapped = jnp.mod(raw, counts)
        return jnp.where(jnp.array([True, False, True]), wrapped, jnp.clip(raw, 0, counts - 1))

    def index(self, euler: jax.Array) -> jax.Array:
        """(...) bin index of Euler angles (..., 3)."""
        c = self.cells(euler)
        return (c[..., 0] * self.n_pitch + c[..., 1]) * self.n_roll + c[..., 2]

    def cells_of(self, index: jax.Array) -> jax.Array:
        index = jnp.asarray(index)
        return jnp.stack([index // (self.n_pitch * self.n_roll), (index // self.n_roll) % self.n_pitch,
                          index % self.n_roll], axis=-1)

    def centre(self, index: jax.Array) -> jax.Array:
        """(..., 3) Euler angles of bin centres."""
        c = self.cells_of(index).astype(jnp.float32)
        return jnp.asarray(self._lo, jnp.float32) + (c + 0.5) * jnp.asarray(self._width, jnp.float32)

    def neighbours(self, a: jax.Array, b: jax.Array) -> jax.Array:
        """Whether bins a and b are within one bin of each other on every axis (periodic yaw/roll)."""
        ca, cb = self.cells_of(a), self.cells_of(b)
        diff = jnp.abs(ca - cb)
        counts = jnp.array([self.n_yaw, self.n_pitch, self.n_roll])
        diff = jnp.where(jnp.array([True, False, True]), jnp.minimum(diff, counts - diff), diff)
        return jnp.all(diff <= 1, axis=-1)


# ---------------------------------------------------------------- particle swarm
@dataclasses.dataclass(frozen=True)
class PSOConfig:
    """Global-best particle swarm (Kennedy & Eberhart), constants of Clerc's constriction."""

    particles: int = 24
    iterations: int = 100
    restarts: int = 10  # independent swarms per object, the best kept (the paper's n_c random starts)
    inertia: float = 0.72
    cognitive: float = 1.49
    social: float = 1.49


EULER_LOWER = np.array([-np.pi, -0.5 * np.pi, -np.pi], np.float32)
EULER_UPPER = np.array([np.pi, 0.5 * np.pi, np.pi], np.float32)


def pso(key: jax.Array, cost, lower: np.ndarray, upper: np.ndarray,
        config: PSOConfig = PSOConfig()) -> tuple[jax.Array, jax.Array]:
    """Minimize ``cost(x (D,)) → ()`` over the box [lower, upper]; returns (best x, best cost).
    Positions are clipped to the box. Pure; vmap over keys/objects."""
    lower, upper = jnp.asarray(lower), jnp.asarray(upper)
    span = upper - lower
    k_x, k_v, k_run = jax.random.split(key, 3)
    dim = lower.shape[0]
    x = lower + jax.random.uniform(k_x, (config.particles, dim)) * span
    v = (jax.random.uniform(k_v, (config.particles, dim)) - 0.5) * 0.2 * span
    f = jax.vmap(cost)(x)
    g = jnp.argmin(f)

    def step(carry, k):
        x, v, best_x, best_f, g_x, g_f = carry
        r1, r2 = jax.random.uniform(k, (2, config.particles, dim))
        v = config.inertia * v + config.cognitive * r1 * (best_x - x) + config.social * r2 * (g_x - x)
        v = jnp.clip(v, -0.5 * span, 0.5 * span)
        x = jnp.clip(x + v, lower, upper)
        f = jax.vmap(cost)(x)
        better = f < best_f
        best_x = jnp.where(better[:, None], x, best_x)
        best_f = jnp.where(better, f, best_f)
        i = jnp.argmin(best_f)
        return (x, v, best_x, best_f, best_x[i], best_f[i]), None

    carry = (x, v, x, f, x[g], f[g])
    carry, _ = jax.lax.scan(step, carry, jax.random.split(k_run, config.iterations))
    return carry[4], carry[5]


def optimize_grasps(key: jax.Array, shapes: ObjectShape, geom: GraspGeometry, config: PSOConfig = PSOConfig(),
                    weights: GraspWeights = GraspWeights()) -> tuple[jax.Array, jax.Array]:
    """Best Euler angles (n, 3) and costs (n,) for a batch of objects (one swarm each)."""
    n = shapes.kind.shape[0]

    def one(k, shape):
        def swarm(k_swarm):
            return pso(k_swarm, lambda e: grasp_cost(e, shape, geom, weights), EULER_LOWER, EULER_UPPER, config)

        xs, fs = jax.vmap(swarm)(jax.random.split(k, config.restarts))
        best = jnp.argmin(fs)
        return xs[best], fs[best]

    return jax.vmap(one)(jax.random.split(key, n), shapes)


def check_shape(shape: ObjectShape) -> None:
    """Refuse a shape outside the paper's size table (host side; for user input)."""
    kind = int(shape.kind)
    if not 0 <= kind < len(KINDS):
        raise ConfigError(f"object kind {kind} unknown; allowed: {dict(enumerate(KINDS))}")
    n = len(OBJECT_SIZE_RANGES[KINDS[kind]])
    make_shape(KINDS[kind], tuple(float(s) for s in np.asarray(shape.sizes)[:n]))
