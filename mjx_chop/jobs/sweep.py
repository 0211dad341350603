"""Contact-parameter sweeps trained as one compiled program (paper §7.5).

``mjx-chop sweep --param solimp --values '[[0.85,0.9,0.001],[0.9,0.95,0.001]]' --seeds 0,1``:
K settings × S seeds = G groups. Each group has its own policy, its own envs and its own physics
(a ``PhysicsParams`` per group; the envs of one batch are grouped by setting), and all G train
together: ``jax.vmap`` of the trainer over groups, so one compile serves the whole sweep, on the
native backend (per-simulation model fields) and on MJX (vmapped model fields) alike.

Run directory: ``config.json`` (refuses a resume with another config), ``checkpoint.npz`` (the
whole batched train state and the curves so far, written atomically after every call; a killed
sweep resumes from it to the same result), and the results: ``sweep.json``, ``sweep.png``
(every setting's curve, mean and min–max over seeds), ``sweep.md`` (final scores table).

Penetration per setting: the deepest finger–stick contact (m) over the final deterministic
rollouts of every maneuver (``mj_forward`` on the recorded states; stick–stick contacts excluded).
"""
from __future__ import annotations

import dataclasses
import io
import json
import os
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_chop import distributed
from mjx_chop.control.ppo import EARLIER_CPU_PASSES, PPOConfig, budget as ppo_budget, make_train
from mjx_chop.control.tracking import TrackingConfig, TrackingEnv, maneuver_scene
from mjx_chop.errors import ConfigError, unknown
from mjx_chop.jobs.grips import HAND_REFERENCES, default_grip
from mjx_chop.io import atomic_write_bytes, atomic_write_text, provenance, write_json
from mjx_chop.jobs.checkpoint import load_state, save_state
from mjx_chop.control.relocation import RelocationEnv, Tasks, judge, make_tasks, play_tasks
from mjx_chop.jobs.relocate import (SETUP, RelocateRunConfig, bank_for_call, load_setup, save_setup,
                                    setup as relocation_setup, simulated_bank)
from mjx_chop.scene.builder import STICK_NAMES
from mjx_chop.sim.params import PhysicsParams, default_params, make_params

# Sweepable parameters: how one value is checked and written into the contact pairs / options.
# The relocation sweeps' groups train the default relocation run, except where the run's own
# scoring would duplicate the sweep's: the sweep scores its groups with its own deterministic
# play, so the run's replays are one, and selects no policy (no selection calls), so the
# selection's gains are the trained policy's alone.
SWEEP_RUN_PINNED = {"select_every_calls": 0, "eval_replays": 1, "selection_gains": (1.0,)}
PARAM_WIDTH = {"solimp": 3, "impratio": 1, "friction": 1, "solref": 2, "noslip": 1}
PAPER_VALUES: dict[str, list] = {
    "solimp": [[0.85, 0.9, 0.001], [0.9, 0.95, 0.001], [0.95, 0.99, 0.001], [0.99, 0.999, 0.001]],
    "impratio": [0.5, 1.0, 2.0, 5.0, 10.0],
}
TASKS = ("grip", "relocate")
CHECKPOINT = "checkpoint.npz"


