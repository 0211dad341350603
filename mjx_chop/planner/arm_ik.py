"""Analytic inverse kinematics of the 7-DoF arm (Tolani et al. 2000 style), in JAX.

The arm (scene/builder.py): shoulder fixed at ``SHOULDER_POS`` with joints yaw (z), pitch (y),
roll (x); upper arm 0.3 m along its x; elbow pitch (y); forearm 0.3 m along x; wrist roll (x),
pitch (y), yaw (z) at the palm origin. The three wrist axes meet at the palm origin, so the
wrist centre is the palm position and the problem splits:

1. elbow angle from the shoulder–wrist distance (law of cosines, elbow bent to negative angles);
2. shoulder rotation: any rotation taking the bent arm's shoulder→wrist vector onto the target's,
   then a swivel ψ about the shoulder→wrist axis (the redundant DoF); Z-Y-X Euler angles;
3. wrist angles from the remaining rotation, X-Y-Z Euler angles.

``solve(pos, rot, q_ref)`` tries ``n_swivel`` swivel angles at once, keeps those inside every
joint range, and returns the one closest to ``q_ref`` (continuity along a trajectory), with a
``reachable`` flag; pure and jittable, vmap over targets.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.scene.builder import ARM_JOINTS, FOREARM, SHOULDER_POS, UPPER_ARM

LOWER = np.array([r[0] for _, _, r in ARM_JOINTS])
UPPER = np.array([r[1] for _, _, r in ARM_JOINTS])


def _rx(a: jax.Array) -> jax.Array:
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([o, z, z], -1), jnp.stack([z, c, -s], -1), jnp.stack([z, s, c], -1)], -2)


def _ry(a: jax.Array) -> jax.Array:
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([c, z, s], -1), jnp.stack([z, o, z], -1), jnp.stack([-s, z, c], -1)], -2)


def _rz(a: jax.Array) -> jax.Array:
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([c, -s, z], -1), jnp.stack([s, c, z], -1), jnp.stack([z, z, o], -1)], -2)


def _axis_angle(axis: jax.Array, angle: jax.Array) -> jax.Array:
    k = jnp.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    angle = jnp.asarray(angle)[..., None, None]
    return jnp.eye(3) + jnp.sin(angle) * k + (1 - jnp.cos(angle)) * (k @ k)


def forward(q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Palm position (3,) m and rotation (3, 3) in the world for arm angles q (7,) rad."""
    shoulder = _rz(q[0]) @ _ry(q[1]) @ _rx(q[2])
    elbow = shoulder @ _ry(q[3])
    pos = jnp.asarray(SHOULDER_POS) + shoulder @ jnp.array([UPPER_ARM, 0.0, 0.0]) + elbow @ jnp.array([FOREARM, 0.0, 0.0])
    rot = elbow @ _rx(q[4]) @ _ry(q[5]) @ _rz(q[6])
    return pos, rot


class ArmIKResult(NamedTuple):
    q: jax.Array  # (7,) rad
    reachable: jax.Array  # () bool: inside the workspace and every joint range
    position_error: jax.Array  # () m, of FK(q) against the target (0 when reachable)


def solve(pos: jax.Array, rot: jax.Array, q_ref: jax.Array | None = None, n_swivel: int = 64) -> ArmIKResult:
    """Arm angles putting the palm at ``pos`` (3,) m with rotation ``rot`` (3, 3)."""
    pos = jnp.asarray(pos, jnp.float32)
    rot = jnp.asarray(rot, jnp.float32)
    q_ref = jnp.zeros(7) if q_ref is None else jnp.asarray(q_ref, jnp.float32)
    w = pos - jnp.asarray(SHOULDER_POS)
    d = jnp.linalg.norm(w)
    l1, l2 = UPPER_ARM, FOREARM
    in_reach = (d <= l1 + l2 - 1e-6) & (d >= abs(l1 - l2) + 1e-6)
    cos_e = jnp.clip((d ** 2 - l1 ** 2 - l2 ** 2) / (2 * l1 * l2), -1.0, 1.0)
    elbow = -jnp.arccos(cos_e)  # the elbow range is [-2.5, 0.1]: bend to negative angles
    # Shoulder→wrist vector of the bent arm in the shoulder frame (x–z plane).
    v = jnp.array([l1, 0.0, 0.0]) + _ry(elbow) @ jnp.array([l2, 0.0, 0.0])
    v_hat = v / jnp.linalg.norm(v)
    w_hat = w / jnp.maximum(d, 1e-9)
    # Minimal rotation v̂ → ŵ (Rodrigues), with the antiparallel case handled by a fixed axis.
    cross = jnp.cross(v_hat, w_hat)
    s, c = jnp.linalg.norm(cross), jnp.dot(v_hat, w_hat)
    axis = jnp.where(s > 1e-6, cross / jnp.maximum(s, 1e-9), jnp.array([0.0, 0.0, 1.0]))
    base = _axis_angle(axis, jnp.arctan2(s, c))
    psi = jnp.linspace(-jnp.pi, jnp.pi, n_swivel, endpoint=False)
    shoulder = jax.vmap(lambda p: _axis_angle(w_hat, p) @ base)(psi)  # (S, 3, 3)
    # Z-Y-X Euler: shoulder = Rz(a) Ry(b) Rx(g)
    b = -jnp.arcsin(jnp.clip(shoulder[:, 2, 0], -1.0, 1.0))
    a = jnp.arctan2(shoulder[:, 1, 0], shoulder[:, 0, 0])
    g = jnp.arctan2(shoulder[:, 2, 1], shoulder[:, 2, 2])
    wrist = jnp.einsum("sji,jk->sik", shoulder @ _ry(elbow), rot)  # (R_s R_e)^T R
    # X-Y-X... X-Y-Z Euler: wrist = Rx(r) Ry(p) Rz(y)
    p = jnp.arcsin(jnp.clip(wrist[:, 0, 2], -1.0, 1.0))
    r = jnp.arctan2(-wrist[:, 1, 2], wrist[:, 2, 2])
    y = jnp.arctan2(-wrist[:, 0, 1], wrist[:, 0, 0])
    qs = jnp.stack([a, b, g, jnp.full_like(a, elbow), r, p, y], axis=-1)  # (S, 7)
    inside = jnp.all((qs >= jnp.asarray(LOWER) - 1e-6) & (qs <= jnp.asarray(UPPER) + 1e-6), axis=-1)
    cost = jnp.sum((qs - q_ref) ** 2, axis=-1) + jnp.where(inside, 0.0, 1e6)
    best = jnp.argmin(cost)
    q = qs[best]
    reachable = in_reach & inside[best]
    err = jnp.linalg.norm(forward(q)[0] - pos)
    return ArmIKResult(q=q, reachable=reachable, position_error=err)
