"""The XLA CPU flags ``import mjx_chop`` sets (package docstring, SPEC §8): each one added unless
the user already named it, and a user's own value kept."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

FLAGS = ("--xla_cpu_use_fusion_emitters=false", "--xla_cpu_enable_concurrency_optimized_scheduler=false",
         "--xla_cpu_max_isa=AVX2")


def _flags_after_import(xla_flags: str | None) -> list[str]:
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    if xla_flags is not None:
        env["XLA_FLAGS"] = xla_flags
    code = "import os, mjx_chop; print(os.environ['XLA_FLAGS'])"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.split()


def test_import_sets_every_cpu_flag() -> None:
    assert sorted(_flags_after_import(None)) == sorted(FLAGS)


@pytest.mark.parametrize("own", ["--xla_cpu_max_isa=AVX512", "--xla_cpu_use_fusion_emitters=true"])
def test_a_users_own_value_is_kept(own: str) -> None:
    flags = _flags_after_import(f"--xla_dump_to=/tmp/x {own}")
    name = own.split("=")[0]
    assert [f for f in flags if f.startswith(name + "=")] == [own]
    assert "--xla_dump_to=/tmp/x" in flags
    assert set(FLAGS) - {f for f in FLAGS if f.startswith(name + "=")} <= set(flags)
