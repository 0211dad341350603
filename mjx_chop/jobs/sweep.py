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
from mjx_chop.control.ppo import PPOConfig, budget as ppo_budget, make_train
from mjx_chop.control.tracking import Grip, TrackingConfig, TrackingEnv, maneuver_scene
from mjx_chop.errors import ConfigError, unknown
from mjx_chop.jobs.grips import HAND_REFERENCES, default_grip
from mjx_chop.io import atomic_write_bytes, atomic_write_text, provenance, write_json
from mjx_chop.scene.builder import STICK_NAMES
from mjx_chop.sim.params import PhysicsParams, default_params, make_params

# Sweepable parameters: how one value is checked and written into the contact pairs / options.
PARAM_WIDTH = {"solimp": 3, "impratio": 1, "friction": 1, "solref": 2, "noslip": 1}
PAPER_VALUES: dict[str, list] = {
    "solimp": [[0.85, 0.9, 0.001], [0.9, 0.95, 0.001], [0.95, 0.99, 0.001], [0.99, 0.999, 0.001]],
    "impratio": [0.5, 1.0, 2.0, 5.0, 10.0],
}
TASKS = ("grip",)  # the relocation task joins when it exists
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

    def validate(self) -> None:
        if self.hand_reference not in HAND_REFERENCES:
            raise unknown("hand_reference", self.hand_reference, HAND_REFERENCES)
        if self.task not in TASKS:
            raise ConfigError(f"task {self.task!r} has no sweep yet; allowed: {', '.join(TASKS)} (the relocation "
                              "task is not built yet)")
        parse_values(self.param, list(self.values))
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"seeds {self.seeds!r}: allowed: a non-empty list of distinct integers")
        if self.envs_per_group is not None and self.envs_per_group < 1:
            raise ConfigError(f"envs_per_group={self.envs_per_group} must be ≥ 1")

    @property
    def n_groups(self) -> int:
        return len(self.values) * len(self.seeds)

    def ppo(self) -> PPOConfig:
        base = ppo_budget(self.budget)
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
        return dataclasses.replace(base, num_envs=envs, num_epochs=epochs, minibatch_size=minibatch,
                                   epochs_per_call=per_call, sigma_decay_steps=decay, hidden=self.hidden or base.hidden)

    def tracking(self) -> TrackingConfig:
        impl = self.impl
        noslip = 0 if (impl or "") == "jax" else maneuver_scene().noslip_iterations
        return TrackingConfig(scene=maneuver_scene(noslip), impl=impl, episode_steps=self.episode_steps)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["values"], d["seeds"] = [list(v) if isinstance(v, tuple) else v for v in self.values], list(self.seeds)
        return d


# ------------------------------------------------------------------ state on disk (npz, no pickle)
def _to_arrays(tree: Any) -> tuple[list[np.ndarray], list[bool]]:
    leaves = jax.tree.leaves(tree)
    is_key = [jnp.issubdtype(leaf.dtype, jax.dtypes.prng_key) for leaf in leaves]
    return [np.asarray(jax.random.key_data(l) if k else l) for l, k in zip(leaves, is_key)], is_key


def save_state(path: str, tree: Any, extra: dict) -> None:
    arrays, _ = _to_arrays(tree)
    buf = io.BytesIO()
    np.savez(buf, **{f"leaf_{i}": a for i, a in enumerate(arrays)}, extra=np.asarray(json.dumps(extra)))
    atomic_write_bytes(path, buf.getvalue())


def load_state(path: str, template: Any) -> tuple[Any, dict]:
    leaves, treedef = jax.tree.flatten(template)
    with np.load(path, allow_pickle=False) as z:
        arrays = [z[f"leaf_{i}"] for i in range(len(leaves))]
        extra = json.loads(str(z["extra"]))
    out = []
    for leaf, a in zip(leaves, arrays):
        if jnp.issubdtype(leaf.dtype, jax.dtypes.prng_key):
            out.append(jax.random.wrap_key_data(jnp.asarray(a), impl=jax.random.key_impl(leaf)))
        else:
            if a.shape != leaf.shape:
                raise ConfigError(f"{path} holds a state of another shape ({a.shape} vs {leaf.shape}); "
                                  "pass --overwrite to start over")
            out.append(jnp.asarray(a, leaf.dtype))
    return jax.tree.unflatten(treedef, out), extra


