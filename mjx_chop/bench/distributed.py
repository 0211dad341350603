"""Data-parallel PPO over processes vs one process, same global batch, measured in one run.

``mjx-chop bench-distributed [--processes 2]`` → ``experiments/results/bench_distributed.json``.
The tracking trainer (standard style's IK grip at default x, the cpu budget's batch: 256 envs ×
32 steps, minibatches of 1024) runs the same epochs twice from the same key: once as one process
with every core on the native backend's threads, once as N processes on 127.0.0.1 with the cores
split between them (``mjx_chop.distributed.launch_local``), each stepping 256 / N envs, gradients
and observation statistics reduced over gloo. Reported: samples/s of both (after compile, the
first call excluded), their ratio, and whether the N-process run followed the same learning
curve (per-epoch training reward and the final parameters within ``TOLERANCE``).

The worker side (``--worker OUT``) is what each process runs; the coordinator writes OUT (npz).
"""
from __future__ import annotations

import dataclasses
import os
import tempfile
import time
from typing import Any

import jax
import numpy as np

from mjx_chop import distributed
from mjx_chop.control.ppo import PPOConfig, cpu_budget, data_parallel
from mjx_chop.control.tracking import TrackingConfig, TrackingEnv
from mjx_chop.errors import ConfigError
from mjx_chop.io import atomic_write_bytes, provenance, write_json

# Relative tolerance of "the same learning curve": the shards sum the gradient in another order
# and run the policy on their own rows, so float rounding differs (~1e-7), and contact physics
# amplifies it over epochs; measured differences are reported next to it.
TOLERANCE = 1e-3


def bench_config(tiny: bool = False) -> tuple[PPOConfig, TrackingConfig]:
    """The benchmark's PPO and task: the cpu budget's batch on the full standard scene, or (tests)
    the suite's tiny trainer on its shortened task."""
    if tiny:
        ppo = PPOConfig(num_envs=4, unroll_length=16, num_epochs=2, epochs_per_call=1, minibatch_size=32,
                        updates_per_epoch=1, hidden=(32, 32), lr_policy=3e-4, lr_value=1e-3, sigma_start=0.05,
                        sigma_end=0.01, sigma_decay_steps=128)
        return ppo, TrackingConfig(impl="c", episode_steps=20)
    return cpu_budget(epochs_per_call=2, num_epochs=6, imitation_steps=0), TrackingConfig(impl="c")


def train(ppo: PPOConfig, tracking: TrackingConfig, seed: int = 0) -> dict[str, Any]:
    """Train ``ppo.num_epochs`` epochs in this process's layout; every process returns the same
    record: per-epoch metrics, the final parameters (host arrays) and samples/s of the calls after
    the first (compile) one."""
    from mjx_chop.bench.train import standard_grip

    lay = distributed.initialize()
    env = TrackingEnv(tracking)
    grip = standard_grip(env)
    dp = data_parallel(env, ppo, lay)
    ts = dp.init(jax.random.key(seed), grip)
    rewards, timed_s, timed_samples = [], 0.0, 0
    for call in range(ppo.num_epochs // ppo.epochs_per_call):
        t = time.perf_counter()
        ts, metrics = dp.run_epochs(ts, grip)
        metrics = distributed.to_host(metrics)
        if call:
            timed_s += time.perf_counter() - t
            timed_samples += ppo.samples_per_epoch * ppo.epochs_per_call
        rewards += [float(r) for r in metrics["reward"]]
    host = dp.to_host(ts)
    return {"reward_per_epoch": np.asarray(rewards), "samples_per_s": timed_samples / timed_s if timed_s else 0.0,
            "params": [np.asarray(a) for a in jax.tree.leaves(host.params)],
            "processes": lay.num_processes, "shards": lay.shards,
            "threads_per_process": int(os.environ.get("MJX_CHOP_THREADS", os.cpu_count() or 1))}


def save_record(path: str, rec: dict[str, Any]) -> None:
    import io

    buf = io.BytesIO()
    np.savez(buf, reward_per_epoch=rec["reward_per_epoch"], samples_per_s=rec["samples_per_s"],
             processes=rec["processes"], shards=rec["shards"], threads_per_process=rec["threads_per_process"],
             **{f"param_{i}": a for i, a in enumerate(rec["params"])})
    atomic_write_bytes(path, buf.getvalue())


def load_record(path: str) -> dict[str, Any]:
    with np.load(path, allow_pickle=False) as z:
        n = sum(1 for k in z.files if k.startswith("param_"))
        return {"reward_per_epoch": z["reward_per_epoch"], "samples_per_s": float(z["samples_per_s"]),
                "processes": int(z["processes"]), "shards": int(z["shards"]),
                "threads_per_process": int(z["threads_per_process"]), "params": [z[f"param_{i}"] for i in range(n)]}


def worker(out: str, tiny: bool = False, seed: int = 0) -> None:
    """One process's part (``mjx-chop bench-distributed --worker OUT``); the coordinator writes OUT."""
    ppo, tracking = bench_config(tiny)
    rec = train(ppo, tracking, seed)
    if distributed.layout().is_coordinator:
        save_record(out, rec)
    distributed.barrier("bench-distributed done")


def compare(single: dict[str, Any], multi: dict[str, Any]) -> dict[str, float | bool]:
    """Largest relative differences of the training rewards and the parameters; same_result when
    both are within TOLERANCE."""
    r1, r2 = single["reward_per_epoch"], multi["reward_per_epoch"]
    reward_diff = float(np.max(np.abs(r1 - r2) / np.maximum(np.abs(r1), 1e-6))) if len(r1) == len(r2) else np.inf
    param_diff = max(float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(a))), 1e-6))
                     for a, b in zip(single["params"], multi["params"]))
    return {"max_rel_reward_diff": reward_diff, "max_rel_param_diff": param_diff,
            "same_result": bool(reward_diff <= TOLERANCE and param_diff <= TOLERANCE)}


