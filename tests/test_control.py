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

from mjx_chop.scene.chopsticks import ChopsticksKinematics

from mjx_chop.rotations import quat_from_axis_angle, quat_mul, quat_slerp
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
    """jit reset/step, observation shape, finite values, the zero-action grip keeps the sticks
    near their reference at the start (reward above exp(−1) for the first steps), terms logged."""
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
        # the first 3 steps: φ ≤ 0.03 φ_max, the still hand is almost on its reference
        assert min(rewards[:3]) > np.exp(-1.0), rewards[:3]
        assert {"r_hand", "r_chop", "r_contact", "lost"} <= set(s.metrics)
    # The standard grip at default x holds with zero actions in at least one direction for the
    # whole (shortened) episode, which then ends by truncation, not failure.
    s = reset(jax.random.key(0), grip, 1)
    for _ in range(env.config.episode_steps):
        s = step(s, jnp.zeros(env.action_size), grip)
    assert float(s.done) == 1.0 and float(s.info["truncation"]) == 1.0
    # At 0.2 s the "left" reference is near its widest opening (φ ≈ 0.9 φ_max), which the still
    # hand pays for in both the stick-angle and the hand term (measured 0.047); a dropped
    # grip would end earlier with reward 0.
    assert float(s.reward) > 0.02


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
    truncation = (rng.random((T, B)) < 0.15).astype(float) * (1 - termination)
    vs, adv = compute_gae(jnp.asarray(truncation), jnp.asarray(termination), jnp.asarray(rewards),
                          jnp.asarray(values), jnp.asarray(bootstrap), lam, gamma)
    want = np.zeros((T, B))
    next_value, acc = bootstrap.copy(), np.zeros(B)
    for t in reversed(range(T)):
        # a truncated step has no observed successor: no TD error there and no trace through it
        keep = 1 - truncation[t]
        delta = (rewards[t] + gamma * (1 - termination[t]) * next_value - values[t]) * keep
        acc = delta + gamma * lam * (1 - termination[t]) * keep * acc
        want[t] = acc + values[t]
        next_value = values[t]
    np.testing.assert_allclose(vs, want, rtol=1e-5, atol=1e-5)


def test_ppo_config_refusals() -> None:
    with pytest.raises(ConfigError, match="num_envs × unroll_length = 96 is not a multiple of minibatch_size = 64"):
        PPOConfig(num_envs=3, unroll_length=32, minibatch_size=64).validate()
    with pytest.raises(ConfigError, match="unroll_length=0 must be ≥ 1"):
        PPOConfig(unroll_length=0).validate()
    from mjx_chop.control.ppo import budget
    with pytest.raises(ConfigError, match="budget"):
        budget("gpu-please")
    with pytest.raises(ConfigError, match="imitation_steps=-1 must be ≥ 0"):
        PPOConfig(imitation_steps=-1).validate()
    with pytest.raises(ConfigError, match="imitation_noise=-0.1 must be ≥ 0"):
        PPOConfig(imitation_noise=-0.1).validate()


def test_kl_adaptive_policy_step(env, grip) -> None:
    """With kl_target the policy's step grows while the minibatch KL stays under target/2 and
    shrinks while it exceeds 2·target: 6 minibatches (2 per pass × 3 passes). A tiny learning
    rate never moves the policy (step × 1.5 each time, up to lr_scale_max); a huge one does
    (the first minibatch of an epoch is on-policy, KL 0, then the step shrinks). Without
    kl_target the scale stays 1 and the recorded learning rate is lr_policy."""
    cases = ((1e-8, 0.01), (1e-1, 0.01), (1e-1, None))
    for lr, target in cases:
        cfg = dataclasses.replace(TINY_PPO, lr_policy=lr, kl_target=target, updates_per_epoch=3)
        tr = make_train(env, cfg)
        ts, metrics = jax.jit(tr.run_epochs)(jax.jit(tr.init)(jax.random.key(0), grip), grip)
        scale = float(ts.lr_scale)
        lr_mean = float(metrics["lr_policy"][-1])  # mean over the epoch's minibatches
        if target is None:
            assert scale == 1.0 and lr_mean == pytest.approx(lr, rel=1e-6)
        elif lr < 1e-6:
            assert scale == cfg.lr_scale_max and lr_mean > lr, (scale, lr_mean)
        else:
            assert scale < 1.0 and float(np.max(metrics["kl_gauss"])) > 2 * target, (scale, metrics["kl_gauss"])
    with pytest.raises(ConfigError, match="kl_target"):
        PPOConfig(kl_target=0.0).validate()
    with pytest.raises(ConfigError, match="kl_adapt"):
        PPOConfig(kl_adapt=1.0).validate()


