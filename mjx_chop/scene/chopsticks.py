"""The 7-DoF chopsticks description (paper §6, SPEC §1); quaternion math is in ``mjx_chop.rotations``.

Quaternions are (w, x, y, z), unit norm. A stick's body frame has its origin at the stick's
centre and its x axis along the stick, rear → tip (as the scene builds them).

The planning description of the pair is the lower stick's pose (position (3,) m, quaternion
(4,)) and the opening angle φ (rad): the upper stick, rigidly attached to the lower one at φ = 0
in the grip layout, turns by φ about the axis perpendicular to both sticks through a pivot on the
upper stick (where the thumb holds it). φ > 0 opens the tips.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.rotations import quat_conj, quat_from_axis_angle, quat_mul, quat_rotate, quat_x_axis
from mjx_chop.scene.layout import StickLayout


def frame_quat(x_axis: np.ndarray, up_hint: np.ndarray) -> np.ndarray:
    from mjx_chop.scene.builder import quat_from_x_axis

    return quat_from_x_axis(np.asarray(x_axis, float), np.asarray(up_hint, float))


@dataclasses.dataclass(frozen=True)
class ChopsticksKinematics:
    """Static geometry of the pair, from a grip layout (host side, numpy constants).

    ``upper_pos0`` / ``upper_quat0``: the upper stick's centre and orientation in the lower
    stick's frame at φ = 0; ``pivot``: the pivot (m) and ``hinge``: the unit opening axis, both in
    the lower stick's frame; ``half_length``: centre → tip distance (m).
    """

    upper_pos0: np.ndarray
    upper_quat0: np.ndarray
    pivot: np.ndarray
    hinge: np.ndarray
    half_length: float

    @classmethod
    def from_layout(cls, layout: StickLayout, pivot_from_rear: float = 0.06) -> "ChopsticksKinematics":
        """From the grip layout. ``pivot_from_rear``: m from the upper stick's rear end to the pivot."""
        up = np.array([0.0, 0.0, 1.0])
        pos = np.stack([layout.centre(k) for k in range(2)])
        quat = np.stack([frame_quat(layout.axis[k], up) for k in range(2)])
        return cls.from_poses(pos, quat, 0.5 * layout.length, pivot_from_rear)

    @classmethod
    def from_poses(cls, pos: np.ndarray, quat: np.ndarray, half_length: float,
                   pivot_from_rear: float = 0.06) -> "ChopsticksKinematics":
        """From the two sticks' poses (centres (2, 3), quaternions (2, 4)) at φ = 0."""
        pos, quat = np.asarray(pos, float), np.asarray(quat, float)
        lower_q = jnp.asarray(quat[1])
        inv = quat_conj(lower_q)

        def to_lower(p: np.ndarray) -> np.ndarray:
            return np.asarray(quat_rotate(inv, jnp.asarray(p - pos[1])))

        axes = np.asarray(quat_x_axis(jnp.asarray(quat)))
        upper_pos0 = to_lower(pos[0])
        upper_quat0 = np.asarray(quat_mul(inv, jnp.asarray(quat[0])))
        pivot = to_lower(pos[0] + (pivot_from_rear - half_length) * axes[0])
        n = np.cross(axes[0], axes[1])
        if np.linalg.norm(n) < 1e-6:  # parallel sticks: open in the plane towards the upper stick
            n = np.cross(axes[1], pos[0] - pos[1])
        hinge = np.asarray(quat_rotate(inv, jnp.asarray(n / np.linalg.norm(n))))
        kin = cls(upper_pos0, upper_quat0, pivot, hinge, float(half_length))
        # Orient the hinge so that φ > 0 separates the tips.
        tips0 = kin.tips(jnp.zeros(3), jnp.array([1.0, 0, 0, 0]), jnp.asarray(0.0))
        tips1 = kin.tips(jnp.zeros(3), jnp.array([1.0, 0, 0, 0]), jnp.asarray(0.05))
        if np.linalg.norm(tips1[0] - tips1[1]) < np.linalg.norm(tips0[0] - tips0[1]):
            kin = dataclasses.replace(kin, hinge=-hinge)
        return kin

    def sticks(self, lower_pos: jax.Array, lower_quat: jax.Array, phi: jax.Array) -> tuple[jax.Array, jax.Array]:
        """The two sticks' poses from the 7-DoF description: positions (..., 2, 3) and
        quaternions (..., 2, 4), index 0 = upper (stick1), 1 = lower (stick2)."""
        rot = quat_from_axis_angle(jnp.asarray(self.hinge, lower_quat.dtype), phi)
        pivot = jnp.asarray(self.pivot, lower_quat.dtype)
        upper_local = pivot + quat_rotate(rot, jnp.asarray(self.upper_pos0, lower_quat.dtype) - pivot)
        upper_q_local = quat_mul(rot, jnp.broadcast_to(jnp.asarray(self.upper_quat0, lower_quat.dtype), rot.shape))
        upper_pos = lower_pos + quat_rotate(lower_quat, upper_local)
        upper_quat = quat_mul(lower_quat, upper_q_local)
        return jnp.stack([upper_pos, lower_pos], axis=-2), jnp.stack([upper_quat, lower_quat], axis=-2)

    def tips(self, lower_pos: jax.Array, lower_quat: jax.Array, phi: jax.Array) -> jax.Array:
        """(..., 2, 3) tip positions of the two sticks."""
        pos, quat = self.sticks(lower_pos, lower_quat, phi)
        return pos + self.half_length * quat_x_axis(quat)

    def describe(self, pos: jax.Array, quat: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Inverse map: (lower position, lower quaternion, φ) of two stick poses (..., 2, 3/4).
        φ is the signed angle of the upper stick about the hinge relative to its φ = 0 pose
        (exact when the sticks are consistent with the description)."""
        lower_pos, lower_quat = pos[..., 1, :], quat[..., 1, :]
        rel = quat_mul(quat_conj(lower_quat), quat[..., 0, :])
        d = quat_mul(rel, quat_conj(jnp.broadcast_to(jnp.asarray(self.upper_quat0, rel.dtype), rel.shape)))
        d = d * jnp.sign(d[..., :1] + 1e-12)
        axis_part = jnp.sum(d[..., 1:] * jnp.asarray(self.hinge, d.dtype), axis=-1)
        phi = 2.0 * jnp.arctan2(axis_part, d[..., 0])
        return lower_pos, lower_quat, phi
