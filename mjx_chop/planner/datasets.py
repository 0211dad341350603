"""Deterministic data generation and training for the grasping model (``make planner-data``,
``make planner-train``).

Data (npz, no pickle) under ``out_dir``:
* ``grasp_labels.npz``: objects (kind, sizes) and their PSO-optimal Euler angles, cost and bin,
  for ``n_objects`` training objects (paper: 100) and ``n_heldout_objects`` held-out ones;
* ``reach_labels.npz``: lower-stick poses (centre, rotation) and the arm-IK reachability label,
  ``n_poses`` for training (paper: 10 000) and ``n_heldout_poses`` held out.
Training writes the shipped weights (``planner/data/*.msgpack`` + JSON) and
``out_dir/planner_training.{json,png}`` with the measured accuracies and loss curves.
"""
from __future__ import annotations

import dataclasses
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.planner import networks as N
from mjx_chop.planner.grasp import (EulerGrid, GraspGeometry, GraspWeights, ObjectShape, PSOConfig,
                                    optimize_grasps, sample_shapes, shape_features)
from mjx_chop.planner.reach import GripFrame, label_reachability, reach_features, sample_stick_poses

DEFAULT_OUT = os.path.join("experiments", "results", "planner")


@dataclasses.dataclass(frozen=True)
class PlannerDataConfig:
    seed: int = 0
    morphology: str = "standard"
    n_objects: int = 100  # paper
    n_heldout_objects: int = 300
    n_poses: int = 10_000  # paper
    n_heldout_poses: int = 2_000
    pso: PSOConfig = PSOConfig()
    weights: GraspWeights = GraspWeights()
    grid: EulerGrid = EulerGrid()


def grasp_setup(morphology: str = "standard") -> tuple[GraspGeometry, GripFrame]:
    """The grasp geometry and grip frame of a morphology's default grip layout (host side)."""
    from mjx_chop.scene import SceneConfig
    from mjx_chop.scene.builder import build_spec
    from mjx_chop.scene.chopsticks import ChopsticksKinematics
    from mjx_chop.scene.layout import default_stick_layout

    _, info = build_spec(SceneConfig(morphology=morphology, objects=()))
    layout = default_stick_layout(info)
    geom = GraspGeometry.from_kinematics(ChopsticksKinematics.from_layout(layout), layout.radius)
    return geom, GripFrame.from_layout(layout)


def grasp_setup_from_poses(stick_pos: np.ndarray, stick_quat: np.ndarray, half_length: float,
                           radius: float) -> tuple[GraspGeometry, GripFrame]:
    """The grasp geometry and grip frame of a pair as a hand actually holds it: both sticks'
    centres (2, 3) m and quaternions (2, 4) in the palm frame (e.g. a settled grip), taken as
    φ = 0. A planner built on it puts the arm where this grip's lower stick reaches the plan."""
    from mjx_chop.rotations import quat_to_mat
    from mjx_chop.scene.chopsticks import ChopsticksKinematics

    kin = ChopsticksKinematics.from_poses(stick_pos, stick_quat, half_length)
    rot = np.asarray(quat_to_mat(jnp.asarray(stick_quat[1], jnp.float32)))
    frame = GripFrame(np.asarray(stick_pos[1], np.float32), rot.astype(np.float32), float(half_length))
    return GraspGeometry.from_kinematics(kin, radius), frame


def label_objects(key: jax.Array, n: int, geom: GraspGeometry, cfg: PlannerDataConfig) -> dict[str, np.ndarray]:
    k_obj, k_pso = jax.random.split(key)
    shapes = sample_shapes(k_obj, n)
    euler, cost = jax.jit(lambda k, s: optimize_grasps(k, s, geom, cfg.pso, cfg.weights))(k_pso, shapes)
    return {"kind": np.asarray(shapes.kind), "sizes": np.asarray(shapes.sizes), "euler": np.asarray(euler),
            "cost": np.asarray(cost), "bin": np.asarray(cfg.grid.index(euler))}


def label_poses(key: jax.Array, n: int, frame: GripFrame) -> dict[str, np.ndarray]:
    pos, rot = sample_stick_poses(key, n, frame.half_length)
    y = jax.jit(lambda p, r: label_reachability(frame, p, r))(pos, rot)
    return {"pos": np.asarray(pos), "rot": np.asarray(rot), "reachable": np.asarray(y)}


def make_data(cfg: PlannerDataConfig = PlannerDataConfig(), out_dir: str = DEFAULT_OUT) -> dict[str, float]:
    """Generate and save both label sets; returns timings (s) and the reachable fraction."""
    geom, frame = grasp_setup(cfg.morphology)
    keys = jax.random.split(jax.random.key(cfg.seed), 4)
    t0 = time.perf_counter()
    train_obj = label_objects(keys[0], cfg.n_objects, geom, cfg)
    held_obj = label_objects(keys[1], cfg.n_heldout_objects, geom, cfg)
    t1 = time.perf_counter()
    train_pose = label_poses(keys[2], cfg.n_poses, frame)
    held_pose = label_poses(keys[3], cfg.n_heldout_poses, frame)
    t2 = time.perf_counter()
    os.makedirs(out_dir, exist_ok=True)
    _save_npz(os.path.join(out_dir, "grasp_labels.npz"), train_obj, held_obj)
    _save_npz(os.path.join(out_dir, "reach_labels.npz"), train_pose, held_pose)
    return {"pso_s": t1 - t0, "ik_labels_s": t2 - t1, "reachable_fraction": float(train_pose["reachable"].mean()),
            "distinct_bins": int(len(np.unique(train_obj["bin"])))}


