"""Shipped results say where they came from and still match what today's code writes."""
from __future__ import annotations

import dataclasses
import glob
import json
import os
import re

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "experiments", "results")
FILES = sorted(glob.glob(os.path.join(RESULTS, "**", "*.json"), recursive=True))


def _load(rel: str) -> dict:
    with open(os.path.join(RESULTS, rel)) as f:
        return json.load(f)


def _plain(x):
    return json.loads(json.dumps(x))


# SceneConfig fields added after a result was made, with the value the code that made it used
# (today's defaults: a result without them ran exactly as today's default scene).
SCENE_FIELDS_ADDED = {"integrator": "implicitfast", "object_armature": 0.0, "hand_ctrl_margin": 0.0}
# The same for TrackingConfig (recognised by its ``lost_grip_distance``).
TRACKING_FIELDS_ADDED = {"press_candidates": []}


def _recorded(config):
    """A recorded config with the scene fields added since filled in (``SCENE_FIELDS_ADDED``)."""
    if isinstance(config, dict):
        out = {k: _recorded(v) for k, v in config.items()}
        if "sim_dt" in out and "noslip_iterations" in out:  # a SceneConfig
            for k, v in SCENE_FIELDS_ADDED.items():
                out.setdefault(k, v)
        if "lost_grip_distance" in out and "press" in out:  # a TrackingConfig
            for k, v in TRACKING_FIELDS_ADDED.items():
                out.setdefault(k, v)
        if "gae_lambda" in out and "clip" in out:  # a PPOConfig
            from mjx_chop.control.ppo import PPO_FIELDS_ADDED

            out = PPO_FIELDS_ADDED | out
        return out
    if isinstance(config, list):
        return [_recorded(v) for v in config]
    return config


def test_added_scene_fields_default_to_what_older_results_ran() -> None:
    from mjx_chop.scene import SceneConfig

    assert {k: getattr(SceneConfig(), k) for k in SCENE_FIELDS_ADDED} == SCENE_FIELDS_ADDED
    from mjx_chop.control.tracking import TrackingConfig

    assert _plain({k: getattr(TrackingConfig(), k) for k in TRACKING_FIELDS_ADDED}) == TRACKING_FIELDS_ADDED


@pytest.mark.parametrize("path", FILES, ids=[os.path.relpath(p, RESULTS) for p in FILES])
def test_every_result_has_provenance(path) -> None:
    with open(path) as f:
        record = json.load(f)
    prov = record.get("provenance")
    assert isinstance(prov, dict), f"{path} has no provenance block"
    assert re.fullmatch(r"[0-9a-f]{40}", prov.get("commit", "")), prov.get("commit")
    for key in ("command", "versions", "device", "utc"):
        assert key in prov, key


def test_tracking_results_match_todays_config() -> None:
    """The learning and trainer results were made with today's tracking task and cpu budget."""
    from mjx_chop.control.ppo import cpu_budget
    from mjx_chop.control.tracking import TrackingConfig

    learns = _load("tracking_learns.json")
    assert {"trained_score", "zero_action_score", "curve"} <= set(learns)
    assert _recorded(learns["provenance"]["config"]["tracking"]) == _plain(TrackingConfig().to_dict())
    assert _recorded(learns["provenance"]["config"]["ppo"]) == _plain(cpu_budget().__dict__)
    train = _load("bench_train.json")
    assert {"trainer_samples_per_s", "num_envs", "trainer_over_best_raw"} <= set(train)
    assert _recorded(train["provenance"]["config"]["ppo"]) == _plain(dataclasses.asdict(cpu_budget()))
    rows = _load("grip_robustness.json")["rows"]
    assert rows and {"sigma_rad", "kept_share", "noslip_iterations"} <= set(rows[0])


@pytest.mark.parametrize("param", ["solimp", "impratio"])
def test_sweep_results_match_todays_config(param) -> None:
    from mjx_chop.jobs.sweep import PAPER_VALUES, SweepConfig

    result = _load(f"sweeps/{param}/sweep.json")
    assert {"values", "final_scores", "seeds", "compiles", "throughput_ratio"} <= set(result)
    assert result["values"] == PAPER_VALUES[param] and len(result["final_scores"]) == len(result["values"])
    cfg = SweepConfig(param=param, values=tuple(tuple(v) if isinstance(v, list) else v for v in result["values"]),
                      seeds=tuple(result["seeds"]))
    recorded = result["provenance"]["config"]
    assert _recorded(recorded["tracking"]) == _plain(cfg.tracking().to_dict())
    assert _recorded(recorded["ppo"]) == _plain(cfg.ppo().__dict__)


def test_relocation_result_matches_todays_config() -> None:
    """The shipped relocation evaluation was made with today's default run config (cpu budget),
    on ≥ 50 held-out tasks, with the fields the issue's check reads."""
    from mjx_chop.jobs.relocate import RelocateRunConfig

    result = _load("relocate/standard/eval.json")
    assert {"tasks", "policy_success", "open_loop_success", "throw_success", "consecutive"} <= set(result)
    assert result["tasks"] >= 50 and len(result["policy"]["success"]) == result["tasks"]
    # the headline shares are the means over the evaluation's replays, the first of them the
    # deterministic play whose per-task verdicts are listed
    for who in ("policy", "open_loop"):
        rates = result[who]["replays"]["success_rates"]
        assert len(rates) == result["eval_replays"] == RelocateRunConfig().eval_replays
        assert result[f"{who}_success"] == pytest.approx(sum(rates) / len(rates))
        assert rates[0] == result[f"{who}_success_deterministic"] == pytest.approx(
            sum(result[who]["success"]) / result["tasks"])
    recorded = RelocateRunConfig.from_dict(result["provenance"]["config"]).to_dict()
    assert _plain(recorded) == _plain(RelocateRunConfig().to_dict())
    # the PPO settings as trained (a budget default is code, not a field: from_dict re-derives them)
    assert _recorded(result["provenance"]["config"]["ppo"]) == _plain(dataclasses.asdict(RelocateRunConfig().ppo()))