def parse_values(param: str, values: Any) -> list:
    """Validated sweep values: a non-empty list, each of the parameter's width, in MuJoCo's range.
    solimp: (d0, dwidth, width) with d0, dwidth ∈ [0.0001, 0.9999], width > 0 m; impratio > 0;
    friction (sliding, both tangential directions) ≥ 0; solref (timeconst > 0 s, dampratio > 0);
    noslip: iterations, integer ≥ 0 (native backend only)."""
    if param not in PARAM_WIDTH:
        raise unknown("sweep parameter", param, tuple(PARAM_WIDTH))
    if isinstance(values, str):
        try:
            values = json.loads(values)
        except json.JSONDecodeError as e:
            raise ConfigError(f"values {values!r} are not JSON ({e.msg}); allowed: a JSON list, e.g. "
                              "'[0.5, 1, 2]' or '[[0.9, 0.95, 0.001], [0.95, 0.99, 0.001]]'") from None
    if not isinstance(values, (list, tuple)) or not values:
        raise ConfigError(f"values {values!r}: allowed: a non-empty list of {param} settings")
    width = PARAM_WIDTH[param]
    out = []
    for v in values:
        row = np.atleast_1d(np.asarray(v, dtype=object))
        if row.ndim != 1 or len(row) != width or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                         for x in row):
            raise ConfigError(f"{param} value {v!r} is ragged or malformed; allowed: {width} number(s) per value")
        row = np.asarray(row, float)
        if param == "solimp" and not (np.all((row[:2] >= 1e-4) & (row[:2] <= 0.9999)) and row[2] > 0):
            raise ConfigError(f"solimp value {v!r} is out of range; allowed: d0, dwidth in [0.0001, 0.9999], width > 0")
        if param == "impratio" and not row[0] > 0:
            raise ConfigError(f"impratio value {v!r} is out of range; allowed: > 0")
        if param == "friction" and not row[0] >= 0:
            raise ConfigError(f"friction value {v!r} is out of range; allowed: ≥ 0")
        if param == "solref" and not np.all(row > 0):
            raise ConfigError(f"solref value {v!r} is out of range; allowed: timeconst > 0, dampratio > 0")
        if param == "noslip" and not (row[0] >= 0 and float(row[0]).is_integer()):
            raise ConfigError(f"noslip value {v!r} is out of range; allowed: an integer ≥ 0")
        out.append(row.tolist() if width > 1 else float(row[0]))
    if len({json.dumps(v) for v in out}) != len(out):
        raise ConfigError(f"values {values!r} repeat a setting; allowed: distinct settings")
    return out


def setting_params(model: mujoco.MjModel, impl: str, param: str, value: Any) -> PhysicsParams:
    """One setting as ``PhysicsParams`` (every contact pair gets the value)."""
    base = jax.tree.map(np.asarray, default_params(model))
    if param == "solimp":
        solimp = base.pair_solimp.copy()
        solimp[:, :3] = value
        return make_params(model, impl, pair_solimp=solimp)
    if param == "solref":
        return make_params(model, impl, pair_solref=np.broadcast_to(np.asarray(value), base.pair_solref.shape))
    if param == "friction":
        friction = base.pair_friction.copy()
        friction[:, :2] = value
        return make_params(model, impl, pair_friction=friction)
    if param == "impratio":
        return make_params(model, impl, impratio=value)
    return make_params(model, impl, noslip_iterations=int(value))


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """A sweep: ``param`` over ``values`` × ``seeds`` on ``task``. ``envs_per_group`` envs train
    each group (cpu default 32, so the default 8 groups fill the cpu budget's batch of 256);
    the other PPO settings are the budget's, with the σ schedule over the group's own samples."""

    param: str
    values: tuple
    task: str = "grip"
    seeds: tuple[int, ...] = (0, 1)
    budget: str = "cpu"
    style: str = "standard"
    impl: str | None = None
    envs_per_group: int | None = None
    num_epochs: int | None = None
    epochs_per_call: int | None = None  # epochs per jitted call = per checkpoint (default: the budget's)
    episode_steps: int = 100  # control steps per maneuver episode (the grip task's 1 s)
    hidden: tuple[int, ...] | None = None  # network widths (default: the budget's)
    hand_reference: str = "physical"  # the grip's q̃_hand (jobs.grips.HAND_REFERENCES)
    # task "relocate": the relocation run whose setup (grip, drive, planned tasks), scene,
    # curriculum and PPO settings every group shares (None: ``RelocateRunConfig`` with this
    # sweep's style and budget); its seed seeds the setup, the sweep's seeds the policies.
    relocate: RelocateRunConfig | None = None

    def validate(self) -> None:
        if self.hand_reference not in HAND_REFERENCES:
            raise unknown("hand_reference", self.hand_reference, HAND_REFERENCES)
        if self.task not in TASKS:
            raise unknown("sweep task", self.task, TASKS)
        if self.task == "relocate":
            self.relocation().validate()
        parse_values(self.param, list(self.values))
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"seeds {self.seeds!r}: allowed: a non-empty list of distinct integers")
        if self.envs_per_group is not None and self.envs_per_group < 1:
            raise ConfigError(f"envs_per_group={self.envs_per_group} must be ≥ 1")

    @property
    def n_groups(self) -> int:
        return len(self.values) * len(self.seeds)

    def relocation(self) -> RelocateRunConfig:
        """The relocation run of task "relocate" (this sweep's impl on its scene). By default
        the default run without its own scoring and selection (``SWEEP_RUN_PINNED``)."""
        if self.relocate is None:
            rc = RelocateRunConfig(style=self.style, budget=self.budget, **SWEEP_RUN_PINNED)
        else:
            rc = self.relocate
        return rc if self.impl is None else dataclasses.replace(rc, env=dataclasses.replace(rc.env, impl=self.impl))

    def ppo(self) -> PPOConfig:
        """Each group's PPO settings: the budget's (relocate: the relocation run's) with
        ``envs_per_group`` envs, minibatches of at most 256 and ``EARLIER_CPU_PASSES`` passes per
        epoch at the cpu budget, and σ decayed over the group's own samples."""
        base = ppo_budget(self.budget) if self.task == "grip" else self.relocation().ppo()
        envs = self.envs_per_group or (32 if self.budget == "cpu" else base.num_envs)
        epochs = self.num_epochs or base.num_epochs
        samples = envs * base.unroll_length
        minibatch = min(base.minibatch_size, 256 if self.budget == "cpu" else base.minibatch_size, samples)
        while samples % minibatch:
            minibatch //= 2
        per_call = self.epochs_per_call or base.epochs_per_call
        while epochs % per_call:
            per_call -= 1
        decay = base.sigma_decay_steps if self.budget == "paper" else float(samples * epochs)
        passes = EARLIER_CPU_PASSES if self.budget == "cpu" else base.updates_per_epoch
        return dataclasses.replace(base, num_envs=envs, num_epochs=epochs, minibatch_size=minibatch,
                                   updates_per_epoch=passes, epochs_per_call=per_call, sigma_decay_steps=decay,
                                   hidden=self.hidden or base.hidden)

    def tracking(self) -> TrackingConfig:
        impl = self.impl
        noslip = 0 if (impl or "") == "jax" else maneuver_scene().noslip_iterations
        return TrackingConfig(scene=maneuver_scene(noslip), impl=impl, episode_steps=self.episode_steps)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["values"], d["seeds"] = [list(v) if isinstance(v, tuple) else v for v in self.values], list(self.seeds)
        d["relocate"] = self.relocation().to_dict() if self.task == "relocate" else None
        return d


