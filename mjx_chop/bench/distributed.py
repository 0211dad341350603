"""Data-parallel PPO over processes vs one process, same global batch, measured in one run.

``mjx-chop bench-distributed [--processes 2]`` → ``experiments/results/bench_distributed.json``.
The tracking trainer (standard style's IK grip at default x, the cpu budget's batch: 256 envs ×
32 steps, minibatches of 1024, 10 epochs) runs the same epochs from the same key: as one process
with every core on the native backend's threads, and as N processes on 127.0.0.1, each pinned
to its share of the cores, once per ``sync`` mode; the layouts alternate over two rounds (``mjx_chop.distributed.launch_local``), each stepping 256 / N envs, gradients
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
from mjx_chop.control.ppo import SYNC_MODES, PPOConfig, cpu_budget, data_parallel
from mjx_chop.control.tracking import TrackingConfig, TrackingEnv
from mjx_chop.errors import ConfigError
from mjx_chop.io import atomic_write_bytes, provenance, write_json

# Bounds of "the same learning curve" (see ``compare``). The runs differ by float rounding only:
# the policy runs on a shard's rows (other matrix shapes round differently, ~1e-7) and, with
# sync "gradients", the minibatch gradient is summed in another order; contact physics and the
# KL-adaptive step's thresholds amplify that over epochs (measured, cpu-budget batch: 1e-6 in
# the first epoch's reward, 3e-3 by epoch 6, 3e-2 by epoch 10). A wrong shard slice (two shards
# drawing the same noise) moves the first epoch's reward by far more than 1e-4. How far the
# rounding goes depends on the CPU: the suite's tiny trainer (2 × 2 envs vs 1 × 4) gave 1.1e-6
# on an Intel Xeon and 2.3e-5 on an AMD EPYC; another seed differs by > 1e-3.
TOLERANCE = {"first_epoch_rel_reward_diff": 1e-4, "first_call_param_ratio": 0.05, "max_rel_reward_diff": 0.05}
# MJX (impl 'jax'/'warp') is looser: its constraint solver iterates to a tolerance in a
# while_loop, and under vmap every env iterates until the slowest of its batch has converged, so
# an env's physics depends on which envs share its batch (measured, one process, tiny task: the
# same 2 envs stepped in a batch of 4 vs of 2 differ by 2.9e-3 in their first step's reward;
# two processes × 2 envs vs one × 4: first epoch's reward 4.5e-4 apart, parameters 0.086 of
# their change after one epoch).
MJX_TOLERANCE = {"first_epoch_rel_reward_diff": 5e-3, "first_call_param_ratio": 0.3, "max_rel_reward_diff": 0.05}


def tolerance(impl: str) -> dict[str, float]:
    """The bounds of ``compare`` for a backend: bit-level for native MuJoCo, MJX's for MJX."""
    return TOLERANCE if impl == "c" else MJX_TOLERANCE


def bench_config(tiny: bool = False, impl: str = "c") -> tuple[PPOConfig, TrackingConfig]:
    """The benchmark's PPO and task: the cpu budget's batch on the full standard scene, or (tests)
    the suite's tiny trainer on its shortened task; on ``impl`` (MJX: the scene without noslip,
    which MJX refuses)."""
    tracking = TrackingConfig(impl="c", episode_steps=20) if tiny else TrackingConfig(impl="c")
    if impl != "c":
        tracking = dataclasses.replace(tracking, impl=impl, scene=dataclasses.replace(tracking.scene, noslip_iterations=0))
    if tiny:
        ppo = PPOConfig(num_envs=4, unroll_length=16, num_epochs=2, epochs_per_call=1, minibatch_size=32,
                        updates_per_epoch=1, hidden=(32, 32), lr_policy=3e-4, lr_value=1e-3, sigma_start=0.05,
                        sigma_end=0.01, sigma_decay_steps=128)
        return ppo, tracking
    return cpu_budget(epochs_per_call=2, num_epochs=10, imitation_steps=0), tracking


