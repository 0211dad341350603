"""Trainer throughput: PPO samples/s vs raw env steps/s of the tracking task, same batch, same run.

``mjx-chop bench-train [--impl c,jax]`` → ``experiments/results/bench_train.json``.
Raw env rates at batches 32–1024 and trainer rates at 64–1024, all measured in one process, in
interleaved rounds (median per program). The raw rate
steps the batched tracking env with Gaussian actions (σ = the trainer's initial σ) inside one jitted scan (no networks, no
updates); the trainer rate is whole PPO epochs (rollout with the policy + SGD) divided into the
samples they collect. Both after compile, on the standard style's IK grip at default x.
"""
from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.control.ppo import cpu_budget, make_train
from mjx_chop.control.tracking import TrackingConfig, TrackingEnv
from mjx_chop.errors import ConfigError
from mjx_chop.io import provenance, write_json
from mjx_chop.jobs.grips import default_grip


def standard_grip(env: TrackingEnv):
    """The standard style's grip at default x, with the IK's opening motion as hand reference
    (the benchmarks time and hold; the hand reference changes neither, and the IK one needs no
    search)."""
    return default_grip(env, "standard", hand_reference="ik")


class Timed:
    """One compiled program and its carried input: ``call()`` runs it once, blocking, and returns
    the seconds it took; ``work`` is the env steps (or samples) one call makes."""

    def __init__(self, fn, carry, work: int, compile_s: float, step=None):
        self.fn, self.carry, self.work, self.compile_s = fn, carry, work, compile_s
        self._step = step or (lambda fn, carry: fn(carry))
        self.seconds: list[float] = []

    def call(self) -> float:
        t = time.perf_counter()
        self.carry = jax.block_until_ready(self._step(self.fn, self.carry))
        self.seconds.append(time.perf_counter() - t)
        return self.seconds[-1]

    @property
    def rate(self) -> float:
        """Work per second of the median timed call."""
        return self.work / float(np.median(self.seconds))


def raw_program(env: TrackingEnv, grip, num_envs: int, steps: int, sigma: float) -> Timed:
    """The batched env stepped ``steps`` times under zero-mean Gaussian actions of std ``sigma``
    (the trainer's exploration: moving fingers cost the contact solver ~3× the time of a still
    hand, so zero actions would flatter the raw rate); compiled and run once (warm-up)."""
    v_reset = jax.vmap(env.reset, in_axes=(0, None, 0))
    v_step = jax.vmap(env.step, in_axes=(0, 0, None))

    def roll(states, key):
        def body(s, k):
            return v_step(s, sigma * jax.random.normal(k, (num_envs, env.action_size)), grip), None
        key, sub = jax.random.split(key)
        return jax.lax.scan(body, states, jax.random.split(sub, steps))[0], key

    states = jax.jit(v_reset)(jax.random.split(jax.random.key(0), num_envs), grip,
                              jnp.arange(num_envs) % env.n_maneuvers)
    carry = (states, jax.random.key(3))
    t = time.perf_counter()
    fn = jax.jit(roll).lower(*carry).compile()
    timed = Timed(fn, carry, num_envs * steps, time.perf_counter() - t, step=lambda fn, c: fn(*c))
    timed.call()
    timed.seconds.clear()
    return timed


def trainer_program(env: TrackingEnv, grip, config) -> Timed:
    """PPO epochs (rollout with the policy + SGD) of ``config``, one jitted call of
    ``epochs_per_call`` epochs; compiled and run once (warm-up)."""
    tr = make_train(env, config)
    ts = jax.jit(tr.init)(jax.random.key(0), grip)
    t = time.perf_counter()
    fn = jax.jit(tr.run_epochs).lower(ts, grip).compile()
    c = tr.config
    timed = Timed(fn, ts, c.epochs_per_call * c.samples_per_epoch, time.perf_counter() - t,
                  step=lambda fn, ts: fn(ts, grip)[0])
    timed.call()
    timed.seconds.clear()
    return timed


RAW_BATCHES = (32, 256, 1024)
TRAINER_BATCHES = (64, 256, 1024)


