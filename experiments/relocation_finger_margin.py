"""Open-loop relocation against the finger targets' margin past the joint ranges (issue 12).

For each margin (``RelocationConfig.hand_ctrl_margin``, rad) the relocation setup is made at a
smaller size (16 training tasks, the closing refinement on them, 24 held-out tasks; otherwise
today's cpu-budget defaults, seed 0) and the open-loop plan is played on the held-out tasks.
Per margin: the setup's chosen grip, relocated / carried / resting counts, reward per step, how
many finger targets the drive asks past their joint range 0.3 s into the grasp and how many
of them the env clips (past the servo's ctrl range), and the squeeze: the two sticks' normal forces on the object over the carry's first
0.5 s, from a native replay of every task (``mj_contactForce``), as the smaller of the two
(both sticks must press for a pinch) and the share of steps where both touch.

Run: .venv/bin/python experiments/relocation_finger_margin.py [margin ...]  (about 7 minutes
per margin on 2 cores) → experiments/results/relocation_finger_margin.json
"""
from __future__ import annotations

import dataclasses
import sys
import time

import mjx_chop  # noqa: F401  (XLA CPU flags before jax starts)
import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_chop.control.relocation import PHASES, RelocationEnv, Tasks, make_tasks
from mjx_chop.errors import ConfigError
from mjx_chop.io import provenance, write_json
from mjx_chop.jobs.relocate import RelocateRunConfig, evaluate, setup
from mjx_chop.scene.builder import STICK_NAMES

OUT = "experiments/results/relocation_finger_margin.json"
MARGINS = (0.0, 0.25, 0.35)
TRAIN_TASKS, EVAL_TASKS, EVAL_KEY = 16, 24, 3
GRASP_PROBE_STEPS = 30  # control steps into the grasp where the clipped targets are counted
SQUEEZE_STEPS = 50  # control steps from the carry's start over which the pinch force is read


def run_config(margin: float) -> RelocateRunConfig:
    base = RelocateRunConfig()
    return dataclasses.replace(base, train_tasks=TRAIN_TASKS, eval_tasks=EVAL_TASKS,
                               env=dataclasses.replace(base.env, hand_ctrl_margin=margin))


def targets_past_range(env: RelocationEnv, tasks: Tasks) -> tuple[float, float]:
    """Mean over tasks of the finger targets (ctrl base + drive, before the clip)
    ``GRASP_PROBE_STEPS`` into the grasp past their joint's range, and past the servo's ctrl
    range (those the env clips)."""
    m = env.mj_model
    hand = np.asarray(env.hand_actuators)
    lo, hi = m.jnt_range[m.actuator_trnid[hand, 0]].T
    clo, chi = m.actuator_ctrlrange[hand].T
    past, clipped = [], []
    for task in range(tasks.n_tasks):
        g0 = int(np.argmax(np.asarray(tasks.phase[task]) == PHASES.index("grasp")))
        raw = np.asarray(tasks.ctrl_base)[hand] + np.asarray(tasks.drive[task, g0 + GRASP_PROBE_STEPS])
        past.append(int(np.sum((raw > hi + 1e-9) | (raw < lo - 1e-9))))
        clipped.append(int(np.sum((raw > chi + 1e-9) | (raw < clo - 1e-9))))
    return float(np.mean(past)), float(np.mean(clipped))


