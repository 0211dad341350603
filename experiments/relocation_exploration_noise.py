"""How the relocation survives the training's exploration noise (issue 12).

PPO explores with Gaussian noise on every action, σ 0.2 → 0.05 action units over the cpu
budget (``RelocateRunConfig.ppo``: 0.05 rad per unit on a finger target before the 0.1 low-pass
filter, 0.01 rad on an arm target, 0.25 of the closing direction). If the open-loop plan,
played with noise of that size, rarely carries the object, the training's carry-phase samples
mostly come from dropped objects and the policy cannot learn to hold one.

Loads a finished relocation run (``RUN_DIR``: config and setup), rebuilds its held-out tasks
and plays every task from t = 0 with zero mean action plus noise of each σ (two seeds each; σ 0:
the deterministic plan), judged by the evaluation protocol (``judge``). Per case: relocated,
carried, and the share of tasks whose episode would have ended (``done``: a stick or the object
lost) before the plan's end.

Run: .venv/bin/python experiments/relocation_exploration_noise.py [RUN_DIR]  (about 6 minutes
on 2 cores) → experiments/results/relocation_exploration_noise.json
"""
from __future__ import annotations

import json
import os
import sys
import time

import mjx_chop  # noqa: F401  (XLA CPU flags before jax starts)
import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.control.relocation import judge, make_tasks, play_tasks
from mjx_chop.io import provenance, write_json
from mjx_chop.jobs.relocate import SETUP, RelocateRunConfig, load_setup

OUT = "experiments/results/relocation_exploration_noise.json"
SIGMAS = (0.0, 0.02, 0.05, 0.1, 0.2)  # action units (std per step and action)
SEEDS = (0, 1)


def main() -> None:
    run_dir = sys.argv[1] if len(sys.argv) > 1 else "runs/relocate/standard"
    with open(os.path.join(run_dir, "config.json")) as f:
        config = RelocateRunConfig.from_dict(json.load(f))
    ppo = config.ppo()
    origin = provenance(" ".join(sys.argv), {"run_dir": run_dir, "run": config.to_dict(), "sigmas": SIGMAS, "seeds": SEEDS})
    t0 = time.perf_counter()
    s = load_setup(os.path.join(run_dir, SETUP), config)
    env = s["env"]
    tasks = make_tasks(env, s["grip"], s["eval_plans"], jax.random.fold_in(jax.random.key(config.seed), 2))
    steps = int(np.max(np.asarray(tasks.n_steps))) + env.config.settle_steps
    play = jax.jit(lambda key, sigma: play_tasks(env, tasks, None, steps, noise=(key, sigma)))
    n_steps = np.asarray(tasks.n_steps)
    rows = []
    for sigma in SIGMAS:
        for seed in (SEEDS if sigma > 0 else (0,)):
            played = play(jax.random.key(seed), jnp.float32(sigma))
            v = judge(env, tasks, played)
            done = np.asarray(played["done"]) > 0  # (steps, N); step j holds t = j + 1
            # the plan's last step t = n − 1 (index n − 2) ends every episode: earlier is a loss
            ended = np.array([done[:n - 2, i].any() for i, n in enumerate(n_steps)])
            row = {"sigma": sigma, "seed": seed, "relocated": int(v["success"].sum()),
                   "carried": int((v["carried"] & v["carry_judged"]).sum()), "carry_judged": int(v["carry_judged"].sum()),
                   "ended_early_share": float(ended.mean()), "reward_per_step": float(np.mean(v["reward_per_step"]))}
            rows.append(row)
            print(row, flush=True)
    summary = [{"sigma": sg, "relocated_mean": float(np.mean([r["relocated"] for r in rows if r["sigma"] == sg])),
                "carried_mean": float(np.mean([r["carried"] for r in rows if r["sigma"] == sg])),
                "ended_early_share_mean": float(np.mean([r["ended_early_share"] for r in rows if r["sigma"] == sg]))}
               for sg in SIGMAS]
    write_json({"tasks": int(tasks.n_tasks), "training_sigma": [ppo.sigma_start, ppo.sigma_end], "summary": summary,
                "rows": rows, "wall_s": round(time.perf_counter() - t0, 1), "provenance": origin}, OUT)


if __name__ == "__main__":
    main()