# ------------------------------------------------------------------ the program
class SweepProgram:
    """Host-side: the env, the task data, the stacked physics of the G groups and the jitted
    vmapped trainer functions (compiled once per sweep).

    Task "grip": the data is the style's grip (``self.grip``), fixed. Task "relocate": the data
    is the relocation run's training bank, built from its setup by ``attach`` (``self.grip`` is
    then that bank); before every call ``prepare`` sets the curriculum's episode length, redraws
    the bank's starts and resets each group's start states under the group's own physics. The
    bank's simulated start states (``RelocationConfig.simulated_starts``) are the open-loop play
    under the scene's own physics, shared by every group."""

    def __init__(self, config: SweepConfig, layout: distributed.Layout | None = None):
        """``layout`` (default: this process's): with several processes or devices the G groups
        are split over them (each steps and trains its own groups; G must be a multiple of the
        shard count) and the program's arrays are global (task "grip" only)."""
        config.validate()
        self.config = config
        lay = self.layout = layout or distributed.layout()
        if config.n_groups % lay.shards:
            raise ConfigError(f"{config.n_groups} groups (values × seeds) cannot be split over {lay.shards} data "
                              f"shards ({lay.num_processes} processes); choose a process count that divides it")
        if config.task == "relocate" and lay.shards > 1:
            raise ConfigError(f"a relocation sweep runs in one process ({lay.num_processes} processes given); "
                              "drop --processes")
        self.values = parse_values(config.param, list(config.values))
        if config.task == "grip":
            self.env = TrackingEnv(config.tracking())
            self.grip: Any = default_grip(self.env, config.style, config.hand_reference)
        else:
            self.env = RelocationEnv(config.relocation().env)
            self.grip = None  # the training bank, set by attach
            self.eval_tasks: Tasks | None = None
        self.ppo = config.ppo()
        self.trainer = make_train(self.env, self.ppo)
        per_value = [setting_params(self.env.mj_model, self.env.impl, config.param, v) for v in self.values]
        groups = [per_value[k] for k in range(len(self.values)) for _ in config.seeds]  # value-major
        self.physics = jax.tree.map(lambda *a: jnp.stack(a), *groups)
        self.keys = jnp.stack([jax.random.key(s) for _ in self.values for s in config.seeds])
        tr = self.trainer
        self.traces = 0  # traces of the training program = its compiles (one per sweep)
        v_init = jax.vmap(tr.init, in_axes=(0, None, 0))
        v_run = jax.vmap(tr.run_epochs, in_axes=(0, None, 0))
        v_eval = jax.vmap(tr.evaluate, in_axes=(0, 0, None, 0))
        if lay.shards > 1:  # groups split over the mesh: shard i vmaps over its G / shards groups
            from jax.sharding import PartitionSpec as P

            g, r = P(distributed.DATA_AXIS), P()

            def over_groups(fn, in_specs, out_specs):
                return jax.shard_map(fn, mesh=lay.mesh, in_specs=in_specs, out_specs=out_specs, check_vma=False)

            v_init = over_groups(v_init, (g, r, g), g)
            v_run = over_groups(v_run, (g, r, g), (g, g))
            v_eval = over_groups(v_eval, (g, g, r, g), g)
            self.physics = distributed.sharded(distributed.to_host(self.physics), lay)
            self.keys = distributed.sharded(distributed.to_host(self.keys), lay)
            self.grip = distributed.replicated(distributed.to_host(self.grip), lay)

        def run_epochs(state, grip, physics):
            self.traces += 1
            return v_run(state, grip, physics)

        self.init = jax.jit(v_init)
        self.run_epochs = jax.jit(run_epochs)
        self.evaluate = jax.jit(v_eval)
        if config.task == "relocate":
            starts = jnp.arange(self.env.n_maneuvers)
            one_group = jax.vmap(self.env.reset, in_axes=(0, None, 0, None))  # (starts' keys, bank, starts, physics)
            self._reset_groups = jax.jit(jax.vmap(one_group, in_axes=(0, None, None, 0)))
            self._starts = starts
            self._players: dict[int, tuple] = {}

    # ------------------------------------------------------------------ task "relocate"
    def attach(self, setup: dict[str, Any]) -> None:
        """Build the training bank and the held-out tasks from a relocation setup
        (``jobs.relocate.setup`` / ``load_setup``)."""
        rc = self.config.relocation()
        key = jax.random.key(rc.seed)
        bank = make_tasks(self.env, setup["grip"], setup["train_plans"], jax.random.fold_in(key, 1))
        if self.env.config.simulated_starts > 0:
            bank = simulated_bank(self.env, bank)
        self.grip = bank
        self.eval_tasks = make_tasks(self.env, setup["grip"], setup["eval_plans"], jax.random.fold_in(key, 2))

    def prepare(self, state: Any, call: int) -> Any:
        """The train state and data for jitted call ``call`` (task "grip": unchanged)."""
        if self.config.task == "grip":
            return state
        self.grip, _, key = bank_for_call(self.env, self.config.relocation(), self.grip, call, self.ppo.epochs_per_call)
        keys = jax.random.split(jax.random.fold_in(key, 1), (self.config.n_groups, self.env.n_maneuvers))
        first = self._reset_groups(keys, self.grip, self._starts, self.physics)
        return state.replace(first_states=first)

    def episode_len(self) -> int:
        return int(self.grip.episode_len) if self.config.task == "relocate" else self.config.episode_steps

    def evaluate_relocation(self, state: Any | None) -> dict[str, np.ndarray]:
        """Every held-out task played from t = 0 by each group's deterministic policy (or, with
        ``state`` None, open loop) under the group's physics, judged by the success rule:
        ``success`` (G, N), ``reward_per_step`` (G, N) and ``qpos`` (G, T, N, nq)."""
        env, tasks = self.env, self.eval_tasks
        steps = int(np.max(np.asarray(tasks.n_steps))) + env.config.settle_steps
        tr = self.trainer
        if steps not in self._players:  # one compile each (policy, open loop) per rollout length

            def policy(normalizer, params, tasks, phys):
                return play_tasks(env, tasks, lambda obs: tr.policy_mean(normalizer, params, obs), steps, phys)

            self._players[steps] = (jax.jit(jax.vmap(policy, in_axes=(0, 0, None, 0))),
                                    jax.jit(jax.vmap(lambda tasks, phys: play_tasks(env, tasks, None, steps, phys),
                                                     in_axes=(None, 0))))
        with_policy, open_loop = self._players[steps]
        if state is None:
            played = open_loop(tasks, self.physics)
        else:
            played = with_policy(state.normalizer, state.params, tasks, self.physics)
        played = jax.tree.map(np.asarray, played)
        verdicts = [judge(env, tasks, jax.tree.map(lambda a: a[g], played)) for g in range(self.config.n_groups)]
        return {"success": np.stack([v["success"] for v in verdicts]),
                "reward_per_step": np.stack([v["reward_per_step"] for v in verdicts]), "qpos": played["qpos"]}

    def place(self, host_state: Any) -> Any:
        """A state of all groups held on the host (a checkpoint of any layout) on this layout."""
        if self.layout.shards == 1:
            return host_state
        return distributed.sharded(host_state, self.layout)

    def group_of(self, g: int) -> tuple[int, int]:
        """(value index, seed index) of group g."""
        return divmod(g, len(self.config.seeds))


