"""The chopsticks' default pose relative to the palm (the T-pose grip of Fig. pose_pregrasping)."""
from __future__ import annotations

import dataclasses

import numpy as np

from mjx_chop.scene.builder import SceneInfo


@dataclasses.dataclass(frozen=True)
class StickLayout:
    """The two sticks in the palm frame (the T-pose grip): rear end points (2, 3) m, unit axes
    (2, 3) rear → tip, radius m, length m (cylinder part)."""

    rear: np.ndarray
    axis: np.ndarray
    radius: float
    length: float

    def centre(self, k: int) -> np.ndarray:
        return self.rear[k] + 0.5 * self.length * self.axis[k]


# The tri-finger (arcade-claw) hand's sticks, palm frame: rear ends (m) and unit axes rear → tip.
# Found by a random search over layouts (``experiments/trifinger_layout.py``): style (1,1,2)'s IK
# reaches every contact (< 1 mm) at the shipped x = (0.1219, 0.1248, 0.0883) m
# (scene/data/grip_trifinger.json), no hand geom enters a stick, and that grip's keyframe holds
# both sticks for 10 s in the full scene (tip drift 1.4 / 1.6 mm; trifinger_layout.json).
# The layout built like the five-finger one without a web (support near the middle finger's base,
# ``experiments/trifinger_layout.py::random_layout``'s centre) left the middle fingertip
# 19 mm short of stick 2 at the style's default x, and the few x it reached dropped a stick.
TRIFINGER_REAR = ((0.057, 0.0287, 0.0443), (0.0454, 0.0065, 0.0216))
TRIFINGER_AXIS = ((0.8844, -0.0671, -0.4618), (0.9212, -0.0304, -0.3879))


def layout_from_support(support: np.ndarray, d2: np.ndarray, side: np.ndarray, rear_overhang: float,
                        spacing: float, radius: float, length: float) -> StickLayout:
    """Two sticks (palm frame, m) built from stick 2's support point and unit direction ``d2``:
    stick 2 passes the support with ``rear_overhang`` behind it; stick 1 starts ``spacing`` to
    the unit ``side`` (⟂ d2) of stick 2's rear end and their tips meet, 2.1 radii apart."""
    rear2 = support - rear_overhang * d2
    tip1 = rear2 + length * d2 + 2.1 * radius * side
    rear1 = rear2 + spacing * side
    d1 = (tip1 - rear1) / np.linalg.norm(tip1 - rear1)
    return StickLayout(np.stack([rear1, rear2]), np.stack([d1, d2]), radius, length)


def default_stick_layout(info: SceneInfo) -> StickLayout:
    """Default sticks relative to the palm, scaled with the hand.

    Stick 2 (lower) passes just under the thumb–index web and runs distally, ulnarly and
    palmarly; stick 1 (upper) starts 3 cm to its radial/dorsal side and their tips meet. The
    tri-finger hand, which has no web, has its own searched layout (``TRIFINGER_REAR``,
    ``TRIFINGER_AXIS``).
    """
    cfg, g = info.config, info.hand
    r, length = cfg.stick_radius, 2 * cfg.stick_half_length
    if g.name == "trifinger":
        axis = np.asarray(TRIFINGER_AXIS, float)
        return StickLayout(np.asarray(TRIFINGER_REAR, float), axis / np.linalg.norm(axis, axis=1, keepdims=True), r, length)
    size = g.palm_radius / 0.012
    d2 = np.array([0.9, -0.32, -0.35])
    d2 /= np.linalg.norm(d2)
    side = np.array([0.0, 0.5, 0.85])
    side -= side.dot(d2) * d2
    side /= np.linalg.norm(side)
    # m of stick behind the support (a large hand holds nearer the rear)
    return layout_from_support(np.array([0.04, 0.03, -0.025]) * size, d2, side, 0.07 * min(size, 1.0), 0.03 * size,
                               r, length)
