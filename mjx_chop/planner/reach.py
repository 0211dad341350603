"""Where the hand must be for a chopsticks pose, and whether the arm can put it there (paper §6.1).

The grip fixes the lower stick in the palm frame (``scene.layout.default_stick_layout``), so a
lower-stick pose (position = stick centre (3,) m, rotation (3, 3)) gives the palm pose, and the
analytic arm IK (``planner.arm_ik``) says whether it is reachable. The reachability data are
random lower-stick poses with the lower tip in an operating cuboid over the table and the
orientation uniform over the Euler box of the configuration bins.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.planner import arm_ik
from mjx_chop.planner.grasp import EULER_LOWER, EULER_UPPER
from mjx_chop.rotations import euler_zyx_to_mat, quat_to_mat, rot6d
from mjx_chop.scene.chopsticks import frame_quat
from mjx_chop.scene.layout import StickLayout

# Operating cuboid of the lower tip over the table (m, world): 0.5 × 0.5 × 0.25 (paper).
CUBOID_LOWER = np.array([-0.15, -0.25, 0.0], np.float32)
CUBOID_UPPER = np.array([0.35, 0.25, 0.25], np.float32)


@dataclasses.dataclass(frozen=True)
class GripFrame:
    """The lower stick's pose in the palm frame: centre ``pos`` (3,) m, rotation ``rot`` (3, 3);
    ``half_length`` m (centre → tip)."""

    pos: np.ndarray
    rot: np.ndarray
    half_length: float

    @classmethod
    def from_layout(cls, layout: StickLayout) -> "GripFrame":
        quat = frame_quat(layout.axis[1], np.array([0.0, 0.0, 1.0]))
        rot = np.asarray(quat_to_mat(jnp.asarray(quat, jnp.float32)))
        return cls(layout.centre(1).astype(np.float32), rot.astype(np.float32), 0.5 * layout.length)

    def palm_pose(self, stick_pos: jax.Array, stick_rot: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Palm position (3,) and rotation (3, 3) holding the lower stick at (stick_pos, stick_rot)."""
        palm_rot = stick_rot @ jnp.asarray(self.rot).T
        return stick_pos - palm_rot @ jnp.asarray(self.pos), palm_rot

    def arm_solution(self, stick_pos: jax.Array, stick_rot: jax.Array, q_ref: jax.Array | None = None,
                     n_swivel: int = 64) -> arm_ik.ArmIKResult:
        """Arm IK for the palm pose that holds the lower stick at the given pose."""
        pos, rot = self.palm_pose(stick_pos, stick_rot)
        return arm_ik.solve(pos, rot, q_ref, n_swivel)


def reach_features(stick_pos: jax.Array, stick_rot: jax.Array) -> jax.Array:
    """Reachability-network input (..., 9): centre position scaled to the cuboid, 6-D rotation."""
    mid = 0.5 * (CUBOID_LOWER + CUBOID_UPPER)
    half = 0.5 * (CUBOID_UPPER - CUBOID_LOWER)
    return jnp.concatenate([(stick_pos - jnp.asarray(mid)) / jnp.asarray(half), rot6d(stick_rot)], axis=-1)


def sample_stick_poses(key: jax.Array, n: int, half_length: float) -> tuple[jax.Array, jax.Array]:
    """n lower-stick poses: tip uniform in the cuboid, Euler angles uniform in the bin box.
    Returns centres (n, 3) m and rotations (n, 3, 3)."""
    k_pos, k_rot = jax.random.split(key)
    tip = jnp.asarray(CUBOID_LOWER) + jax.random.uniform(k_pos, (n, 3)) * jnp.asarray(CUBOID_UPPER - CUBOID_LOWER)
    euler = jnp.asarray(EULER_LOWER) + jax.random.uniform(k_rot, (n, 3)) * jnp.asarray(EULER_UPPER - EULER_LOWER)
    rot = euler_zyx_to_mat(euler)
    return tip - half_length * rot[:, :, 0], rot


def label_reachability(frame: GripFrame, stick_pos: jax.Array, stick_rot: jax.Array,
                       n_swivel: int = 64) -> jax.Array:
    """(n,) bool: the arm IK finds a solution for each lower-stick pose."""
    return jax.vmap(lambda p, r: frame.arm_solution(p, r, n_swivel=n_swivel).reachable)(stick_pos, stick_rot)
