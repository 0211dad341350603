"""MJX-JAX throughput of the full standard scene under single-setting changes (batch 64).

Run: .venv/bin/python experiments/mjx_settings_ablation.py  (about 2 minutes on 2 cores)
"""
import mjx_chop, jax
from mjx_chop.scene import SceneConfig
from mjx_chop.sim.env import ChopsticksEnv, EnvConfig
from mjx_chop.bench.sim import backend_rate
base = SceneConfig()
for name, cfg in [("default", base), ("tips_pairs", base.replace(contact_set="tips")),
                  ("iter2_ls4", base.replace(iterations=2, ls_iterations=4)),
                  ("dt5ms_2sub", base.replace(sim_dt=0.005)), ("pyramidal", base.replace(cone="pyramidal"))]:
    env = ChopsticksEnv(EnvConfig(scene=cfg, impl="jax"))
    r = backend_rate(env, 64, 20)
    print(f"{name}: env steps/s {r['env_steps_per_s']:.0f} physics steps/s {r['physics_steps_per_s']:.0f} compile {r['compile_s']:.1f}s finite {r['finite']}", flush=True)
