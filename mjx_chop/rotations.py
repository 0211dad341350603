"""Rotations in JAX (pure, vmappable), the one home for rotation math: matrices, Euler angles,
the 6-D rotation feature and quaternions (w, x, y, z), shared by the hand and arm kinematics,
the chopsticks description, the tasks and the planner.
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


# ---------------------------------------------------------------- quaternions (w, x, y, z)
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
