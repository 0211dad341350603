"""Jittable geometry for the grip IK: segment/capsule distances and hand forward kinematics.

Everything is expressed in the palm frame (x distal, y radial, z dorsal; m). The forward
kinematics reads the hand's static tree from an ``MjModel`` once (host side) and evaluates
``fk(q)`` as pure JAX: per body, x_b = x_parent + R_parent p_b, R_b = R_parent R(quat_b) Π R_axis(q_j)
— the same composition as ``mj_kinematics`` for hinge joints at the body origin.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_chop.errors import ConfigError
from mjx_chop.rotations import rot_axis_angle
from mjx_chop.scene.builder import SceneInfo

_EPS = 1e-9


def closest_on_segment(p: jax.Array, a: jax.Array, b: jax.Array) -> jax.Array:
    """Point of segment [a, b] closest to p (all (..., 3))."""
    ab = b - a
    t = jnp.clip(jnp.sum((p - a) * ab, -1) / (jnp.sum(ab * ab, -1) + _EPS), 0.0, 1.0)
    return a + t[..., None] * ab


def segment_segment_closest(p0: jax.Array, p1: jax.Array, q0: jax.Array, q1: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Closest points (c_p on [p0, p1], c_q on [q0, q1]) of two segments; robust to parallel ones."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e = jnp.sum(d1 * d1, -1), jnp.sum(d2 * d2, -1)
    f, c, b = jnp.sum(d2 * r, -1), jnp.sum(d1 * r, -1), jnp.sum(d1 * d2, -1)
    denom = a * e - b * b
    s = jnp.where(denom > 1e-12, jnp.clip((b * f - c * e) / (denom + _EPS), 0.0, 1.0), 0.0)
    t = (b * s + f) / (e + _EPS)
    # re-clamp t and recompute s where t left [0, 1]
    t_c = jnp.clip(t, 0.0, 1.0)
    s = jnp.where(t == t_c, s, jnp.clip((b * t_c - c) / (a + _EPS), 0.0, 1.0))
    return p0 + s[..., None] * d1, q0 + t_c[..., None] * d2


def capsule_distance(p0: jax.Array, p1: jax.Array, rp: jax.Array, q0: jax.Array, q1: jax.Array, rq: jax.Array) -> jax.Array:
    """Signed surface distance of two capsules (negative = penetration depth), m."""
    cp, cq = segment_segment_closest(p0, p1, q0, q1)
    return jnp.sqrt(jnp.sum((cp - cq) ** 2, -1) + 1e-14) - rp - rq


def _quat_to_mat(q: jax.Array) -> jax.Array:
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


@dataclasses.dataclass(frozen=True)
class HandKinematics:
    """Static description of the hand tree below ``palm`` (host-side, resolved by name once).

    ``joint_names``: the hand joints in q order (== SceneInfo.hand_joints). ``capsules``: names
    of the hand capsules whose segments ``fk`` returns, in that order.
    """

    joint_names: tuple[str, ...]
    capsules: tuple[str, ...]
    lower: np.ndarray  # (nq_hand,) rad
    upper: np.ndarray
    _parent: tuple[int, ...]  # index into bodies, -1 = palm
    _pos: np.ndarray  # (nbody, 3)
    _quat: np.ndarray  # (nbody, 4)
    _joints: tuple[tuple[tuple[int, tuple[float, float, float]], ...], ...]  # per body: (q index, axis)
    _cap_body: tuple[int, ...]
    _cap_pos: np.ndarray  # (ncap, 3) capsule centre in its body frame
    _cap_axis: np.ndarray  # (ncap, 3) unit axis in its body frame
    cap_half: np.ndarray  # (ncap,) half length
    cap_radius: np.ndarray  # (ncap,)

    @classmethod
    def from_model(cls, m: mujoco.MjModel, info: SceneInfo) -> "HandKinematics":
        palm = m.body("palm").id
        bodies = [b for b in range(m.nbody) if _descends(m, b, palm) and b != palm]
        index = {b: i for i, b in enumerate(bodies)}
        qindex = {m.joint(j).id: i for i, j in enumerate(info.hand_joints)}
        joints = []
        for b in bodies:
            js = []
            for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
                if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE or np.any(m.jnt_pos[j] != 0):
                    raise ConfigError(f"hand joint {m.joint(j).name!r} is not a hinge at its body origin")
                js.append((qindex[j], tuple(float(a) for a in m.jnt_axis[j])))
            joints.append(tuple(js))
        capsules = tuple(g for g in info.hand_contact_geoms if g != "web")
        cap_ids = [m.geom(g).id for g in capsules]
        axes = []
        for g in cap_ids:
            mat = np.zeros(9)
            mujoco.mju_quat2Mat(mat, m.geom_quat[g])
            axes.append(mat.reshape(3, 3)[:, 2])
        jids = [m.joint(j).id for j in info.hand_joints]
        return cls(
            joint_names=info.hand_joints,
            capsules=capsules,
            lower=m.jnt_range[jids, 0].copy(),
            upper=m.jnt_range[jids, 1].copy(),
            _parent=tuple(index.get(int(m.body_parentid[b]), -1) for b in bodies),
            _pos=m.body_pos[bodies].copy(),
            _quat=m.body_quat[bodies].copy(),
            _joints=tuple(joints),
            _cap_body=tuple(index[int(m.geom_bodyid[g])] for g in cap_ids),
            _cap_pos=m.geom_pos[cap_ids].copy(),
            _cap_axis=np.asarray(axes),
            cap_half=m.geom_size[cap_ids, 1].copy(),
            cap_radius=m.geom_size[cap_ids, 0].copy(),
        )

    def body_frames(self, q: jax.Array) -> tuple[jax.Array, jax.Array]:
        """(nbody, 3) positions and (nbody, 3, 3) rotations of the hand bodies in the palm frame."""
        pos, rot = [], []
        for i, parent in enumerate(self._parent):
            p0 = jnp.zeros(3) if parent < 0 else pos[parent]
            r0 = jnp.eye(3) if parent < 0 else rot[parent]
            p = p0 + r0 @ jnp.asarray(self._pos[i])
            r = r0 @ _quat_to_mat(jnp.asarray(self._quat[i]))
            for qi, axis in self._joints[i]:
                r = r @ rot_axis_angle(jnp.asarray(axis), q[qi])
            pos.append(p)
            rot.append(r)
        return jnp.stack(pos), jnp.stack(rot)

    def capsule_segments(self, q: jax.Array) -> tuple[jax.Array, jax.Array]:
        """End points (ncap, 3) × 2 of every hand capsule in the palm frame for joint angles q."""
        pos, rot = self.body_frames(q)
        idx = jnp.asarray(self._cap_body)
        centre = pos[idx] + jnp.einsum("nij,nj->ni", rot[idx], jnp.asarray(self._cap_pos))
        axis = jnp.einsum("nij,nj->ni", rot[idx], jnp.asarray(self._cap_axis))
        half = jnp.asarray(self.cap_half)[:, None]
        return centre - half * axis, centre + half * axis


def _descends(m: mujoco.MjModel, b: int, root: int) -> bool:
    while b > 0:
        if b == root:
            return True
        b = int(m.body_parentid[b])
    return b == root
