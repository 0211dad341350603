"""MJX-JAX cost of a whole ``mjx.step`` / ``mjx.forward`` against the solver's iteration caps,
and of ``mjx.step`` re-composed with optimization barriers around the constraint solver (does
XLA's fusion across the stages cost the difference between the stages alone and the step?).

Full standard scene in the settled grip, batch 16, each program jitted over vmap and run 10× in
a scan (``mjx_cost_breakdown.time_stage``). Shows how much of the step the Newton solver's
iterations cost and how much is left with one iteration and one line-search step.

Run: .venv/bin/python experiments/mjx_solver_iterations.py  (about 5 minutes on 2 cores)
→ experiments/results/mjx_solver_iterations.json
"""
from __future__ import annotations

import os
import sys

import mjx_chop  # noqa: F401  (XLA CPU flags before jax starts)
import jax
import mujoco
import numpy as np
from mujoco import mjx
from mujoco.mjx._src import sensor, solver

sys.path.insert(0, os.path.dirname(__file__))
from mjx_cost_breakdown import time_stage  # noqa: E402

from mjx_chop.io import provenance, write_json  # noqa: E402
from mjx_chop.scene import SceneConfig, build  # noqa: E402

BATCH = 16
CAPS = ((1, 1), (2, 6), (4, 6), (4, 1))  # (iterations, ls_iterations); the scene default is (4, 6)


def step_with_barriers(m, d):
    """``mjx.step`` (implicitfast) with ``optimization_barrier`` before and after the solver."""
    d = mjx.fwd_position(m, d)
    d = sensor.sensor_pos(m, d)
    d = mjx.fwd_velocity(m, d)
    d = sensor.sensor_vel(m, d)
    d = mjx.fwd_acceleration(m, mjx.fwd_actuation(m, d))
    d = jax.lax.optimization_barrier(d)
    d = jax.lax.optimization_barrier(solver.solve(m, d))
    return mjx.implicit(m, sensor.sensor_acc(m, d))


OUT = "experiments/results/mjx_solver_iterations.json"


def main() -> None:
    origin = provenance(" ".join(sys.argv), {"batch": BATCH, "caps": CAPS, "scene": SceneConfig().to_dict()})
    rows = []
    mj_model, _ = build(SceneConfig())
    key = mj_model.key("grip")
    d0 = mujoco.MjData(mj_model)
    d0.qpos[:], d0.ctrl[:] = key.qpos, key.ctrl
    for _ in range(200):
        mujoco.mj_step(mj_model, d0)
    for iterations, ls in CAPS:
        mj_model.opt.iterations, mj_model.opt.ls_iterations = iterations, ls
        m, d = mjx.put_model(mj_model), mjx.put_data(mj_model, d0)
        batch = jax.tree.map(lambda x: np.broadcast_to(x, (BATCH, *np.shape(x))).copy(), d)
        programs = [("step", mjx.step), ("forward", mjx.forward)]
        if (iterations, ls) == (4, 6):
            programs.append(("step with barriers around the solver", step_with_barriers))
        for name, f in programs:
            per_app, compile_s = time_stage(f, m, batch)
            rows.append({"iterations": iterations, "ls_iterations": ls, "program": name,
                         "us_per_env_step": 1e6 * per_app / BATCH, "compile_s": compile_s})
            print(f"iterations {iterations} ls {ls} {name}: {1e6 * per_app / BATCH:.0f} µs per env per physics step "
                  f"(compile {compile_s:.0f} s)", flush=True)
    write_json({"rows": rows, "provenance": origin}, OUT)


if __name__ == "__main__":
    main()
