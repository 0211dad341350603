"""Re-timing plans to the arm's joint-speed limit (``planner.retime``), on synthetic plans."""
from __future__ import annotations

import numpy as np
import pytest

from mjx_chop.errors import ConfigError
from mjx_chop.planner.plan import PHASES
from mjx_chop.planner.retime import retime

DT = 0.01


def _plan(speeds: np.ndarray, phases: np.ndarray, length: int | None = None) -> dict[str, np.ndarray]:
    """One plan whose joint 2 moves at ``speeds`` (rad/s, per step) and everything else follows
    it (stick x = arm q2, φ = q2), padded to ``length`` with the last entry."""
    n = len(speeds) + 1
    length = length or n
    q2 = np.concatenate([[0.0], np.cumsum(speeds * DT)])
    pad = lambda a: np.concatenate([a, np.repeat(a[-1:], length - n, axis=0)])  # noqa: E731
    arm_q = np.zeros((n, 7))
    arm_q[:, 2] = q2
    stick_pos = np.zeros((n, 2, 3))
    stick_pos[:, :, 0] = q2[:, None]
    quat = np.zeros((n, 2, 4))
    quat[..., 0] = 1.0
    oq = np.zeros((n, 4))
    oq[:, 0] = 1.0
    phase = np.concatenate([phases, phases[-1:]])
    arrays = {"time": np.arange(n) * DT, "arm_q": arm_q, "arm_reachable": np.ones(n, bool), "stick_pos": stick_pos,
              "stick_quat": quat, "phi": q2, "object_pos": stick_pos[:, 0], "object_quat": oq,
              "object_vel": np.zeros((n, 3)), "phase": phase.astype(np.int32), "contact": np.zeros((n, 2), bool)}
    plan = {k: pad(v)[None] for k, v in arrays.items()}
    plan |= {"n_steps": np.array([n], np.int32), "object_kind": np.array([0]), "object_sizes": np.zeros((1, 3)),
             "target_pos": np.zeros((1, 3))}
    return plan


def test_fast_segment_is_slowed_to_the_limit_along_the_same_path() -> None:
    speeds = np.concatenate([np.full(100, 0.4), np.full(50, 3.0), np.full(100, 0.4)])  # rad/s
    plan = _plan(speeds, np.zeros(250, np.int32))
    out, fits = retime(plan, DT, max_joint_speed=1.0)
    n = int(out["n_steps"][0])
    q = out["arm_q"][0, :n, 2]
    assert fits.tolist() == [True]
    assert np.max(np.abs(np.diff(q))) / DT <= 1.0 + 1e-6
    # the 1.5 rad at 3 rad/s takes ≥ 1.5 s at 1 rad/s: ≥ 100 steps more than the plan's 251
    assert n >= 251 + 100
    np.testing.assert_allclose(q[-1], plan["arm_q"][0, -1, 2], atol=1e-9)  # same end
    assert np.all(np.diff(q) >= -1e-12)  # same path, same direction, no step back
    # everything moves on the same clock: the stick and φ stay on the arm's path
    np.testing.assert_allclose(out["stick_pos"][0, :n, 0, 0], q, atol=1e-9)
    np.testing.assert_allclose(out["phi"][0, :n], q, atol=1e-9)
    np.testing.assert_allclose(out["time"][0, :n], np.arange(n) * DT, atol=1e-6)


def test_slowdown_ramps_in_before_the_fast_part() -> None:
    speeds = np.concatenate([np.full(100, 0.4), np.full(50, 3.0), np.full(100, 0.4)])
    out, _ = retime(_plan(speeds, np.zeros(250, np.int32)), DT, max_joint_speed=1.0)
    v = np.diff(out["arm_q"][0, :int(out["n_steps"][0]), 2]) / DT
    # the speed changes by ≤ max_joint_acc · dt (5 rad/s² · 10 ms) per planned step, not in one
    # 0.6 rad/s jump into the limit (a new step is up to 3 planned steps here)
    assert np.max(np.abs(np.diff(v[:-1]))) < 0.06  # (the last step is the partial one to the end)
    assert np.max(v) == pytest.approx(1.0, abs=1e-6)


def test_slow_plans_and_the_throw_keep_their_clock() -> None:
    slow = _plan(np.full(200, 0.5), np.zeros(200, np.int32))
    out, fits = retime(slow, DT, max_joint_speed=1.0)
    assert fits.tolist() == [True] and int(out["n_steps"][0]) == 201
    np.testing.assert_allclose(out["arm_q"], slow["arm_q"], atol=1e-12)
    swing = PHASES.index("throw")
    phases = np.concatenate([np.zeros(100, np.int32), np.full(60, swing, np.int32)])
    throw = _plan(np.concatenate([np.full(100, 0.5), np.full(60, 4.0)]), phases)
    out, _ = retime(throw, DT, max_joint_speed=1.0)
    # the swing runs at its speed: as many swing steps as planned
    assert int(np.sum(out["phase"][0, :int(out["n_steps"][0])] == swing)) == int(np.sum(throw["phase"][0] == swing))


def test_branch_jumps_and_long_plans_do_not_fit() -> None:
    speeds = np.full(100, 0.5)
    speeds[50] = 30.0  # 0.3 rad in one step: an IK branch change
    _, fits = retime(_plan(speeds, np.zeros(100, np.int32)), DT, max_joint_speed=1.0)
    assert fits.tolist() == [False]
    out, fits = retime(_plan(np.full(100, 5.0), np.zeros(100, np.int32)), DT, max_joint_speed=1.0, max_steps=300)
    assert fits.tolist() == [False] and out["arm_q"].shape[1] == 300


def test_an_empty_batch_stays_empty() -> None:
    """A batch of which nothing planned (``ok_plan_arrays`` of failed queries) re-times to an
    empty batch instead of failing."""
    empty = {k: v[:0] for k, v in _plan(np.full(10, 0.5), np.zeros(10, np.int32)).items()}
    out, fits = retime(empty, DT, max_joint_speed=1.0)
    assert fits.shape == (0,) and out["n_steps"].shape == (0,) and out["arm_q"].shape[0] == 0
    assert set(out) == set(empty)


def test_bad_input() -> None:
    plan = _plan(np.full(10, 0.5), np.zeros(10, np.int32))
    with pytest.raises(ConfigError, match="max_joint_speed=0.0 rad/s"):
        retime(plan, DT, max_joint_speed=0.0)
    with pytest.raises(ConfigError, match="does not know plan arrays"):
        retime(plan | {"bogus": np.zeros(1)}, DT, max_joint_speed=1.0)