def run(processes: int = 2, out: str | None = "experiments/results/bench_distributed.json", tiny: bool = False,
        command: str = "", timeout_s: float = 1800) -> dict[str, Any]:
    """One process × every core, then ``processes`` × (cores ÷ processes), same config and key."""
    if processes < 2:
        raise ConfigError(f"--processes={processes} must be ≥ 2 for the comparison")
    ppo, tracking = bench_config(tiny)
    if ppo.num_envs % processes or ppo.minibatch_size % processes:
        raise ConfigError(f"--processes={processes} does not divide the batch ({ppo.num_envs} envs, minibatches of "
                          f"{ppo.minibatch_size}); choose a divisor")
    origin = provenance(command, {"ppo": dataclasses.asdict(ppo), "tracking": tracking.to_dict(),
                                  "processes": processes, "tiny": tiny})
    cores = os.cpu_count() or 1
    argv = ["bench-distributed", "--worker"]
    with tempfile.TemporaryDirectory() as tmp:
        recs = {}
        for n, threads in ((1, cores), (processes, max(1, cores // processes))):
            path = os.path.join(tmp, f"p{n}.npz")
            print(f"{n} process(es) × {threads} thread(s) ...", flush=True)
            status = distributed.launch_local(argv + [path] + (["--tiny"] if tiny else []), n, threads, timeout_s)
            if status:
                raise ConfigError(f"the {n}-process run failed (exit status {status})")
            recs[n] = load_record(path)
    single, multi = recs[1], recs[processes]
    result = {"processes": processes, "samples_per_s": multi["samples_per_s"],
              "single_process_samples_per_s": single["samples_per_s"],
              "ratio": multi["samples_per_s"] / single["samples_per_s"],
              **compare(single, multi), "tolerance": TOLERANCE,
              "threads_per_process": multi["threads_per_process"], "single_process_threads": single["threads_per_process"],
              "num_envs": ppo.num_envs, "epochs": ppo.num_epochs, "timed_epochs": ppo.num_epochs - ppo.epochs_per_call,
              "reward_per_epoch": {"single": single["reward_per_epoch"].tolist(), "multi": multi["reward_per_epoch"].tolist()},
              "provenance": origin}
    print(f"{processes} processes: {result['samples_per_s']:,.0f} samples/s vs one process "
          f"{result['single_process_samples_per_s']:,.0f} (ratio {result['ratio']:.2f}); same result: "
          f"{result['same_result']} (rewards within {result['max_rel_reward_diff']:.1e}, parameters "
          f"{result['max_rel_param_diff']:.1e})", flush=True)
    if out:
        write_json(result, out)
    return result
