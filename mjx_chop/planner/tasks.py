"""Relocation tasks in batches: random objects, starts and goals drawn from a task distribution
and planned by one jitted, vmapped planner call (paper §7: random objects from the shape table,
random start and goal on the table).

A batch of B queries is planned by ``plan_batch`` (the planner's ``_plan_impl`` vmapped over
queries and keys); batches of the same size reuse one compile. ``generate`` plans ``n`` queries
in fixed-size chunks and keeps the plans whose status is ``ok``; ``save_tasks`` writes their 100 Hz
references (arm q, both sticks' poses, φ, object pose and velocity, phase, tip contact) as one
``.npz`` (stacked, padded to the planner's fixed length, with ``n_steps``) and a JSON index.
"""
from __future__ import annotations

import dataclasses
import functools
import os
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.errors import ConfigError
from mjx_chop.io import provenance, write_json
from mjx_chop.planner import arm_ik
from mjx_chop.planner.grasp import KINDS, ObjectShape, make_shape, rest_height, sample_shapes
from mjx_chop.planner.plan import STATUS, STATUS_CODE, Planner, PlanQuery, PlanResult, Trajectory
from mjx_chop.planner.run import start_state
from mjx_chop.planner.trajectory import Obstacles
from mjx_chop.rotations import mat_to_quat
from mjx_chop.scene.builder import TABLE_XY


@dataclasses.dataclass(frozen=True)
class TaskDistribution:
    """Where objects start and go (world x, y in m, table top z = 0) and how they lie.

    Objects rest in their canonical pose with a yaw uniform in ``yaw_range`` (rad); starts and
    goals are uniform in their rectangles, at least ``min_move`` m apart (resampled otherwise)."""

    # Chosen by measurement (512 queries, no other objects; `mjx-chop plan`'s regions planned 84 %):
    # objects beyond x = 0.10 m ended "no reachable grasp" in 41 % of queries; goals with x or y
    # below −0.02 m most often "target unreachable". Here 92.4 % plan; shrinking further, to x ∈
    # [0.03, 0.085], y ∈ [−0.04, 0.06] and goals in [0, 0.09]², gave only 94.5 %: the remaining
    # failures are spread over the regions (the planner's candidates, not the distribution).
    object_region: tuple[tuple[float, float], tuple[float, float]] = ((0.02, 0.10), (-0.06, 0.08))
    target_region: tuple[tuple[float, float], tuple[float, float]] = ((-0.02, 0.1), (-0.02, 0.1))
    yaw_range: tuple[float, float] = (-0.5 * np.pi, 0.5 * np.pi)
    min_move: float = 0.03
    # One object for every task (type, sizes in m as in the shape table), e.g. the one a compiled
    # relocation scene holds; None → shapes drawn from the paper's shape table.
    object: tuple[str, tuple[float, ...]] | None = None

    def validate(self) -> None:
        (tx0, tx1), (ty0, ty1) = TABLE_XY
        for name in ("object_region", "target_region"):
            (x0, x1), (y0, y1) = getattr(self, name)
            if not (tx0 <= x0 < x1 <= tx1 and ty0 <= y0 < y1 <= ty1):
                raise ConfigError(f"{name}={getattr(self, name)} is not a rectangle on the table; allowed: "
                                  f"x within [{tx0}, {tx1}], y within [{ty0}, {ty1}] m, low < high")
        if self.object is not None:
            from mjx_chop.scene.config import ObjectSpec

            ObjectSpec(type=self.object[0], sizes=tuple(self.object[1])).validate()
        if not self.yaw_range[0] <= self.yaw_range[1] or not self.min_move >= 0:
            raise ConfigError(f"yaw_range={self.yaw_range} must be ordered and min_move={self.min_move} ≥ 0")


# Throws (paper §7.2.2): goals beyond the arm's reach, behind and to the left of the shoulder's
# side of the table (the planner's throw test lands at (−0.2, 0.3)).
THROW_DISTRIBUTION = TaskDistribution(target_region=((-0.3, -0.1), (0.2, 0.4)))


def _uniform(key: jax.Array, n: int, region) -> jax.Array:
    lo = jnp.array([region[0][0], region[1][0]], jnp.float32)
    hi = jnp.array([region[0][1], region[1][1]], jnp.float32)
    return lo + jax.random.uniform(key, (n, 2)) * (hi - lo)


