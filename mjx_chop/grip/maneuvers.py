"""The three reference maneuvers of the grip evaluation (paper §5.4, Fig. basicskill).

Each is one second long: the chopsticks open and close several times while the arm holds a
static pose that points them in a different direction. In the palm frame the lower stick stays
at its grip pose and the opening angle follows φ(t) = φ_max · ½ (1 − cos 2π f t) (starts
closed, ``f`` openings per second; it ends closed only for whole f, so the 2.5-Hz maneuver ends
open). References are sampled at the control rate and padded
past the end so the policy's look-ahead (SPEC §5: 6 frames at 0.05 s) is always defined.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.scene.chopsticks import ChopsticksKinematics
from mjx_chop.scene.keyframe import ARM_KEYFRAME


@dataclasses.dataclass(frozen=True)
class Maneuver:
    """One open-close motion: ``arm_offset`` (7,) rad added to ``ARM_KEYFRAME`` (static arm
    pose, sets where the sticks point), ``openings_per_s`` f (Hz), ``max_opening`` φ_max (rad)."""

    name: str
    arm_offset: tuple[float, ...]
    openings_per_s: float
    max_opening: float

    def arm_pose(self) -> np.ndarray:
        return np.asarray(ARM_KEYFRAME) + np.asarray(self.arm_offset)


# Three pointing directions: forward-down (the keyframe), turned left with the wrist rolled, and
# pitched steeply down. Openings of 0.14 rad move the upper tip ~3 cm.
DEFAULT_MANEUVERS = (
    Maneuver("forward", (0.0,) * 7, 2.0, 0.14),
    Maneuver("left", (0.45, 0.0, 0.0, 0.0, -0.5, 0.0, 0.0), 3.0, 0.12),
    Maneuver("down", (0.0, 0.25, 0.0, 0.0, 0.0, 0.6, 0.0), 2.5, 0.14),
)


def opening_angles(maneuver: Maneuver, n_steps: int, ctrl_dt: float, duration_s: float) -> np.ndarray:
    """(n_steps,) φ(t) at t = 0, ctrl_dt, … (closed after ``duration_s``)."""
    t = np.arange(n_steps) * ctrl_dt
    return maneuver.max_opening * 0.5 * (1.0 - np.cos(2.0 * np.pi * maneuver.openings_per_s * np.minimum(t, duration_s)))


def pair_trajectory(kin: ChopsticksKinematics, lower_pos: np.ndarray, lower_quat: np.ndarray,
                    phi: np.ndarray) -> tuple[jax.Array, jax.Array]:
    """Stick poses (T, 2, 3) / (T, 2, 4) with the lower stick fixed and the opening φ (T,)."""
    phi = jnp.asarray(phi, jnp.float32)
    lp = jnp.broadcast_to(jnp.asarray(lower_pos, jnp.float32), phi.shape + (3,))
    lq = jnp.broadcast_to(jnp.asarray(lower_quat, jnp.float32), phi.shape + (4,))
    return kin.sticks(lp, lq, phi)