def _save_npz(path: str, train: dict, held: dict) -> None:
    arrays = {f"train_{k}": v for k, v in train.items()} | {f"heldout_{k}": v for k, v in held.items()}
    tmp = path + ".tmp.npz"
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


def _load_npz(path: str, split: str) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k[len(split) + 1:]: z[k] for k in z.files if k.startswith(split + "_")}


def config_net_topk_hits(params, grid: EulerGrid, shapes: ObjectShape, labels: np.ndarray, k: int = 10) -> np.ndarray:
    """(n,) bool: the network's top-k bins hold one within one bin of the label."""
    probs = N.apply(N.CONFIG_NET, params, shape_features(shapes))
    top = jax.lax.top_k(probs, k)[1]
    return np.asarray(jnp.any(grid.neighbours(top, jnp.asarray(labels)[:, None]), axis=-1))


def reach_metrics(params, pos: np.ndarray, rot: np.ndarray, y: np.ndarray) -> dict[str, float]:
    pred = np.asarray(N.apply(N.REACH_NET, params, reach_features(jnp.asarray(pos), jnp.asarray(rot)))) > 0.5
    y = y.astype(bool)
    return {"agreement": float(np.mean(pred == y)), "true_positive_rate": float(np.mean(pred[y])) if y.any() else 1.0,
            "true_negative_rate": float(np.mean(~pred[~y])), "reachable_fraction": float(y.mean()),
            "always_unreachable_baseline": float(np.mean(~y))}


def train_networks(cfg: PlannerDataConfig = PlannerDataConfig(), data_dir: str = DEFAULT_OUT,
                   weights_dir: str = N.DATA_DIR, log_every: int = 500) -> dict:
    """Train both networks from the saved labels, save weights + report; returns the report."""
    grid = cfg.grid
    g_train = _load_npz(os.path.join(data_dir, "grasp_labels.npz"), "train")
    g_held = _load_npz(os.path.join(data_dir, "grasp_labels.npz"), "heldout")
    r_train = _load_npz(os.path.join(data_dir, "reach_labels.npz"), "train")
    r_held = _load_npz(os.path.join(data_dir, "reach_labels.npz"), "heldout")
    key_c, key_r = jax.random.split(jax.random.key(cfg.seed + 1))

    def shapes(d):
        return ObjectShape(jnp.asarray(d["kind"]), jnp.asarray(d["sizes"]))

    t0 = time.perf_counter()
    c_params, c_curve = N.train(N.CONFIG_NET, key_c, shape_features(shapes(g_train)), jnp.asarray(g_train["bin"]),
                                log_every)
    t1 = time.perf_counter()
    x_r = reach_features(jnp.asarray(r_train["pos"]), jnp.asarray(r_train["rot"]))
    r_params, r_curve = N.train(N.REACH_NET, key_r, x_r, jnp.asarray(r_train["reachable"]), log_every)
    t2 = time.perf_counter()
    # Accuracy of the float16 weights as shipped.
    c_path = N.save(N.CONFIG_NET, c_params, os.path.join(weights_dir, "config_net.msgpack"), {})
    r_path = N.save(N.REACH_NET, r_params, os.path.join(weights_dir, "reach_net.msgpack"), {})
    c_params, r_params = N.load(N.CONFIG_NET, c_path), N.load(N.REACH_NET, r_path)
    report = {
        "config_net": {
            "train_top10_within_one_bin": float(config_net_topk_hits(c_params, grid, shapes(g_train), g_train["bin"]).mean()),
            "heldout_top10_within_one_bin": float(config_net_topk_hits(c_params, grid, shapes(g_held), g_held["bin"]).mean()),
            "heldout_top1_within_one_bin": float(config_net_topk_hits(c_params, grid, shapes(g_held), g_held["bin"], 1).mean()),
            "n_train": int(len(g_train["bin"])), "n_heldout": int(len(g_held["bin"])),
            "distinct_label_bins": int(len(np.unique(g_train["bin"]))), "train_s": t1 - t0,
        },
        "reach_net": {"train": reach_metrics(r_params, r_train["pos"], r_train["rot"], r_train["reachable"]),
                      "heldout": reach_metrics(r_params, r_held["pos"], r_held["rot"], r_held["reachable"]),
                      "n_train": int(len(r_train["reachable"])), "train_s": t2 - t1},
        "config": {"seed": cfg.seed, "morphology": cfg.morphology, "config_net": dataclasses.asdict(N.CONFIG_NET),
                   "reach_net": dataclasses.asdict(N.REACH_NET), "pso": dataclasses.asdict(cfg.pso),
                   "grasp_weights": dataclasses.asdict(cfg.weights), "grid": dataclasses.asdict(grid)},
    }
    for spec, path in ((N.CONFIG_NET, c_path), (N.REACH_NET, r_path)):
        N.save(spec, N.load(spec, path), path, {"report": report[spec.name], "config": report["config"]})
    from mjx_chop.io import provenance, write_json

    write_json({**report, "provenance": provenance(config=report["config"])},
               os.path.join(data_dir, "planner_training.json"))
    _plot_curves(c_curve, r_curve, os.path.join(data_dir, "planner_training.png"))
    return report


def _plot_curves(c_curve: np.ndarray, r_curve: np.ndarray, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    for ax, curve, title in ((axes[0], c_curve, "configuration net (cross-entropy)"),
                             (axes[1], r_curve, "reachability net (binary CE)")):
        ax.plot(curve, lw=0.6)
        ax.set_yscale("log")
        ax.set_xlabel("step")
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path + ".tmp.png", dpi=110)
    plt.close(fig)
    os.replace(path + ".tmp.png", path)
