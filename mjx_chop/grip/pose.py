"""Grip poses as records and pictures: IK results → full-scene qpos, JSON, rendered PNGs."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_chop.grip.ik import REACHED, GripIK, IKResult
from mjx_chop.grip.styles import Style
from mjx_chop.scene.builder import STICK_NAMES
from mjx_chop.scene.keyframe import grip_qpos, press_targets, soft_release


def solve_styles(ik: GripIK, styles: list[Style], x: np.ndarray | None = None) -> IKResult:
    """Solve one candidate per style in a single batched call (x: (S, N) or None for defaults)."""
    if x is None:
        x = np.stack([ik.default_x(s) for s in styles])
    x = np.stack([ik.check_x(s, xi) for s, xi in zip(styles, x)])
    sa = jax.tree.map(lambda *a: jnp.stack(a), *[ik.style_arrays(s) for s in styles])
    return ik.solve_batch(jnp.asarray(x, jnp.float32), sa)


def scene_qpos(m: mujoco.MjModel, ik: GripIK, q_hand: np.ndarray) -> np.ndarray:
    """qpos of ``m`` with the arm at the keyframe, the hand at ``q_hand`` and both sticks at the
    IK's stick layout relative to the palm."""
    return grip_qpos(m, ik.info, ik.layout, dict(zip(ik.kin.joint_names, map(float, q_hand))))


def pose_record(ik: GripIK, style: Style, x: np.ndarray, result: IKResult, index: int | None = None) -> dict:
    """JSON-ready record of one IK solution (``index`` selects it from a batched result)."""
    r = jax.tree.map(lambda a: np.asarray(a if index is None else a[index]), result)
    touching = list(style.touching)
    return {
        "style": str(style),
        "name": style.name,
        "hand": ik.info.hand.name,
        "x_m": {ik.fingers[i]: float(x[i]) for i in touching},
        "q_rad": {j: float(v) for j, v in zip(ik.kin.joint_names, r.q)},
        "residual_m": {ik.fingers[i]: float(r.residual[i]) for i in touching},
        "penetration_m": {ik.fingers[i]: float(r.penetration[i]) for i in touching},
        "clearance_m": {f: float(c) for f, c in zip(ik.fingers, r.clearance)},
        "contact_angle_rad": {ik.fingers[i]: float(r.theta[i]) for i in touching},
        "reached": bool(np.all(r.residual[touching] < REACHED)),
        "loss": float(r.loss),
        "stick_layout_palm": {
            "rear_m": ik.layout.rear.tolist(),
            "axis": ik.layout.axis.tolist(),
        },
    }


def hand_stick_penetration(m: mujoco.MjModel, qpos: np.ndarray, distmax: float = 0.01) -> dict:
    """Signed distances (native MuJoCo, ``mj_geomDistance``) at ``qpos`` over every contact pair
    of ``m`` between a hand geom (the palm's subtree) and a stick. Returns the deepest
    penetration ``max_segment_penetration_m`` (m, 0 when nothing penetrates), the geom that makes
    it, and how many pairs were measured."""
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    palm = m.body("palm").id
    in_hand = np.zeros(m.nbody, bool)
    for b in range(m.nbody):  # parents come before their children
        in_hand[b] = b == palm or (b > 0 and in_hand[m.body_parentid[b]])
    sticks = {m.geom(f"{s}_capsule").id for s in STICK_NAMES}
    fromto = np.zeros(6)
    worst, worst_geom, n = np.inf, "", 0
    for g1, g2 in zip(m.pair_geom1, m.pair_geom2):
        hand_geom = g2 if g1 in sticks else g1
        if not ({int(g1), int(g2)} & sticks) or not in_hand[m.geom_bodyid[hand_geom]]:
            continue
        dist = mujoco.mj_geomDistance(m, d, int(g1), int(g2), distmax, fromto)
        n += 1
        if dist < worst:
            worst, worst_geom = dist, m.geom(int(hand_geom)).name
    return {"max_segment_penetration_m": float(max(0.0, -worst)) if n else 0.0, "deepest_geom": worst_geom,
            "pairs_measured": n}


