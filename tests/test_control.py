"""Tracking task, PPO pieces and chopsticks kinematics (issue 4).

The tracking env runs on the native backend here (``impl="c"``): the grip evaluation trains on
it on CPU, and the MJX-vs-native agreement of the physics itself is pinned in test_sim.py.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_chop.scene.chopsticks import ChopsticksKinematics, quat_from_axis_angle, quat_mul, quat_slerp
from mjx_chop.control.ppo import PPOConfig, make_train
from mjx_chop.control.tracking import BraxTrackingEnv, TrackingConfig, TrackingEnv
from mjx_chop.errors import ConfigError

from conftest import TINY_PPO, TINY_TRACKING  # noqa: E402


@pytest.fixture(scope="module")
def env() -> TrackingEnv:
    return TrackingEnv(TINY_TRACKING)


@pytest.fixture(scope="module")
def grip(env):
    from mjx_chop.bench.train import standard_grip

    return standard_grip(env)


# ----------------------------------------------------------------------------- kinematics
def test_chopsticks_description_round_trip(env) -> None:
    kin = ChopsticksKinematics.from_layout(env.layout)
    lower_pos = jnp.array([0.1, 0.02, -0.03])
    lower_quat = quat_from_axis_angle(jnp.array([0.0, 0.6, 0.8]), jnp.asarray(0.7))
    for phi in (0.0, 0.1, -0.05):
        pos, quat = kin.sticks(lower_pos, lower_quat, jnp.asarray(phi))
        lp, lq, ph = kin.describe(pos, quat)
        np.testing.assert_allclose(lp, lower_pos, atol=1e-6)
        np.testing.assert_allclose(ph, phi, atol=1e-5)
    tips0 = kin.tips(lower_pos, lower_quat, jnp.asarray(0.0))
    tips1 = kin.tips(lower_pos, lower_quat, jnp.asarray(0.1))
    assert np.linalg.norm(tips1[0] - tips1[1]) > np.linalg.norm(tips0[0] - tips0[1]) + 0.01  # φ > 0 opens
    # The lower stick never moves with φ; the upper stick's pivot stays put.
    np.testing.assert_allclose(tips1[1], tips0[1], atol=1e-6)


def test_slerp_end_points_and_unit_norm() -> None:
    a = quat_from_axis_angle(jnp.array([0.0, 0.0, 1.0]), jnp.asarray(0.3))
    b = quat_mul(a, quat_from_axis_angle(jnp.array([1.0, 0.0, 0.0]), jnp.asarray(1.0)))
    np.testing.assert_allclose(quat_slerp(a, b, 0.0), a, atol=1e-6)
    np.testing.assert_allclose(quat_slerp(a, b, 1.0), b, atol=1e-6)
    mid = quat_slerp(a, b, jnp.linspace(0, 1, 7))
    np.testing.assert_allclose(jnp.linalg.norm(mid, axis=-1), 1.0, atol=1e-6)


# ----------------------------------------------------------------------------- the env
def test_tracking_env_smoke(env, grip) -> None:
    """jit reset/step, observation shape, finite values, reward in (0, 1], terms logged."""
    reset = jax.jit(env.reset, static_argnums=2)
    step = jax.jit(env.step)
    for maneuver in range(env.n_maneuvers):
        s = reset(jax.random.key(0), grip, maneuver)
        assert s.obs.shape == (env.observation_size,)
        rewards = []
        for _ in range(env.config.episode_steps):
            s = step(s, jnp.zeros(env.action_size), grip)
            assert np.all(np.isfinite(s.obs))
            rewards.append(float(s.reward))
            if s.done:
                break
        assert all(0.0 <= r <= 1.0 for r in rewards)
        assert {"r_hand", "r_chop", "r_contact", "lost"} <= set(s.metrics)
    # The standard grip at default x holds with zero actions in at least one direction for the
    # whole (shortened) episode, which then ends by truncation, not failure.
    s = reset(jax.random.key(0), grip, 1)
    for _ in range(env.config.episode_steps):
        s = step(s, jnp.zeros(env.action_size), grip)
    assert float(s.done) == 1.0 and float(s.info["truncation"]) == 1.0
    assert float(s.reward) > 0.05


def test_tracking_config_refusals() -> None:
    with pytest.raises(ConfigError, match="episode_steps"):
        TrackingConfig(episode_steps=0).validate()
    with pytest.raises(ConfigError, match="lookahead_frames"):
        TrackingConfig(lookahead_frames=0).validate()


# ----------------------------------------------------------------------------- PPO pieces
def test_gae_scan_equals_plain_loop() -> None:
    from brax.training.agents.ppo.losses import compute_gae

    rng = np.random.default_rng(0)
    T, B, gamma, lam = 12, 3, 0.97, 0.9
    rewards, values = rng.normal(size=(T, B)), rng.normal(size=(T, B))
    bootstrap = rng.normal(size=B)
    termination = (rng.random((T, B)) < 0.15).astype(float)
    truncation = np.zeros((T, B))
    vs, adv = compute_gae(jnp.asarray(truncation), jnp.asarray(termination), jnp.asarray(rewards),
                          jnp.asarray(values), jnp.asarray(bootstrap), lam, gamma)
    want = np.zeros((T, B))
    next_value, acc = bootstrap.copy(), np.zeros(B)
    for t in reversed(range(T)):
        delta = rewards[t] + gamma * (1 - termination[t]) * next_value - values[t]
        acc = delta + gamma * lam * (1 - termination[t]) * acc
        want[t] = acc + values[t]
        next_value = values[t]
    np.testing.assert_allclose(vs, want, rtol=1e-5, atol=1e-5)


def test_ppo_config_refusals() -> None:
    with pytest.raises(ConfigError, match="segment_length"):
        PPOConfig(unroll_length=30, segment_length=16).validate()
    with pytest.raises(ConfigError, match="minibatch_size"):
        PPOConfig(num_envs=3, unroll_length=32, segment_length=16, minibatch_size=64).validate()
    from mjx_chop.control.ppo import budget
    with pytest.raises(ConfigError, match="budget"):
        budget("gpu-please")


def test_trainer_runs_vmapped_and_deterministic(env, grip) -> None:
    """Two candidate grips train in one vmapped program; same key ⇒ same result; σ follows its
    schedule and is not trained; no recompilation for a new grip."""
    tr = make_train(env, TINY_PPO)
    grips = jax.tree.map(lambda a: jnp.stack([a, a]), grip)
    init = jax.jit(jax.vmap(tr.init))
    run = jax.jit(jax.vmap(tr.run_epochs))
    keys = jnp.stack([jax.random.key(1), jax.random.key(1)])
    ts = init(keys, grips)
    ts1, m1 = run(ts, grips)
    ts2, m2 = run(ts, grips)
    np.testing.assert_array_equal(m1["reward"], m2["reward"])
    np.testing.assert_array_equal(m1["reward"][0], m1["reward"][1])
    assert np.all(np.isfinite(m1["policy_loss"]))
    np.testing.assert_allclose(m1["sigma"][:, 0], TINY_PPO.sigma_start)
    other = jax.tree.map(lambda a: a, grips)
    other = dataclasses.replace(other, ctrl_base=other.ctrl_base + 0.01)
    run(ts1, other)
    assert run._cache_size() == 1
    ev = jax.jit(jax.vmap(tr.evaluate))(ts1.normalizer, ts1.params, grips)
    assert ev.per_maneuver.shape == (2, env.n_maneuvers)
    assert np.all((ev.score >= 0) & (ev.score <= 1))
    assert ev.qpos.shape == (2, env.n_maneuvers, env.config.episode_steps, env.mj_model.nq)


def test_stock_brax_ppo_trains_the_env(env, grip) -> None:
    """The same env behind Brax's Env interface trains with brax.training.agents.ppo.train."""
    from brax.envs.wrappers.training import wrap
    from brax.training.agents.ppo import train as brax_ppo

    benv = BraxTrackingEnv(env, grip)
    _, params, metrics = brax_ppo.train(
        environment=benv, num_timesteps=256, episode_length=env.config.episode_steps, num_envs=4,
        batch_size=4, num_minibatches=2, unroll_length=8, num_updates_per_batch=1, num_evals=2,
        learning_rate=3e-4, seed=0, wrap_env_fn=wrap, normalize_observations=True,
        network_factory=lambda o, a, **kw: __import__("brax.training.agents.ppo.networks", fromlist=["x"])
        .make_ppo_networks(o, a, policy_hidden_layer_sizes=(16,), value_hidden_layer_sizes=(16,), **kw),
    )
    assert np.isfinite(float(metrics["eval/episode_reward"]))


