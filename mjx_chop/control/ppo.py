"""PPO for the tracking task, arranged as pure functions (purejaxrl shape) on Brax's pieces.

``make_train(env, config)`` returns a ``Trainer`` whose functions are pure and jittable:

* ``init(key, grip) -> TrainState``
* ``run_epochs(state, grip) -> (state, metrics)`` — ``config.epochs_per_call`` epochs in one scan
  (the host loop between calls prints progress; one compile serves every call and every grip);
* ``train(key, grip) -> (params, metrics)`` — the whole budget in one program;
* ``evaluate(params, normalizer, grip) -> EvalResult`` — deterministic rollouts of every maneuver.

All of them vmap over a batch of grips (BO candidates trained together). Networks, the GAE and
the PPO loss are Brax's (``brax.training.agents.ppo``); the policy is a Gaussian whose standard
deviation is not learned but scheduled, σ linear from ``sigma_start`` to ``sigma_end`` over
``sigma_decay_steps`` env steps (paper §7: 0.1 → 0.01 over 5e7), as a masked parameter.

Each epoch collects ``num_envs × unroll_length`` transitions (auto-reset on done), computes GAE
advantages and TD(λ) returns once with the pre-update value function (bootstrapped at the
unroll's end), then makes ``updates_per_epoch`` passes over the shuffled transitions in
minibatches of ``minibatch_size``.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import flax
import jax
import jax.flatten_util
import jax.numpy as jnp
import optax
from brax.training import types as brax_types
from brax.training.acme import running_statistics, specs
from brax.training.agents.ppo import losses as ppo_losses, networks as ppo_networks

from mjx_chop.control.tracking import Grip, TrackingEnv
from mjx_chop.errors import ConfigError, unknown
from mjx_chop.sim.params import DomainRandomization, PhysicsParams, default_params


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """PPO settings. ``paper_budget()`` / ``cpu_budget()`` give the two named budgets.

    "Both networks are updated 10 times in each epoch with a mini-batch size of 256" (paper §7)
    is read as 10 passes over the epoch's samples in minibatches of 256.
    """

    num_envs: int = 32
    unroll_length: int = 320  # steps per env per epoch: 32 × 320 ≈ 1e4 samples
    num_epochs: int = 500
    epochs_per_call: int = 10  # epochs per jitted call (progress granularity)
    minibatch_size: int = 256  # transitions
    updates_per_epoch: int = 10  # passes over the epoch's samples
    hidden: tuple[int, ...] = (256, 256)
    discount: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    lr_policy: float = 3e-5
    lr_value: float = 3e-4
    sigma_start: float = 0.1
    sigma_end: float = 0.01
    sigma_decay_steps: float = 5e7
    entropy_cost: float = 0.0  # σ is scheduled, so an entropy bonus has nothing to act on
    vf_coefficient: float = 0.5
    reward_scaling: float = 1.0
    max_grad_norm: float = 1.0
    normalize_observations: bool = True
    # Running-statistics normalization: std floor and clip of the normalized observation. With
    # Brax's defaults (1e-6, no clip) a feature nearly constant in the first epochs (a still
    # joint) later normalized to thousands and saturated the policy mean: with the policy's
    # learning rate at 0, the deterministic score fell from 0.46 to 0.12 in two epochs.
    obs_std_min: float = 1e-3
    obs_clip: float = 5.0
    mean_clip: float | None = 7.0  # soft bound on the policy mean, m·x/(1+|x|): keeps it inside the
    # env's action clip (tracking: ±action_limit), where exploration still changes the action
    initial_mean_scale: float = 1e-4  # variance scale of the policy-mean layer's initial weights
    # Pull of the policy mean toward zero: the loss gains mean_cost · E[Σ_j μ_j²] (μ in action
    # units, the soft-bounded mean; E over the minibatch's samples). For a residual policy zero is
    # the open-loop plan; mean_cost = β/(2σ²) is β × the KL to the zero-mean policy at σ.
    mean_cost: float = 0.0
    policy_warmup_epochs: int = 0  # epochs with the policy's learning rate at 0 (value fit only)
    # KL-adaptive policy step (rsl_rl's schedule): after each minibatch the policy's step size is
    # multiplied by kl_adapt if the Gaussian KL(old ‖ new) of that minibatch was below kl_target/2
    # and divided by it above 2·kl_target, within [lr_scale_min, lr_scale_max] × lr_policy;
    # None → a fixed lr_policy.
    kl_target: float | None = None
    kl_adapt: float = 1.5
    lr_scale_min: float = 0.01
    lr_scale_max: float = 10.0
    stagger_starts: bool = True  # spread the envs' start phases over the episode (see make_train.stagger)
    # Imitation warm start (``Trainer.imitate``, run by ``init``): the policy mean is first regressed
    # on the grip's open-loop drive (``Grip.drive``) along imitation_rollouts noisy rollouts of it
    # (imitation_noise: action-unit std of the noise that spreads the visited states), in
    # imitation_steps Adam steps of imitation_batch samples; 0 steps → off.
    imitation_steps: int = 0
    imitation_rollouts: int = 258
    imitation_noise: float = 0.3
    imitation_lr: float = 1e-3
    imitation_batch: int = 1024

    @property
    def samples_per_epoch(self) -> int:
        return self.num_envs * self.unroll_length

    @property
    def total_steps(self) -> int:
        return self.samples_per_epoch * self.num_epochs

    def validate(self) -> None:
        for name in ("num_envs", "unroll_length", "num_epochs", "epochs_per_call", "minibatch_size",
                     "updates_per_epoch"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}={getattr(self, name)} must be ≥ 1")
        if self.imitation_steps < 0 or self.imitation_rollouts < 1 or self.imitation_batch < 1:
            raise ConfigError(f"imitation_steps={self.imitation_steps} must be ≥ 0, imitation_rollouts="
                              f"{self.imitation_rollouts} and imitation_batch={self.imitation_batch} ≥ 1")
        if not self.imitation_noise >= 0 or not self.imitation_lr > 0:
            raise ConfigError(f"imitation_noise={self.imitation_noise} must be ≥ 0 and imitation_lr="
                              f"{self.imitation_lr} > 0")
        if not self.mean_cost >= 0:
            raise ConfigError(f"mean_cost={self.mean_cost} must be ≥ 0 (0: no pull of the policy mean toward zero)")
        if self.kl_target is not None and not self.kl_target > 0:
            raise ConfigError(f"kl_target={self.kl_target!r} must be > 0 (or None: a fixed learning rate)")
        if not self.kl_adapt > 1 or not 0 < self.lr_scale_min <= 1 <= self.lr_scale_max:
            raise ConfigError(f"kl_adapt={self.kl_adapt} must be > 1 and lr_scale_min={self.lr_scale_min} ≤ 1 ≤ "
                              f"lr_scale_max={self.lr_scale_max} (min > 0)")
        for num, num_name, den, den_name in (
            (self.samples_per_epoch, "num_envs × unroll_length", self.minibatch_size, "minibatch_size"),
            (self.num_epochs, "num_epochs", self.epochs_per_call, "epochs_per_call"),
        ):
            if num % den:  # PPO batch arithmetic: every cut must be whole
                raise ConfigError(f"{num_name} = {num} is not a multiple of {den_name} = {den}")


# PPOConfig fields added after runs were recorded, with the value that reproduces such a run: a
# recorded config without one trained exactly as with this value.
PPO_FIELDS_ADDED = {"mean_cost": 0.0}


def ppo_config_from_dict(d: dict[str, Any]) -> PPOConfig:
    """The PPOConfig a JSON-read ``dataclasses.asdict`` holds (lists back to tuples; fields added
    since it was written take ``PPO_FIELDS_ADDED``)."""
    return PPOConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in (PPO_FIELDS_ADDED | d).items()})


def paper_budget(**changes: Any) -> PPOConfig:
    """SPEC §5 / paper §7: 32 envs, ~1e4 samples per epoch, 500 epochs, σ 0.1 → 0.01."""
    return dataclasses.replace(PPOConfig(), **changes)


def cpu_budget(**changes: Any) -> PPOConfig:
    """Large-batch PPO for a 2-core CPU, under 10 minutes per grip on the native backend (the
    physical opening's search included): an imitation warm start on the grip's open-loop drive
    (258 noisy rollouts, 400 Adam steps: the policy starts at the drive's score), then 256 envs ×
    32 steps = 8192 samples per epoch, 96 epochs (0.79 M samples), 8 minibatches of 1024 per
    pass, 8 passes; σ 0.3 → 0.1 in action units (0.015 → 0.005 rad of PD target before the env's
    low-pass filter; held grips keep their sticks at 0.01 rad,
    experiments/results/grip_robustness.json). Chosen by measured learning on the standard grip
    with its physical hand reference (deterministic score 0.260 at zero action; notes of issue
    11): γ 0.95 and λ 0.9 (at the paper's 0.99 / 0.95 the score stayed at the zero-action level
    at lr 1e-4 and dropped to 0.11–0.16 within 8–48 epochs at 3e-4 – 5e-4); a KL-adaptive policy
    step around lr 2e-4 with kl_target 0.1 (fixed 2e-4 rose to 0.291 by epoch 72, then the KL went
    1.4 → 9 and the score fell to 0.226; adaptive 0.1 rose steadily; 0.2 after the warm start:
    0.386 at epoch 88 against 0.392); 2 value-only warm-up epochs. Warm-started, 96 epochs with
    σ → 0.1 ended at 0.382 and 0.394 (two random streams), curves rising to the end; σ → 0.2 at
    0.387 (96 epochs) and, over 104 epochs, 0.387 at epoch 96 then 0.333 (one maneuver's
    deterministic rollout fell to 0.23); σ 0.3 constant 0.339 (swinging 0.33–0.38). Without the
    warm start 176 epochs reached 0.338. Passes over each epoch's samples (seed 0, same key): 4
    passes ended at 0.382, 8 at 0.391 (0.383 already at epoch 64), 16 at 0.383 by epoch 64 for 15 %
    more wall time than 8; 4 passes of 16 minibatches of 512 (the step count of 8 passes) 0.381
    at epoch 88 — the reuse of the samples helps, not the number of steps. 8 passes cost 13 %
    more wall time than 4 (physics dominates). Shorter budgets, on the shipped opening (seed 0,
    AMD EPYC, 6.6–8 s per epoch): σ 0.15 → 0.05 over 48 epochs stayed flat (0.347–0.349 from a
    start of 0.352: too little exploration); σ 0.3 → 0.1 over 64 epochs ended at 0.375 (1.44 ×);
    256 × 16 steps per epoch (4096 samples, 3.75 s per epoch) ended at 0.370 (1.42 ×) after 390 s,
    the same score per wall-second as 256 × 32; with 16 passes it was less stable (one maneuver
    fell to 0.22 at epochs 24–32) and lower (0.354 at epoch 56 vs 0.362)."""
    base = PPOConfig(num_envs=256, unroll_length=32, num_epochs=96, epochs_per_call=8,
                     minibatch_size=1024, updates_per_epoch=8, discount=0.95, gae_lambda=0.9,
                     lr_policy=2e-4, lr_value=1e-3, kl_target=0.1, policy_warmup_epochs=2,
                     sigma_start=0.3, sigma_end=0.1, sigma_decay_steps=256 * 32 * 96, imitation_steps=400)
    return dataclasses.replace(base, **changes)


BUDGETS: dict[str, Callable[..., PPOConfig]] = {"cpu": cpu_budget, "paper": paper_budget}
# The cpu budget's passes per epoch before the grip task's 8: the relocation runs and the sweeps'
# groups keep them, as their shipped results were measured with them (8 was measured on the grip
# task's 256 envs only).
EARLIER_CPU_PASSES = 4


def budget(name: str, **changes: Any) -> PPOConfig:
    if name not in BUDGETS:
        raise unknown("budget", name, tuple(BUDGETS))
    return BUDGETS[name](**changes)


SYNC_MODES = ("gradients", "transitions")  # what data-parallel shards exchange (see make_train); default first


@flax.struct.dataclass
class TrainState:
    params: ppo_losses.PPONetworkParams
    opt_state: Any
    normalizer: running_statistics.RunningStatisticsState
    env_state: Any  # batched brax State (num_envs,)
    env_physics: Any  # per-env PhysicsParams (num_envs, ...) under domain randomization, else None
    first_states: Any  # the M maneuvers' start states (for auto-reset)
    key: jax.Array
    env_steps: jax.Array
    epoch: jax.Array
    lr_scale: jax.Array  # policy step size ÷ lr_policy (1 unless kl_target adapts it)


def _lead(mask: jax.Array, leaf: jax.Array) -> jax.Array:
    """``mask`` (E,) reshaped to broadcast against ``leaf`` (E, ...)."""
    return mask.reshape(mask.shape + (1,) * (leaf.ndim - mask.ndim))


class EvalResult(NamedTuple):
    """``score``: mean over maneuvers of (Σ reward until done) / episode_steps; ``per_maneuver``
    (M,); ``survived`` (M,) steps before done; ``terms`` mean reward terms (M,) each;
    ``qpos`` (M, T, nq) for playback."""

    score: jax.Array
    per_maneuver: jax.Array
    survived: jax.Array
    terms: dict[str, jax.Array]
    qpos: jax.Array


class Trainer(NamedTuple):
    config: PPOConfig
    network: ppo_networks.PPONetworks
    init: Callable
    imitate: Callable
    run_epochs: Callable
    train: Callable
    evaluate: Callable
    policy_mean: Callable


def make_train(env: TrackingEnv, config: PPOConfig, randomize: DomainRandomization | None = None,
               data_axis: str | None = None, data_shards: int = 1, sync: str = "gradients") -> Trainer:
    """The trainer's pure functions. Every one takes an optional ``physics`` (``PhysicsParams``
    without batch axes: the group's physics, shared by its envs; None → the model's own), so a
    sweep vmaps them over groups of settings. With ``randomize`` each episode draws its env's
    physics from ``randomize.sample(key, physics)`` (domain randomization during training; the
    deterministic evaluation always runs on ``physics`` itself).

    Data parallel (``data_axis`` names a mapped axis of ``data_shards`` shards, e.g. the mesh
    axis of ``jax.shard_map`` over processes and devices; see ``mjx_chop.distributed``): the
    functions then run per shard. A shard holds and steps ``num_envs / data_shards`` envs
    (``TrainState.env_state`` / ``env_physics`` are its own; the rest is replicated); every
    random draw over envs is made at the global size and sliced, so shard i's envs see what envs
    [i·n, (i+1)·n) see in one process. Each epoch's transitions (with their GAE targets, computed
    per env on its shard) are gathered and every shard permutes them alike. Then ``sync``:

    * ``"gradients"`` — each shard takes its ``minibatch_size / data_shards`` rows of every
      minibatch, the loss is normalized by the minibatch's global count and advantage
      statistics, and the gradients are summed over the axis (one collective per minibatch);
    * ``"transitions"`` — every shard makes the whole update itself (the same program on the
      same data: the same parameters everywhere, one collective per epoch).

    Measured on 2 CPU processes over gloo, each pinned to one core (bench_distributed.json,
    notes of issue 16): 0.90 and 0.93 of one two-core process's samples/s with "gradients",
    0.92 and 0.86 with "transitions" in two benches — equal within this machine's noise, since
    simulation is ~97 % of an epoch here. "gradients" is the default: it splits the update's
    work, which is what scales on many devices; "transitions" needs one collective per epoch
    instead of one per minibatch, for slow links. Either way every shard holds the same parameters and follows one process's learning curve up to
    float rounding (the policy runs on a shard's rows only). Observation statistics take in the
    gathered observations. The imitation warm start and ``evaluate`` run whole on every shard."""
    config.validate()
    c = config
    if data_shards < 1 or (data_axis is None) != (data_shards == 1):
        raise ConfigError(f"data_shards={data_shards} needs data_axis (got {data_axis!r}); one shard without")
    if sync not in SYNC_MODES:
        raise unknown("sync", sync, SYNC_MODES)
    divided = ((c.num_envs, "num_envs"),) + (((c.minibatch_size, "minibatch_size"),) if sync == "gradients" else ())
    for value, name in divided:
        if value % data_shards:
            raise ConfigError(f"{name}={value} is not divisible by the {data_shards} data shards "
                              "(processes × local devices); choose a multiple")
    n_local = c.num_envs // data_shards  # envs stepped by this shard
    split_gradients = data_axis is not None and sync == "gradients"
    # rows of each minibatch whose gradient this shard takes
    mb_local = c.minibatch_size // data_shards if split_gradients else c.minibatch_size

    def local(a: jax.Array, size: int = n_local) -> jax.Array:
        """This shard's slice of an array drawn at the global size (axis 0)."""
        if data_axis is None:
            return a
        return jax.lax.dynamic_slice_in_dim(a, jax.lax.axis_index(data_axis) * size, size, axis=0)

    def gathered(tree: Any, axis: int) -> Any:
        """Every shard's leaves concatenated along ``axis`` in shard order (the global batch)."""
        if data_axis is None:
            return tree
        return jax.tree.map(lambda a: jax.lax.all_gather(a, data_axis, axis=axis, tiled=True), tree)

    def minibatch_rows(mb: Any) -> Any:
        """This shard's rows of a minibatch (all of them unless the gradients are split)."""
        if not split_gradients:
            return mb
        return jax.tree.map(lambda a: jax.lax.dynamic_slice_in_dim(
            a, jax.lax.axis_index(data_axis) * mb_local, mb_local, axis=0), mb)

    def summed(tree: Any) -> Any:
        """The minibatch's gradient tree summed over the shards (split gradients), as one flat
        vector: one collective, not one per leaf (over gloo each costs a round trip)."""
        if not split_gradients:
            return tree
        flat, unravel = jax.flatten_util.ravel_pytree(tree)
        return unravel(jax.lax.psum(flat, data_axis))
    if randomize is not None:
        randomize.validate()
    obs_size, act_size = env.observation_size, env.action_size
    def normalize(x, stats):
        if not c.normalize_observations:
            return x
        return running_statistics.normalize(x, stats, max_abs_value=c.obs_clip)
    network = ppo_networks.make_ppo_networks(
        obs_size, act_size, preprocess_observations_fn=normalize,
        policy_hidden_layer_sizes=c.hidden, value_hidden_layer_sizes=c.hidden, activation=jax.nn.relu,
        distribution_type="normal", noise_std_type="scalar", init_noise_std=c.sigma_start,
        # A near-zero initial mean: the untrained policy holds the grip pose instead of kicking it.
        mean_clip_scale=c.mean_clip,
        mean_kernel_init_fn=jax.nn.initializers.variance_scaling,
        mean_kernel_init_kwargs={"scale": c.initial_mean_scale, "mode": "fan_in", "distribution": "uniform"},
    )
    dist = network.parametric_action_distribution

    def labels(params: ppo_losses.PPONetworkParams) -> ppo_losses.PPONetworkParams:
        pol = jax.tree_util.tree_map_with_path(
            lambda path, _: "fixed" if any("std_param" in str(p) for p in path) else "policy", params.policy)
        val = jax.tree.map(lambda _: "value", params.value)
        return ppo_losses.PPONetworkParams(policy=pol, value=val)

    # Adam steps per epoch; the policy's learning rate is 0 for the first policy_warmup_epochs
    # (the value function fits the returns of the initial policy before the advantages steer it).
    steps_per_epoch = (c.num_envs * c.unroll_length // c.minibatch_size) * c.updates_per_epoch
    policy_lr = optax.join_schedules([optax.constant_schedule(0.0), optax.constant_schedule(c.lr_policy)],
                                     [c.policy_warmup_epochs * steps_per_epoch])
    optimizer = optax.chain(
        optax.clip_by_global_norm(c.max_grad_norm),
        optax.multi_transform({"policy": optax.adam(policy_lr), "value": optax.adam(c.lr_value),
                               "fixed": optax.set_to_zero()}, labels),
    )
    v_reset = jax.vmap(env.reset, in_axes=(0, None, 0, None))
    nominal = default_params(env.mj_model) if randomize is not None else None

    def v_step(states, actions, grip: Grip, physics: PhysicsParams | None, env_physics: PhysicsParams | None = None):
        if env_physics is not None:
            return jax.vmap(env.step, in_axes=(0, 0, None, 0))(states, actions, grip, env_physics)
        return jax.vmap(env.step, in_axes=(0, 0, None, None))(states, actions, grip, physics)

    def draw_physics(key: jax.Array, physics: PhysicsParams | None) -> PhysicsParams | None:
        """Per-env physics (num_envs, ...) for the next episodes, or None without randomization."""
        if randomize is None:
            return None
        base = nominal if physics is None else physics
        return jax.vmap(randomize.sample, in_axes=(0, None))(local(jax.random.split(key, c.num_envs)), base)

    def sigma_at(steps: jax.Array) -> jax.Array:
        frac = jnp.clip(steps / c.sigma_decay_steps, 0.0, 1.0)
        return c.sigma_start + frac * (c.sigma_end - c.sigma_start)

    def with_sigma(params: ppo_losses.PPONetworkParams, sigma: jax.Array) -> ppo_losses.PPONetworkParams:
        def set_std(path, leaf):
            return jnp.full_like(leaf, sigma) if any("std_param" in str(p) for p in path) else leaf
        return params.replace(policy=jax.tree_util.tree_map_with_path(set_std, params.policy))

    def stagger(states, first, grip: Grip, key: jax.Array, physics, env_physics):
        """Spread the envs over the episode: env i takes k_i ~ U{0, …, T−1} zero-action steps
        first. Without it every env starts at t = 0 together, so each epoch's samples covered one
        narrow phase of the maneuvers (t ∈ [0, 32), then [32, 64), …) and every update fit that
        phase alone."""
        horizon = env.config.episode_steps
        k = local(jax.random.randint(key, (c.num_envs,), 0, horizon))

        def body(s, j):
            nxt = v_step(s, jnp.zeros((n_local, act_size)), grip, physics, env_physics)
            reset = nxt.done > 0
            nxt = jax.tree.map(lambda f, n: jnp.where(_lead(reset, n), f, n), _first_like(first, s), nxt)
            keep = j < k
            return jax.tree.map(lambda n, o: jnp.where(_lead(keep, n), n, o), nxt, s), None

        return jax.lax.scan(body, states, jnp.arange(horizon))[0]

    def _first_like(first, s):
        """The start state of each env's own maneuver."""
        return jax.tree.map(lambda a: a[s.info["maneuver"]], first)

    def demonstrate(key: jax.Array, grip: Grip, physics: PhysicsParams | None):
        """Rollouts of the grip's drive with Gaussian noise on its actions (equal numbers per
        maneuver): observations (N, obs), the drive's action at each (N, act) and alive (N,)."""
        m = env.n_maneuvers
        which = jnp.arange(c.imitation_rollouts) % m

        def rollout(maneuver, k):
            start = env.reset(k, grip, maneuver, physics)

            def body(carry, kk):
                s, alive = carry
                expert = env.drive_action(s, grip)
                noisy = expert + c.imitation_noise * jax.random.normal(kk, expert.shape)
                nxt = env.step(s, noisy, grip, physics)
                return (nxt, alive * (1.0 - nxt.done)), (s.obs, expert, alive)

            return jax.lax.scan(body, (start, jnp.ones(())), jax.random.split(k, env.config.episode_steps))[1]

        obs, actions, alive = jax.vmap(rollout)(which, jax.random.split(key, c.imitation_rollouts))
        return jax.tree.map(lambda a: a.reshape((-1,) + a.shape[2:]), (obs, actions, alive))

    def imitate(ts: TrainState, grip: Grip, physics: PhysicsParams | None = None):
        """Warm start: the observation statistics take in the demonstration, then the policy mean
        regresses on the drive's actions (mean squared error per action dimension, alive samples).
        Returns (state, losses (imitation_steps,))."""
        key, k_demo, k_fit = jax.random.split(ts.key, 3)
        obs, actions, alive = demonstrate(k_demo, grip, physics)
        normalizer = ts.normalizer
        if c.normalize_observations:
            normalizer = running_statistics.update(normalizer, obs, std_min_value=c.obs_std_min)
        opt = optax.adam(c.imitation_lr)

        def loss(policy, idx):
            mean = policy_mean(normalizer, ts.params.replace(policy=policy), obs[idx])
            w = alive[idx]
            return jnp.sum(w[:, None] * (mean - actions[idx]) ** 2) / (jnp.maximum(jnp.sum(w), 1.0) * act_size)

        def fit(carry, k):
            policy, opt_state = carry
            value, grads = jax.value_and_grad(loss)(policy, jax.random.randint(k, (c.imitation_batch,), 0, obs.shape[0]))
            updates, opt_state = opt.update(grads, opt_state, policy)
            return (optax.apply_updates(policy, updates), opt_state), value

        policy = ts.params.policy
        (policy, _), losses = jax.lax.scan(fit, (policy, opt.init(policy)), jax.random.split(k_fit, c.imitation_steps))
        return ts.replace(params=ts.params.replace(policy=policy), normalizer=normalizer, key=key), losses

    def init(key: jax.Array, grip: Grip, physics: PhysicsParams | None = None) -> TrainState:
        """Networks, optimizer, the envs' staggered starts; with ``imitation_steps`` > 0 the
        policy is warm-started on the grip's drive (``imitate``) unless the drive is all zeros."""
        k_pol, k_val, k_env, k_state = jax.random.split(key, 4)
        params = ppo_losses.PPONetworkParams(policy=network.policy_network.init(k_pol),
                                             value=network.value_network.init(k_val))
        # Strong float32 leaves (Brax's std init is weakly typed): the state that comes out of
        # run_epochs then has the same avals as the one from init, so it never recompiles.
        params = jax.tree.map(lambda a: jax.lax.convert_element_type(a, jnp.float32), params)
        normalizer = running_statistics.init_state(specs.Array((obs_size,), jnp.float32))
        # Brax leaves std_eps weakly typed; strong here (and so in every state after) so a state
        # restored from disk (which cannot be weak) has the same avals and compiles nothing new.
        normalizer = normalizer.replace(std_eps=jax.lax.convert_element_type(normalizer.std_eps, jnp.float32))
        m = env.n_maneuvers
        first = v_reset(jax.random.split(k_env, m), grip, jnp.arange(m), physics)
        k_which, k_phase, k_physics = jax.random.split(k_env, 3)
        env_physics = draw_physics(k_physics, physics)
        which = local(jax.random.randint(k_which, (c.num_envs,), 0, m))
        env_state = jax.tree.map(lambda a: a[which], first)
        if c.stagger_starts:
            env_state = stagger(env_state, first, grip, k_phase, physics, env_physics)
        if c.normalize_observations:  # the first epoch's policy already sees normalized observations
            normalizer = running_statistics.update(normalizer, gathered(env_state.obs, 0), std_min_value=c.obs_std_min)
        ts = TrainState(params=params, opt_state=optimizer.init(params), normalizer=normalizer,
                        env_state=env_state, env_physics=env_physics, first_states=first, key=k_state,
                        env_steps=jnp.zeros((), jnp.float32), epoch=jnp.zeros((), jnp.int32),
                        lr_scale=jnp.ones((), jnp.float32))
        if c.imitation_steps > 0:
            # a grip without a drive ("ik" and "static" hand references) has nothing to imitate:
            # it keeps the initial policy and statistics (selected, so the program is the same)
            imitated = imitate(ts, grip, physics)[0]
            has_drive = jnp.any(grip.drive != 0)
            ts = jax.tree.map(lambda a, b: jnp.where(has_drive, a, b), imitated, ts)
        return ts

    def unroll(ts: TrainState, grip: Grip, params, key: jax.Array, physics):
        def one(carry, k):
            state, env_physics = carry
            k_act, k_reset, k_physics = jax.random.split(k, 3)
            logits = network.policy_network.apply(ts.normalizer, params.policy, state.obs)
            if data_axis is None:
                raw = dist.sample_no_postprocessing(logits, k_act)
            else:  # Brax's Gaussian sample (normal · scale + loc), its noise drawn for all envs
                loc, scale = logits
                raw = local(jax.random.normal(k_act, (c.num_envs,) + loc.shape[1:])) * scale + loc
            log_prob = dist.log_prob(logits, raw)
            nxt = v_step(state, raw, grip, physics, env_physics)
            transition = brax_types.Transition(
                observation=state.obs, action=raw, reward=nxt.reward, discount=1.0 - nxt.done,
                next_observation=nxt.obs,
                extras={"policy_extras": {"log_prob": log_prob, "raw_action": raw, "distribution_params": logits},
                        "state_extras": {"truncation": nxt.info["truncation"]}},
            )
            which = local(jax.random.randint(k_reset, (c.num_envs,), 0, env.n_maneuvers))
            fresh = jax.tree.map(lambda a: a[which], ts.first_states)
            done = nxt.done > 0
            state = jax.tree.map(lambda f, n: jnp.where(_lead(done, n), f, n), fresh, nxt)
            if randomize is not None:  # a new episode draws new physics
                env_physics = jax.tree.map(lambda f, o: jnp.where(_lead(done, o), f, o),
                                           draw_physics(k_physics, physics), env_physics)
            info = {"reward": nxt.reward, "done": nxt.done, "lost": nxt.metrics["lost"],
                    "r_hand": nxt.metrics["r_hand"], "r_chop": nxt.metrics["r_chop"],
                    "r_contact": nxt.metrics["r_contact"], "unstable": nxt.metrics["unstable"]}
            info |= {k: v for k, v in nxt.metrics.items() if k.startswith("reward/")}
            return (state, env_physics), (transition, info)

        (state, env_physics), (data, info) = jax.lax.scan(one, (ts.env_state, ts.env_physics),
                                                          jax.random.split(key, c.unroll_length))
        return state, env_physics, data, info  # data leaves: (T, num_envs, ...)

    def value_of(params, normalizer, obs):
        return network.value_network.apply(normalizer, params.value, obs)

    def targets(params, normalizer, data):
        """GAE(λ) advantages and TD(λ) returns (T, E), computed once per epoch with the value
        function before the update. (Brax's loss recomputes them in every minibatch with the
        current value net, so the regression target follows the net; here that fed back until
        the value loss grew from 4 to 1e10 within 12 epochs.)"""
        values = value_of(params, normalizer, data.observation)
        bootstrap = value_of(params, normalizer, data.next_observation[-1])
        truncation = data.extras["state_extras"]["truncation"]
        termination = (1.0 - data.discount) * (1.0 - truncation)
        returns, advantages = ppo_losses.compute_gae(
            truncation=truncation, termination=termination, rewards=data.reward * c.reward_scaling,
            values=values, bootstrap_value=bootstrap, lambda_=c.gae_lambda, discount=c.discount)
        return returns, advantages, 1.0 - truncation

    def minibatch_stats(mb):
        """(masked count, advantage mean, advantage std) of a whole minibatch."""
        adv, weight = mb["advantage"], mb["mask"]
        n = jnp.maximum(jnp.sum(weight), 1.0)
        mean = jnp.sum(adv * weight) / n
        std = jnp.sqrt(jnp.sum(weight * (adv - mean) ** 2) / n)
        return n, mean, std

    def loss_fn(params, normalizer, mb, stats):
        """PPO loss of the rows ``mb`` of a minibatch whose ``minibatch_stats`` are ``stats``
        (sums over the rows ÷ the whole minibatch's count: shards' losses add up to its loss)."""
        logits = network.policy_network.apply(normalizer, params.policy, mb["observation"])
        log_prob = dist.log_prob(logits, mb["raw_action"])
        ratio = jnp.exp(log_prob - mb["log_prob"])
        adv = mb["advantage"]
        weight = mb["mask"]
        n, mean, std = stats
        adv = (adv - mean) / (std + 1e-8)
        surrogate = jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - c.clip, 1 + c.clip) * adv)
        policy_loss = -jnp.sum(surrogate * weight) / n
        value = value_of(params, normalizer, mb["observation"])
        v_loss = 0.5 * c.vf_coefficient * jnp.sum(weight * (mb["return"] - value) ** 2) / n
        kl = jnp.sum(weight * (mb["log_prob"] - log_prob)) / n
        # the Gaussians share σ (scheduled, not learned): KL = Σ_j (μ_new − μ_old)² / (2σ²)
        mean_new, std = logits
        kl_gauss = jnp.sum(weight * jnp.sum((mean_new - mb["old_mean"]) ** 2 / (2.0 * std ** 2), axis=-1)) / n
        mean_sq = jnp.sum(weight * jnp.sum(mean_new ** 2, axis=-1)) / n  # E[Σ_j μ_j²], action units²
        return policy_loss + v_loss + c.mean_cost * mean_sq, {
            "policy_loss": policy_loss, "v_loss": v_loss, "kl_mean": kl,
            "kl_gauss": jax.lax.stop_gradient(kl_gauss), "mean_sq": jax.lax.stop_gradient(mean_sq)}

    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)
    n_samples = c.num_envs * c.unroll_length
    n_mb = n_samples // c.minibatch_size

    def epoch(ts: TrainState, grip: Grip, physics: PhysicsParams | None = None):
        key, k_unroll, k_sgd = jax.random.split(ts.key, 3)
        params = with_sigma(ts.params, sigma_at(ts.env_steps))
        env_state, env_physics, data, info = unroll(ts, grip, params, k_unroll, physics)
        # The update fits the policy that collected the data, under the statistics it saw; the
        # statistics take in this epoch's observations afterwards. (Updated first, the policy
        # changed before any step: its Gaussian KL to the behaviour policy was ~0.25 at a
        # learning rate of 1e-5, so a KL-adaptive step shrank to nothing.)
        normalizer = ts.normalizer
        returns, advantages, mask = targets(params, normalizer, data)
        # Truncated steps carry no target (their successor is not observed): masked out.
        flat = {"observation": data.observation, "raw_action": data.extras["policy_extras"]["raw_action"],
                "log_prob": data.extras["policy_extras"]["log_prob"], "advantage": advantages, "return": returns,
                "mask": mask, "old_mean": data.extras["policy_extras"]["distribution_params"][0]}
        flat = jax.tree.map(lambda a: a.reshape((n_samples,) + a.shape[2:]), gathered(flat, 1))

        def sgd_pass(carry, k):
            perm = jax.random.permutation(k, n_samples)
            shuffled = jax.tree.map(lambda a: a[perm].reshape((n_mb, c.minibatch_size) + a.shape[1:]), flat)

            def minibatch(carry, mb):
                params, opt_state, lr_scale = carry
                (_, metrics), grads = grad_fn(params, normalizer, minibatch_rows(mb), minibatch_stats(mb))
                grads, metrics = summed((grads, metrics))
                updates, opt_state = optimizer.update(grads, opt_state, params)
                # Adam's step is proportional to its learning rate: scaling the policy's update
                # is scaling its learning rate
                updates = updates.replace(policy=jax.tree.map(lambda u: u * lr_scale, updates.policy))
                metrics = {**metrics, "lr_scale": lr_scale}
                if c.kl_target is not None:  # not while the policy's learning rate is 0 (warm-up)
                    kl = metrics["kl_gauss"]
                    adapted = jnp.where(kl > 2.0 * c.kl_target, lr_scale / c.kl_adapt,
                                        jnp.where(kl < 0.5 * c.kl_target, lr_scale * c.kl_adapt, lr_scale))
                    lr_scale = jnp.where(ts.epoch >= c.policy_warmup_epochs,
                                         jnp.clip(adapted, c.lr_scale_min, c.lr_scale_max), lr_scale)
                return (optax.apply_updates(params, updates), opt_state, lr_scale), metrics

            return jax.lax.scan(minibatch, carry, shuffled)

        (params, opt_state, lr_scale), loss_metrics = jax.lax.scan(
            sgd_pass, (params, ts.opt_state, ts.lr_scale), jax.random.split(k_sgd, c.updates_per_epoch))
        if c.normalize_observations:
            normalizer = running_statistics.update(normalizer, gathered(data.observation, 1), std_min_value=c.obs_std_min)
        info = gathered(info, 1)
        steps = ts.env_steps + c.samples_per_epoch
        metrics = {k: jnp.mean(v) for k, v in info.items()}
        metrics |= {k: jnp.mean(loss_metrics[k]) for k in ("policy_loss", "v_loss", "kl_mean", "kl_gauss", "mean_sq")}
        # the KL-adaptive step moves within an epoch: the mean over its minibatches
        metrics |= {"lr_policy": c.lr_policy * jnp.mean(loss_metrics["lr_scale"])}
        metrics |= {"sigma": sigma_at(ts.env_steps), "env_steps": steps,
                    "episodes": jnp.sum(info["done"])}
        ts = ts.replace(params=params, opt_state=opt_state, normalizer=normalizer, env_state=env_state,
                        env_physics=env_physics, key=key, env_steps=steps, epoch=ts.epoch + 1,
                        lr_scale=lr_scale)
        return ts, metrics

    def run_epochs(ts: TrainState, grip: Grip, physics: PhysicsParams | None = None):
        return jax.lax.scan(lambda s, _: epoch(s, grip, physics), ts, None, length=c.epochs_per_call)

    def train(key: jax.Array, grip: Grip, physics: PhysicsParams | None = None):
        ts = init(key, grip, physics)
        ts, metrics = jax.lax.scan(lambda s, _: epoch(s, grip, physics), ts, None, length=c.num_epochs)
        return (ts.normalizer, ts.params), metrics

    def policy_mean(normalizer, params, obs):
        mean, _ = network.policy_network.apply(normalizer, params.policy, obs)
        return mean

    def evaluate(normalizer, params, grip: Grip, physics: PhysicsParams | None = None) -> EvalResult:
        m = env.n_maneuvers
        start = v_reset(jax.random.split(jax.random.key(0), m), grip, jnp.arange(m), physics)

        def one(carry, _):
            state, alive, total = carry
            action = policy_mean(normalizer, params, state.obs)
            nxt = v_step(state, action, grip, physics)
            reward = nxt.reward * alive
            terms = {k: nxt.metrics[k] * alive for k in ("r_hand", "r_chop", "r_contact")}
            alive_next = alive * (1.0 - nxt.done * (1.0 - nxt.info["truncation"]))
            qpos = getattr(nxt.pipeline_state, "qpos", nxt.pipeline_state)
            return (nxt, alive_next, total + reward), (qpos, alive, terms)

        (_, _, total), (qpos, alive, terms) = jax.lax.scan(
            one, (start, jnp.ones(m), jnp.zeros(m)), None, length=env.config.episode_steps)
        per = total / env.config.episode_steps
        survived = jnp.sum(alive, axis=0)
        terms = {k: jnp.sum(v, axis=0) / jnp.maximum(survived, 1.0) for k, v in terms.items()}
        return EvalResult(score=jnp.mean(per), per_maneuver=per, survived=survived, terms=terms,
                          qpos=jnp.swapaxes(qpos, 0, 1))

    return Trainer(config=c, network=network, init=init, imitate=imitate, run_epochs=run_epochs, train=train,
                   evaluate=evaluate, policy_mean=policy_mean)



