"""`mjx-chop plan`: plan one relocation, a throw, or a sequence of relocations; latency
breakdown; npz/JSON per plan; a rendered playback strip (and optionally a GIF)."""
from __future__ import annotations

import os
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.errors import ConfigError, unknown
from mjx_chop.planner.grasp import KINDS, ObjectShape, make_shape, sample_shapes
from mjx_chop.planner.plan import BUDGETS, STATUS, STATUS_CODE, Planner, PlanQuery, PlanResult, make_query, validate_query
from mjx_chop.rotations import mat_to_quat

# Random objects and targets are drawn from this part of the table (m), which the arm reaches
# for most grasps from the keyframe side.
OBJECT_REGION = ((0.02, 0.14), (-0.06, 0.08))
TARGET_REGION = ((-0.04, 0.1), (-0.04, 0.1))


def start_state(planner: Planner) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Lower-stick centre, quaternion and arm angles at the scene's keyframe arm pose."""
    from mjx_chop.planner import arm_ik
    from mjx_chop.scene.keyframe import ARM_KEYFRAME

    q0 = jnp.asarray(ARM_KEYFRAME, jnp.float32)
    palm_pos, palm_rot = arm_ik.forward(q0)
    pos = palm_pos + palm_rot @ jnp.asarray(planner.frame.pos)
    return pos, mat_to_quat(palm_rot @ jnp.asarray(planner.frame.rot)), q0


