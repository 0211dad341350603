"""One process of the two-process trainer tests (tests/test_distributed.py): the suite's tiny
trainer. ``OUT c [SYNC]``: native backend, sync mode SYNC (default: every mode), each record
written by the coordinator to OUT/SYNC.npz. ``OUT jax``: MJX, sync "gradients", every process
writes OUT/jax_PID.npz (the test checks that the processes hold the same parameters)."""
from __future__ import annotations

import os
import sys

import mjx_chop
from mjx_chop import distributed

distributed.initialize()  # before any array: the CPU collectives are chosen at backend start
mjx_chop.enable_compilation_cache()


def main(out: str, impl: str = "c", sync_mode: str | None = None) -> int:
    from mjx_chop.bench import distributed as bench_distributed
    from mjx_chop.control.ppo import SYNC_MODES

    ppo, tracking = bench_distributed.bench_config(tiny=True, impl=impl)
    lay = distributed.layout()
    modes = SYNC_MODES[:1] if impl != "c" else (sync_mode,) if sync_mode else SYNC_MODES
    for sync in modes:
        rec = bench_distributed.train(ppo, tracking, sync=sync)
        if impl != "c":
            bench_distributed.save_record(os.path.join(out, f"{impl}_{lay.process_id}.npz"), rec)
        elif lay.is_coordinator:
            bench_distributed.save_record(os.path.join(out, f"{sync}.npz"), rec)
    distributed.barrier("trainer test done")
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