# ----------------------------------------------------------------------------- learning
class _PointEnv:
    """A 1-D point that starts at x = -0.5 and must move to a target ("grip") at up to 0.1 per
    step: tiny and purpose-built, so the real trainer's learning is tested in seconds
    (reward exp(-|x - target|))."""

    observation_size = 3  # x, target, t / T (time makes the fixed horizon Markov, as in the tracking task)
    action_size = 1
    n_maneuvers = 1

    class config:  # noqa: N801 - mimics TrackingConfig's fields the trainer reads
        episode_steps = 20

    def reset(self, key, grip, maneuver):
        from brax.envs.base import State

        x = jnp.asarray(-0.5)
        obs = jnp.stack([x, grip, jnp.zeros(())])
        zero = jnp.zeros(())
        return State(pipeline_state=jnp.stack([x, zero]), obs=obs, reward=zero, done=zero,
                     metrics={k: zero for k in ("lost", "r_hand", "r_chop", "r_contact", "unstable")},
                     info={"t": jnp.zeros((), jnp.int32), "maneuver": jnp.zeros((), jnp.int32), "truncation": zero})

    def step(self, state, action, grip):
        x = state.pipeline_state[0] + 0.1 * jnp.clip(action[0], -1, 1)
        t = state.info["t"] + 1
        reward = jnp.exp(-jnp.abs(x - grip))
        trunc = (t >= 20).astype(jnp.float32)
        zero = jnp.zeros(())
        return state.replace(pipeline_state=jnp.stack([x, zero]), obs=jnp.stack([x, grip, t / 20.0]), reward=reward,
                             done=trunc, metrics={k: zero for k in state.metrics},
                             info={"t": t, "maneuver": state.info["maneuver"], "truncation": trunc})


