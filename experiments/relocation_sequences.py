"""Why consecutive relocations fail after the first one (issue 12), measured on a finished run.

Loads a relocation run (``runs/relocate/STYLE``: config, setup, ``policy.msgpack``) and plays
``SEQUENCES`` sequences of ``LENGTH`` relocations as ``jobs.relocate.evaluate_sequences`` does
(same queries, keys, plans and judge; each relocation planned from where the simulation left
the previous one, played without resets), under these conditions, open loop and with the kept
policy:

* ``as evaluated``: the job's protocol (the sticks stay where they let go: retreat 0).
* ``retreat 2 cm``: the sticks rise 2 cm after each release, so the next approach does not
  start around the object just placed (``RelocateRunConfig.sequence_retreat``).
* ``re-close``: retreat 2 cm, and once the release has opened the sticks (over
  ``PlannerConfig.release_s``) they close back half-way to the grasp's opening over as long;
  the hand's widest opening so far (what its open-loop drive is measured from) carries into
  the next relocation, so its targets do not jump between relocations.
* ``fresh start`` (a control, not physical): retreat 2 cm, every later relocation planned from
  closed sticks (φ = 0) and started from its plan's first state: the arm, the object and the
  hand's settled grip exactly as planned, as a first relocation starts. Where these succeed and
  the others do not, the plans are fine and the state the first relocation leaves is not.

Per condition and index: sequences still active, relocated, carried; the palm-frame error (mm)
of the upper and lower stick against the plan (their planned place in the planned palm frame),
median over the active sequences, at the relocation's start, at the first carry step and at
the judged end; and the hand's joint error (rad, norm) against its reference at the first carry
step. For the first relocation also the upper stick's error when the release begins and when it
has opened.

Run: .venv/bin/python experiments/relocation_sequences.py [RUN_DIR]  (about 6 minutes on 2
cores) → experiments/results/relocation_sequences.json
"""
from __future__ import annotations

import dataclasses
import json
import os
import sys
import time

import mjx_chop  # noqa: F401  (XLA CPU flags before jax starts)
import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_chop.control.relocation import (RelocationEnv, RelocationGrip, Tasks, drive_offsets, drive_parts, judge,
                                         led_openings, make_tasks, play_tasks, widest_and_closing)
from mjx_chop.io import provenance, write_json
from mjx_chop.jobs.relocate import (POLICY, SETUP, RelocateRunConfig, grip_planner, load_policy, load_setup,
                                    plan_sequence_step, relocation_program)
from mjx_chop.planner.plan import PHASES
from mjx_chop.planner.run import start_state
from mjx_chop.planner.tasks import TaskDistribution, sample_queries, sequence_queries, targets_away
from mjx_chop.scene.builder import STICK_NAMES

OUT = "experiments/results/relocation_sequences.json"
SEQUENCES = 20
LENGTH = 3
RETREAT = 0.02  # m
RECLOSE_SHARE = 0.5  # of the release's opening taken back
CONDITIONS = ("as evaluated", "retreat 2 cm", "re-close", "fresh start")
RELEASE, CARRY = PHASES.index("release"), PHASES.index("relocate")
PLANNERS: dict[float, object] = {}


def smooth(u: np.ndarray) -> np.ndarray:
    return u * u * (3.0 - 2.0 * u)


def reclosed_plans(plans: dict[str, np.ndarray], planner, release_steps: int) -> dict[str, np.ndarray]:
    """The plans with φ(t) closing back ``RECLOSE_SHARE`` of the release's opening once it has
    opened (over ``release_steps`` more), and both sticks re-derived from the lower one and φ."""
    phi = np.array(plans["phi"], np.float64)
    phase = np.asarray(plans["phase"])
    for n in range(phi.shape[0]):
        idx = np.flatnonzero(phase[n] == RELEASE)
        if len(idx) == 0:
            continue
        local = idx - idx[0]
        grasped, top = phi[n, idx[0] - 1], phi[n, idx].max()
        back = smooth(np.clip((local - release_steps) / release_steps, 0.0, 1.0))
        phi[n, idx] = np.where(local < release_steps, phi[n, idx], top - RECLOSE_SHARE * (top - grasped) * back)
    out = dict(plans)
    out["phi"] = phi.astype(np.float32)
    lower_pos, lower_quat = jnp.asarray(plans["stick_pos"])[:, :, 1], jnp.asarray(plans["stick_quat"])[:, :, 1]
    pos, quat = jax.vmap(planner.kin.sticks)(lower_pos, lower_quat, jnp.asarray(phi, jnp.float32))
    out["stick_pos"], out["stick_quat"] = np.asarray(pos), np.asarray(quat)
    return out