def _penetration(model: mujoco.MjModel, qpos: np.ndarray) -> float:
    """Deepest finger–stick penetration (m, ≥ 0) over the states ``qpos`` (..., nq)."""
    sticks = {model.body(n).id for n in STICK_NAMES}
    d = mujoco.MjData(model)
    deepest = 0.0
    for q in np.asarray(qpos).reshape(-1, model.nq):
        if not np.all(np.isfinite(q)):
            continue
        d.qpos[:] = q
        mujoco.mj_forward(model, d)
        for c in d.contact[: d.ncon]:
            b1, b2 = model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2]
            if (b1 in sticks) != (b2 in sticks):
                deepest = max(deepest, -float(c.dist))
    return deepest


def measure_throughput(prog: SweepProgram, state: Any) -> dict:
    """One call of the sweep program vs the same groups trained one after another (one call
    each, one compile shared), same samples, post-compile, same process; and the envs' raw step
    rates at both batch sizes (``raw_env_rates``)."""
    tr = prog.trainer
    run_one = jax.jit(tr.run_epochs)
    pick = lambda tree, g: jax.tree.map(lambda a: a[g], tree)  # noqa: E731
    jax.block_until_ready(prog.run_epochs(state, prog.grip, prog.physics))  # compiled already; warm
    t0 = time.perf_counter()
    jax.block_until_ready(prog.run_epochs(state, prog.grip, prog.physics))
    t_sweep = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(run_one(pick(state, 0), prog.grip, pick(prog.physics, 0)))
    compile_one_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for g in range(prog.config.n_groups):
        jax.block_until_ready(run_one(pick(state, g), prog.grip, pick(prog.physics, g)))
    t_seq = time.perf_counter() - t0
    samples = prog.config.n_groups * prog.ppo.samples_per_epoch * prog.ppo.epochs_per_call
    raw_all, raw_one = raw_env_rates(prog, state)
    return {"sweep_samples_per_s": samples / t_sweep, "sequential_samples_per_s": samples / t_seq,
            "throughput_ratio": t_seq / t_sweep, "sequential_first_call_s": compile_one_s,
            "raw_env_steps_per_s_all_groups": raw_all, "raw_env_steps_per_s_one_group": raw_one,
            "raw_ratio": raw_all / raw_one}


