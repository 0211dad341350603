"""Offscreen rendering (``MUJOCO_GL=egl`` by default, set when ``mjx_chop`` is imported)."""
from __future__ import annotations

import mujoco
import numpy as np


def render_views(model: mujoco.MjModel, qpos: np.ndarray, width: int = 480, height: int = 480) -> np.ndarray:
    """Four views of the hand holding the sticks, tiled 2×2, as an (2h, 2w, 3) uint8 image."""
    d = mujoco.MjData(model)
    d.qpos[:] = qpos
    mujoco.mj_forward(model, d)
    palm = d.body("palm")
    focus = palm.xpos + palm.xmat.reshape(3, 3) @ np.array([0.1, 0.0, -0.04])
    tiles = []
    with mujoco.Renderer(model, height, width) as r:
        for azimuth, elevation, distance in ((120, -25, 0.45), (200, -15, 0.4), (60, -55, 0.4), (150, -10, 0.9)):
            cam = mujoco.MjvCamera()
            cam.lookat[:] = focus if distance < 0.8 else [0.0, 0.0, 0.15]
            cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
            r.update_scene(d, cam)
            tiles.append(r.render())
    return np.concatenate([np.concatenate(tiles[:2], 1), np.concatenate(tiles[2:], 1)], 0)


def save_png(image: np.ndarray, path: str) -> str:
    """Write ``image`` to ``path`` as PNG, atomically (folders created); returns the path."""
    from mjx_chop.io import save_image

    return save_image(path, image)
