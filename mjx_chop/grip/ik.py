"""Grip-pose IK (paper Eq. ik_loss, SPEC §4): (style, x) → hand joint angles q.

    min_q  Σ_i m_i ‖f_i(q) − p_i(x_i)‖² + Σ_{capsules, sticks} clog(δ, z0)

* Touching finger i (mask m_i = 1, stick c_i) has one decision variable x_i: the distance (m)
  from its stick's rear end, along the stick, of its contact point. ``p_i(x, θ_i)`` lies on the
  stick surface at angle θ_i around the stick from the finger's preferred side
  (``SIDE_NORMALS``: thumb, index and middle finger pinch the upper stick from different sides,
  ring/little finger support the lower one from below). θ is solved together with q, with a
  prior ``SIDE_WEIGHT``·(1 − cos θ) that keeps the contact on the preferred side when it can be
  reached, so a target is unreachable only if the finger cannot touch the stick at x at all.
* ``f_i(q)``: the point of fingertip capsule i's surface closest to p_i.
* ``δ``: capsule–capsule clearance between hand capsules and sticks, kept positive by the clamped
  log barrier clog(z, z0) = −(z − z0)²/z · ln(z/z0) for 0 < z < z0. Fingertips that must stay
  off the sticks use z0 = ``CLEAR_Z0`` (they keep > 5 mm), every other capsule z0 = 1 mm.
* Joint limits: q = mid + half·tanh(u), optimised in u with optax L-BFGS from the T-pose.

The style enters only as data (a mask and a stick one-hot per finger), so one compiled program
serves every style of a hand, and ``jax.vmap`` runs a batch of candidate x in one call.
"""
from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import optax

from mjx_chop.barrier import clog as barrier_clog
from mjx_chop.errors import ConfigError
from mjx_chop.grip.geometry import HandKinematics, capsule_distance, closest_on_segment
from mjx_chop.grip.styles import Style, parse_style
from mjx_chop.scene.builder import SceneInfo
from mjx_chop.scene.keyframe import PREGRIP, PREGRIP_TRIFINGER, is_flexion, load_grip_data
from mjx_chop.scene.layout import StickLayout, default_stick_layout

IK_Z0 = 0.001  # m, barrier width of the paper's clog(δ, 0.001)
CLEAR_Z0 = 0.007  # m, barrier width for fingertips that must stay off the sticks
X_RANGE = (0.02, 0.13)  # m from the rear end: the stick's rear half, where fingers hold it
# Upper bound of x per morphology: the T-pose fingertips project onto the default sticks at
# 0.16–0.18 m (standard), 0.21–0.26 m (long fingers) and 0.23–0.36 m (large hand), so the longer
# hands need to hold further forward; the 26 cm sticks cap it at 0.23 m.
X_MAX = {"standard": 0.13, "long": 0.18, "large": 0.23, "trifinger": 0.13}
PENETRATION_WEIGHT = 1e7  # quadratic continuation of the barrier below z = 0 (from a penetrating start)
RESIDUAL_WEIGHT = 1e6  # per m²: 1 mm of residual costs 1
REG_WEIGHT = 1e-4  # pull towards the T-pose, per rad²
SIDE_WEIGHT = 0.05  # prior keeping each contact on its finger's preferred side of the stick
REACHED = 0.001  # m: a contact whose residual is below this counts as reached
# m: the feasible pool's normal spreads around the default x (``GripIK.feasible_pool``); share of
# draws reaching every contact on the standard hand, 5 named styles: 0.5–1.0 at 5 mm, 0.1–0.7 at
# 2 cm, 0.1–0.6 at 4 cm, 0 uniform over the box (notes of issue 13)
POOL_SPREADS = (0.005, 0.01, 0.02, 0.04)
POOL_MARGIN = 0.9  # a pool layout's residuals stay below this share of REACHED


# Side of its stick each finger touches (palm frame, projected ⟂ to the stick): thumb from the
# palmar/radial side, index from the dorsal side, the others from the ulnar side (below).
SIDE_NORMALS = {
    ("thumb", 1): (0.0, 0.5, -1.0),
    ("index", 1): (0.0, 0.3, 1.0),
    ("middle", 1): (0.0, -1.0, -0.3),
    ("ring", 1): (0.0, -1.0, -0.3),
    ("little", 1): (0.0, -1.0, -0.3),
    ("thumb", 2): (0.0, 0.3, -1.0),
    ("index", 2): (0.0, -0.3, 1.0),
    ("middle", 2): (0.0, -1.0, -0.5),
    ("ring", 2): (0.0, -1.0, -0.5),
    ("little", 2): (0.0, -1.0, -0.5),
}


