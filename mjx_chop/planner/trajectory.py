"""Collision-avoiding chopstick paths: cubic Bézier positions, slerp orientations (paper §6.2).

A path from p0 to p3 is the cubic Bézier with two free inner control points p1, p2. Its cost is
the path length plus the clamped log barrier clog(δ, ``margin``) (SPEC §4) on the clearance δ of
sample points carried by the sticks (their tips) against the table plane and spherical
obstacles, integrated over ``n_samples`` points. The inner points are found by optax L-BFGS from
several starts at once (vmapped); the best is kept. Everything is pure and jittable.

Positions are (3,) m in the world; ``duration_s`` follows from the length at ``speed`` m/s.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from mjx_chop.barrier import clog as barrier_clog
from mjx_chop.rotations import quat_rotate, quat_slerp


def clog(z: jax.Array, z0: float) -> jax.Array:
    """The clamped log barrier on a clearance z (m), continued by a steep quadratic below
    1e-4·z0 (scaled by 1/z0² so it matches the barrier's size whatever the margin)."""
    return barrier_clog(z, z0, floor=1e-4 * z0, below_start=1e-4 * z0, below_weight=1e3 / z0 ** 2)


def bezier(control: jax.Array, t: jax.Array) -> jax.Array:
    """Points (..., 3) of the cubic Bézier with control points (4, 3) at t (...) ∈ [0, 1]."""
    t = jnp.asarray(t)[..., None]
    u = 1.0 - t
    p0, p1, p2, p3 = control
    return u ** 3 * p0 + 3 * u ** 2 * t * p1 + 3 * u * t ** 2 * p2 + t ** 3 * p3


class Obstacles(NamedTuple):
    """Table plane z = ``table_z`` (m) and spheres (centres (K, 3) m, radii (K,) m)."""

    table_z: jax.Array
    centres: jax.Array
    radii: jax.Array


class PathResult(NamedTuple):
    control: jax.Array  # (4, 3) m
    length: jax.Array  # () m
    cost: jax.Array
    min_clearance: jax.Array  # () m, of the carried points over the samples


def clearance(points: jax.Array, obstacles: Obstacles, radius: jax.Array | float) -> jax.Array:
    """(...,) smallest distance of spheres of ``radius`` (scalar, or one per point, broadcast
    against points[..., 0]) at points (..., 3) to any obstacle."""
    radius = jnp.asarray(radius)
    table = points[..., 2] - obstacles.table_z - radius
    d = jnp.linalg.norm(points[..., None, :] - obstacles.centres, axis=-1) - obstacles.radii - radius[..., None]
    return jnp.minimum(table, jnp.min(d, axis=-1, initial=jnp.inf))


def carried_offsets(q0: jax.Array, q3: jax.Array, offsets: jax.Array, n_samples: int) -> jax.Array:
    """(n_samples, P, 3) offsets (P, 3) of the carried points rotated by the slerp q0 → q3 at the
    path's samples; fixed during the optimization (the orientation path does not depend on it)."""
    t = jnp.linspace(0.0, 1.0, n_samples)
    quat = quat_slerp(jnp.broadcast_to(q0, (n_samples, 4)), jnp.broadcast_to(q3, (n_samples, 4)), t)
    return quat_rotate(quat[:, None, :], offsets[None, :, :])


SOFT_TABLE_TOLERANCE = 0.001  # m a carried object may sink below its resting height and still count as clear


def path_cost(inner: jax.Array, p0: jax.Array, p3: jax.Array, rotated: jax.Array, obstacles: Obstacles,
              radius: jax.Array | float, margin: float, barrier_weight: float,
              soft_table: jax.Array | None = None,
              table_radius: jax.Array | None = None, carry_height: jax.Array | float = 0.0,
              ) -> tuple[jax.Array, tuple[jax.Array, jax.Array]]:
    """Length + barrier_weight · mean clog of the carried points' clearance, for inner control
    points (6,); ``rotated`` from ``carried_offsets``. Points flagged in ``soft_table`` (P,) — a
    carried object that starts and ends resting on the table, where a barrier is ill-posed —
    get a steep quadratic penalty below the table instead, and count as clear down to
    ``SOFT_TABLE_TOLERANCE``. ``table_radius`` (P,) replaces ``radius`` against the table (e.g. a
    box's half height there, its bounding radius against the spheres).
    Returns (cost, (length m, min clearance m))."""
    control = jnp.concatenate([p0[None], inner.reshape(2, 3), p3[None]])
    pos = bezier(control, jnp.linspace(0.0, 1.0, rotated.shape[0]))
    length = jnp.sum(jnp.linalg.norm(jnp.diff(pos, axis=0), axis=-1))
    points = pos[:, None, :] + rotated
    radius = jnp.broadcast_to(jnp.asarray(radius), points.shape[:-1])
    soft = jnp.zeros(points.shape[-2], bool) if soft_table is None else soft_table
    t_radius = radius if table_radius is None else jnp.broadcast_to(table_radius, radius.shape)
    table = points[..., 2] - obstacles.table_z - t_radius
    spheres = clearance(points, Obstacles(jnp.asarray(-jnp.inf), obstacles.centres, obstacles.radii), radius)
    s = jnp.linspace(0.0, 1.0, rotated.shape[0])[:, None]
    floor = carry_height * 4.0 * s * (1.0 - s)  # (S, 1) m the soft points keep above the table
    table_cost = jnp.where(soft, 1e4 * jax.nn.relu(floor - table) ** 2 / margin ** 2, clog(table, margin))
    barrier = jnp.mean(clog(spheres, margin) + table_cost)
    table_clear = jnp.where(soft, table + SOFT_TABLE_TOLERANCE, table)
    return length + barrier_weight * barrier, (length, jnp.min(jnp.minimum(spheres, table_clear)))


def plan_path(key: jax.Array, p0: jax.Array, p3: jax.Array, q0: jax.Array, q3: jax.Array, offsets: jax.Array,
              obstacles: Obstacles, radius: jax.Array | float = 0.004, margin: float = 0.01, n_samples: int = 64,
              n_starts: int = 8, iterations: int = 100, barrier_weight: float = 1.0,
              lift: float = 0.1, linesearch: str = "grid", base_lift: jax.Array | float = 0.0,
              soft_table: jax.Array | None = None, table_radius: jax.Array | None = None,
              carry_height: jax.Array | float = 0.0) -> PathResult:
    """Optimize the two inner control points from ``n_starts`` starts (straight line + random
    lifts up to ``lift`` m; every start raised by ``base_lift`` m, e.g. to lift a carried object off
    the table first), keep the cheapest. ``linesearch``: "grid" (``GRID_STEPS`` tried at once per
    iteration: the same work for every path, so a vmapped batch of paths costs what its paths
    cost), "zoom" (strong Wolfe, optax's default for L-BFGS; a while loop per iteration) or
    "backtracking" (Armijo; cheaper per trial, but it fails every trial once the float32 cost
    stalls near the optimum, so it is slower overall in practice)."""
    straight = jnp.stack([p0 + (p3 - p0) / 3.0, p0 + 2.0 * (p3 - p0) / 3.0]) + jnp.array([0.0, 0.0, 1.0]) * base_lift
    noise = jax.random.uniform(key, (n_starts, 2, 3), minval=-0.5, maxval=1.0) * lift
    noise = noise.at[0].set(0.0)
    noise = noise * jnp.array([0.3, 0.3, 1.0])  # mostly upwards
    starts = (straight[None] + noise).reshape(n_starts, 6)

    rotated = carried_offsets(q0, q3, offsets, n_samples)

    def objective(v):
        return path_cost(v, p0, p3, rotated, obstacles, radius, margin, barrier_weight, soft_table,
                         table_radius, carry_height)[0]

    if linesearch == "grid":
        return _best_path(p0, p3, jax.vmap(lambda v0: _lbfgs_grid(objective, v0, iterations))(starts), rotated,
                          obstacles, radius, margin, barrier_weight, soft_table, table_radius, carry_height)
    if linesearch == "zoom":
        search = optax.scale_by_zoom_linesearch(max_linesearch_steps=8)
    elif linesearch == "backtracking":
        search = optax.scale_by_backtracking_linesearch(max_backtracking_steps=8, store_grad=True)
    else:
        raise ValueError(f"linesearch {linesearch!r}; allowed: zoom, backtracking, grid")
    opt = optax.lbfgs(linesearch=search)
    value_and_grad = optax.value_and_grad_from_state(objective)

    def run(v0):
        def step(carry, _):
            v, state = carry
            value, grad = value_and_grad(v, state=state)
            updates, state = opt.update(grad, state, v, value=value, grad=grad, value_fn=objective)
            return (optax.apply_updates(v, updates), state), None
        (v, _), _ = jax.lax.scan(step, (v0, opt.init(v0)), None, length=iterations)
        return v

    return _best_path(p0, p3, jax.vmap(run)(starts), rotated, obstacles, radius, margin, barrier_weight, soft_table,
                      table_radius, carry_height)


TIE_TOLERANCE = 1e-5  # relative: path costs this close count as equal (the lower start index wins)

# Step sizes the grid line search tries at once along each L-BFGS direction: 2, 1, ½, …, 2⁻⁸.
GRID_STEPS = 2.0 ** -jnp.arange(-1, 9, dtype=jnp.float32)


def _lbfgs_grid(objective, v0: jax.Array, iterations: int) -> jax.Array:
    """``iterations`` L-BFGS steps from v0, each along the direction with the step of
    ``GRID_STEPS`` of least cost (all evaluated together; no step where none decreases the cost).
    No loop depends on the data, so vmapped over many paths every path does the same work, where a
    zoom line search's while loop runs until the slowest path of the batch is done."""
    lbfgs = optax.scale_by_lbfgs()

    def step(carry, _):
        v, state = carry
        value, grad = jax.value_and_grad(objective)(v)
        direction, state = lbfgs.update(grad, state, v)
        trial = jax.vmap(lambda a: objective(v - a * direction))(GRID_STEPS)
        best = jnp.argmin(jnp.where(jnp.isfinite(trial), trial, jnp.inf))
        alpha = jnp.where(trial[best] < value, GRID_STEPS[best], 0.0)
        return (v - alpha * direction, state), None

    (v, _), _ = jax.lax.scan(step, (v0, lbfgs.init(v0)), None, length=iterations)
    return v


def _best_path(p0, p3, vs, rotated, obstacles, radius, margin, barrier_weight, soft_table, table_radius,
               carry_height) -> PathResult:
    """The cheapest of the optimized inner points ``vs`` (starts, 6): the first start whose cost is
    within ``TIE_TOLERANCE`` of the least, so that float rounding (a vmapped batch rounds otherwise
    than one query) cannot flip the pick between two paths of equal cost (e.g. round either side
    of an obstacle)."""
    costs, (lengths, clears) = jax.vmap(lambda v: path_cost(v, p0, p3, rotated, obstacles, radius, margin,
                                                             barrier_weight, soft_table, table_radius,
                                                             carry_height))(vs)
    costs = jnp.where(jnp.isfinite(costs), costs, jnp.inf)
    least = jnp.min(costs)
    best = jnp.argmax(costs <= least + TIE_TOLERANCE * (1.0 + jnp.abs(least)))
    control = jnp.concatenate([p0[None], vs[best].reshape(2, 3), p3[None]])
    return PathResult(control=control, length=lengths[best], cost=costs[best], min_clearance=clears[best])


def sample_path(control: jax.Array, q0: jax.Array, q3: jax.Array, n: int) -> tuple[jax.Array, jax.Array]:
    """n evenly timed samples (positions (n, 3), quaternions (n, 4)) of a planned path."""
    t = jnp.linspace(0.0, 1.0, n)
    return bezier(control, t), quat_slerp(jnp.broadcast_to(q0, (n, 4)), jnp.broadcast_to(q3, (n, 4)), t)


def duration(length: jax.Array, speed: float = 0.25) -> jax.Array:
    """Duration (s) of a path of ``length`` m at ``speed`` m/s (paper: 0.25 m/s)."""
    return length / speed
