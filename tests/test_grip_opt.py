"""Bayesian optimization and the grip-optimization job: optimum, resume, refusals (issue 4)."""
from __future__ import annotations

import dataclasses
import json
import os

import jax
import numpy as np
import pytest

from mjx_chop.errors import ConfigError
from mjx_chop.grip.bo import BayesOpt, BOConfig
from mjx_chop.jobs.grip import GripPipeline, make_run_config, run_grip

BRANIN_MIN = 0.397887  # global minimum of the Branin function


def branin(x: np.ndarray) -> np.ndarray:
    x1, x2 = x[..., 0], x[..., 1]
    return ((x2 - 5.1 / (4 * np.pi ** 2) * x1 ** 2 + 5 / np.pi * x1 - 6) ** 2
            + 10 * (1 - 1 / (8 * np.pi)) * np.cos(x1) + 10)


@pytest.mark.parametrize("batch", [1, 3])
def test_bo_beats_random_search_on_branin(batch: int) -> None:
    lo, hi = np.array([-5.0, 0.0]), np.array([10.0, 15.0])
    wins, regrets = 0, []
    for seed in range(5):
        bo = BayesOpt(lo, hi, BOConfig(n_initial=3, max_evals=15), capacity=32)
        xs, ys, k = np.zeros((0, 2)), np.zeros(0), 0
        while len(ys) < 15:
            q = 1 if len(ys) < 3 else min(batch, 15 - len(ys))
            x = bo.propose(jax.random.fold_in(jax.random.key(seed), k), xs, ys, q)
            k += 1
            xs, ys = np.r_[xs, x], np.r_[ys, -branin(x)]
        regret = -ys.max() - BRANIN_MIN
        random_regret = branin(np.random.default_rng(seed).uniform(lo, hi, (15, 2))).min() - BRANIN_MIN
        wins += regret < random_regret
        regrets.append(regret)
    assert wins >= 3, regrets
    assert np.median(regrets) < 2.0, regrets  # the function spans [0.4, 308] on the box


def test_bo_proposals_stay_in_the_box_and_are_deterministic() -> None:
    bo = BayesOpt(np.array([0.02, 0.02]), np.array([0.13, 0.13]), BOConfig(), capacity=16)
    xs = np.array([[0.05, 0.1], [0.1, 0.03], [0.07, 0.07]])
    ys = np.array([0.1, 0.3, 0.2])
    a = bo.propose(jax.random.key(0), xs, ys, 2)
    b = bo.propose(jax.random.key(0), xs, ys, 2)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (2, 2) and np.all((a >= 0.02) & (a <= 0.13))
    assert np.linalg.norm(a[0] - a[1]) > 1e-4  # GP-BUCB: the second pick differs from the first
    with pytest.raises(ConfigError, match="empty"):
        BayesOpt(np.array([0.1]), np.array([0.1]))


def test_bo_over_a_feasible_pool_proposes_only_pool_points_and_finds_the_best_of_them() -> None:
    """A toy constrained problem: the feasible set is a disk, the objective's optimum lies
    outside it. Every proposal (initial draws and GP picks, batches of 2) is a pool point, none
    twice, and the best found is among the pool's best 3 %; an exhausted pool is refused."""
    rng = np.random.default_rng(0)
    lo, hi = np.zeros(2), np.ones(2)
    cand = rng.uniform(0, 1, (800, 2))
    pool = cand[np.linalg.norm(cand - 0.35, axis=1) < 0.25][:200]
    target = np.array([0.9, 0.8])  # outside the disk: the constrained optimum is on its rim

    def score(x):
        return -np.sum((x - target) ** 2, axis=-1)

    bo = BayesOpt(lo, hi, BOConfig(n_initial=3, max_evals=16), capacity=32)
    xs, ys, k = np.zeros((0, 2)), np.zeros(0), 0
    while len(ys) < 16:
        x = bo.propose(jax.random.fold_in(jax.random.key(0), k), xs, ys, 1 if len(ys) < 3 else 2, pool=pool)
        k += 1
        xs, ys = np.r_[xs, x], np.r_[ys, score(x)]
    in_pool = np.array([np.any(np.all(np.abs(pool - x) < 1e-12, axis=1)) for x in xs])
    assert in_pool.all()
    assert len(np.unique(xs, axis=0)) == len(xs)
    assert ys.max() >= np.quantile(score(pool), 0.97), (ys.max(), score(pool).max())
    with pytest.raises(ConfigError, match="unused points"):
        bo.propose(jax.random.key(1), pool[:3], score(pool[:3]), 1, pool=pool[:3])