class DataParallel(NamedTuple):
    """The trainer sharded over a layout's devices (``mjx_chop.distributed``): ``init`` and
    ``run_epochs`` take and return global arrays (envs split over the data axis, the rest
    replicated); ``trainer`` holds the per-shard functions (``evaluate`` and ``policy_mean``
    are whole, for host-side use on gathered parameters). With one shard they are the plain
    jitted trainer, bit for bit."""

    trainer: Trainer
    layout: Any
    init: Callable  # (key, grip, physics=None) -> TrainState
    run_epochs: Callable  # (state, grip, physics=None) -> (state, metrics)

    def to_host(self, ts: TrainState) -> TrainState:
        """The state's global value as numpy on every process (for checkpoints)."""
        from mjx_chop import distributed

        return distributed.to_host(ts)

    def from_host(self, ts: TrainState) -> TrainState:
        """A global state (e.g. loaded from a checkpoint of any layout) placed on this layout."""
        if self.layout.shards == 1:
            return ts
        from mjx_chop import distributed

        specs = _state_sharded_fields(ts)
        placed = {k: (distributed.sharded if k in specs else distributed.replicated)(getattr(ts, k), self.layout)
                  for k in TrainState.__dataclass_fields__}
        return TrainState(**placed)

    def replicate(self, tree: Any) -> Any:
        """Host or local values (the same on every process) as replicated global arrays."""
        if self.layout.shards == 1 or tree is None:
            return tree
        from mjx_chop import distributed

        return distributed.replicated(distributed.to_host(tree), self.layout)


