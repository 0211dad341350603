"""The tri-finger stick layout: how often random layouts give a (1,1,2) grip that holds, and
how robust the shipped one is.

    .venv/bin/python experiments/trifinger_layout.py  → experiments/results/trifinger_layout.json

The tri-finger hand's layout built like the five-finger one leaves the middle fingertip 19 mm
short of stick 2 at the style's default x. ``scene.layout.TRIFINGER_REAR`` / ``TRIFINGER_AXIS``
were chosen (session 23) by the search of stage 1 below (seeds 0–3 × 256 layouts), then 128
layouts around its best (rear ends ±3 mm, axes ±0.03, x ±4 mm) held 10 s, picked by hand among
those with < 0.05 mm of hand geom in a stick; the x of ``scene/data/grip_trifinger.json`` by
single IK solves around it (as ``mjx-chop keyframes`` solves). This script measures:

1. Global: random layouts (support point, stick-2 direction, side direction, spacing, rear
   overhang around the no-web construction), the IK at four x candidates each (batched, the
   layout passed as data), a 5-s passive hold in the full scene (press + soft release, native
   MuJoCo) for every reached pose with no hand geom inside a stick.
2. The shipped layout and x: single IK solves at x around the shipped x, each one's 10-s hold,
   and its hold under 1e-6 / 1e-4 rad of noise on the pose (passive three-point holds are
   sensitive: neighbouring x and batched vs single solves flip between holding and dropping).
"""
from __future__ import annotations

import sys

import mjx_chop  # noqa: F401  (before jax: compile cache, XLA flags)
import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.grip import pose as P
from mjx_chop.grip.ik import REACHED, GripIK
from mjx_chop.grip.styles import parse_style
from mjx_chop.io import provenance, write_json
from mjx_chop.scene import SceneConfig, build_spec, reduced_config
from mjx_chop.scene.keyframe import grip_qpos, load_grip_data
from mjx_chop.scene.layout import StickLayout, layout_from_support

STYLE = "1,1,2"
CLEAR = 1e-4  # m: deepest hand-geom penetration into a stick allowed for a candidate
X_CANDIDATES = ((0.12, 0.10, 0.03), (0.10, 0.08, 0.06), (0.12, 0.12, 0.09), (0.09, 0.11, 0.12))


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_layout(rng: np.random.Generator, radius: float, length: float) -> StickLayout:
    """A layout drawn around the five-finger construction without a web (support near the
    middle finger's base, stick 2 distal and palmar)."""
    support = np.array([0.08, 0.0, -0.03]) + rng.normal(0, 0.015, 3)
    d2 = unit(np.array([0.9, -0.1, -0.4]) + rng.normal(0, 0.2, 3))
    side = unit(np.array([0.0, 0.5, 0.85]) + rng.normal(0, 0.5, 3))
    side = unit(side - side.dot(d2) * d2)
    return layout_from_support(support, d2, side, rng.uniform(0.03, 0.1), rng.uniform(0.015, 0.04), radius, length)