def clog(z: jax.Array, z0: float) -> jax.Array:
    """The clamped log barrier on a clearance z (m); below 0 (penetration) a steep quadratic
    (``PENETRATION_WEIGHT``) continues it so a penetrating start has a finite, useful gradient."""
    return barrier_clog(z, z0, floor=1e-5, below_start=0.0, below_weight=PENETRATION_WEIGHT)


@dataclasses.dataclass(frozen=True)
class StyleArrays:
    """A style as data: ``mask`` (N,) 1 for touching fingers; ``stick`` (N,) 0/1 index."""

    mask: jax.Array
    stick: jax.Array


jax.tree_util.register_dataclass(StyleArrays, data_fields=["mask", "stick"], meta_fields=[])


@dataclasses.dataclass(frozen=True)
class IKResult:
    """Per candidate: q (nq_hand,), residual (N,) m ‖f_i − p_i‖ (0 where not touching),
    penetration (N,) m of each touching fingertip into its stick (≥ 0, 0 where not touching),
    clearance (N,) m of every fingertip to the nearer stick (negative = penetrating), loss (),
    theta (N,) rad: where around its stick each contact ended up, from the preferred side."""

    q: jax.Array
    residual: jax.Array
    penetration: jax.Array
    clearance: jax.Array
    loss: jax.Array
    theta: jax.Array


jax.tree_util.register_dataclass(IKResult, data_fields=["q", "residual", "penetration", "clearance", "loss", "theta"],
                                 meta_fields=[])


