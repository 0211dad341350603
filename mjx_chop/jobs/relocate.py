"""`mjx-chop relocate`: the relocation controller of one style (paper §4, §6–7).

Steps: the style's IK grip at its default x; the physical opening search on the grip maneuvers
(the hand motion that opens the sticks, ``control/opening.py``); the grip settled in the
relocation scene; a planner for the pair as that grip holds it; training and held-out tasks
planned in batches; the open-loop baseline (the plan's arm and hand targets, no policy); PPO
(``control/ppo.py``, the relocation env in place of the maneuvers) with the episode-length
curriculum; the success evaluation of the trained policy on the same held-out tasks.

Run directory: ``config.json`` (a resume with another config is refused), ``setup.npz`` (grip,
opening, tasks: a resume reuses them), ``checkpoint.npz`` (train state after each call, atomic),
``history.json``; results: ``eval.json``, ``learning_curve.png``, ``rollout.gif``.
"""
from __future__ import annotations

import dataclasses
import functools
import io
import json
import os
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.control.opening import OpeningSearch, search_opening
from mjx_chop import distributed
from mjx_chop.control.ppo import EARLIER_CPU_PASSES, PPOConfig, cpu_budget, data_parallel, paper_budget
from mjx_chop.control.relocation import (CLOSING_TARGETS, DriveDoesNotOpen, RelocationConfig, RelocationEnv,
                                         RelocationGrip, Tasks, calibrate_drive_scale,
                                         check_settled_grip, refine_close_direction, search_close_direction, search_drive_direction,
                                         curriculum, draw_starts,
                                         judge, make_relocation_grip, make_tasks, play_tasks, with_episode_len,
                                         with_simulated_states)
from mjx_chop.control.shipped_grip import ShippedGrip, load_relocation_grip, relocation_grip_path, save_relocation_grip
from mjx_chop.control.tracking import TrackingConfig, TrackingEnv, make_grip, maneuver_scene, settle_grip, stack_grips
from mjx_chop.errors import ConfigError, unknown
from mjx_chop.grip.ik import REACHED, GripIK
from mjx_chop.grip.styles import parse_style
from mjx_chop.io import atomic_write_bytes, cpu_family, provenance, write_json
from mjx_chop.jobs.checkpoint import load_state, save_state
from mjx_chop.planner.datasets import grasp_setup_from_poses
from mjx_chop.planner.plan import PHASES, STATUS_CODE, Planner, PlannerConfig
from mjx_chop.planner.retime import retime
from mjx_chop.scene.keyframe import ARM_KEYFRAME
from mjx_chop.planner.run import start_state
from mjx_chop.planner.tasks import (THROW_DISTRIBUTION, TaskDistribution, generate, ok_plan_arrays, plan_arrays, plan_batch,
                                    sample_queries, sequence_queries, targets_away)

BUDGET_NAMES = ("cpu", "paper")
# What runs made before these fields existed did (``RelocateRunConfig.from_dict``).
LEGACY_VALUES = {"opening_init_std": 0.08, "max_joint_speed": None, "carry_height": 0.0, "grip_x": None,
                 "grip_source": "search",
                 "grip_candidates": 0, "calibrate_drive": False, "open_s": None,
                 "close_refine_tasks": 0, "close_refine_iterations": 24,
                 "close_refine_horizon": 60, "close_refine_target": "gap", "select_every_calls": 0, "eval_replays": 1, "eval_noise": 0.001,
                 "task_sampling_temperature": None, "sigma_start": 0.2, "sigma_end": 0.05,
                 "selection_gains": (1.0,), "policy_mean_cost": 0.0}
LEGACY_ENV_VALUES = {"integrator": "implicitfast", "object_armature": 0.0, "arm_action_scale": 0.0,
                     "simulated_starts": 0.0, "simulated_stride": 5, "close_action_scale": 0.0,
                     "hand_ctrl_margin": 0.0, "object_rot_reference": "plan",
                     "reward_form": "product"}
# Fields removed since, with the value under which dropping them changes nothing.
REMOVED_ENV_VALUES = {"squeeze_gain": 1.0}
THROW_SUCCESS_DISTANCE = 0.05  # m (issue 12)
SEQUENCE_LENGTH = 8  # relocations per consecutive sequence (paper §7: 8 objects per task)
GRIP_X_SPREAD = 0.015  # m: the grip candidates' normal spread around the style's default x (uniform draws in the box: 0 of 31 reached)
GRIP_SOURCES = ("auto", "shipped", "search")
SHIPPED_CANDIDATE = -1  # the candidate index the records give the shipped grip
MAX_GRIP_TRIES = 8  # best-ranked grip candidates tried, in order, until one's drive opens its sticks (``pick_grip``)
CHECKPOINT = "checkpoint.npz"


