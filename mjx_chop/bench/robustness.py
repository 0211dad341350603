"""Grip robustness under PD-target noise: the share of held grips that keep both sticks.

``mjx-chop bench-robustness`` → ``experiments/results/grip_robustness.json``. The standard
style's IK grip at default x, settled for each of the three maneuvers (the grip stage's start
states, arm static), ``num_envs`` sims on the native backend. Every 10 ms each hand PD target
gets fresh zero-mean Gaussian noise of ``sigma_rad`` (rad) for ``seconds``; the noise enters as
the tracking env's action, so it passes the env's action filter exactly as the policy's
exploration does. A sim *keeps* the grip when both stick centres stay within
``KEEP_DISTANCE`` and both axes within ``KEEP_ANGLE`` of their start in the palm frame at every
step. Each setting builds its own scene (noslip, hand gains) and settles the grip in it; the filter
makes the PD-target noise's std σ·√(α/(2−α)) (``target_std_rad``) and removes its high
frequencies.
"""
from __future__ import annotations

import dataclasses
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.control.tracking import TrackingConfig, TrackingEnv, axis_angle, maneuver_scene
from mjx_chop.io import provenance, write_json
from mjx_chop.scene import SceneConfig

KEEP_DISTANCE = 0.02  # m
KEEP_ANGLE = 0.3  # rad


@dataclasses.dataclass(frozen=True)
class Setting:
    """One robustness setting: physics changes (``PhysicsParams`` fields) and the action filter."""

    name: str
    noslip_iterations: int = 0
    hand_kv_scale: float = 1.0
    hand_kp_scale: float = 1.0
    action_filter: float = 1.0
    integrator: str = "implicitfast"


SETTINGS = (
    Setting("baseline"),
    Setting("noslip 10", noslip_iterations=10),
    Setting("filter 0.3", action_filter=0.3),
    Setting("filter 0.1", action_filter=0.1),
    Setting("noslip 10 + filter 0.3", noslip_iterations=10, action_filter=0.3),
    Setting("noslip 10 + filter 0.1", noslip_iterations=10, action_filter=0.1),
    Setting("noslip 10 + filter 0.1 + hand kv x5", noslip_iterations=10, hand_kv_scale=5.0, action_filter=0.1),
    Setting("discrete", integrator="discrete"),
    Setting("noslip 10 + discrete", noslip_iterations=10, integrator="discrete"),
    Setting("noslip 10 + filter 0.1 + discrete", noslip_iterations=10, action_filter=0.1, integrator="discrete"),
    Setting("noslip 10 + filter 0.1 + hand kv x5 + discrete", noslip_iterations=10, hand_kv_scale=5.0, action_filter=0.1,
            integrator="discrete"),
)
SIGMAS = (0.0, 0.005, 0.01, 0.02, 0.05)


def _config(s: Setting) -> TrackingConfig:
    """The tracking task with this setting's scene (the grip settles in that physics too)."""
    scene = dataclasses.replace(maneuver_scene(s.noslip_iterations), hand_kv=SceneConfig.hand_kv * s.hand_kv_scale,
                                hand_kp=SceneConfig.hand_kp * s.hand_kp_scale, integrator=s.integrator)
    return TrackingConfig(impl="c", scene=scene, action_filter=s.action_filter)


def make_probe(env: TrackingEnv, grip: Any, num_envs: int, seconds: float):
    """Jitted (sigma, key) → (kept (num_envs,), ran_whole_maneuver (num_envs,))."""
    steps = int(round(seconds / env.config.scene.ctrl_dt))
    maneuver = jnp.arange(num_envs) % env.n_maneuvers
    v_reset = jax.vmap(env.reset, in_axes=(0, None, 0))
    v_step = jax.vmap(env.step, in_axes=(0, 0, None))

    def sticks(state):
        return jax.vmap(env.sticks)(state.pipeline_state)

    @jax.jit
    def probe(sigma, key):
        s0 = v_reset(jax.random.split(key, num_envs), grip, maneuver)
        pos0, quat0 = sticks(s0)

        def body(carry, k):
            s, kept, alive = carry
            action = (sigma / env.config.action_scale) * jax.random.normal(k, (num_envs, env.action_size))
            s = v_step(s, action, grip)
            pos, quat = sticks(s)
            near = jnp.all(jnp.linalg.norm(pos - pos0, axis=-1) < KEEP_DISTANCE, axis=-1)
            aligned = jnp.all(axis_angle(quat, quat0) < KEEP_ANGLE, axis=-1)
            failed = (s.metrics["lost"] > 0) | (s.metrics["unstable"] > 0)
            return (s, kept & near & aligned, alive & ~failed), None

        init = (s0, s0.done < 0.5, s0.done < 0.5)
        (_, kept, alive), _ = jax.lax.scan(body, init, jax.random.split(key, steps))
        return kept, alive

    return probe


def run(num_envs: int = 64, seconds: float = 1.0, settings: tuple[Setting, ...] = SETTINGS,
        sigmas: tuple[float, ...] = SIGMAS, out: str | None = None, command: str = "") -> dict:
    from mjx_chop.bench.train import standard_grip

    origin = provenance(command)
    rows = []
    for s in settings:
        env = TrackingEnv(_config(s))
        grip = standard_grip(env)
        probe = make_probe(env, grip, num_envs, seconds)
        for sigma in sigmas:
            t = time.perf_counter()
            kept, alive = probe(jnp.float32(sigma), jax.random.key(0))
            kept, alive = np.asarray(kept), np.asarray(alive)
            wall = time.perf_counter() - t
            row = {"setting": s.name, "sigma_rad": sigma, "kept_share": float(kept.mean()),
                   "not_lost_share": float(alive.mean()),
                   "target_std_rad": sigma * float(np.sqrt(s.action_filter / (2.0 - s.action_filter))), "noslip_iterations": s.noslip_iterations,
                   "hand_kv_scale": s.hand_kv_scale, "hand_kp_scale": s.hand_kp_scale, "action_filter": s.action_filter, "integrator": s.integrator, "num_envs": num_envs,
                   "seconds": seconds, "wall_s": wall}
            rows.append(row)
            print(f"{s.name:32s} σ {sigma:.3f} rad: kept {100 * row['kept_share']:5.1f} %  "
                  f"not lost {100 * row['not_lost_share']:5.1f} %  ({wall:.1f} s)", flush=True)
    result = {"rows": rows, "keep_distance_m": KEEP_DISTANCE, "keep_angle_rad": KEEP_ANGLE,
              "provenance": origin}
    if out:
        write_json(result, out)
    return result
