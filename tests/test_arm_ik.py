"""Analytic arm IK (issue 5, first piece): FK against mj_kinematics, round trip, unreachable."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_chop.planner.arm_ik import LOWER, UPPER, forward, solve
from mjx_chop.scene.builder import add_arm

POS_TOL = 1e-4  # m (issue 5)
ROT_TOL = 1e-3  # rad


def _arm_model() -> mujoco.MjModel:
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    palm, _ = add_arm(spec.worldbody, 0.0)
    palm.add_geom(size=[0.01, 0, 0])
    return spec.compile()


def _random_q(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    margin = 0.05
    return rng.uniform(LOWER + margin, UPPER - margin, (n, 7))


def test_forward_matches_mj_kinematics() -> None:
    m = _arm_model()
    d = mujoco.MjData(m)
    fk = jax.jit(forward)
    for q in _random_q(20):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        pos, rot = fk(jnp.asarray(q, jnp.float32))
        np.testing.assert_allclose(pos, d.body("palm").xpos, atol=1e-5)
        np.testing.assert_allclose(rot, d.body("palm").xmat.reshape(3, 3), atol=1e-5)


def test_round_trip_and_unreachable() -> None:
    qs = _random_q(200, seed=1)
    fk = jax.jit(jax.vmap(forward))
    pos, rot = fk(jnp.asarray(qs, jnp.float32))
    ik = jax.jit(jax.vmap(lambda p, r: solve(p, r, n_swivel=256)))
    res = ik(pos, rot)
    ok = np.asarray(res.reachable)
    # Every target came from a valid configuration; the swivel grid must find one for nearly all.
    assert ok.mean() > 0.95, ok.mean()
    pos2, rot2 = fk(res.q)
    pos_err = np.linalg.norm(np.asarray(pos2 - pos), axis=-1)[ok]
    rel = np.einsum("nji,njk->nik", np.asarray(rot2), np.asarray(rot))
    rot_err = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))[ok]
    assert pos_err.max() < POS_TOL, pos_err.max()
    assert rot_err.max() < ROT_TOL, rot_err.max()
    assert np.all((np.asarray(res.q)[ok] >= LOWER - 1e-5) & (np.asarray(res.q)[ok] <= UPPER + 1e-5))
    far = solve(jnp.array([0.5, 0.0, 0.4]), jnp.eye(3))  # 1.0 m from the shoulder, the arm is 0.6 m
    assert not bool(far.reachable)


def test_continuity_along_a_path() -> None:
    """With q_ref = the previous solution the joints move smoothly along a smooth palm path."""
    q0, q1 = _random_q(2, seed=3)
    path = np.linspace(q0, q1, 50)
    pos, rot = jax.vmap(forward)(jnp.asarray(path, jnp.float32))
    step = jax.jit(lambda p, r, ref: solve(p, r, ref, n_swivel=256))
    q_prev, qs = jnp.asarray(q0, jnp.float32), []
    for p, r in zip(pos, rot):
        res = step(p, r, q_prev)
        assert bool(res.reachable)
        q_prev = res.q
        qs.append(np.asarray(res.q))
    jumps = np.abs(np.diff(np.asarray(qs), axis=0)).max()
    assert jumps < 0.25, jumps
