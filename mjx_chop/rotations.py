"""Rotation matrices, Euler angles and the 6-D rotation feature, in JAX (pure, vmappable).

Quaternions are (w, x, y, z) and live in ``mjx_chop.scene.chopsticks``; this module holds the
matrix side shared by the hand and arm kinematics and the planner.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp


def rot_x(a: jax.Array) -> jax.Array:
    """(..., 3, 3) rotation about x by a (...) rad."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([o, z, z], -1), jnp.stack([z, c, -s], -1), jnp.stack([z, s, c], -1)], -2)


def rot_y(a: jax.Array) -> jax.Array:
    """(..., 3, 3) rotation about y by a (...) rad."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([c, z, s], -1), jnp.stack([z, o, z], -1), jnp.stack([-s, z, c], -1)], -2)


def rot_z(a: jax.Array) -> jax.Array:
    """(..., 3, 3) rotation about z by a (...) rad."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([c, -s, z], -1), jnp.stack([s, c, z], -1), jnp.stack([z, z, o], -1)], -2)


def rot_axis_angle(axis: jax.Array, angle: jax.Array) -> jax.Array:
    """Rotation matrix (..., 3, 3) about unit ``axis`` (3,) by ``angle`` (...) rad (Rodrigues)."""
    k = jnp.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    angle = jnp.asarray(angle)[..., None, None]
    return jnp.eye(3) + jnp.sin(angle) * k + (1 - jnp.cos(angle)) * (k @ k)


def euler_zyx_to_mat(euler: jax.Array) -> jax.Array:
    """R = Rz(yaw) Ry(pitch) Rx(roll) from euler (..., 3) = (yaw, pitch, roll) rad."""
    return rot_z(euler[..., 0]) @ rot_y(euler[..., 1]) @ rot_x(euler[..., 2])


def mat_to_euler_zyx(r: jax.Array) -> jax.Array:
    """Inverse of ``euler_zyx_to_mat``: (yaw, pitch, roll) (..., 3), pitch in [−π/2, π/2]."""
    pitch = -jnp.arcsin(jnp.clip(r[..., 2, 0], -1.0, 1.0))
    yaw = jnp.arctan2(r[..., 1, 0], r[..., 0, 0])
    roll = jnp.arctan2(r[..., 2, 1], r[..., 2, 2])
    return jnp.stack([yaw, pitch, roll], axis=-1)


def quat_to_mat(q: jax.Array) -> jax.Array:
    """(..., 3, 3) rotation of unit quaternions q (..., 4) (w, x, y, z)."""
    w, x, y, z = jnp.moveaxis(q, -1, 0)
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def mat_to_quat(r: jax.Array) -> jax.Array:
    """Unit quaternion (..., 4), w ≥ 0, of rotation matrices (..., 3, 3) (branch-free Shepperd)."""
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    candidates = jnp.stack([
        jnp.stack([1 + m00 + m11 + m22, r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0],
                   r[..., 1, 0] - r[..., 0, 1]], -1),
        jnp.stack([r[..., 2, 1] - r[..., 1, 2], 1 + m00 - m11 - m22, r[..., 0, 1] + r[..., 1, 0],
                   r[..., 0, 2] + r[..., 2, 0]], -1),
        jnp.stack([r[..., 0, 2] - r[..., 2, 0], r[..., 0, 1] + r[..., 1, 0], 1 - m00 + m11 - m22,
                   r[..., 1, 2] + r[..., 2, 1]], -1),
        jnp.stack([r[..., 1, 0] - r[..., 0, 1], r[..., 0, 2] + r[..., 2, 0], r[..., 1, 2] + r[..., 2, 1],
                   1 - m00 - m11 + m22], -1),
    ], -2)  # (..., 4 candidates, 4); candidate k is 4·q·q_k, best conditioned where its k-th entry is largest
    diag = jnp.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    best = jnp.argmax(diag, axis=-1)
    q = jnp.take_along_axis(candidates, best[..., None, None], axis=-2)[..., 0, :]
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    return q * jnp.where(q[..., :1] < 0, -1.0, 1.0)


def rot6d(r: jax.Array) -> jax.Array:
    """The 6-D rotation feature (first two columns of R, Zhou et al. 2019), (..., 6)."""
    return jnp.concatenate([r[..., :, 0], r[..., :, 1]], axis=-1)