def _state_sharded_fields(ts: TrainState) -> tuple[str, ...]:
    return ("env_state",) + (("env_physics",) if ts.env_physics is not None else ())


def data_parallel(env: TrackingEnv, config: PPOConfig, layout: Any, randomize: DomainRandomization | None = None,
                  sync: str = "gradients") -> DataParallel:
    """The trainer for ``layout`` (``mjx_chop.distributed.Layout``): ``config.num_envs`` is the
    global batch, split over ``layout.shards`` devices of all processes (see ``make_train`` for
    ``sync``)."""
    if layout.shards == 1:
        tr = make_train(env, config, randomize)
        return DataParallel(trainer=tr, layout=layout, init=jax.jit(tr.init), run_epochs=jax.jit(tr.run_epochs))
    from jax.sharding import PartitionSpec as P

    from mjx_chop.distributed import DATA_AXIS, compiled_in_step

    tr = make_train(env, config, randomize, DATA_AXIS, layout.shards, sync)
    rep, dat = P(), P(DATA_AXIS)
    state_spec = TrainState(params=rep, opt_state=rep, normalizer=rep, env_state=dat,
                            env_physics=dat if randomize is not None else None, first_states=rep, key=rep,
                            env_steps=rep, epoch=rep, lr_scale=rep)

    def mapped(fn, in_specs, out_specs, name):
        sharded_fn = jax.jit(jax.shard_map(fn, mesh=layout.mesh, in_specs=in_specs, out_specs=out_specs, check_vma=False))
        return compiled_in_step(sharded_fn, name, layout)

    init_with = mapped(tr.init, (rep, rep, rep), state_spec, "trainer init")
    init_without = mapped(lambda k, g: tr.init(k, g, None), (rep, rep), state_spec, "trainer init")
    run_with = mapped(tr.run_epochs, (state_spec, rep, rep), (state_spec, rep), "trainer epochs")
    run_without = mapped(lambda s, g: tr.run_epochs(s, g, None), (state_spec, rep), (state_spec, rep), "trainer epochs")
    out = DataParallel(trainer=tr, layout=layout, init=None, run_epochs=None)

    def init(key, grip, physics=None):
        if physics is None:
            return init_without(out.replicate(key), out.replicate(grip))
        return init_with(out.replicate(key), out.replicate(grip), out.replicate(physics))

    def run_epochs(ts, grip, physics=None):
        if physics is None:
            return run_without(ts, out.replicate(grip))
        return run_with(ts, out.replicate(grip), out.replicate(physics))

    return out._replace(init=init, run_epochs=run_epochs)