def raw_env_rates(prog: SweepProgram, state: Any, steps: int = 20) -> tuple[float, float]:
    """Env steps/s of the envs alone (zero action, no policy, no update) stepped as the sweep
    steps them (all G groups in one batch) and as one training of the sequence does (one
    group): the share of the sweep's gain that batching the simulator can give."""
    step = jax.vmap(prog.env.step, in_axes=(0, 0, None, None))
    all_groups = jax.jit(jax.vmap(step, in_axes=(0, 0, None, 0)))
    one_group = jax.jit(step)
    zero = jnp.zeros(jax.tree.leaves(state.env_state.obs)[0].shape[:2] + (prog.env.action_size,))
    first = lambda tree: jax.tree.map(lambda a: a[0], tree)  # noqa: E731
    rates = []
    for fn, s, a, phys in ((all_groups, state.env_state, zero, prog.physics),
                           (one_group, first(state.env_state), zero[0], first(prog.physics))):
        s = jax.block_until_ready(fn(s, a, prog.grip, phys))  # compile and warm
        t0 = time.perf_counter()
        for _ in range(steps):
            s = fn(s, a, prog.grip, phys)
        jax.block_until_ready(s)
        rates.append(int(np.prod(a.shape[:-1])) * steps / (time.perf_counter() - t0))
    return rates[0], rates[1]