def test_mean_cost_pulls_the_policy_mean_toward_zero(env, grip) -> None:
    """``mean_cost`` adds cost·E[Σ_j μ_j²] to the loss: trained from the same key with a step
    large enough to move the near-zero initial mean, the policy's mean on the batch's
    observations stays far closer to zero with a large cost than without one."""
    def trained_mean_sq(cost: float) -> float:
        cfg = dataclasses.replace(TINY_PPO, lr_policy=1e-2, updates_per_epoch=3, mean_cost=cost)
        tr = make_train(env, cfg)
        ts0 = jax.jit(tr.init)(jax.random.key(0), grip)
        ts, _ = jax.jit(tr.run_epochs)(ts0, grip)
        mean = tr.policy_mean(ts.normalizer, ts.params, ts.env_state.obs)
        return float(jnp.mean(jnp.sum(mean ** 2, axis=-1)))

    free, pulled = trained_mean_sq(0.0), trained_mean_sq(100.0)
    assert free > 1e-3 and pulled < 0.1 * free, (free, pulled)
    with pytest.raises(ConfigError, match="mean_cost=-1"):
        PPOConfig(mean_cost=-1.0).validate()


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

    def policy_std(ts):
        return [leaf for path, leaf in jax.tree_util.tree_leaves_with_path(ts.params.policy) if "std_param" in str(path)]

    # σ is the policy's own (untrained) std parameter: after epoch k it holds σ(samples before k)
    # = start + (k−1)·samples/decay·(end − start), here 0.05 then 0.05 − 0.5·0.04 = 0.03.
    samples = TINY_PPO.num_envs * TINY_PPO.unroll_length
    for state, epochs in ((ts1, 1), (run(ts1, grips)[0], 2)):
        want = TINY_PPO.sigma_start + (epochs - 1) * samples / TINY_PPO.sigma_decay_steps * (
            TINY_PPO.sigma_end - TINY_PPO.sigma_start)
        for leaf in policy_std(state):
            np.testing.assert_allclose(np.asarray(leaf), want, rtol=1e-5)
    other = jax.tree.map(lambda a: a, grips)
    other = dataclasses.replace(other, ctrl_base=other.ctrl_base + 0.01)
    run(ts1, other)
    assert run._cache_size() == 1
    ev = jax.jit(jax.vmap(tr.evaluate))(ts1.normalizer, ts1.params, grips)
    assert ev.per_maneuver.shape == (2, env.n_maneuvers)
    np.testing.assert_allclose(ev.score, ev.per_maneuver.mean(axis=1), rtol=1e-6)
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

    def reset(self, key, grip, maneuver, params=None):
        from brax.envs.base import State

        x = jnp.asarray(-0.5)
        obs = jnp.stack([x, grip, jnp.zeros(())])
        zero = jnp.zeros(())
        return State(pipeline_state=jnp.stack([x, zero]), obs=obs, reward=zero, done=zero,
                     metrics={k: zero for k in ("lost", "r_hand", "r_chop", "r_contact", "unstable")},
                     info={"t": jnp.zeros((), jnp.int32), "maneuver": jnp.zeros((), jnp.int32), "truncation": zero})

    def step(self, state, action, grip, params=None):
        x = state.pipeline_state[0] + 0.1 * jnp.clip(action[0], -1, 1)
        t = state.info["t"] + 1
        reward = jnp.exp(-jnp.abs(x - grip))
        trunc = (t >= 20).astype(jnp.float32)
        zero = jnp.zeros(())
        return state.replace(pipeline_state=jnp.stack([x, zero]), obs=jnp.stack([x, grip, t / 20.0]), reward=reward,
                             done=trunc, metrics={k: zero for k in state.metrics},
                             info={"t": t, "maneuver": state.info["maneuver"], "truncation": trunc})