def test_ppo_learns_a_tiny_task() -> None:
    cfg = PPOConfig(num_envs=16, unroll_length=32, num_epochs=120, epochs_per_call=120, segment_length=16,
                    minibatch_size=128, updates_per_epoch=4, hidden=(32, 32), lr_policy=1e-3, lr_value=3e-4,
                    sigma_start=0.5, sigma_end=0.05, sigma_decay_steps=16 * 32 * 80, max_grad_norm=1.0, mean_clip=1.0)
    tr = make_train(_PointEnv(), cfg)
    target = jnp.asarray(0.5)
    ts = jax.jit(tr.init)(jax.random.key(0), target)
    evaluate = jax.jit(tr.evaluate)
    before = float(evaluate(ts.normalizer, ts.params, target).score)
    (normalizer, params), metrics = jax.jit(tr.train)(jax.random.key(0), target)  # the whole budget, one program
    assert metrics["reward"].shape == (cfg.num_epochs,)
    after = float(evaluate(normalizer, params, target).score)
    # exp(-|x - 0.5|) per step: an unmoving point scores 0.37, moving away ~0.2, full speed
    # towards the target without stopping 0.63, the best policy (full speed for 10 steps, then
    # stay) 0.80. Measured after this budget: 0.68.
    assert before < 0.45
    assert after > 0.6, (before, after)