# ------------------------------------------------------------------ the program
class SweepProgram:
    """Host-side: the env, the grip, the stacked physics of the G groups and the jitted vmapped
    trainer functions (compiled once per sweep)."""

    def __init__(self, config: SweepConfig, layout: distributed.Layout | None = None):
        """``layout`` (default: this process's): with several processes or devices the G groups
        are split over them (each steps and trains its own groups; G must be a multiple of the
        shard count) and the program's arrays are global."""
        config.validate()
        self.config = config
        lay = self.layout = layout or distributed.layout()
        if config.n_groups % lay.shards:
            raise ConfigError(f"{config.n_groups} groups (values × seeds) cannot be split over {lay.shards} data "
                              f"shards ({lay.num_processes} processes); choose a process count that divides it")
        self.values = parse_values(config.param, list(config.values))
        self.env = TrackingEnv(config.tracking())
        self.grip: Grip = default_grip(self.env, config.style, config.hand_reference)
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
    each, one compile shared), same samples, post-compile, same process."""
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
    return {"sweep_samples_per_s": samples / t_sweep, "sequential_samples_per_s": samples / t_seq,
            "throughput_ratio": t_seq / t_sweep, "sequential_first_call_s": compile_one_s}


def run_sweep(config: SweepConfig, out_dir: str, results_dir: str | None = None, overwrite: bool = False,
              stop_after: int | None = None, throughput: bool = True, command: str = "",
              log: Callable[[str], None] = print, program: SweepProgram | None = None) -> dict | None:
    """Train the sweep (resuming from ``out_dir`` if a checkpoint is there), then evaluate and
    write the results to ``results_dir`` (default ``out_dir``). ``stop_after``: stop after that
    many calls in this session (returns None; the checkpoint holds everything). ``program``: a
    ``SweepProgram`` of this config to reuse (its compiles included)."""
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
    origin = provenance(command, record)  # taken now: the code that runs is the code at start
    n_calls = prog.ppo.num_epochs // prog.ppo.epochs_per_call
    state = prog.init(prog.keys, prog.grip, prog.physics)
    curves: dict[str, list] = {"env_steps": [], "wall_s": [], "eval_score": [], "train_reward": []}
    done_calls, wall_before = 0, 0.0
    if os.path.exists(ckpt) and not overwrite:  # the state on disk is global: any layout reads it
        host, extra = load_state(ckpt, state)
        state = prog.place(host)
        curves, done_calls, wall_before = extra["curves"], extra["calls"], extra["wall_s"]
        log(f"resuming {out_dir} after call {done_calls}/{n_calls}")
    log(f"sweep {config.param}: {len(prog.values)} values × {len(config.seeds)} seeds = {config.n_groups} groups × "
        f"{prog.ppo.num_envs} envs, {prog.ppo.num_epochs} epochs ({prog.ppo.samples_per_epoch * prog.ppo.num_epochs:,} "
        f"samples per group), impl {prog.env.impl}")
    t0 = time.perf_counter()
    session_calls = 0
    for call in range(done_calls, n_calls):
        state, metrics = prog.run_epochs(state, prog.grip, prog.physics)
        ev = distributed.to_host(prog.evaluate(state.normalizer, state.params, prog.grip, prog.physics))
        metrics = distributed.to_host(metrics)
        wall = wall_before + time.perf_counter() - t0
        reward = np.asarray(metrics["reward"]).mean(axis=1)  # (G,)
        curves["env_steps"].append(int(np.asarray(metrics["env_steps"])[0, -1]))
        curves["wall_s"].append(wall)
        curves["eval_score"].append(np.asarray(ev.score).tolist())
        curves["train_reward"].append(reward.tolist())
        session_calls += 1
        host = distributed.to_host(state)  # every process takes part in the gather
        if lay.is_coordinator:
            save_state(ckpt, host, {"curves": curves, "calls": call + 1, "wall_s": wall})
        distributed.barrier("sweep: checkpoint written")
        samples = config.n_groups * prog.ppo.samples_per_epoch * prog.ppo.epochs_per_call * session_calls
        rate = samples / (time.perf_counter() - t0)
        eta = (time.perf_counter() - t0) / session_calls * (n_calls - call - 1)
        per_value = np.asarray(ev.score).reshape(len(prog.values), -1).mean(axis=1)
        log(f"call {call + 1}/{n_calls}  {rate:,.0f} samples/s  ETA {eta:.0f} s  eval score per value "
            + " ".join(f"{s:.3f}" for s in per_value))
        if stop_after is not None and session_calls >= stop_after and call + 1 < n_calls:
            log(f"stopped after {session_calls} call(s); run the same command again to resume")
            return None
    train_wall = wall_before + time.perf_counter() - t0
    ev = distributed.to_host(prog.evaluate(state.normalizer, state.params, prog.grip, prog.physics))
    if not lay.is_coordinator:
        return None
    compiles = prog.traces
    scores = ev.score.reshape(len(prog.values), len(config.seeds))
    penetration = [max(_penetration(prog.env.mj_model, ev.qpos[g]) for g in range(config.n_groups)
                       if prog.group_of(g)[0] == k) for k in range(len(prog.values))]
    result = {
        "param": config.param, "values": prog.values, "seeds": list(config.seeds), "task": config.task,
        "final_scores": scores.mean(axis=1).tolist(), "final_scores_per_seed": scores.tolist(),
        "final_scores_spread": (scores.max(axis=1) - scores.min(axis=1)).tolist(),
        "max_penetration_m": penetration, "compiles": compiles, "groups": config.n_groups,
        "envs_per_group": prog.ppo.num_envs, "samples_per_group": prog.ppo.samples_per_epoch * prog.ppo.num_epochs,
        "train_wall_s": train_wall, "curves": curves,
        "survived_steps_per_maneuver": ev.survived.reshape(len(prog.values), len(config.seeds), -1).tolist(),
    }
    if throughput:
        result |= measure_throughput(prog, state)
        log(f"throughput: one program {result['sweep_samples_per_s']:,.0f} samples/s, one after another "
            f"{result['sequential_samples_per_s']:,.0f} → ratio {result['throughput_ratio']:.2f}")
    result["provenance"] = origin
    os.makedirs(results_dir, exist_ok=True)
    write_json(result, os.path.join(results_dir, "sweep.json"))
    atomic_write_text(os.path.join(results_dir, "sweep.md"), table(result))
    plot_sweep(result, os.path.join(results_dir, "sweep.png"))
    log(table(result))
    log(f"compiles of the training program: {compiles}; wall {train_wall:.0f} s; results in {results_dir}")
    return result


def table(result: dict) -> str:
    lines = [f"| {result['param']} | final score (mean over seeds {result['seeds']}) | spread (max − min) | "
             "max finger–stick penetration (mm) |", "|---|---|---|---|"]
    for v, s, d, p in zip(result["values"], result["final_scores"], result["final_scores_spread"],
                          result["max_penetration_m"]):
        lines.append(f"| {v} | {s:.4f} | {d:.4f} | {p * 1e3:.2f} |")
    return "\n".join(lines) + "\n"


def plot_sweep(result: dict, path: str) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = result["curves"]
    steps = np.asarray(c["env_steps"]) / 1e3
    score = np.asarray(c["eval_score"]).reshape(len(steps), len(result["values"]), len(result["seeds"]))
    fig, ax = plt.subplots(figsize=(6.4, 4))
    for k, v in enumerate(result["values"]):
        mean = score[:, k].mean(axis=1)
        line, = ax.plot(steps, mean, "o-", ms=3, label=str(v))
        ax.fill_between(steps, score[:, k].min(axis=1), score[:, k].max(axis=1), color=line.get_color(), alpha=0.2)
    ax.set_xlabel("env steps per group (k)")
    ax.set_ylabel("deterministic score (mean reward per step)")
    ax.set_title(f"{result['param']} sweep, {result['task']} task ({len(result['seeds'])} seeds: mean, min–max)")
    ax.legend(title=result["param"], fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())
