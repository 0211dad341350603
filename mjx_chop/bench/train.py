"""Trainer throughput: PPO samples/s vs raw env steps/s of the tracking task, same batch, same run.

``mjx-chop bench-train [--impl c,jax]`` → ``experiments/results/bench_train.json``. The raw rate
steps the batched tracking env with Gaussian actions (σ = the trainer's initial σ) inside one jitted scan (no networks, no
updates); the trainer rate is whole PPO epochs (rollout with the policy + SGD) divided into the
samples they collect. Both after compile, on the standard style's IK grip at default x.
"""
from __future__ import annotations

import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.control.ppo import cpu_budget, make_train
from mjx_chop.control.tracking import TrackingConfig, TrackingEnv, make_grip
from mjx_chop.grip.ik import GripIK
from mjx_chop.grip.pose import solve_styles
from mjx_chop.grip.styles import parse_style


def standard_grip(env: TrackingEnv):
    ik = GripIK(env.mj_model, env.info)
    style = parse_style("standard")
    r = jax.tree.map(lambda a: a[0], solve_styles(ik, [style]))
    x = ik.default_x(style)
    pts = np.asarray(ik.contact_points(jnp.asarray(x, jnp.float32), r.theta, ik.style_arrays(style)))
    return make_grip(env, style, np.asarray(r.q), pts)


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


def trainer_rate(env: TrackingEnv, grip, calls: int = 2) -> tuple[float, float]:
    """(samples/s after compile, compile s) of PPO epochs at the cpu budget's shapes."""
    tr = make_train(env, cpu_budget())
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


def run(impls: str = "c", out: str | None = None) -> dict:
    rows = []
    for impl in impls.split(","):
        env = TrackingEnv(TrackingConfig(impl=impl))
        grip = standard_grip(env)
        n = cpu_budget().num_envs
        raw, raw_compile = raw_rate(env, grip, n, cpu_budget().unroll_length, cpu_budget().sigma_start)
        train, train_compile = trainer_rate(env, grip)
        row = {"impl": impl, "num_envs": n, "raw_env_steps_per_s": raw, "trainer_samples_per_s": train,
               "ratio": train / raw, "raw_compile_s": raw_compile, "trainer_compile_s": train_compile,
               "device": jax.devices()[0].device_kind}
        rows.append(row)
        print(f"{impl}: raw env {raw:,.0f} steps/s, trainer {train:,.0f} samples/s, ratio {train / raw:.2f} "
              f"(batch {n}; compile {raw_compile:.1f} s / {train_compile:.1f} s)")
    result = {"rows": rows, "cpu_count": os.cpu_count()}
    if out:
        os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
        with open(out, "w") as f:
            json.dump(result, f, indent=2)
    return result
