"""Several processes (issue 16): data-parallel PPO over JAX's distributed runtime on 127.0.0.1.

The two-process runs start real processes (``mjx_chop.distributed.launch_local``), bounded in
time, and exit by themselves; the one-process reference runs here.
"""
from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

import jax
import numpy as np
import pytest
from jax.sharding import Mesh

from mjx_chop import distributed
from mjx_chop.bench import distributed as bench_distributed
from mjx_chop.control.ppo import SYNC_MODES, data_parallel, make_train
from mjx_chop.control.tracking import TrackingEnv
from mjx_chop.errors import ConfigError

from conftest import TINY_PPO, TINY_TRACKING  # noqa: E402

# A hang guard, not a timing: alone here the two-process trainer worker takes ~380 s (its programs
# hold host callbacks, which JAX's persistent cache does not keep, so every run compiles).
TWO_PROCESS_TIMEOUT_S = 900


@pytest.fixture(scope="module")
def env() -> TrackingEnv:
    return TrackingEnv(TINY_TRACKING)


def _cli(*args: str, env_vars: dict | None = None, timeout: float = TWO_PROCESS_TIMEOUT_S) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("MJX_CHOP_DISTRIBUTED")
           and k not in (distributed.ENV_COORDINATOR, distributed.ENV_NUM_PROCESSES, distributed.ENV_PROCESS_ID)}
    env.update(env_vars or {})
    return subprocess.run([sys.executable, "-m", "mjx_chop.cli", *args], env=env, capture_output=True, text=True,
                          timeout=timeout)


def test_the_bench_config_is_the_suites_tiny_trainer() -> None:
    """The two-process test trains the suite's shared tiny shapes (one compile cache for all)."""
    ppo, tracking = bench_distributed.bench_config(tiny=True)
    assert ppo == TINY_PPO and tracking == TINY_TRACKING


@pytest.fixture(scope="module")
def one_process_runs() -> tuple[dict, dict]:
    """The tiny trainer in this process: seed 0 (the reference) and seed 1."""
    return bench_distributed.train(TINY_PPO, TINY_TRACKING), bench_distributed.train(TINY_PPO, TINY_TRACKING, seed=1)


# The default sync mode in the suite; the other with `make test-extended` (each pair of processes
# compiles its trainer cold: host-callback programs never reach the persistent cache).
@pytest.mark.parametrize("sync", [SYNC_MODES[0]] + [pytest.param(m, marks=pytest.mark.extended) for m in SYNC_MODES[1:]])
def test_two_processes_follow_the_one_process_learning_curve(tmp_path, one_process_runs, sync) -> None:
    """Same global batch, same key: two processes × 2 envs each vs one process × 4 envs, in each
    sync mode, give the same rewards per epoch and parameters whose distance is a small share
    of how far training moved them (``bench.distributed.compare``); a wrong shard slice, a
    missing reduction or per-shard statistics would not."""
    single, other = one_process_runs
    worker = os.path.join(os.path.dirname(__file__), "trainer_worker.py")
    assert distributed.launch_local([str(tmp_path), "c", sync], 2, 1, timeout_s=TWO_PROCESS_TIMEOUT_S,
                                    program=(worker,)) == 0
    multi = bench_distributed.load_record(str(tmp_path / f"{sync}.npz"))
    assert (multi["processes"], multi["shards"], single["processes"]) == (2, 2, 1)
    cmp = bench_distributed.compare(single, multi)
    assert cmp["same_result"], (sync, cmp)
    # the first epoch's bound tells random streams apart (what a wrong shard slice would give)
    tol = bench_distributed.TOLERANCE["first_epoch_rel_reward_diff"]
    assert bench_distributed.compare(single, other)["first_epoch_rel_reward_diff"] > 10 * tol


def _grip(env):
    from mjx_chop.bench.train import standard_grip

    return standard_grip(env)


def test_batch_that_the_shards_do_not_divide_is_refused(env) -> None:
    with pytest.raises(ConfigError, match="num_envs=4 is not divisible by the 3 data shards"):
        make_train(env, TINY_PPO, data_axis="data", data_shards=3)
    with pytest.raises(ConfigError, match="minibatch_size=30 is not divisible by the 4 data shards"):
        make_train(env, dataclasses.replace(TINY_PPO, minibatch_size=30, num_envs=8, unroll_length=15),
                   data_axis="data", data_shards=4, sync="gradients")
    make_train(env, dataclasses.replace(TINY_PPO, minibatch_size=30, num_envs=8, unroll_length=15),
               data_axis="data", data_shards=4, sync="transitions")  # whole minibatches on every shard
    with pytest.raises(ConfigError, match="sync"):
        make_train(env, TINY_PPO, data_axis="data", data_shards=2, sync="params")
    lay = distributed.Layout(0, 1, Mesh(np.array(jax.devices()[:1]), (distributed.DATA_AXIS,)))
    assert data_parallel(env, TINY_PPO, lay).layout.shards == 1


