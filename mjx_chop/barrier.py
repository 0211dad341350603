"""The paper's clamped log barrier (SPEC §4), shared by the grip IK and the trajectory optimizer."""
from __future__ import annotations

import jax
import jax.numpy as jnp


def clog(z: jax.Array, z0: float, floor: float, below_start: float, below_weight: float) -> jax.Array:
    """clog(z, z0) = −(z − z0)²/z · ln(z/z0) for 0 < z < z0, 0 for z ≥ z0 (same units as z).

    The log term is evaluated at z clipped to [``floor``, z0] (finite values and gradients for any
    z, infinite clearances included), and continued below ``below_start`` by the quadratic
    ``below_weight`` · (z − below_start)², so a penetrating start still has a useful gradient."""
    zc = jnp.clip(z, floor, z0)
    barrier = jnp.where(z < z0, -((zc - z0) ** 2) / zc * jnp.log(zc / z0), 0.0)
    return barrier + below_weight * jnp.minimum(z - below_start, 0.0) ** 2