@dataclasses.dataclass(frozen=True)
class RelocateRunConfig:
    """One relocation run. Planner speeds: a held grip slips when the hand moves fast (notes of
    issue 12), so the tasks are planned slower than the paper's 0.25 m/s."""

    style: str = "standard"
    budget: str = "cpu"
    seed: int = 0
    train_tasks: int = 64
    eval_tasks: int = 50
    throw_tasks: int = 10  # held-out throws (paper §7.2.2: lands within 5 cm)
    # the policy also moves the arm's targets (0.01 rad per unit action, σ 0.2 → ~1 mm at the
    # tips): the open-loop plan leaves the lower tip 5–12 mm from its plan at the grasp, 8 mm of
    # it in the hand, which the fingers alone cannot move (notes of issue 12)
    # Three in four starts past t = 0 begin from the open-loop play's simulated state
    # (``RelocationConfig.simulated_starts``): from the plan's own state 47 % of zero-action
    # 100-step episodes of the training tasks ended early (lost grip or object), from the
    # simulated state 33 % (notes of issue 12).
    # The closing action (``RelocationConfig.close_action_scale``): one more policy output that
    # closes the sticks along the grip's measured closing direction. Without it the policy
    # relocated 3 of 50 held-out tasks (the open-loop plan 2); with 0.25: 18 of 50 (open loop
    # 3 of 50 on that setup; notes of issue 12).
    env: RelocationConfig = RelocationConfig(arm_action_scale=0.01, simulated_starts=0.75, close_action_scale=0.25)
    plan_speed: float = 0.1  # m/s
    plan_turn_rate: float = 0.5  # rad/s
    plan_max_steps: int = 1200  # 12 s
    # The opening search's first spread (rad per joint): with the stiff hand (kp 18, 24 mm) the
    # default 0.08 found nothing better than v = 0 (no opening); 0.02 found |v| 0.14 rad
    # (stick score 0.467 → 0.476; notes of issue 12).
    opening_init_std: float = 0.02
    # Re-time the plans so no arm joint outside the throw moves faster than this (rad/s): where a
    # wrist joint meets its range the planned joints jumped to 2–9 rad/s and the jolt dropped the
    # sticks in 18 of 50 open-loop tasks (notes of issue 12); None keeps the planner's clock.
    max_joint_speed: float | None = 1.0
    # m: the planner lifts the carried object this high mid-way (``PlannerConfig.carry_height``).
    # With 0 the plans carry it 3–10 mm above the table and physics drags it along the table
    # (open-loop success 7 of 50, partly by pushing); with 0.03 the lifted object falls out of the
    # sticks (0 of 50; a 3× or 8× stronger closing drive: 1 of 50) — the grasp does not hold it yet.
    # With the refined closing direction (12 generations) and 0.03: open loop 2 of 24 held-out
    # tasks, 3 carried; with 0: 4 and 2 (notes of issue 12). The plans with 0 lift it 7–18 mm.
    carry_height: float = 0.0
    # The grip's contact positions x (m from each stick's rear end, one per finger): None → the
    # best of ``grip_candidates`` (the style's default x, then uniform draws in the IK's box) by
    # how the settled grip holds (``control.relocation.GripCheck.rank``). At the default x the
    # standard grip settles with the middle finger on the wrong stick and the sticks pressed
    # 3.4 mm into each other mid-length, tips 29 mm apart: wider than any object of the shape
    # table, and the hand cannot close them further (notes of issue 12). 0 → the default x.
    # Measured (open loop, the 50 held-out tasks; notes of issue 12), success and reward/step:
    # default x + the maneuvers' drive (the shipped setup) 7 / 50, 0.304; default x +
    # ``calibrate_drive`` 4, 0.070; the chosen grip (candidate 26 of 32: tips 8 mm apart, the
    # four contacts made) + the maneuvers' drive 4, 0.182; chosen + ``calibrate_drive`` 6, 0.227.
    grip_x: tuple[float, ...] | None = None
    # Where the grip comes from: "shipped", the hand's stored relocation grip
    # (``control/data/relocation_grip_<hand>.json``: the IK's x, hand pose and contact points of a
    # grip chosen once, so every CPU starts from the same numbers — the IK lands in another minimum
    # on another CPU); "search", the IK candidates below and the grip trials; "auto", shipped where
    # the stored grip is of this style, else search.
    grip_source: str = "auto"
    grip_candidates: int = 32
    # With ``calibrate_drive``: the setup (drive, planning, closing search and refinement) is made
    # for the first ``grip_trials`` ranked grips whose drive opens their sticks, and the one whose
    # open-loop plan relocates most of ``grip_trial_tasks`` training tasks (after the refinement's;
    # ties: reward per step) is kept (``setup.grip_choice.trials``). Why: the static ranking does not
    # tell a grip that relocates from one that does not, and which candidate settles well depends on
    # the CPU (README "The same command on another CPU": on a Zen 5 VM the first grip whose drive
    # opened relocated 0.025 of the held-out tasks).
    grip_trials: int = 3
    grip_trial_tasks: int = 32
    # The hand's drive measured in the simulator (``search_drive_direction``: a static opening
    # direction v; ``calibrate_drive_scale``: s(φ) along it; ``search_close_direction``: the
    # closing direction w, since pulling v back lets the upper stick go). With the chosen grip the
    # sticks open as planned (40–45 mm tip gap where the plan asks 40) and close 44 → 30–37 mm
    # where the plan asks 22 (the search reached 22 at the start pose). False: the maneuvers'
    # direction scaled by φ/φ̄ (it opened the default grip 2–3 mm where the plan asked 18).
    calibrate_drive: bool = True
    # Training tasks the closing direction is refined on where it is used
    # (``control.relocation.refine_close_direction``: from each task's simulated state at its
    # grasp, the plan's own targets). On 16 training tasks the static search's w leaves the tips
    # a median 36 mm apart 0.37 s into the carry where the plan asks 22; refined (24
    # generations): 24 mm, the object's median error 7.7 → 3.4 mm. Open loop on 24 held-out
    # tasks: success 1 → 7, carried 0 → 6 (12 generations: 4 and 2; notes of issue 12). 0: the
    # static w.
    close_refine_tasks: int = 16
    close_refine_iterations: int = 24  # cross-entropy generations of that search (24 candidates each)
    # control steps each task's grasp is replayed for (from its first step; the score is read at
    # the end). 120 (the grasp and 1 s of the carry, so a stick thrown out late counts): open
    # loop 9 of 24 held-out tasks, 8 carried, against 7 and 6 with 60, for 1.8× the search's
    # time (638 vs 346 s; scratch, notes of issue 12). With the finger targets' margin
    # (``RelocationConfig.hand_ctrl_margin`` 0.25) 120 gives 4 relocated, 11 carried, against
    # 13 and 13 with 60: the default stays 60.
    close_refine_horizon: int = 60
    # What the refinement's score asks of the sticks at the window's end
    # (``refine_close_direction``'s ``target``): "tips", where the plan has them about the object,
    # or "gap", the plan's tip gap (with the runs before this field). The grip trials' open loop on
    # training tasks 16–47 (cpu budget, seed 0, the IK search's three grips, XLA capped at AVX2):
    # "gap" 0.50 / 0.00 / 0.28, "tips" 0.16 / 0.03 / 0.28. ("tips" won, 0.12 / 0.16 / 0.00 against
    # 0.03 / 0.06 / 0.03, only on the other grips that AVX-512 code found before the cap.)
    close_refine_target: str = "gap"
    # s: the plans open the sticks over the approach's last open_s (done 0.4 s before it ends,
    # ``PlannerConfig.open_s``); None: over the whole approach. The closing direction is searched
    # from a grip opened in 0.6 s; opened over a 4-s approach the same targets did not close it.
    open_s: float | None = 0.6
    num_epochs: int | None = None  # None: the budget's
    # curriculum (epochs): first length for first_epochs, then +step every `every`, up to longest
    curriculum_first_epochs: int = 40
    curriculum_every: int = 16
    curriculum_step: int = 100
    curriculum_longest: int = 400
    # (field, value) overrides of the budget (tests, trials). Tried at the cpu budget on the
    # shipped setup (seed 0; training-task success at epoch 40, shipped 0.125 after 0.39 at epoch
    # 0; notes of issue 12): discount 0.98 + gae_lambda 0.95 0.19, then behind (0.31 / 0.38 at
    # 120 / 160 vs 0.41 / 0.44); kl_target 0.02 0.14; policy_warmup_epochs 16 0.20, held out
    # 0.505 against the shipped 0.64 (open loop 0.515); updates_per_epoch 8 (the grip task's passes)
    # 0.12 / 0.17 / 0.22 at epochs 40 / 80 / 120 against 0.125 / 0.31 / 0.41, at 1,240–1,280
    # samples/s against 1,600 (stopped there). None kept.
    ppo_changes: tuple[tuple[str, Any], ...] = ()
    # PPO's pull of the residual policy's mean toward zero, the open-loop plan (``PPOConfig.
    # mean_cost``: loss + cost · E[Σ_j μ_j²], μ in action units). Without it the first PPO steps
    # move the mean where the 100-step training episodes barely notice (reward/step 0.789 → 0.787
    # by epoch 40) and the whole tasks do: 0.39 → 0.125 of the training tasks relocated at epoch 40
    # (its mean × 0.5: 0.48). A reward penalty on the actions (−c·mean a², c 0.2 and 5) changed
    # nothing (0.11 at epoch 40). Cost 1 (`make relocate` at 61994bf): E[Σμ²] 0.11 → 0.023, the
    # training reward/step higher (0.757 against 0.730 at the end), the training tasks 0.41 / 0.42
    # / **0.50** at epochs 40 / 80 / 120 (against 0.125 / 0.31 / 0.41), then 0.31–0.41 (against
    # 0.44–0.50); held out the kept policy (epoch 120) relocated **0.425**, the last 0.325, against
    # the shipped 0.64 / 0.635 (open loop 0.515): tracking the plan closer relocates less (notes of
    # issue 12). 0: off.
    policy_mean_cost: float = 0.0
    # Policy selection: every this many jitted calls (and before the first and after the last) the
    # policy is evaluated on the training tasks (the evaluation protocol: every task from t = 0,
    # deterministic); the policy kept (``policy.msgpack``) is the one with the most relocations
    # there (ties: reward per step); the last one is kept too (``final_policy.msgpack``) and both
    # are evaluated on the held-out tasks. PPO raises the paper's tracking reward while the
    # relocations fall: at the cpu budget the reward per step on the held-out tasks went 0.249
    # (open loop) → 0.353 and the relocations 29 → 2 of 50 (notes of issue 12). 0: the last.
    select_every_calls: int = 5
    # Policy selection plays the policy at each of these gains on its mean layer (``with_mean_gain``:
    # the residual's pre-squash output × gain) and keeps the best (policy, gain) pair — the kept
    # policy file holds the scaled layer. Measured on the shipped run's setup (seed 0, training
    # tasks, scratch screen; notes of issue 12): at epoch 40 the policy relocates 0.125, its
    # noisy play (σ 0.046) 0.09 / 0.14, the same policy at gain 0.5 **0.48** (the open loop 0.39):
    # PPO's early step points the right way and goes too far. But with (1.0, 0.5) the full run
    # (`make relocate` at 2b108ca) kept epoch 120 at gain 0.5 (0.59 on the training tasks, the
    # best any run has had there) and it relocated 0.545 of the 50 held-out tasks (replays 0.56 /
    # 0.52 / 0.52 / 0.58, carried 0.62), behind the last policy at gain 1 (0.635) and the shipped
    # 0.64; the open loop 0.515: the training tasks' best did not pick the better policy again.
    # Default (1.0,): the policy as trained.
    selection_gains: tuple[float, ...] = (1.0,)
    # After training, the kept policy is played on the training tasks (as selection plays it) once
    # more with its arm actions off (the mean layer's arm outputs zeroed: the arm follows the plan
    # as in the open loop) and the better of the two (relocations, then reward per step) is kept
    # (``policy.msgpack``; ``eval.json`` → ``arm_selection``). Only with arm actions and policy
    # selection. PPO learns through the arm actions — trained without them (``arm_action_scale``
    # 0, `make relocate` at bd43cd5, stopped at epoch 168) the training tasks went 0.42 → 0.19 /
    # 0.16 / 0.14 / 0.17 at epochs 40 / 80 / 120 / 160, against 0.39 → 0.125 / 0.31 / 0.41 / 0.44
    # with them — but the arm residual it ends with costs relocations: the shipped run's kept
    # policy relocates 0.50 of the training tasks as trained and 0.53 with its arm actions off,
    # 0.64 and 0.68 of the 50 held-out tasks (the open loop 0.515; notes of issue 12). It acts
    # after training, so a finished run resumed by code that has it makes the choice then.
    select_arm_off: bool = True
    # The held-out evaluation plays every task eval_replays times: once deterministically, then
    # with Gaussian noise of eval_noise (action units, every step) on every action, far below
    # anything a policy would notice. One replay is one draw of a chaotic outcome: with noise
    # 0.001 the open loop relocated 21, 24 and 26 of 50 held-out tasks where its deterministic
    # replay relocated 29 (``experiments/relocation_open_loop_noise.py``, notes of issue 12). The
    # reported success is the mean over the replays, the deterministic one beside it. Policy
    # selection and the consecutive sequences play once (deterministic).
    eval_replays: int = 4
    eval_noise: float = 0.001
    # Task importance sampling (the original code's, SPEC §5: P ∝ exp(−reward per step)): None
    # draws the training starts' tasks uniformly; τ > 0 with P(task) ∝ exp(−r/τ), r the task's
    # reward per step in the latest policy-selection evaluation (so it needs select_every_calls
    # > 0). Per-task rewards per step spread over 0.5–0.8, where the paper's τ = 1 is near uniform.
    # Measured with τ = 0.1 (the shipped run's setup, cpu budget, seed 0): the policy's
    # relocations on the training tasks at epochs 40 / 80 / 120 were 0.16 / 0.20 / 0.22 against
    # 0.30 / 0.47 / 0.33 drawing uniformly (notes of issue 12): off by default.
    task_sampling_temperature: float | None = None
    # The cpu budget's exploration: σ (action units) falls linearly from sigma_start to sigma_end
    # over the run (the paper budget keeps the paper's 0.1 → 0.01). Played with noise of σ, the
    # open-loop plan relocated 29 (σ 0), 21 (0.02), 21 (0.05), 18.5 (0.1) and 4.5 (0.2) of 50
    # held-out tasks and lost a stick or the object before the plan's end in 20 / 28 / 27 / 36 /
    # 82 % (``experiments/results/relocation_exploration_noise.json``): at 0.2 nearly every
    # carry PPO samples is one the noise already dropped. On one setup (cpu budget, seed 0, the
    # evaluation's 4 replays): σ 0.2 → 0.05 kept a policy relocating 0.45 of 50 held-out tasks
    # (the last 0.28, the open loop 0.52); 0.05 → 0.02: 0.64 (the last 0.64). 0.03 → 0.01 explores
    # too little: on the 64 training tasks 0.08 / 0.11 / 0.12 at epochs 40 / 80 / 120 against
    # 0.125 / 0.31 / 0.41 with 0.05 → 0.02 (stopped there; notes of issue 12).
    sigma_start: float = 0.05
    sigma_end: float = 0.02
    # m: in the consecutive relocations the sticks rise this much after each release
    # (``PlannerConfig.retreat_height``), so the next approach does not start around the object
    # just placed. Measured on the shipped run (20 sequences): with 0, 11 of 19 second plans
    # "path collides" (the approach began inside the object it keeps clear of) and 0.30 / 0.15 of
    # the sequences are still planning at the 2nd / 3rd relocation; with 0.02: none collide,
    # 0.70 / 0.60. But no relocation after the first succeeds either way (why is open: the grip
    # still sits within 5 mm / 5° of its settled place where the sticks are kept), and the
    # policy's first relocations fell from 0.65 to 0.50 of the sequences (it never trained on a
    # retreat), so 0 by default (notes of issue 12).
    sequence_retreat: float = 0.0

    def validate(self) -> None:
        if self.budget not in BUDGET_NAMES:
            raise unknown("budget", self.budget, BUDGET_NAMES)
        parse_style(self.style)
        self.env.validate()
        if self.throw_tasks < 0:
            raise ConfigError(f"throw_tasks={self.throw_tasks} must be ≥ 0")
        if not self.selection_gains or not all(isinstance(g, (int, float)) and 0 < g <= 2 for g in self.selection_gains):
            raise ConfigError(f"selection_gains={self.selection_gains!r} must be a non-empty list of gains in (0, 2]")
        if not isinstance(self.select_arm_off, bool):
            raise ConfigError(f"select_arm_off={self.select_arm_off!r} must be true or false")
        if not (isinstance(self.select_every_calls, int) and self.select_every_calls >= 0):
            raise ConfigError(f"select_every_calls={self.select_every_calls!r} must be an integer ≥ 0 (jitted calls; "
                              "0: keep the last policy)")
        if not 0.0 <= self.sequence_retreat <= 0.1:
            raise ConfigError(f"sequence_retreat={self.sequence_retreat} must be in [0, 0.1] m")
        if not self.policy_mean_cost >= 0:
            raise ConfigError(f"policy_mean_cost={self.policy_mean_cost} must be ≥ 0 (0: no pull toward the open loop)")
        if not (self.sigma_start > 0 and self.sigma_end > 0):
            raise ConfigError(f"sigma_start={self.sigma_start} and sigma_end={self.sigma_end} must be > 0 (action units)")
        if not (isinstance(self.eval_replays, int) and self.eval_replays >= 1):
            raise ConfigError(f"eval_replays={self.eval_replays!r} must be an integer ≥ 1 (plays per held-out task)")
        if not self.eval_noise >= 0:
            raise ConfigError(f"eval_noise={self.eval_noise} must be ≥ 0 (action units)")
        if self.task_sampling_temperature is not None and not (
                self.task_sampling_temperature > 0 and self.select_every_calls > 0):
            raise ConfigError(f"task_sampling_temperature={self.task_sampling_temperature} must be > 0 with "
                              f"select_every_calls > 0 (it reads the selection's per-task rewards), or None (uniform)")
        if self.num_epochs is not None and self.num_epochs < 1:  # 0 used to mean the budget's
            raise ConfigError(f"num_epochs={self.num_epochs} must be ≥ 1 (or unset: the budget's)")
        for name in ("train_tasks", "eval_tasks", "curriculum_every", "curriculum_longest", "plan_max_steps"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}={getattr(self, name)} must be ≥ 1")
        if not (isinstance(self.close_refine_tasks, int) and self.close_refine_tasks >= 0):
            raise ConfigError(f"close_refine_tasks={self.close_refine_tasks!r} must be an integer ≥ 0 (training tasks; "
                              "at most train_tasks are used)")
        if not (isinstance(self.close_refine_horizon, int) and self.close_refine_horizon >= 1):
            raise ConfigError(f"close_refine_horizon={self.close_refine_horizon!r} must be an integer ≥ 1 (control steps)")
        if self.close_refine_target not in CLOSING_TARGETS:
            raise ConfigError(f"close_refine_target={self.close_refine_target!r} is not allowed; allowed: "
                              + ", ".join(CLOSING_TARGETS))
        if not (isinstance(self.close_refine_iterations, int) and self.close_refine_iterations >= 1):
            raise ConfigError(f"close_refine_iterations={self.close_refine_iterations!r} must be an integer ≥ 1")
        if self.close_refine_tasks and not self.calibrate_drive:
            raise ConfigError("close_refine_tasks > 0 refines the calibrated drive's closing direction: it needs calibrate_drive")
        if not self.carry_height >= 0:
            raise ConfigError(f"carry_height={self.carry_height} must be ≥ 0 (m)")
        if self.max_joint_speed is not None and not self.max_joint_speed > 0:
            raise ConfigError(f"max_joint_speed={self.max_joint_speed} must be > 0 (rad/s) or None")
        if self.grip_candidates < 0:
            raise ConfigError(f"grip_candidates={self.grip_candidates} must be ≥ 0")
        if self.grip_trials < 1 or self.grip_trial_tasks < 1:
            raise ConfigError(f"grip_trials={self.grip_trials} and grip_trial_tasks={self.grip_trial_tasks} must be ≥ 1")
        if self.grip_source not in GRIP_SOURCES:
            raise ConfigError(f"grip_source={self.grip_source!r} is not allowed; allowed: {', '.join(GRIP_SOURCES)}")
        if self.grip_source == "shipped" and self.grip_x is not None:
            raise ConfigError("grip_x asks the IK for a grip at that x; it cannot go with grip_source='shipped'")
        if self.grip_x is not None and len(self.grip_x) != 5:
            raise ConfigError(f"grip_x has {len(self.grip_x)} entries; the hand has 5 fingers (one each, m)")
        if self.open_s is not None and not self.open_s > 0:
            raise ConfigError(f"open_s={self.open_s} must be > 0 (s) or None")
        if not self.opening_init_std > 0:
            raise ConfigError(f"opening_init_std={self.opening_init_std} must be > 0 (rad)")
        if not (self.plan_speed > 0 and self.plan_turn_rate > 0):
            raise ConfigError(f"plan_speed={self.plan_speed} and plan_turn_rate={self.plan_turn_rate} must be > 0")

    def ppo(self) -> PPOConfig:
        """The named budget without the imitation warm start (the policy is residual on the
        planned targets: zero action already is the open-loop plan); at the cpu budget σ
        ``sigma_start`` → ``sigma_end`` (action units of 0.05 rad, before the 0.1 filter) and
        ``EARLIER_CPU_PASSES`` passes per epoch."""
        base = cpu_budget if self.budget == "cpu" else paper_budget
        changes: dict[str, Any] = {"imitation_steps": 0, "mean_cost": self.policy_mean_cost}
        if self.budget == "cpu":
            epochs = self.num_epochs or 320
            changes |= {"num_epochs": epochs, "sigma_start": self.sigma_start, "sigma_end": self.sigma_end,
                        "updates_per_epoch": EARLIER_CPU_PASSES,
                        "sigma_decay_steps": 256 * 32 * epochs, "epochs_per_call": 8}
        elif self.num_epochs:
            changes["num_epochs"] = self.num_epochs
        return base(**(changes | dict(self.ppo_changes)))

    @classmethod
    def from_dict(cls, d: dict) -> "RelocateRunConfig":
        """The config a run folder's ``config.json`` holds. A field the file lacks (added since
        the run was made) takes the value that reproduces the run (``LEGACY_VALUES``), not
        today's default."""
        d = {k: v for k, v in d.items() if k != "ppo"}
        for k, v in LEGACY_VALUES.items():
            d.setdefault(k, v)
        env = dict(d.pop("env"))
        for k, v in LEGACY_ENV_VALUES.items():
            env.setdefault(k, v)
        for k, v in REMOVED_ENV_VALUES.items():
            if k in env and env.pop(k) != v:
                raise ConfigError(f"the run was made with env.{k}, an option since removed; only {k}={v} "
                                  "(what the code does now) can be resumed; pass --overwrite to start over")
        env["object_sizes"] = tuple(env["object_sizes"])
        d["ppo_changes"] = tuple((k, v) for k, v in d.get("ppo_changes", ()))
        if d.get("grip_x") is not None:
            d["grip_x"] = tuple(d["grip_x"])
        d["selection_gains"] = tuple(d["selection_gains"])
        return cls(env=RelocationConfig(**env), **d)

    def planner_config(self, retreat_height: float = 0.0) -> PlannerConfig:
        return PlannerConfig(speed=self.plan_speed, max_turn_rate=self.plan_turn_rate, max_steps=self.plan_max_steps,
                             carry_height=self.carry_height, open_s=self.open_s, retreat_height=retreat_height)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["ppo"] = dataclasses.asdict(self.ppo())
        return d


