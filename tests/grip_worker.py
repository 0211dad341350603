"""One process of the two-process grip tests (tests/test_distributed.py), the suite's tiny trainer:
grip-all over two styles with one BO evaluation each (styles split over the processes), then one
style's BO with a round of two candidates (candidates split over the processes)."""
from __future__ import annotations

import sys

import mjx_chop  # (XLA flags before jax starts)
from mjx_chop import distributed

distributed.initialize()  # before any array: the CPU collectives are chosen at backend start
mjx_chop.enable_compilation_cache()  # the test's second launch and its one-process runs reuse the compiles


def configs(batch: int = 1, max_evals: int = 1):
    from conftest import TINY_PPO, TINY_TRACKING

    from mjx_chop.control.opening import OpeningSearch
    from mjx_chop.grip.bo import BOConfig
    from mjx_chop.jobs.grip import make_run_config

    return [make_run_config(style, "cpu", 0, ppo=TINY_PPO, tracking=TINY_TRACKING, bo=BOConfig(max_evals=max_evals, batch=batch, feasible_pool=16),
                            opening=OpeningSearch(iterations=1, population=4, elite=2))
            for style in ("standard", "1,1,1,1,2")]


CANDIDATES = {"batch": 2, "max_evals": 2}  # one round of two


def main(out: str) -> int:
    """``out/styles``: grip-all of two styles; ``out/candidates``: one style, a round of two."""
    from mjx_chop.jobs.grip import run_grip, run_grip_all

    rows = run_grip_all(configs(), out + "/styles", log=lambda s: None)
    assert (len(rows) == 2) == distributed.layout().is_coordinator, rows
    history = run_grip(configs(**CANDIDATES)[0], out + "/candidates", log=lambda s: None, artifacts=False)
    assert len(history) == CANDIDATES["max_evals"], history
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
