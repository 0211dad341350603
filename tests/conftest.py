"""Shared fixtures. The persistent compilation cache makes warm re-runs of the suite fast."""
from __future__ import annotations

import os

# The suite's programs are tiny and compiled once each, so compile time is most of its wall
# time: LLVM at -O0 without its expensive passes cut a cold imitation test from 119 s to 73 s.
# Set before jax starts (mjx_chop adds its own flags after these); the job subprocesses that
# some tests spawn inherit them.
_TEST_FLAGS = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {_TEST_FLAGS}".strip()

import mjx_chop  # noqa: E402,F401  (sets the XLA CPU flags before jax starts)

mjx_chop.enable_compilation_cache()
mjx_chop.import_mjx_quietly()

from mjx_chop.control.ppo import PPOConfig  # noqa: E402
from mjx_chop.control.tracking import TrackingConfig  # noqa: E402

# One tiny trainer and one shortened tracking task for every test that trains: the same
# shapes and constants give the same XLA programs, so the persistent cache compiles them once.
TINY_PPO = PPOConfig(num_envs=4, unroll_length=16, num_epochs=2, epochs_per_call=1,
                     minibatch_size=32, updates_per_epoch=1, hidden=(32, 32), lr_policy=3e-4, lr_value=1e-3,
                     sigma_start=0.05, sigma_end=0.01, sigma_decay_steps=128)
TINY_TRACKING = TrackingConfig(impl="c", episode_steps=20)