def grip_planner(config: RelocateRunConfig, env: RelocationEnv, grip: RelocationGrip,
                 retreat_height: float = 0.0) -> Planner:
    """The shipped planner with the grip frame and chopsticks geometry of the settled grip;
    ``retreat_height`` (m): the sticks rise that much after each release (``PlannerConfig``)."""
    geom, frame = grasp_setup_from_poses(grip.stick_pos_palm, grip.stick_quat_palm, env.config.scene.stick_half_length,
                                         env.config.scene.stick_radius)
    return Planner.from_shipped(config.planner_config(retreat_height), morphology=env.config.scene.morphology,
                                grip=(geom, frame))


def plan_throws(config: RelocateRunConfig, planner: Planner) -> dict[str, np.ndarray]:
    """``config.throw_tasks`` throws of this object to goals beyond reach (``THROW_DISTRIBUTION``),
    the ones that planned (seeded apart from the relocations)."""
    if config.throw_tasks == 0:
        return {}
    dist = dataclasses.replace(THROW_DISTRIBUTION, object=(config.env.object_type, tuple(config.env.object_sizes)))
    batch = generate(planner, int(np.ceil(1.5 * config.throw_tasks / 16) * 16), config.seed + 10_000, dist, chunk=16,
                     throw=True)
    return {k: v[:config.throw_tasks] for k, v in timed(config, ok_plan_arrays(batch)).items()}