def train(ppo: PPOConfig, tracking: TrackingConfig, seed: int = 0, sync: str = "gradients") -> dict[str, Any]:
    """Train ``ppo.num_epochs`` epochs in this process's layout; every process returns the same
    record: per-epoch metrics, the initial and final parameters (host arrays) and samples/s of
    the calls after the first (compile) one."""
    from mjx_chop.bench.train import standard_grip

    lay = distributed.initialize()
    env = TrackingEnv(tracking)
    grip = standard_grip(env)
    dp = data_parallel(env, ppo, lay, sync=sync)
    ts = dp.init(jax.random.key(seed), grip)
    initial = [np.asarray(a) for a in jax.tree.leaves(dp.to_host(ts).params)]
    rewards, timed_s, timed_samples = [], 0.0, 0
    for call in range(ppo.num_epochs // ppo.epochs_per_call):
        t = time.perf_counter()
        ts, metrics = dp.run_epochs(ts, grip)
        metrics = distributed.to_host(metrics)
        if call:
            timed_s += time.perf_counter() - t
            timed_samples += ppo.samples_per_epoch * ppo.epochs_per_call
        rewards += [float(r) for r in metrics["reward"]]
        if not call:
            first_call = [np.asarray(a) for a in jax.tree.leaves(dp.to_host(ts).params)]
    host = dp.to_host(ts)
    return {"reward_per_epoch": np.asarray(rewards), "samples_per_s": timed_samples / timed_s if timed_s else 0.0,
            "params": [np.asarray(a) for a in jax.tree.leaves(host.params)], "initial_params": initial, "first_call_params": first_call,
            "processes": lay.num_processes, "shards": lay.shards,
            "threads_per_process": int(os.environ.get("MJX_CHOP_THREADS", os.cpu_count() or 1))}


def save_record(path: str, rec: dict[str, Any]) -> None:
    import io

    buf = io.BytesIO()
    np.savez(buf, reward_per_epoch=rec["reward_per_epoch"], samples_per_s=rec["samples_per_s"],
             processes=rec["processes"], shards=rec["shards"], threads_per_process=rec["threads_per_process"],
             **{f"param_{i}": a for i, a in enumerate(rec["params"])},
             **{f"initial_{i}": a for i, a in enumerate(rec["initial_params"])},
             **{f"first_call_{i}": a for i, a in enumerate(rec["first_call_params"])})
    atomic_write_bytes(path, buf.getvalue())


def load_record(path: str) -> dict[str, Any]:
    with np.load(path, allow_pickle=False) as z:
        n = sum(1 for k in z.files if k.startswith("param_"))
        return {"reward_per_epoch": z["reward_per_epoch"], "samples_per_s": float(z["samples_per_s"]),
                "processes": int(z["processes"]), "shards": int(z["shards"]),
                "threads_per_process": int(z["threads_per_process"]), "params": [z[f"param_{i}"] for i in range(n)],
                "initial_params": [z[f"initial_{i}"] for i in range(n)],
                "first_call_params": [z[f"first_call_{i}"] for i in range(n)]}


def worker(out: str, tiny: bool = False, seed: int = 0, sync: str = "gradients", impl: str = "c") -> None:
    """One process's part (``mjx-chop bench-distributed --worker OUT``); the coordinator writes OUT."""
    ppo, tracking = bench_config(tiny, impl)
    rec = train(ppo, tracking, seed, sync)
    if distributed.layout().is_coordinator:
        save_record(out, rec)
    distributed.barrier("bench-distributed done")


def _distance_ratio(a: list[np.ndarray], b: list[np.ndarray], start: list[np.ndarray]) -> float:
    """‖a − b‖ ÷ ‖a − start‖ over all parameter arrays."""
    diff = np.sqrt(sum(float(np.sum((x - y) ** 2)) for x, y in zip(a, b)))
    moved = np.sqrt(sum(float(np.sum((x - x0) ** 2)) for x, x0 in zip(a, start)))
    return diff / max(moved, 1e-12)


def compare(single: dict[str, Any], multi: dict[str, Any], bounds: dict[str, float] = TOLERANCE) -> dict[str, float | bool]:
    """How far two runs from the same key and parameters are apart:

    * ``first_epoch_rel_reward_diff`` — the first epoch's training reward (same parameters, so
      only rounding: the policy and the env's vector code run on other row counts);
    * ``first_call_param_ratio`` — after the first call (``epochs_per_call`` updates),
      ‖θ_single − θ_multi‖ ÷ ‖θ_single − θ_0‖: the runs' distance as a share of how far
      training moved the parameters;
    * ``max_rel_reward_diff`` — the largest relative difference of any epoch's training reward;
    * ``final_param_ratio`` — the parameter distance ratio at the end (reported, not bounded:
      rounding compounds through contact physics and the KL-adaptive step's thresholds, as it
      would between any two float orders).

    ``same_result``: same start and the bounded three within ``bounds`` (``tolerance(impl)``)."""
    r1, r2 = single["reward_per_epoch"], multi["reward_per_epoch"]
    if len(r1) != len(r2):
        return {k: np.inf for k in bounds} | {"final_param_ratio": np.inf, "same_start": False, "same_result": False}
    rel = np.abs(r1 - r2) / np.maximum(np.abs(r1), 1e-6)
    same_start = all(np.array_equal(a, b) for a, b in zip(single["initial_params"], multi["initial_params"]))
    out = {"first_epoch_rel_reward_diff": float(rel[0]),
           "first_call_param_ratio": _distance_ratio(single["first_call_params"], multi["first_call_params"],
                                                     single["initial_params"]),
           "max_rel_reward_diff": float(np.max(rel)),
           "final_param_ratio": _distance_ratio(single["params"], multi["params"], single["initial_params"]),
           "same_start": same_start}
    out["same_result"] = bool(same_start and all(out[k] <= bounds[k] for k in bounds))
    return out


def run(processes: int = 2, out: str | None = "experiments/results/bench_distributed.json", tiny: bool = False,
        command: str = "", timeout_s: float = 1800, rounds: int = 2, impl: str = "c") -> dict[str, Any]:
    """One process × every core, then ``processes`` × (cores ÷ processes), same config and key,
    on backend ``impl`` (MJX: each process on its first local device)."""
    if processes < 2:
        raise ConfigError(f"--compare={processes} must be ≥ 2 (processes of the multi-process run)")
    bounds = tolerance(impl)
    ppo, tracking = bench_config(tiny, impl)
    if ppo.num_envs % processes or ppo.minibatch_size % processes:
        raise ConfigError(f"--compare={processes} does not divide the batch ({ppo.num_envs} envs, minibatches of "
                          f"{ppo.minibatch_size}); choose a divisor")
    origin = provenance(command, {"ppo": dataclasses.asdict(ppo), "tracking": tracking.to_dict(),
                                  "processes": processes, "tiny": tiny, "impl": impl})
    cores = os.cpu_count() or 1
    argv = ["bench-distributed", "--impl", impl, "--worker"]
    # The machine's speed drifts (±30 % here), so the runs alternate: ``rounds`` × (one process,
    # then N processes per sync mode), and one more one-process run at the end; every rate is the
    # mean over its runs.
    plan = [("single", 1, cores, SYNC_MODES[0])] + [(sync, processes, max(1, cores // processes), sync)
                                                    for sync in SYNC_MODES]
    runs = plan * rounds + plan[:1]
    with tempfile.TemporaryDirectory() as tmp:
        recs: dict[str, list[dict[str, Any]]] = {}
        for i, (name, n, threads, sync) in enumerate(runs):
            path = os.path.join(tmp, f"{i}.npz")
            print(f"[{i + 1}/{len(runs)}] {n} process(es) × {threads} thread(s){f', sync {sync}' if n > 1 else ''} ...",
                  flush=True)
            status = distributed.launch_local(argv + [path, "--sync", sync] + (["--tiny"] if tiny else []), n, threads,
                                              timeout_s)
            if status:
                raise ConfigError(f"the {n}-process run failed (exit status {status})")
            recs.setdefault(name, []).append(load_record(path))
    for name, rs in recs.items():
        if any(compare(rs[0], r, bounds)["first_epoch_rel_reward_diff"] != 0 for r in rs[1:]):
            raise ConfigError(f"two runs of the same layout ({name}) differ: the trainer is not deterministic here")
    rates = {name: [r["samples_per_s"] for r in rs] for name, rs in recs.items()}
    single = dict(recs["single"][0], samples_per_s=float(np.mean(rates["single"])))
    multi = dict(recs[SYNC_MODES[0]][0], samples_per_s=float(np.mean(rates[SYNC_MODES[0]])))
    single_rates = rates["single"]
    others = {sync: {"samples_per_s": float(np.mean(rates[sync])), "runs_samples_per_s": rates[sync],
                     "ratio": float(np.mean(rates[sync])) / single["samples_per_s"], **compare(single, recs[sync][0], bounds),
                     "reward_per_epoch": recs[sync][0]["reward_per_epoch"].tolist()} for sync in SYNC_MODES}
    result = {"processes": processes, "samples_per_s": multi["samples_per_s"],
              "single_process_samples_per_s": single["samples_per_s"], "single_process_runs_samples_per_s": single_rates,
              "runs_samples_per_s": rates[SYNC_MODES[0]], "rounds": rounds, "pinned_cores": distributed.core_groups(processes) is not None,
              "ratio": multi["samples_per_s"] / single["samples_per_s"],
              **compare(single, multi, bounds), "tolerance": bounds, "impl": impl, "sync": SYNC_MODES[0], "by_sync": others,
              "threads_per_process": multi["threads_per_process"], "single_process_threads": single["threads_per_process"],
              "num_envs": ppo.num_envs, "epochs": ppo.num_epochs, "timed_epochs": ppo.num_epochs - ppo.epochs_per_call,
              "reward_per_epoch": {"single": single["reward_per_epoch"].tolist(), "multi": multi["reward_per_epoch"].tolist()},
              "provenance": origin}
    print(f"{processes} processes: {result['samples_per_s']:,.0f} samples/s vs one process "
          f"{result['single_process_samples_per_s']:,.0f} (ratio {result['ratio']:.2f}); same result: "
          f"{result['same_result']} (first epoch's reward within {result['first_epoch_rel_reward_diff']:.1e}, every "
          f"epoch's {result['max_rel_reward_diff']:.1e}; parameters apart {result['first_call_param_ratio']:.3f} of "
          f"their change after the first call, {result['final_param_ratio']:.2f} at the end)", flush=True)
    if out:
        write_json(result, out)
    return result
