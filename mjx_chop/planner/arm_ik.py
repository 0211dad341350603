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

from mjx_chop.rotations import rot_axis_angle, rot_x, rot_y, rot_z
from mjx_chop.scene.builder import ARM_JOINTS, FOREARM, SHOULDER_POS, UPPER_ARM

LOWER = np.array([r[0] for _, _, r in ARM_JOINTS])
UPPER = np.array([r[1] for _, _, r in ARM_JOINTS])


def forward(q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Palm position (3,) m and rotation (3, 3) in the world for arm angles q (7,) rad."""
    shoulder = rot_z(q[0]) @ rot_y(q[1]) @ rot_x(q[2])
    elbow = shoulder @ rot_y(q[3])
    pos = jnp.asarray(SHOULDER_POS) + shoulder @ jnp.array([UPPER_ARM, 0.0, 0.0]) + elbow @ jnp.array([FOREARM, 0.0, 0.0])
    rot = elbow @ rot_x(q[4]) @ rot_y(q[5]) @ rot_z(q[6])
    return pos, rot


class ArmIKResult(NamedTuple):
    q: jax.Array  # (7,) rad
    reachable: jax.Array  # () bool: inside the workspace and every joint range
    position_error: jax.Array  # () m, of FK(q) against the target (0 when reachable)


class ArmIKCandidates(NamedTuple):
    q: jax.Array  # (S, 7) rad, one solution per swivel angle
    inside: jax.Array  # (S,) bool: inside every joint range
    in_reach: jax.Array  # () bool: the wrist centre is within the arm's annulus


LOCAL_SWIVEL = 0.16  # rad: half-width of the fine swivel grid around q_ref's swivel
N_LOCAL = 17  # fine grid points (0.02 rad apart)


def candidates(pos: jax.Array, rot: jax.Array, n_swivel: int = 64, q_ref: jax.Array | None = None) -> ArmIKCandidates:
    """Swivel solutions putting the palm at ``pos`` (3,) m with rotation ``rot``: ``n_swivel``
    around the circle and, with ``q_ref``, a fine grid of ``N_LOCAL`` within ±LOCAL_SWIVEL of
    q_ref's own swivel angle (its elbow direction about the shoulder→wrist axis), so a
    trajectory can creep along a joint limit instead of jumping a whole grid step."""
    pos = jnp.asarray(pos, jnp.float32)
    rot = jnp.asarray(rot, jnp.float32)
    w = pos - jnp.asarray(SHOULDER_POS)
    d = jnp.linalg.norm(w)
    l1, l2 = UPPER_ARM, FOREARM
    in_reach = (d <= l1 + l2 - 1e-6) & (d >= abs(l1 - l2) + 1e-6)
    cos_e = jnp.clip((d ** 2 - l1 ** 2 - l2 ** 2) / (2 * l1 * l2), -1.0, 1.0)
    elbow = -jnp.arccos(cos_e)  # the elbow range is [-2.5, 0.1]: bend to negative angles
    # Shoulder→wrist vector of the bent arm in the shoulder frame (x–z plane).
    v = jnp.array([l1, 0.0, 0.0]) + rot_y(elbow) @ jnp.array([l2, 0.0, 0.0])
    v_hat = v / jnp.linalg.norm(v)
    w_hat = w / jnp.maximum(d, 1e-9)
    # Minimal rotation v̂ → ŵ (Rodrigues), with the antiparallel case handled by a fixed axis.
    cross = jnp.cross(v_hat, w_hat)
    s, c = jnp.linalg.norm(cross), jnp.dot(v_hat, w_hat)
    axis = jnp.where(s > 1e-6, cross / jnp.maximum(s, 1e-9), jnp.array([0.0, 0.0, 1.0]))
    base = rot_axis_angle(axis, jnp.arctan2(s, c))
    psi = jnp.linspace(-jnp.pi, jnp.pi, n_swivel, endpoint=False)
    if q_ref is not None:
        ref = swivel_of(jnp.asarray(q_ref, jnp.float32), base, w_hat)
        psi = jnp.concatenate([psi + ref, ref + jnp.linspace(-LOCAL_SWIVEL, LOCAL_SWIVEL, N_LOCAL)])
    shoulder = jax.vmap(lambda p: rot_axis_angle(w_hat, p) @ base)(psi)  # (S, 3, 3)
    # Z-Y-X Euler: shoulder = Rz(a) Ry(b) Rx(g)
    b = -jnp.arcsin(jnp.clip(shoulder[:, 2, 0], -1.0, 1.0))
    a = jnp.arctan2(shoulder[:, 1, 0], shoulder[:, 0, 0])
    g = jnp.arctan2(shoulder[:, 2, 1], shoulder[:, 2, 2])
    wrist = jnp.einsum("sji,jk->sik", shoulder @ rot_y(elbow), rot)  # (R_s R_e)^T R
    # X-Y-Z Euler: wrist = Rx(r) Ry(p) Rz(y)
    p = jnp.arcsin(jnp.clip(wrist[:, 0, 2], -1.0, 1.0))
    r = jnp.arctan2(-wrist[:, 1, 2], wrist[:, 2, 2])
    y = jnp.arctan2(-wrist[:, 0, 1], wrist[:, 0, 0])
    qs = jnp.stack([a, b, g, jnp.full_like(a, elbow), r, p, y], axis=-1)  # (S, 7)
    inside = jnp.all((qs >= jnp.asarray(LOWER) - 1e-6) & (qs <= jnp.asarray(UPPER) + 1e-6), axis=-1)
    return ArmIKCandidates(qs, inside, in_reach)


def swivel_of(q: jax.Array, base: jax.Array, w_hat: jax.Array) -> jax.Array:
    """Swivel angle (rad) of arm angles q about the unit shoulder→wrist axis ``w_hat``, measured
    from the elbow direction of the zero-swivel shoulder rotation ``base``."""
    e_ref = base @ jnp.array([1.0, 0.0, 0.0])
    e_q = rot_z(q[0]) @ rot_y(q[1]) @ rot_x(q[2]) @ jnp.array([1.0, 0.0, 0.0])
    a = e_ref - jnp.dot(e_ref, w_hat) * w_hat
    b = e_q - jnp.dot(e_q, w_hat) * w_hat
    return jnp.arctan2(jnp.dot(jnp.cross(a, b), w_hat), jnp.dot(a, b))


def pick(cands: ArmIKCandidates, q_ref: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The in-range candidate closest to ``q_ref`` (7,) and whether there is one."""
    cost = jnp.sum((cands.q - q_ref) ** 2, axis=-1) + jnp.where(cands.inside, 0.0, 1e6)
    best = jnp.argmin(cost)
    return cands.q[best], cands.in_reach & cands.inside[best]


def solve(pos: jax.Array, rot: jax.Array, q_ref: jax.Array | None = None, n_swivel: int = 64) -> ArmIKResult:
    """Arm angles putting the palm at ``pos`` (3,) m with rotation ``rot`` (3, 3), closest to
    ``q_ref`` (default zeros) among the in-range swivel solutions."""
    q_ref = jnp.zeros(7) if q_ref is None else jnp.asarray(q_ref, jnp.float32)
    q, reachable = pick(candidates(pos, rot, n_swivel, q_ref), q_ref)
    err = jnp.linalg.norm(forward(q)[0] - jnp.asarray(pos, jnp.float32))
    return ArmIKResult(q=q, reachable=reachable, position_error=err)
