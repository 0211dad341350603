"""One process of the two-process grip-all test (tests/test_distributed.py): two styles with the
suite's tiny trainer and one BO evaluation each, split over the processes."""
from __future__ import annotations

import sys

import mjx_chop  # noqa: F401  (XLA flags before jax starts)
from mjx_chop import distributed

distributed.initialize()  # before any array: the CPU collectives are chosen at backend start


def configs():
    from conftest import TINY_PPO, TINY_TRACKING

    from mjx_chop.control.opening import OpeningSearch
    from mjx_chop.grip.bo import BOConfig
    from mjx_chop.jobs.grip import make_run_config

    return [make_run_config(style, "cpu", 0, ppo=TINY_PPO, tracking=TINY_TRACKING, bo=BOConfig(max_evals=1),
                            opening=OpeningSearch(iterations=1, population=4, elite=2))
            for style in ("standard", "1,1,1,1,2")]


def main(out: str) -> int:
    from mjx_chop.jobs.grip import run_grip_all

    rows = run_grip_all(configs(), out, log=lambda s: None)
    assert (len(rows) == 2) == distributed.layout().is_coordinator, rows
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