def main(global_seeds: int = 4, per_seed: int = 256, x_draws: int = 24) -> dict:
    spec_red, info = build_spec(reduced_config(morphology="trifinger"))
    ik = GripIK(spec_red.compile(), info)
    spec, _ = build_spec(SceneConfig(morphology="trifinger"))
    m = spec.compile()
    style = parse_style(STYLE, 3)
    sa = ik.style_arrays(style)
    solve = jax.jit(jax.vmap(lambda x, s, r, a: ik.solve(x, s, (r, a))))

    def holds(layouts: list[StickLayout], xs: np.ndarray, seconds: float) -> list[dict]:
        """IK of each (layout, x), then the hold of each reached pose clear of the sticks."""
        n = len(xs)
        batch = jax.tree.map(lambda a: jnp.broadcast_to(a, (n,) + a.shape), sa)
        res = jax.tree.map(np.asarray, solve(jnp.asarray(xs, jnp.float32), batch,
                                             jnp.asarray(np.stack([l.rear for l in layouts]), jnp.float32),
                                             jnp.asarray(np.stack([l.axis for l in layouts]), jnp.float32)))
        out = []
        for j in range(n):
            if res.residual[j].max() >= REACHED or res.penetration[j].max() > 5e-4:
                continue
            qpos = grip_qpos(m, info, layouts[j], dict(zip(ik.kin.joint_names, map(float, res.q[j]))))
            pen = P.hand_stick_penetration(m, qpos)["max_segment_penetration_m"]
            if pen > CLEAR:
                continue
            drift = P.hold_drift(spec, m, info, qpos, style, seconds)
            out.append({"drift_m": float(drift.max()), "layout": layouts[j], "x": xs[j], "penetration_m": pen})
        return sorted(out, key=lambda r: r["drift_m"])

    stage1 = []
    for seed in range(global_seeds):
        rng = np.random.default_rng(seed)
        lays = [random_layout(rng, ik.layout.radius, ik.layout.length) for _ in range(per_seed)]
        lays_x = [l for l in lays for _ in X_CANDIDATES]
        stage1 += holds(lays_x, np.tile(np.asarray(X_CANDIDATES), (per_seed, 1)), 5.0)
        best_so_far = f"{1e3 * min(r['drift_m'] for r in stage1):.1f} mm" if stage1 else "-"
        print(f"global seed {seed}: {len(stage1)} clear reached poses so far, best 5-s drift {best_so_far}", flush=True)
    layout = ik.layout  # the shipped one (scene.layout.default_stick_layout)
    shipped = load_grip_data("trifinger")
    x0 = np.array([shipped["x_m"][f] for f in ik.fingers])
    rng = np.random.default_rng(200)
    x_all = np.round(np.concatenate([x0[None], x0 + rng.uniform(-0.004, 0.004, (x_draws, 3))]), 4)
    x_all[0] = x0
    stage3 = []
    for x in x_all:
        res = jax.tree.map(np.asarray, P.solve_styles(ik, [style], x[None]))
        if res.residual[0].max() >= REACHED:
            continue
        qpos = P.scene_qpos(m, ik, res.q[0])
        drift = P.hold_drift(spec, m, info, qpos, style, 10.0)
        noise = {}
        for sigma in (1e-6, 1e-4):
            nrng = np.random.default_rng(0)
            noise[str(sigma)] = float(np.mean([
                P.hold_drift(spec, m, info, P.scene_qpos(m, ik, res.q[0] + nrng.normal(0, sigma, res.q[0].shape)),
                             style, 10.0).max() < P.HOLD_BOUND for _ in range(5)]))
        stage3.append({"x_m": x.tolist(), "drift_10s_m": drift.tolist(),
                       "penetration_m": P.hand_stick_penetration(m, qpos)["max_segment_penetration_m"],
                       "held_share_under_pose_noise": noise})
        print(f"x {x.tolist()}: 10-s drift {np.round(1e3 * drift, 1).tolist()} mm, held under noise {noise}", flush=True)
    held = [r for r in stage3 if max(r["drift_10s_m"]) < P.HOLD_BOUND]
    first = stage3[0] if stage3 and stage3[0]["x_m"] == x0.tolist() else None
    result = {"style": STYLE, "rear_m": layout.rear.tolist(), "axis": layout.axis.tolist(), "x_m": x0.tolist(),
              "shipped": first,
              "global": {"layouts": global_seeds * per_seed, "clear_reached_poses": len(stage1),
                         "held_5s_under_20mm": sum(r["drift_m"] < P.HOLD_BOUND for r in stage1),
                         "best_5s_drift_m": min((r["drift_m"] for r in stage1), default=None)},
              "x_neighbourhood": {"draws": x_draws, "reached": len(stage3) - (first is not None),
                                  "held_10s": len(held) - (first is not None and first in held), "rows": stage3},
              "provenance": provenance(" ".join(["experiments/trifinger_layout.py", *sys.argv[1:]]))}
    path = write_json(result, "experiments/results/trifinger_layout.json")
    print(f"shipped layout and x: {first}; x neighbourhood: {result['x_neighbourhood']['held_10s']} of "
          f"{result['x_neighbourhood']['reached']} reached hold 10 s → {path}")
    return result


if __name__ == "__main__":
    main()
