"""How much the open-loop relocations depend on tiny perturbations (issue 12).

Loads a finished relocation run (``runs/relocate/STYLE``: config, setup, ``policy.msgpack``),
rebuilds its held-out tasks and plays every task from t = 0 with the action set to Gaussian
noise of a given size (action units: 0.05 rad on a finger target before the 0.1 low-pass
filter, 0.01 rad on an arm target, 0.25 of the closing direction), several seeds each, then
the run's kept policy, alone and with the smaller noise. Per case: relocated and carried counts (``judge``) and the mean |action|.
If the open loop's count drops for noise far below anything a policy would notice, the single
deterministic open-loop replay is one draw of a chaotic outcome, and the baseline is its spread.

Run: .venv/bin/python experiments/relocation_open_loop_noise.py [RUN_DIR]  (about 4 minutes on
2 cores) → experiments/results/relocation_open_loop_noise.json
"""
from __future__ import annotations

import dataclasses
import json
import os
import sys
import time

import mjx_chop  # noqa: F401  (XLA CPU flags before jax starts)
import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.control.relocation import judge, make_tasks
from mjx_chop.io import provenance, write_json
from mjx_chop.jobs.relocate import POLICY, SETUP, RelocateRunConfig, relocation_program, load_policy, load_setup

OUT = "experiments/results/relocation_open_loop_noise.json"
NOISE = (0.0, 0.001, 0.01)  # action units (std per step and action)
SEEDS = (0, 1, 2)


def main() -> None:
    run_dir = sys.argv[1] if len(sys.argv) > 1 else "runs/relocate/standard"
    with open(os.path.join(run_dir, "config.json")) as f:
        config = RelocateRunConfig.from_dict(json.load(f))
    origin = provenance(" ".join(sys.argv), {"run_dir": run_dir, "run": config.to_dict(), "noise": NOISE, "seeds": SEEDS})
    t0 = time.perf_counter()
    s = load_setup(os.path.join(run_dir, SETUP), config)
    env = s["env"]
    tasks = make_tasks(env, s["grip"], s["eval_plans"], jax.random.fold_in(jax.random.key(config.seed), 2))
    n = tasks.n_tasks
    steps = int(np.max(np.asarray(tasks.n_steps))) + env.config.settle_steps
    bank = dataclasses.replace(tasks, start_task=jnp.arange(n, dtype=jnp.int32), start_t=jnp.zeros(n, jnp.int32),
                               episode_len=jnp.asarray(10 ** 6, jnp.int32))
    tr = relocation_program(env, config.ppo())[0]
    normalizer, params = load_policy(os.path.join(run_dir, POLICY), env, tr)

    @jax.jit
    def play(key: jax.Array, scale: jax.Array, use_policy: jax.Array):
        start = jax.vmap(env.reset, in_axes=(None, None, 0))(jax.random.key(0), bank, jnp.arange(n))

        def body(state, k):
            action = scale * jax.random.normal(k, (n, env.action_size))
            action = action + use_policy * tr.policy_mean(normalizer, params, state.obs)
            nxt = jax.vmap(env.step, in_axes=(0, 0, None))(state, action, bank)
            pos, _, vel = jax.vmap(env.object_world)(nxt.pipeline_state)
            return nxt, (pos, jnp.linalg.norm(vel, axis=-1), nxt.reward, jnp.mean(jnp.abs(action)))

        return jax.lax.scan(body, start, jax.random.split(key, steps))[1]

    cases = [("noise", v, seed) for v in NOISE for seed in (SEEDS if v > 0 else (0,))]
    cases += [("policy", v, seed) for v in NOISE[:2] for seed in (SEEDS if v > 0 else (0,))]
    rows = []
    for kind, scale, seed in cases:
        pos, speed, reward, act = play(jax.random.key(seed), jnp.float32(scale), jnp.float32(kind == "policy"))
        v = judge(env, tasks, {"object_pos": pos, "object_speed": speed, "reward": reward})
        row = {"case": kind, "noise": scale, "seed": seed, "relocated": int(v["success"].sum()),
               "carried": int((v["carried"] & v["carry_judged"]).sum()), "mean_abs_action": float(np.mean(act)),
               "success": v["success"].astype(int).tolist()}
        rows.append(row)
        print({k: row[k] for k in ("case", "noise", "seed", "relocated", "carried")}, flush=True)
    summary = {}
    for kind in ("noise", "policy"):
        noisy = [r["relocated"] for r in rows if r["case"] == kind and r["noise"] > 0]
        summary[kind] = {"deterministic": next(r["relocated"] for r in rows if r["case"] == kind and r["noise"] == 0),
                         "noisy_mean": float(np.mean(noisy)), "noisy_min": int(min(noisy)), "noisy_max": int(max(noisy))}
    print(summary, flush=True)
    write_json({"tasks": n, "summary": {"open_loop": summary["noise"], "policy": summary["policy"]}, "rows": rows, "wall_s": round(time.perf_counter() - t0, 1), "provenance": origin}, OUT)


if __name__ == "__main__":
    main()