def render_pose(m: mujoco.MjModel, qpos: np.ndarray, width: int = 360, height: int = 360,
                label: str | None = None) -> np.ndarray:
    """Two close views of the hand holding the sticks side by side, (h, 2w, 3) uint8."""
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    palm = d.body("palm")
    rot = palm.xmat.reshape(3, 3)
    focus = palm.xpos + rot @ np.array([0.09, 0.0, -0.03])
    tiles = []
    with mujoco.Renderer(m, height, width) as r:
        for view in (np.array([0.3, 0.2, -1.0]), np.array([0.2, 1.0, -0.3])):  # palmar, radial (palm frame)
            v = rot @ (view / np.linalg.norm(view))
            cam = mujoco.MjvCamera()
            cam.lookat[:] = focus
            cam.distance = 0.32
            cam.azimuth = float(np.degrees(np.arctan2(-v[1], -v[0])))
            cam.elevation = float(np.degrees(np.arcsin(np.clip(-v[2], -1, 1))))
            r.update_scene(d, cam)
            tiles.append(r.render())
    image = np.concatenate(tiles, axis=1)
    if label:
        image = stamp_label(image, label)
    return image


def stamp_label(image: np.ndarray, text: str) -> np.ndarray:
    """Write ``text`` in the top-left corner (matplotlib's Agg canvas, no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h, w = image.shape[:2]
    fig = plt.figure(figsize=(w / 100, h / 100), dpi=100)
    fig.figimage(image, 0, 0)
    fig.text(0.01, 0.97, text, color="white", fontsize=11, va="top", family="monospace",
             bbox={"facecolor": "black", "alpha": 0.5, "pad": 2})
    fig.canvas.draw()
    out = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return out


def contact_sheet(images: list[np.ndarray], columns: int = 3) -> np.ndarray:
    """Tile equally sized images row-major, padding the last row with black."""
    h, w, c = images[0].shape
    rows = -(-len(images) // columns)
    sheet = np.zeros((rows * h, columns * w, c), np.uint8)
    for i, im in enumerate(images):
        r, k = divmod(i, columns)
        sheet[r * h:(r + 1) * h, k * w:(k + 1) * w] = im
    return sheet


def hold_drift(spec: mujoco.MjSpec, m: mujoco.MjModel, info, qpos: np.ndarray, style: Style,
               seconds: float = 2.0) -> np.ndarray:
    """Physical check in native MuJoCo, the way the scene keyframe is made: PD targets press each
    touching fingertip into its stick, the sticks are released softly from a weld
    (``keyframe.soft_release``), then the targets hold the pose for ``seconds``.

    Returns the (2,) displacement (m) of the stick tips over those ``seconds``.
    """
    ctrl = press_targets(m, info, qpos, style.contacts)
    d = mujoco.MjData(m)
    d.qpos[:] = soft_release(spec, qpos, ctrl)
    d.ctrl[:] = ctrl
    mujoco.mj_forward(m, d)
    tips0 = np.array([d.site(f"{s}_tip").xpos.copy() for s in STICK_NAMES])
    for _ in range(int(round(seconds / m.opt.timestep))):
        mujoco.mj_step(m, d)
    return np.linalg.norm(np.array([d.site(f"{s}_tip").xpos for s in STICK_NAMES]) - tips0, axis=1)


HOLD_BOUND = 0.02  # m of stick-tip drift over the hold that still counts as held
SEARCH_SHIFT = 0.004  # m: candidates move each contact up to this far towards the rear
SEARCH_MAX_PENETRATION = 0.0005  # m: a candidate deeper than this into a stick is not tried


def hold_search(ik: GripIK, spec: mujoco.MjSpec, m: mujoco.MjModel, style: Style, n_candidates: int = 17,
                seconds: float = 2.0, bound: float = HOLD_BOUND, seed: int = 0,
                x0: np.ndarray | None = None) -> dict:
    """Physical check with a small search: the IK pose at ``x0`` (default x) first; if its sticks
    drift more than ``bound`` m in ``seconds``, the IK poses of ``n_candidates − 1`` nearby x (each
    contact moved up to ``SEARCH_SHIFT`` towards the rear, seeded) are tried in order of residual,
    reached ones only (residual < 1 mm, penetration < 0.5 mm), until one holds.

    Why: without a noslip solver (MJX has none) a two- or three-point grip sits near the edge of
    creeping out, and whether it does flips with sub-millimetre changes of the pose (measured:
    batched vs single IK solves of the same style disagreed in the 7th digit and one held, the
    other dropped). ``n_candidates`` = the number of styles (17 on five fingers) reuses the
    all-styles IK compile. Returns a JSON-ready dict: held, x_m, drift_m (2,), residual_m (max),
    tried (hold simulations run), reached (candidates that reached their contacts), q_rad."""
    rng = np.random.default_rng(seed)
    touching = np.asarray(style.contacts) > 0
    base = ik.default_x(style) if x0 is None else np.asarray(x0, float)
    lo, hi = ik.x_range
    shifts = rng.uniform(0.0, SEARCH_SHIFT, (n_candidates - 1, len(base))) * touching
    xs = np.concatenate([base[None], np.clip(base[None] - shifts, lo, hi)])
    res = jax.tree.map(np.asarray, solve_styles(ik, [style] * n_candidates, xs))
    residual = np.where(touching, res.residual, 0.0).max(axis=1)
    penetration = np.where(touching, res.penetration, 0.0).max(axis=1)
    reached = (residual < REACHED) & (penetration < SEARCH_MAX_PENETRATION)
    order = [0] + [int(i) for i in np.argsort(residual) if i != 0 and reached[i]]
    best = None
    for tried, i in enumerate(order, start=1):
        drift = hold_drift(spec, m, ik.info, scene_qpos(m, ik, res.q[i]), style, seconds)
        if best is None or drift.max() < best[1].max():
            best = (i, drift)
        if drift.max() < bound:
            break
    i, drift = best
    return {"held": bool(drift.max() < bound), "x_m": {ik.fingers[k]: float(xs[i, k]) for k in np.flatnonzero(touching)},
            "drift_m": drift.tolist(), "residual_m": float(residual[i]), "tried": tried, "reached": int(reached.sum()),
            "q_rad": {j: float(v) for j, v in zip(ik.kin.joint_names, res.q[i])}}


def check_styles(ik, spec_red, m_red, m_full, styles, hold: float, search: int, log=print):
    """IK at default x for every style, the passive hold check (``hold`` s in the reduced scene)
    and, for a style that drops a stick, the hold search over ``search`` nearby candidates.
    Logs one table row per style; returns (240×240 images, pose records, number that hold)."""
    x = np.stack([ik.default_x(s) for s in styles])
    result = solve_styles(ik, styles, x)
    images, records = [], []
    log(f"{'style':<11} {'name':<16} {'max resid mm':>12} {'max pen mm':>10} {'hand pen mm':>11} {'min free clear mm':>17} "
        f"{'drift mm s1 s2':>16}  hold search (styles whose sticks drift > {1000 * HOLD_BOUND:.0f} mm at default x)")
    n_held = 0
    for i, s in enumerate(styles):
        rec = pose_record(ik, s, x[i], result, i)
        q = [rec["q_rad"][j] for j in ik.kin.joint_names]
        drift = hold_drift(spec_red, m_red, ik.info, scene_qpos(m_red, ik, q), s, hold)
        rec["hold_check"] = {"seconds": hold, "tip_drift_m": drift.tolist(), "held": bool(drift.max() < HOLD_BOUND)}
        search_text = "-"
        if drift.max() >= HOLD_BOUND and search > 1:
            found = hold_search(ik, spec_red, m_red, s, search, hold)
            rec["hold_search"] = found
            d1, d2 = (1000 * v for v in found["drift_m"])
            search_text = (f"held after {found['tried']} of {found['reached']} reached candidates: drift {d1:.1f} / "
                           f"{d2:.1f} mm, residual {1000 * found['residual_m']:.2f} mm" if found["held"]
                           else f"none of {found['tried']} reached candidates held")
        n_held += rec["hold_check"]["held"] or rec.get("hold_search", {}).get("held", False)
        rec |= hand_stick_penetration(m_full, scene_qpos(m_full, ik, q))
        records.append(rec)
        free = [c for f, c in rec["clearance_m"].items() if f not in rec["x_m"]]
        log(f"{str(s):<11} {s.name or '-':<16} {1000 * max(rec['residual_m'].values()):>12.2f} "
            f"{1000 * max(rec['penetration_m'].values()):>10.2f} {1000 * rec['max_segment_penetration_m']:>11.2f} "
            f"{(1000 * min(free)) if free else float('nan'):>17.1f} {1000 * drift[0]:>7.1f} {1000 * drift[1]:>7.1f}"
            f"  {search_text}")
        images.append(render_pose(m_full, scene_qpos(m_full, ik, q), 240, 240, label=f"{s} {s.name}"))
    return images, records, n_held
