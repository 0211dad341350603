"""Which held-out relocations fail, by what their plan asks of the arm (issue 12).

Loads a finished relocation run (``RUN_DIR``: config and ``setup.npz``) and its evaluation
(``RESULTS_DIR/eval.json``: each task's share of successful replays for the kept policy and the
open-loop plan), and describes every held-out plan's approach (the steps before its first planned
stick–object contact) by what the arm does there:

- ``approach_s``: the approach's duration (s);
- ``elbow_travel_m``: the path length of the elbow (arm forward kinematics of the planned arm
  angles), the arm's redundant swivel showing up as motion the palm does not need;
- ``upper_arm_roll_range_rad``: the range of the upper-arm roll joint (the swivel's main carrier);
- ``wrist_yaw_at_limit_share``: the share of approach steps with the wrist yaw within 0.02 rad of
  its range (where ``planner.retime``'s docstring says the swivel has to take over).

Writes, per task, those features and both success shares, and per feature the mean success of
the policy and of the open loop below and above a threshold (the median and, for the elbow, 0.1
m), with a scatter figure of success against elbow travel.

Run: .venv/bin/python experiments/relocation_failures.py [RUN_DIR [RESULTS_DIR]]  (default
runs/relocate/standard, experiments/results/relocate/standard; seconds) →
experiments/results/relocation_failures.json and .png
"""
from __future__ import annotations

import json
import os
import sys

import mjx_chop  # noqa: F401  (XLA CPU flags before jax starts)
import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.io import provenance, save_figure, write_json
from mjx_chop.jobs.relocate import SETUP, RelocateRunConfig
from mjx_chop.rotations import rot_y, rot_z
from mjx_chop.scene.builder import ARM_JOINTS, SHOULDER_POS, UPPER_ARM

OUT = "experiments/results/relocation_failures"
ELBOW_THRESHOLD_M = 0.1
WRIST_LIMIT_MARGIN = 0.02  # rad


@jax.jit
def elbow_positions(arm_q: jax.Array) -> jax.Array:
    """(…, 3) m: the elbow (end of the upper arm) for arm angles (…, 7) rad."""
    def one(q):
        return jnp.asarray(SHOULDER_POS) + rot_z(q[0]) @ rot_y(q[1]) @ jnp.array([UPPER_ARM, 0.0, 0.0])
    flat = arm_q.reshape(-1, 7)
    return jax.vmap(one)(flat).reshape(arm_q.shape[:-1] + (3,))


def approach_features(plans: dict[str, np.ndarray], dt: float) -> dict[str, np.ndarray]:
    """Per plan (N,): the approach features of the module docstring; ``plans`` in
    ``planner.tasks.ok_plan_arrays`` layout (``arm_q`` (N, L, 7), ``contact`` (N, L, 2))."""
    contact = np.asarray(plans["contact"]).any(-1)
    first = np.where(contact.any(-1), np.argmax(contact, axis=-1), np.asarray(plans["n_steps"]) - 1)
    arm_q = np.asarray(plans["arm_q"], np.float64)
    elbow = np.asarray(elbow_positions(jnp.asarray(arm_q, jnp.float32)))
    yaw_lo, yaw_hi = ARM_JOINTS[6][2]
    out = {k: [] for k in ("approach_steps", "approach_s", "elbow_travel_m", "upper_arm_roll_range_rad",
                           "wrist_yaw_at_limit_share")}
    for i, c in enumerate(first):
        c = max(int(c), 2)
        yaw = arm_q[i, :c, 6]
        out["approach_steps"].append(c)
        out["approach_s"].append(c * dt)
        out["elbow_travel_m"].append(float(np.linalg.norm(np.diff(elbow[i, :c], axis=0), axis=-1).sum()))
        out["upper_arm_roll_range_rad"].append(float(np.ptp(arm_q[i, :c, 2])))
        out["wrist_yaw_at_limit_share"].append(float(np.mean((yaw <= yaw_lo + WRIST_LIMIT_MARGIN) | (yaw >= yaw_hi - WRIST_LIMIT_MARGIN))))
    return {k: np.asarray(v) for k, v in out.items()}


def split(feature: np.ndarray, threshold: float, policy: np.ndarray, open_loop: np.ndarray) -> dict:
    """Mean success of both below-or-at and above ``threshold``."""
    low = feature <= threshold
    def part(m):
        return {"tasks": int(m.sum()), "policy": float(policy[m].mean()) if m.any() else None,
                "open_loop": float(open_loop[m].mean()) if m.any() else None}
    return {"threshold": float(threshold), "at_or_below": part(low), "above": part(~low)}


def main() -> None:
    run_dir = sys.argv[1] if len(sys.argv) > 1 else "runs/relocate/standard"
    results_dir = sys.argv[2] if len(sys.argv) > 2 else "experiments/results/relocate/standard"
    with open(os.path.join(run_dir, "config.json")) as f:
        config = RelocateRunConfig.from_dict(json.load(f))
    with open(os.path.join(results_dir, "eval.json")) as f:
        ev = json.load(f)
    origin = provenance(" ".join(sys.argv), {"run_dir": run_dir, "results_dir": results_dir,
                                             "elbow_threshold_m": ELBOW_THRESHOLD_M,
                                             "wrist_limit_margin_rad": WRIST_LIMIT_MARGIN})
    with np.load(os.path.join(run_dir, SETUP)) as z:
        plans = {k.split(".", 1)[1]: z[k] for k in z.files if k.startswith("eval_plans.")}
    policy = np.asarray(ev["policy"]["replays"]["task_success_share"])
    open_loop = np.asarray(ev["open_loop"]["replays"]["task_success_share"])
    if len(policy) != len(plans["n_steps"]):
        raise SystemExit(f"{results_dir}/eval.json has {len(policy)} tasks, the setup {len(plans['n_steps'])}")
    feats = approach_features(plans, config.env.scene.ctrl_dt)
    splits = {name: split(v, float(np.median(v)), policy, open_loop) for name, v in feats.items() if name != "approach_steps"}
    splits["elbow_travel_m_fixed"] = split(feats["elbow_travel_m"], ELBOW_THRESHOLD_M, policy, open_loop)
    corr = {name: {"policy": float(np.corrcoef(v, policy)[0, 1]), "open_loop": float(np.corrcoef(v, open_loop)[0, 1])}
            for name, v in feats.items() if np.ptp(v) > 0}
    for name, s in splits.items():
        print(f"{name:28s} ≤ {s['threshold']:.3g}: {s['at_or_below']}   > : {s['above']}")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    x = feats["elbow_travel_m"]
    ax.scatter(x, policy + 0.02, label="kept policy", marker="o")
    ax.scatter(x, open_loop - 0.02, label="open loop", marker="x")
    ax.axvline(ELBOW_THRESHOLD_M, color="gray", lw=0.8)
    ax.set_xlabel("elbow travel during the approach (m)")
    ax.set_ylabel("share of replays relocated")
    ax.set_title(f"{len(x)} held-out relocations")
    ax.legend()
    save_figure(fig, OUT + ".png")
    write_json({"tasks": int(len(policy)), "features": {k: np.round(v, 5).tolist() for k, v in feats.items()},
                "policy_task_success_share": policy.tolist(), "open_loop_task_success_share": open_loop.tolist(),
                "splits": splits, "correlation_with_success": corr, "eval_commit": ev.get("provenance", {}).get("commit"),
                "provenance": origin}, OUT + ".json")


if __name__ == "__main__":
    main()
