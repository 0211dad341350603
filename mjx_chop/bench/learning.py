"""Does the tracking PPO learn? Trained vs zero-action score on one grip, with its curve.

``mjx-chop tracking-learns [--budget cpu] [--seed 0]`` → ``experiments/results/
tracking_learns.{json,png}``. The standard style's IK grip at default x, its hand reference
opening the way the hand moves when the sticks open in physics (``control/opening.py``; the
search and the open-loop score of its direction are recorded too); the trainer of
``control/ppo.py`` at the named budget; after every jitted call (``epochs_per_call`` epochs) the
deterministic policy is scored exactly as the BO scores a grip (``Trainer.evaluate``: mean
reward per step over the three maneuvers, 0 after a lost grip). The zero-action score is the
same evaluation with every policy weight set to 0 (policy mean 0: the PD targets stay q*). At
the cpu budget ``Trainer.init`` warm-starts the policy on the searched open-loop drive (curve
point 0 is that policy); the wall time reported counts the search, the init and PPO.
"""
from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.control.opening import OpeningSearch, play_direction, search_opening, with_opening
from mjx_chop.control.ppo import budget as ppo_budget, make_train
from mjx_chop.control.tracking import TrackingConfig, TrackingEnv, stack_grips
from mjx_chop.io import provenance, write_json


def feed_forward(env: TrackingEnv, grip, scale: float) -> dict:
    """The open-loop policy that plays the hand reference itself: δq(t) = scale · (q̃(t) − q̃(0))
    through the env's low-pass filter (the action inverts it, clipped at the action limit).
    Scored like ``Trainer.evaluate`` (mean reward per step, 0 after a lost grip), with the mean
    of each reward term while the grip lasts. scale 0 is the zero-action policy. It tells whether
    moving the hand the way the reference moves also moves the sticks the way theirs move."""
    c = env.config
    T = c.episode_steps
    dq = grip.q_hand_ref - grip.q_hand_ref[:, :1]  # (M, T+pad, n_hand)

    def one(maneuver):
        s = env.reset(jax.random.key(0), grip, maneuver)

        def body(carry, t):
            s, alive = carry
            nxt = env.step(s, env.action_for(scale * dq[maneuver, t], s.info["delta"]), grip)
            terms = {k: nxt.metrics[k] for k in nxt.metrics if k.startswith("reward/")}
            out = (nxt.reward * alive, alive, terms)
            alive = alive * (1.0 - nxt.done * (1.0 - nxt.info["truncation"]))
            return (nxt, alive), out

        _, (reward, alive, terms) = jax.lax.scan(body, (s, jnp.ones(())), jnp.arange(1, T + 1))
        n = jnp.maximum(jnp.sum(alive), 1.0)
        return jnp.sum(reward) / T, jnp.sum(alive), {k: jnp.sum(v * alive) / n for k, v in terms.items()}

    score, survived, terms = jax.jit(jax.vmap(one))(jnp.arange(env.n_maneuvers))
    return {"scale": scale, "score": float(jnp.mean(score)), "per_maneuver": np.asarray(score).tolist(),
            "survived": np.asarray(survived).tolist(),
            "mean_terms": {k: float(jnp.mean(v)) for k, v in terms.items()}}


def zero_policy(params):
    """The same parameters with the policy's weights at 0: its mean action is 0 everywhere."""
    return params.replace(policy=jax.tree.map(jnp.zeros_like, params.policy))


def open_loop_opening(env: TrackingEnv, grip, direction: np.ndarray, lead_steps: int) -> dict:
    """Full and stick-only scores of the open-loop opening δq(t) = v·φ(t + lead)/φ_max on ``grip``."""
    v = jnp.asarray(direction, jnp.float32)
    sticks, full, _ = jax.jit(jax.vmap(lambda m: play_direction(env, grip, v, m, lead_steps)))(jnp.arange(env.n_maneuvers))
    T = env.config.episode_steps
    return {"score": float(jnp.mean(jnp.sum(full, axis=1)) / T), "stick_score": float(jnp.mean(jnp.sum(sticks, axis=1)) / T),
            "per_maneuver": (np.asarray(jnp.sum(full, axis=1)) / T).tolist()}


