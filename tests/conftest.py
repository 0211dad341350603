"""Shared fixtures. The persistent compilation cache makes warm re-runs of the suite fast."""
from __future__ import annotations

import mjx_chop  # noqa: F401  (sets the XLA CPU flags before jax starts)

mjx_chop.enable_compilation_cache()

from mjx_chop.control.ppo import PPOConfig  # noqa: E402
from mjx_chop.control.tracking import TrackingConfig  # noqa: E402

# One tiny trainer and one shortened tracking task for every test that trains: the same
# shapes and constants give the same XLA programs, so the persistent cache compiles them once.
TINY_PPO = PPOConfig(num_envs=4, unroll_length=16, num_epochs=2, epochs_per_call=1,
                     minibatch_size=32, updates_per_epoch=1, hidden=(32, 32), lr_policy=3e-4, lr_value=1e-3,
                     sigma_start=0.05, sigma_end=0.01, sigma_decay_steps=128)
TINY_TRACKING = TrackingConfig(impl="c", episode_steps=20)