@pytest.mark.parametrize("param", ["solimp", "impratio"])
def test_relocation_sweep_result_matches_todays_config(param: str) -> None:
    """The shipped relocation sweeps ran today's default relocation run (its setup, scene,
    curriculum) with the PPO settings today's code gives its groups."""
    from mjx_chop.jobs.relocate import RelocateRunConfig
    from mjx_chop.jobs.sweep import PAPER_VALUES, SweepConfig

    result = _load(f"sweeps/relocate/{param}/sweep.json")
    assert {"values", "final_scores", "open_loop_success", "seeds", "compiles", "throughput_ratio",
            "eval_tasks"} <= set(result)
    assert result["values"] == PAPER_VALUES[param] and result["eval_tasks"] >= 50
    recorded = result["provenance"]["config"]
    values = tuple(tuple(v) if isinstance(v, list) else v for v in result["values"])
    cfg = SweepConfig(param=param, values=values, task="relocate",
                      seeds=tuple(result["seeds"]), envs_per_group=result["envs_per_group"],
                      num_epochs=recorded["ppo"]["num_epochs"])
    # read as a run folder is read: fields added since take the values that reproduce the run
    ran = RelocateRunConfig.from_dict(recorded["sweep"]["relocate"])
    assert _plain(ran.to_dict()) == _plain(cfg.relocation().to_dict())
    assert _recorded(recorded["ppo"]) == _plain(cfg.ppo().__dict__)
    assert _plain(ran.env.to_dict()) == _plain(cfg.relocation().env.to_dict())
    assert recorded["tracking"] == {k: v for k, v in _plain(ran.env.to_dict()).items() if k in recorded["tracking"]}
    # The group at the scene's own value simulates the shipped run's physics exactly (no float32
    # copy of the model's parameters) on the same held-out tasks: its deterministic open-loop play
    # is the relocation run's, task for task.
    nominal = getattr(ran.env.scene, param)
    index = [tuple(v) if isinstance(v, list) else v for v in result["values"]].index(nominal)
    run = _load("relocate/standard/eval.json")
    assert result["eval_tasks"] == run["tasks"]
    assert result["open_loop_success"][index] == run["open_loop_success_deterministic"]


def test_provenance_names_the_code_imported_at_start(monkeypatch) -> None:
    """A result's commit is the code the process loaded, read once at import: a run that asks git
    when it writes (minutes or hours later) names whatever was committed meanwhile."""
    import subprocess

    from mjx_chop import io

    def no_git(*args, **kwargs):
        raise AssertionError("provenance() ran git again instead of using CODE_AT_IMPORT")

    monkeypatch.setattr(subprocess, "run", no_git)
    record = io.provenance("x")
    assert record["commit"] == io.CODE_AT_IMPORT["commit"] and record["git_dirty"] == io.CODE_AT_IMPORT["git_dirty"]
    assert len(record["commit"]) in (0, 40)  # a full hash, or "" outside a git checkout


def test_provenance_lists_the_package_files_the_process_ran() -> None:
    """``code_files``: the digest of every loaded package module and of its subpackage's data,
    nothing the process did not load (a fresh interpreter, so other tests' imports do not count)."""
    import subprocess
    import sys

    from mjx_chop import io

    script = ("import json, mjx_chop.scene.builder; from mjx_chop import io; "
              "print(json.dumps(io.provenance('x')['code_files']))")
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, check=True)
    files = json.loads(out.stdout.strip().splitlines()[-1])
    for rel in ("mjx_chop/io.py", "mjx_chop/scene/builder.py", "mjx_chop/scene/data/grip_standard.json"):
        assert files[rel] == io.file_digest(os.path.join(ROOT, rel)), rel
    assert not any(rel.startswith(("mjx_chop/planner/", "mjx_chop/control/", "mjx_chop/jobs/")) for rel in files)


def test_changed_code_names_the_files_that_differ_from_the_record(tmp_path, monkeypatch) -> None:
    from mjx_chop import io

    monkeypatch.setattr(io, "REPO_ROOT", str(tmp_path))
    for name, text in (("a.py", "x = 1\n"), ("b.py", "y = 2\n"), ("c.json", "{}")):
        (tmp_path / name).write_text(text)
    record = {"code_files": {n: io.file_digest(str(tmp_path / n)) for n in ("a.py", "b.py", "c.json")}}
    assert io.changed_code(record) == []
    (tmp_path / "b.py").write_text("y = 3\n")
    (tmp_path / "c.json").unlink()
    assert io.changed_code(record) == ["b.py", "c.json"]
    assert io.changed_code({"commit": "0" * 40}) is None  # a record older than the list