def sample_queries(key: jax.Array, n: int, start: tuple[jax.Array, jax.Array, jax.Array],
                   dist: TaskDistribution = TaskDistribution()) -> PlanQuery:
    """n queries (leading axis n) from ``dist``, all starting from ``start`` = (lower-stick centre
    (3,) m, its quaternion (4,), arm angles (7,) rad), sticks closed, no other objects."""
    k_shape, k_pos, k_yaw, k_tgt, k_retry = jax.random.split(key, 5)
    if dist.object is None:
        shapes = sample_shapes(k_shape, n)
    else:
        one = make_shape(dist.object[0], tuple(dist.object[1]))
        shapes = jax.tree.map(lambda a: jnp.broadcast_to(a, (n,) + jnp.shape(a)), one)
    pos, tgt = _uniform(k_pos, n, dist.object_region), _uniform(k_tgt, n, dist.target_region)
    for k in jax.random.split(k_retry, 8):  # resample goals too close to their start
        close = jnp.linalg.norm(tgt - pos, axis=-1) < dist.min_move
        tgt = jnp.where(close[:, None], _uniform(k, n, dist.target_region), tgt)
    yaw = jax.random.uniform(k_yaw, (n,), minval=dist.yaw_range[0], maxval=dist.yaw_range[1])
    h = rest_height(shapes)
    stick_pos, stick_quat, arm_q = (jnp.broadcast_to(jnp.asarray(a, jnp.float32), (n,) + jnp.shape(a)) for a in start)
    return PlanQuery(shape=shapes, object_pos=jnp.concatenate([pos, h[:, None]], axis=-1), object_yaw=yaw,
                     target_pos=jnp.concatenate([tgt, h[:, None]], axis=-1), stick_pos=stick_pos,
                     stick_quat=stick_quat, stick_phi=jnp.zeros(n), arm_q=arm_q,
                     obstacles=Obstacles(jnp.zeros(n), jnp.zeros((n, 0, 3)), jnp.zeros((n, 0))))


def targets_away(key: jax.Array, object_xy: jax.Array, dist: TaskDistribution = TaskDistribution()) -> jax.Array:
    """(N, 2) m: goals uniform in ``dist.target_region``, at least ``dist.min_move`` from each
    object's current x, y (N, 2) (resampled, as ``sample_queries``)."""
    n = object_xy.shape[0]
    k0, k_retry = jax.random.split(key)
    tgt = _uniform(k0, n, dist.target_region)
    for k in jax.random.split(k_retry, 8):
        close = jnp.linalg.norm(tgt - object_xy, axis=-1) < dist.min_move
        tgt = jnp.where(close[:, None], _uniform(k, n, dist.target_region), tgt)
    return tgt


def sequence_queries(planner: Planner, shape: ObjectShape, object_xy: jax.Array, object_yaw: jax.Array,
                     target_xy: jax.Array, arm_q: jax.Array, stick_phi: jax.Array) -> PlanQuery:
    """Queries (leading N) for the next relocation of a sequence, from where the previous one
    left things: the object resting at ``object_xy`` (N, 2) m with yaw ``object_yaw`` (N,) rad,
    the goal ``target_xy`` (N, 2) m (both at the object's resting height), the arm at ``arm_q``
    (N, 7) rad with the lower stick where the grip frame puts it (so the planned arm starts where
    the arm is), the sticks opened ``stick_phi`` (N,) rad; no other objects."""
    n = object_xy.shape[0]
    palm_pos, palm_rot = jax.vmap(arm_ik.forward)(jnp.asarray(arm_q, jnp.float32))
    stick_pos = palm_pos + palm_rot @ jnp.asarray(planner.frame.pos)
    stick_quat = mat_to_quat(palm_rot @ jnp.asarray(planner.frame.rot))
    shapes = jax.tree.map(lambda a: jnp.broadcast_to(a, (n,) + jnp.shape(a)), shape)
    h = rest_height(shapes)
    return PlanQuery(shape=shapes, object_pos=jnp.concatenate([object_xy, h[:, None]], axis=-1),
                     object_yaw=jnp.asarray(object_yaw, jnp.float32),
                     target_pos=jnp.concatenate([target_xy, h[:, None]], axis=-1), stick_pos=stick_pos,
                     stick_quat=stick_quat, stick_phi=jnp.asarray(stick_phi, jnp.float32),
                     arm_q=jnp.asarray(arm_q, jnp.float32),
                     obstacles=Obstacles(jnp.zeros(n), jnp.zeros((n, 0, 3)), jnp.zeros((n, 0))))


def plan_batch(planner: Planner, throw: bool = False):
    """The planner vmapped over (queries, keys), jitted once per planner and ``throw``: (params,
    queries (B), keys (B)) → PlanResult (B). Every batch of the same size reuses its compile."""
    if not hasattr(planner, "_plan_batch"):
        planner._plan_batch = {}
    if throw not in planner._plan_batch:
        planner._plan_batch[throw] = jax.jit(jax.vmap(functools.partial(planner._plan_impl, throw=throw),
                                                      in_axes=(None, 0, 0)))
    return planner._plan_batch[throw]


def _take(tree: Any, idx: np.ndarray) -> Any:
    return jax.tree.map(lambda a: np.asarray(a)[idx], tree)