def test_ppo_learns_a_tiny_task() -> None:
    cfg = PPOConfig(num_envs=16, unroll_length=32, num_epochs=120, epochs_per_call=120,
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


# ----------------------------------------------------------------------------- env core pieces
def test_reward_is_exp_of_named_scaled_terms(env, grip) -> None:
    """reward = exp(Σ reward/<k>), reward/<k> = −scale_k · error_k; scales live in the config."""
    s = jax.jit(env.reset, static_argnums=2)(jax.random.key(0), grip, 0)
    s = jax.jit(env.step)(s, 0.5 * jnp.ones(env.action_size), grip)
    terms = {k: float(v) for k, v in s.metrics.items() if k.startswith("reward/")}
    assert set(terms) == {"reward/hand", "reward/chop_pos", "reward/chop_rot", "reward/contact"}
    assert all(v < 0 for v in terms.values())
    np.testing.assert_allclose(float(s.reward), np.exp(sum(terms.values())), rtol=1e-5)
    np.testing.assert_allclose(terms["reward/chop_pos"], -env.config.reward_scales["chop_pos"]
                               * float(s.metrics["stick_pos_error"]), rtol=1e-5)
    with pytest.raises(ConfigError, match="reward_scales has terms"):
        TrackingConfig(reward_scales={"hand": 1.0}).validate()


def test_action_filter_is_a_first_order_low_pass(env) -> None:
    c = env.config
    a = jnp.full(env.action_size, 2.0)
    d1 = env.filtered_delta(a, jnp.zeros(env.action_size))
    np.testing.assert_allclose(d1, c.action_filter * 2.0 * c.action_scale, rtol=1e-6)
    d = jnp.zeros(env.action_size)
    for _ in range(200):
        d = env.filtered_delta(a, d)
    np.testing.assert_allclose(d, 2.0 * c.action_scale, rtol=1e-4)  # converges to the commanded δq
    for bad in (0.0, 1.5):
        with pytest.raises(ConfigError, match="action_filter"):
            TrackingConfig(action_filter=bad).validate()


def test_observation_size_is_the_traced_shape(env, grip) -> None:
    s = jax.jit(env.reset, static_argnums=2)(jax.random.key(0), grip, 0)
    assert env.observation_size == s.obs.shape[-1]


def test_hand_reference_follows_the_opening(env, grip) -> None:
    """q̃_hand(t) = settled pose + φ(t)·dq/dφ: static where the sticks are closed, moving with φ."""
    from mjx_chop.grip.maneuvers import opening_angles

    c = env.config
    for m, man in enumerate(c.maneuvers):
        phi = opening_angles(man, env.n_ref, c.scene.ctrl_dt, c.episode_steps * c.scene.ctrl_dt)
        q = np.asarray(grip.q_hand_ref[m])
        k = int(np.argmax(phi))
        dq = (q[k] - q[0]) / phi[k]
        np.testing.assert_allclose(q - q[0], phi[:, None] * dq[None], atol=1e-5)
        assert np.linalg.norm(dq) > 0.1  # rad per rad: the fingers move to open the pair


def test_opened_ik_reaches_the_moved_contacts(env) -> None:
    from mjx_chop.grip.ik import GripIK
    from mjx_chop.grip.opening import hand_opening
    from mjx_chop.grip.pose import solve_styles
    from mjx_chop.grip.styles import parse_style

    ik = GripIK(env.mj_model, env.info)
    style = parse_style("standard")
    closed = solve_styles(ik, [style])
    sa = jax.tree.map(lambda a: a[None], ik.style_arrays(style))
    x = jnp.asarray(ik.default_x(style), jnp.float32)[None]
    _, residual = hand_opening(ik, x, sa, closed)
    assert np.all(residual[0][np.asarray(style.contacts) > 0] < 1e-3)


def test_staggered_starts_spread_the_phase(env, grip) -> None:
    cfg = dataclasses.replace(TINY_PPO, num_envs=16, unroll_length=16, minibatch_size=32)
    ts = jax.jit(make_train(env, cfg).init)(jax.random.key(0), grip)
    t = np.asarray(ts.env_state.info["t"])
    assert len(np.unique(t)) > 4 and t.max() < env.config.episode_steps
