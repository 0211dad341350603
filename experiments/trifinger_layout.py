"""Search for a tri-finger stick layout whose (1,1,2) grip the IK reaches and that holds.

    .venv/bin/python experiments/trifinger_layout.py  → experiments/results/trifinger_layout.json

The tri-finger hand's layout built like the five-finger one leaves the middle fingertip 19 mm
short of stick 2 at the style's default x. This script is how ``scene.layout.TRIFINGER_REAR`` /
``TRIFINGER_AXIS`` and the x of ``scene/data/grip_trifinger.json`` were chosen:

1. Global: random layouts (support point, stick-2 direction, side direction, spacing, rear
   overhang around the no-web construction), the IK at four x candidates each (batched, the
   layout passed as data), a 5-s passive hold in the full scene (press + soft release, native
   MuJoCo) for every reached pose with no hand geom inside a stick.
2. Local: layouts around the best global one (rear ends ±3 mm, axes ±0.03), 10-s holds.
3. x: the chosen layout with single IK solves (as ``mjx-chop keyframes`` solves) at x around
   the best pose; the x with the smallest 10-s drift, and its hold under 1e-6 / 1e-4 rad of
   noise on the pose (passive three-point holds are sensitive).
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
from mjx_chop.scene.keyframe import grip_qpos
from mjx_chop.scene.layout import StickLayout

STYLE = "1,1,2"
CLEAR = 1e-4  # m: deepest hand-geom penetration into a stick allowed for a candidate
X_CANDIDATES = ((0.12, 0.10, 0.03), (0.10, 0.08, 0.06), (0.12, 0.12, 0.09), (0.09, 0.11, 0.12))


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_layout(rng: np.random.Generator, radius: float, length: float) -> StickLayout:
    support = np.array([0.08, 0.0, -0.03]) + rng.normal(0, 0.015, 3)
    d2 = unit(np.array([0.9, -0.1, -0.4]) + rng.normal(0, 0.2, 3))
    side = unit(np.array([0.0, 0.5, 0.85]) + rng.normal(0, 0.5, 3))
    side = unit(side - side.dot(d2) * d2)
    rear2 = support - rng.uniform(0.03, 0.1) * d2
    tip1 = rear2 + length * d2 + 2.1 * radius * side
    rear1 = rear2 + rng.uniform(0.015, 0.04) * side
    return StickLayout(np.stack([rear1, rear2]), np.stack([unit(tip1 - rear1), d2]), radius, length)


def main(global_seeds: int = 4, per_seed: int = 256, local: int = 128, x_draws: int = 24) -> dict:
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
    best = min(stage1, key=lambda r: r["drift_m"])
    rng = np.random.default_rng(100)
    lays = [best["layout"]] + [StickLayout(best["layout"].rear + rng.normal(0, 0.003, (2, 3)),
                                           unit(best["layout"].axis + rng.normal(0, 0.03, (2, 3))),
                                           ik.layout.radius, ik.layout.length) for _ in range(local - 1)]
    xs = np.concatenate([best["x"][None], best["x"] + rng.uniform(-0.004, 0.004, (local - 1, 3))])
    stage2 = holds(lays, xs, 10.0)
    chosen = stage2[0]
    layout = StickLayout(np.round(chosen["layout"].rear, 4), unit(np.round(chosen["layout"].axis, 4)),
                         ik.layout.radius, ik.layout.length)
    print(f"local: {len(stage2)} clear reached, best 10-s drift {1e3 * chosen['drift_m']:.1f} mm", flush=True)
    # stage 3: single solves, as ``mjx-chop keyframes`` makes the shipped pose
    ik_chosen = GripIK(spec_red.compile(), info, layout)
    rng = np.random.default_rng(200)
    x_all = np.round(np.concatenate([chosen["x"][None], chosen["x"] + rng.uniform(-0.004, 0.004, (x_draws, 3))]), 4)
    stage3 = []
    for x in x_all:
        res = jax.tree.map(np.asarray, P.solve_styles(ik_chosen, [style], x[None]))
        if res.residual[0].max() >= REACHED:
            continue
        qpos = P.scene_qpos(m, ik_chosen, res.q[0])
        drift = P.hold_drift(spec, m, info, qpos, style, 10.0)
        noise = {}
        for sigma in (1e-6, 1e-4):
            nrng = np.random.default_rng(0)
            noise[str(sigma)] = float(np.mean([
                P.hold_drift(spec, m, info, P.scene_qpos(m, ik_chosen, res.q[0] + nrng.normal(0, sigma, res.q[0].shape)),
                             style, 10.0).max() < P.HOLD_BOUND for _ in range(5)]))
        stage3.append({"x_m": x.tolist(), "drift_10s_m": drift.tolist(),
                       "penetration_m": P.hand_stick_penetration(m, qpos)["max_segment_penetration_m"],
                       "held_share_under_pose_noise": noise})
        print(f"x {x.tolist()}: 10-s drift {np.round(1e3 * drift, 1).tolist()} mm, held under noise {noise}", flush=True)
    held = [r for r in stage3 if max(r["drift_10s_m"]) < P.HOLD_BOUND]
    pick = min(held, key=lambda r: (-min(r["held_share_under_pose_noise"].values()), max(r["drift_10s_m"])))
    result = {"style": STYLE, "rear_m": layout.rear.tolist(), "axis": layout.axis.tolist(), "x_m": pick["x_m"],
              "drift_10s_m": pick["drift_10s_m"], "held_share_under_pose_noise": pick["held_share_under_pose_noise"],
              "global": {"layouts": global_seeds * per_seed, "clear_reached_poses": len(stage1),
                         "held_5s_under_20mm": sum(r["drift_m"] < P.HOLD_BOUND for r in stage1)},
              "local": {"layouts": local, "clear_reached_poses": len(stage2),
                        "held_10s_under_5mm": sum(r["drift_m"] < 0.005 for r in stage2)},
              "x_neighbourhood": {"reached": len(stage3), "held_10s": len(held), "rows": stage3},
              "provenance": provenance(" ".join(["experiments/trifinger_layout.py", *sys.argv[1:]]))}
    path = write_json(result, "experiments/results/trifinger_layout.json")
    print(f"layout rear {layout.rear.tolist()} axis {np.round(layout.axis, 4).tolist()}, x {pick['x_m']} → {path}")
    return result


if __name__ == "__main__":
    main()
