"""The hand motion that opens the chopsticks: dq/dφ of a grip, from the grip IK itself.

The paper solves the hand's reference trajectory from the planned chopsticks trajectory by IK
(§3: "the hand and arm trajectories are then solved from the desired chopsticks trajectory
using inverse kinematics"), so r_hand rewards the hand for moving the way the sticks move. For
the open-close maneuvers we solve the same IK once more with the upper stick opened by
``phi`` (the 7-DoF chopsticks description: lower stick fixed, upper stick turned about its
pivot), each finger keeping its contact x, warm-started at the closed solution; the hand
reference is then q̃(t) = q_settled + φ(t) · dq/dφ with dq/dφ = (q_open − q_closed) / phi.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.grip.ik import GripIK, IKResult, StyleArrays
from mjx_chop.scene.chopsticks import ChopsticksKinematics, frame_quat
from mjx_chop.rotations import quat_x_axis

OPENING_PHI = 0.14  # rad: the largest opening of the default maneuvers


def opened_sticks(ik: GripIK, phi: float) -> tuple[jax.Array, jax.Array]:
    """(rear ends (2, 3), axes (2, 3)) of the layout's pair opened by ``phi`` rad (palm frame)."""
    lay = ik.layout
    kin = ChopsticksKinematics.from_layout(lay)
    lower_pos = jnp.asarray(lay.centre(1), jnp.float32)
    lower_quat = jnp.asarray(frame_quat(lay.axis[1], np.array([0.0, 0.0, 1.0])), jnp.float32)
    pos, quat = kin.sticks(lower_pos, lower_quat, jnp.asarray(phi, jnp.float32))
    axis = quat_x_axis(quat)
    return (pos - 0.5 * lay.length * axis).astype(jnp.float32), axis.astype(jnp.float32)


def hand_opening(ik: GripIK, x: jax.Array, sa: StyleArrays, closed: IKResult,
                 phi: float = OPENING_PHI) -> tuple[np.ndarray, np.ndarray]:
    """dq/dφ (B, n_hand) rad/rad for a batch of grips (x (B, N), StyleArrays and ``closed``
    with leading B), and the opened IK's contact residuals (B, N) m."""
    b = x.shape[0]
    rear, axis = opened_sticks(ik, phi)
    sticks = (jnp.broadcast_to(rear, (b, 2, 3)), jnp.broadcast_to(axis, (b, 2, 3)))
    opened = ik.solve_opened_batch(jnp.asarray(x, jnp.float32), sa, sticks, closed.q, closed.theta)
    return np.asarray((opened.q - closed.q) / phi), np.asarray(opened.residual)
