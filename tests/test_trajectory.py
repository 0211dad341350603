"""Bézier/slerp chopstick paths (issue 5, second piece): end points, straight when free, and a
path around an obstacle checked with native MuJoCo collision at 1 ms resolution."""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_chop.planner.trajectory import Obstacles, bezier, duration, plan_path, sample_path

HALF = 0.13  # m, half stick length
OFFSETS = jnp.stack([jnp.array([x, 0.0, 0.0]) for x in np.linspace(-HALF, HALF, 9)])  # along the stick
Q_FLAT = jnp.array([1.0, 0.0, 0.0, 0.0])  # stick along world x


def test_bezier_end_points_exact() -> None:
    control = jax.random.normal(jax.random.key(0), (4, 3))
    np.testing.assert_array_equal(bezier(control, 0.0), control[0])
    np.testing.assert_allclose(bezier(control, 1.0), control[3], atol=1e-7)


LINESEARCHES = ("grid", "zoom")


@pytest.mark.parametrize("linesearch", LINESEARCHES)
def test_free_path_is_straight(linesearch: str) -> None:
    p0, p3 = jnp.array([0.0, -0.2, 0.3]), jnp.array([0.1, 0.2, 0.35])
    far = Obstacles(jnp.asarray(-1.0), jnp.zeros((0, 3)), jnp.zeros(0))
    # from lifted starts only (the straight start is the optimum itself)
    res = jax.jit(functools.partial(plan_path, n_starts=2, base_lift=0.05, linesearch=linesearch))(
        jax.random.key(0), p0, p3, Q_FLAT, Q_FLAT, OFFSETS, far)
    straight = float(jnp.linalg.norm(p3 - p0))
    assert abs(float(res.length) - straight) < 0.005 * straight


SPHERE_PROBLEM = (jnp.array([0.0, -0.25, 0.06]), jnp.array([0.0, 0.25, 0.06]),
                  Obstacles(jnp.asarray(0.0), jnp.array([[0.0, 0.0, 0.04]]), jnp.array([0.04])))


def test_grid_and_zoom_line_searches_reach_the_same_cost() -> None:
    """The batch-friendly grid line search (every step size at once) ends where the strong-Wolfe
    zoom search ends, on the sphere problem from the same starts (20 iterations, the planner's)."""
    p0, p3, obstacles = SPHERE_PROBLEM
    costs = {ls: float(jax.jit(functools.partial(plan_path, iterations=20, n_starts=3, linesearch=ls))(
        jax.random.key(1), p0, p3, Q_FLAT, Q_FLAT, OFFSETS, obstacles).cost) for ls in LINESEARCHES}
    straight_cost = float(jax.jit(functools.partial(plan_path, iterations=0, n_starts=1))(
        jax.random.key(1), p0, p3, Q_FLAT, Q_FLAT, OFFSETS, obstacles).cost)
    assert costs["grid"] < 0.5 * straight_cost  # it optimized (the straight line runs through the sphere)
    assert abs(costs["grid"] - costs["zoom"]) < 1e-3 * costs["zoom"], costs


@pytest.mark.parametrize("linesearch", LINESEARCHES)
def test_path_around_a_sphere_is_collision_free_in_mujoco(linesearch: str) -> None:
    p0, p3, obstacles = SPHERE_PROBLEM
    res = jax.jit(functools.partial(plan_path, linesearch=linesearch))(jax.random.key(1), p0, p3, Q_FLAT, Q_FLAT,
                                                                        OFFSETS, obstacles)
    assert float(res.min_clearance) > 0.0
    assert float(res.length) > float(jnp.linalg.norm(p3 - p0))  # it had to go round
    # Native check: a capsule stick moved along the path at 1 ms steps never touches the table
    # plane or the sphere (mj_geomDistance: a mocap body's geoms are not collided with the world's).
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    world = spec.worldbody
    world.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.01])
    world.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.04, 0, 0], pos=[0.0, 0.0, 0.04])
    stick = world.add_body(name="stick", mocap=True)
    stick.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.004, HALF, 0], quat=[0.7071068, 0, 0.7071068, 0])
    m = spec.compile()
    d = mujoco.MjData(m)

    def touching(control) -> int:
        n = int(np.ceil(float(duration(res.length)) / 0.001)) + 1
        pos, quat = sample_path(control, Q_FLAT, Q_FLAT, n)
        hits, fromto = 0, np.zeros(6)
        for p, q in zip(np.asarray(pos), np.asarray(quat)):
            d.mocap_pos[0], d.mocap_quat[0] = p, q
            mujoco.mj_kinematics(m, d)
            dist = min(mujoco.mj_geomDistance(m, d, 2, g, 0.1, fromto) for g in (0, 1))
            hits += int(dist < 0)
        return hits

    assert touching(res.control) == 0
    straight = jnp.stack([p0, p0 + (p3 - p0) / 3, p0 + 2 * (p3 - p0) / 3, p3])
    assert touching(straight) > 0  # the check does see the sphere