def timed(config: RelocateRunConfig, plans: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The plans re-timed to ``config.max_joint_speed`` (``planner.retime``), the ones that fit."""
    if config.max_joint_speed is None:
        return plans
    out, fits = retime(plans, config.env.scene.ctrl_dt, config.max_joint_speed, max_steps=config.plan_max_steps)
    return {k: v[fits] for k, v in out.items()}


def grip_tracking_and_ik(config: RelocateRunConfig) -> tuple[TrackingEnv, GripIK]:
    """The grip maneuvers' env with the relocation scene's hand (servo gains, press: the opening
    direction searched there is the drive the relocation plays) and the grip IK on its model."""
    tracking = TrackingEnv(TrackingConfig(scene=maneuver_scene(config.env.noslip_iterations).replace(
        hand_kp=config.env.hand_kp, hand_kv=config.env.hand_kv, integrator=config.env.integrator,
        hand_ctrl_margin=config.env.hand_ctrl_margin), press=config.env.press,
        impl=config.env.impl))
    return tracking, GripIK(tracking.mj_model, tracking.info)


def export_grip(run_dir: str, path: str | None = None, command: str = "") -> dict[str, Any]:
    """Store the grip a finished (set up) relocation run chose as the hand's shipped relocation
    grip (``control.shipped_grip``; ``path`` default its package file): the IK is solved again
    for the run's candidates and the chosen one is kept only if it settles to the run's grip
    exactly — the IK's pose differs on another CPU, so this works on the machine that made the
    run and is refused elsewhere. Returns the written record (ConfigError: no run, a run that
    already used the shipped grip, another machine's run)."""
    cfg_path, setup_path = os.path.join(run_dir, "config.json"), os.path.join(run_dir, SETUP)
    if not (os.path.exists(cfg_path) and os.path.exists(setup_path)):
        raise ConfigError(f"{run_dir} holds no set-up relocation run (config.json and {SETUP})")
    with open(cfg_path) as f:
        config = RelocateRunConfig.from_dict(json.load(f))
    s = load_setup(setup_path, config)
    chosen = s["grip_choice"].get("chosen")
    if s["grip_choice"].get("source") == "shipped":
        raise ConfigError(f"{run_dir} used the shipped grip already; nothing to export")
    style = parse_style(config.style)
    _, ik = grip_tracking_and_ik(config)
    env = s["env"]
    choices, _ = choose_grip(dataclasses.replace(config, grip_source="search"), env, ik, style)
    found = [c for c in choices if c[0] == chosen]
    if not found:
        raise ConfigError(f"the run's grip candidate {chosen} does not reach its contacts when solved here; "
                          "export on the machine that made the run")
    _, x, q_hand, points = found[0]
    qpos, _ = settle_grip(env, style, q_hand, np.asarray(ARM_KEYFRAME), env.config.press)
    diff = float(np.max(np.abs(qpos - np.asarray(s["grip"].qpos))))
    if diff > 1e-9:
        raise ConfigError(f"candidate {chosen} solved here settles {diff:.3g} (qpos units) away from the run's grip: "
                          "the IK lands elsewhere on this CPU; export on the machine that made the run")
    record = {"candidate": int(chosen), "run": os.path.normpath(run_dir),
              "grip_choice": {k: v for k, v in s["grip_choice"].items() if k in ("check", "trials", "drive_rejected", "x_m")},
              "generated_by": provenance(command, config.to_dict())}
    record["generated_by"].pop("code_files", None)
    record["generated_by"]["cpu_family"] = cpu_family()  # the IK's pose depends on it (module docstring of shipped_grip)
    grip = ShippedGrip(",".join(str(c) for c in style.contacts), np.asarray(x, np.float64), np.asarray(q_hand, np.float64),
                       np.asarray(points, np.float64), record)
    out = path or relocation_grip_path(env.info.hand.name)
    save_relocation_grip(out, grip, env.info.hand.name, env.kin.joint_names)
    return {"path": out, "candidate": int(chosen), "x_m": grip.x.round(5).tolist()}


def setup(config: RelocateRunConfig, progress: bool = True) -> dict[str, Any]:
    """Grip, opening, settled relocation grip, planner and the planned train / held-out tasks
    (host side, numpy). ``setup["timings_s"]`` records each step's wall time."""
    times: dict[str, float] = {}
    t = time.perf_counter()
    style = parse_style(config.style)
    tracking, ik = grip_tracking_and_ik(config)
    env = RelocationEnv(config.env)
    choices, grip_record = grip_choices(config, env, ik, style, progress)
    times["grip_ik_and_settle"] = time.perf_counter() - t
    t = time.perf_counter()
    phi_scale = float(np.mean([m.max_opening for m in tracking.config.maneuvers]))
    if config.calibrate_drive:
        def with_drive(x, q_hand, points):
            grip = make_relocation_grip(env, style, q_hand, points, np.zeros(env.n_hand), np.zeros(env.n_hand),
                                        phi_scale)
            planner = grip_planner(config, env, grip)
            v = search_drive_direction(env, grip.qpos, grip.ctrl, progress=progress)
            phi, scale, dq = calibrate_drive_scale(env, grip.qpos, grip.ctrl, v, planner.geom.gap0,
                                                   planner.geom.gap_per_rad)
            grip = dataclasses.replace(grip, direction=v, dq_dphi=dq, drive_phi=phi, drive_scale=scale)
            opening_record = {"search": "static (search_drive_direction)", "direction_rad": v.tolist(),
                              "drive_phi_rad": np.round(phi, 5).tolist(), "drive_scale": np.round(scale, 4).tolist()}
            return _drive_setup(config, env, grip, planner, opening_record, progress)

        opened, grip_record = pick_grip(choices, grip_record, with_drive, wanted=config.grip_trials, progress=progress)
        scores = [trial_score(config, env, trial) for _, trial in opened]
        (i, x, q_hand, points), trial = opened[best_trial(scores)]
        checks = grip_record.pop("_checks", {})
        grip_record = grip_record | {"chosen": i, "check": checks.get(i, grip_record.get("check")),
                                     "trials": [{"candidate": c[0], **sc} for (c, _), sc in zip(opened, scores)]}
        if progress and len(opened) > 1:
            print("grip trials (open loop on training tasks): " + ", ".join(
                f"candidate {c[0]} {sc['open_loop_success']:.2f}" for (c, _), sc in zip(opened, scores))
                + f" → candidate {i}", flush=True)
        grip, planner, plans, batch, opening_record, trial_times = trial
        times |= trial_times | {"grip_trials": time.perf_counter() - t}
    else:
        _, x, q_hand, points = choices[0]
        grip_record.pop("_checks", None)
        search = OpeningSearch(init_std=config.opening_init_std)
        opening = search_opening(tracking, stack_grips([make_grip(tracking, style, q_hand, points)]), search, progress)
        grip = make_relocation_grip(env, style, q_hand, points, opening.dq_dphi[0], opening.direction[0], phi_scale)
        planner = grip_planner(config, env, grip)
        opening_record = {"stick_score": float(opening.stick_score[0]), "zero_stick_score": float(opening.zero_stick_score[0]),
                          "direction_rad": opening.direction[0].tolist(), "phi_scale_rad": phi_scale}
        times["opening_and_relocation_settle"] = time.perf_counter() - t
        t = time.perf_counter()
        plans, batch = plan_tasks(config, planner)
        times["planning"] = time.perf_counter() - t
    n = config.train_tasks + config.eval_tasks
    t = time.perf_counter()
    throws = plan_throws(config, planner)
    times["throw_planning"] = time.perf_counter() - t
    train = {k: v[:config.train_tasks] for k, v in plans.items()}
    held_out = {k: v[config.train_tasks:n] for k, v in plans.items()}
    return {"env": env, "grip": grip, "train_plans": train, "eval_plans": held_out, "throw_plans": throws, "timings_s": times,
            "planned_share": batch["planned_share"], "status_counts": batch["status_counts"],
            "opening": opening_record,
            "grip_choice": grip_record | {"x_m": np.asarray(x).round(5).tolist()}}


def plan_tasks(config: RelocateRunConfig, planner: Planner) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The training and held-out plans (``train_tasks + eval_tasks`` of them, re-timed) and the
    planner batch's record; too few planned is refused."""
    dist = TaskDistribution(object=(config.env.object_type, tuple(config.env.object_sizes)))
    n = config.train_tasks + config.eval_tasks
    # 1.5 × the tasks wanted (some queries do not plan, some do not re-time), in chunks of 32
    batch = generate(planner, int(np.ceil(1.5 * n / 32) * 32), config.seed, dist, chunk=32)
    plans = timed(config, ok_plan_arrays(batch))
    if len(plans["n_steps"]) < n:
        raise ConfigError(f"only {len(plans['n_steps'])} of {n} relocation tasks planned and re-timed "
                          f"({batch['status_counts']}); ask for fewer tasks")
    return plans, batch


def _drive_setup(config: RelocateRunConfig, env: RelocationEnv, grip: RelocationGrip, planner: Planner,
                 opening_record: dict[str, Any], progress: bool) -> tuple:
    """For a grip with its measured opening drive: the planned tasks, the closing direction
    (static search, then refined on the first ``close_refine_tasks`` training grasps); returns
    (grip, planner, plans, planner batch, opening record, timings)."""
    times: dict[str, float] = {}
    t = time.perf_counter()
    plans, batch = plan_tasks(config, planner)
    times["planning"] = time.perf_counter() - t
    t = time.perf_counter()
    carrying = np.asarray(plans["phase"]) == PHASES.index("relocate")
    widest, grasped = float(np.max(plans["phi"])), float(np.median(np.asarray(plans["phi"])[carrying]))
    span = widest - grasped
    w, close_dq = search_close_direction(env, grip.qpos, grip.ctrl, grip.direction,
                                         float(np.interp(widest, grip.drive_phi, grip.drive_scale)),
                                         span * planner.geom.gap_per_rad, progress=progress)
    grip = dataclasses.replace(grip, close_direction=w, close_span=span, close_dq=close_dq)
    opening_record = opening_record | {"close_direction_rad": w.tolist(), "close_span_rad": span,
                                       "close_dq_rad": close_dq.tolist()}
    times["closing_search"] = time.perf_counter() - t
    if config.close_refine_tasks > 0:
        t = time.perf_counter()
        some = {k: v[:min(config.close_refine_tasks, config.train_tasks)] for k, v in plans.items()}  # training tasks only
        search = OpeningSearch(iterations=config.close_refine_iterations, population=24, elite=5, init_std=0.05)
        found = refine_close_direction(env, grip, some, planner.geom.gap0, planner.geom.gap_per_rad,
                                       horizon=config.close_refine_horizon, search=search, progress=progress,
                                       target=config.close_refine_target)
        grip = dataclasses.replace(grip, close_direction=found.close_direction, close_dq=found.close_dq)
        opening_record |= {"static_close_direction_rad": w.tolist(), "close_direction_rad": found.close_direction.tolist(),
                           "close_dq_rad": found.close_dq.tolist(), "close_refinement": found.record}
        times["closing_refinement"] = time.perf_counter() - t
    return grip, planner, plans, batch, opening_record, times


def best_trial(scores: list[dict[str, float]]) -> int:
    """Index of the grip trial to keep: the most open-loop relocations, then the higher reward
    per step, then the better-ranked grip (the earlier)."""
    return max(range(len(scores)), key=lambda k: (scores[k]["open_loop_success"], scores[k]["reward_per_step"], -k))


def trial_score(config: RelocateRunConfig, env: RelocationEnv, trial: tuple) -> dict[str, float]:
    """A grip trial's (``_drive_setup``) open-loop play of the ``grip_trial_tasks`` training tasks
    after the ones its closing refinement used (from t = 0, deterministic, the success rule):
    ``open_loop_success`` (share) and ``reward_per_step``."""
    grip, _, plans, *_ = trial
    lo = min(config.close_refine_tasks, config.train_tasks - 1)
    hi = min(lo + config.grip_trial_tasks, config.train_tasks)
    tasks = make_tasks(env, grip, {k: v[lo:hi] for k, v in plans.items()}, jax.random.key(config.seed))
    out = evaluate(env, tasks)
    return {"open_loop_success": round(out["success_rate"], 4), "reward_per_step": round(out["mean_reward_per_step"], 4),
            "tasks": hi - lo}


def shipped_grip(config: RelocateRunConfig, env: RelocationEnv, style) -> tuple[str, ShippedGrip] | None:
    """The hand's shipped relocation grip (path, grip) where ``config.grip_source`` takes it:
    "shipped" (refused when there is none of this style), "auto" (None when there is none of this
    style or ``grip_x`` is set); "search": None."""
    if config.grip_source == "search" or (config.grip_source == "auto" and config.grip_x is not None):
        return None
    hand = env.info.hand.name
    path = relocation_grip_path(hand)
    grip = load_relocation_grip(path, hand, env.kin.joint_names, env.n_fingers)
    same = grip is not None and parse_style(grip.style, env.n_fingers).contacts == style.contacts
    if config.grip_source == "shipped" and not same:
        raise ConfigError(f"grip_source='shipped': {path} " + ("does not exist" if grip is None else
                          f"holds style {grip.style}, not {config.style}") + "; use grip_source='search'")
    return (path, grip) if same else None


def grip_choices(config: RelocateRunConfig, env: RelocationEnv, ik: GripIK, style, progress: bool = False
                 ) -> tuple[list[tuple], dict[str, Any]]:
    """The grips ``setup`` tries, best first, as ``choose_grip``'s: the shipped grip alone
    (``shipped_grip``; candidate ``SHIPPED_CANDIDATE``, settled and checked here for the record),
    or ``choose_grip``'s search. The record's ``source`` says which."""
    found = shipped_grip(config, env, style)
    if found is None:
        choices, record = choose_grip(config, env, ik, style, progress)
        return choices, {"source": "search"} | record
    path, grip = found
    check = check_settled_grip(env, style, *settle_grip(env, style, grip.q_hand, np.asarray(ARM_KEYFRAME),
                                                        env.config.press))._asdict()
    if progress:
        print(f"grip: the shipped one ({os.path.basename(path)}), x = {np.round(grip.x, 3).tolist()} m", flush=True)
    record = {"source": "shipped", "file": os.path.basename(path), "shipped": grip.record, "candidates": 1,
              "chosen": SHIPPED_CANDIDATE, "check": check, "_checks": {SHIPPED_CANDIDATE: check}}
    return [(SHIPPED_CANDIDATE, grip.x, grip.q_hand, grip.contact_points_palm)], record


def choose_grip(config: RelocateRunConfig, env: RelocationEnv, ik: GripIK, style, progress: bool = False
                ) -> tuple[list[tuple[np.ndarray, np.ndarray, np.ndarray]], dict[str, Any]]:
    """The grips to try, best first, each (contact layout x (5,) m, IK hand pose (n_hand,) rad,
    contact points in the palm (5, 3) m), and a record: ``config.grip_x``, the default x
    (``grip_candidates`` 0), or the default x and ``grip_candidates − 1`` draws around it
    (``GRIP_X_SPREAD``, clipped to the IK's box) whose IK reaches every contact (< 1 mm), each
    settled in the relocation scene and ranked by ``GripCheck.rank``. The record's ``chosen`` and
    ``check`` describe the first; ``setup`` moves on to the next where a grip's drive does not
    open the sticks (``pick_grip``)."""
    if config.grip_x is not None:
        xs = np.asarray(config.grip_x, np.float32)[None]
    else:
        default = np.asarray(ik.default_x(style))
        spread = np.random.default_rng(config.seed).normal(0.0, GRIP_X_SPREAD, (max(config.grip_candidates - 1, 0), 5))
        xs = np.clip(np.concatenate([default[None], default + spread]), *ik.x_range).astype(np.float32)
    xs = ik.check_x(style, xs)
    sa = jax.tree.map(lambda a: jnp.stack([a] * len(xs)), ik.style_arrays(style))
    result = jax.tree.map(np.asarray, ik.solve_batch(jnp.asarray(xs, jnp.float32), sa))
    reached = np.max(result.residual, axis=1) < REACHED
    record: dict[str, Any] = {"candidates": len(xs), "reached": int(reached.sum())}
    n_touching = int(np.sum(np.asarray(style.contacts) > 0))
    candidates = np.flatnonzero(reached) if len(xs) > 1 else [0]
    checks = {int(i): check_settled_grip(env, style, *settle_grip(env, style, result.q[i], np.asarray(ARM_KEYFRAME),
                                                                  env.config.press)) for i in candidates}
    ranked = sorted((c.rank(n_touching), i) for i, c in checks.items())
    chosen = ranked[0][1] if ranked else 0
    if len(xs) > 1:
        record["checks"] = [{"candidate": i, "dropped": bool(r[0]), "missing_or_wrong": r[1], "overlap_over_1mm": bool(r[2]),
                             "tip_gap_m": round(float(r[3]), 5)} for r, i in ranked[:5]]
        if progress:
            print(f"grip: candidate {chosen} of {len(xs)} ({int(reached.sum())} reach their contacts), x = "
                  f"{np.round(xs[chosen], 3).tolist()} m", flush=True)
    record["chosen"] = chosen
    if chosen in checks:
        record["check"] = checks[chosen]._asdict()
    record["_checks"] = {i: c._asdict() for i, c in checks.items()}
    order = [i for _, i in ranked] or [0]

    def choice(i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pts = np.asarray(ik.contact_points(jnp.asarray(xs[i]), jnp.asarray(result.theta[i]),
                                           jax.tree.map(lambda a: a[i], sa)))
        return xs[i], result.q[i], pts

    return [(int(i),) + choice(i) for i in order], record


def pick_grip(choices: list[tuple], record: dict[str, Any], try_grip: Callable[[np.ndarray, np.ndarray, np.ndarray], Any],
              wanted: int = 1, max_tries: int = MAX_GRIP_TRIES, progress: bool = False
              ) -> tuple[list[tuple[tuple, Any]], dict[str, Any]]:
    """The first ``wanted`` of ``choices`` (``choose_grip``'s, best first: (index, x, q_hand,
    points)) for which ``try_grip(x, q_hand, points)`` does not raise ``DriveDoesNotOpen``, trying
    at most ``max_tries``: [(choice, what ``try_grip`` returned)] in rank order, and the record with
    ``chosen`` / ``check`` of the first of them and ``drive_rejected`` (the candidates passed over,
    and why); its ``_checks`` (every settled candidate's check) stays for the caller. Refuses
    (ConfigError) when none opens. Why: the IK's pose and the settle are chaotic in the last bits
    (the same x settles into another grip on another CPU), and a grip whose sticks press into each
    other may not open at all."""
    rejected: list[dict[str, Any]] = []
    opened: list[tuple[tuple, Any]] = []
    last = None
    for i, x, q_hand, points in choices[:max_tries]:
        if len(opened) == wanted:
            break
        try:
            opened.append(((i, x, q_hand, points), try_grip(x, q_hand, points)))
        except DriveDoesNotOpen as exc:
            last = exc
            rejected.append({"candidate": int(i), "why": str(exc)})
            if progress:
                print(f"grip: candidate {i} passed over ({exc})", flush=True)
    if not opened:
        raise ConfigError(f"none of the {len(rejected)} best-ranked grips opens its sticks: {last}") from None
    first = opened[0][0][0]
    record = record | {"chosen": first, "drive_rejected": rejected}
    if first in record.get("_checks", {}):
        record["check"] = record["_checks"][first]
    if progress:
        print("grip: " + ", ".join(f"candidate {c[0]} (x = {np.round(c[1], 3).tolist()} m)" for c, _ in opened)
              + " opened", flush=True)
    return opened, record


SETUP = "setup.npz"
_GRIP_FIELDS = [f.name for f in dataclasses.fields(RelocationGrip)]


def save_setup(path: str, s: dict[str, Any]) -> None:
    """The setup's arrays (grip, train and held-out plans) and its record, as one npz."""
    arrays = {f"grip.{k}": np.asarray(getattr(s["grip"], k)) for k in _GRIP_FIELDS if getattr(s["grip"], k) is not None}
    for part in ("train_plans", "eval_plans", "throw_plans"):
        arrays |= {f"{part}.{k}": v for k, v in s.get(part, {}).items()}
    meta = {k: s[k] for k in ("timings_s", "planned_share", "status_counts", "opening", "grip_choice") if k in s}
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays, meta=np.asarray(json.dumps(meta)))
    atomic_write_bytes(path, buf.getvalue())


def load_setup(path: str, config: RelocateRunConfig) -> dict[str, Any]:
    """What ``save_setup`` wrote, with the env rebuilt from ``config``; a corrupt file is refused."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as exc:
        raise ConfigError(f"{path} cannot be read ({type(exc).__name__}: {exc}); pass --overwrite to start over") from None
    try:
        optional = ("drive_phi", "drive_scale", "close_direction", "close_span", "close_dq")  # absent from older setups
        grip = RelocationGrip(**{k: (float(arrays[f"grip.{k}"]) if k in ("phi_scale", "close_span") else arrays[f"grip.{k}"])
                                 for k in _GRIP_FIELDS if k not in optional or f"grip.{k}" in arrays})
        out = {part: {k.split(".", 1)[1]: v for k, v in arrays.items() if k.startswith(part + ".")}
               for part in ("train_plans", "eval_plans", "throw_plans")}
        meta = json.loads(str(arrays["meta"]))
    except KeyError as exc:
        raise ConfigError(f"{path} lacks {exc}; pass --overwrite to start over") from None
    return {"env": RelocationEnv(config.env), "grip": grip, **out, **meta}


@functools.lru_cache(maxsize=16)
def _player(env: RelocationEnv, steps: int, policy_apply):
    """(cached: the runs of one process share the compile) jit: (tasks, policy state, initial
    (qpos, qvel) or None, noise (key, std) or None) → played (``play_tasks``)."""
    def played(tasks, state, initial=None, noise=None):
        policy = None if policy_apply is None else (lambda obs: policy_apply(state[0], state[1], obs))
        return play_tasks(env, tasks, policy, steps, initial=initial, noise=noise)

    return jax.jit(played)


def plan_sequence_step(config: RelocateRunConfig, planner: Planner, queries, key: jax.Array
                       ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Plan one relocation per query (leading N) and re-time them (``config.max_joint_speed``):
    the plan arrays (``ok_plan_arrays`` layout, every query kept) and whether each planned and fits."""
    n = int(np.shape(queries.object_yaw)[0])
    res = plan_batch(planner)(planner.params, queries, jax.random.split(key, n))
    arrays = plan_arrays(res, queries)
    ok = np.asarray(res.status) == STATUS_CODE["ok"]
    if config.max_joint_speed is not None:
        arrays, fits = retime(arrays, config.env.scene.ctrl_dt, config.max_joint_speed, max_steps=config.plan_max_steps)
        ok &= fits
    return arrays, ok


def evaluate_sequences(config: RelocateRunConfig, env: RelocationEnv, grip: RelocationGrip, planner: Planner,
                       sequences: int, policy_apply=None, state: Any = None, length: int = SEQUENCE_LENGTH
                       ) -> dict[str, Any]:
    """Consecutive relocations (paper §7: success against the index in a sequence): ``sequences``
    sequences of ``length`` relocations of the scene's object, each planned from where the
    simulation left the previous one (the object where it lies, the arm where it is, the hand and
    sticks as they are — nothing is re-seated; a failed relocation is replanned from there) to a
    new goal from the task distribution, played without resets and judged like single ones. A
    sequence stops when a plan fails or does not fit, or the object does not rest on the table.
    ``policy_apply``/``state`` as ``evaluate`` (None: the open-loop plans)."""
    dist = TaskDistribution(object=(config.env.object_type, tuple(config.env.object_sizes)))
    key = jax.random.key(config.seed + 20_000)
    queries = sample_queries(jax.random.fold_in(key, 0), sequences, start_state(planner), dist)
    steps = config.plan_max_steps + env.config.settle_steps  # one length for every step: one compile
    player = _player(env, steps, policy_apply)
    alive = np.ones(sequences, bool)
    success = np.zeros((length, sequences), bool)
    active = np.zeros((length, sequences), bool)
    initial = None
    for k in range(length):
        plans, ok = plan_sequence_step(config, planner, queries, jax.random.fold_in(key, 1 + k))
        alive &= ok
        active[k] = alive
        if not alive.any():
            break
        donor = int(np.flatnonzero(alive)[0])  # stopped sequences replay a live plan (not judged)
        plans = {name: np.where(alive.reshape((-1,) + (1,) * (a.ndim - 1)), a, a[donor:donor + 1]) for name, a in plans.items()}
        tasks = make_tasks(env, grip, plans, jax.random.fold_in(key, 100 + k))
        if initial is None:  # the first relocation starts from its plan's first state, as ``evaluate``
            initial = (jax.vmap(env.planned_qpos, in_axes=(None, 0, None))(tasks, jnp.arange(sequences), 0),
                       jax.vmap(env.planned_qvel, in_axes=(None, 0, None))(tasks, jnp.arange(sequences), 0))
        played = player(tasks, state, initial)
        verdict = judge(env, tasks, played)
        success[k] = verdict["success"] & alive
        qpos = np.asarray(played["qpos"])[-1]
        obj = qpos[:, env.object_qadr:env.object_qadr + 7]
        alive &= verdict["resting"]
        w, x, y, z = (obj[:, 3 + i] for i in range(4))
        yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        last = np.asarray(plans["n_steps"]) - 1
        phi = np.asarray(plans["phi"])[np.arange(sequences), last]
        targets = targets_away(jax.random.fold_in(key, 200 + k), jnp.asarray(obj[:, :2], jnp.float32), dist)
        queries = sequence_queries(planner, env.shape, jnp.asarray(obj[:, :2], jnp.float32), jnp.asarray(yaw, jnp.float32),
                                   targets, jnp.asarray(qpos[:, env.arm_qadr], jnp.float32), jnp.asarray(phi, jnp.float32))
        qvel = np.asarray(played["final_qvel"])
        if alive.any():  # stopped sequences carry a live one's state (theirs may have diverged)
            live = int(np.flatnonzero(alive)[0])
            qpos, qvel = np.where(alive[:, None], qpos, qpos[live]), np.where(alive[:, None], qvel, qvel[live])
        initial = (jnp.asarray(qpos), jnp.asarray(qvel))
    streak = np.cumprod(success, axis=0).astype(bool)
    return {"sequences": sequences, "length": length,
            "success_by_index": success.mean(axis=1).round(4).tolist(),
            "all_so_far_by_index": streak.mean(axis=1).round(4).tolist(),
            "active_by_index": active.mean(axis=1).round(4).tolist(),
            "success_share": float(success.mean())}


@functools.lru_cache(maxsize=4)
def relocation_program(env: RelocationEnv, ppo: PPOConfig, lay: distributed.Layout | None = None):
    """(cached per env, PPO config and layout) the trainer, its data-parallel init and epochs on
    ``lay`` (default: this process's layout; one process: the plain jitted trainer) and the
    jitted batched reset."""
    dp = data_parallel(env, ppo, lay or distributed.layout())
    return dp.trainer, dp, jax.jit(jax.vmap(env.reset, in_axes=(0, None, 0, None)))


def simulated_bank(env: RelocationEnv, tasks: Tasks) -> Tasks:
    """``tasks`` with the states of their open-loop play (``with_simulated_states``)."""
    steps = int(np.max(np.asarray(tasks.n_steps)))
    return with_simulated_states(env, tasks, _player(env, steps, None)(tasks, None, None))


def bank_for_call(env: RelocationEnv, config: RelocateRunConfig, tasks: Tasks, call: int, epochs_per_call: int
                  ) -> tuple[Tasks, int, jax.Array]:
    """The training bank for jitted call ``call`` (``epochs_per_call`` epochs each): the
    curriculum's episode length at the call's first epoch and starts redrawn with a key of the
    run's seed and the call. Returns (tasks, episode length in control steps, the draw's key)."""
    length = curriculum(call * epochs_per_call, env.config.episode_steps, config.curriculum_first_epochs,
                        config.curriculum_every, config.curriculum_step, config.curriculum_longest)
    key = jax.random.fold_in(jax.random.key(config.seed), 100 + call)
    return draw_starts(env, with_episode_len(tasks, length), key), length, key


def _carried_share(verdict: dict[str, np.ndarray]) -> float | None:
    judged = verdict["carry_judged"]
    return float(np.mean(verdict["carried"][judged])) if judged.any() else None


def evaluate(env: RelocationEnv, tasks: Tasks, policy_apply=None, state: Any = None,
             distance: float | None = None, replays: int = 1, noise: float = 0.0,
             key: jax.Array | None = None) -> dict[str, Any]:
    """Success on every task of ``policy_apply(normalizer, params, obs)`` with ``state`` =
    (normalizer, params), or of the open-loop plan (None); ``distance``: the success radius,
    default the env's. The per-task entries are the deterministic play's. ``replays`` > 1 plays
    every task again replays − 1 times with Gaussian action noise of std ``noise`` (action
    units; replay r draws from ``fold_in(key, r)``) and adds ``replays``: each replay's success
    rate, carried share and reward per step (the deterministic one first), their means, and each
    task's share of successful replays."""
    steps = int(np.max(np.asarray(tasks.n_steps))) + env.config.settle_steps
    player = _player(env, steps, policy_apply)
    played = player(tasks, state, None)
    verdict = judge(env, tasks, played, distance)
    done = np.asarray(played["done"]) > 0
    first_done = np.where(done.any(axis=0), np.argmax(done, axis=0), -1)
    out = _verdict_record(verdict, tasks, first_done)
    out["_qpos"] = np.asarray(played["qpos"])
    if replays > 1:
        if key is None:
            raise ValueError("evaluate: replays > 1 needs a key")
        verdicts = [verdict] + [judge(env, tasks, player(tasks, state, None, (jax.random.fold_in(key, r), jnp.float32(noise))),
                                      distance) for r in range(1, replays)]
        rates = [float(np.mean(v["success"])) for v in verdicts]
        carried = [_carried_share(v) for v in verdicts]
        rewards = [float(np.mean(v["reward_per_step"])) for v in verdicts]
        out["replays"] = {"count": replays, "noise": noise, "success_rates": rates, "carried_shares": carried,
                          "mean_reward_per_step": rewards, "success_rate_mean": float(np.mean(rates)),
                          "success_rate_std": float(np.std(rates)),
                          "carried_share_mean": None if None in carried else float(np.mean(carried)),
                          "task_success_share": np.mean([v["success"] for v in verdicts], axis=0).round(4).tolist()}
    return out


def replayed(result: dict[str, Any], name: str = "success") -> float | None:
    """An evaluation's ``name`` ("success" or "carried") as the mean over its replays (or of the one play)."""
    if "replays" in result:
        return result["replays"][f"{name}_rate_mean" if name == "success" else "carried_share_mean"]
    return result["success_rate" if name == "success" else "carried_share"]


def _verdict_record(verdict: dict[str, np.ndarray], tasks: Tasks, first_done: np.ndarray) -> dict[str, Any]:
    return {"success": verdict["success"].astype(bool).tolist(), "success_rate": float(np.mean(verdict["success"])),
            "distance_m": np.round(verdict["distance_m"], 4).tolist(), "resting": verdict["resting"].astype(bool).tolist(),
            "reward_per_step": np.round(verdict["reward_per_step"], 4).tolist(),
            "mean_reward_per_step": float(np.mean(verdict["reward_per_step"])),
            "carried": verdict["carried"].astype(bool).tolist(), "carry_judged": verdict["carry_judged"].astype(bool).tolist(),
            "carried_share": _carried_share(verdict),
            "carry_height_m": [None if not np.isfinite(h) else round(float(h), 4) for h in verdict["carry_height_m"]],
            "planned_carry_height_m": [None if not np.isfinite(h) else round(float(h), 4)
                                       for h in verdict["planned_carry_height_m"]],
            "first_done_step": first_done.tolist(), "n_steps": np.asarray(tasks.n_steps).tolist()}


def run_relocate(config: RelocateRunConfig, out_dir: str, results_dir: str, overwrite: bool = False,
                 progress: bool = True, command: str = "", stop_after: int | None = None,
                 make_setup=setup, sequences: int = 20) -> dict[str, Any]:
    """The whole run (see the module docstring); returns the evaluation record. A run folder with
    a checkpoint resumes from it (and reuses its ``setup.npz``); ``stop_after``: stop after that
    many jitted calls of this session; ``make_setup(config, progress)``: the setup (tests pass a
    synthetic one); ``sequences``: consecutive-relocation sequences evaluated (0: none)."""
    if sequences < 0:
        raise ConfigError(f"sequences={sequences} must be ≥ 0")
    config.validate()
    lay = distributed.layout()
    ppo = config.ppo()
    if ppo.num_envs % lay.shards or ppo.minibatch_size % lay.shards:
        raise ConfigError(f"{lay.num_processes} processes ({lay.shards} data shards) do not divide the batch "
                          f"({ppo.num_envs} envs, minibatches of {ppo.minibatch_size}); choose a divisor")
    origin = provenance(command, config.to_dict())
    os.makedirs(out_dir, exist_ok=True)
    cfg_path = os.path.join(out_dir, "config.json")
    if os.path.exists(cfg_path) and not overwrite:
        with open(cfg_path) as f:
            stored = json.load(f)
        try:  # fields added since the run began take the values that reproduce it
            now = json.loads(json.dumps(config.to_dict()))
            same = json.loads(json.dumps(RelocateRunConfig.from_dict(stored).to_dict())) == now
            # the PPO settings the run trained with (the budget is code, not a field: a changed
            # default would otherwise resume silently); fields PPOConfig gained since are not compared
            same = same and all(now["ppo"].get(k) == v for k, v in stored.get("ppo", {}).items())
        except (TypeError, KeyError):
            same = False
        if not same:
            raise ConfigError(f"{out_dir} holds a run with another config; pass --overwrite to start over")
    # Several processes (``mjx-chop --processes N``): the coordinator writes the run folder, the
    # others read it after it (one machine or a shared filesystem); all of them train, the
    # coordinator evaluates and writes the results.
    distributed.barrier("relocate: config read")
    if lay.is_coordinator:
        write_json(config.to_dict(), cfg_path)
    t_start = time.perf_counter()
    setup_path = os.path.join(out_dir, SETUP)
    if lay.is_coordinator:
        if os.path.exists(setup_path) and not overwrite:
            s = load_setup(setup_path, config)
        else:
            s = make_setup(config, progress)
            save_setup(setup_path, s)
    distributed.barrier("relocate: setup written")
    if not lay.is_coordinator:
        s = load_setup(setup_path, config)
        progress = False
    env = s["env"]
    key = jax.random.key(config.seed)
    train_tasks = make_tasks(env, s["grip"], s["train_plans"], jax.random.fold_in(key, 1))
    eval_tasks = make_tasks(env, s["grip"], s["eval_plans"], jax.random.fold_in(key, 2))
    if env.config.simulated_starts > 0:  # every process plays the same bank (deterministic physics)
        t = time.perf_counter()
        train_tasks = simulated_bank(env, train_tasks)
        if progress:
            print(f"simulated start states: {train_tasks.sim_qpos.shape[1]} per training task "
                  f"({time.perf_counter() - t:.0f} s)", flush=True)
    replay_key = jax.random.fold_in(key, 5)  # the same perturbations for the policy and the open loop
    replays = {"replays": config.eval_replays, "noise": config.eval_noise, "key": replay_key}
    t = time.perf_counter()
    open_loop = evaluate(env, eval_tasks, **replays) if lay.is_coordinator else None
    open_loop_s = time.perf_counter() - t
    if progress:
        print(f"open-loop plan on {len(open_loop['success'])} held-out tasks: success {replayed(open_loop):.2f} "
              f"over {config.eval_replays} replays (deterministic {open_loop['success_rate']:.2f}), carried "
              f"{open_loop['carried_share']}, reward/step {open_loop['mean_reward_per_step']:.4f} ({time.perf_counter() - t:.0f} s)", flush=True)
    tr, dp, reset_all = relocation_program(env, ppo, lay)
    ts = dp.init(jax.random.fold_in(key, 3), train_tasks)
    history: list[dict] = []
    selection: list[dict] = []  # the policy-selection evaluations on the training tasks
    ckpt = os.path.join(out_dir, CHECKPOINT)
    policy_path = os.path.join(out_dir, POLICY)
    done_calls = 0
    arm_selection: dict[str, Any] | None = None  # the after-training choice (``select_arm_off``), once made
    if os.path.exists(ckpt) and not overwrite:  # written by any layout: the state on disk is global
        host, extra = load_state(ckpt, ts)
        ts = dp.from_host(host)
        history, done_calls = extra["history"], int(extra["calls"])
        selection = extra.get("selection", [])
        arm_selection = extra.get("arm_selection")
        if progress:
            print(f"resumed from {ckpt} after {done_calls} calls (epoch {int(host.epoch)})", flush=True)
    n_calls = ppo.num_epochs // ppo.epochs_per_call
    select_bank = (make_tasks(env, s["grip"], s["train_plans"], jax.random.fold_in(key, 1))
                   if config.select_every_calls and lay.is_coordinator else None)

    def select(epoch: int, host_state) -> None:
        """Evaluate the policy at each of ``selection_gains`` on the training tasks; keep the best
        (``policy.msgpack``, with its gain applied) if it is the best so far."""
        rows = []
        for gain in config.selection_gains:  # one compile: the gain changes parameters, not the program
            params = with_mean_gain(host_state.params, gain)
            r = evaluate(env, select_bank, tr.policy_mean, (host_state.normalizer, params))
            rows.append({"epoch": epoch, "gain": gain, "success": r["success_rate"], "reward_per_step": r["mean_reward_per_step"],
                         "carried_share": r["carried_share"], "_params": params, "_per_task": r["reward_per_step"]})
        best = max(rows, key=selection_score)  # ties: the first gain listed
        row = {k: v for k, v in best.items() if not k.startswith("_")}
        if len(rows) > 1:
            row["by_gain"] = [{k: q[k] for k in ("gain", "success", "reward_per_step", "carried_share")} for q in rows]
        if config.task_sampling_temperature is not None:
            row["task_reward_per_step"] = best["_per_task"]
        if not selection or selection_score(row) > max(map(selection_score, selection)):
            save_policy(policy_path, host_state.normalizer, best["_params"])
        selection.append(row)
        if progress:
            gains = "" if len(rows) < 2 else " (" + ", ".join(f"gain {q['gain']:g}: {q['success']:.2f}" for q in rows) + ")"
            print(f"policy at epoch {epoch} on the {select_bank.n_tasks} training tasks: success {row['success']:.2f}, "
                  f"reward/step {row['reward_per_step']:.4f}{gains}", flush=True)

    if select_bank is not None and done_calls == 0:
        select(0, dp.to_host(ts))
    t_train = time.perf_counter() - (history[-1]["wall_s"] if history else 0.0)
    for call in range(done_calls, n_calls):
        if stop_after is not None and call - done_calls >= stop_after:
            return {"stopped_after_calls": call}
        if config.task_sampling_temperature is not None:
            train_tasks = dataclasses.replace(train_tasks, task_logits=task_logits(selection[-1], config.task_sampling_temperature))
        train_tasks, length, _ = bank_for_call(env, config, train_tasks, call, ppo.epochs_per_call)
        first = reset_all(jax.random.split(jax.random.fold_in(key, 200 + call), env.n_maneuvers), train_tasks,
                          jnp.arange(env.n_maneuvers), None)
        ts = ts.replace(first_states=dp.replicate(first))
        ts, metrics = dp.run_epochs(ts, train_tasks)
        metrics = distributed.to_host(metrics)
        wall = time.perf_counter() - t_train
        steps = int(metrics["env_steps"][-1])
        row = {"epoch": (call + 1) * ppo.epochs_per_call, "env_steps": steps, "wall_s": wall, "episode_len": length,
               "reward_per_step": float(np.mean(metrics["reward"])), "lost_per_step": float(np.mean(metrics["lost"])),
               "policy_mean_sq": float(np.mean(metrics["mean_sq"]))}
        history.append(row)
        host = dp.to_host(ts)  # every process takes part in the gather
        if select_bank is not None and ((call + 1) % config.select_every_calls == 0 or call + 1 == n_calls):
            select(row["epoch"], host)
        if lay.is_coordinator:
            save_state(ckpt, host, {"history": history, "calls": call + 1, "selection": selection})
        distributed.barrier("relocate: checkpoint written")
        if progress:
            eta = wall / (call + 1) * (n_calls - call - 1)
            print(f"epoch {row['epoch']:4d}/{ppo.num_epochs}  {steps / wall:,.0f} samples/s  episode {length}  "
                  f"reward/step {row['reward_per_step']:.4f}  lost/step {row['lost_per_step']:.4f}  ETA {eta:.0f} s", flush=True)
    train_s = time.perf_counter() - t_train
    ts = dp.to_host(ts)
    if not lay.is_coordinator:
        return {"process": lay.process_id, "train_wall_s": train_s}

    t_eval = time.perf_counter()
    final_state = (ts.normalizer, ts.params)
    final: dict[str, Any] = {}
    if selection:
        save_policy(os.path.join(out_dir, FINAL_POLICY), ts.normalizer, ts.params)
        state = load_policy(policy_path, env, tr)
        if config.select_arm_off and env.arm_actions:
            if arm_selection is None:
                arm_selection = choose_arm_off(env, tr, select_bank, state)
                # the choice first, then the policy: a rerun after a kill between the two zeroes again (idempotent)
                save_state(ckpt, ts, {"history": history, "calls": n_calls, "selection": selection,
                                      "arm_selection": arm_selection})
                if progress:
                    print(f"kept policy on the {select_bank.n_tasks} training tasks: success "
                          f"{arm_selection['as_trained']['success']:.2f} as trained, "
                          f"{arm_selection['arm_off']['success']:.2f} with its arm actions off: "
                          f"{'arm actions off' if arm_selection['arm_off_kept'] else 'as trained'}", flush=True)
            if arm_selection["arm_off_kept"]:
                state = (state[0], with_mean_gain(state[1], 0.0, env.action_channels["arm"]))
                save_policy(policy_path, *state)
        final = evaluate(env, eval_tasks, tr.policy_mean, final_state, **replays)
    else:
        save_policy(policy_path, ts.normalizer, ts.params)
        state = final_state
    trained = evaluate(env, eval_tasks, tr.policy_mean, state, **replays)
    selected = max(selection, key=selection_score) if selection else None
    if not len(s["throw_plans"].get("n_steps", ())) and config.throw_tasks:  # a setup from before throws existed
        s["throw_plans"] = plan_throws(config, grip_planner(config, env, s["grip"]))
        save_setup(setup_path, s)
    throws: dict[str, Any] = {}
    if len(s["throw_plans"].get("n_steps", ())):
        throw_tasks = make_tasks(env, s["grip"], s["throw_plans"], jax.random.fold_in(key, 4))
        throws = {"policy": evaluate(env, throw_tasks, tr.policy_mean, state, THROW_SUCCESS_DISTANCE, **replays),
                  "open_loop": evaluate(env, throw_tasks, None, None, THROW_SUCCESS_DISTANCE, **replays)}
    consecutive: dict[str, Any] = {}
    if sequences:
        t_seq = time.perf_counter()
        planner = grip_planner(config, env, s["grip"], config.sequence_retreat)
        consecutive = {"policy": evaluate_sequences(config, env, s["grip"], planner, sequences, tr.policy_mean, state),
                       "open_loop": evaluate_sequences(config, env, s["grip"], planner, sequences)}
        consecutive["wall_s"] = time.perf_counter() - t_seq
        if progress:
            print("consecutive relocations, success by index (policy / open loop): "
                  + " ".join(f"{a:.2f}/{b:.2f}" for a, b in zip(consecutive["policy"]["success_by_index"],
                                                                  consecutive["open_loop"]["success_by_index"])), flush=True)
    # shares: the mean over the evaluation's replays (``eval_replays``); *_deterministic: the noise-free play's
    record = {"tasks": len(trained["success"]), "policy_success": replayed(trained),
              "open_loop_success": replayed(open_loop),
              "policy_success_deterministic": trained["success_rate"], "open_loop_success_deterministic": open_loop["success_rate"],
              "eval_replays": config.eval_replays, "eval_noise": config.eval_noise,
              "policy_carried_share": replayed(trained, "carried"), "open_loop_carried_share": replayed(open_loop, "carried"),
              "selected_epoch": selected["epoch"] if selected else ppo.num_epochs,
              "selected_gain": selected.get("gain", 1.0) if selected else 1.0,
              "arm_selection": arm_selection,
              "final_policy_success": replayed(final or trained),
              "final_policy_carried_share": replayed(final or trained, "carried"),
              "selection": selection,
              "throw_success": replayed(throws["policy"]) if throws else None,
              "throw_open_loop_success": replayed(throws["open_loop"]) if throws else None,
              "throw_tasks": len(throws["policy"]["success"]) if throws else 0,
              "throws": {k: {kk: vv for kk, vv in v.items() if not kk.startswith("_")} for k, v in throws.items()},
              "consecutive": consecutive,
              "policy": {k: v for k, v in trained.items() if not k.startswith("_")},
              "open_loop": {k: v for k, v in open_loop.items() if not k.startswith("_")},
              "samples_per_s": history[-1]["env_steps"] / train_s if history else 0.0, "train_wall_s": train_s,
              # setup + open-loop evaluation + training (summed over sessions) + final evaluation
              "total_wall_s": sum(s["timings_s"].values()) + open_loop_s + train_s + time.perf_counter() - t_eval,
              "session_wall_s": time.perf_counter() - t_start, "setup": {k: s[k] for k in ("timings_s", "planned_share", "status_counts", "opening", "grip_choice") if k in s},
              "history": history, "provenance": origin}
    os.makedirs(results_dir, exist_ok=True)
    write_json(record, os.path.join(results_dir, "eval.json"))
    plot_history(history, open_loop["mean_reward_per_step"], os.path.join(results_dir, "learning_curve.png"),
                 f"relocation, {config.style}, budget {config.budget}, seed {config.seed}", selection)
    render_task(env, trained["_qpos"][:, 0], os.path.join(results_dir, "rollout.gif"))
    return record


def task_logits(row: dict, temperature: float) -> jax.Array:
    """Task importance sampling's logits (N,) from a selection row's per-task reward per step r:
    −(r − min r)/τ, so P(task) ∝ exp(−r/τ)."""
    r = np.asarray(row["task_reward_per_step"], np.float64)
    return jnp.asarray(-(r - r.min()) / temperature, jnp.float32)


MEAN_LAYER = "Dense_0"  # the policy network's mean head (brax's policy MLP + its Dense output layer)


def with_mean_gain(params: Any, gain: float, channels: np.ndarray | None = None) -> Any:
    """``params`` (PPONetworkParams) with the policy's mean layer (kernel and bias) × ``gain``: the
    pre-squash mean x becomes gain·x, so the residual action m·x/(1+|x|) (m = ``mean_clip``)
    scales by ``gain`` where |x| ≪ 1 (gain 0: exactly zero); the exploration σ and the value net
    are unchanged. ``channels``: a boolean mask (action_size,) of the outputs scaled (None: all)."""
    if gain == 1.0:
        return params
    found = []

    def scale(path, leaf):
        hit = any(getattr(k, "key", None) == MEAN_LAYER for k in path)
        found.append(hit)
        if not hit:
            return leaf
        factor = jnp.asarray(gain, leaf.dtype) if channels is None else jnp.where(jnp.asarray(channels), gain, 1.0).astype(leaf.dtype)
        return leaf * factor  # the last axis of the kernel and the bias is the action's

    policy = jax.tree_util.tree_map_with_path(scale, params.policy)
    if not any(found):
        raise ValueError(f"the policy has no layer named {MEAN_LAYER!r} to scale")
    return params.replace(policy=policy)


def choose_arm_off(env: RelocationEnv, tr, bank: Tasks, state: tuple[Any, Any]) -> dict[str, Any]:
    """The kept policy ``state`` = (normalizer, params) played on ``bank`` (the training tasks,
    deterministic, as policy selection plays them) as trained and with its arm actions off
    (``with_mean_gain`` 0 on the arm's outputs); ``arm_off_kept`` when that scores higher by
    ``selection_score`` (ties: as trained)."""
    rows = {}
    for name, params in (("as_trained", state[1]), ("arm_off", with_mean_gain(state[1], 0.0, env.action_channels["arm"]))):
        r = evaluate(env, bank, tr.policy_mean, (state[0], params))
        rows[name] = {"success": r["success_rate"], "reward_per_step": r["mean_reward_per_step"], "carried_share": r["carried_share"]}
    return rows | {"arm_off_kept": selection_score(rows["arm_off"]) > selection_score(rows["as_trained"])}


def selection_score(row: dict) -> tuple[float, float]:
    """What policy selection ranks an evaluation by: relocations, then reward per step."""
    return row["success"], row["reward_per_step"]


POLICY = "policy.msgpack"  # the selected policy (``RelocateRunConfig.select_every_calls``), or the last
FINAL_POLICY = "final_policy.msgpack"  # the last policy, where one was selected


def save_policy(path: str, normalizer: Any, params: Any) -> None:
    """The policy (observation statistics and network parameters) as msgpack (never pickle)."""
    from flax import serialization

    state = {"normalizer": jax.tree.map(np.asarray, normalizer), "params": jax.tree.map(np.asarray, params)}
    atomic_write_bytes(path, serialization.msgpack_serialize(serialization.to_state_dict(state)))


def load_policy(path: str, env: RelocationEnv, tr) -> tuple[Any, Any]:
    """(normalizer, params) as ``save_policy`` wrote them for trainer ``tr``'s networks; a file
    of another shape is refused."""
    from brax.training.acme import running_statistics, specs
    from flax import serialization

    from brax.training.agents.ppo.losses import PPONetworkParams

    template = {"normalizer": running_statistics.init_state(specs.Array((env.observation_size,), jnp.float32)),
                "params": {"policy": tr.network.policy_network.init(jax.random.key(0)),
                           "value": tr.network.value_network.init(jax.random.key(0))}}
    with open(path, "rb") as f:
        try:
            state = serialization.msgpack_restore(f.read())
            normalizer = serialization.from_state_dict(template["normalizer"], state["normalizer"])
            policy = serialization.from_state_dict(template["params"]["policy"], state["params"]["policy"])
            value = serialization.from_state_dict(template["params"]["value"], state["params"]["value"])
        except Exception as exc:
            raise ConfigError(f"{path} does not hold this run's policy ({type(exc).__name__}: {exc})") from None
    return normalizer, PPONetworkParams(policy=policy, value=value)


def play(run_dir: str, out: str | None = None, task: int = 0) -> dict[str, Any]:
    """Reload a finished run's policy, play held-out task ``task`` and render it (GIF)."""

    cfg_path, policy_path = os.path.join(run_dir, "config.json"), os.path.join(run_dir, POLICY)
    for path in (cfg_path, policy_path, os.path.join(run_dir, SETUP)):
        if not os.path.exists(path):
            raise ConfigError(f"{path} does not exist: {run_dir!r} is not a finished relocation run")
    with open(cfg_path) as f:
        config = RelocateRunConfig.from_dict(json.load(f))
    s = load_setup(os.path.join(run_dir, SETUP), config)
    env = s["env"]
    tasks = make_tasks(env, s["grip"], s["eval_plans"], jax.random.fold_in(jax.random.key(config.seed), 2))
    if not 0 <= task < tasks.n_tasks:
        raise ConfigError(f"task={task} is out of range; allowed: 0 … {tasks.n_tasks - 1}")
    tr = relocation_program(env, config.ppo())[0]
    normalizer, params = load_policy(policy_path, env, tr)
    result = evaluate(env, tasks, _apply_policy(tr), (normalizer, params.policy))
    path = render_task(env, result["_qpos"][:, task], out or os.path.join(run_dir, f"play_task{task}.gif"))
    return {"gif": path, "success": result["success"][task], "distance_m": result["distance_m"][task]}


_APPLY: dict[int, tuple[Any, Any]] = {}


def _apply_policy(tr):
    """policy mean from (normalizer, policy parameters) — what ``play`` reloads (no value net);
    one function per trainer, so its evaluations share a compile."""
    if id(tr) not in _APPLY:
        def apply(normalizer, policy_params, obs):
            return tr.network.policy_network.apply(normalizer, policy_params, obs)[0]

        _APPLY[id(tr)] = (tr, apply)  # the trainer is kept: its id stays its own
    return _APPLY[id(tr)][1]


def plot_history(history: list[dict], open_loop_reward: float, path: str, title: str,
                 selection: list[dict] | None = None) -> str:
    """Training reward per step and the curriculum's episode length against env steps; with
    ``selection``, the policy's success on the training tasks (right axis)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mjx_chop.io import save_figure

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    steps = [r["env_steps"] / 1e6 for r in history]
    ax[0].plot(steps, [r["reward_per_step"] for r in history], "o-", label="training reward per step")
    ax[0].set_xlabel("env steps (M)")
    ax[0].legend(loc="upper left")
    if selection and history:
        per_epoch = history[-1]["env_steps"] / history[-1]["epoch"] / 1e6
        right = ax[0].twinx()
        right.plot([q["epoch"] * per_epoch for q in selection], [q["success"] for q in selection], "s--", color="C3",
                   label="success, training tasks (policy selection)")
        right.set_ylim(0, 1)
        right.legend(loc="lower right")
    ax[1].plot(steps, [r["episode_len"] for r in history], "o-")
    ax[1].set_xlabel("env steps (M)")
    ax[1].set_ylabel("curriculum episode length (steps)")
    fig.suptitle(f"{title}; open-loop plan reward/step {open_loop_reward:.3f} (held-out)")
    fig.tight_layout()
    return save_figure(fig, path)


def render_task(env: RelocationEnv, qpos: np.ndarray, path: str, every: int = 4) -> str:
    """A GIF of one played task (qpos (T, nq)), 25 fps."""
    import mujoco

    from mjx_chop.io import save_gif

    m = env.mj_model
    d = mujoco.MjData(m)
    frames = []
    with mujoco.Renderer(m, 240, 320) as r:
        cam = mujoco.MjvCamera()
        cam.lookat[:] = [0.05, 0.03, 0.1]
        cam.distance, cam.azimuth, cam.elevation = 0.6, 150.0, -25.0
        for k in range(0, len(qpos), every):
            d.qpos[:] = qpos[k]
            mujoco.mj_forward(m, d)
            r.update_scene(d, cam)
            frames.append(r.render())
    return save_gif(path, frames, 0.01 * every)