def test_a_coordinator_that_does_not_answer_is_a_clear_error() -> None:
    """Process 1 of 2 pointed at a port nobody serves: one error line naming it, exit 2."""
    port = distributed.free_port()
    r = _cli("bench-distributed", "--worker", "/nonexistent.npz", "--tiny",
             env_vars={distributed.ENV_COORDINATOR: f"127.0.0.1:{port}", distributed.ENV_NUM_PROCESSES: "2",
                       distributed.ENV_PROCESS_ID: "1", distributed.ENV_TIMEOUT: "3"}, timeout=120)
    assert r.returncode == 2, r.stderr[-2000:]
    assert f"could not join the distributed run at 127.0.0.1:{port} as process 1 of 2" in r.stderr
    assert "Traceback" not in r.stderr


def test_processes_flag_refusals() -> None:
    r = _cli("--processes", "2", "models", timeout=60)
    assert r.returncode == 2 and "'models' runs on one process" in r.stderr
    r = _cli("--processes", "0", "relocate", timeout=60)
    assert r.returncode == 2 and "--processes=0 must be ≥ 1" in r.stderr
    r = _cli("bench-distributed", "--compare", "3", "--tiny", timeout=60)
    assert r.returncode == 2 and "--compare=3 does not divide the batch" in r.stderr
    r = _cli("relocate", env_vars={distributed.ENV_COORDINATOR: "127.0.0.1:1"}, timeout=60)
    assert r.returncode == 2 and "MJX_CHOP_NUM_PROCESSES is not" in r.stderr
    r = _cli("bench-distributed", "--impl", "mujoco", "--tiny", timeout=60)
    assert r.returncode == 2 and "unknown impl 'mujoco'; allowed: jax, warp, c" in r.stderr


def test_work_items_split_round_robin_over_processes() -> None:
    mesh = Mesh(np.array(jax.devices()[:1]), (distributed.DATA_AXIS,))
    items = list("abcdefg")
    shares = [distributed.Layout(p, 3, mesh).mine(items) for p in range(3)]
    assert shares == [["a", "d", "g"], ["b", "e"], ["c", "f"]]
    assert sorted(sum(shares, [])) == items


@pytest.mark.extended  # ~5 min (four relocation runs, two of them on two processes): make test-extended
def test_a_two_process_relocation_checkpoint_resumes_on_one_or_two_processes(tmp_path) -> None:
    """Two processes train the first call of a relocation run and checkpoint (the coordinator
    writes the run folder); a copy resumes in one process, the original on two processes; both end
    where an uninterrupted one-process run ends (rewards and the held-out score equal to float
    rounding): the state on disk is the global one, whatever layout wrote or reads it."""
    import shutil

    from test_relocation import tiny_relocation_run

    from mjx_chop.jobs.relocate import run_relocate

    a, a1, b = tmp_path / "a", tmp_path / "a1", tmp_path / "b"
    worker = os.path.join(os.path.dirname(__file__), "relocate_worker.py")
    assert distributed.launch_local([str(a), "first"], 2, 1, timeout_s=TWO_PROCESS_TIMEOUT_S, program=(worker,)) == 0
    assert (a / "checkpoint.npz").exists() and not (a / "res" / "eval.json").exists()
    shutil.copytree(a, a1)
    _, cfg, fake_setup = tiny_relocation_run()
    on_one = run_relocate(cfg, str(a1), str(a1 / "res"), progress=False, make_setup=fake_setup, sequences=0)
    assert distributed.launch_local([str(a), "rest"], 2, 1, timeout_s=TWO_PROCESS_TIMEOUT_S, program=(worker,)) == 0
    import json

    on_two = json.loads((a / "res" / "eval.json").read_text())
    straight = run_relocate(cfg, str(b), str(b / "res"), progress=False, make_setup=fake_setup, sequences=0)
    tol = bench_distributed.TOLERANCE["max_rel_reward_diff"]
    for resumed in (on_one, on_two):
        np.testing.assert_allclose([r["reward_per_step"] for r in resumed["history"]],
                                   [r["reward_per_step"] for r in straight["history"]], rtol=tol)
        np.testing.assert_allclose(resumed["policy"]["reward_per_step"], straight["policy"]["reward_per_step"], rtol=tol)
    assert len(on_two["history"]) == len(straight["history"]) == 2


