"""The same planner without JAX: numpy + scipy, one thread of Python — the baseline of
``make bench-plan`` (what a straightforward implementation like the paper's costs).

Same weights, grid, candidate geometry, path cost (length + clog barrier at the same samples),
starts and iteration cap (scipy L-BFGS-B with finite-difference gradients), and the arm IK with
continuity at every 100 Hz step. It plans relocations (no throws).
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from mjx_chop.planner import arm_ik as jax_arm_ik
from mjx_chop.planner.grasp import rest_height as _rest_height_jax
from mjx_chop.planner.plan import Planner, PlanQuery
from mjx_chop.planner.reach import CUBOID_LOWER, CUBOID_UPPER
from mjx_chop.scene.builder import FOREARM, SHOULDER_POS, UPPER_ARM


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _axis_angle(axis, angle):
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def _quat_to_mat(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _mat_to_quat(r):
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(r).reshape(-1))
    return q


def _slerp(a, b, t):
    dot = float(np.dot(a, b))
    if dot < 0:
        b, dot = -b, -dot
    theta = np.arccos(min(dot, 1.0))
    if theta < 1e-4:
        q = (1 - t) * a + t * b
    else:
        q = (np.sin((1 - t) * theta) * a + np.sin(t * theta) * b) / np.sin(theta)
    return q / np.linalg.norm(q)


def arm_ik(pos, rot, q_ref, n_swivel):
    """numpy port of ``planner.arm_ik.solve``: (q (7,), reachable)."""
    w = pos - np.asarray(SHOULDER_POS)
    d = np.linalg.norm(w)
    l1, l2 = UPPER_ARM, FOREARM
    if not (abs(l1 - l2) + 1e-6 <= d <= l1 + l2 - 1e-6):
        return q_ref, False
    elbow = -np.arccos(np.clip((d ** 2 - l1 ** 2 - l2 ** 2) / (2 * l1 * l2), -1, 1))
    v = np.array([l1, 0, 0]) + _ry(elbow) @ np.array([l2, 0, 0])
    v_hat, w_hat = v / np.linalg.norm(v), w / d
    cross = np.cross(v_hat, w_hat)
    s, c = np.linalg.norm(cross), np.dot(v_hat, w_hat)
    axis = cross / s if s > 1e-6 else np.array([0.0, 0.0, 1.0])
    base = _axis_angle(axis, np.arctan2(s, c))
    best, best_cost = None, np.inf
    for psi in np.linspace(-np.pi, np.pi, n_swivel, endpoint=False):
        sh = _axis_angle(w_hat, psi) @ base
        b = -np.arcsin(np.clip(sh[2, 0], -1, 1))
        a = np.arctan2(sh[1, 0], sh[0, 0])
        g = np.arctan2(sh[2, 1], sh[2, 2])
        wr = (sh @ _ry(elbow)).T @ rot
        p = np.arcsin(np.clip(wr[0, 2], -1, 1))
        r = np.arctan2(-wr[1, 2], wr[2, 2])
        y = np.arctan2(-wr[0, 1], wr[0, 0])
        q = np.array([a, b, g, elbow, r, p, y])
        if np.all(q >= jax_arm_ik.LOWER - 1e-6) and np.all(q <= jax_arm_ik.UPPER + 1e-6):
            cost = np.sum((q - q_ref) ** 2)
            if cost < best_cost:
                best, best_cost = q, cost
    return (q_ref, False) if best is None else (best, True)


def _stick_points(kin, phi: float) -> tuple[np.ndarray, np.ndarray]:
    """Tips (2, 3) and unit axes (2, 3) of both sticks in the lower stick's frame at opening φ."""
    r = _axis_angle(np.asarray(kin.hinge, float), phi)
    pivot = np.asarray(kin.pivot, float)
    upper_centre = pivot + r @ (np.asarray(kin.upper_pos0, float) - pivot)
    upper_axis = r @ _quat_to_mat(np.asarray(kin.upper_quat0, float))[:, 0]
    axes = np.stack([upper_axis, np.array([1.0, 0.0, 0.0])])
    tips = np.stack([upper_centre, np.zeros(3)]) + kin.half_length * axes
    return tips, axes


def _offsets(kin, phi: float) -> np.ndarray:
    tips, axes = _stick_points(kin, phi)
    return np.concatenate([tips, tips - 0.04 * axes])


