"""The console script: JSON model summary and bad input → one error line, exit status 2."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mjx_chop.cli import main


def test_models_json(capsys) -> None:
    assert main(["models", "--json", "--morphology", "standard,trifinger"]) == 0
    rows = json.loads(capsys.readouterr().out)
    std, tri = rows
    assert (std["nq"], std["nv"], std["nu"], std["hand_dof"], std["arm_dof"], std["free_bodies"]) == (58, 55, 37, 30, 7, 3)
    assert tri["hand_dof"] == 12
    assert std["stick_length_m"] == pytest.approx(0.26) and std["stick_radius_m"] == pytest.approx(0.004)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["models", "--morphology", "octopus"], "unknown morphology 'octopus'"),
        (["bench-sim", "--impl", "cuda"], "unknown impl 'cuda'; allowed: jax, warp, c"),
        (["demo", "--batch", "0"], "--batch=0"),
        (["pose", "1,2,1,0,0"], "style (1,2,1,0,0) is pruned: fingers cross"),
        (["pose", "1,1,1,2"], "has 4 entries; this hand has 5 fingers"),
        (["pose", "standard", "--x", "0.05,0.06"], "--x has 2 values; style (1,1,1,2,0) needs 4"),
        (["pose", "standard", "--x", "0.05,0.06,0.07,0.5"], "x=0.5 m is out of range"),
        (["pose", "standard", "--x", "a,b"], "is not a comma list of numbers"),
        (["styles", "--hand", "octopus"], "unknown morphology 'octopus'"),
        (["grip", "standard", "--budget", "laptop"], "unknown budget 'laptop'; allowed: cpu, paper"),
        (["grip", "standard", "--seed", "x1"], "seed='x1' is not an integer"),
        (["grip", "2,1,1,1,0"], "is pruned"),
        (["grip", "standard", "--evals", "0"], "--evals=0"),
        (["grip-all", "--styles", "standard;1,1"], "has 2 entries"),
        (["grip-all", "--seeds", "0,x"], "--seed='x' is not an integer"),
        (["grip-all", "--seeds", "1,1"], "give distinct integer seeds"),
        (["grip", "standard", "--hand", "octopus"], "unknown morphology 'octopus'"),
        (["grip", "standard", "--impl", "jax"], "noslip_iterations=10 cannot be honoured by impl 'jax'"),
        (["tracking-learns", "--seed", "one"], "--seed='one' is not an integer"),
        (["bench-robustness", "--envs", "0"], "--envs=0 must be ≥ 1"),
        (["bench-train", "--rounds", "0"], "rounds=0 must be ≥ 1"),
        (["poses", "--hand", "long", "--out", "/tmp/poses_long"], "must be a .png file"),
        (["sweep", "--param", "stiffness", "--values", "[1]"], "unknown sweep parameter 'stiffness'"),
        (["sweep", "--param", "solimp", "--values", "[[0.85, 1.2, 0.001]]"], "solimp value [0.85, 1.2, 0.001] is out of range"),
        (["sweep", "--param", "solimp", "--values", "[[0.9, 0.95, 0.001], [0.9]]"], "is ragged"),
        (["sweep", "--param", "impratio", "--values", "[]"], "non-empty list"),
        (["sweep", "--param", "impratio", "--values", "[-1]"], "impratio value -1 is out of range; allowed: > 0"),
        (["sweep", "--param", "friction", "--values", "[-0.5]"], "allowed: ≥ 0"),
        (["sweep", "--param", "friction"], "--values is required"),
        (["sweep", "--param", "impratio", "--task", "throw"], "unknown sweep task 'throw'; allowed: grip, relocate"),
        (["sweep", "--param", "impratio", "--task", "relocate", "--style", "octopus"], "cannot read style 'octopus'"),
        (["sweep", "--param", "impratio", "--seeds", "0,0"], "distinct integers"),
    ],
)
def test_bad_input_exits_2(argv, message) -> None:
    proc = subprocess.run([sys.executable, "-m", "mjx_chop.cli", *argv], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr


def test_output_is_line_buffered_into_a_pipe() -> None:
    """Long runs' progress lines must reach a log file or ``| tee`` as they are printed (Python
    block-buffers a redirected stdout: a sweep logged nothing for its first 10 minutes)."""
    code = "import sys\nfrom mjx_chop.cli import main\nmain(['styles'])\nprint('buffering', sys.stdout.line_buffering, sys.stderr.line_buffering)"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().splitlines()[-1] == "buffering True True"


def test_library_imports_are_quiet() -> None:
    """Importing the package's modules that pull in brax and ``mujoco.mjx`` (the relocation job:
    env core, trainer, backends) prints nothing on a machine without warp-lang (mujoco.mjx prints
    "Failed to import warp" twice there); a real error would still reach stderr."""
    code = "import mjx_chop.jobs.relocate, mjx_chop.jobs.sweep"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Failed to import" not in proc.stdout + proc.stderr
