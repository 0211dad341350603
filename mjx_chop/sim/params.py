"""Per-environment physics parameters: one pytree, honoured by every backend.

``PhysicsParams`` holds the model fields that contact-parameter sweeps, ablations and domain
randomization change. Give it leading batch axes (``jax.vmap`` / ``broadcast``) and each env
simulates its own physics: MJX-JAX through ``mjx.Model.replace`` under vmap
(``apply_to_mjx``), the native backend through ``mujoco.batch.Batch.expand`` fields written per
simulation before each call (``write_to_batch``).

Fields (shapes for one env; every contact in our scenes is an explicit ``<pair>``, so the
contact parameters are the pairs'):

* ``pair_friction`` (npair, 5): sliding, sliding, torsional, rolling, rolling (≥ 0).
* ``pair_solref`` (npair, 2): (timeconst s > 0, dampratio > 0), or both < 0 (direct stiffness, damping).
* ``pair_solimp`` (npair, 5): d0, dwidth ∈ (0, 1), width (m) > 0, midpoint ∈ (0, 1), power ≥ 1.
* ``impratio`` (): ratio of frictional to normal impedance, > 0.
* ``noslip_iterations`` () int ≥ 0: native MuJoCo's post-solver slip removal; MJX-JAX has no
  noslip solver, so any value > 0 is refused there (never dropped).
* ``kp`` (nu,) N·m/rad and ``kv`` (nu,) N·m·s/rad: position-servo gains (≥ 0); they set
  ``actuator_gainprm[:, 0] = kp``, ``actuator_biasprm[:, 1:3] = (-kp, -kv)``.
* ``body_mass`` (nbody,) kg (> 0 except the world body); ``body_inertia`` is scaled by the same
  ratio, so each body keeps its shape (what ``mj_setConst`` would not derive for us in MJX).
"""
from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from mjx_chop.errors import ConfigError


@struct.dataclass
class PhysicsParams:
    pair_friction: jax.Array
    pair_solref: jax.Array
    pair_solimp: jax.Array
    impratio: jax.Array
    noslip_iterations: jax.Array
    kp: jax.Array
    kv: jax.Array
    body_mass: jax.Array


PARAM_NAMES = tuple(PhysicsParams.__dataclass_fields__)


def default_params(model: mujoco.MjModel) -> PhysicsParams:
    """The model's own values (float32, noslip as int32). The native backend maps entries left
    at these values back to the model's float64 ones, so they simulate exactly ``params=None``."""
    f32 = np.float32
    return PhysicsParams(
        pair_friction=jnp.asarray(model.pair_friction, f32),
        pair_solref=jnp.asarray(model.pair_solref, f32),
        pair_solimp=jnp.asarray(model.pair_solimp, f32),
        impratio=jnp.asarray(model.opt.impratio, f32),
        noslip_iterations=jnp.asarray(model.opt.noslip_iterations, jnp.int32),
        kp=jnp.asarray(model.actuator_gainprm[:, 0], f32),
        kv=jnp.asarray(-model.actuator_biasprm[:, 2], f32),
        body_mass=jnp.asarray(model.body_mass, f32),
    )


def make_params(model: mujoco.MjModel, impl: str | None = None, **changes: Any) -> PhysicsParams:
    """``default_params(model)`` with ``changes`` (each broadcast to the field's shape, or with
    leading batch axes), validated for ``impl``. Scalars broadcast: ``make_params(m,
    impratio=10.0, pair_friction=np.array([[...]] * B))``."""
    unknown_names = set(changes) - set(PARAM_NAMES)
    if unknown_names:
        raise ConfigError(f"unknown physics parameter(s) {sorted(unknown_names)}; allowed: {', '.join(PARAM_NAMES)}")
    base = default_params(model)
    fields = {}
    for name in PARAM_NAMES:
        ref = getattr(base, name)
        if name not in changes:
            fields[name] = ref
            continue
        value = np.asarray(changes[name])
        if value.ndim < ref.ndim or value.shape[value.ndim - ref.ndim:] != ref.shape:
            try:
                value = np.broadcast_to(value, ref.shape) if value.ndim <= ref.ndim else value
            except ValueError:
                raise ConfigError(f"{name} has shape {value.shape}; allowed: {ref.shape} with optional leading "
                                  "batch axes, or a scalar") from None
        fields[name] = jnp.asarray(value, ref.dtype)
    params = PhysicsParams(**fields)
    validate(params, impl, model)
    return params


