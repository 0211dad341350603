"""Scene construction: MjSpec builders for the hand morphologies, arm, chopsticks and objects."""
from __future__ import annotations

import functools
import os

import mujoco

from mjx_chop.scene.builder import SceneInfo, build_spec
from mjx_chop.scene.config import ObjectSpec, SceneConfig, reduced_config
from mjx_chop.scene.hand import MORPHOLOGIES

__all__ = ["SceneConfig", "ObjectSpec", "SceneInfo", "reduced_config", "build", "build_spec_with_key",
           "export_mjcf", "MORPHOLOGIES"]


def build_spec_with_key(cfg: SceneConfig) -> tuple[mujoco.MjSpec, SceneInfo]:
    """The scene's spec with its ``grip`` keyframe.

    With a shipped IK grip for the morphology (``scene/data/grip_<morphology>.json``) the keyframe
    is that pose pressed onto the sticks and released softly; otherwise fingers are closed onto
    designed stick poses (``keyframe.grip_keyframe``). Both settle in native MuJoCo.
    """
    from mjx_chop.scene.keyframe import grip_keyframe, ik_grip_keyframe, load_grip_data

    spec, info = build_spec(cfg)
    m = spec.compile()
    data = load_grip_data(cfg.morphology)
    if data is not None:
        qpos, ctrl = ik_grip_keyframe(spec, m, info, data)
    else:
        qpos, ctrl = grip_keyframe(m, info)
    spec.add_key(name="grip", qpos=qpos.tolist(), ctrl=ctrl.tolist(), time=0.0)
    return spec, info


@functools.lru_cache(maxsize=16)
def build(cfg: SceneConfig = SceneConfig()) -> tuple[mujoco.MjModel, SceneInfo]:
    """Compile the scene (cached per config). Keyframe 0 is ``grip``."""
    spec, info = build_spec_with_key(cfg)
    return spec.compile(), info


def export_mjcf(cfg: SceneConfig, path: str) -> str:
    """Write the scene (with keyframe) as a standalone MJCF file; returns the path."""
    spec, _ = build_spec_with_key(cfg)
    spec.compile()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        f.write(spec.to_xml())
    return path
