"""Share of BO evaluations whose IK reaches every contact, with and without the feasible pool
(issue 13): per hand and named style, the BO's proposal sequence is replayed with a stand-in
score (−IK loss of the candidate: no PPO is trained), and each proposal is solved alone, as the
grip job solves it, to see whether it reaches (every touching residual < ``REACHED``)."""
from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.errors import ConfigError
from mjx_chop.grip.bo import BayesOpt, BOConfig
from mjx_chop.grip.ik import REACHED, GripIK
from mjx_chop.grip.styles import parse_style
from mjx_chop.io import provenance, write_json
from mjx_chop.scene import build, reduced_config

NAMED_STYLES = ("1,1,1,2,0", "1,1,1,1,2", "1,1,2,0,0", "1,0,1,2,0", "1,0,0,1,2")  # issue 13's five


def replay_bo(ik: GripIK, style, evals: int, pool_draws: int, seed: int) -> dict:
    """The grip job's proposal loop (first the default x, ``n_initial`` draws, then GP-UCB) with
    the stand-in score; ``pool_draws`` 0: over the whole box. Returns per evaluation whether the
    IK reached, its worst residual (m), and the pool's record."""
    touching = np.asarray(style.contacts) > 0
    cfg = BOConfig(max_evals=evals, feasible_pool=pool_draws)
    bo = BayesOpt(np.full(int(touching.sum()), ik.x_range[0]), np.full(int(touching.sum()), ik.x_range[1]), cfg,
                  capacity=max(16, evals + 1))
    pool, record = (None, {})
    if pool_draws:
        full, record = ik.feasible_pool(style, pool_draws, seed)
        pool = full[:, touching]
    sa = jax.tree.map(lambda a: a[None], ik.style_arrays(style))
    default = ik.default_x(style)
    xs, ys, reached, worst = np.zeros((0, int(touching.sum()))), np.zeros(0), [], []
    for k in range(evals):
        key = jax.random.fold_in(jax.random.key(seed), 10_000 + k)
        if k == 0:
            x = pool[:1] if pool is not None and record["default_reached"] else default[touching][None]
        else:
            x = bo.propose(key, xs, ys, 1, pool=pool)
        full_x = default.copy()
        full_x[touching] = x[0]
        res = ik.solve_batch(jnp.asarray(full_x[None], jnp.float32), sa)
        residual = np.asarray(res.residual)[0, touching]
        reached.append(bool(np.all(residual < REACHED)))
        worst.append(float(residual.max()))
        xs, ys = np.r_[xs, x], np.r_[ys, -float(np.asarray(res.loss)[0])]
    return {"reached": reached, "worst_residual_m": worst, "pool": record}


def run(hands: tuple[str, ...] = ("standard", "long", "large"), styles: tuple[str, ...] = NAMED_STYLES,
        evals: int = 10, pool_draws: int = 256, seed: int = 0, out: str | None = None, log=print) -> dict:
    if evals < 1 or pool_draws < 1:
        raise ConfigError(f"evals={evals} and pool_draws={pool_draws} must be ≥ 1")
    result: dict = {"evals_per_style": evals, "pool_draws": pool_draws, "seed": seed, "score": "−IK loss (stand-in, no PPO)",
                    "hands": {}}
    for hand in hands:
        m, info = build(reduced_config(morphology=hand))
        ik = GripIK(m, info)
        rows = {}
        for name in styles:
            style = parse_style(name, len(ik.fingers))
            t = time.perf_counter()
            box = replay_bo(ik, style, evals, 0, seed)
            try:
                with_pool = replay_bo(ik, style, evals, pool_draws, seed)
            except ConfigError as exc:  # the job refuses such a style the same way
                with_pool = {"reached": [], "refused": str(exc), "pool": {}}
            rows[name] = {"pool": with_pool, "box": box, "seconds": time.perf_counter() - t}
            log(f"{hand} ({name}): reached with the pool {sum(with_pool['reached'])}/{len(with_pool['reached'])}, "
                f"over the box {sum(box['reached'])}/{evals}; "
                + (f"pool {with_pool['pool']['feasible']} of {with_pool['pool']['drawn']} feasible" if with_pool["pool"]
                   else with_pool["refused"]))
        share = {mode: float(np.mean([r for row in rows.values() for r in row[mode]["reached"]] or [np.nan]))
                 for mode in ("pool", "box")}
        refused = [name for name, row in rows.items() if "refused" in row["pool"]]
        result["hands"][hand] = {"styles": rows, "reached_share_pool": share["pool"], "reached_share_box": share["box"],
                                 "styles_refused": refused}
        log(f"{hand}: {share['pool']:.0%} of evaluations reach every contact with the pool, {share['box']:.0%} over the box")
    result["provenance"] = provenance(config={"hands": list(hands), "styles": list(styles), "evals": evals,
                                              "pool_draws": pool_draws, "seed": seed})
    if out:
        write_json(result, out)
    return result
