"""One process of the two-process sweep test (tests/test_distributed.py): the suite's tiny
impratio sweep (2 groups: one per process), stopped after ``stop_after`` calls or run to the end."""
from __future__ import annotations

import sys

import mjx_chop  # (XLA flags before jax starts)
from mjx_chop import distributed

distributed.initialize()  # before any array: the CPU collectives are chosen at backend start
mjx_chop.enable_compilation_cache()  # the test's second launch and its one-process runs reuse the compiles


def main(out_dir: str, stop_after: str) -> int:
    from test_sweep import TINY

    from mjx_chop.jobs.sweep import run_sweep

    result = run_sweep(TINY, out_dir, throughput=False, log=lambda m: None,
                       stop_after=None if stop_after == "none" else int(stop_after))
    assert (result is not None) == (stop_after == "none" and distributed.layout().is_coordinator), result
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))
