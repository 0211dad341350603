"""The physical hand opening (control/opening.py): the search, the fit and the reference."""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_chop.control.opening import (OpeningSearch, cross_entropy_maximize, fit_opening, play_direction,
                                      search_opening, with_opening)
from mjx_chop.control.tracking import TrackingEnv, stack_grips
from mjx_chop.errors import ConfigError
from mjx_chop.grip.maneuvers import opening_angles

from conftest import TINY_TRACKING  # noqa: E402


@pytest.fixture(scope="module")
def env() -> TrackingEnv:
    return TrackingEnv(TINY_TRACKING)


@pytest.fixture(scope="module")
def grips(env):
    from mjx_chop.jobs.grips import default_grip

    return stack_grips([default_grip(env, "standard", hand_reference="static")])


def test_cross_entropy_finds_a_known_optimum() -> None:
    """Two independent concave objectives with optima inside and on the bound."""
    target = np.array([[0.05, -0.1, 0.02], [0.3, 0.0, -0.15]])  # the second clips to 0.2
    bound = 0.2

    def score(v):  # (B, P, 3) → (B, P)
        return -np.sum((v - target[:, None]) ** 2, axis=-1)

    v, best, zero, history = cross_entropy_maximize(score, 2, 3, bound, OpeningSearch(iterations=30, population=32))
    np.testing.assert_allclose(v, np.clip(target, -bound, bound), atol=0.01)
    np.testing.assert_allclose(zero, score(np.zeros((2, 1, 3)))[:, 0])
    assert np.all(np.diff(history, axis=0) >= 0)  # the best so far never gets worse


def test_fit_recovers_a_linear_opening(env, grips) -> None:
    """A hand that moves exactly φ(t)·dq gives back dq with R² 1; added noise lowers R²."""
    c = env.config
    phi = np.stack([opening_angles(m, env.n_ref, c.scene.ctrl_dt, c.episode_steps * c.scene.ctrl_dt)
                    for m in c.maneuvers])[:, 1:c.episode_steps + 1]
    dq = np.linspace(-1.0, 1.0, env.action_size)[None]
    settled = np.asarray(grips.q_hand_ref)[:, :, :1]
    hand_q = settled + phi[None, :, :, None] * dq[:, None, None]
    fit, r2 = fit_opening(env, grips, hand_q)
    np.testing.assert_allclose(fit, dq, atol=1e-5)
    np.testing.assert_allclose(r2, 1.0, atol=1e-6)
    noisy = hand_q + 0.01 * np.random.default_rng(0).standard_normal(hand_q.shape)
    assert fit_opening(env, grips, noisy)[1][0] < 0.99


def test_with_opening_moves_the_reference_with_phi(env, grips) -> None:
    c = env.config
    dq = np.full((1, env.action_size), 0.5)
    moved = with_opening(env, grips, dq)
    for m, man in enumerate(c.maneuvers):
        phi = opening_angles(man, env.n_ref, c.scene.ctrl_dt, c.episode_steps * c.scene.ctrl_dt)
        np.testing.assert_allclose(np.asarray(moved.q_hand_ref[0, m]) - np.asarray(grips.q_hand_ref[0, m, :1]),
                                   np.broadcast_to(phi[:, None] * 0.5, (len(phi), env.action_size)), atol=1e-5)
    # everything but the hand reference is the grip's own
    for f in dataclasses.fields(grips):
        if f.name != "q_hand_ref":
            np.testing.assert_array_equal(getattr(moved, f.name), getattr(grips, f.name))


def test_zero_direction_plays_the_zero_action_policy(env, grips) -> None:
    """v = 0 is the zero-action policy: same rewards as stepping the env with zero actions."""
    grip = jax.tree.map(lambda a: a[0], grips)
    _, full, _ = jax.jit(lambda m: play_direction(env, grip, jnp.zeros(env.action_size), m, 3))(1)
    s = env.reset(jax.random.key(0), grip, 1)
    step = jax.jit(env.step)
    rewards = []
    for _ in range(env.config.episode_steps):
        s = step(s, jnp.zeros(env.action_size), grip)
        rewards.append(float(s.reward))
    np.testing.assert_allclose(np.asarray(full), rewards, rtol=1e-5, atol=1e-7)


