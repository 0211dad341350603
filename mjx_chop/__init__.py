"""mjx_chop: learning to use chopsticks in diverse gripping styles, on MuJoCo MJX.

Importing the package sets the XLA CPU flags that MJX needs on CPU (SPEC §8) unless the user
already chose them: without ``--xla_cpu_use_fusion_emitters=false`` one jitted kinematics call
on the hand took about a minute to compile; without
``--xla_cpu_enable_concurrency_optimized_scheduler=false`` a vmapped ``mjx.step`` deadlocked;
``--xla_cpu_max_isa=AVX2`` makes CPU results the same on AVX2 and AVX-512 hosts.
The flags must be in the environment before jax initialises its backend, so import
``mjx_chop`` before creating any jax array.
"""
from __future__ import annotations

import os

_CPU_FLAGS = (
    "--xla_cpu_use_fusion_emitters=false",
    "--xla_cpu_enable_concurrency_optimized_scheduler=false",
    # XLA:CPU vectorizes for the host's widest vector unit, which changes the order of float
    # reductions: with AVX-512 (AMD family 26) the grip IK settles into other local minima than
    # with AVX2 (family 25), so every IK-derived result differed between the two. Capped at AVX2,
    # both give the same numbers to the last digit; the trainer's speed is unchanged within noise.
    "--xla_cpu_max_isa=AVX2",
)


def _set_xla_flags() -> None:
    flags = os.environ.get("XLA_FLAGS", "")
    for flag in _CPU_FLAGS:
        name = flag.split("=")[0]
        if name not in flags:
            flags = f"{flags} {flag}".strip()
    os.environ["XLA_FLAGS"] = flags
    os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
    os.environ.setdefault("MUJOCO_GL", "egl")
    # XLA:CPU logs an ERROR line of several kB ("Target machine feature +prefer-no-gather is not
    # supported on the host machine") on every load from the persistent compilation cache, even on
    # the machine that compiled it: it counts LLVM tuning preferences as CPU features
    # (openxla/xla#44565). Only C++-side logs are silenced; set TF_CPP_MIN_LOG_LEVEL=0 to see them.
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")



def _pin_cpus() -> None:
    """``MJX_CHOP_CPUS=0,1`` pins this process to those cores before JAX starts (JAX sizes its
    CPU thread pool by the affinity mask); ``mjx-chop --processes N`` sets it per process."""
    text = os.environ.get("MJX_CHOP_CPUS")
    if not text or not hasattr(os, "sched_setaffinity"):
        return
    try:
        os.sched_setaffinity(0, {int(c) for c in text.split(",")})
    except (ValueError, OSError) as e:
        import sys

        print(f"mjx-chop: error: MJX_CHOP_CPUS={text!r} is not a list of this machine's cores ({e})", file=sys.stderr)
        raise SystemExit(2) from None


_set_xla_flags()
_pin_cpus()


def enable_compilation_cache(path: str | None = None) -> str:
    """Turn on JAX's persistent compilation cache (default ``~/.cache/mjx_chop/jax``).

    Returns the cache directory. Every compile that takes over 0.5 s is stored, so a second
    process (a re-run of the tests, the CLI) loads the XLA executable instead of compiling.
    """
    import jax

    path = path or os.environ.get("MJX_CHOP_JAX_CACHE") or os.path.expanduser("~/.cache/mjx_chop/jax")
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


def import_mjx_quietly() -> None:
    """Import ``mujoco.mjx`` without the "Failed to import warp" lines it prints on every machine
    without warp-lang (every CPU machine); ``--impl warp`` still reports a missing warp as an
    error. Other output of the import is passed on."""
    import contextlib
    import io

    captured = io.StringIO()
    with contextlib.redirect_stdout(captured):
        import mujoco.mjx  # noqa: F401
    for line in captured.getvalue().splitlines():
        if not line.startswith(("Failed to import warp", "Failed to import mujoco_warp")):
            print(line)


__version__ = "0.1.0"

import importlib  # noqa: E402

importlib.import_module("mjx_chop.io")  # records the checkout's commit now (io.CODE_AT_IMPORT)