def timed(fn, *args, repeat: int = 20, **kwargs) -> tuple[Any, dict[str, float]]:
    """Result of ``fn`` and its wall-time statistics (ms) over ``repeat`` calls after a first one."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args, **kwargs))
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args, **kwargs))
        times.append(time.perf_counter() - t)
    ms = 1e3 * np.asarray(times)
    return out, {"first_call_ms": 1e3 * first, "p50_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95))}


def stage_latency(planner: Planner, query: PlanQuery, key: jax.Array, throw: bool,
                  repeat: int = 20) -> dict[str, dict[str, float]]:
    """p50/p95 (ms) of the three stages, each jitted alone (compile = its first call)."""
    fns = planner.stage_functions()
    sel, t_grasp = timed(fns["grasp"], planner.params, query, throw=throw, repeat=repeat)
    paths, t_paths = timed(fns["paths"], sel, query, key, repeat=repeat)
    _, t_traj = timed(fns["trajectory"], sel, paths, query, throw=throw, repeat=repeat)
    return {"grasp_selection": t_grasp, "paths": t_paths, "trajectory_and_arm_ik": t_traj}


def parse_vec(text: str | None, n: int, name: str) -> tuple[float, ...] | None:
    if text is None:
        return None
    try:
        v = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise ConfigError(f"--{name} {text!r}: expected {n} comma-separated numbers") from None
    if len(v) != n or not np.all(np.isfinite(v)):
        raise ConfigError(f"--{name} {text!r}: expected {n} finite comma-separated numbers")
    return v


def random_queries(key: jax.Array, n: int) -> list[tuple[ObjectShape, tuple[float, float], float, tuple[float, float]]]:
    k_shape, k_pos, k_yaw, k_tgt = jax.random.split(key, 4)
    shapes = sample_shapes(k_shape, n)
    lo = np.array([OBJECT_REGION[0][0], OBJECT_REGION[1][0]])
    hi = np.array([OBJECT_REGION[0][1], OBJECT_REGION[1][1]])
    pos = lo + np.asarray(jax.random.uniform(k_pos, (n, 2))) * (hi - lo)
    lo_t = np.array([TARGET_REGION[0][0], TARGET_REGION[1][0]])
    hi_t = np.array([TARGET_REGION[0][1], TARGET_REGION[1][1]])
    tgt = lo_t + np.asarray(jax.random.uniform(k_tgt, (n, 2))) * (hi_t - lo_t)
    yaw = np.asarray(jax.random.uniform(k_yaw, (n,), minval=-0.5 * np.pi, maxval=0.5 * np.pi))
    out = []
    for i in range(n):
        shape = ObjectShape(shapes.kind[i], shapes.sizes[i])
        out.append((shape, (float(pos[i, 0]), float(pos[i, 1])), float(yaw[i]), (float(tgt[i, 0]), float(tgt[i, 1]))))
    return out


def run_plan(*, object_type: str | None, sizes: tuple[float, ...] | None, at: tuple[float, float] | None,
             yaw: float, target: tuple[float, float] | None, target_z: float | None, throw: bool, sequence: int,
             budget: str, seed: int, out_dir: str, render: bool = True, gif: bool = False,
             repeat: int = 20, breakdown: bool = True) -> list[dict]:
    """Plan and report; returns one summary dict per plan."""
    if budget not in BUDGETS:
        raise unknown("planner budget", budget, BUDGETS)
    if sequence < 1:
        raise ConfigError(f"--sequence {sequence}: must be ≥ 1")
    key = jax.random.key(seed)
    given = object_type is not None or at is not None or target is not None
    if given:
        if object_type is None or sizes is None or at is None or target is None:
            raise ConfigError("a given query needs --object, --sizes, --at and --target (or none of them for random)")
        if object_type not in KINDS:
            raise unknown("object type", object_type, KINDS)
        queries = [(make_shape(object_type, sizes), at, yaw, target)] * sequence
    else:
        queries = random_queries(key, sequence)
    t0 = time.perf_counter()
    planner = Planner.from_shipped(BUDGETS[budget])
    setup_s = time.perf_counter() - t0
    stick_pos, stick_quat, arm_q = start_state(planner)
    phi = 0.0
    summaries = []
    for i, (shape, xy, obj_yaw, tgt) in enumerate(queries):
        query = make_query(shape, xy, obj_yaw, tgt, stick_pos, stick_quat, arm_q, stick_phi=phi, target_z=target_z)
        qkey = jax.random.fold_in(key, i)
        validate_query(query, throw)
        result, total = timed(planner.plan_jitted, planner.params, query, qkey, throw=throw, repeat=repeat)
        stages = stage_latency(planner, query, qkey, throw, repeat=max(repeat // 2, 3)) if breakdown else {}
        latency = {"plan_p50_ms": total["p50_ms"], "plan_p95_ms": total["p95_ms"],
                   "first_call_s_incl_compile": total["first_call_ms"] / 1e3,
                   **{f"{k}_p50_ms": v["p50_ms"] for k, v in stages.items()}}
        summaries.append(_report(i, result, query, planner, throw, budget, latency, out_dir, render, gif))
        if int(result.status) == STATUS_CODE["ok"]:  # the next plan starts where this one ended
            n = int(result.trajectory.n_steps) - 1
            stick_pos = result.trajectory.stick_pos[n, 1]
            stick_quat = result.trajectory.stick_quat[n, 1]
            arm_q = result.trajectory.arm_q[n]
            phi = float(result.trajectory.phi[n])
    print(f"planner setup (weights, geometry) {setup_s:.1f} s; results in {out_dir}/")
    return summaries


def _report(i: int, result: PlanResult, query: PlanQuery, planner: Planner, throw: bool, budget: str,
            latency: dict[str, float], out_dir: str, render: bool, gif: bool) -> dict:
    from mjx_chop.planner.output import PlanRenderer, render_plan, save_plan, trajectory_arrays

    status = STATUS[int(result.status)]
    kind = KINDS[int(query.shape.kind)]
    sizes = np.asarray(query.shape.sizes)[: {"sphere": 1, "capsule": 2, "box": 3}[kind]]
    stem = os.path.join(out_dir, f"plan_{i:02d}")
    save_plan(stem, result, query, planner.config, throw, latency)
    d = np.asarray(result.durations)
    obj, tgt = np.asarray(query.object_pos), np.asarray(query.target_pos)
    print(f"[{i}] {kind} {', '.join(f'{1000 * v:.1f}' for v in sizes)} mm at ({obj[0]:.3f}, {obj[1]:.3f}) m, "
          f"yaw {float(query.object_yaw):.2f} → ({tgt[0]:.3f}, {tgt[1]:.3f}, {tgt[2]:.3f}) m"
          f"{' (throw)' if throw else ''}: {status}")
    print(f"    phases s: approach {d[0]:.2f}, grasp {d[1]:.2f}, relocate {d[2]:.2f}, throw {d[3]:.2f}, "
          f"release {d[4]:.2f}; {int(result.trajectory.n_steps)} steps at 100 Hz; chosen candidate "
          f"{int(result.chosen)} (bin {int(result.candidate_bins[int(result.chosen)])})")
    stages = (f"stages p50: grasp {latency['grasp_selection_p50_ms']:.1f}, paths {latency['paths_p50_ms']:.1f}, "
              f"trajectory+arm IK {latency['trajectory_and_arm_ik_p50_ms']:.1f} ms; "
              if "paths_p50_ms" in latency else "")
    print(f"    latency ({budget}): plan p50 {latency['plan_p50_ms']:.1f} ms, p95 {latency['plan_p95_ms']:.1f} ms; "
          f"{stages}first call (compile) {latency['first_call_s_incl_compile']:.1f} s")
    pictures: list[str] = []
    if render and status == "ok":
        traj = trajectory_arrays(result)
        markers = (tuple(np.asarray(query.target_pos).tolist()),)
        centres = np.asarray(query.obstacles.centres)
        radii = np.asarray(query.obstacles.radii)
        renderer = PlanRenderer(kind, tuple(float(s) for s in sizes), markers=markers + tuple(map(tuple, centres)),
                                marker_radii=(0.006,) + tuple(radii.tolist()))
        pictures = render_plan(traj, renderer, stem + ".png", stem + ".gif" if gif else None)
        print(f"    pictures: {', '.join(pictures)}")
    return {"index": i, "status": status, "latency": latency, "files": [stem + ".npz", stem + ".json", *pictures]}