class GripIK:
    """Host-side holder of the static problem (hand tree, stick layout, index tables)."""

    def __init__(self, m: mujoco.MjModel, info: SceneInfo, layout: StickLayout | None = None, iterations: int = 300,
                 linesearch_steps: int = 8):
        self.info = info
        self.linesearch_steps = linesearch_steps
        self.kin = HandKinematics.from_model(m, info)
        self.layout = layout or default_stick_layout(info)
        self.iterations = iterations
        self.fingers = info.hand.finger_names
        caps = self.kin.capsules
        self.tip_index = np.array([caps.index(f"{f}_distal_capsule") for f in self.fingers])
        normals = np.zeros((len(self.fingers), 2, 3))
        for i, f in enumerate(self.fingers):
            for k in range(2):
                n = np.asarray(SIDE_NORMALS.get((f, k + 1), SIDE_NORMALS[("middle", k + 1)]), float)
                a = self.layout.axis[k]
                n = n - n.dot(a) * a
                normals[i, k] = n / np.linalg.norm(n)
        self.normals = normals
        self.q_tpose = self._tpose(m)
        self.x_range = (X_RANGE[0], X_MAX.get(info.hand.name, X_RANGE[1]))

    # --------------------------------------------------------------- set-up (host)
    def _tpose(self, m: mujoco.MjModel) -> np.ndarray:
        """The IK's initial pose (Fig. pose_pregrasping): fingers lightly curled."""
        frac = PREGRIP_TRIFINGER if self.info.hand.name == "trifinger" else PREGRIP
        q = np.zeros(len(self.kin.joint_names))
        for i, j in enumerate(self.kin.joint_names):
            f = j.split("_")[0]
            if is_flexion(j) and f in frac:
                q[i] = self.kin.lower[i] + frac[f] * (self.kin.upper[i] - self.kin.lower[i])
        return np.clip(q, self.kin.lower, self.kin.upper)

    @functools.cached_property
    def x_default(self) -> np.ndarray:
        """(N, 2) default x of each finger on each stick: where the T-pose fingertip centre
        projects onto the stick axis, clipped to ``X_RANGE``."""
        a, b = self.kin.capsule_segments(jnp.asarray(self.q_tpose))
        tips = np.asarray(0.5 * (a + b))[self.tip_index]
        x = np.einsum("nkj,kj->nk", tips[:, None, :] - self.layout.rear[None], self.layout.axis)
        return np.clip(x, *self.x_range)

    def style_arrays(self, style: Style) -> StyleArrays:
        if style.n_fingers != len(self.fingers):
            raise ConfigError(f"style ({style}) has {style.n_fingers} entries; the {self.info.hand.name} hand has "
                              f"{len(self.fingers)} fingers")
        c = np.asarray(style.contacts)
        return StyleArrays(jnp.asarray(c > 0, jnp.float32), jnp.asarray(np.maximum(c - 1, 0), jnp.int32))

    def default_x(self, style: Style) -> np.ndarray:
        """(N,) default contact positions (m) for a style (entries of non-touching fingers unused):
        the shipped grip's x where ``scene/data/grip_<hand>.json`` solves this style on this
        layout at a chosen x (``x_chosen``: made with ``mjx-chop keyframes --x``; the tri-finger
        grip, whose projection drops a stick), else the T-pose projection ``x_default``."""
        c = np.asarray(style.contacts)
        x = self.x_default[np.arange(len(c)), np.maximum(c - 1, 0)]
        shipped = self._shipped_x.get(tuple(int(v) for v in c))
        return x if shipped is None else np.where(c > 0, shipped, x)

    @functools.cached_property
    def _shipped_x(self) -> dict[tuple[int, ...], np.ndarray]:
        """{contacts: (N,) x m} of the hand's shipped grip, empty when there is none, when its x
        is the projection (not ``x_chosen``) or when this IK's layout is not the one the shipped
        grip was solved on."""
        data = load_grip_data(self.info.hand.name)
        default = default_stick_layout(self.info)
        if data is None or not data.get("x_chosen", False) or not (np.allclose(self.layout.rear, default.rear)
                                                     and np.allclose(self.layout.axis, default.axis)):
            return {}
        contacts = parse_style(data["style"], len(self.fingers)).contacts
        x = np.array([data.get("x_m", {}).get(f, np.nan) for f in self.fingers], float)
        touching = np.asarray(contacts) > 0
        if not np.all(np.isfinite(x[touching])):
            raise ConfigError(f"shipped grip of the {self.info.hand.name} hand lacks x_m for a touching finger: "
                              f"{data.get('x_m')}")
        return {contacts: np.where(touching, x, 0.0)}

    def check_x(self, style: Style, x: np.ndarray) -> np.ndarray:
        """Validate a candidate x (N,) or (B, N); errors name the bad value and the range."""
        x = np.asarray(x, dtype=float)
        if x.shape[-1] != len(self.fingers):
            raise ConfigError(f"x has {x.shape[-1]} entries per candidate; the hand has {len(self.fingers)} fingers "
                              "(one entry per finger, ignored where the style has 0)")
        touching = np.asarray(style.contacts) > 0
        vals = x[..., touching]
        if not np.all(np.isfinite(vals)):
            raise ConfigError(f"x contains NaN or inf for a touching finger: {vals.tolist()}")
        lo, hi = self.x_range
        bad = vals[(vals < lo) | (vals > hi)]
        if bad.size:
            raise ConfigError(f"x={float(bad.flat[0])!r} m is out of range; allowed: [{lo}, {hi}] m from the stick's rear end")
        return x

    # --------------------------------------------------------------- pure functions
    def stick_arrays(self) -> tuple[jax.Array, jax.Array]:
        """(rear ends (2, 3) m, unit axes (2, 3)) of the grip layout, palm frame."""
        return jnp.asarray(self.layout.rear, jnp.float32), jnp.asarray(self.layout.axis, jnp.float32)

    def contact_points(self, x: jax.Array, theta: jax.Array, sa: StyleArrays,
                       sticks: tuple[jax.Array, jax.Array] | None = None) -> jax.Array:
        """(N, 3) target contact points p_i(x, θ) on the stick surfaces, palm frame. ``sticks``:
        (rear, axis) of another stick pose than the layout's (an opened pair)."""
        rear_all, axis_all = self.stick_arrays() if sticks is None else sticks
        rear = rear_all[sa.stick]
        axis = axis_all[sa.stick]
        e1 = jnp.asarray(self.normals)[jnp.arange(len(self.fingers)), sa.stick]
        if sticks is not None:  # keep e1 ⟂ to a moved axis (the layout's normals already are; leaving
            # them untouched keeps the closed IK bit-identical: the passive holds flip with float noise)
            e1 = e1 - jnp.sum(e1 * axis, axis=-1, keepdims=True) * axis
            e1 = e1 / jnp.linalg.norm(e1, axis=-1, keepdims=True)
        e2 = jnp.cross(axis, e1)
        n = jnp.cos(theta)[:, None] * e1 + jnp.sin(theta)[:, None] * e2
        return rear + x[:, None] * axis + self.layout.radius * n

    def _terms(self, q: jax.Array, x: jax.Array, theta: jax.Array, sa: StyleArrays, sticks=None):
        a, b = self.kin.capsule_segments(q)
        r = jnp.asarray(self.kin.cap_radius)
        s_rear, s_axis = self.stick_arrays() if sticks is None else sticks
        s_tip = s_rear + self.layout.length * s_axis
        # clearance of every hand capsule to each stick: (ncap, 2)
        clear = jax.vmap(lambda s0, s1: capsule_distance(a, b, r, s0[None], s1[None], self.layout.radius),
                         out_axes=1)(s_rear, s_tip)
        tip = jnp.asarray(self.tip_index)
        p = self.contact_points(x, theta, sa, sticks)
        c = closest_on_segment(p, a[tip], b[tip])
        v = p - c
        f = c + r[tip][:, None] * v / (jnp.linalg.norm(v, axis=-1, keepdims=True) + 1e-9)
        residual = jnp.linalg.norm(f - p, axis=-1) * sa.mask
        own = jnp.take_along_axis(clear[tip], sa.stick[:, None], axis=1)[:, 0]
        return clear, residual, own

    def loss(self, q: jax.Array, theta: jax.Array, x: jax.Array, sa: StyleArrays, sticks=None) -> jax.Array:
        clear, residual, _ = self._terms(q, x, theta, sa, sticks)
        tip = jnp.asarray(self.tip_index)
        z0 = jnp.full(clear.shape, IK_Z0)
        free_tip = (1.0 - sa.mask)[:, None] * jnp.ones((1, 2))
        z0 = z0.at[tip].set(IK_Z0 + (CLEAR_Z0 - IK_Z0) * free_tip)
        barrier = jnp.sum(jax.vmap(jax.vmap(clog))(clear, z0))
        reg = REG_WEIGHT * jnp.sum((q - jnp.asarray(self.q_tpose)) ** 2)
        side = SIDE_WEIGHT * jnp.sum(sa.mask * (1.0 - jnp.cos(theta)))
        return RESIDUAL_WEIGHT * jnp.sum(residual ** 2) + barrier + reg + side

    def _q_of_u(self, u: jax.Array) -> jax.Array:
        lo, hi = jnp.asarray(self.kin.lower), jnp.asarray(self.kin.upper)
        return 0.5 * (lo + hi) + 0.5 * (hi - lo) * jnp.tanh(u)

    def _u_of_q(self, q: np.ndarray) -> np.ndarray:
        lo, hi = self.kin.lower, self.kin.upper
        z = np.clip((2 * q - lo - hi) / (hi - lo), -0.999, 0.999)
        return np.arctanh(z)

    def solve(self, x: jax.Array, sa: StyleArrays, sticks: tuple[jax.Array, jax.Array] | None = None,
              q0: jax.Array | None = None, theta0: jax.Array | None = None) -> IKResult:
        """IK for one candidate x (N,). Pure and jittable; vmap over x (and over styles).
        ``sticks``: (rear (2, 3), axis (2, 3)) for a stick pose other than the layout's;
        ``q0`` / ``theta0``: start (default: the T-pose, θ = 0)."""
        x = x.astype(jnp.float32)

        n = len(self.fingers)

        def objective(v):
            return self._loss_jit(self._q_of_u(v[:-n]), v[-n:], x, sa, sticks)

        # Capping the zoom line search bounds the work per iteration; under vmap every lane
        # waits for the slowest one, so an uncapped search makes batches slow.
        opt = optax.lbfgs(linesearch=optax.scale_by_zoom_linesearch(max_linesearch_steps=self.linesearch_steps))
        value_and_grad = optax.value_and_grad_from_state(objective)
        if q0 is None:
            u_q = jnp.asarray(self._u_of_q(self.q_tpose), jnp.float32)
        else:
            lo, hi = jnp.asarray(self.kin.lower), jnp.asarray(self.kin.upper)
            u_q = jnp.arctanh(jnp.clip((2 * q0 - lo - hi) / (hi - lo), -0.999, 0.999)).astype(jnp.float32)
        u0 = jnp.concatenate([u_q, jnp.zeros(n) if theta0 is None else theta0.astype(jnp.float32)])

        def step(carry, _):
            u, state = carry
            value, grad = value_and_grad(u, state=state)
            updates, state = opt.update(grad, state, u, value=value, grad=grad, value_fn=objective)
            return (optax.apply_updates(u, updates), state), None

        (u, _), _ = jax.lax.scan(step, (u0, opt.init(u0)), None, length=self.iterations)
        q, theta = self._q_of_u(u[:-n]), u[-n:]
        clear, residual, own = self._terms(q, x, theta, sa, sticks)
        tip = jnp.asarray(self.tip_index)
        return IKResult(
            q=q,
            residual=residual,
            penetration=jnp.maximum(-own, 0.0) * sa.mask,
            clearance=jnp.min(clear[tip], axis=1),
            loss=self._loss_jit(q, theta, x, sa, sticks),
            theta=theta * sa.mask,
        )

    @functools.cached_property
    def _loss_jit(self):
        """``loss`` as one jitted call: L-BFGS, its line search and vmap trace the objective many
        times, and a jitted callee is traced once per signature (the batched IK traced in 20 s, now 6)."""
        return jax.jit(self.loss)

    def feasible_pool(self, style: Style, draws: int, seed: int = 0, spreads: tuple[float, ...] = POOL_SPREADS,
                      chunk: int = 32) -> tuple[np.ndarray, dict]:
        """Candidate layouts x (M, N) m whose IK reaches every touching contact with margin
        (residual < ``POOL_MARGIN``·``REACHED``: a re-solve in another batch still reaches; reached
        contacts sit at 0.1–0.65 mm on the standard hand's default x), from the default x
        and ``draws`` normal draws around it, in equal parts at each of ``spreads`` (m), clipped to
        the box. Uniform draws over the box reached none (5 named styles × 32, standard hand; notes
        of issue 13). Returns the pool (default x first when it reaches) and a record (drawn,
        feasible, share, seconds)."""
        import time

        t = time.perf_counter()
        rng = np.random.default_rng(seed)
        default = self.default_x(style)
        per = -(-draws // len(spreads))
        xs = np.concatenate([default[None]] + [default + rng.normal(0.0, sd, (per, len(default))) for sd in spreads])
        xs = np.clip(xs[:draws + 1], *self.x_range).astype(np.float32)
        sa = self.style_arrays(style)
        touching = np.asarray(style.contacts) > 0
        ok = np.zeros(len(xs), bool)
        for i in range(0, len(xs), chunk):  # fixed chunks: one compile for any number of draws
            part = np.concatenate([xs[i:i + chunk], np.repeat(xs[:1], max(0, i + chunk - len(xs)), 0)])
            res = self.solve_batch(jnp.asarray(part), jax.tree.map(lambda a: jnp.stack([a] * chunk), sa))
            reached = np.all(np.asarray(res.residual)[:, touching] < POOL_MARGIN * REACHED, axis=1)
            ok[i:i + chunk] = reached[:len(xs[i:i + chunk])]
        record = {"drawn": int(len(xs)), "feasible": int(ok.sum()), "share": float(ok.mean()),
                  "default_reached": bool(ok[0]), "spreads_m": list(spreads), "seconds": time.perf_counter() - t}
        return xs[ok].astype(np.float64), record

    @functools.cached_property
    def solve_batch(self):
        """jit(vmap(solve)) over (x (B, N), StyleArrays with (B, N) leaves): one compile per hand."""
        return jax.jit(jax.vmap(self.solve))

    @functools.cached_property
    def solve_opened_batch(self):
        """jit(vmap(solve)) over (x, StyleArrays, sticks, q0, theta0), all batched: the grip's IK
        with the sticks moved (the opened pair of the maneuvers), warm-started at the closed
        solution. One compile per hand."""
        return jax.jit(jax.vmap(self.solve))
