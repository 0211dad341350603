"""Gripping-pose optimization end to end (paper Alg. 1): BO over contact positions x, IK to a
hand pose, PPO on the open-close maneuvers as the evaluation, score back to the BO.

``run_grip(config, out_dir)`` is the main job (``make grip``). After every BO round it writes an
atomic checkpoint (``checkpoint.json``: the config and the full history); a run started again
with the same config resumes from it and ends with the same history as an uninterrupted run
(evaluation k trains with key fold_in(seed, k); proposals depend only on the history).
"""
from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import shutil
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop import distributed
from mjx_chop.io import atomic_write_bytes, atomic_write_text, provenance, save_figure, save_gif, write_json
from mjx_chop.control.ppo import PPO_FIELDS_ADDED, PPOConfig, budget as ppo_budget, make_train, ppo_config_from_dict
from mjx_chop.control.tracking import TrackingConfig, TrackingEnv
from mjx_chop.errors import ConfigError, unknown
from mjx_chop.grip.bo import BayesOpt, BOConfig
from mjx_chop.grip.ik import REACHED, GripIK
from mjx_chop.grip.pose import pose_record
from mjx_chop.grip.styles import Style, parse_style
from mjx_chop.control.opening import OpeningSearch
from mjx_chop.jobs.grips import HAND_REFERENCES, grips_from_ik

CHECKPOINT = "checkpoint.json"


@dataclasses.dataclass(frozen=True)
class GripRunConfig:
    """Everything that changes a grip-optimization result; saved as ``config.json``."""

    style: str = "1,1,1,2,0"
    budget: str = "cpu"
    seed: int = 0
    bo: BOConfig = BOConfig()
    tracking: TrackingConfig = dataclasses.field(default_factory=TrackingConfig)
    ppo: PPOConfig | None = None  # None → the named budget's PPOConfig
    hand_reference: str = "physical"  # q̃_hand: "physical" | "ik" | "static" (jobs.grips.grips_from_ik)
    opening: OpeningSearch = OpeningSearch()  # the physical opening's search

    def resolved_ppo(self) -> PPOConfig:
        return self.ppo if self.ppo is not None else ppo_budget(self.budget)

    def to_dict(self) -> dict[str, Any]:
        return {"style": self.style, "budget": self.budget, "seed": self.seed, "bo": dataclasses.asdict(self.bo),
                "tracking": self.tracking.to_dict(), "ppo": dataclasses.asdict(self.resolved_ppo()),
                "hand_reference": self.hand_reference, "opening": dataclasses.asdict(self.opening)}


def run_config_from_dict(d: dict[str, Any]) -> GripRunConfig:
    """The config a run folder's ``config.json`` holds; one this code would not write the same
    way (a run made by older code) is refused with the fields that differ."""
    try:
        d = d | {"ppo": PPO_FIELDS_ADDED | d["ppo"]}
        ppo = ppo_config_from_dict(d["ppo"])
        config = GripRunConfig(style=d["style"], budget=d["budget"], seed=int(d["seed"]), bo=BOConfig(**d["bo"]),
                               tracking=TrackingConfig.from_dict(d["tracking"]), ppo=ppo,
                               hand_reference=d["hand_reference"], opening=OpeningSearch(**d["opening"]))
    except (KeyError, TypeError) as exc:
        raise ConfigError(f"the run's config.json cannot be read by this code ({type(exc).__name__}: {exc}); "
                          "it was written by another version") from None
    diff = config_differences(config, d)
    if diff:
        raise ConfigError(f"the run's config.json differs from what this code writes for it (in: {', '.join(diff)}); "
                          "it was written by another version")
    return config


def config_differences(config: GripRunConfig, stored: dict[str, Any]) -> list[str]:
    """Top-level fields where ``stored`` (a JSON-read config) differs from ``config``."""
    want = json.loads(json.dumps(config.to_dict()))
    return sorted(k for k in set(want) | set(stored) if want.get(k) != stored.get(k))


