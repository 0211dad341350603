"""One process of the two-process grip tests (tests/test_distributed.py), the suite's tiny trainer:
"styles" — grip-all over two styles with one BO evaluation each, split over the processes;
"candidates" — one style's BO with rounds of two candidates, split over the processes."""
from __future__ import annotations

import sys

import mjx_chop  # noqa: F401  (XLA flags before jax starts)
from mjx_chop import distributed

distributed.initialize()  # before any array: the CPU collectives are chosen at backend start


def configs(batch: int = 1, max_evals: int = 1):
    from conftest import TINY_PPO, TINY_TRACKING

    from mjx_chop.control.opening import OpeningSearch
    from mjx_chop.grip.bo import BOConfig
    from mjx_chop.jobs.grip import make_run_config

    return [make_run_config(style, "cpu", 0, ppo=TINY_PPO, tracking=TINY_TRACKING, bo=BOConfig(max_evals=max_evals, batch=batch),
                            opening=OpeningSearch(iterations=1, population=4, elite=2))
            for style in ("standard", "1,1,1,1,2")]


CANDIDATES = {"batch": 2, "max_evals": 4}  # two rounds of two


def main(out: str, part: str) -> int:
    from mjx_chop.jobs.grip import run_grip, run_grip_all

    if part == "styles":
        rows = run_grip_all(configs(), out, log=lambda s: None)
        assert (len(rows) == 2) == distributed.layout().is_coordinator, rows
    else:
        history = run_grip(configs(**CANDIDATES)[0], out, log=lambda s: None, artifacts=False)
        assert len(history) == CANDIDATES["max_evals"], history
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))
