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

from mjx_chop.scene.chopsticks import quat_rotate, quat_slerp


def clog(z: jax.Array, z0: float) -> jax.Array:
    """Clamped log barrier −(z − z0)² / z · ln(z / z0) for 0 < z < z0, 0 above; continued by a
    steep quadratic below 1e-4·z0 so a penetrating start still has a gradient."""
    zc = jnp.maximum(z, 1e-4 * z0)
    barrier = jnp.where(z < z0, -((zc - z0) ** 2) / zc * jnp.log(zc / z0), 0.0)
    return barrier + jnp.where(z < 1e-4 * z0, 1e3 * (1e-4 * z0 - z) ** 2 / z0 ** 2, 0.0)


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


def _carried_points(pos: jax.Array, quat: jax.Array, offsets: jax.Array) -> jax.Array:
    """World points (N, P, 3) carried rigidly by a frame at pos (N, 3), quat (N, 4)."""
    return pos[:, None, :] + quat_rotate(quat[:, None, :], offsets[None, :, :])


def clearance(points: jax.Array, obstacles: Obstacles, radius: float) -> jax.Array:
    """(...,) smallest distance of spheres of ``radius`` at points (..., 3) to any obstacle."""
    table = points[..., 2] - obstacles.table_z - radius
    d = jnp.linalg.norm(points[..., None, :] - obstacles.centres, axis=-1) - obstacles.radii - radius
    return jnp.minimum(table, jnp.min(d, axis=-1, initial=jnp.inf))


def path_cost(inner: jax.Array, p0: jax.Array, p3: jax.Array, q0: jax.Array, q3: jax.Array,
              offsets: jax.Array, obstacles: Obstacles, radius: float, margin: float,
              n_samples: int, barrier_weight: float) -> tuple[jax.Array, tuple[jax.Array, jax.Array]]:
    control = jnp.concatenate([p0[None], inner.reshape(2, 3), p3[None]])
    t = jnp.linspace(0.0, 1.0, n_samples)
    pos = bezier(control, t)
    quat = quat_slerp(jnp.broadcast_to(q0, (n_samples, 4)), jnp.broadcast_to(q3, (n_samples, 4)), t)
    length = jnp.sum(jnp.linalg.norm(jnp.diff(pos, axis=0), axis=-1))
    clear = clearance(_carried_points(pos, quat, offsets), obstacles, radius)
    barrier = jnp.mean(jax.vmap(jax.vmap(lambda z: clog(z, margin)))(clear))
    return length + barrier_weight * barrier, (length, jnp.min(clear))


def plan_path(key: jax.Array, p0: jax.Array, p3: jax.Array, q0: jax.Array, q3: jax.Array, offsets: jax.Array,
              obstacles: Obstacles, radius: float = 0.004, margin: float = 0.01, n_samples: int = 64,
              n_starts: int = 8, iterations: int = 100, barrier_weight: float = 1.0,
              lift: float = 0.1) -> PathResult:
    """Optimize the two inner control points from ``n_starts`` starts (straight line + random
    lifts up to ``lift`` m), keep the cheapest."""
    straight = jnp.stack([p0 + (p3 - p0) / 3.0, p0 + 2.0 * (p3 - p0) / 3.0])
    noise = jax.random.uniform(key, (n_starts, 2, 3), minval=-0.5, maxval=1.0) * lift
    noise = noise.at[0].set(0.0)
    noise = noise * jnp.array([0.3, 0.3, 1.0])  # mostly upwards
    starts = (straight[None] + noise).reshape(n_starts, 6)

    def objective(v):
        return path_cost(v, p0, p3, q0, q3, offsets, obstacles, radius, margin, n_samples, barrier_weight)[0]

    opt = optax.lbfgs(linesearch=optax.scale_by_zoom_linesearch(max_linesearch_steps=8))
    value_and_grad = optax.value_and_grad_from_state(objective)

    def run(v0):
        def step(carry, _):
            v, state = carry
            value, grad = value_and_grad(v, state=state)
            updates, state = opt.update(grad, state, v, value=value, grad=grad, value_fn=objective)
            return (optax.apply_updates(v, updates), state), None
        (v, _), _ = jax.lax.scan(step, (v0, opt.init(v0)), None, length=iterations)
        cost, (length, min_clear) = path_cost(v, p0, p3, q0, q3, offsets, obstacles, radius, margin, n_samples,
                                              barrier_weight)
        return v, cost, length, min_clear

    vs, costs, lengths, clears = jax.vmap(run)(starts)
    best = jnp.argmin(jnp.where(jnp.isfinite(costs), costs, jnp.inf))
    control = jnp.concatenate([p0[None], vs[best].reshape(2, 3), p3[None]])
    return PathResult(control=control, length=lengths[best], cost=costs[best], min_clearance=clears[best])


def sample_path(control: jax.Array, q0: jax.Array, q3: jax.Array, n: int) -> tuple[jax.Array, jax.Array]:
    """n evenly timed samples (positions (n, 3), quaternions (n, 4)) of a planned path."""
    t = jnp.linspace(0.0, 1.0, n)
    return bezier(control, t), quat_slerp(jnp.broadcast_to(q0, (n, 4)), jnp.broadcast_to(q3, (n, 4)), t)


def duration(length: jax.Array, speed: float = 0.25) -> jax.Array:
    """Duration (s) of a path of ``length`` m at ``speed`` m/s (paper: 0.25 m/s)."""
    return length / speed