def _mlp(params, x):
    layers = params["params"]
    names = sorted(layers, key=lambda k: int(k.split("_")[-1]))
    for i, name in enumerate(names):
        x = x @ np.asarray(layers[name]["kernel"]) + np.asarray(layers[name]["bias"])
        if i < len(names) - 1:
            x = np.tanh(x)
    return x


def _clog(z, z0):
    zc = np.maximum(z, 1e-4 * z0)
    out = np.where(z < z0, -((zc - z0) ** 2) / zc * np.log(zc / z0), 0.0)
    return out + np.where(z < 1e-4 * z0, 1e3 * (1e-4 * z0 - z) ** 2 / z0 ** 2, 0.0)


def plan_numpy(planner: Planner, query: PlanQuery, seed: int = 0) -> dict:
    """One relocation plan in numpy/scipy; returns status, path lengths and the step count."""
    cfg, geom, grid = planner.config, planner.geom, planner.grid
    config_params, reach_params = planner.params
    shape = query.shape
    kind = int(shape.kind)
    sizes = np.asarray(shape.sizes, float)
    feats = np.concatenate([np.eye(3)[kind], sizes / 0.02])
    logits = _mlp(config_params, feats)
    probs = np.exp(logits - logits.max())
    probs /= probs.sum()
    bins = np.argsort(-probs)[: cfg.top_k]
    obj_pos, tgt = np.asarray(query.object_pos, float), np.asarray(query.target_pos, float)
    yaw = float(query.object_yaw)
    stick_quat = np.asarray(query.stick_quat, float)
    frame_pos, frame_rot = np.asarray(planner.frame.pos, float), np.asarray(planner.frame.rot, float)
    scored = []
    for b in bins:
        e = np.asarray(grid.centre(int(b)), float)
        r_obj = _rz(e[0]) @ _ry(e[1]) @ _rx(e[2])
        rot = _rz(yaw) @ r_obj
        d = r_obj @ np.asarray(geom.tip_dir, float)
        s = _surface(kind, sizes, d)
        phi_touch = geom.opening(2 * s)
        tips = _stick_points(planner.kin, phi_touch)[0]
        pos = obj_pos - rot @ (0.5 * (tips[0] + tips[1]))
        pos6 = np.concatenate([rot[:, 0], rot[:, 1]])
        mid, half = 0.5 * (CUBOID_LOWER + CUBOID_UPPER), 0.5 * (CUBOID_UPPER - CUBOID_LOWER)
        p_reach = 1 / (1 + np.exp(-_mlp(reach_params, np.concatenate([(pos - mid) / half, pos6]))[0]))
        quat = _mat_to_quat(rot)
        theta = 2 * np.arccos(min(abs(float(np.dot(quat, stick_quat))), 1.0))
        score = np.log(max(probs[b], 1e-30)) + np.log(max(p_reach, 1e-30)) - cfg.continuity_gain * theta
        scored.append((score, pos, rot, quat, phi_touch))
    # best score first, the arm IK verifies (at most reach_candidates of them); the first that passes wins
    scored.sort(key=lambda c: -c[0])
    best = None
    for score, pos, rot, quat, phi_touch in scored[: cfg.reach_candidates]:
        palm_rot = rot @ frame_rot.T
        ok1 = arm_ik(pos - palm_rot @ frame_pos, palm_rot, np.zeros(7), cfg.n_swivel)[1]
        ok2 = arm_ik(pos + tgt - obj_pos - palm_rot @ frame_pos, palm_rot, np.zeros(7), cfg.n_swivel)[1]
        if ok1 and ok2:
            best = (score, pos, rot, quat, phi_touch)
            break
    if best is None:
        return {"status": "unreachable", "lengths": [0.0, 0.0], "n_steps": 0}
    _, grasp_pos, grasp_rot, grasp_quat, phi_touch = best
    rng = np.random.default_rng(seed)
    centres, radii = np.asarray(query.obstacles.centres, float), np.asarray(query.obstacles.radii, float)
    obj_in = grasp_rot.T @ (obj_pos - grasp_pos)
    offsets_open = _offsets(planner.kin, phi_touch + cfg.open_extra)
    offsets_open = np.concatenate([offsets_open, offsets_open[1:2]])
    offsets_carry = np.concatenate([_offsets(planner.kin, phi_touch - cfg.squeeze), obj_in[None]])
    r_obj = 0.98 * float(_rest_height_jax(shape))
    problems = [(np.asarray(query.stick_pos, float), grasp_pos, stick_quat, grasp_quat, offsets_open,
                 np.full(5, geom.stick_radius)),
                (grasp_pos, grasp_pos + tgt - obj_pos, grasp_quat, grasp_quat, offsets_carry,
                 np.r_[np.full(4, geom.stick_radius), r_obj])]
    controls, lengths = [], []
    t = np.linspace(0, 1, cfg.path_samples)
    basis = np.stack([(1 - t) ** 3, 3 * (1 - t) ** 2 * t, 3 * (1 - t) * t ** 2, t ** 3], -1)
    for p0, p3, q0, q3, offsets, rad in problems:
        rotated = np.stack([_quat_to_mat(_slerp(q0, q3, ti)) @ offsets.T for ti in t]).transpose(0, 2, 1)

        def cost(v):
            ctrl = np.stack([p0, v[:3], v[3:], p3])
            pos = basis @ ctrl
            pts = pos[:, None, :] + rotated
            clear = pts[..., 2] - rad
            if len(centres):
                dist = np.linalg.norm(pts[:, :, None, :] - centres, axis=-1) - radii - rad[:, None]
                clear = np.minimum(clear, dist.min(-1))
            length = np.sum(np.linalg.norm(np.diff(pos, axis=0), axis=-1))
            return length + np.mean(_clog(clear, cfg.margin)), length

        straight = np.concatenate([p0 + (p3 - p0) / 3, p0 + 2 * (p3 - p0) / 3])
        best_v, best_c = None, np.inf
        for k in range(cfg.path_starts):
            noise = 0 if k == 0 else rng.uniform(-0.5, 1.0, 6) * 0.1 * np.tile([0.3, 0.3, 1.0], 2)
            res = minimize(lambda v: cost(v)[0], straight + noise, method="L-BFGS-B",
                           options={"maxiter": cfg.path_iterations})
            if res.fun < best_c:
                best_v, best_c = res.x, res.fun
        controls.append(np.stack([p0, best_v[:3], best_v[3:], p3]))
        lengths.append(cost(best_v)[1])
    # 100 Hz sampling and arm IK with continuity.
    durations = [max(lengths[0] / cfg.speed, cfg.min_phase_s), cfg.close_s, max(lengths[1] / cfg.speed, cfg.min_phase_s),
                 cfg.release_s]
    n_steps = int(np.floor(sum(durations) / cfg.dt + 1e-6)) + 1
    q = np.asarray(query.arm_q, float)
    all_ok = True
    edges = np.cumsum([0.0] + durations)
    for k in range(n_steps):
        tk = min(k * cfg.dt, edges[-1])
        ph = min(int(np.searchsorted(edges, tk, side="right") - 1), 3)
        u = np.clip((tk - edges[ph]) / durations[ph], 0, 1)
        if ph == 0:
            b = np.array([(1 - u) ** 3, 3 * (1 - u) ** 2 * u, 3 * (1 - u) * u ** 2, u ** 3])
            pos, rot = b @ controls[0], _quat_to_mat(_slerp(stick_quat, grasp_quat, u))
        elif ph == 2:
            b = np.array([(1 - u) ** 3, 3 * (1 - u) ** 2 * u, 3 * (1 - u) * u ** 2, u ** 3])
            pos, rot = b @ controls[1], grasp_rot
        else:
            pos, rot = (controls[0][-1] if ph == 1 else controls[1][-1]), grasp_rot
        palm_rot = rot @ frame_rot.T
        q_new, ok = arm_ik(pos - palm_rot @ frame_pos, palm_rot, q, cfg.n_swivel)
        all_ok &= ok
        q = q_new if ok else q
    return {"status": "ok" if all_ok else "path leaves the arm's reach", "lengths": lengths, "n_steps": n_steps}


def _surface(kind: int, sizes: np.ndarray, d: np.ndarray) -> float:
    if kind == 0:
        return float(sizes[0])
    if kind == 1:
        r, a, dx = sizes[0], 0.5 * sizes[1], abs(d[0])
        s_side = r / np.sqrt(max(1 - dx ** 2, 1e-12))
        return float(s_side if s_side * dx <= a else a * dx + np.sqrt(max(a ** 2 * dx ** 2 - a ** 2 + r ** 2, 0.0)))
    return float(np.min(0.5 * sizes / np.maximum(np.abs(d), 1e-12)))
