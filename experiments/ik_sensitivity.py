"""How much the grip IK's pose depends on the last bits of its input (issue 13, notes of issue 12).

For each of the paper's five named styles at its default x (standard hand), the IK
(``grip.ik.GripIK``, float32 L-BFGS from the T-pose) is solved at x and at x ± ``DELTA_M`` on every
contact, with 300 (the shipped), 1,000 and 3,000 iterations. Reported per style and iteration
count: the loss and the largest contact residual at the three inputs, and the largest joint
change (rad) that a ``DELTA_M`` change of x makes. A solver that converges to one minimum moves
the pose by about the change of x over the finger's length (~10⁻⁵ rad for 10⁻⁶ m); a larger
change means the pose is chosen among local minima by rounding, and another CPU (XLA compiles
for the host's vector units) settles into another grip.

Run: .venv/bin/python experiments/ik_sensitivity.py  (about a minute on 2 cores) →
experiments/results/ik_sensitivity.json
"""
from __future__ import annotations

import sys
import time

import mjx_chop  # noqa: F401  (XLA CPU flags before jax starts)
import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.control.tracking import TrackingConfig, TrackingEnv
from mjx_chop.grip.ik import GripIK
from mjx_chop.grip.styles import parse_style
from mjx_chop.io import provenance, write_json

OUT = "experiments/results/ik_sensitivity.json"
DELTA_M = 1e-6  # m added to (and taken from) every contact's x
ITERATIONS = (300, 1000, 3000)
STYLES = ("1,1,1,2,0", "1,1,1,1,2", "1,1,2,0,0", "1,0,1,2,0", "1,0,0,1,2")  # the paper's five named styles


def main() -> None:
    origin = provenance(" ".join(sys.argv), {"delta_m": DELTA_M, "iterations": ITERATIONS, "styles": STYLES})
    env = TrackingEnv(TrackingConfig())
    rows = []
    for iterations in ITERATIONS:
        ik = GripIK(env.mj_model, env.info, iterations=iterations)
        t = time.perf_counter()
        for text in STYLES:
            style = parse_style(text)
            x = jnp.asarray(ik.default_x(style), jnp.float32)
            xs = jnp.stack([x, x + DELTA_M, x - DELTA_M])
            sa = jax.tree.map(lambda a: jnp.stack([a] * 3), ik.style_arrays(style))
            r = jax.tree.map(np.asarray, ik.solve_batch(xs, sa))
            row = {"style": text, "name": style.name, "iterations": iterations,
                   "loss": np.round(r.loss.astype(np.float64), 4).tolist(),
                   "residual_max_m": np.round(r.residual.max(axis=1).astype(np.float64), 6).tolist(),
                   "joint_change_rad": round(float(np.abs(r.q[1:] - r.q[0]).max()), 4)}
            rows.append(row)
            print(f"{iterations:5d} iterations  {text}  loss {row['loss']}  joint change under ±{DELTA_M:g} m: "
                  f"{row['joint_change_rad']:.4f} rad", flush=True)
        print(f"  {time.perf_counter() - t:.1f} s", flush=True)
    write_json({"delta_m": DELTA_M, "rows": rows,
                "max_joint_change_rad": {str(n): max(r["joint_change_rad"] for r in rows if r["iterations"] == n)
                                         for n in ITERATIONS},
                "provenance": origin}, OUT)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
