"""Simulation benchmark: env-steps/s per backend and batch size vs native MuJoCo rollout.

All numbers come from one process on one scene. Throughput is reported both as env steps/s
(one env step = ``n_substeps`` physics steps at 100 Hz control) and as physics steps/s, the
unit of the native reference, so ``ratio_to_native`` = backend physics steps/s at its best
batch ÷ native ``mujoco.rollout`` physics steps/s on all threads.
"""
from __future__ import annotations

import os
import time
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from mjx_chop.io import provenance, write_json
from mjx_chop.scene import SceneConfig
from mjx_chop.sim.backends import batch_model
from mjx_chop.sim.env import ChopsticksEnv, EnvConfig


def native_rollout_rate(model: mujoco.MjModel, qpos0: np.ndarray, ctrl0: np.ndarray, nthread: int,
                        nbatch: int = 64, nstep: int = 400, seed: int = 0) -> float:
    """Physics steps/s of ``mujoco.rollout`` on ``nthread`` threads (random PD targets near ctrl0),
    on the model the native backend's batches run (``batch_model``: same Jacobian option)."""
    model = batch_model(model)
    rng = np.random.default_rng(seed)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    d = mujoco.MjData(model)
    d.qpos[:] = qpos0
    state0 = np.zeros(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, d, state0, spec)
    state = np.tile(state0, (nbatch, 1))
    control = ctrl0 + 0.05 * rng.uniform(-1, 1, (nbatch, nstep, model.nu))
    datas = [mujoco.MjData(model) for _ in range(nthread)]
    with mj_rollout.Rollout(nthread=nthread) as r:
        r.rollout(model, datas, state, control[:, :10], nstep=10)  # warm up threads
        t = time.perf_counter()
        r.rollout(model, datas, state, control, nstep=nstep)
        dt = time.perf_counter() - t
    return nbatch * nstep / dt


def random_rollout(env: ChopsticksEnv, batch: int, n_ctrl_steps: int, action_scale: float = 0.1):
    """``rollout(states, key) -> (states, (reward, done))``: ``n_ctrl_steps`` vmapped steps with
    uniform random actions in ±``action_scale``; rewards and dones have shape (n_ctrl_steps, batch)."""

    def rollout(states, key):
        def body(s, k):
            a = action_scale * jax.random.uniform(k, (batch, env.action_size), minval=-1, maxval=1)
            s = jax.vmap(env.step)(s, a)
            return s, (s.reward, s.done)

        return jax.lax.scan(body, states, jax.random.split(key, n_ctrl_steps))

    return jax.jit(rollout)


def backend_rate(env: ChopsticksEnv, batch: int, n_ctrl_steps: int, seed: int = 0) -> dict[str, float]:
    """Env steps/s of ``jit(vmap(step))`` scanned over ``n_ctrl_steps``; compile time separately;
    the timed rollout's mean reward and share of envs done at its end."""
    keys = jax.random.split(jax.random.key(seed), batch)
    states = jax.jit(jax.vmap(env.reset))(keys)
    t = time.perf_counter()
    compiled = random_rollout(env, batch, n_ctrl_steps).lower(states, jax.random.key(1)).compile()
    compile_s = time.perf_counter() - t
    out, _ = compiled(states, jax.random.key(2))
    jax.block_until_ready(out)  # first run (thread pools, caches)
    t = time.perf_counter()
    out, (rewards, dones) = compiled(out, jax.random.key(3))
    jax.block_until_ready(out)
    run_s = time.perf_counter() - t
    env_sps = batch * n_ctrl_steps / run_s
    return {
        "batch": batch,
        "env_steps_per_s": env_sps,
        "physics_steps_per_s": env_sps * env.config.scene.n_substeps,
        "compile_s": compile_s,
        "finite": bool(np.all(np.isfinite(np.asarray(out.physics.qpos)))),
        "mean_reward": float(jnp.mean(rewards)),
        "done_frac": float(jnp.mean(dones[-1])),
    }