@pytest.mark.extended  # ~3 min: make test-extended
def test_grip_all_styles_and_bo_candidates_split_over_two_processes(tmp_path) -> None:
    """grip-all: each of two processes runs one style's BO; the coordinator's comparison holds
    both; the folder then reads as finished in one process (nothing retrained). grip --batch 2:
    a round's two candidates, one trained per process: the same candidates (the BO proposes
    alike everywhere) and the scores of the one-process run (float rounding apart)."""
    import json

    from grip_worker import CANDIDATES, configs

    from mjx_chop.jobs.grip import run_grip, run_grip_all

    worker = os.path.join(os.path.dirname(__file__), "grip_worker.py")
    assert distributed.launch_local([str(tmp_path)], 2, 1, timeout_s=TWO_PROCESS_TIMEOUT_S, program=(worker,)) == 0
    styles = tmp_path / "styles"
    table = (styles / "comparison.csv").read_text()
    cfgs = configs()
    for cfg in cfgs:
        assert cfg.style in table
    assert (styles / "comparison.json").exists()

    def histories():
        return {str(p.parent): json.loads(p.read_text())["history"] for p in styles.rglob("checkpoint.json")}
    before = histories()
    assert len(before) == 2 and all(len(h) == 1 for h in before.values())
    rows = run_grip_all(cfgs, str(styles), log=lambda s: None)
    assert {r[0] for r in rows} == {c.style for c in cfgs}
    assert histories() == before

    on_two = json.loads((tmp_path / "candidates" / "checkpoint.json").read_text())["history"]
    alone = run_grip(configs(**CANDIDATES)[0], str(tmp_path / "one"), log=lambda s: None, artifacts=False)
    assert [h["k"] for h in on_two] == [h["k"] for h in alone] == list(range(1, CANDIDATES["max_evals"] + 1))
    np.testing.assert_allclose([h["x"] for h in on_two], [h["x"] for h in alone], atol=1e-6)
    np.testing.assert_allclose([h["score"] for h in on_two], [h["score"] for h in alone],
                               rtol=bench_distributed.TOLERANCE["max_rel_reward_diff"])
    assert len({round(h["score"], 6) for h in on_two}) > 1  # the candidates were trained, not copied


@pytest.mark.extended  # ~3 min: make test-extended
def test_sweep_groups_split_over_two_processes_and_resume_on_one(tmp_path) -> None:
    """The tiny impratio sweep's two groups train one per process (one program each) for the first
    call; the checkpoint resumes in one process and ends where the one-process sweep ends."""

    from test_sweep import TINY

    from mjx_chop.jobs.sweep import SweepProgram, run_sweep

    worker = os.path.join(os.path.dirname(__file__), "sweep_worker.py")
    assert distributed.launch_local([str(tmp_path / "part"), "1"], 2, 1, timeout_s=TWO_PROCESS_TIMEOUT_S,
                                    program=(worker,)) == 0
    assert (tmp_path / "part" / "checkpoint.npz").exists() and not (tmp_path / "part" / "sweep.json").exists()
    prog = SweepProgram(TINY)
    straight = run_sweep(TINY, str(tmp_path / "one"), throughput=False, log=lambda m: None, program=prog)
    resumed = run_sweep(TINY, str(tmp_path / "part"), throughput=False, log=lambda m: None, program=prog)
    # the first call was trained by the two processes, one group each
    np.testing.assert_allclose(resumed["curves"]["train_reward"][0], straight["curves"]["train_reward"][0], rtol=1e-5)
    np.testing.assert_allclose(resumed["final_scores"], straight["final_scores"],
                               rtol=bench_distributed.TOLERANCE["max_rel_reward_diff"])
    # the two settings are told apart (each process trained its own physics, not the same one twice)
    assert abs(resumed["curves"]["train_reward"][0][0] - resumed["curves"]["train_reward"][0][1]) > 1e-4
    with pytest.raises(ConfigError, match="2 groups .* cannot be split over 3 data shards"):
        SweepProgram(TINY, distributed.Layout(0, 3, _FakeMesh(3)))


class _FakeMesh:
    """Stands in for a mesh of ``size`` devices (only its size is read before the refusal)."""

    def __init__(self, size: int):
        self.size = size




@pytest.mark.extended  # ~4 min (MJX compiles once per process): make test-extended
def test_mjx_trains_on_two_processes_like_one(tmp_path) -> None:
    """impl 'jax' on two processes × 2 envs: both processes end with the same parameters (the
    update is replicated, not per process), and the learning curve is the one-process one within
    MJX's tolerance (its solver's iteration count depends on an env's batch companions). Before
    the backend put the MJX model on the process's own device, process 1 refused to trace
    ("closing over jax.Array that spans non-addressable devices")."""
    ppo, tracking = bench_distributed.bench_config(tiny=True, impl="jax")
    worker = os.path.join(os.path.dirname(__file__), "trainer_worker.py")
    assert distributed.launch_local([str(tmp_path), "jax"], 2, 1, timeout_s=2 * TWO_PROCESS_TIMEOUT_S,
                                    program=(worker,)) == 0
    first, second = (bench_distributed.load_record(str(tmp_path / f"jax_{pid}.npz")) for pid in (0, 1))
    assert (first["processes"], first["shards"]) == (2, 2)
    for a, b in zip(first["params"], second["params"]):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(first["reward_per_epoch"], second["reward_per_epoch"])
    single = bench_distributed.train(ppo, tracking)
    cmp = bench_distributed.compare(single, first, bench_distributed.tolerance("jax"))
    assert cmp["same_result"], cmp