def make_run_config(style: str, budget: str = "cpu", seed: Any = 0, **changes: Any) -> GripRunConfig:
    """Validated run config. ``style``: tuple text or name; ``seed``: an integer."""
    try:
        seed_int = int(seed)
        if str(seed).strip() != str(seed_int):
            raise ValueError
    except (TypeError, ValueError):
        raise ConfigError(f"seed={seed!r} is not an integer") from None
    ppo = ppo_budget(budget)  # validates the budget name
    tracking: TrackingConfig = changes.pop("tracking", TrackingConfig())
    if tracking.impl is None:  # record the backend actually used
        from mjx_chop.sim.backends import default_impl

        tracking = dataclasses.replace(tracking, impl=default_impl())
    s = parse_style(style, len(_finger_names(tracking)))
    cfg = GripRunConfig(style=",".join(map(str, s.contacts)), budget=budget, seed=seed_int,
                        tracking=tracking, ppo=changes.pop("ppo", None), **changes)
    cfg.bo.validate()
    cfg.opening.validate()
    if cfg.hand_reference not in HAND_REFERENCES:
        raise unknown("hand_reference", cfg.hand_reference, HAND_REFERENCES)
    (cfg.ppo or ppo).validate()
    return cfg


def _finger_names(tracking: TrackingConfig) -> tuple[str, ...]:
    from mjx_chop.scene.hand import MORPHOLOGIES

    return MORPHOLOGIES[tracking.scene.morphology]().finger_names


def run_dir_name(style: Style) -> str:
    return style.name if style.name else "-".join(map(str, style.contacts))


class GripPipeline:
    """Host-side holder of the compiled pieces for one (hand, tracking, PPO, batch) setting:
    the IK, the trainer and their jitted, vmapped functions (compiled once, reused by every BO
    round, every style and every seed)."""

    def __init__(self, tracking: TrackingConfig, ppo: PPOConfig, batch: int, layout: distributed.Layout | None = None,
                 split_candidates: bool = True):
        """``layout`` (default: this process's): with ``split_candidates`` and several shards the
        ``batch`` candidates of a BO round are split over the processes/devices (each trains
        ``batch / shards`` of them; batch must be a multiple); the results are gathered on every
        process. ``split_candidates=False``: every process trains its own rounds alone (grip-all,
        which splits styles instead)."""
        self.env = TrackingEnv(tracking)
        self.ik = GripIK(self.env.mj_model, self.env.info)
        self.trainer = make_train(self.env, ppo)
        self.batch = batch
        lay = distributed.layout() if layout is None else layout
        self.layout = lay if split_candidates and lay.shards > 1 else None
        v_init, v_run, v_eval = (jax.vmap(self.trainer.init), jax.vmap(self.trainer.run_epochs),
                                 jax.vmap(self.trainer.evaluate))
        if self.layout is not None:
            if batch % lay.shards:
                raise ConfigError(f"a BO round of {batch} candidates cannot be split over {lay.shards} data shards "
                                  f"({lay.num_processes} processes); choose a batch that is a multiple")
            from jax.sharding import PartitionSpec as P

            c = P(distributed.DATA_AXIS)  # every argument and result has the candidate axis first
            v_init, v_run, v_eval = (jax.shard_map(fn, mesh=lay.mesh, in_specs=c, out_specs=c, check_vma=False)
                                     for fn in (v_init, v_run, v_eval))
        self.init = jax.jit(v_init)
        self.run_epochs = jax.jit(v_run)
        self.evaluate = jax.jit(v_eval)

    def grips(self, style: Style, xs: np.ndarray, hand_reference: str = "physical",
              search: OpeningSearch = OpeningSearch()) -> tuple[Any, dict]:
        """IK for a batch of candidates xs (q, N) → stacked Grip and the IK result (numpy)."""
        return grips_from_ik(self.env, self.ik, style, xs, hand_reference, search)

    def train_and_score(self, keys: jax.Array, grip: Any, progress: Callable[[int, dict, float], None] | None = None):
        """Train one policy per candidate (vmapped) and score it. Returns (eval, curves, ts)."""
        c = self.trainer.config
        if self.layout is not None:  # the round's candidates split over the processes
            keys, grip = distributed.sharded((distributed.to_host(keys), distributed.to_host(grip)), self.layout)
        ts = self.init(keys, grip)
        curves: dict[str, list] = {}
        n_calls = c.num_epochs // c.epochs_per_call
        for call in range(n_calls):
            t0 = time.perf_counter()
            ts, metrics = self.run_epochs(ts, grip)
            metrics = distributed.to_host(metrics)  # (q, epochs_per_call)
            dt = time.perf_counter() - t0
            for k, v in metrics.items():
                curves.setdefault(k, []).append(v)
            if progress:
                progress(call + 1, {k: v[:, -1] for k, v in metrics.items()},
                         self.batch * c.samples_per_epoch * c.epochs_per_call / dt)
        curves = {k: np.concatenate(v, axis=1) for k, v in curves.items()}
        ev = self.evaluate(ts.normalizer, ts.params, grip)
        return distributed.to_host(ev), curves, distributed.to_host(ts)