def test_feasible_pool_reaches_every_contact_and_the_job_proposes_from_it(tmp_path, pipeline) -> None:
    """The pool's layouts reach every touching contact when solved again alone; a grip run
    proposes only pool layouts (the default x first) and records the pool (residuals below POOL_MARGIN · REACHED)."""
    from mjx_chop.grip.ik import REACHED
    from mjx_chop.grip.styles import parse_style

    style = parse_style("standard")
    pool, record = pipeline.ik.feasible_pool(style, 12, seed=0)
    assert record["drawn"] == 13 and record["feasible"] == len(pool) >= 3 and record["default_reached"]
    np.testing.assert_allclose(pool[0], pipeline.ik.default_x(style), atol=1e-6)
    touching = np.asarray(style.contacts) > 0
    sa = jax.tree.map(lambda a: a[None], pipeline.ik.style_arrays(style))
    for x in pool[:3]:
        res = pipeline.ik.solve_batch(jax.numpy.asarray(x[None], jax.numpy.float32), sa)
        assert np.all(np.asarray(res.residual)[0, touching] < REACHED)
    cfg = dataclasses.replace(_config(), bo=BOConfig(max_evals=3, feasible_pool=12))
    history = run_grip(cfg, str(tmp_path / "pool"), pipeline=pipeline, log=lambda s: None, artifacts=False)
    chosen = np.array([np.asarray(h["x"])[touching] for h in history])
    assert all(np.any(np.all(np.abs(pool[:, touching] - x) < 1e-9, axis=1)) for x in chosen)
    np.testing.assert_allclose(chosen[0], pool[0, touching])
    assert all(h["ik_reached"] for h in history)
    assert json.loads((tmp_path / "pool" / "feasible_pool.json").read_text())["feasible"] == len(pool)
    with pytest.raises(ConfigError, match="feasible_pool"):
        make_run_config("standard", bo=BOConfig(feasible_pool=-1))


# ----------------------------------------------------------------------------- the job
from mjx_chop.control.opening import OpeningSearch  # noqa: E402
from conftest import TINY_PPO as TINY, TINY_TRACKING as TRACKING  # noqa: E402


@pytest.fixture(scope="module")
def pipeline() -> GripPipeline:
    return GripPipeline(TRACKING, TINY, batch=1)


def _config(seed: int = 0):
    # the job's own path (physical hand opening per candidate), with a short search
    return make_run_config("standard", "cpu", seed, ppo=TINY, tracking=TRACKING, bo=BOConfig(max_evals=3, feasible_pool=0),
                           opening=OpeningSearch(iterations=2, population=6, elite=2))


def _strip(history):  # wall-clock fields differ between runs
    return [{k: v for k, v in h.items() if k not in ("seconds", "samples_per_s")} for h in history]


def test_resume_gives_the_same_history(tmp_path, pipeline) -> None:
    cfg = _config()
    full = run_grip(cfg, str(tmp_path / "full"), pipeline=pipeline, log=lambda s: None, artifacts=False)
    part = run_grip(cfg, str(tmp_path / "part"), pipeline=pipeline, log=lambda s: None, stop_after=1,
                    artifacts=False)
    assert len(part) == 1
    resumed = run_grip(cfg, str(tmp_path / "part"), pipeline=pipeline, log=lambda s: None, artifacts=True)
    assert len(full) == 3 and _strip(resumed) == _strip(full)
    # The first candidate is the default x; later ones differ (BO explores).
    assert full[0]["x"] != full[1]["x"]
    assert all(0.0 <= h["score"] <= 1.0 for h in full)
    # One compile for every BO evaluation of both runs.
    assert pipeline.run_epochs._cache_size() == 1
    out = tmp_path / "part"
    for name in ("best_pose.json", "history.csv", "learning_curves.png", "best.gif", "config.json",
                 "checkpoint.json", "best_policy.msgpack"):
        assert (out / name).exists(), name
    best = json.loads((out / "best_pose.json").read_text())
    assert best["score"] == max(h["score"] for h in full)
    # play reloads the best policy and grip and scores them as the run did
    from mjx_chop.jobs.grip import play_grip

    played = play_grip(str(out), str(tmp_path / "play.gif"), pipeline=pipeline)
    assert played["recorded_score"] == best["score"] and os.path.exists(played["gif"])
    assert played["score"] == pytest.approx(best["score"], rel=1e-6, abs=1e-7)
    (out / "best_policy.msgpack").write_bytes(b"not msgpack")
    with pytest.raises(ConfigError, match="does not hold this run's policy"):
        play_grip(str(out), str(tmp_path / "play.gif"), pipeline=pipeline)
    stored = json.loads((out / "config.json").read_text())
    stored["bo"]["made_by"] = "older code"
    (out / "config.json").write_text(json.dumps(stored))
    with pytest.raises(ConfigError, match="another version"):
        play_grip(str(out), pipeline=pipeline)


def test_checkpoint_refusals(tmp_path, pipeline) -> None:
    out = str(tmp_path / "run")
    run_grip(_config(), out, pipeline=pipeline, log=lambda s: None, stop_after=1, artifacts=False)
    other = _config(seed=1)
    with pytest.raises(ConfigError, match="another config.*seed"):
        run_grip(other, out, pipeline=pipeline, log=lambda s: None, stop_after=1, artifacts=False)
    with open(os.path.join(out, "checkpoint.json"), "w") as f:
        f.write("{not json")
    with pytest.raises(ConfigError, match="not a valid grip checkpoint"):
        run_grip(_config(), out, pipeline=pipeline, log=lambda s: None, stop_after=1, artifacts=False)