def compile_times(env: ChopsticksEnv) -> dict[str, float]:
    """Cold compile (s) of one jitted env step and of a 100-step scan, batch 1, no cache."""
    state = env.reset(jax.random.key(0))
    a = jnp.zeros(env.action_size)
    t = time.perf_counter()
    jax.jit(env.step).lower(state, a).compile()
    one = time.perf_counter() - t

    def scan(s):
        return jax.lax.scan(lambda s, _: (env.step(s, a), None), s, None, length=100)[0]

    t = time.perf_counter()
    jax.jit(scan).lower(state).compile()
    hundred = time.perf_counter() - t
    return {"step_compile_s": one, "scan100_compile_s": hundred}


def run(impls: Sequence[str] = ("c", "jax"), batches: dict[str, Sequence[int]] | None = None,
        n_ctrl_steps: int = 20, scene: SceneConfig = SceneConfig(), out: str | None = None,
        log=print) -> dict:
    """Run the benchmark; returns and optionally writes the JSON result."""
    origin = provenance(config={"impls": list(impls), "batches": batches, "n_ctrl_steps": n_ctrl_steps,
                                "scene": scene.to_dict()})
    batches = batches or {"c": (1, 16, 64, 256, 1024), "jax": (1, 16, 64, 256), "warp": (1, 256, 1024, 4096)}
    result: dict = {"scene": scene.morphology, "n_substeps": scene.n_substeps, "sim_dt": scene.sim_dt,
                    "device": jax.devices()[0].device_kind, "cpu_count": os.cpu_count(), "backends": {}}
    env0 = ChopsticksEnv(EnvConfig(scene=scene, impl="c"))
    m = env0.mj_model
    key = m.key("grip")
    native = {}
    for nthread in sorted({1, os.cpu_count() or 1}):
        native[f"{nthread}_thread"] = native_rollout_rate(m, key.qpos, key.ctrl, nthread)
    best_native = max(native.values())
    result["native_physics_steps_per_s"] = native
    log("native mujoco.rollout: " + ", ".join(f"{k}: {v:,.0f} physics steps/s" for k, v in native.items()))
    log(f"{'impl':>5} {'batch':>6} {'env steps/s':>12} {'phys steps/s':>13} {'compile s':>10}")
    for impl in impls:
        env = env0 if impl == "c" else ChopsticksEnv(EnvConfig(scene=scene, impl=impl))
        rows = []
        for b in batches.get(impl, (1, 64)):
            try:
                row = backend_rate(env, b, n_ctrl_steps)
            except (MemoryError, RuntimeError) as e:  # XLA raises RuntimeError on OOM
                log(f"{impl:>5} {b:>6} failed: {type(e).__name__}: {str(e)[:80]}")
                break
            rows.append(row)
            log(f"{impl:>5} {b:>6} {row['env_steps_per_s']:>12,.0f} {row['physics_steps_per_s']:>13,.0f} {row['compile_s']:>10.1f}")
        best = max(rows, key=lambda r: r["env_steps_per_s"])
        result["backends"][impl] = {
            "best_batch": best["batch"],
            "steps_per_s": best["env_steps_per_s"],
            "physics_steps_per_s": best["physics_steps_per_s"],
            "compile_s": best["compile_s"],
            "ratio_to_native": best["physics_steps_per_s"] / best_native,
            "rows": rows,
        }
    if "jax" in impls:
        env = ChopsticksEnv(EnvConfig(scene=scene, impl="jax"))
        result["jax_cold_compile"] = compile_times(env)
        log("jax cold compile: one env step {step_compile_s:.1f} s, 100-step scan {scan100_compile_s:.1f} s".format(
            **result["jax_cold_compile"]))
    for impl, r in result["backends"].items():
        log(f"ratio {impl} / native ({max(native, key=native.get)}): {r['ratio_to_native']:.3f} at batch {r['best_batch']}")
    if out:
        write_json({**result, "provenance": origin}, out)
    return result
