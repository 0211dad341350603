"""What the relocation reward pays for carrying, per object-orientation reference (issue 12).

Loads a finished relocation run's setup (``runs/relocate/STYLE/setup.npz`` and its
``config.json``), rebuilds its 50 held-out tasks and plays the open-loop plan (zero action) once
per ``RelocationConfig.object_rot_reference`` ("plan": the planner's orientation throughout;
"grasp": replanned on the object as grasped, from the plan's first carry step). The physics is
the same in both (the reference changes the reward and the observation, not the targets), so
the comparison is of what each reward pays on the same motions: per phase, the mean reward per
step and the mean obj_rot term over the tasks whose box was carried and over those where it was
not (``judge``'s "carried"), and the carried/not ratio of the carry phase's reward. Where the run
folder holds a policy (``policy.msgpack``), the same for the policy under the run's own reference
(its observations depend on it), per phase over all tasks: what PPO gains against the open loop.

Run: .venv/bin/python experiments/relocation_object_reference.py [RUN_DIR]  (default
runs/relocate/standard; about 3 minutes on 2 cores) →
experiments/results/relocation_object_reference.json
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

from mjx_chop.control.relocation import PHASES, OBJECT_ROT_REFERENCES, REWARD_SCALES, RelocationEnv, Tasks, judge, make_tasks
from mjx_chop.io import provenance, write_json
from mjx_chop.jobs.relocate import POLICY, SETUP, RelocateRunConfig, relocation_program, load_policy, load_setup

OUT = "experiments/results/relocation_object_reference.json"


def play(env: RelocationEnv, tasks: Tasks, steps: int, policy=None) -> dict[str, np.ndarray]:
    """Every task from t = 0 with zero action (``policy`` None) or ``policy(obs)``, without
    resets: per step (steps, N) the reward and each reward term; the object's centre
    (steps, N, 3) and speed for ``judge``."""
    n = tasks.n_tasks
    bank = dataclasses.replace(tasks, start_task=jnp.arange(n, dtype=jnp.int32), start_t=jnp.zeros(n, jnp.int32),
                               episode_len=jnp.asarray(10 ** 6, jnp.int32))

    @jax.jit
    def run(bank):
        start = jax.vmap(env.reset, in_axes=(None, None, 0))(jax.random.key(0), bank, jnp.arange(n))

        def body(s, _):
            action = jnp.zeros((n, env.action_size)) if policy is None else policy(s.obs)
            nxt = jax.vmap(env.step, in_axes=(0, 0, None))(s, action, bank)
            pos, _, vel = jax.vmap(env.object_world)(nxt.pipeline_state)
            terms = {k: nxt.metrics[f"reward/{k}"] for k in REWARD_SCALES}
            return nxt, (nxt.reward, terms, pos, jnp.linalg.norm(vel, axis=-1))

        _, out = jax.lax.scan(body, start, None, length=steps)
        return out

    reward, terms, pos, speed = run(bank)
    return {"reward": np.asarray(reward), "terms": {k: np.asarray(v) for k, v in terms.items()},
            "object_pos": np.asarray(pos), "object_speed": np.asarray(speed)}


def per_phase(values: np.ndarray, tasks: Tasks, rows: np.ndarray) -> dict[str, float | None]:
    """Mean of ``values`` (steps, N; step j holds t = j + 1) over the steps of each phase of the
    tasks ``rows`` selects, up to each plan's end."""
    phase = np.asarray(tasks.phase)  # (N, L)
    n_steps = np.asarray(tasks.n_steps)
    out = {}
    for k, name in enumerate(PHASES):
        picked = []
        for i in np.flatnonzero(rows):
            t = np.arange(1, min(n_steps[i], values.shape[0] + 1))
            picked.append(values[t - 1, i][phase[i, t] == k])
        picked = np.concatenate(picked) if picked else np.zeros(0)
        out[name] = round(float(np.mean(picked)), 5) if picked.size else None
    return out


def main() -> None:
    run_dir = sys.argv[1] if len(sys.argv) > 1 else "runs/relocate/standard"
    with open(os.path.join(run_dir, "config.json")) as f:
        config = RelocateRunConfig.from_dict(json.load(f))
    origin = provenance(" ".join(sys.argv), {"run_dir": run_dir, "run": config.to_dict()})
    t0 = time.perf_counter()
    rows = []
    carried = None
    for reference in OBJECT_ROT_REFERENCES:
        cfg = dataclasses.replace(config, env=dataclasses.replace(config.env, object_rot_reference=reference))
        s = load_setup(os.path.join(run_dir, SETUP), cfg)
        env = s["env"]
        tasks = make_tasks(env, s["grip"], s["eval_plans"], jax.random.fold_in(jax.random.key(cfg.seed), 2))
        steps = int(np.max(np.asarray(tasks.n_steps))) + env.config.settle_steps
        played = play(env, tasks, steps)
        verdict = judge(env, tasks, played)
        if carried is None:
            carried = verdict["carried"].astype(bool)
        judged = verdict["carry_judged"].astype(bool)
        held, left = carried & judged, ~carried & judged
        reward_carried = per_phase(played["reward"], tasks, held)
        reward_left = per_phase(played["reward"], tasks, left)
        carry_ratio = (reward_carried["relocate"] / reward_left["relocate"]
                       if reward_carried["relocate"] and reward_left["relocate"] else None)
        row = {"object_rot_reference": reference, "tasks": tasks.n_tasks, "carried": int(held.sum()),
               "not_carried": int(left.sum()), "relocated": int(verdict["success"].sum()),
               "reward_per_step_carried": reward_carried, "reward_per_step_not_carried": reward_left,
               "obj_rot_term_carried": per_phase(played["terms"]["obj_rot"], tasks, held),
               "obj_rot_term_not_carried": per_phase(played["terms"]["obj_rot"], tasks, left),
               "carry_reward_ratio_carried_over_not": None if carry_ratio is None else round(carry_ratio, 3)}
        everyone = np.ones(tasks.n_tasks, bool)
        row["open_loop_all_tasks"] = {"reward": per_phase(played["reward"], tasks, everyone),
                                      **{k: per_phase(v, tasks, everyone) for k, v in played["terms"].items()}}
        policy_path = os.path.join(run_dir, POLICY)
        if os.path.exists(policy_path) and reference == config.env.object_rot_reference:
            # the run's policy in its own env (its observations depend on the reference)
            tr = relocation_program(env, config.ppo())[0]
            state = load_policy(policy_path, env, tr)
            by_policy = play(env, tasks, steps, lambda obs: tr.policy_mean(state[0], state[1], obs))
            v = judge(env, tasks, by_policy)
            row["policy_all_tasks"] = {"relocated": int(v["success"].sum()), "carried": int((v["carried"] & judged).sum()),
                                       "reward": per_phase(by_policy["reward"], tasks, everyone),
                                       **{k: per_phase(x, tasks, everyone) for k, x in by_policy["terms"].items()}}
        rows.append(row)
        print(json.dumps({k: row[k] for k in ("object_rot_reference", "carried", "not_carried",
                                              "carry_reward_ratio_carried_over_not")}), flush=True)
    write_json({"rows": rows, "wall_s": round(time.perf_counter() - t0, 1), "provenance": origin}, OUT)


if __name__ == "__main__":
    main()
