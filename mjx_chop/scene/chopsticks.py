"""Quaternion helpers and the 7-DoF chopsticks description (paper §6, SPEC §1).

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

from mjx_chop.scene.layout import StickLayout


def quat_mul(a: jax.Array, b: jax.Array) -> jax.Array:
    """Hamilton product a ⊗ b, shapes (..., 4)."""
    aw, ax, ay, az = jnp.moveaxis(a, -1, 0)
    bw, bx, by, bz = jnp.moveaxis(b, -1, 0)
    return jnp.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)


def quat_conj(q: jax.Array) -> jax.Array:
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def quat_rotate(q: jax.Array, v: jax.Array) -> jax.Array:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4)."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * jnp.cross(u, v)
    return v + w * t + jnp.cross(u, t)


def quat_from_axis_angle(axis: jax.Array, angle: jax.Array) -> jax.Array:
    """Quaternion of a rotation by ``angle`` (rad, (...)) about unit ``axis`` (..., 3)."""
    half = 0.5 * jnp.asarray(angle)[..., None]
    return jnp.concatenate([jnp.cos(half), jnp.sin(half) * axis], axis=-1)


def quat_angle(a: jax.Array, b: jax.Array) -> jax.Array:
    """Θ(a, b): the absolute rotation angle (rad, in [0, π]) between two orientations."""
    dot = jnp.abs(jnp.sum(a * b, axis=-1))
    return 2.0 * jnp.arccos(jnp.clip(dot, 0.0, 1.0))


def quat_x_axis(q: jax.Array) -> jax.Array:
    """The body x axis (..., 3) of orientation q (..., 4)."""
    return quat_rotate(q, jnp.broadcast_to(jnp.array([1.0, 0.0, 0.0], q.dtype), q.shape[:-1] + (3,)))


def quat_slerp(a: jax.Array, b: jax.Array, t: jax.Array) -> jax.Array:
    """Spherical interpolation from a to b at t ∈ [0, 1] (shortest arc)."""
    dot = jnp.sum(a * b, axis=-1, keepdims=True)
    b = jnp.where(dot < 0, -b, b)
    dot = jnp.abs(dot)
    theta = jnp.arccos(jnp.clip(dot, -1.0, 1.0))
    t = jnp.asarray(t)[..., None]
    small = theta < 1e-4
    s = jnp.where(small, 1.0, jnp.sin(theta))
    wa = jnp.where(small, 1.0 - t, jnp.sin((1.0 - t) * theta) / s)
    wb = jnp.where(small, t, jnp.sin(t * theta) / s)
    q = wa * a + wb * b
    return q / jnp.linalg.norm(q, axis=-1, keepdims=True)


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