def run_sweep(config: SweepConfig, out_dir: str, results_dir: str | None = None, overwrite: bool = False,
              stop_after: int | None = None, throughput: bool = True, command: str = "",
              log: Callable[[str], None] = print, program: SweepProgram | None = None,
              make_setup: Callable[..., dict] | None = None) -> dict | None:
    """Train the sweep (resuming from ``out_dir`` if a checkpoint is there), then evaluate and
    write the results to ``results_dir`` (default ``out_dir``). ``stop_after``: stop after that
    many calls in this session (returns None; the checkpoint holds everything). ``program``: a
    ``SweepProgram`` of this config to reuse (its compiles included). Task "relocate": the
    relocation setup is made once (``make_setup(run config, progress)``, default
    ``jobs.relocate.setup``) and kept as ``setup.npz`` in ``out_dir``; a resume reuses it."""
    prog = program or SweepProgram(config)
    if prog.config != config:
        raise ConfigError("program was built for another sweep config")
    lay = prog.layout
    if lay.num_processes > 1:  # groups split over processes: the coordinator writes and reports
        throughput = False  # the one-program vs one-after-another timing is a one-process measurement
        if not lay.is_coordinator:
            log = lambda message: None  # noqa: E731
    results_dir = results_dir or out_dir
    os.makedirs(out_dir, exist_ok=True)
    cfg_path, ckpt = os.path.join(out_dir, "config.json"), os.path.join(out_dir, CHECKPOINT)
    record = {"sweep": config.to_dict(), "ppo": prog.ppo.__dict__, "tracking": prog.env.config.to_dict()}
    if os.path.exists(cfg_path) and not overwrite:
        with open(cfg_path) as f:
            old = json.load(f)
        if old != json.loads(json.dumps(record)):
            raise ConfigError(f"{out_dir} holds a sweep with another config; pass --overwrite to start over, "
                              "or another --out")
    distributed.barrier("sweep: config read")
    if lay.is_coordinator:
        write_json(record, cfg_path)
    origin = provenance(command, record)
    relocating = config.task == "relocate"
    setup_wall = 0.0
    if relocating:
        t = time.perf_counter()
        setup_path = os.path.join(out_dir, SETUP)
        rc = config.relocation()
        if os.path.exists(setup_path) and not overwrite:
            setup = load_setup(setup_path, rc)
        else:
            log("relocation setup: grip, drive and planned tasks")
            setup = (make_setup or relocation_setup)(rc, False)
            save_setup(setup_path, setup)
        prog.attach(setup)
        setup_wall = time.perf_counter() - t
    n_calls = prog.ppo.num_epochs // prog.ppo.epochs_per_call
    state = prog.init(prog.keys, prog.grip, prog.physics)
    curves: dict[str, list] = {"env_steps": [], "wall_s": [], "eval_score": [], "train_reward": []}
    if relocating:
        curves = {"env_steps": [], "wall_s": [], "train_reward": [], "episode_len": []}
    done_calls, wall_before = 0, 0.0
    if os.path.exists(ckpt) and not overwrite:  # the state on disk is global: any layout reads it
        host, extra = load_state(ckpt, state)
        state = prog.place(host)
        curves, done_calls, wall_before = extra["curves"], extra["calls"], extra["wall_s"]
        log(f"resuming {out_dir} after call {done_calls}/{n_calls}")
    log(f"sweep {config.param} on the {config.task} task: {len(prog.values)} values × {len(config.seeds)} seeds = "
        f"{config.n_groups} groups × {prog.ppo.num_envs} envs, {prog.ppo.num_epochs} epochs "
        f"({prog.ppo.samples_per_epoch * prog.ppo.num_epochs:,} samples per group), impl {prog.env.impl}")
    t0 = time.perf_counter()
    session_calls = 0
    for call in range(done_calls, n_calls):
        state = prog.prepare(state, call)
        state, metrics = prog.run_epochs(state, prog.grip, prog.physics)
        metrics = distributed.to_host(metrics)
        wall = wall_before + time.perf_counter() - t0
        reward = np.asarray(metrics["reward"]).mean(axis=1)  # (G,)
        curves["env_steps"].append(int(np.asarray(metrics["env_steps"])[0, -1]))
        curves["wall_s"].append(wall)
        curves["train_reward"].append(reward.tolist())
        if relocating:  # the held-out evaluation is a whole relocation per task: at the end only
            curves["episode_len"].append(prog.episode_len())
            shown = ("training reward/step", reward)
        else:
            ev = distributed.to_host(prog.evaluate(state.normalizer, state.params, prog.grip, prog.physics))
            curves["eval_score"].append(np.asarray(ev.score).tolist())
            shown = ("eval score", np.asarray(ev.score))
        session_calls += 1
        host = distributed.to_host(state)  # every process takes part in the gather
        if lay.is_coordinator:
            save_state(ckpt, host, {"curves": curves, "calls": call + 1, "wall_s": wall})
        distributed.barrier("sweep: checkpoint written")
        samples = config.n_groups * prog.ppo.samples_per_epoch * prog.ppo.epochs_per_call * session_calls
        rate = samples / (time.perf_counter() - t0)
        eta = (time.perf_counter() - t0) / session_calls * (n_calls - call - 1)
        per_value = shown[1].reshape(len(prog.values), -1).mean(axis=1)
        log(f"call {call + 1}/{n_calls}  {rate:,.0f} samples/s  ETA {eta:.0f} s  {shown[0]} per value "
            + " ".join(f"{s:.3f}" for s in per_value))
        if stop_after is not None and session_calls >= stop_after and call + 1 < n_calls:
            log(f"stopped after {session_calls} call(s); run the same command again to resume")
            return None
    train_wall = wall_before + time.perf_counter() - t0
    result: dict[str, Any] = {"param": config.param, "values": prog.values, "seeds": list(config.seeds),
                              "task": config.task}
    if relocating:
        t = time.perf_counter()
        trained, open_loop = prog.evaluate_relocation(state), prog.evaluate_relocation(None)
        k, s = len(prog.values), len(config.seeds)
        success = trained["success"].mean(axis=1).reshape(k, s)  # (values, seeds) shares of the held-out tasks
        stride = 5  # the penetration is read every 5th control step (0.05 s) of the played rollouts
        penetration = [max(_penetration(prog.env.mj_model, trained["qpos"][g, ::stride]) for g in range(config.n_groups)
                           if prog.group_of(g)[0] == v) for v in range(k)]
        result |= {
            "final_scores": success.mean(axis=1).tolist(), "final_scores_per_seed": success.tolist(),
            "final_scores_spread": (success.max(axis=1) - success.min(axis=1)).tolist(),
            "score": "success rate on the held-out relocations (deterministic policy, the group's physics)",
            "open_loop_success": open_loop["success"].mean(axis=1).reshape(k, s)[:, 0].tolist(),
            "policy_reward_per_step": trained["reward_per_step"].mean(axis=1).reshape(k, s).mean(axis=1).tolist(),
            "open_loop_reward_per_step": open_loop["reward_per_step"].mean(axis=1).reshape(k, s)[:, 0].tolist(),
            "eval_tasks": int(prog.eval_tasks.n_tasks), "max_penetration_m": penetration,
            "evaluation_wall_s": time.perf_counter() - t, "setup_wall_s": setup_wall,
        }
    else:
        ev = distributed.to_host(prog.evaluate(state.normalizer, state.params, prog.grip, prog.physics))
        if not lay.is_coordinator:
            return None
        scores = ev.score.reshape(len(prog.values), len(config.seeds))
        penetration = [max(_penetration(prog.env.mj_model, ev.qpos[g]) for g in range(config.n_groups)
                           if prog.group_of(g)[0] == k) for k in range(len(prog.values))]
        result |= {
            "final_scores": scores.mean(axis=1).tolist(), "final_scores_per_seed": scores.tolist(),
            "final_scores_spread": (scores.max(axis=1) - scores.min(axis=1)).tolist(),
            "score": "deterministic score (mean reward per step over the maneuvers)",
            "max_penetration_m": penetration,
            "survived_steps_per_maneuver": ev.survived.reshape(len(prog.values), len(config.seeds), -1).tolist(),
        }
    result |= {"compiles": prog.traces, "groups": config.n_groups, "envs_per_group": prog.ppo.num_envs,
               "samples_per_group": prog.ppo.samples_per_epoch * prog.ppo.num_epochs, "train_wall_s": train_wall,
               "curves": curves}
    if throughput:
        result |= measure_throughput(prog, state)
        log(f"throughput: one program {result['sweep_samples_per_s']:,.0f} samples/s, one after another "
            f"{result['sequential_samples_per_s']:,.0f} → ratio {result['throughput_ratio']:.2f} (the envs alone: "
            f"{result['raw_env_steps_per_s_all_groups']:,.0f} vs {result['raw_env_steps_per_s_one_group']:,.0f} steps/s, "
            f"ratio {result['raw_ratio']:.2f})")
    result["provenance"] = origin
    os.makedirs(results_dir, exist_ok=True)
    write_json(result, os.path.join(results_dir, "sweep.json"))
    atomic_write_text(os.path.join(results_dir, "sweep.md"), table(result))
    plot_sweep(result, os.path.join(results_dir, "sweep.png"))
    log(table(result))
    log(f"compiles of the training program: {result['compiles']}; wall {train_wall:.0f} s; results in {results_dir}")
    return result