def drive_from_widest(env: RelocationEnv, grip: RelocationGrip, tasks: Tasks, plans: dict[str, np.ndarray],
                      widest_before: np.ndarray) -> tuple[Tasks, np.ndarray]:
    """``make_tasks``'s hand drive and reference with the widest opening so far starting at
    ``widest_before`` (N,) rad (−inf: the plan's own): ``drive_parts`` and ``widest_and_closing``
    run on the openings with that value put before them. Returns the tasks and the widest
    opening at their end."""
    c = env.config
    pad = tasks.drive.shape[1] - np.shape(plans["phi"])[1]
    phi = np.asarray(plans["phi"], np.float64)
    phi = np.concatenate([phi, np.repeat(phi[:, -1:], pad, axis=1)], axis=1)
    led = led_openings(phi, c.drive_lead_steps)
    start = np.where(np.isfinite(widest_before), widest_before, led[:, 0])[:, None]
    opening, closing = drive_parts(grip, np.concatenate([start, led], axis=1))
    drive = drive_offsets(env, opening[:, 1:], closing[:, 1:], grip.close_direction)
    start_ref = np.where(np.isfinite(widest_before), widest_before, phi[:, 0])[:, None]
    widest, closing_ref = widest_and_closing(grip, np.concatenate([start_ref, phi], axis=1))
    q_ref = (grip.qpos[np.asarray(env.base.hand_qadr)] + widest[:, 1:, None] * grip.dq_dphi
             + closing_ref[:, 1:, None] * grip.close_dq)
    f32 = jnp.float32
    out = dataclasses.replace(tasks, drive=jnp.asarray(drive, f32), q_hand_ref=jnp.asarray(q_ref, f32),
                              hand_vel=jnp.asarray(np.gradient(q_ref, c.scene.ctrl_dt, axis=1), f32))
    return out, np.maximum(start[:, 0], led.max(axis=1))


class StickErrors:
    """Palm-frame errors of both sticks against the plan, from simulated qpos (native kinematics)."""

    def __init__(self, env: RelocationEnv):
        self.model = env.mj_model
        self.data = mujoco.MjData(self.model)

    def __call__(self, qpos: np.ndarray, planned_palm: np.ndarray) -> np.ndarray:
        """qpos (nq,), planned_palm (2, 3) m → (2,) mm (upper, lower)."""
        d = self.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, d)
        palm, rot = d.body("palm").xpos, d.body("palm").xmat.reshape(3, 3)
        return np.array([1000.0 * np.linalg.norm(rot.T @ (d.body(name).xpos - palm) - planned_palm[j])
                         for j, name in enumerate(STICK_NAMES)])