def run(impls: str = "c", out: str | None = None, command: str = "", rounds: int = 3) -> dict:
    """Raw env steps/s at ``RAW_BATCHES`` and trainer samples/s at ``TRAINER_BATCHES`` (the cpu
    budget's PPO with ``num_envs`` changed, minibatches scaled to keep 8 per pass), all in this
    process. Every program is compiled and warmed up first, then timed once per round, the rounds
    interleaving all programs, and each rate is taken at its median round: a machine that drifts
    (±30 % here) slows raw and trainer programs alike instead of whichever ran in the slow
    minutes. Top level: the cpu budget's batch (``num_envs``), its trainer rate and
    ``trainer_over_best_raw`` = that rate ÷ the best raw rate of the run."""
    if rounds < 1:
        raise ConfigError(f"rounds={rounds} must be ≥ 1")
    rows = []
    base = cpu_budget()
    origin = provenance(command, {"ppo": dataclasses.asdict(base), "rounds": rounds})
    top: dict = {}
    for impl in impls.split(","):
        env = TrackingEnv(TrackingConfig(impl=impl))
        grip = standard_grip(env)
        raw = {n: raw_program(env, grip, n, base.unroll_length, base.sigma_start) for n in RAW_BATCHES}
        trainers = {n: trainer_program(env, grip, dataclasses.replace(
            base, num_envs=n, minibatch_size=n * base.unroll_length // 8, epochs_per_call=1)) for n in TRAINER_BATCHES}
        print(f"{impl}: compiled {len(raw)} raw and {len(trainers)} trainer programs; timing {rounds} rounds", flush=True)
        for r in range(rounds):
            for timed in (*raw.values(), *trainers.values()):
                timed.call()
            print(f"{impl}: round {r + 1}/{rounds}: raw " + " / ".join(f"{t.work / t.seconds[-1]:,.0f}" for t in raw.values())
                  + " env steps/s, trainer " + " / ".join(f"{t.work / t.seconds[-1]:,.0f}" for t in trainers.values())
                  + " samples/s", flush=True)
        best = max(t.rate for t in raw.values())
        for n, t in raw.items():
            rows.append({"impl": impl, "kind": "raw_env", "num_envs": n, "steps_per_s": t.rate, "compile_s": t.compile_s,
                         "round_steps_per_s": [t.work / s for s in t.seconds]})
            print(f"{impl}: raw env batch {n:5d}: {t.rate:,.0f} steps/s (median of {rounds}; compile {t.compile_s:.1f} s)")
        for n, t in trainers.items():
            same = raw[n].rate if n in raw else None
            rows.append({"impl": impl, "kind": "trainer", "num_envs": n, "samples_per_s": t.rate, "compile_s": t.compile_s,
                         "over_best_raw": t.rate / best, "over_raw_same_batch": t.rate / same if same else None,
                         "round_samples_per_s": [t.work / s for s in t.seconds]})
            print(f"{impl}: trainer batch {n:5d}: {t.rate:,.0f} samples/s = {t.rate / best:.2f} × best raw "
                  f"(median of {rounds}; compile {t.compile_s:.1f} s)", flush=True)
            if n == base.num_envs and not top:
                top = {"impl": impl, "num_envs": n, "trainer_samples_per_s": t.rate,
                       "raw_env_steps_per_s_same_batch": same, "best_raw_env_steps_per_s": best,
                       "best_raw_num_envs": max(raw, key=lambda m: raw[m].rate), "trainer_over_best_raw": t.rate / best,
                       "rounds": rounds}
    # For context, the scene bench-sim times (full standard scene, keyframe grip, no noslip,
    # uniform actions): the tracking scene's noslip and contact load make its steps dearer.
    from mjx_chop.bench.sim import backend_rate
    from mjx_chop.sim.env import ChopsticksEnv, EnvConfig

    sim_row = backend_rate(ChopsticksEnv(EnvConfig(impl="c")), base.num_envs, base.unroll_length)
    print(f"c: bench-sim scene batch {base.num_envs}: {sim_row['env_steps_per_s']:,.0f} env steps/s", flush=True)
    result = {**top, "rows": rows, "bench_sim_scene": sim_row, "device": jax.devices()[0].device_kind,
              "provenance": origin}
    if out:
        write_json(result, out)
    return result
