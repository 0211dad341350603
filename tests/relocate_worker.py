"""One process of the two-process relocation test (tests/test_distributed.py): the synthetic
setup of tests/test_relocation.py; ``run_relocate``'s first jitted call then stop (checkpoint), or
the rest of the run resumed from that checkpoint."""
from __future__ import annotations

import sys

import mjx_chop  # (XLA flags before jax starts)
from mjx_chop import distributed

distributed.initialize()  # before any array: the CPU collectives are chosen at backend start
mjx_chop.enable_compilation_cache()  # the test's second launch and its one-process runs reuse the compiles

import test_relocation as tr  # noqa: E402


def main(out_dir: str, part: str) -> int:
    """part "first": train the first call and stop (checkpoint); "rest": resume to the end."""
    from mjx_chop.jobs.relocate import run_relocate

    env, cfg, fake_setup = tr.tiny_relocation_run()
    rec = run_relocate(cfg, out_dir, out_dir + "/res", progress=False, stop_after=1 if part == "first" else None,
                       make_setup=fake_setup, sequences=0)
    if part == "first":
        assert rec == {"stopped_after_calls": 1}, rec
    else:
        assert ("policy_success" in rec) == distributed.layout().is_coordinator, rec
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))