def pinch_forces(env: RelocationEnv, tasks: Tasks, played_qpos: np.ndarray) -> dict[str, float | list]:
    """Native replay of each task's open loop (the env's targets at zero action, from the plan's
    first state) reading the sticks' normal forces on the object (N) over the carry's first
    ``SQUEEZE_STEPS``; also the largest object-position difference from the env's own play at
    the window's end (m: the same model and targets stepped through one ``MjData``, where the
    env's native backend steps batches; the solver's small differences grow in contact, a few
    mm where tried on 3 tasks)."""
    m = env.mj_model
    nsub = int(round(env.config.scene.ctrl_dt / m.opt.timestep))
    sticks = [m.geom(f"{s}_capsule").id for s in STICK_NAMES]
    obj_body = m.body("object0").id
    obj_geoms = {g for g in range(m.ngeom) if m.geom_bodyid[g] == obj_body}
    ctrl = jax.jit(lambda task, t: env.ctrl(jnp.zeros(env.action_size), tasks, task, t))
    a = env.object_qadr
    f6 = np.zeros(6)
    pinch, both, diff = [], [], 0.0
    for task in range(tasks.n_tasks):
        d = mujoco.MjData(m)
        d.qpos[:] = np.asarray(env.planned_qpos(tasks, task, 0))
        d.qvel[:] = np.asarray(env.planned_qvel(tasks, task, 0))
        d.ctrl[:] = np.asarray(ctrl(task, 0))
        mujoco.mj_forward(m, d)
        r0 = int(np.argmax(np.asarray(tasks.phase[task]) == PHASES.index("relocate")))
        forces = []
        for t in range(1, r0 + SQUEEZE_STEPS + 1):
            d.ctrl[:] = np.asarray(ctrl(task, t))
            for _ in range(nsub):
                mujoco.mj_step(m, d)
            if t > r0:
                per_stick = [0.0, 0.0]
                for i in range(d.ncon):
                    pair = {int(d.contact[i].geom1), int(d.contact[i].geom2)}
                    for k, g in enumerate(sticks):
                        if g in pair and pair & obj_geoms:
                            mujoco.mj_contactForce(m, d, i, f6)
                            per_stick[k] += float(f6[0])
                forces.append(per_stick)
        diff = max(diff, float(np.linalg.norm(d.qpos[a:a + 3] - played_qpos[t - 1, task, a:a + 3])))
        forces = np.asarray(forces)
        pinch.append(float(np.mean(np.min(forces, axis=1))))
        both.append(float(np.mean(np.all(forces > 0, axis=1))))
    return {"pinch_force_median_n": float(np.median(pinch)), "pinch_force_n": np.round(pinch, 4).tolist(),
            "both_touching_share": float(np.mean(both)), "replay_max_object_diff_m": diff}


def measure(margin: float) -> dict:
    config = run_config(margin)
    t0 = time.perf_counter()
    try:
        s = setup(config, progress=False)
    except ConfigError as exc:
        return {"margin_rad": margin, "setup_error": str(exc), "setup_s": round(time.perf_counter() - t0, 1)}
    env, grip = s["env"], s["grip"]
    tasks = make_tasks(env, grip, s["eval_plans"], jax.random.key(EVAL_KEY))
    r = evaluate(env, tasks)
    past, clipped = targets_past_range(env, tasks)
    return {"margin_rad": margin, "grip_candidate": s["grip_choice"].get("chosen"),
            "grip_x_m": s["grip_choice"].get("x_m"), "tasks": tasks.n_tasks,
            "relocated": int(sum(r["success"])), "carried": int(sum(r["carried"])),
            "carry_judged": int(sum(r["carry_judged"])), "resting": int(sum(r["resting"])),
            "reward_per_step": round(r["mean_reward_per_step"], 4),
            "targets_past_joint_range_at_grasp": past, "targets_clipped_at_grasp": clipped,
            "closing_refinement": s["opening"].get("close_refinement"),
            **pinch_forces(env, tasks, r["_qpos"]), "setup_s": round(time.perf_counter() - t0, 1)}


def main() -> None:
    margins = [float(v) for v in sys.argv[1:]] or list(MARGINS)
    origin = provenance(" ".join(sys.argv), {"margins_rad": margins, "run": run_config(0.0).to_dict(),
                                             "eval_key": EVAL_KEY, "grasp_probe_steps": GRASP_PROBE_STEPS,
                                             "squeeze_steps": SQUEEZE_STEPS})
    rows = []
    for v in margins:
        row = measure(v)
        rows.append(row)
        print({k: row[k] for k in row if k not in ("pinch_force_n", "closing_refinement", "grip_x_m")}, flush=True)
        write_json({"rows": rows, "provenance": origin}, OUT)


if __name__ == "__main__":
    main()