def test_run_config_refusals() -> None:
    with pytest.raises(ConfigError, match="seed"):
        make_run_config("standard", "cpu", "1.5")
    with pytest.raises(ConfigError, match="budget"):
        make_run_config("standard", "laptop")
    with pytest.raises(ConfigError, match="pruned"):
        make_run_config("2,1,1,1,0")
    with pytest.raises(ConfigError, match="entries"):
        make_run_config("1,1,2")
    with pytest.raises(ConfigError, match="max_evals"):
        make_run_config("standard", bo=dataclasses.replace(BOConfig(), max_evals=0))
    with pytest.raises(ConfigError, match="hand_reference"):
        make_run_config("standard", hand_reference="dreamed")


def test_style_comparison_reports_every_seed_and_ranks_by_the_mean(tmp_path) -> None:
    """``compare_styles``: per style the best score of each seed, their mean and spread, the share
    of evaluations that reached their contacts; ranked by the mean (not by one lucky seed)."""
    from mjx_chop.jobs.grip import compare_styles

    def history(scores, reached):
        return [{"score": v, "ik_reached": r, "seconds": 1.0, "curve_reward": [0.1, v]} for v, r in zip(scores, reached)]

    results = {("1,1,1,2,0", 0): history([0.2, 0.5], [True, True]), ("1,1,1,2,0", 1): history([0.4], [True]),
               ("1,1,2,0,0", 0): history([0.7], [False]), ("1,1,2,0,0", 1): history([0.1, 0.05], [True, True])}
    rows = compare_styles(results, str(tmp_path), _config())
    table = json.loads((tmp_path / "comparison.json").read_text())
    standard, other = table["styles"]
    assert table["ranking"] == ["1,1,1,2,0", "1,1,2,0,0"] == [r[0] for r in rows]
    assert standard["scores"] == [0.5, 0.4] and other["scores"] == [0.7, 0.1]
    assert standard["mean"] == pytest.approx(0.45) and other["std"] == pytest.approx(0.3)
    assert other["reached_share"] == pytest.approx(2 / 3) and standard["reached_share"] == 1.0
    assert rows[1][2] == pytest.approx(0.4 / 0.45)
    assert (tmp_path / "comparison.png").exists() and "0.700000 0.100000" in (tmp_path / "comparison.csv").read_text()


def test_choose_press_keeps_the_press_that_settles_the_grip() -> None:
    """The grip task settles each grip at every press of ``GRIP_PRESSES`` and keeps the one with
    the smallest worst stick offset. The tri-finger grip at its shipped x: 12 mm pushes stick 1
    away (measured 18–21 mm with the tests' XLA build, out of the hand with the optimized one,
    where the BO then scored 0), 3 mm holds both within 3.1–5.4 mm; the choice is that press, its
    offsets are the smallest tried, and the Grip carries it."""
    import jax.numpy as jnp

    from mjx_chop.control.tracking import GRIP_PRESSES, TrackingConfig, TrackingEnv, choose_press, make_grip, maneuver_scene
    from mjx_chop.grip.ik import GripIK
    from mjx_chop.grip.styles import parse_style

    settled_max, pushed_min = 0.007, 0.015  # m
    scene = dataclasses.replace(maneuver_scene(), morphology="trifinger")
    env = TrackingEnv(TrackingConfig(scene=scene, press_candidates=GRIP_PRESSES))
    ik = GripIK(env.mj_model, env.info)
    style = parse_style("1,1,2", 3)
    sa = jax.tree.map(lambda a: a[None], ik.style_arrays(style))
    x = np.asarray(ik.default_x(style)[None], np.float32)
    res = ik.solve_batch(x, sa)
    q_hand = np.asarray(res.q[0])
    chosen = choose_press(env, style, q_hand)
    tried = dict(chosen.tried)
    assert set(tried) == set(GRIP_PRESSES)
    assert tried[0.012] > pushed_min, tried
    assert chosen.worst_offset == min(tried.values()) and chosen.worst_offset < settled_max, tried
    assert chosen.press != 0.012 and chosen.offsets.shape == (len(env.config.maneuvers), 2)
    # without candidates the config's press is used as it is
    fixed = choose_press(TrackingEnv(TrackingConfig(scene=scene)), style, q_hand)
    assert fixed.press == TrackingConfig.press and fixed.worst_offset > pushed_min and fixed.tried == ()
    pts = np.asarray(ik.contact_points(jnp.asarray(x[0]), res.theta[0], jax.tree.map(lambda a: a[0], sa)))
    grip = make_grip(env, style, q_hand, pts)
    np.testing.assert_allclose(np.asarray(grip.press), chosen.press)
    assert np.all(np.asarray(grip.valid) == 1.0)
