"""Shared fixtures. The persistent compilation cache makes warm re-runs of the suite fast."""
from __future__ import annotations

import mjx_chop  # noqa: F401  (sets the XLA CPU flags before jax starts)

mjx_chop.enable_compilation_cache()