def generate(planner: Planner, n: int, seed: int = 0, dist: TaskDistribution = TaskDistribution(),
             chunk: int = 64, progress: bool = False, throw: bool = False) -> dict[str, Any]:
    """Plan ``n`` queries from ``dist`` in chunks of ``chunk`` (the last one padded, so every call
    has the same shape). Returns the queries and results (numpy, leading n), the status counts,
    the planned share and the planning rate after the first (compiling) chunk."""
    dist.validate()
    if n < 1 or chunk < 1:
        raise ConfigError(f"n={n} and chunk={chunk} must be ≥ 1")
    key = jax.random.key(seed)
    queries = sample_queries(jax.random.fold_in(key, 0), n, start_state(planner), dist)
    keys = jax.random.split(jax.random.fold_in(key, 1), n)
    fn = plan_batch(planner, throw)
    results, times = [], []
    for lo in range(0, n, chunk):
        idx = np.minimum(np.arange(lo, lo + chunk), n - 1)
        t = time.perf_counter()
        res = jax.block_until_ready(fn(planner.params, jax.tree.map(lambda a: a[idx], queries), keys[idx]))
        times.append(time.perf_counter() - t)
        results.append(_take(res, slice(0, min(chunk, n - lo))))
        if progress:
            print(f"planned {min(lo + chunk, n)}/{n} queries ({chunk / times[-1]:.0f} plans/s)", flush=True)
    result = jax.tree.map(lambda *a: np.concatenate(a), *results)
    status = np.asarray(result.status)
    timed = times[1:] or times  # the first call compiles
    rate = chunk * len(timed) / sum(timed)
    return {"queries": jax.tree.map(np.asarray, queries), "results": result,
            "status_counts": {STATUS[s]: int(np.sum(status == s)) for s in np.unique(status)},
            "planned_share": float(np.mean(status == STATUS_CODE["ok"])), "plans_per_s": float(rate),
            "first_call_s": times[0], "compiles": int(fn._cache_size()), "chunk": chunk, "dt_s": planner.config.dt}


def plan_arrays(results: PlanResult, queries: PlanQuery) -> dict[str, np.ndarray]:
    """Every plan of a batch (leading N): each Trajectory field stacked (N, L, ...) and the object
    kind, sizes and target of each (what tasks.npz holds)."""
    arrays = {f: np.asarray(getattr(results.trajectory, f)) for f in Trajectory._fields}
    arrays["object_kind"] = np.asarray(queries.shape.kind)
    arrays["object_sizes"] = np.asarray(queries.shape.sizes)
    arrays["target_pos"] = np.asarray(queries.target_pos)
    return arrays


def ok_plan_arrays(batch: dict[str, Any]) -> dict[str, np.ndarray]:
    """The ok plans of ``generate`` (``plan_arrays`` of those)."""
    ok = np.flatnonzero(np.asarray(batch["results"].status) == STATUS_CODE["ok"])
    return {k: v[ok] for k, v in plan_arrays(batch["results"], batch["queries"]).items()}


def save_tasks(out_dir: str, batch: dict[str, Any], dist: TaskDistribution, seed: int, command: str = "") -> tuple[str, str]:
    """The ok plans of ``generate`` as ``tasks.npz`` (Trajectory fields stacked (N, L, ...)) and
    ``tasks.json`` (one entry per task: object, start, goal, steps, phase durations; the counts,
    share and rate; provenance). Written atomically."""
    res: PlanResult = batch["results"]
    q: PlanQuery = batch["queries"]
    ok = np.flatnonzero(np.asarray(res.status) == STATUS_CODE["ok"])
    if not len(ok):
        raise ConfigError("no query planned; nothing to save")
    os.makedirs(out_dir, exist_ok=True)
    arrays = ok_plan_arrays(batch)
    npz = os.path.join(out_dir, "tasks.npz")
    tmp = npz + ".tmp.npz"
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, npz)
    tasks = []
    for j, i in enumerate(ok):
        kind = KINDS[int(q.shape.kind[i])]
        tasks.append({"index": j, "query": int(i), "object": {"type": kind, "sizes_m": np.asarray(q.shape.sizes[i]).round(5).tolist()},
                      "start_m": np.asarray(q.object_pos[i]).round(5).tolist(), "yaw_rad": round(float(q.object_yaw[i]), 5),
                      "goal_m": np.asarray(q.target_pos[i]).round(5).tolist(), "n_steps": int(res.trajectory.n_steps[i]),
                      "durations_s": np.asarray(res.durations[i]).round(3).tolist()})
    index = {"tasks": tasks, "queries": int(len(res.status)), "planned": int(len(ok)),
             "planned_share": batch["planned_share"], "status_counts": batch["status_counts"],
             "batched_plans_per_s": batch["plans_per_s"], "chunk": batch["chunk"], "compiles": batch["compiles"],
             "dt_s": batch["dt_s"], "npz": "tasks.npz",
             "provenance": provenance(command, {"distribution": dataclasses.asdict(dist), "seed": seed})}
    path = write_json(index, os.path.join(out_dir, "tasks.json"))
    return npz, path
