"""MJX-JAX throughput of the full standard scene under single-setting changes (batch 64).

Run: .venv/bin/python experiments/mjx_settings_ablation.py  (about 2 minutes on 2 cores)
→ experiments/results/mjx_settings_ablation.json
"""
from __future__ import annotations

import sys

import mjx_chop  # noqa: F401  (XLA CPU flags before jax starts)
from mjx_chop.bench.sim import backend_rate
from mjx_chop.io import provenance, write_json
from mjx_chop.scene import SceneConfig
from mjx_chop.sim.env import ChopsticksEnv, EnvConfig

BATCH, STEPS = 64, 20
OUT = "experiments/results/mjx_settings_ablation.json"


def main() -> None:
    base = SceneConfig()
    settings = [("default", base), ("tips_pairs", base.replace(contact_set="tips")),
                ("iter2_ls4", base.replace(iterations=2, ls_iterations=4)),
                ("dt5ms_2sub", base.replace(sim_dt=0.005)), ("pyramidal", base.replace(cone="pyramidal"))]
    origin = provenance(" ".join(sys.argv), {"batch": BATCH, "steps": STEPS,
                                             "settings": {n: c.to_dict() for n, c in settings}})
    rows = []
    for name, cfg in settings:
        r = backend_rate(ChopsticksEnv(EnvConfig(scene=cfg, impl="jax")), BATCH, STEPS)
        rows.append({"setting": name, "env_steps_per_s": r["env_steps_per_s"],
                     "physics_steps_per_s": r["physics_steps_per_s"], "compile_s": r["compile_s"],
                     "finite": bool(r["finite"])})
        print(f"{name}: env steps/s {r['env_steps_per_s']:.0f} physics steps/s {r['physics_steps_per_s']:.0f} "
              f"compile {r['compile_s']:.1f}s finite {r['finite']}", flush=True)
    write_json({"rows": rows, "provenance": origin}, OUT)


if __name__ == "__main__":
    main()
