"""Where MJX-JAX spends an env step on this CPU: each stage of ``mjx.step`` timed alone.

The full standard scene (arm, hand, sticks in the grip keyframe, table, box), batch 16 (the
best MJX batch in ``make bench-sim``), every stage jitted over ``vmap`` and run 10× in a scan,
compared with native ``mj_step`` and the stage costs of native MuJoCo's own timers. Also the
number of contact pairs MJX evaluates every step (dense: no broad phase skips a pair) against
those native MuJoCo finds active, and the constraint rows each produces.

Run: .venv/bin/python experiments/mjx_cost_breakdown.py [--batch 16] [--contact-set all|tips]
(about 4 minutes on 2 cores, most of it compiling). Writes experiments/results/mjx_cost_breakdown.json.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import mjx_chop  # noqa: F401  (XLA CPU flags before jax starts)
import jax
import mujoco
import numpy as np
from mujoco import mjx
from mujoco.mjx._src import collision_driver, constraint, smooth, solver

from mjx_chop.io import provenance, write_json, write_log_table
from mjx_chop.scene import SceneConfig, build

REPEAT = 10  # stage applications per timed call (amortizes dispatch)


def stage_functions() -> dict:
    """Name → f(m, d) → d, in the order mjx.step runs them (implicitfast integrator)."""
    def position_smooth(m, d):
        for f in (smooth.kinematics, smooth.com_pos, smooth.camlight, smooth.tendon, smooth.crb,
                  smooth.tendon_armature, smooth.factor_m):
            d = f(m, d)
        return d

    return {
        "kinematics+inertia (kinematics, com_pos, crb, factor_m)": position_smooth,
        "collision (all pairs, dense)": collision_driver.collision,
        "make_constraint (contact rows, Jacobians)": constraint.make_constraint,
        "velocity (com_vel, passive, rne)": mjx.fwd_velocity,
        "actuation + smooth acceleration": lambda m, d: mjx.fwd_acceleration(m, mjx.fwd_actuation(m, d)),
        "sensors (position, velocity)": lambda m, d: mjx.sensor_vel(m, mjx.sensor_pos(m, d)),
        # Alone on a settled state the warm start is already the solution, so the solver stops
        # before its first iteration; from the smooth acceleration it iterates as in a real step.
        "constraint solver (Newton), warm-started at the solution": solver.solve,
        "constraint solver (Newton), started from qacc_smooth":
            lambda m, d: solver.solve(m, d.replace(qacc_warmstart=d.qacc_smooth)),
        "sensors (acceleration: touch, force)": mjx.sensor_acc,
        "integrator (implicitfast)": mjx.implicit,
        "whole mjx.step": mjx.step,
    }


def time_stage(f, m, d_batch, repeat: int = REPEAT) -> tuple[float, float]:
    """(seconds per application for the whole batch, compile seconds)."""
    def body(d, _):
        return jax.vmap(f, in_axes=(None, 0))(m, d), None

    run = jax.jit(lambda d: jax.lax.scan(body, d, None, length=repeat)[0])
    t = time.perf_counter()
    compiled = run.lower(d_batch).compile()
    compile_s = time.perf_counter() - t
    jax.block_until_ready(compiled(d_batch))
    times = []
    for _ in range(3):
        t = time.perf_counter()
        jax.block_until_ready(compiled(d_batch))
        times.append(time.perf_counter() - t)
    return float(np.median(times)) / repeat, compile_s


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--contact-set", default="all", choices=("all", "tips"))
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "mjx_cost_breakdown.json"))
    args = ap.parse_args()
    lines: list[str] = []

    def say(line: str) -> None:
        lines.append(line)
        print(line, flush=True)

    mj_model, _ = build(SceneConfig(contact_set=args.contact_set))
    key = mj_model.key("grip")
    d_native = mujoco.MjData(mj_model)
    d_native.qpos[:], d_native.ctrl[:] = key.qpos, key.ctrl
    for _ in range(200):  # settle into the held grip (contacts active)
        mujoco.mj_step(mj_model, d_native)
    n_native = 2000
    mujoco.mj_resetData(mj_model, d_native)
    d_native.qpos[:], d_native.ctrl[:] = key.qpos, key.ctrl
    for _ in range(200):
        mujoco.mj_step(mj_model, d_native)
    t = time.perf_counter()
    for _ in range(n_native):
        mujoco.mj_step(mj_model, d_native)
    native_step_s = (time.perf_counter() - t) / n_native
    timers = {name: d_native.timer[int(getattr(mujoco.mjtTimer, f"mjTIMER_{name}"))]
              for name in ("POS_KINEMATICS", "POS_INERTIA", "POS_COLLISION", "POS_MAKE", "POS_PROJECT", "VELOCITY",
                           "ACTUATION", "CONSTRAINT", "ADVANCE")}
    native_stage_us = {k: 1e6 * v.duration / max(v.number, 1) for k, v in timers.items()}

    m = mjx.put_model(mj_model)
    d = mjx.put_data(mj_model, d_native)
    d = jax.jit(mjx.forward)(m, d)
    d_batch = jax.tree.map(lambda x: np.broadcast_to(x, (args.batch, *np.shape(x))).copy(), d)
    pairs = int(mj_model.npair)
    efc_rows = int(d._impl.efc_J.shape[0]) if hasattr(d, "_impl") else -1
    active = int(d_native.ncon)
    say(f"scene: nq {mj_model.nq}, nv {mj_model.nv}, contact pairs {pairs} (MJX evaluates all, every step), "
          f"native active contacts {active}, native constraint rows {d_native.nefc}, MJX constraint rows {efc_rows}")
    say(f"native mj_step: {1e6 * native_step_s:.0f} µs per physics step (1 thread); stage timers (µs): "
          + ", ".join(f"{k.lower()} {v:.0f}" for k, v in native_stage_us.items()))
    rows = {}
    for name, f in stage_functions().items():
        per_app, compile_s = time_stage(f, m, d_batch)
        per_env_us = 1e6 * per_app / args.batch
        rows[name] = {"us_per_env_step": per_env_us, "compile_s": compile_s}
        say(f"  {name:<58} {per_env_us:>9.0f} µs per env per physics step  (compile {compile_s:.1f} s)")
    whole = rows["whole mjx.step"]["us_per_env_step"]
    parts = sum(v["us_per_env_step"] for k, v in rows.items() if k != "whole mjx.step" and "warm-started" not in k)
    say(f"MJX whole step {whole:.0f} µs vs native {1e6 * native_step_s:.0f} µs per env: native / MJX = "
          f"{1e6 * native_step_s / whole:.3f} on one thread (stages alone sum to {parts:.0f} µs)")
    origin = provenance(" ".join(sys.argv), vars(args))
    write_json({"batch": args.batch, "contact_set": args.contact_set, "nq": mj_model.nq, "nv": mj_model.nv,
                "contact_pairs": pairs, "mjx_constraint_rows": efc_rows, "native_active_contacts": active,
                "native_constraint_rows": int(d_native.nefc), "native_step_us": 1e6 * native_step_s,
                "native_stage_us": native_stage_us, "mjx_stages": rows,
                "native_over_mjx_one_thread": 1e6 * native_step_s / whole,
                "provenance": origin}, args.out)
    text_path = os.path.splitext(args.out)[0] + ".txt"
    write_log_table(lines, text_path, origin)
    print(f"wrote {args.out} and {text_path}")


if __name__ == "__main__":
    main()