def load_checkpoint(out_dir: str, config: GripRunConfig) -> list[dict]:
    """History from ``out_dir/checkpoint.json`` ([] if none). A checkpoint written for another
    config, or one that cannot be parsed, is refused with the reason."""
    path = os.path.join(out_dir, CHECKPOINT)
    if not os.path.exists(path):
        return []
    try:
        with open(path) as f:
            data = json.load(f)
        saved, history = data["config"], data["history"]
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise ConfigError(f"{path} is not a valid grip checkpoint ({e}); pass --overwrite to start over") from e
    diff = config_differences(config, saved)
    if diff:
        raise ConfigError(f"{path} was written for another config (differs in: {', '.join(diff)}); "
                          "pass --overwrite to replace it, or choose another --out")
    return history


def run_grip(config: GripRunConfig, out_dir: str, overwrite: bool = False, stop_after: int | None = None,
             pipeline: GripPipeline | None = None, log: Callable[[str], None] = print,
             artifacts: bool = True) -> list[dict]:
    """Run (or resume) the BO for one style; returns the history (one dict per evaluation).

    ``stop_after``: stop once this many evaluations are in the history (simulates an
    interruption; the next call resumes). ``artifacts``: write the pictures and tables at the end.
    """
    ppo = config.resolved_ppo()
    pipe = pipeline or GripPipeline(config.tracking, ppo, config.bo.batch)
    if pipe.batch != config.bo.batch:
        raise ConfigError(f"pipeline batch {pipe.batch} != bo.batch {config.bo.batch}")
    # candidates split over processes: all of them run the same BO (same history, same proposals),
    # each trains its share, the coordinator writes the run folder
    writer = pipe.layout is None or pipe.layout.is_coordinator
    if not writer:
        log = lambda message: None  # noqa: E731
    if overwrite and os.path.isdir(out_dir) and writer:
        shutil.rmtree(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    if pipe.layout is not None:
        distributed.barrier("grip: run folder ready")
    history = load_checkpoint(out_dir, config)
    if pipe.layout is not None:
        distributed.barrier("grip: checkpoint read")
    if writer:
        write_json(config.to_dict(), os.path.join(out_dir, "config.json"))
    style = parse_style(config.style, len(pipe.ik.fingers))
    touching = np.asarray(style.touching)
    bo = BayesOpt(np.full(len(touching), pipe.ik.x_range[0]), np.full(len(touching), pipe.ik.x_range[1]), config.bo,
                  capacity=max(16, config.bo.max_evals + config.bo.batch))
    x_default = pipe.ik.default_x(style)
    total = config.bo.max_evals
    pool = None
    if config.bo.feasible_pool:
        pool_x, pool_record = pipe.ik.feasible_pool(style, config.bo.feasible_pool, config.seed)
        if len(pool_x) < total:
            raise ConfigError(f"only {len(pool_x)} of {pool_record['drawn']} IK-checked layouts of style "
                              f"({config.style}) reach every contact, fewer than the {total} evaluations; "
                              "ask for a larger bo.feasible_pool or fewer evaluations")
        pool = pool_x[:, touching]
        if writer:
            write_json(pool_record | {"pool_x_m": np.round(pool_x, 5).tolist()}, os.path.join(out_dir, "feasible_pool.json"))
        log(f"feasible pool: {pool_record['feasible']} of {pool_record['drawn']} IK-checked layouts reach every "
            f"contact ({pool_record['seconds']:.0f} s)")
    t_start = time.perf_counter()
    done_at_start = len(history)
    while len(history) < total and (stop_after is None or len(history) < stop_after):
        k0 = len(history)
        q = config.bo.batch
        xs_hist = np.array([[h["x"][i] for i in touching] for h in history]).reshape(-1, len(touching))
        ys_hist = np.array([h["score"] for h in history])
        key = jax.random.fold_in(jax.random.key(config.seed), 10_000 + k0)
        if k0 == 0 and pool is not None:  # the T-pose projection when its IK reaches (the pool's first), the rest drawn
            default_first = bool(pool_record["default_reached"])
            rest = bo.propose(key, xs_hist, ys_hist, q, pool=pool[1:] if default_first else pool)
            proposals = np.concatenate([pool[:1], rest[:q - 1]]) if default_first else rest
        elif k0 == 0:  # the first candidate is the T-pose projection (SPEC §4), the rest random
            rest = bo.propose(key, xs_hist, ys_hist, q)
            proposals = np.concatenate([x_default[touching][None], rest[1:]], axis=0)
        else:
            proposals = bo.propose(key, xs_hist, ys_hist, q, pool=pool)
        xs = np.tile(x_default, (q, 1))
        xs[:, touching] = proposals
        t0 = time.perf_counter()
        grip, ik = pipe.grips(style, xs, config.hand_reference, config.opening)
        keys = jnp.stack([jax.random.fold_in(jax.random.key(config.seed), k0 + i) for i in range(q)])
        n_calls = ppo.num_epochs // ppo.epochs_per_call
        done_evals = len(history) - done_at_start

        def progress(call: int, metrics: dict, sps: float) -> None:
            elapsed = time.perf_counter() - t_start
            frac = (done_evals + q * call / n_calls) / max(total - done_at_start, 1)
            eta = elapsed / frac * (1 - frac) if frac > 0 else float("nan")
            log(f"[{k0 + 1}/{total}] epoch {call * ppo.epochs_per_call}/{ppo.num_epochs} "
                f"reward/step {np.mean(metrics['reward']):.4f} lost/step {np.mean(metrics['lost']):.3f} "
                f"{sps:,.0f} samples/s  ETA {eta / 60:.1f} min")

        ev, curves, ts = pipe.train_and_score(keys, grip, progress)
        seconds = time.perf_counter() - t0
        best_before = max([h["score"] for h in history], default=-np.inf)
        for i in range(q):
            record = {
                "k": k0 + i + 1,
                "x": [float(v) for v in xs[i]],
                "score": float(ev.score[i]),
                "per_maneuver": [float(v) for v in ev.per_maneuver[i]],
                "survived_steps": [float(v) for v in ev.survived[i]],
                "terms": {k: [float(x) for x in v[i]] for k, v in ev.terms.items()},
                "ik_residual_max_m": float(np.max(ik.residual[i])),
                "press_m": float(np.asarray(grip.press)[i]),
                "ik_reached": bool(np.all(ik.residual[i][touching] < REACHED)),
                "q_hand": [float(v) for v in ik.q[i]],
                "seconds": seconds / q,
                "samples_per_s": q * ppo.total_steps / seconds,
                "curve_reward": [float(v) for v in curves["reward"][i]],
                "curve_lost": [float(v) for v in curves["lost"][i]],
            }
            history.append(record)
            if record["score"] > best_before:
                best_before = record["score"]
                if writer:
                    _save_best(out_dir, ts, i, ev, record)
            log(f"[{record['k']}/{total}] score {record['score']:.5f}  best {best_before:.5f}  "
                f"x={np.round(xs[i][touching], 3).tolist()}  press {record['press_m'] * 1000:.0f} mm  "
                f"survived {record['survived_steps']}  {seconds / q:.0f} s")
        if writer:
            atomic_write_text(os.path.join(out_dir, CHECKPOINT),
                               json.dumps({"config": config.to_dict(), "history": history}))
    if artifacts and len(history) >= total and writer:
        write_artifacts(config, out_dir, history, pipe)
    return history


def _save_best(out_dir: str, ts: Any, i: int, ev: Any, record: dict) -> None:
    """The best evaluation's policy (msgpack, never pickle) and its rollout (npz)."""
    from flax import serialization

    state = {"normalizer": jax.tree.map(lambda a: np.asarray(a[i]), ts.normalizer),
             "params": jax.tree.map(lambda a: np.asarray(a[i]), ts.params)}
    atomic_write_bytes(os.path.join(out_dir, "best_policy.msgpack"), serialization.msgpack_serialize(
        serialization.to_state_dict(state)))
    tmp = os.path.join(out_dir, "best_rollout.tmp.npz")
    np.savez_compressed(tmp, qpos=ev.qpos[i], k=record["k"])
    os.replace(tmp, os.path.join(out_dir, "best_rollout.npz"))


def write_artifacts(config: GripRunConfig, out_dir: str, history: list[dict], pipe: GripPipeline) -> None:
    """best_pose.json, history.csv, learning_curves.png, best.gif."""
    style = parse_style(config.style, len(pipe.ik.fingers))
    best = max(history, key=lambda h: h["score"])
    x = np.asarray(best["x"])
    sa = pipe.ik.style_arrays(style)
    result = pipe.ik.solve_batch(jnp.asarray(x[None], jnp.float32), jax.tree.map(lambda a: a[None], sa))
    record = pose_record(pipe.ik, style, x, result, 0)
    record |= {"score": best["score"], "evaluation": best["k"], "per_maneuver": best["per_maneuver"],
               "maneuvers": [m.name for m in config.tracking.maneuvers]}
    write_json({**record, "provenance": provenance(config=config.to_dict())}, os.path.join(out_dir, "best_pose.json"))
    fingers = pipe.ik.fingers
    with open(os.path.join(out_dir, "history.csv.tmp"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["k", *[f"x_{n}" for n in fingers], "score", *[f"score_{m.name}" for m in config.tracking.maneuvers],
                    *[f"survived_{m.name}" for m in config.tracking.maneuvers], "ik_residual_max_m", "press_m",
                    "seconds", "samples_per_s"])
        for h in history:
            w.writerow([h["k"], *[f"{v:.5f}" for v in h["x"]], f"{h['score']:.6f}",
                        *[f"{v:.6f}" for v in h["per_maneuver"]], *h["survived_steps"],
                        f"{h['ik_residual_max_m']:.6f}", f"{h.get('press_m', float('nan')):.4f}",
                        f"{h['seconds']:.1f}", f"{h['samples_per_s']:.0f}"])
    os.replace(os.path.join(out_dir, "history.csv.tmp"), os.path.join(out_dir, "history.csv"))
    plot_learning_curves(history, os.path.join(out_dir, "learning_curves.png"), title=f"style ({config.style})",
                         samples_per_epoch=config.resolved_ppo().samples_per_epoch)
    rollout = os.path.join(out_dir, "best_rollout.npz")
    if os.path.exists(rollout):
        with np.load(rollout) as z:
            qpos = z["qpos"]
        render_rollout_gif(pipe.env.mj_model, qpos, os.path.join(out_dir, "best.gif"),
                           [m.name for m in config.tracking.maneuvers])


def plot_learning_curves(history: list[dict], path: str, title: str = "", samples_per_epoch: int = 1) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    best = max(history, key=lambda h: h["score"])
    for h in history:
        steps = (np.arange(len(h["curve_reward"])) + 1) * samples_per_epoch
        a.plot(steps, h["curve_reward"], lw=2.5 if h is best else 0.8, alpha=1.0 if h is best else 0.5,
               label=f"k={h['k']} (best)" if h is best else None)
    a.set_xlabel("env steps")
    a.set_ylabel("mean reward per step (training)")
    a.set_title(f"PPO learning curves, {title}")
    a.legend()
    ks = [h["k"] for h in history]
    scores = [h["score"] for h in history]
    b.plot(ks, scores, "o", label="score")
    b.plot(ks, np.maximum.accumulate(scores), "-", label="best so far")
    b.set_xlabel("BO evaluation")
    b.set_ylabel("score (mean reward per step)")
    b.set_title("Bayesian optimization")
    b.legend()
    fig.tight_layout()
    return save_figure(fig, path, dpi=100)


def render_rollout_gif(m: Any, qpos: np.ndarray, path: str, labels: list[str], every: int = 2,
                       width: int = 320, height: int = 240) -> str:
    """Playback of (M, T, nq) rollouts, one maneuver after the other, as a GIF."""
    import mujoco

    from mjx_chop.grip.pose import stamp_label

    d = mujoco.MjData(m)
    frames = []
    with mujoco.Renderer(m, height, width) as r:
        for label, traj in zip(labels, qpos):
            for t in range(0, traj.shape[0], every):
                d.qpos[:] = traj[t]
                mujoco.mj_forward(m, d)
                palm = d.body("palm")
                cam = mujoco.MjvCamera()
                cam.lookat[:] = palm.xpos + palm.xmat.reshape(3, 3) @ np.array([0.12, 0.0, -0.03])
                cam.distance, cam.azimuth, cam.elevation = 0.55, 135.0, -20.0
                r.update_scene(d, cam)
                frames.append(stamp_label(r.render(), f"{label} t={t / 100:.2f}s"))
    return save_gif(path, frames, every / 100 * 2)


def run_grip_all(configs: list[GripRunConfig], out: str, overwrite: bool = False,
                 log: Callable[[str], None] = print, results_dir: str | None = None) -> list[tuple]:
    """The BO of every (style, seed) config, then their comparison (``comparison.png`` /
    ``.csv`` / ``.json`` under ``results_dir``, default ``out``); returns ``compare_styles``'
    rows. Each config runs in ``out/STYLE/seedN``. Several processes (``mjx-chop --processes N
    grip-all``) split the configs round-robin, each with its own compiled pipeline; the
    coordinator then reads every history and draws the comparison (the other processes return
    []). A run folder does not depend on the process count, so an interrupted run resumes on any
    number of processes."""
    keys = [(cfg.style, cfg.seed) for cfg in configs]
    if len(set(keys)) != len(keys):
        raise ConfigError(f"grip-all was given the same style and seed twice: {keys}")
    lay = distributed.layout()
    pipe = None
    dirs = {(cfg.style, cfg.seed): os.path.join(out, run_dir_name(parse_style(cfg.style)), f"seed{cfg.seed}")
            for cfg in configs}
    for cfg in lay.mine(configs):
        pipe = pipe or GripPipeline(cfg.tracking, cfg.resolved_ppo(), cfg.bo.batch, split_candidates=False)
        log(f"=== style ({cfg.style}) {parse_style(cfg.style).name or ''} seed {cfg.seed}"
            + (f" [process {lay.process_id}]" if lay.num_processes > 1 else ""))
        run_grip(cfg, dirs[(cfg.style, cfg.seed)], overwrite=overwrite, pipeline=pipe, log=log)
    distributed.barrier("grip-all: every style done")
    if not lay.is_coordinator:
        return []
    results = {(cfg.style, cfg.seed): load_checkpoint(dirs[(cfg.style, cfg.seed)], cfg) for cfg in configs}
    return compare_styles(results, results_dir or out, configs[0])


def compare_styles(results: dict[tuple[str, int], list[dict]], out_dir: str, config: GripRunConfig) -> list[tuple]:
    """Per style, the best score of each seed's BO (its spread over seeds), the share of
    evaluations whose IK reached every contact, and Fig. learning_curve (each style's mean curve
    of its seeds' best grips, normalized by the best of all) with the scores' bars (mean ± std
    over seeds). Writes ``comparison.{png,csv,json}`` into ``out_dir``. Returns
    [(style, mean best score, normalized)] sorted best first."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    styles: dict[str, dict[int, list[dict]]] = {}
    for (style, seed), history in results.items():
        if history:
            styles.setdefault(style, {})[seed] = history
    table = []
    for style, by_seed in styles.items():
        bests = {seed: max(h, key=lambda r: r["score"]) for seed, h in sorted(by_seed.items())}
        scores = [float(b["score"]) for b in bests.values()]
        evals = [r for h in by_seed.values() for r in h]
        table.append({"style": style, "name": parse_style(style).name, "seeds": list(bests),
                      "scores": scores, "mean": float(np.mean(scores)), "std": float(np.std(scores)),
                      "reached_share": float(np.mean([r["ik_reached"] for r in evals])), "evaluations": len(evals),
                      "wall_s": float(sum(r["seconds"] for r in evals)),
                      "_curve": np.mean([b["curve_reward"] for b in bests.values()], axis=0)})
    table.sort(key=lambda r: -r["mean"])
    top = table[0]["mean"] if table else 0.0
    rows = [(r["style"], r["mean"], r["mean"] / top if top > 0 else 0.0) for r in table]
    ppo = config.resolved_ppo()
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 5))
    peak = max((float(np.max(r["_curve"])) for r in table), default=1.0)
    for r in table:
        steps = (np.arange(len(r["_curve"])) + 1) * ppo.samples_per_epoch
        ax.plot(steps, r["_curve"] / max(peak, 1e-12), lw=2.5 if r["style"] == "1,1,1,2,0" else 1.0,
                label=f"{r['style']} {r['name'] or ''}".strip())
    ax.set_xlabel("env steps")
    ax.set_ylabel("normalized return per step (mean of seeds' best grips)")
    ax.set_title("Training curves of the best grip per style")
    ax.legend(fontsize=7, ncol=2)
    bx.bar(range(len(table)), [r["mean"] for r in table], yerr=[r["std"] for r in table], capsize=4, color="tab:blue")
    for i, r in enumerate(table):
        bx.plot([i] * len(r["scores"]), r["scores"], "k.", ms=5)
    bx.set_xticks(range(len(table)), [r["style"] for r in table], rotation=45, fontsize=8)
    bx.set_ylabel("best score per seed (mean ± std, dots: seeds)")
    bx.set_title(f"Styles ranked ({len(table[0]['seeds']) if table else 0} seeds, budget {config.budget})")
    fig.tight_layout()
    os.makedirs(out_dir, exist_ok=True)
    save_figure(fig, os.path.join(out_dir, "comparison.png"), dpi=100)
    text = io.StringIO()
    w = csv.writer(text)
    w.writerow(["style", "name", "mean_best_score", "std", "normalized", "scores_per_seed", "reached_share"])
    for r, row in zip(table, rows):
        w.writerow([r["style"], r["name"], f"{r['mean']:.6f}", f"{r['std']:.6f}", f"{row[2]:.4f}",
                    " ".join(f"{v:.6f}" for v in r["scores"]), f"{r['reached_share']:.3f}"])
    atomic_write_text(os.path.join(out_dir, "comparison.csv"), text.getvalue())
    write_json({"styles": [{k: v for k, v in r.items() if not k.startswith("_")} for r in table],
                "ranking": [r["style"] for r in table], "budget": config.budget,
                "evals_per_seed": config.bo.max_evals, "ppo_epochs": ppo.num_epochs,
                "provenance": provenance(config={"configs": sorted(f"{s}/seed{k}" for s, k in results),
                                                 "first": config.to_dict()})},
               os.path.join(out_dir, "comparison.json"))
    return rows


def play_grip(run_dir: str, out: str | None = None, pipeline: GripPipeline | None = None) -> dict[str, Any]:
    """Reload a grip run's best candidate and policy (``best_policy.msgpack``), rebuild its grip
    (IK + the physical opening, as the run did), roll out the maneuvers with the deterministic
    policy and write a GIF. Returns the score, the score the run recorded for it and the GIF."""
    from flax import serialization

    paths = {name: os.path.join(run_dir, name) for name in ("config.json", CHECKPOINT, "best_policy.msgpack")}
    for path in paths.values():
        if not os.path.exists(path):
            raise ConfigError(f"{path} does not exist: {run_dir!r} is not a grip run with a trained policy")
    with open(paths["config.json"]) as f:
        config = run_config_from_dict(json.load(f))
    history = load_checkpoint(run_dir, config)
    if not history:
        raise ConfigError(f"{paths[CHECKPOINT]} holds no evaluation")
    best = max(history, key=lambda h: h["score"])
    pipe = pipeline or GripPipeline(config.tracking, config.resolved_ppo(), 1, split_candidates=False)
    style = parse_style(config.style, len(pipe.ik.fingers))
    grip, _ = pipe.grips(style, np.asarray(best["x"])[None], config.hand_reference, config.opening)
    ts = pipe.init(jax.random.key(0)[None], grip)
    first = lambda tree: jax.tree.map(lambda a: np.asarray(a[0]), tree)  # noqa: E731
    with open(paths["best_policy.msgpack"], "rb") as f:
        try:
            state = serialization.msgpack_restore(f.read())
            normalizer = serialization.from_state_dict(first(ts.normalizer), state["normalizer"])
            params = serialization.from_state_dict(first(ts.params), state["params"])
        except Exception as exc:
            raise ConfigError(f"{paths['best_policy.msgpack']} does not hold this run's policy "
                              f"({type(exc).__name__}: {exc})") from None
    batch = lambda tree: jax.tree.map(lambda a: jnp.asarray(a)[None], tree)  # noqa: E731
    ev = jax.tree.map(np.asarray, pipe.evaluate(batch(normalizer), batch(params), grip))
    gif = render_rollout_gif(pipe.env.mj_model, ev.qpos[0], out or os.path.join(run_dir, "play.gif"),
                             [m.name for m in config.tracking.maneuvers])
    return {"score": float(ev.score[0]), "recorded_score": float(best["score"]), "evaluation": best["k"], "gif": gif}
