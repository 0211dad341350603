"""Re-timing planned trajectories to the arm's joint-speed limit (host side, numpy).

The planner follows the sticks' path at a Cartesian speed and turn rate; the arm IK along it is
continuous, but where a joint meets its range (the wrist yaw's ±0.8 rad most often) the redundant
swivel has to take over and the joints jump from ~0.4 to 2–9 rad/s within a step: in physics the
palm jolts (~100 m/s²) and the held sticks fly out (notes of issue 12). ``retime`` keeps every
plan's path and slows its clock where the arm would move too fast: the fastest joint's speed is
capped and its changes limited (``stretch_factors``), each step is stretched by planned / new
speed, and all arrays are resampled at the control rate on the new clock. The throw's swing and
the release (phases ≥ 3) keep their clock: the release velocity is the throw.
"""
from __future__ import annotations

import numpy as np

from mjx_chop.errors import ConfigError
from mjx_chop.planner.plan import PHASES

SWING_PHASE = PHASES.index("throw")


def stretch_factors(arm_q: np.ndarray, phase: np.ndarray, n_steps: int, dt: float, max_joint_speed: float,
                    max_joint_acc: float) -> np.ndarray:
    """(n_steps − 1,) clock rates f ∈ (0, 1] of each step of one plan: arm_q (L, 7) rad,
    phase (L,) index, ``max_joint_speed`` rad/s, ``max_joint_acc`` rad/s².

    The fastest joint's speed along the path is capped at ``max_joint_speed`` and, by a forward
    and a backward pass, may change by at most ``max_joint_acc`` · dt per step (so the slowdown
    ramps in before a fast part and out after it, instead of a jolt); f = new speed / planned
    speed. Steps of the throw's swing and release keep f = 1."""
    speed = np.abs(np.diff(arm_q[:n_steps], axis=0)).max(-1) / dt  # (n − 1,) rad/s
    swing = phase[:n_steps - 1] >= SWING_PHASE
    u = np.where(swing, speed, np.minimum(speed, max_joint_speed))
    step = max_joint_acc * dt
    for i in range(1, len(u)):
        u[i] = min(u[i], u[i - 1] + step)
    for i in range(len(u) - 2, -1, -1):
        u[i] = min(u[i], u[i + 1] + step)
    u = np.where(swing, speed, u)
    return np.where(speed > 1e-9, np.minimum(1.0, u / np.maximum(speed, 1e-12)), 1.0)


def _resample(a: np.ndarray, s: np.ndarray, kind: str) -> np.ndarray:
    """a (n, ...) at fractional indices s (m,): linear, normalized-linear (quaternions, last
    axis) or nearest-below (discrete)."""
    i0 = np.clip(np.floor(s).astype(int), 0, len(a) - 1)
    if kind == "discrete":
        return a[i0]
    i1 = np.minimum(i0 + 1, len(a) - 1)
    w = (s - i0).reshape((-1,) + (1,) * (a.ndim - 1))
    if kind == "quat":
        b = a[i1] * np.where(np.sum(a[i0] * a[i1], axis=-1, keepdims=True) < 0, -1.0, 1.0)  # short way round
        out = (1 - w) * a[i0] + w * b
        return out / np.linalg.norm(out, axis=-1, keepdims=True)
    return (1 - w) * a[i0] + w * a[i1]


RESAMPLE = {"arm_q": "linear", "arm_reachable": "discrete", "stick_pos": "linear", "stick_quat": "quat", "phi": "linear",
         "object_pos": "linear", "object_quat": "quat", "object_vel": "linear", "phase": "discrete", "contact": "discrete"}
PER_TASK = ("n_steps", "object_kind", "object_sizes", "target_pos")


def retime(plans: dict[str, np.ndarray], dt: float, max_joint_speed: float, max_joint_acc: float = 5.0,
           max_steps: int | None = None, max_jump: float = 0.1) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Re-time a batch of plans (``planner.tasks.ok_plan_arrays`` layout: leading N, per-step
    arrays (N, L, ...)) so no arm joint moves faster than ``max_joint_speed`` (rad/s) outside the
    throw. Returns the new batch (per-step arrays padded with their last entry to the longest
    plan, ``time`` the new clock, ``object_vel`` scaled with the clock) and, per plan, whether it
    fits: no more than ``max_steps`` steps (the longer ones are cut there) and no joint jumps more
    than ``max_jump`` rad in one step (an IK branch change: stretching it would sweep the arm off
    the path). Drop the ones that do not fit."""
    if not (max_joint_speed > 0 and max_joint_acc > 0 and dt > 0):
        raise ConfigError(f"max_joint_speed={max_joint_speed} rad/s, max_joint_acc={max_joint_acc} rad/s², dt={dt} s "
                          "must be > 0")
    unknown_keys = set(plans) - set(RESAMPLE) - set(PER_TASK) - {"time"}
    if unknown_keys:
        raise ConfigError(f"retime does not know plan arrays {sorted(unknown_keys)}")
    n = len(plans["n_steps"])
    if n == 0:  # nothing planned (e.g. no throw of a batch did): nothing to re-time
        return {key: np.asarray(v).copy() for key, v in plans.items()}, np.zeros(0, bool)
    outs, lengths, rates, jumps = [], [], [], []
    for k in range(n):
        steps = int(plans["n_steps"][k])
        f = stretch_factors(plans["arm_q"][k], plans["phase"][k], steps, dt, max_joint_speed, max_joint_acc)
        clock = np.concatenate([[0.0], np.cumsum(1.0 / f)])  # new time of each old step, in steps
        m = int(np.ceil(clock[-1] - 1e-9)) + 1  # the last sample at or after the end (interp holds the end)
        s = np.interp(np.arange(m, dtype=np.float64), clock, np.arange(steps, dtype=np.float64))
        rate = np.interp(s, np.arange(steps - 1) + 0.5, f) if steps > 1 else np.ones(m)
        outs.append({key: _resample(np.asarray(plans[key][k][:steps]), s, kind) for key, kind in RESAMPLE.items() if key in plans})
        lengths.append(m)
        rates.append(rate)
        jumps.append(float(np.abs(np.diff(plans["arm_q"][k][:steps], axis=0)).max(initial=0.0)))
    limit = max_steps if max_steps is not None else max(lengths)
    fits = (np.asarray(lengths) <= limit) & (np.asarray(jumps) <= max_jump)
    width = min(max(lengths), limit)
    result: dict[str, np.ndarray] = {key: np.asarray(plans[key]).copy() for key in PER_TASK if key in plans}
    result["n_steps"] = np.minimum(np.asarray(lengths), width).astype(np.asarray(plans["n_steps"]).dtype)
    for key in outs[0]:
        rows = []
        for o, r in zip(outs, rates):
            a = o[key][:width]
            if key == "object_vel":
                a = a * r[:width, None]
            rows.append(np.concatenate([a, np.repeat(a[-1:], width - len(a), axis=0)]))
        result[key] = np.stack(rows).astype(np.asarray(plans[key]).dtype)
    result["time"] = np.broadcast_to(np.arange(width) * dt, (n, width)).astype(np.float32).copy()
    return result, fits
