"""The relocation grip shipped as data (``control/data/relocation_grip_<hand>.json``).

The grip IK's pose is not a function of its input across CPUs (float32 L-BFGS stopping in one of
many local minima chosen by rounding; ``experiments/ik_sensitivity.py``), so a relocation setup
searched from the IK is one draw per CPU. A grip chosen once (``mjx-chop relocation-grip RUN``
from a finished run, on the machine that made it) is stored here as the IK's outputs the setup
reads — the contact layout x, the hand pose and the contact points in the palm — and everything
after it (settle, drive searches, planning, training) starts from the same numbers everywhere.
"""
from __future__ import annotations

import json
import os
from typing import Any, NamedTuple

import numpy as np

from mjx_chop.errors import ConfigError
from mjx_chop.io import atomic_write_bytes

DATA_DIR = os.path.join(os.path.dirname(__file__), "data")
GRIP_FIELDS = ("style", "hand", "x_m", "q_hand_rad", "contact_points_palm_m")


class ShippedGrip(NamedTuple):
    """A stored relocation grip: ``style`` (the style's contacts, "1,1,1,2,0"), ``x`` (n_fingers,)
    m contact positions from each stick's rear end, ``q_hand`` (n_hand,) rad in the env's hand
    joint order, ``contact_points_palm`` (n_fingers, 3) m, and ``record`` (the rest of the file:
    where and how it was chosen)."""

    style: str
    x: np.ndarray
    q_hand: np.ndarray
    contact_points_palm: np.ndarray
    record: dict[str, Any]


def relocation_grip_path(hand: str) -> str:
    """Where the shipped relocation grip of ``hand`` lives (it may not exist)."""
    return os.path.join(DATA_DIR, f"relocation_grip_{hand}.json")


def load_relocation_grip(path: str, hand: str, joint_names: tuple[str, ...] | list[str], n_fingers: int
                         ) -> ShippedGrip | None:
    """The grip stored at ``path`` for ``hand`` (joint names in the env's order, ``n_fingers``
    contacts), None when there is no file; a file for another hand, lacking a field or a joint,
    or holding non-finite or misshaped numbers is refused (ConfigError naming it)."""
    if not os.path.exists(path):
        return None
    try:
        with open(path) as f:
            data = json.load(f)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path} cannot be read as a relocation grip ({type(exc).__name__}: {exc})") from None
    missing = [k for k in GRIP_FIELDS if k not in data]
    if missing:
        raise ConfigError(f"{path} is not a relocation grip: missing {missing}")
    if data["hand"] != hand:
        raise ConfigError(f"{path} holds a grip of the {data['hand']!r} hand, not {hand!r}")
    q = data["q_hand_rad"]
    absent = [j for j in joint_names if j not in q]
    if absent or len(q) != len(joint_names):
        raise ConfigError(f"{path}: its hand joints do not match the {hand} hand's (missing {absent}, "
                          f"{len(q)} given for {len(joint_names)})")
    x = np.asarray(data["x_m"], np.float64)
    q_hand = np.asarray([q[j] for j in joint_names], np.float64)
    points = np.asarray(data["contact_points_palm_m"], np.float64)
    if x.shape != (n_fingers,) or points.shape != (n_fingers, 3):
        raise ConfigError(f"{path}: x_m has shape {x.shape} and contact_points_palm_m {points.shape}; "
                          f"the {hand} hand needs ({n_fingers},) and ({n_fingers}, 3)")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(q_hand)) and np.all(np.isfinite(points))):
        raise ConfigError(f"{path} holds NaN or inf")
    record = {k: v for k, v in data.items() if k not in GRIP_FIELDS}
    return ShippedGrip(str(data["style"]), x, q_hand, points, record)


def save_relocation_grip(path: str, grip: ShippedGrip, hand: str, joint_names: tuple[str, ...] | list[str]) -> None:
    """Write ``grip`` as ``load_relocation_grip`` reads it (atomically; floats as written by
    ``repr``, so the numbers load back bit for bit)."""
    data = {"style": grip.style, "hand": hand, "x_m": [float(v) for v in grip.x],
            "q_hand_rad": {j: float(v) for j, v in zip(joint_names, grip.q_hand)},
            "contact_points_palm_m": [[float(v) for v in p] for p in grip.contact_points_palm]} | grip.record
    atomic_write_bytes(path, (json.dumps(data, indent=1) + "\n").encode())