def validate(params: PhysicsParams, impl: str | None = None, model: mujoco.MjModel | None = None) -> None:
    """Raise ``ConfigError`` naming the first value outside its allowed range (host side;
    concrete values only)."""

    def fail(name: str, value: Any, allowed: str) -> None:
        v = np.asarray(value)
        text = f"{float(v):.6g}" if v.ndim == 0 else repr(v.tolist())
        raise ConfigError(f"{name}={text} is out of range; allowed: {allowed}")

    def check(name: str, ok: np.ndarray, values: np.ndarray, allowed: str) -> None:
        if not np.all(ok):
            bad = np.asarray(values)[~ok] if np.ndim(ok) else values
            fail(name, np.ravel(bad)[0] if np.size(bad) else bad, allowed)

    p = jax.tree.map(np.asarray, params)
    check("pair_friction", np.isfinite(p.pair_friction) & (p.pair_friction >= 0), p.pair_friction, "≥ 0")
    sr = p.pair_solref
    ok_sr = ((sr[..., 0] > 0) & (sr[..., 1] > 0)) | ((sr[..., 0] < 0) & (sr[..., 1] <= 0))
    check("pair_solref", ok_sr, sr[..., 0], "timeconst > 0 and dampratio > 0, or both ≤ 0 with stiffness < 0")
    si = p.pair_solimp
    for i, (label, lo, hi, closed) in enumerate((("d0", 0, 1, False), ("dwidth", 0, 1, False),
                                                 ("width", 0, np.inf, False), ("midpoint", 0, 1, False),
                                                 ("power", 1, np.inf, True))):
        v = si[..., i]
        ok = (v >= lo) & (v <= hi) if closed else (v > lo) & (v < hi)
        check(f"pair_solimp {label}", ok, v, f"[{lo}, {hi})" if closed else f"({lo}, {hi})")
    check("impratio", np.isfinite(p.impratio) & (p.impratio > 0), p.impratio, "> 0")
    check("noslip_iterations", p.noslip_iterations >= 0, p.noslip_iterations, "integer ≥ 0")
    if impl in ("jax",) and np.any(p.noslip_iterations > 0):
        raise ConfigError(f"noslip_iterations={int(np.max(p.noslip_iterations))} cannot be honoured by impl 'jax' "
                          "(MJX-JAX has no noslip solver); allowed there: 0 — use impl 'c' for noslip")
    check("kp", np.isfinite(p.kp) & (p.kp >= 0), p.kp, "≥ 0 N·m/rad")
    check("kv", np.isfinite(p.kv) & (p.kv >= 0), p.kv, "≥ 0 N·m·s/rad")
    mass = p.body_mass[..., 1:]
    check("body_mass", np.isfinite(mass) & (mass > 0), mass, "> 0 kg (world body excluded)")


def _mass_ratio(model_mass: jax.Array, mass: jax.Array) -> jax.Array:
    safe = jnp.where(model_mass > 0, model_mass, 1.0)
    return jnp.where(model_mass > 0, mass / safe, 1.0)


def apply_to_mjx(mjx_model: Any, params: PhysicsParams) -> Any:
    """An ``mjx.Model`` with one env's ``params`` (call under vmap for per-env models). The
    noslip field is checked on the host by ``validate``; MJX has nowhere to put it."""
    gain = mjx_model.actuator_gainprm.at[:, 0].set(params.kp)
    bias = mjx_model.actuator_biasprm.at[:, 1].set(-params.kp).at[:, 2].set(-params.kv)
    ratio = _mass_ratio(mjx_model.body_mass, params.body_mass)
    return mjx_model.replace(
        pair_friction=params.pair_friction,
        pair_solref=params.pair_solref,
        pair_solimp=params.pair_solimp,
        opt=mjx_model.opt.replace(impratio=params.impratio),
        actuator_gainprm=gain,
        actuator_biasprm=bias,
        body_mass=params.body_mass,
        body_inertia=mjx_model.body_inertia * ratio[:, None],
    )


def _model_where_unchanged(value: np.ndarray, model_value: np.ndarray) -> np.ndarray:
    """``value`` (float32 from a PhysicsParams) in float64, with every entry that equals the
    model's own value rounded to float32 replaced by the model's float64 value, so a parameter
    left at its default simulates the model itself (contact dynamics amplify a 1e-8 difference
    into different outcomes within a second)."""
    value = np.asarray(value)
    model_value = np.asarray(model_value, np.float64)
    same = value == model_value.astype(value.dtype)
    return np.where(same, model_value, value.astype(np.float64))