def table(result: dict) -> str:
    """The final scores as a markdown table (relocation: with the open-loop success per setting)."""
    reloc = result["task"] == "relocate"
    head = f"| {result['param']} | {'policy success' if reloc else 'final score'} (mean over seeds {result['seeds']}) | "
    head += "spread (max − min) | " + ("open-loop success | " if reloc else "") + "max finger–stick penetration (mm) |"
    lines = [head, "|---|---|---|" + ("---|" if reloc else "") + "---|"]
    for i, (v, s, d, p) in enumerate(zip(result["values"], result["final_scores"], result["final_scores_spread"],
                                         result["max_penetration_m"])):
        extra = f" {result['open_loop_success'][i]:.3f} |" if reloc else ""
        lines.append(f"| {v} | {s:.4f} | {d:.4f} |{extra} {p * 1e3:.2f} |")
    return "\n".join(lines) + "\n"


def plot_sweep(result: dict, path: str) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = result["curves"]
    reloc = result["task"] == "relocate"
    steps = np.asarray(c["env_steps"]) / 1e3
    curve = np.asarray(c["train_reward" if reloc else "eval_score"])
    score = curve.reshape(len(steps), len(result["values"]), len(result["seeds"]))
    fig, ax = plt.subplots(figsize=(6.4, 4))
    for k, v in enumerate(result["values"]):
        mean = score[:, k].mean(axis=1)
        line, = ax.plot(steps, mean, "o-", ms=3, label=str(v))
        ax.fill_between(steps, score[:, k].min(axis=1), score[:, k].max(axis=1), color=line.get_color(), alpha=0.2)
    ax.set_xlabel("env steps per group (k)")
    ax.set_ylabel("training reward per step (with exploration)" if reloc else "deterministic score (mean reward per step)")
    ax.set_title(f"{result['param']} sweep, {result['task']} task ({len(result['seeds'])} seeds: mean, min–max)")
    ax.legend(title=result["param"], fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())
