"""`make bench-plan`: planner latency per query after compile (p50/p95), compile time, the stage
breakdown, and the ratio to the numpy/scipy planner on the same queries, in one run."""
from __future__ import annotations

import time

import jax
import numpy as np

from mjx_chop.bench.plan_numpy import plan_numpy
from mjx_chop.io import provenance, write_json
from mjx_chop.planner.plan import BUDGETS, STATUS, Planner, make_query
from mjx_chop.planner.run import random_queries, stage_latency, start_state
from mjx_chop.planner.tasks import generate


OBSTACLE_RADIUS = 0.015  # m
# batched planning of the relocation task distribution (128 per call: 204–218 plans/s vs 186–200 at
# 64 and 165–199 at 256, grid line search, 512 queries); 512 queries time three calls after the
# compiling one (the one timed call of 256 queries gave 70 plans/s at 84e0556 where 512 gave
# 161–194 on the same VM at 880b9aa)
TASK_QUERIES, TASK_CHUNK = 512, 128


def obstacle_beside(xy, tgt) -> list[float]:
    """Another object (a sphere resting on the table) 3 cm beside the midpoint of the move."""
    a, b = np.asarray(xy), np.asarray(tgt)
    d = b - a
    side = np.array([-d[1], d[0]]) / max(float(np.linalg.norm(d)), 1e-9)
    mid = 0.5 * (a + b) + 0.03 * side
    return [float(mid[0]), float(mid[1]), OBSTACLE_RADIUS]


def run(n_queries: int, out: str, budget: str = "fast", n_baseline: int = 5, repeat: int = 5) -> dict:
    planner = Planner.from_shipped(BUDGETS[budget])
    stick_pos, stick_quat, arm_q = start_state(planner)
    key = jax.random.key(123)
    queries = [make_query(s, xy, yaw, tgt, stick_pos, stick_quat, arm_q,
                          obstacle_centres=[obstacle_beside(xy, tgt)], obstacle_radii=[OBSTACLE_RADIUS])
               for s, xy, yaw, tgt in random_queries(key, n_queries)]
    t = time.perf_counter()
    jax.block_until_ready(planner.plan_jitted(planner.params, queries[0], key))
    compile_s = time.perf_counter() - t  # cold: the CLI leaves the persistent cache off for this benchmark
    latencies, statuses, lengths = [], [], []
    for i, q in enumerate(queries):
        k = jax.random.fold_in(key, i)
        times = []
        for _ in range(repeat):
            t = time.perf_counter()
            res = jax.block_until_ready(planner.plan_jitted(planner.params, q, k))
            times.append(time.perf_counter() - t)
        latencies.append(float(np.median(times)))
        statuses.append(STATUS[int(res.status)])
        lengths.append(np.asarray(res.path_length).tolist())
    ms = 1e3 * np.asarray(latencies)
    stages = [stage_latency(planner, q, jax.random.fold_in(key, i), False, repeat=3)
              for i, q in enumerate(queries[: min(5, n_queries)])]
    stage_p50 = {name: float(np.median([s[name]["p50_ms"] for s in stages])) for name in stages[0]}
    stage_compile = {name: float(np.median([s[name]["first_call_ms"] for s in stages[:1]])) / 1e3 for name in stages[0]}
    # The baseline runs the queries that the jitted planner planned fully (an early "unreachable"
    # would make the numpy side look cheap).
    ok_idx = [i for i, st in enumerate(statuses) if st == "ok"][:n_baseline]
    base_ms, base = [], []
    for i in ok_idx:
        t = time.perf_counter()
        base.append(plan_numpy(planner, queries[i], seed=i))
        base_ms.append(1e3 * (time.perf_counter() - t))
    jax_same = ms[ok_idx]
    # Queries from the relocation task distribution (planner/tasks.py), planned in batches
    tasks = generate(planner, TASK_QUERIES, seed=0, chunk=TASK_CHUNK)
    report = {
        "device": str(jax.devices()[0]), "budget": budget, "queries": n_queries,
        "planned_share": tasks["planned_share"], "batched_plans_per_s": tasks["plans_per_s"],
        "task_distribution": {"queries": TASK_QUERIES, "chunk": TASK_CHUNK, "status_counts": tasks["status_counts"],
                              "first_call_s": tasks["first_call_s"], "compiles": tasks["compiles"],
                              "single_query_plans_per_s": float(1e3 / np.median(ms))},
        "compile_s": compile_s, "plan_p50_ms": float(np.median(ms)), "plan_p95_ms": float(np.percentile(ms, 95)),
        "stage_p50_ms": stage_p50, "stage_compile_s": stage_compile,
        "compiles_for_all_queries": int(planner.plan_jitted._cache_size()),
        "status_counts": {s: statuses.count(s) for s in sorted(set(statuses))},
        "numpy_scipy": {"query_indices": ok_idx, "p50_ms": float(np.median(base_ms)),
                        "jax_p50_ms_same_queries": float(np.median(jax_same)),
                        "statuses": [b["status"] for b in base],
                        "path_lengths_m": [b["lengths"] for b in base],
                        "jax_path_lengths_m": [lengths[i] for i in ok_idx]},
        "ratio_numpy_over_jax_p50": float(np.median(base_ms) / np.median(jax_same)),
    }
    write_json({**report, "provenance": provenance(config={"budget": budget, "queries": n_queries})}, out)
    print(f"planner ({budget}) on {report['device']}: compile {compile_s:.1f} s; per query p50 {report['plan_p50_ms']:.1f}"
          f" ms, p95 {report['plan_p95_ms']:.1f} ms over {n_queries} queries ({report['compiles_for_all_queries']}"
          f" compile); statuses {report['status_counts']}")
    print("stages p50 ms (each jitted alone): " + ", ".join(f"{k} {v:.1f}" for k, v in stage_p50.items()))
    print(f"task distribution: {100 * tasks['planned_share']:.1f} % of {TASK_QUERIES} queries plan "
          f"({tasks['status_counts']}); batched {tasks['plans_per_s']:.0f} plans/s at {TASK_CHUNK} per call")
    print(f"numpy/scipy planner on {len(ok_idx)} fully planned queries: p50 {report['numpy_scipy']['p50_ms']:.0f} ms "
          f"→ jitted planner is {report['ratio_numpy_over_jax_p50']:.0f}× faster; written to {out}")
    return report