def write_to_batch(batch: Any, model: mujoco.MjModel, params: dict[str, np.ndarray]) -> None:
    """Write flat per-simulation ``params`` ((n, ...) numpy arrays, n = batch.nsim) into the
    expanded model fields of a ``mujoco.batch.Batch`` (fields are expanded on first use).
    Entries equal to the model's value in their own precision get the model's exact value."""
    batch.expand("pair_friction")[:] = _model_where_unchanged(params["pair_friction"], model.pair_friction)
    batch.expand("pair_solref")[:] = _model_where_unchanged(params["pair_solref"], model.pair_solref)
    batch.expand("pair_solimp")[:] = _model_where_unchanged(params["pair_solimp"], model.pair_solimp)
    batch.expand("opt.impratio")[:] = _model_where_unchanged(params["impratio"], model.opt.impratio)
    batch.expand("opt.noslip_iterations")[:] = params["noslip_iterations"]
    kp = _model_where_unchanged(params["kp"], model.actuator_gainprm[:, 0])
    kv = _model_where_unchanged(params["kv"], -model.actuator_biasprm[:, 2])
    gain = batch.expand("actuator_gainprm")
    gain[:] = model.actuator_gainprm
    gain[:, :, 0] = kp
    bias = batch.expand("actuator_biasprm")
    bias[:] = model.actuator_biasprm
    # The model's own bias where kp is unchanged (a position servo's is -kp; keep whatever it is).
    bias[:, :, 1] = np.where(kp == model.actuator_gainprm[:, 0], model.actuator_biasprm[:, 1], -kp)
    bias[:, :, 2] = -kv
    mass = _model_where_unchanged(params["body_mass"], model.body_mass)
    ratio = np.where(model.body_mass > 0, mass / np.where(model.body_mass > 0, model.body_mass, 1), 1)
    batch.expand("body_mass")[:] = mass
    batch.expand("body_inertia")[:] = model.body_inertia[None] * ratio[..., None]


def batch_params(params: PhysicsParams, model: mujoco.MjModel, n: int) -> PhysicsParams:
    """Every field with a leading axis of ``n`` (fields given for one env are repeated), ready for
    ``jax.vmap`` over envs."""
    ref = default_params(model)

    def one(a: jax.Array, r: jax.Array) -> jax.Array:
        a = jnp.asarray(a)
        if a.ndim == r.ndim:
            return jnp.broadcast_to(a, (n,) + a.shape)
        if a.ndim != r.ndim + 1 or a.shape[0] != n:
            raise ConfigError(f"physics parameter of shape {a.shape}; allowed: {r.shape} or ({n}, *{r.shape})")
        return a

    return jax.tree.map(one, params, ref)


@dataclasses.dataclass(frozen=True)
class DomainRandomization:
    """Per-episode physics, drawn uniformly as factors on a base ``PhysicsParams`` (the shape of
    Playground's ``domain_randomize``: a pure function of a key). Each range is (low, high) of a
    multiplicative factor, or None to leave the field alone:

    * ``friction``: one factor per episode on the sliding friction of every contact pair;
    * ``mass``: one factor per body on its mass (inertia scaled with it);
    * ``kp`` / ``kv``: one factor per actuator on its position gain / damping.

    Off by default everywhere (no ``DomainRandomization`` given ⇒ nominal physics)."""

    friction: tuple[float, float] | None = None
    mass: tuple[float, float] | None = None
    kp: tuple[float, float] | None = None
    kv: tuple[float, float] | None = None

    def validate(self) -> None:
        for name in ("friction", "mass", "kp", "kv"):
            r = getattr(self, name)
            if r is None:
                continue
            if len(r) != 2 or not (0 < r[0] <= r[1] < np.inf):
                raise ConfigError(f"domain randomization {name}={r!r} is out of range; allowed: (low, high) "
                                  "factors with 0 < low ≤ high")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def sample(self, key: jax.Array, base: PhysicsParams) -> PhysicsParams:
        """One env's physics (pure, jittable; vmap over keys for a batch)."""
        k_f, k_m, k_p, k_v = jax.random.split(key, 4)

        def factor(k, r, shape):
            return jax.random.uniform(k, shape, minval=r[0], maxval=r[1]) if r is not None else jnp.ones(shape)

        friction = base.pair_friction.at[:, :2].multiply(factor(k_f, self.friction, ()))
        mass = base.body_mass * factor(k_m, self.mass, base.body_mass.shape)
        return base.replace(pair_friction=friction, body_mass=mass,
                            kp=base.kp * factor(k_p, self.kp, base.kp.shape),
                            kv=base.kv * factor(k_v, self.kv, base.kv.shape))