def run_condition(config: RelocateRunConfig, env: RelocationEnv, grip: RelocationGrip, name: str, player,
                  is_policy: bool) -> dict:
    """One condition's sequences; ``player``: jit (tasks, initial) → played (the open loop or the
    kept policy, ``play_tasks``)."""
    retreat = 0.0 if name == "as evaluated" else RETREAT
    if retreat not in PLANNERS:  # one planner (and its compile) per retreat
        PLANNERS[retreat] = grip_planner(config, env, grip, retreat)
    planner = PLANNERS[retreat]
    release_steps = int(round(planner.config.release_s / planner.config.dt))
    dist = TaskDistribution(object=(config.env.object_type, tuple(config.env.object_sizes)))
    key = jax.random.key(config.seed + 20_000)  # evaluate_sequences' key
    queries = sample_queries(jax.random.fold_in(key, 0), SEQUENCES, start_state(planner), dist)
    errors = StickErrors(env)
    hand_qadr = np.asarray(env.base.hand_qadr)
    alive = np.ones(SEQUENCES, bool)
    widest = np.full(SEQUENCES, -np.inf)
    initial, rows = None, []
    for k in range(LENGTH):
        plans, ok = plan_sequence_step(config, planner, queries, jax.random.fold_in(key, 1 + k))
        alive &= ok
        row = {"index": k, "active": int(alive.sum())}
        rows.append(row)
        if not alive.any():
            break
        donor = int(np.flatnonzero(alive)[0])
        plans = {n: np.where(alive.reshape((-1,) + (1,) * (a.ndim - 1)), a, a[donor:donor + 1]) for n, a in plans.items()}
        if name == "re-close":
            plans = reclosed_plans(plans, planner, release_steps)
        tasks = make_tasks(env, grip, plans, jax.random.fold_in(key, 100 + k))
        if name == "re-close":
            tasks, widest = drive_from_widest(env, grip, tasks, plans, widest)
        if initial is None or name == "fresh start":
            idx = jnp.arange(SEQUENCES)
            initial = (jax.vmap(env.planned_qpos, in_axes=(None, 0, None))(tasks, idx, 0),
                       jax.vmap(env.planned_qvel, in_axes=(None, 0, None))(tasks, idx, 0))
        played = player(tasks, initial)
        verdict = judge(env, tasks, played)
        qpos_all = np.asarray(played["qpos"])
        palm_plan, phase, n_steps = np.asarray(tasks.stick_pos_palm), np.asarray(tasks.phase), np.asarray(tasks.n_steps)
        q_ref = np.asarray(tasks.q_hand_ref)
        at = {"start": [], "carry": [], "end": [], "release": [], "opened": []}
        hand_err = []
        for i in np.flatnonzero(alive):
            carry = int(np.flatnonzero(phase[i] == CARRY)[0])
            release = int(np.flatnonzero(phase[i] == RELEASE)[0])
            end = min(int(n_steps[i]) - 1 + env.config.settle_steps, qpos_all.shape[0]) - 1
            start_q = np.asarray(initial[0])[i]
            at["start"].append(errors(start_q, palm_plan[i, 0]))
            at["carry"].append(errors(qpos_all[carry - 1, i], palm_plan[i, carry]))  # step j holds t = j + 1
            at["end"].append(errors(qpos_all[end, i], palm_plan[i, min(end + 1, int(n_steps[i]) - 1)]))
            at["release"].append(errors(qpos_all[release - 1, i], palm_plan[i, release]))
            opened = min(release + release_steps, int(n_steps[i]) - 1)
            at["opened"].append(errors(qpos_all[opened - 1, i], palm_plan[i, opened]))
            hand_err.append(float(np.linalg.norm(qpos_all[carry - 1, i][hand_qadr] - q_ref[i, carry])))
        row.update(relocated=int((verdict["success"] & alive).sum()), carried=int((verdict["carried"] & alive).sum()),
                   resting=int((verdict["resting"] & alive).sum()),
                   hand_error_at_carry_rad=round(float(np.median(hand_err)), 4))
        for where in ("start", "carry", "release", "opened", "end"):
            med = np.median(np.asarray(at[where]), axis=0)
            row[f"upper_error_{where}_mm"], row[f"lower_error_{where}_mm"] = round(float(med[0]), 1), round(float(med[1]), 1)
        print(name, "policy" if is_policy else "open loop", {k: row[k] for k in
              ("index", "active", "relocated", "carried", "upper_error_start_mm", "upper_error_end_mm",
               "lower_error_end_mm", "hand_error_at_carry_rad")}, flush=True)
        final = qpos_all[-1]
        obj = final[:, env.object_qadr:env.object_qadr + 7]
        alive &= verdict["resting"]
        w, x, y, z = (obj[:, 3 + j] for j in range(4))
        yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        phi_end = np.asarray(plans["phi"])[np.arange(SEQUENCES), np.asarray(plans["n_steps"]) - 1]
        if name == "fresh start":
            phi_end = np.zeros_like(phi_end)
        targets = targets_away(jax.random.fold_in(key, 200 + k), jnp.asarray(obj[:, :2], jnp.float32), dist)
        queries = sequence_queries(planner, env.shape, jnp.asarray(obj[:, :2], jnp.float32), jnp.asarray(yaw, jnp.float32),
                                   targets, jnp.asarray(final[:, env.arm_qadr], jnp.float32), jnp.asarray(phi_end, jnp.float32))
        qvel = np.asarray(played["final_qvel"])
        if alive.any():  # stopped sequences carry a live one's state, as evaluate_sequences
            live = int(np.flatnonzero(alive)[0])
            final, qvel = np.where(alive[:, None], final, final[live]), np.where(alive[:, None], qvel, qvel[live])
        initial = (jnp.asarray(final), jnp.asarray(qvel))
    return {"condition": name, "player": "policy" if is_policy else "open loop", "by_index": rows}


def main() -> None:
    run_dir = sys.argv[1] if len(sys.argv) > 1 else "runs/relocate/standard"
    with open(os.path.join(run_dir, "config.json")) as f:
        config = RelocateRunConfig.from_dict(json.load(f))
    origin = provenance(" ".join(sys.argv), {"run_dir": run_dir, "run": config.to_dict(), "sequences": SEQUENCES,
                                             "length": LENGTH, "retreat_m": RETREAT, "reclose_share": RECLOSE_SHARE})
    t0 = time.perf_counter()
    s = load_setup(os.path.join(run_dir, SETUP), config)
    env, grip = s["env"], s["grip"]
    tr = relocation_program(env, config.ppo())[0]
    normalizer, params = load_policy(os.path.join(run_dir, POLICY), env, tr)
    kept = lambda obs: tr.policy_mean(normalizer, params, obs)  # noqa: E731
    steps = config.plan_max_steps + env.config.settle_steps  # one length for every relocation: one compile each
    players = [(jax.jit(lambda tasks, initial, p=p: play_tasks(env, tasks, p, steps, initial=initial)), p is not None)
               for p in (None, kept)]
    results = [run_condition(config, env, grip, name, player, is_policy) for name in CONDITIONS
               for player, is_policy in players]
    write_json({"sequences": SEQUENCES, "length": LENGTH, "retreat_m": RETREAT, "reclose_share": RECLOSE_SHARE,
                "conditions": results, "wall_s": round(time.perf_counter() - t0, 1), "provenance": origin}, OUT)


if __name__ == "__main__":
    main()
