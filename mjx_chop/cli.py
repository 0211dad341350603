"""``mjx-chop``: the command line. Bad input prints one error line and exits with status 2."""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence

import mjx_chop
from mjx_chop.errors import ConfigError, unknown
from mjx_chop.io import provenance, write_json, write_log_table

MODELS_DIR = "models"
RESULTS_DIR = os.path.join("experiments", "results")


def _morphologies(value: str | None) -> list[str]:
    from mjx_chop.scene import MORPHOLOGIES, SceneConfig

    names = list(MORPHOLOGIES) if value in (None, "all") else value.split(",")
    for n in names:
        SceneConfig(morphology=n).validate()
    return names


def model_summary(morphology: str) -> dict:
    """Counts per morphology (what ``mjx-chop models --json`` prints)."""
    import mujoco

    from mjx_chop.scene import SceneConfig, build

    cfg = SceneConfig(morphology=morphology)
    m, info = build(cfg)
    free = sum(1 for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE)
    return {
        "morphology": morphology,
        "nq": m.nq,
        "nv": m.nv,
        "nu": m.nu,
        "hand_dof": len(info.hand_joints),
        "arm_dof": len(info.arm_joints),
        "free_bodies": free,
        "contact_pairs": m.npair,
        "fingers": list(info.hand.finger_names),
        "stick_length_m": 2 * cfg.stick_half_length,
        "stick_radius_m": cfg.stick_radius,
    }


