"""What each part of a trained relocation policy's action does for the relocations (issue 12).

Loads a finished relocation run (``RUN_DIR``: config, ``setup.npz``, ``policy.msgpack``) and plays
its kept policy on the held-out tasks by the run's evaluation protocol (every task from t = 0,
``eval_replays`` plays: one deterministic, the others with ``eval_noise`` on every action, the
perturbations drawn as in the run), once as kept and once with each group of its action channels
set to zero (the open loop's action there; a group the kept policy has off already, as the arm
with ``select_arm_off``, is listed under ``already_off``):

- ``hand``: the δq on the hand's joint targets (``n_hand`` channels);
- ``arm``: the δq on the arm's servo targets (7 channels; only where ``arm_action_scale`` > 0);
- ``close``: the closing action along the grip's closing direction (1 channel; only where
  ``close_action_scale`` > 0).

Per case: the mean success over the replays on all tasks and split by whether the task's
approach brings the wrist yaw to its range (``relocation_failures.approach_features``), and the
same for the open loop, with a bar figure.

Run: .venv/bin/python experiments/relocation_action_channels.py [RUN_DIR]  (default
runs/relocate/standard; about 2 minutes per case on 2 cores) →
experiments/results/relocation_action_channels.json and .png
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

from mjx_chop.control.relocation import make_tasks
from mjx_chop.io import provenance, save_figure, write_json
from mjx_chop.jobs.relocate import MEAN_LAYER, POLICY, SETUP, RelocateRunConfig, evaluate, load_policy, load_setup, relocation_program

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from relocation_failures import approach_features  # noqa: E402

OUT = "experiments/results/relocation_action_channels"


def main() -> None:
    run_dir = sys.argv[1] if len(sys.argv) > 1 else "runs/relocate/standard"
    with open(os.path.join(run_dir, "config.json")) as f:
        config = RelocateRunConfig.from_dict(json.load(f))
    origin = provenance(" ".join(sys.argv), {"run_dir": run_dir, "run": config.to_dict()})
    s = load_setup(os.path.join(run_dir, SETUP), config)
    env = s["env"]
    key = jax.random.key(config.seed)
    tasks = make_tasks(env, s["grip"], s["eval_plans"], jax.random.fold_in(key, 2))
    limit = approach_features(s["eval_plans"], env.config.scene.ctrl_dt)["wrist_yaw_at_limit_share"] > 0
    tr = relocation_program(env, config.ppo())[0]
    state = load_policy(os.path.join(run_dir, POLICY), env, tr)
    head = state[1].policy["params"][MEAN_LAYER]
    groups, already_off = {}, []
    for name, mask in env.action_channels.items():  # a part the kept policy has switched off already is not replayed
        if np.any(np.asarray(head["kernel"])[:, mask]) or np.any(np.asarray(head["bias"])[mask]):
            groups[name] = mask
        else:
            already_off.append(name)
    replays = {"replays": config.eval_replays, "noise": config.eval_noise, "key": jax.random.fold_in(key, 5)}

    def summary(result: dict) -> dict:
        share = np.asarray(result["replays"]["task_success_share"]) if "replays" in result else np.asarray(result["success"], float)
        return {"success": float(share.mean()), "wrist_limit_tasks": float(share[limit].mean()) if limit.any() else None,
                "other_tasks": float(share[~limit].mean()) if (~limit).any() else None,
                "task_success_share": share.round(4).tolist()}

    cases = {"open_loop": None, "as_kept": np.ones(env.action_size, bool)}
    cases |= {f"without_{name}": ~mask for name, mask in groups.items()}
    rows = {}
    for name, keep in cases.items():
        t = time.perf_counter()
        if keep is None:
            result = evaluate(env, tasks, **replays)
        else:
            kept = jnp.asarray(keep, jnp.float32)
            result = evaluate(env, tasks, lambda n, p, o: kept * tr.policy_mean(n, p, o), state, **replays)
        rows[name] = summary(result)
        print(f"{name:16s} success {rows[name]['success']:.3f}  wrist-limit tasks ({int(limit.sum())}) "
              f"{rows[name]['wrist_limit_tasks']:.3f}  others {rows[name]['other_tasks']:.3f}  "
              f"({time.perf_counter() - t:.0f} s)", flush=True)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    names = list(rows)
    x = np.arange(len(names))
    for i, (part, label) in enumerate((("success", "all"), ("wrist_limit_tasks", f"wrist yaw at its range ({int(limit.sum())})"),
                                       ("other_tasks", f"others ({int((~limit).sum())})"))):
        ax.bar(x + (i - 1) * 0.27, [rows[n][part] or 0.0 for n in names], 0.27, label=label)
    ax.set_xticks(x, [n.replace("_", " ") for n in names], rotation=15)
    ax.set_ylabel("held-out relocations (mean over replays)")
    ax.set_title(f"kept policy, action channels zeroed ({tasks.n_tasks} held-out tasks)")
    ax.legend(fontsize=8)
    save_figure(fig, OUT + ".png")
    write_json({"tasks": int(tasks.n_tasks), "wrist_limit_tasks": int(limit.sum()), "replays": config.eval_replays,
                "eval_noise": config.eval_noise, "channels": {k: int(v.sum()) for k, v in env.action_channels.items()},
                "already_off": already_off,
                "cases": rows, "provenance": origin}, OUT + ".json")


if __name__ == "__main__":
    main()
