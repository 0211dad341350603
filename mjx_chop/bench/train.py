"""Trainer throughput: PPO samples/s vs raw env steps/s of the tracking task, same batch, same run.

``mjx-chop bench-train [--impl c,jax]`` → ``experiments/results/bench_train.json``.
Raw env rates at batches 32–1024 and trainer rates at 64–1024, all measured in one process. The raw rate
steps the batched tracking env with Gaussian actions (σ = the trainer's initial σ) inside one jitted scan (no networks, no
updates); the trainer rate is whole PPO epochs (rollout with the policy + SGD) divided into the
samples they collect. Both after compile, on the standard style's IK grip at default x.
"""
from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp

from mjx_chop.control.ppo import cpu_budget, make_train
from mjx_chop.control.tracking import TrackingConfig, TrackingEnv
from mjx_chop.io import provenance, write_json
from mjx_chop.jobs.grips import default_grip


def standard_grip(env: TrackingEnv):
    """The standard style's grip at default x, with the IK's opening motion as hand reference
    (the benchmarks time and hold; the hand reference changes neither, and the IK one needs no
    search)."""
    return default_grip(env, "standard", hand_reference="ik")


def raw_rate(env: TrackingEnv, grip, num_envs: int, steps: int, sigma: float) -> tuple[float, float]:
    """(env steps/s after compile, compile s) of the batched env under zero-mean Gaussian actions
    of std ``sigma`` (the trainer's exploration: moving fingers cost the contact solver ~3× the
    time of a still hand, so zero actions would flatter the raw rate)."""
    v_reset = jax.vmap(env.reset, in_axes=(0, None, 0))
    v_step = jax.vmap(env.step, in_axes=(0, 0, None))

    def roll(states):
        def body(s, k):
            return v_step(s, sigma * jax.random.normal(k, (num_envs, env.action_size)), grip), None
        return jax.lax.scan(body, states, jax.random.split(jax.random.key(3), steps))[0]

    states = jax.jit(v_reset)(jax.random.split(jax.random.key(0), num_envs), grip,
                              jnp.arange(num_envs) % env.n_maneuvers)
    t = time.perf_counter()
    fn = jax.jit(roll).lower(states).compile()
    compile_s = time.perf_counter() - t
    jax.block_until_ready(fn(states))
    t = time.perf_counter()
    jax.block_until_ready(fn(states))
    return num_envs * steps / (time.perf_counter() - t), compile_s


def trainer_rate(env: TrackingEnv, grip, config, calls: int = 2) -> tuple[float, float]:
    """(samples/s after compile, compile s) of PPO epochs (rollout with the policy + SGD)."""
    tr = make_train(env, config)
    ts = jax.jit(tr.init)(jax.random.key(0), grip)
    t = time.perf_counter()
    fn = jax.jit(tr.run_epochs).lower(ts, grip).compile()
    compile_s = time.perf_counter() - t
    ts, _ = fn(ts, grip)
    jax.block_until_ready(ts)
    t = time.perf_counter()
    for _ in range(calls):
        ts, _ = fn(ts, grip)
    jax.block_until_ready(ts)
    c = tr.config
    return calls * c.epochs_per_call * c.samples_per_epoch / (time.perf_counter() - t), compile_s


RAW_BATCHES = (32, 256, 1024)
TRAINER_BATCHES = (64, 256, 1024)


def run(impls: str = "c", out: str | None = None, command: str = "") -> dict:
    """Raw env steps/s at ``RAW_BATCHES`` and trainer samples/s at ``TRAINER_BATCHES`` (the cpu
    budget's PPO with ``num_envs`` changed, minibatches scaled to keep 8 per pass), all in this
    process. Top level: the cpu budget's batch (``num_envs``), its trainer rate and
    ``trainer_over_best_raw`` = that rate ÷ the best raw rate of the run."""
    rows = []
    base = cpu_budget()
    origin = provenance(command, {"ppo": dataclasses.asdict(base)})
    top: dict = {}
    for impl in impls.split(","):
        env = TrackingEnv(TrackingConfig(impl=impl))
        grip = standard_grip(env)
        raw = {}
        for n in RAW_BATCHES:
            rate, comp = raw_rate(env, grip, n, base.unroll_length, base.sigma_start)
            raw[n] = rate
            rows.append({"impl": impl, "kind": "raw_env", "num_envs": n, "steps_per_s": rate, "compile_s": comp})
            print(f"{impl}: raw env batch {n:5d}: {rate:,.0f} steps/s (compile {comp:.1f} s)", flush=True)
        best = max(raw.values())
        for n in TRAINER_BATCHES:
            cfg = dataclasses.replace(base, num_envs=n, minibatch_size=n * base.unroll_length // 8, epochs_per_call=1)
            rate, comp = trainer_rate(env, grip, cfg)
            rows.append({"impl": impl, "kind": "trainer", "num_envs": n, "samples_per_s": rate, "compile_s": comp,
                         "over_best_raw": rate / best, "over_raw_same_batch": rate / raw[n] if n in raw else None})
            print(f"{impl}: trainer batch {n:5d}: {rate:,.0f} samples/s = {rate / best:.2f} × best raw "
                  f"(compile {comp:.1f} s)", flush=True)
            if n == base.num_envs and not top:
                top = {"impl": impl, "num_envs": n, "trainer_samples_per_s": rate,
                       "raw_env_steps_per_s_same_batch": raw.get(n), "best_raw_env_steps_per_s": best,
                       "best_raw_num_envs": max(raw, key=raw.get), "trainer_over_best_raw": rate / best}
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