def cmd_models(args: argparse.Namespace) -> int:
    from mjx_chop.scene import SceneConfig, export_mjcf

    names = _morphologies(args.morphology)
    rows = [model_summary(n) for n in names]
    if args.export:
        for n in names:
            path = export_mjcf(SceneConfig(morphology=n), os.path.join(args.export, f"scene_{n}.xml"))
            print(f"wrote {path}", file=sys.stderr)
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        keys = ["morphology", "nq", "nv", "nu", "hand_dof", "arm_dof", "free_bodies", "contact_pairs"]
        print(" ".join(f"{k:>13}" for k in keys))
        for r in rows:
            print(" ".join(f"{r[k]!s:>13}" for k in keys))
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    from mjx_chop.scene import SceneConfig, build
    from mjx_chop.sim.render import render_views, save_png

    _morphologies(args.morphology)
    m, _ = build(SceneConfig(morphology=args.morphology))
    path = save_png(render_views(m, m.key("grip").qpos), args.out)
    print(f"wrote {path}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """Build the models, simulate a batch of the standard scene, print the benchmark line, render."""
    import numpy as np

    import mjx_chop
    from mjx_chop.bench.sim import backend_rate
    from mjx_chop.scene import SceneConfig, build, export_mjcf
    from mjx_chop.sim.env import ChopsticksEnv, EnvConfig
    from mjx_chop.sim.render import render_views, save_png

    if args.batch < 1 or args.steps < 1:
        raise ConfigError(f"--batch={args.batch} and --steps={args.steps} must be ≥ 1")
    mjx_chop.enable_compilation_cache()
    for n in _morphologies("all"):
        export_mjcf(SceneConfig(morphology=n), os.path.join(MODELS_DIR, f"scene_{n}.xml"))
    print(f"models: exported {len(_morphologies('all'))} scenes to {MODELS_DIR}/")
    env = ChopsticksEnv(EnvConfig(impl=args.impl))
    r = backend_rate(env, args.batch, args.steps, seed=args.seed)
    print(f"bench: impl={env.impl} batch={args.batch} steps={args.steps} env_steps/s={r['env_steps_per_s']:,.0f} "
          f"physics_steps/s={r['physics_steps_per_s']:,.0f} compile_s={r['compile_s']:.1f} "
          f"mean_reward={r['mean_reward']:.3f} done_frac={r['done_frac']:.2f} finite={r['finite']}")
    m, _ = build(env.config.scene)
    path = save_png(render_views(m, np.asarray(m.key("grip").qpos)), args.out)
    print(f"render: wrote {path}")
    return 0


def cmd_bench_sim(args: argparse.Namespace) -> int:
    from mjx_chop.bench import sim
    from mjx_chop.sim.backends import IMPLS

    impls = args.impl.split(",")
    for i in impls:
        if i not in IMPLS:
            raise unknown("impl", i, IMPLS)
    batches = None
    if args.quick:
        batches = {"c": (1, 64), "jax": (1, 32), "warp": (1, 256)}
    sim.run(impls=impls, batches=batches, out=args.out)
    print(f"wrote {args.out}")
    return 0


def cmd_styles(args: argparse.Namespace) -> int:
    from mjx_chop.grip.styles import style_table
    from mjx_chop.scene.hand import hand_geometry

    names = hand_geometry(args.hand).finger_names
    rows = style_table(len(names), names)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{len(rows)} valid styles for the {args.hand} hand ({len(names)} fingers: {', '.join(names)})")
    print(f"{'style':<12} {'name':<16} {'stick 1 (upper)':<28} stick 2 (lower)")
    for r in rows:
        print(f"{r['style']:<12} {r['name'] or '-':<16} {'+'.join(r['stick1']):<28} {'+'.join(r['stick2'])}")
    return 0


def _grip_ik(hand: str):
    import mjx_chop
    from mjx_chop.grip.ik import GripIK
    from mjx_chop.scene import SceneConfig, build, build_spec, reduced_config

    mjx_chop.enable_compilation_cache()
    SceneConfig(morphology=hand).validate()
    # the reduced scene once, without a keyframe (the IK and the hold check set their own qpos)
    spec_red, info = build_spec(reduced_config(morphology=hand))
    m_red = spec_red.compile()
    m_full, _ = build(SceneConfig(morphology=hand))
    return GripIK(m_red, info), (spec_red, m_red), m_full


def _parse_x(text: str | None, style, ik):
    import numpy as np

    x = ik.default_x(style).copy()
    if text is None:
        return x
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise ConfigError(f"--x {text!r} is not a comma list of numbers (m from the stick's rear end)") from None
    touching = list(style.touching)
    if len(values) == len(touching):
        x[touching] = values
    elif len(values) == len(x):
        x = np.asarray(values)
    else:
        raise ConfigError(f"--x has {len(values)} values; style ({style}) needs {len(touching)} (one per touching "
                          f"finger) or {len(x)} (one per finger)")
    return ik.check_x(style, x)


def cmd_pose(args: argparse.Namespace) -> int:
    from mjx_chop.grip import pose as P
    from mjx_chop.grip.styles import parse_style
    from mjx_chop.scene.hand import hand_geometry
    from mjx_chop.sim.render import save_png

    style = parse_style(args.style, len(hand_geometry(args.hand).finger_names))
    ik, red, m_full = _grip_ik(args.hand)
    x = _parse_x(args.x, style, ik)
    result = P.solve_styles(ik, [style], x[None])
    record = P.pose_record(ik, style, x, result, 0)
    q = [record["q_rad"][j] for j in ik.kin.joint_names]
    spec_red, m_red = red
    drift = P.hold_drift(spec_red, m_red, ik.info, P.scene_qpos(m_red, ik, q), style, args.hold)
    record["hold_check"] = {"seconds": args.hold, "tip_drift_m": drift.tolist()}
    stem = os.path.join(args.out_dir, f"pose_{args.hand}_{style.key}")
    write_json({**record, "provenance": provenance(_command())}, stem + ".json")
    save_png(P.render_pose(m_full, P.scene_qpos(m_full, ik, q), label=f"{style} {style.name}"), stem + ".png")
    res = ", ".join(f"{f} {1000 * v:.2f}" for f, v in record["residual_m"].items())
    pen = ", ".join(f"{f} {1000 * v:.2f}" for f, v in record["penetration_m"].items())
    print(f"style {style} {style.name or ''}: reached={record['reached']} residual mm: {res}; penetration mm: {pen}")
    print(f"hold check {args.hold} s: tip drift {1000 * drift[0]:.1f} / {1000 * drift[1]:.1f} mm")
    print(f"wrote {stem}.json and {stem}.png")
    return 0


def cmd_poses(args: argparse.Namespace) -> int:
    from mjx_chop.grip import pose as P
    from mjx_chop.grip.styles import enumerate_styles
    from mjx_chop.sim.render import save_png

    if args.search < 1:
        raise ConfigError(f"--search {args.search}: must be ≥ 1 (1 = no search)")
    if not args.out.lower().endswith(".png"):
        raise ConfigError(f"--out {args.out!r} must be a .png file (the contact sheet; the JSON is written beside "
                          "it with the same stem)")
    ik, (spec_red, m_red), m_full = _grip_ik(args.hand)
    styles = enumerate_styles(len(ik.fingers))
    table: list[str] = []

    def log(line: str) -> None:
        table.append(line)
        print(line, flush=True)

    images, records, n_held = P.check_styles(ik, spec_red, m_red, m_full, styles, args.hold, args.search, log=log)
    out = save_png(P.contact_sheet(images, columns=3), args.out)
    stem = os.path.splitext(out)[0]
    origin = provenance(_command())
    write_json({"hand": args.hand, "hold_seconds": args.hold, "hold_bound_m": P.HOLD_BOUND, "poses": records,
                "provenance": origin}, stem + ".json")
    summary = f"{n_held} of {len(styles)} styles hold their sticks for {args.hold:g} s (default x or the hold search)"
    write_log_table(table + [summary], stem + ".txt", origin)
    print(summary)
    print(f"wrote {out}, {stem}.json, {stem}.txt")
    return 0


def cmd_keyframes(args: argparse.Namespace) -> int:
    """Solve the grip IK for the keyframe style and ship it as scene/data/grip_<hand>.json."""
    from mjx_chop.grip import pose as P
    from mjx_chop.grip.styles import parse_style
    from mjx_chop.scene.keyframe import grip_data_path

    ik, _, _ = _grip_ik(args.hand)
    style = parse_style(args.style, len(ik.fingers))
    x = _parse_x(args.x, style, ik)
    record = P.pose_record(ik, style, x, P.solve_styles(ik, [style], x[None]), 0)
    where = "default x" if args.x is None else f"x = {args.x} m"
    if not record["reached"]:
        raise ConfigError(f"the IK does not reach style ({style}) on the {args.hand} hand at {where} "
                          f"(residual mm: {', '.join(f'{f} {1e3 * v:.1f}' for f, v in record['residual_m'].items())}); "
                          "no grip file written")
    keep = {k: record[k] for k in ("style", "name", "hand", "x_m", "q_rad", "residual_m", "penetration_m")}
    command = f"mjx-chop keyframes --hand {args.hand} --style {args.style}" + ("" if args.x is None else f" --x {args.x}")
    path = write_json({**keep, "x_chosen": args.x is not None, "generated_by": command},
                        grip_data_path(args.hand))
    print(f"wrote {path}")
    return 0


def cmd_bench_ik(args: argparse.Namespace) -> int:
    from mjx_chop.bench import ik as bench_ik

    bench_ik.run(args.hand, args.candidates, args.out)
    return 0


def cmd_bench_feasible(args: argparse.Namespace) -> int:
    from mjx_chop.bench import feasible as bench_feasible

    hands = tuple(h.strip() for h in args.hands.split(",") if h.strip())
    bench_feasible.run(hands, evals=args.evals, pool_draws=args.pool, out=args.out)
    return 0


def _grip_config(args: argparse.Namespace, style: str, seed: int | None = None):
    import dataclasses

    from mjx_chop.control.ppo import budget
    from mjx_chop.control.tracking import TrackingConfig
    from mjx_chop.grip.bo import BOConfig
    from mjx_chop.jobs.grip import make_run_config

    if args.evals is not None and args.evals < 1:
        raise ConfigError(f"--evals={args.evals} must be ≥ 1")
    if args.batch < 1:
        raise ConfigError(f"--batch={args.batch} must be ≥ 1")
    bo = BOConfig(batch=args.batch, **({"max_evals": args.evals} if args.evals is not None else {}))
    ppo = budget(args.budget)
    if args.epochs is not None:
        ppo = dataclasses.replace(ppo, num_epochs=args.epochs)
    from mjx_chop.control.tracking import GRIP_PRESSES, maneuver_scene

    scene = maneuver_scene()
    if args.hand != scene.morphology:
        scene = dataclasses.replace(scene, morphology=args.hand)
        scene.validate()
    return make_run_config(style, args.budget, args.seed if seed is None else seed, bo=bo, ppo=ppo,
                           tracking=TrackingConfig(scene=scene, impl=args.impl, press_candidates=GRIP_PRESSES),
                           hand_reference=args.hand_reference)


def cmd_grip(args: argparse.Namespace) -> int:
    """BO over contact positions, PPO on the open-close maneuvers as the evaluation."""
    import mjx_chop
    from mjx_chop.jobs.grip import run_dir_name, run_grip
    from mjx_chop.grip.styles import parse_style
    from mjx_chop.scene.hand import hand_geometry

    mjx_chop.enable_compilation_cache()
    cfg = _grip_config(args, args.style)
    base = args.out if args.hand == "standard" else os.path.join(args.out, args.hand)
    out = os.path.join(base, run_dir_name(parse_style(cfg.style, len(hand_geometry(args.hand).finger_names))))
    t = time.perf_counter()
    history = run_grip(cfg, out, overwrite=args.overwrite)
    best = max(history, key=lambda h: h["score"])
    print(f"style ({cfg.style}): best score {best['score']:.5f} at evaluation {best['k']}; "
          f"{len(history)} evaluations; wall {time.perf_counter() - t:.0f} s; results in {out}/")
    return 0


def cmd_grip_all(args: argparse.Namespace) -> int:
    """Every valid style of the hand, then the comparison of normalized returns."""
    import mjx_chop
    from mjx_chop.jobs.grip import run_grip_all
    from mjx_chop.grip.styles import enumerate_styles, parse_style

    from mjx_chop.bench.feasible import NAMED_STYLES

    mjx_chop.enable_compilation_cache()
    from mjx_chop.scene.hand import hand_geometry

    n_fingers = len(hand_geometry(args.hand).finger_names)
    if args.styles == "all" or (args.styles is None and n_fingers != 5):
        styles = enumerate_styles(n_fingers)
    else:
        styles = [parse_style(s, n_fingers) for s in (args.styles.split(";") if args.styles else NAMED_STYLES)]
    seeds = [_int_seed(t.strip()) for t in args.seeds.split(",") if t.strip()]
    if not seeds or len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds {args.seeds!r}: give distinct integer seeds, e.g. 0,1,2")
    t = time.perf_counter()
    configs = [_grip_config(args, ",".join(map(str, st.contacts)), seed) for st in styles for seed in seeds]
    out, results = args.out, args.results
    if args.hand != "standard":  # one folder per hand
        out, results = os.path.join(out, args.hand), os.path.join(results, args.hand)
    rows = run_grip_all(configs, out, overwrite=args.overwrite, results_dir=results)
    for s, score, norm in rows:
        print(f"{s:>10}  best score (mean of {len(seeds)} seeds) {score:.5f}  normalized {norm:.3f}")
    print(f"{len(configs)} runs ({len(styles)} styles × {len(seeds)} seeds) in {time.perf_counter() - t:.0f} s; "
          f"comparison in {results}/")
    return 0


def cmd_bench_train(args: argparse.Namespace) -> int:
    from mjx_chop.bench import train as bench_train

    bench_train.run(args.impl, args.out, command=_command(), rounds=args.rounds)
    return 0


def cmd_bench_robustness(args: argparse.Namespace) -> int:
    from mjx_chop.bench import robustness

    if args.envs < 1:
        raise ConfigError(f"--envs={args.envs} must be ≥ 1")
    robustness.run(num_envs=args.envs, out=args.out, command=_command())
    return 0


def cmd_tracking_learns(args: argparse.Namespace) -> int:
    from mjx_chop.bench import learning

    learning.run(args.budget, args.seed, args.out, command=_command())
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """K settings × S seeds of one contact parameter trained as one compiled program."""
    import mjx_chop
    from mjx_chop.jobs import sweep

    mjx_chop.enable_compilation_cache()
    values = args.values if args.values is not None else sweep.PAPER_VALUES.get(args.param)
    if values is None:
        raise ConfigError(f"--values is required for --param {args.param} (the paper's values exist for "
                          f"{', '.join(sweep.PAPER_VALUES)})")
    seeds = tuple(_int_seed(s) for s in args.seeds.split(",") if s.strip())
    cfg = sweep.SweepConfig(param=args.param, values=tuple(map(_freeze, sweep.parse_values(args.param, values))),
                            task=args.task, seeds=seeds, budget=args.budget, impl=args.impl, style=args.style,
                            envs_per_group=args.envs_per_group, num_epochs=args.epochs)
    cfg.validate()
    out = args.out or os.path.join("runs", "sweeps", *(("relocate",) if args.task == "relocate" else ()), args.param)
    sweep.run_sweep(cfg, out, results_dir=args.results, overwrite=args.overwrite, stop_after=args.stop_after,
                    throughput=not args.no_throughput, command=_command(), log=lambda m: print(m, flush=True))
    return 0


def _freeze(v):
    return tuple(v) if isinstance(v, list) else v


def _command() -> str:
    return "mjx-chop " + " ".join(sys.argv[1:])


def _int_seed(seed: str) -> int:
    try:
        return int(seed)
    except ValueError:
        raise ConfigError(f"--seed={seed!r} is not an integer") from None


def _seed_arg(text: str) -> int:
    """argparse type of every --seed: an integer (argparse exits 2 with this message otherwise)."""
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seed={text!r} is not an integer") from None


def cmd_plan(args: argparse.Namespace) -> int:
    """Grasp selection, paths and the 100 Hz trajectory for one or more relocations (or a throw)."""
    import mjx_chop
    from mjx_chop.planner.run import parse_vec, run_plan

    mjx_chop.enable_compilation_cache()
    sizes = None if args.sizes is None else tuple(float(x) for x in args.sizes.split(","))
    summaries = run_plan(object_type=args.object, sizes=sizes, at=parse_vec(args.at, 2, "at"), yaw=args.yaw,
                         target=parse_vec(args.target, 2, "target"), target_z=args.target_z, throw=args.throw,
                         sequence=args.sequence, budget=args.budget, seed=args.seed, out_dir=args.out,
                         render=not args.no_render, gif=args.gif, repeat=args.repeat,
                         breakdown=not args.no_breakdown)
    ok = sum(s["status"] == "ok" for s in summaries)
    print(f"{ok} of {len(summaries)} plans ok")
    # A given query must plan; random ones report their statuses and fail only if none planned.
    given = args.object is not None
    return 0 if (ok == len(summaries) or (not given and ok > 0)) else 1


def cmd_planner_data(args: argparse.Namespace) -> int:
    import mjx_chop
    from mjx_chop.planner.datasets import PlannerDataConfig, make_data

    mjx_chop.enable_compilation_cache()
    stats = make_data(PlannerDataConfig(seed=args.seed), args.out)
    print(f"PSO labels {stats['pso_s']:.1f} s ({stats['distinct_bins']} distinct bins), arm-IK labels "
          f"{stats['ik_labels_s']:.1f} s (reachable {100 * stats['reachable_fraction']:.1f} %); written to {args.out}/")
    return 0


def cmd_planner_train(args: argparse.Namespace) -> int:
    import mjx_chop
    from mjx_chop.planner.datasets import PlannerDataConfig, train_networks

    mjx_chop.enable_compilation_cache()
    rep = train_networks(PlannerDataConfig(seed=args.seed), args.data)
    c, r = rep["config_net"], rep["reach_net"]["heldout"]
    print(f"configuration net: held-out top-10 within one bin {100 * c['heldout_top10_within_one_bin']:.1f} % "
          f"(top-1 {100 * c['heldout_top1_within_one_bin']:.1f} %), {c['n_heldout']} objects")
    print(f"reachability net: held-out agreement with the arm IK {100 * r['agreement']:.1f} % (reachable recall "
          f"{100 * r['true_positive_rate']:.1f} %, always-unreachable baseline "
          f"{100 * r['always_unreachable_baseline']:.1f} %)")
    return 0


def cmd_tasks(args: argparse.Namespace) -> int:
    """Relocation tasks from the task distribution, planned in batches: npz + JSON index."""
    import mjx_chop
    from mjx_chop.planner.plan import BUDGETS, Planner
    from mjx_chop.planner.tasks import TaskDistribution, generate, save_tasks

    mjx_chop.enable_compilation_cache()
    if args.budget not in BUDGETS:
        raise unknown("planner budget", args.budget, BUDGETS)
    dist = TaskDistribution()
    batch = generate(Planner.from_shipped(BUDGETS[args.budget]), args.n, args.seed, dist, args.chunk, progress=True)
    npz, index = save_tasks(args.out, batch, dist, args.seed, " ".join(sys.argv))
    print(f"{int(round(batch['planned_share'] * args.n))} of {args.n} queries planned "
          f"({100 * batch['planned_share']:.1f} %; {batch['status_counts']}), {batch['plans_per_s']:.0f} plans/s "
          f"batched ({batch['chunk']} per call, first call {batch['first_call_s']:.0f} s); written {npz}, {index}")
    return 0


def cmd_relocate(args: argparse.Namespace) -> int:
    """Train and evaluate the relocation controller of one style (cpu or paper budget)."""
    import mjx_chop
    from mjx_chop.jobs import relocate

    mjx_chop.enable_compilation_cache()
    cfg = relocate.RelocateRunConfig(style=args.style, budget=args.budget, seed=_int_seed(args.seed),
                                     train_tasks=args.train_tasks, eval_tasks=args.eval_tasks, num_epochs=args.epochs,
                                     grip_source=args.grip_source)
    cfg.validate()
    out = args.out or os.path.join("runs", "relocate", args.style)
    results = args.results or os.path.join(RESULTS_DIR, "relocate", args.style)
    rec = relocate.run_relocate(cfg, out, results, overwrite=args.overwrite, command=_command(),
                                stop_after=args.stop_after, sequences=args.sequences)
    if "policy_success" in rec:
        carried = "".join(f", {who} carried {share:.2f}" for who, share in
                          (("policy", rec.get("policy_carried_share")), ("open loop", rec.get("open_loop_carried_share")))
                          if share is not None)
        print(f"success on {rec['tasks']} held-out tasks (mean of {rec.get('eval_replays', 1)} replays): policy "
              f"{rec['policy_success']:.2f}, open-loop plan {rec['open_loop_success']:.2f}{carried} "
              f"({rec['total_wall_s']:.0f} s; {rec['samples_per_s']:,.0f} samples/s); written {results}")
    return 0


def cmd_relocation_grip(args: argparse.Namespace) -> int:
    """Ship the grip a finished relocation run chose as its hand's stored relocation grip."""
    import mjx_chop
    from mjx_chop.jobs import relocate

    mjx_chop.enable_compilation_cache()
    got = relocate.export_grip(args.run, args.out, command=_command())
    print(f"grip candidate {got['candidate']} of {args.run} (x = {got['x_m']} m) written {got['path']}")
    return 0


def cmd_play(args: argparse.Namespace) -> int:
    """Reload a relocation run's policy and render one held-out task, or a grip run's best
    policy and its maneuvers."""
    from mjx_chop.jobs import relocate

    if os.path.exists(os.path.join(args.run, "best_policy.msgpack")):
        import mjx_chop
        from mjx_chop.jobs.grip import play_grip

        mjx_chop.enable_compilation_cache()
        got = play_grip(args.run, args.out)
        print(f"grip run {args.run}: evaluation {got['evaluation']} replayed, score {got['score']:.5f} "
              f"(recorded {got['recorded_score']:.5f}); written {got['gif']}")
        return 0
    out = relocate.play(args.run, args.out, args.task)
    print(f"task {args.task}: {'success' if out['success'] else 'failure'} (object {out['distance_m']:.3f} m from its "
          f"goal); written {out['gif']}")
    return 0


def cmd_bench_plan(args: argparse.Namespace) -> int:
    from mjx_chop.bench import plan as bench_plan

    bench_plan.run(args.queries, args.out, args.budget)
    return 0


def cmd_bench_distributed(args: argparse.Namespace) -> int:
    """Data-parallel PPO over N local processes vs one process (or one worker's part of it)."""
    import mjx_chop
    from mjx_chop.bench import distributed as bench_distributed
    from mjx_chop.sim.backends import IMPLS

    if args.impl not in IMPLS:
        raise unknown("impl", args.impl, IMPLS)
    mjx_chop.enable_compilation_cache()
    if args.worker:
        bench_distributed.worker(args.worker, tiny=args.tiny, sync=args.sync, impl=args.impl)
        return 0
    out = args.out or (_BENCH_DISTRIBUTED if args.impl == "c" else _BENCH_DISTRIBUTED.replace(".json", f"_{args.impl}.json"))
    bench_distributed.run(args.compare, None if args.tiny and not args.out else out, tiny=args.tiny,
                          command=_command(), impl=args.impl)
    return 0


_BENCH_DISTRIBUTED = os.path.join(RESULTS_DIR, "bench_distributed.json")
# commands that run on several processes (``mjx-chop --processes N …``); the others refuse it
MULTI_PROCESS_COMMANDS = ("relocate", "grip", "grip-all", "sweep", "bench-distributed")


def _simple(sub, name: str, text: str, fn, *options: tuple) -> argparse.ArgumentParser:
    """A command whose options are given as (flags, add_argument keywords) pairs."""
    s = sub.add_parser(name, help=text)
    for flags, kw in options:
        s.add_argument(*flags, **kw)
    s.set_defaults(fn=fn)
    return s


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mjx-chop", description=__doc__)
    p.add_argument("--processes", type=int, default=1,
                   help="run the command as N processes on this machine (JAX distributed runtime over 127.0.0.1; "
                        f"{', '.join(MULTI_PROCESS_COMMANDS)}); across hosts set MJX_CHOP_COORDINATOR, "
                        "MJX_CHOP_NUM_PROCESSES, MJX_CHOP_PROCESS_ID on each (README: several processes)")
    sub = p.add_subparsers(dest="command", required=True)
    sub_parser = sub.add_parser

    def add_parser(name: str, **kw):  # every command's --help shows its defaults
        return sub_parser(name, formatter_class=argparse.ArgumentDefaultsHelpFormatter, **kw)

    sub.add_parser = add_parser
    s = sub.add_parser("models", help="build every morphology; print counts; --export writes MJCF")
    s.add_argument("--morphology", default="all", help="comma list or 'all' (standard, long, large, trifinger)")
    s.add_argument("--json", action="store_true", help="print JSON")
    s.add_argument("--export", metavar="DIR", help="write scene_<morphology>.xml files here")
    s.set_defaults(fn=cmd_models)
    hand = (("--hand",), {"default": "standard", "help": "hand morphology: standard, long, large, trifinger"})
    _simple(sub, "styles", "the valid gripping styles of a hand (paper §5.2 pruning)", cmd_styles, hand,
            (("--json",), {"action": "store_true", "help": "print JSON"}))
    s = sub.add_parser("pose", help="grip-pose IK for one style: JSON + PNG + a hold check")
    s.add_argument("style", help="'1,1,1,2,0', '11120' or a name (standard, forsaken-pinky, ...)")
    s.add_argument("--x", default=None, help="contact positions, m from the stick's rear end, one per touching finger")
    s.add_argument("--hand", default="standard", help="hand morphology: standard, long, large, trifinger")
    s.add_argument("--hold", type=float, default=2.0, help="seconds of the physical hold check")
    s.add_argument("--out-dir", default=os.path.join("runs", "poses"), help="folder for pose_<hand>_<style>.{json,png}")
    s.set_defaults(fn=cmd_pose)
    s = sub.add_parser("poses", help="IK for every style at default x: contact sheet PNG + JSON + hold drift")
    s.add_argument("--hand", default="standard", help="hand morphology: standard, long, large, trifinger")
    s.add_argument("--hold", type=float, default=2.0, help="seconds of the passive hold check")
    s.add_argument("--search", type=int, default=17,
                   help="IK candidates near default x tried when a style's default pose drops a stick (1: none; "
                        "17 reuses the all-styles IK compile)")
    s.add_argument("--out", default=os.path.join(RESULTS_DIR, "poses_standard.png"),
                   help="a .png file: the contact sheet (the JSON goes beside it, same stem)")
    s.set_defaults(fn=cmd_poses)
    _simple(sub, "keyframes", "ship the grip IK pose that the scene keyframe starts from", cmd_keyframes, hand,
            (("--style",), {"default": "standard", "help": "the style whose IK grip becomes the keyframe"}),
            (("--x",), {"default": None, "help": "contact positions (m from each stick's rear end), comma list: one per "
                                                 "touching finger or one per finger; default: the style's default x"}))
    _simple(sub, "bench-ik", "IK for all styles × candidates in one call vs one at a time", cmd_bench_ik, hand,
            (("--candidates",), {"type": int, "default": 16, "help": "random contact candidates per style"}),
            (("--out",), {"default": os.path.join(RESULTS_DIR, "bench_ik.json"), "help": "JSON file"}))
    _simple(sub, "bench-feasible", "share of grip-BO evaluations whose IK reaches every contact, feasible pool vs box",
            cmd_bench_feasible, (("--hands",), {"default": "standard,long,large", "help": "comma-separated hands"}),
            (("--evals",), {"type": int, "default": 10, "help": "BO evaluations per style"}),
            (("--pool",), {"type": int, "default": 256, "help": "IK-checked draws in the feasible pool"}),
            (("--out",), {"default": os.path.join(RESULTS_DIR, "bench_feasible.json"), "help": "JSON file"}))
    _simple(sub, "render", "render the grip keyframe to a PNG", cmd_render,
            (("--morphology",), {"default": "standard", "help": "hand morphology"}),
            (("--out",), {"default": os.path.join(RESULTS_DIR, "grip_standard.png"), "help": "PNG file"}))
    s = sub.add_parser("demo", help="models, a simulated batch, the benchmark line and a PNG")
    s.add_argument("--impl", default=None, help="jax, warp or c (default: c on CPU, jax on GPU)")
    s.add_argument("--batch", type=int, default=64, help="envs in the batch")
    s.add_argument("--steps", type=int, default=100, help="control steps (100 Hz)")
    s.add_argument("--seed", type=_seed_arg, default=0, help="integer seed (default 0)")
    s.add_argument("--out", default=os.path.join(RESULTS_DIR, "demo_grip.png"), help="PNG file")
    s.set_defaults(fn=cmd_demo)
    for name, helptext in (("grip", "optimize one style's grip: BO over x, PPO evaluations (paper Alg. 1)"),
                           ("grip-all", "every style (or --styles), then the comparison plot")):
        s = sub.add_parser(name, help=helptext)
        if name == "grip":
            s.add_argument("style", nargs="?", default="standard", help="'1,1,1,2,0', '11120' or a name")
        else:
            s.add_argument("--styles", default=None,
                           help="';'-separated styles, or 'all' for the 17 (default: the paper's five named styles)")
            s.add_argument("--seeds", default="0,1,2", help="comma-separated integer seeds (default 0,1,2)")
            s.add_argument("--results", default=os.path.join(RESULTS_DIR, "grip"),
                           help="folder of comparison.{png,csv,json}")
        s.add_argument("--budget", default="cpu", help="cpu (minutes here) or paper (SPEC §5, for a GPU)")
        s.add_argument("--hand", default="standard", help="hand morphology: standard, long, large, trifinger")
        if name == "grip":
            s.add_argument("--seed", type=_seed_arg, default=0, help="integer seed (default 0)")
        s.add_argument("--evals", type=int, default=None, help="BO evaluations (default 10)")
        s.add_argument("--batch", type=int, default=1, help="candidates trained together per BO round")
        s.add_argument("--epochs", type=int, default=None, help="override the budget's PPO epochs")
        s.add_argument("--impl", default=None, help="physics backend: c, jax or warp (default: c on CPU)")
        s.add_argument("--hand-reference", default="physical", choices=("physical", "ik", "static"),
                       help="q̃_hand: opened as in physics (searched per candidate), by the grip IK, or still")
        s.add_argument("--out", default=os.path.join("runs", "grip"), help="run folder (one sub-folder per style)")
        s.add_argument("--overwrite", action="store_true", help="replace an existing run instead of resuming")
        s.set_defaults(fn=cmd_grip if name == "grip" else cmd_grip_all)
    out = lambda default, text="JSON file": (("--out",), {"default": os.path.join(RESULTS_DIR, default), "help": text})  # noqa: E731
    seed = (("--seed",), {"type": _seed_arg, "default": 0, "help": "integer seed"})
    _simple(sub, "bench-train", "trainer samples/s vs raw env steps/s at the same batch", cmd_bench_train,
            (("--impl",), {"default": "c", "help": "comma list of backends"}),
            (("--rounds",), {"type": int, "default": 3, "help": "interleaved timing rounds; each rate is its median round"}),
            out("bench_train.json"))
    _simple(sub, "bench-robustness", "share of held grips that keep the sticks vs PD-target noise σ", cmd_bench_robustness,
            (("--envs",), {"type": int, "default": 64, "help": "sims per setting and σ"}), out("grip_robustness.json"))
    _simple(sub, "tracking-learns", "train the tracking PPO on the standard grip; trained vs zero-action score",
            cmd_tracking_learns, (("--budget",), {"default": "cpu", "help": "cpu or paper"}), seed,
            out("tracking_learns.json", "JSON file (the curve PNG goes beside it)"))
    s = sub.add_parser("plan", help="plan a relocation (random, given, a --sequence, or a --throw)")
    s.add_argument("--object", choices=("sphere", "capsule", "box"), help="object type (default: random)")
    s.add_argument("--sizes", help="comma list in m: sphere r; capsule r,length; box w,l,h")
    s.add_argument("--at", help="object x,y on the table (m)")
    s.add_argument("--yaw", type=float, default=0.0, help="object yaw (rad)")
    s.add_argument("--target", help="target x,y (m); for --throw the landing point")
    s.add_argument("--target-z", type=float, default=None, help="target CoM height (m); default: resting")
    s.add_argument("--throw", action="store_true", help="throw the object to the target")
    s.add_argument("--sequence", type=int, default=1, help="number of consecutive relocations")
    s.add_argument("--budget", default="fast", help="fast (real time) or fine")
    s.add_argument("--seed", type=_seed_arg, default=0, help="integer seed (default 0)")
    s.add_argument("--repeat", type=int, default=20, help="timed calls per plan for the latency")
    s.add_argument("--no-render", action="store_true", help="skip the playback pictures")
    s.add_argument("--no-breakdown", action="store_true", help="skip the per-stage latency (3 more compiles)")
    s.add_argument("--gif", action="store_true", help="also write a playback GIF")
    s.add_argument("--out", default=os.path.join(RESULTS_DIR, "plan"), help="folder for plan_NN.{npz,json,png}")
    s.set_defaults(fn=cmd_plan)
    _simple(sub, "planner-data", "PSO grasp labels and arm-IK reachability labels (deterministic)", cmd_planner_data,
            seed, out("planner", "folder for the label datasets"))
    _simple(sub, "planner-train", "train both grasping-model networks; writes the shipped weights", cmd_planner_train,
            seed, (("--data",), {"default": os.path.join(RESULTS_DIR, "planner"), "help": "folder with the label datasets"}))
    _simple(sub, "bench-plan", "planner latency p50/p95, stages, compile, vs a numpy/scipy baseline", cmd_bench_plan,
            (("--queries",), {"type": int, "default": 20, "help": "random planning queries"}),
            (("--budget",), {"default": "fast", "help": "planner budget: fast or fine"}), out("bench_plan.json"))
    _simple(sub, "tasks", "relocation tasks from the task distribution, planned in batches (npz + JSON index)",
            cmd_tasks, (("--n",), {"type": int, "default": 100, "help": "queries to plan"}),
            (("--chunk",), {"type": int, "default": 64, "help": "queries per batched planner call"}),
            (("--budget",), {"default": "fast", "help": "planner budget: fast or fine"}), seed,
            (("--out",), {"default": os.path.join(RESULTS_DIR, "tasks"), "help": "folder for tasks.{npz,json}"}))
    s = sub.add_parser("sweep", help="contact-parameter sweep: K settings × S seeds trained as one program")
    s.add_argument("--param", required=True, help="solimp, impratio, friction, solref or noslip")
    s.add_argument("--values", default=None,
                   help="JSON list of settings, e.g. '[0.5, 1, 2]' or '[[0.9, 0.95, 0.001]]' (solimp: d0, dwidth, "
                        "width m); default for solimp and impratio: the paper's")
    s.add_argument("--task", default="grip",
                   help="grip (the style's open-close maneuvers) or relocate (the relocation run's planned tasks; "
                        "one process)")
    s.add_argument("--style", default="standard", help="gripping style name or tuple (default standard)")
    s.add_argument("--seeds", default="0,1", help="comma list of integer seeds (default 0,1)")
    s.add_argument("--budget", default="cpu", help="cpu or paper (the PPO settings of each group)")
    s.add_argument("--impl", default=None, help="backend: c (default on CPU) or jax")
    s.add_argument("--envs-per-group", type=int, default=None, help="envs per setting×seed (cpu default 32)")
    s.add_argument("--epochs", type=int, default=None, help="epochs (default: the budget's)")
    s.add_argument("--out", default=None, help="run folder: config, checkpoint (default runs/sweeps/PARAM; task relocate: runs/sweeps/relocate/PARAM)")
    s.add_argument("--results", default=None, help="folder for sweep.json/.png/.md (default: the run folder)")
    s.add_argument("--overwrite", action="store_true", help="start over instead of resuming")
    s.add_argument("--stop-after", type=int, default=None, help="stop after N jitted calls (resume later)")
    s.add_argument("--no-throughput", action="store_true", help="skip the one-program vs one-after-another timing")
    s.set_defaults(fn=cmd_sweep)
    s = sub.add_parser("relocate", help="train and evaluate a relocation controller (planned tasks, PPO)")
    s.add_argument("--style", default="standard", help="gripping style name or tuple (default standard)")
    s.add_argument("--budget", default="cpu", help="cpu or paper")
    s.add_argument("--seed", default="0", help="integer seed")
    s.add_argument("--train-tasks", type=int, default=64, help="planned training tasks (default 64)")
    s.add_argument("--eval-tasks", type=int, default=50, help="held-out tasks for the success rate (default 50)")
    s.add_argument("--epochs", type=int, default=None, help="PPO epochs (default: the budget's)")
    s.add_argument("--out", default=None, help="run folder (default runs/relocate/STYLE)")
    s.add_argument("--results", default=None, help="results folder (default experiments/results/relocate/STYLE)")
    s.add_argument("--overwrite", action="store_true", help="start over instead of resuming")
    s.add_argument("--stop-after", type=int, default=None, help="stop after N jitted calls (resume later)")
    s.add_argument("--sequences", type=int, default=20,
                   help="consecutive-relocation sequences of 8 evaluated, replanned from the simulation (default 20; 0: none)")
    s.add_argument("--grip-source", default="auto",
                   help="auto (default: the hand's shipped relocation grip where it is of this style, else the IK "
                        "search), shipped or search")
    s.set_defaults(fn=cmd_relocate)
    s = sub.add_parser("relocation-grip", help="ship the grip a finished relocation run chose (the machine that made it)")
    s.add_argument("run", help="run folder of `mjx-chop relocate` (e.g. runs/relocate/standard)")
    s.add_argument("--out", default=None, help="JSON path (default the package's control/data/relocation_grip_HAND.json)")
    s.set_defaults(fn=cmd_relocation_grip)
    s = sub.add_parser("play", help="render a relocation run's policy on one held-out task, or a grip run's best policy")
    s.add_argument("run", help="run folder of `mjx-chop relocate` (e.g. runs/relocate/standard) or of `mjx-chop grip` "
                               "(e.g. runs/grip/standard)")
    s.add_argument("--task", type=int, default=0, help="held-out task index (relocation; default 0)")
    s.add_argument("--out", default=None, help="GIF path (default RUN/play_taskK.gif, grip: RUN/play.gif)")
    s.set_defaults(fn=cmd_play)
    s = sub.add_parser("bench-distributed", help="data-parallel PPO on N local processes vs one process (ratio, same result)")
    s.add_argument("--compare", type=int, default=2, help="processes of the multi-process run")
    s.add_argument("--tiny", action="store_true", help="the test suite's tiny trainer and task (seconds)")
    s.add_argument("--worker", default=None, metavar="OUT", help=argparse.SUPPRESS)
    s.add_argument("--sync", default="gradients", help=argparse.SUPPRESS)
    s.add_argument("--impl", default="c", help="backend: c (native, default), jax or warp (MJX, each process on "
                   "its first local device)")
    s.add_argument("--out", default=None, help="JSON file (default experiments/results/bench_distributed.json, "
                   "bench_distributed_IMPL.json for MJX; not written with --tiny unless given)")
    s.set_defaults(fn=cmd_bench_distributed)
    s = sub.add_parser("bench-sim", help="env-steps/s per backend and batch vs native MuJoCo")
    s.add_argument("--impl", default="c,jax", help="comma list of backends")
    s.add_argument("--quick", action="store_true", help="two batch sizes per backend")
    s.add_argument("--out", default=os.path.join(RESULTS_DIR, "bench_sim.json"), help="JSON file")
    s.set_defaults(fn=cmd_bench_sim)
    return p


def _strip_processes(argv: Sequence[str]) -> list[str]:
    """argv without the global ``--processes N`` / ``--processes=N``."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--processes":
            skip = True
        elif not a.startswith("--processes="):
            out.append(a)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    # Progress lines of long runs reach a log file or a pipe (| tee) as they are printed, not in
    # blocks when Python's buffer fills.
    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(line_buffering=True)
    try:
        from mjx_chop import distributed

        if args.processes != 1 or distributed.requested() is not None:
            if args.command not in MULTI_PROCESS_COMMANDS:
                raise ConfigError(f"{args.command!r} runs on one process; several processes run: "
                                  f"{', '.join(MULTI_PROCESS_COMMANDS)}")
            if args.processes < 1:
                raise ConfigError(f"--processes={args.processes} must be ≥ 1")
            if args.processes > 1 and distributed.requested() is None:  # start them here, on 127.0.0.1
                return distributed.launch_local(_strip_processes(argv), args.processes)
            distributed.initialize()  # before any array: the CPU collectives are chosen at backend start
        mjx_chop.import_mjx_quietly()
        return int(args.fn(args) or 0)
    except ConfigError as e:
        print(f"mjx-chop: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