def run(budget: str = "cpu", seed: int = 0, out: str | None = "experiments/results/tracking_learns.json",
        command: str = "", search: OpeningSearch = OpeningSearch(), ppo_changes: dict | None = None) -> dict:
    """Train and score; ``ppo_changes`` overrides fields of the named budget (for trials)."""
    from mjx_chop.jobs.grips import default_grip

    env = TrackingEnv(TrackingConfig())
    cfg = ppo_budget(budget, **(ppo_changes or {}))
    origin = provenance(command, {"ppo": cfg.__dict__, "tracking": env.config.to_dict(),
                                  "opening_search": dataclasses.asdict(search)})  # the code at start
    static = stack_grips([default_grip(env, "standard", hand_reference="static")])
    t_search = time.perf_counter()
    opening = search_opening(env, static, search, progress=True)
    search_s = time.perf_counter() - t_search
    grip = jax.tree.map(lambda a: a[0], with_opening(env, static, opening.dq_dphi, opening.direction,
                                                     search.lead_steps))
    open_loop = open_loop_opening(env, grip, opening.direction[0], search.lead_steps)
    print(f"opening search ({search_s:.0f} s): stick score {opening.zero_stick_score[0]:.4f} (still hand) → "
          f"{opening.stick_score[0]:.4f}; its direction played open-loop scores {open_loop['score']:.4f}")
    tr = make_train(env, cfg)
    init = jax.jit(tr.init)
    run_epochs = jax.jit(tr.run_epochs)
    evaluate = jax.jit(tr.evaluate)
    t_init = time.perf_counter()
    ts = jax.block_until_ready(init(jax.random.key(seed), grip))  # with the imitation warm start, if configured
    init_s = time.perf_counter() - t_init
    zero = evaluate(ts.normalizer, zero_policy(ts.params), grip)
    zero_score = float(zero.score)
    reference_play = [feed_forward(env, grip, s) for s in (0.0, 0.5, 1.0)]
    for r in reference_play:
        print(f"hand reference played open-loop × {r['scale']}: score {r['score']:.4f}, mean terms "
              + ", ".join(f"{k.split('/')[1]} {v:.3f}" for k, v in r["mean_terms"].items()))
    curve = [{"epoch": 0, "env_steps": 0, "wall_s": 0.0, "eval_score": float(evaluate(ts.normalizer, ts.params, grip).score)}]
    train_reward: list[float] = []
    print(f"zero-action score {zero_score:.4f} (per maneuver {np.round(np.asarray(zero.per_maneuver), 4).tolist()}); "
          f"policy at the start of PPO {curve[0]['eval_score']:.4f} (init {init_s:.0f} s"
          f"{', imitation warm start' if cfg.imitation_steps else ''})")
    t0 = time.perf_counter()
    n_calls = cfg.num_epochs // cfg.epochs_per_call
    for call in range(n_calls):
        ts, metrics = run_epochs(ts, grip)
        metrics = jax.tree.map(np.asarray, metrics)
        train_reward += [float(v) for v in metrics["reward"]]
        ev = evaluate(ts.normalizer, ts.params, grip)
        wall = time.perf_counter() - t0
        steps = int(metrics["env_steps"][-1])
        curve.append({"epoch": int(ts.epoch), "env_steps": steps, "wall_s": wall, "eval_score": float(ev.score),
                      "eval_per_maneuver": np.asarray(ev.per_maneuver).tolist(),
                      "eval_survived": np.asarray(ev.survived).tolist(),
                      "train_reward_per_step": float(np.mean(metrics["reward"])),
                      "train_lost_per_step": float(np.mean(metrics["lost"]))})
        eta = wall / (call + 1) * (n_calls - call - 1)
        print(f"epoch {int(ts.epoch):4d}/{cfg.num_epochs}  {steps / wall:,.0f} samples/s  "
              f"reward/step {np.mean(metrics['reward']):.4f}  eval score {float(ev.score):.4f}  ETA {eta:.0f} s",
              flush=True)
    final = curve[-1]["eval_score"]
    result = {"trained_score": final, "zero_action_score": zero_score, "ratio": final / max(zero_score, 1e-9),
              "initial_score": curve[0]["eval_score"], "train_wall_s": curve[-1]["wall_s"],
              "init_wall_s": init_s, "total_wall_s": search_s + init_s + curve[-1]["wall_s"], "budget": budget,
              "seed": seed, "curve": curve, "train_reward_per_epoch": train_reward,
              "zero_action_per_maneuver": np.asarray(zero.per_maneuver).tolist(),
              "hand_reference_open_loop": reference_play,
              "opening_search": {"stick_score": float(opening.stick_score[0]),
                                 "zero_stick_score": float(opening.zero_stick_score[0]),
                                 "fit_r2": float(opening.fit_r2[0]), "wall_s": search_s,
                                 "direction_rad": opening.direction[0].tolist(),
                                 "dq_dphi": opening.dq_dphi[0].tolist(),
                                 "best_per_iteration": opening.history[:, 0].tolist()},
              "open_loop_opening": open_loop,
              "provenance": origin}
    print(f"trained score {final:.4f} vs zero-action {zero_score:.4f}: ratio {result['ratio']:.2f} "
          f"({result['total_wall_s']:.0f} s: opening search {search_s:.0f}, init {init_s:.0f}, PPO "
          f"{result['train_wall_s']:.0f})")
    if out:
        write_json(result, out)
        plot(result, out.replace(".json", ".png"))
    return result


def plot(result: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = result["curve"]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].plot([r["env_steps"] / 1e3 for r in c], [r["eval_score"] for r in c], "o-", label="trained policy (deterministic)")
    ax[0].axhline(result["zero_action_score"], color="gray", ls="--", label="zero action")
    if "open_loop_opening" in result:
        ax[0].axhline(result["open_loop_opening"]["score"], color="tab:green", ls=":",
                      label="open-loop opening (search)")
    ax[0].set_xlabel("env steps (k)")
    ax[0].set_ylabel("score (mean reward per step)")
    ax[0].legend()
    ax[1].plot(result["train_reward_per_epoch"])
    ax[1].set_xlabel("epoch")
    ax[1].set_ylabel("training reward per step (with exploration)")
    fig.suptitle(f"tracking PPO, standard grip, budget {result['budget']}, seed {result['seed']}")
    fig.tight_layout()
    from mjx_chop.io import atomic_write_bytes
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