def test_search_opens_the_sticks_better_than_a_still_hand(env, grips) -> None:
    """A short search on the standard grip finds a direction whose stick score beats v = 0
    (measured at 25 × 48 on the full 1-s maneuvers: 0.465 → 0.547)."""
    r = search_opening(env, grips, OpeningSearch(iterations=4, population=12, elite=4))
    bound = env.config.action_limit * env.config.action_scale
    assert np.all(np.abs(r.direction) <= bound + 1e-9)
    assert r.stick_score[0] > r.zero_stick_score[0] + 0.005, (r.stick_score, r.zero_stick_score)
    assert np.linalg.norm(r.dq_dphi) > 0.1 and 0.0 < r.fit_r2[0] <= 1.0
    # another grip (a BO round's next candidate) reuses the compiled search
    from mjx_chop.control.opening import _population_scores

    other = dataclasses.replace(grips, ctrl_base=grips.ctrl_base + 0.001)
    search_opening(env, other, OpeningSearch(iterations=1, population=12, elite=4))
    assert _population_scores(env, 3)._cache_size() == 1


def test_search_refuses_bad_settings() -> None:
    for bad in (dict(elite=10, population=4), dict(iterations=0), dict(std_momentum=1.0), dict(lead_steps=-1),
                dict(init_std=0.0)):
        with pytest.raises(ConfigError):
            OpeningSearch(**bad).validate()


def _driven(env, grips):
    """The first grip with an open-loop drive along a fixed direction (rad)."""
    v = 0.1 * np.sin(np.arange(env.action_size))[None]
    return jax.tree.map(lambda a: a[0], with_opening(env, grips, np.zeros_like(v), v, lead_steps=3)), v[0]


def test_drive_replays_the_searched_direction(env, grips) -> None:
    """``Grip.drive`` played through ``drive_action`` is the open-loop opening ``play_direction``
    plays: the same rewards step by step (a timing slip of one step would change them)."""
    grip, v = _driven(env, grips)
    _, full, _ = jax.jit(lambda m: play_direction(env, grip, jnp.asarray(v, jnp.float32), m, 3))(2)
    s = env.reset(jax.random.key(0), grip, 2)
    step = jax.jit(lambda s: env.step(s, env.drive_action(s, grip), grip))
    rewards = []
    for _ in range(env.config.episode_steps):
        s = step(s)
        rewards.append(float(s.reward))
    # float32 rounding of the stored drive vs the product computed in place: ~1e-4 relative; a
    # step's slip changes the reward by ~10 %
    np.testing.assert_allclose(np.asarray(full), rewards, rtol=1e-3, atol=1e-6)
    assert np.max(np.abs(np.asarray(grip.drive))) > 0.05  # the drive moves the hand


def test_imitation_warm_start_plays_the_drive(env, grips) -> None:
    """After ``Trainer.imitate`` the deterministic policy scores what its drive scores open-loop
    (not what a still hand scores), and the regression loss fell by an order of magnitude."""
    from mjx_chop.bench.learning import zero_policy
    from mjx_chop.control.ppo import make_train

    from conftest import TINY_PPO

    grip, v = _driven(env, grips)
    cfg = dataclasses.replace(TINY_PPO, imitation_steps=300, imitation_rollouts=24, imitation_batch=256,
                              imitation_noise=0.3)
    tr = make_train(env, cfg)
    ts = jax.jit(tr.init)(jax.random.key(0), grip)  # init runs the warm start
    plain = dataclasses.replace(cfg, imitation_steps=0)
    ts0 = jax.jit(make_train(env, plain).init)(jax.random.key(0), grip)
    _, losses = jax.jit(tr.imitate)(ts0, grip)
    assert float(losses[-20:].mean()) < 0.1 * float(losses[0]), losses[::50]
    evaluate = jax.jit(tr.evaluate)
    imitated = float(evaluate(ts.normalizer, ts.params, grip).score)
    still = float(evaluate(ts.normalizer, zero_policy(ts.params), grip).score)
    _, full, _ = jax.jit(jax.vmap(lambda m: play_direction(env, grip, jnp.asarray(v, jnp.float32), m, 3)))(
        jnp.arange(env.n_maneuvers))
    drive_score = float(jnp.mean(jnp.sum(full, axis=1))) / env.config.episode_steps
    assert abs(drive_score - still) > 0.02, (drive_score, still)  # the two are distinguishable
    assert abs(imitated - drive_score) < 0.25 * abs(drive_score - still), (imitated, drive_score, still)
