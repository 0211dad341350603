"""Plans on disk and in pictures: ``.npz`` trajectory (valid steps only) + JSON metadata, and a
kinematic playback of the plan in the full scene (offscreen MuJoCo rendering)."""
from __future__ import annotations

import dataclasses
import os
from typing import Any

import mujoco
import numpy as np

from mjx_chop.errors import ConfigError
from mjx_chop.io import provenance, save_gif, write_json
from mjx_chop.planner.grasp import KINDS
from mjx_chop.planner.plan import PHASES, STATUS, PlannerConfig, PlanQuery, PlanResult, Trajectory


def trajectory_arrays(result: PlanResult) -> dict[str, np.ndarray]:
    """The trajectory's valid steps as numpy arrays."""
    n = int(result.trajectory.n_steps)
    return {k: np.asarray(v)[:n] for k, v in result.trajectory._asdict().items() if k != "n_steps"}


def plan_metadata(result: PlanResult, query: PlanQuery, config: PlannerConfig, throw: bool,
                  latency: dict[str, float] | None = None) -> dict[str, Any]:
    shape = query.shape
    kind = KINDS[int(shape.kind)]
    return {
        "status": STATUS[int(result.status)],
        "throw": throw,
        "object": {"type": kind, "sizes_m": np.asarray(shape.sizes).tolist(),
                   "position_m": np.asarray(query.object_pos).tolist(), "yaw_rad": float(query.object_yaw)},
        "target_m": np.asarray(query.target_pos).tolist(),
        "phases": {name: float(d) for name, d in zip(PHASES, np.asarray(result.durations))},
        "n_steps": int(result.trajectory.n_steps), "dt_s": config.dt,
        "candidates": {"bins": np.asarray(result.candidate_bins).tolist(),
                       "p_config": np.asarray(result.p_config).round(4).tolist(),
                       "p_reach": np.asarray(result.p_reach).round(4).tolist(),
                       "continuity": np.asarray(result.continuity).round(4).tolist(),
                       "arm_ik_ok": np.asarray(result.ik_ok).tolist(), "chosen": int(result.chosen)},
        "path_length_m": np.asarray(result.path_length).tolist(),
        "path_min_clearance_m": np.asarray(result.path_clearance).tolist(),
        "release_velocity_mps": np.asarray(result.release_velocity).tolist(),
        "latency_ms": latency or {},
        "config": dataclasses.asdict(config),
    }


def save_plan(stem: str, result: PlanResult, query: PlanQuery, config: PlannerConfig, throw: bool,
              latency: dict[str, float] | None = None) -> tuple[str, str]:
    """Write ``stem.npz`` and ``stem.json`` atomically; returns both paths."""
    os.makedirs(os.path.dirname(os.path.abspath(stem)), exist_ok=True)
    tmp = stem + ".tmp.npz"
    np.savez_compressed(tmp, **trajectory_arrays(result))
    os.replace(tmp, stem + ".npz")
    write_json({**plan_metadata(result, query, config, throw, latency), "provenance": provenance()}, stem + ".json")
    return stem + ".npz", stem + ".json"


def load_trajectory(path: str) -> dict[str, np.ndarray]:
    """A saved trajectory (no pickle); a corrupt or incomplete file is refused."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as exc:
        raise ConfigError(f"plan {path!r} cannot be read ({type(exc).__name__}: {exc})") from None
    missing = [k for k in Trajectory._fields if k != "n_steps" and k not in arrays]
    if missing:
        raise ConfigError(f"plan {path!r} lacks {missing}")
    return arrays


class PlanRenderer:
    """Full scene (arm, hand in its grip keyframe, sticks, one object, table, target marker) for
    kinematic playback of plans: joints are set from the trajectory, nothing is simulated."""

    def __init__(self, kind: str, sizes: tuple[float, ...], morphology: str = "standard",
                 markers: tuple[tuple[float, float, float], ...] = (), marker_radii: tuple[float, ...] = ()):
        from mjx_chop.scene import ObjectSpec, SceneConfig, build_spec_with_key

        cfg = SceneConfig(morphology=morphology, objects=(ObjectSpec(type=kind, sizes=tuple(sizes)),))
        spec, info = build_spec_with_key(cfg)
        for i, (p, r) in enumerate(zip(markers, marker_radii)):
            spec.worldbody.add_geom(name=f"marker{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=list(p), size=[r, 0, 0],
                                    rgba=[0.9, 0.2, 0.2, 0.35], contype=0, conaffinity=0)
        self.model = spec.compile()
        self.key_qpos = self.model.key_qpos[0].copy()
        m = self.model
        self.arm_adr = np.array([m.jnt_qposadr[m.joint(j).id] for j in info.arm_joints])
        self.stick_adr = [m.jnt_qposadr[m.joint(f"stick{i + 1}_free").id] for i in range(2)]
        self.object_adr = m.jnt_qposadr[m.joint(f"{info.object_names[0]}_free").id]

    def qpos(self, traj: dict[str, np.ndarray], k: int) -> np.ndarray:
        q = self.key_qpos.copy()
        q[self.arm_adr] = traj["arm_q"][k]
        for i, adr in enumerate(self.stick_adr):
            q[adr:adr + 3] = traj["stick_pos"][k, i]
            q[adr + 3:adr + 7] = traj["stick_quat"][k, i]
        q[self.object_adr:self.object_adr + 3] = traj["object_pos"][k]
        q[self.object_adr + 3:self.object_adr + 7] = traj["object_quat"][k]
        return q

    def frames(self, traj: dict[str, np.ndarray], steps: list[int], width: int = 400, height: int = 300,
               lookat: np.ndarray | None = None) -> list[np.ndarray]:
        d = mujoco.MjData(self.model)
        if lookat is None:
            lookat = 0.5 * (traj["object_pos"][0] + traj["object_pos"][-1]) + np.array([-0.02, 0.02, 0.07])
        images = []
        with mujoco.Renderer(self.model, height, width) as r:
            cam = mujoco.MjvCamera()
            cam.lookat[:] = lookat
            spread = float(np.max(np.ptp(traj["object_pos"], axis=0)))  # a throw needs a wider view
            cam.distance, cam.azimuth, cam.elevation = 0.45 + 1.2 * spread, 150.0, -25.0
            for k in steps:
                d.qpos[:] = self.qpos(traj, k)
                mujoco.mj_kinematics(self.model, d)
                r.update_scene(d, cam)
                images.append(r.render())
        return images


def render_plan(traj: dict[str, np.ndarray], renderer: PlanRenderer, png_path: str, gif_path: str | None = None,
                n_frames: int = 6) -> list[str]:
    """``n_frames`` playback frames evenly spaced in time, in two rows (PNG), and optionally a GIF
    of the whole plan at 25 fps."""

    from mjx_chop.sim.render import save_png

    n = len(traj["time"])
    steps = np.linspace(0, n - 1, n_frames).round().astype(int).tolist()
    images = renderer.frames(traj, steps)
    cols = (len(images) + 1) // 2
    images += [np.zeros_like(images[0])] * (2 * cols - len(images))
    strip = np.concatenate([np.concatenate(images[:cols], axis=1), np.concatenate(images[cols:], axis=1)], axis=0)
    out = [save_png(strip, png_path)]
    if gif_path:
        frames = renderer.frames(traj, list(range(0, n, 4)), width=320, height=240)
        out.append(save_gif(gif_path, frames, 0.04))
    return out
