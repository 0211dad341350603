"""Physics backends behind one ``impl`` switch; all share the ``Physics`` state pytree and one
signature: ``init(qpos, qvel, ctrl, params=None)`` and ``step(physics, ctrl, params=None)``,
where ``params`` is an optional ``PhysicsParams`` (per env under vmap; None → the model's own).

* ``jax``  — MJX-JAX: the reference. Differentiable; ``params`` become vmapped model fields.
* ``warp`` — MJX-Warp: CUDA GPUs only (needs ``warp-lang`` and ``mujoco-warp``).
* ``c``    — native MuJoCo: the whole batch is stepped by ``mujoco.batch.Batch`` (threaded C,
  GIL released) inside ``jax.pure_callback``; ``params`` are written into the batch's expanded
  (per-simulation) model fields. The fast path on CPU; **not differentiable**.

Every backend advances ``n_substeps`` physics steps of ``sim_dt`` per control step, holding
``ctrl`` constant, and returns the state after the last sub-step. Sensors describe the state
before the last sub-step in every backend (as ``mj_step`` / ``mjx.step`` leave them).
"""
from __future__ import annotations

import copy
import os
import threading

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import batch as mj_batch, mjx

from mjx_chop.errors import ConfigError, unknown
from mjx_chop.sim.params import PARAM_NAMES, PhysicsParams, apply_to_mjx, default_params, write_to_batch

IMPLS = ("jax", "warp", "c")
# Dimensions of one env's value of each PhysicsParams field (the rest are batch axes).
_PARAM_NDIM = {"pair_friction": 2, "pair_solref": 2, "pair_solimp": 2, "impratio": 0, "noslip_iterations": 0,
               "kp": 1, "kv": 1, "body_mass": 1}


@struct.dataclass
class Physics:
    """Simulator state of one environment (add leading batch axes with vmap).

    qpos (nq,), qvel (nv,), act (na,), ctrl (nu,), time (), sensordata (nsensordata,),
    qacc_warmstart (nv,). ``mjx_data`` holds the full MJX data for the jax/warp backends and is
    None for the native backend.
    """

    qpos: jax.Array
    qvel: jax.Array
    act: jax.Array
    ctrl: jax.Array
    time: jax.Array
    sensordata: jax.Array
    qacc_warmstart: jax.Array
    mjx_data: mjx.Data | None = None


def default_impl() -> str:
    """``c`` on CPU (measured ~15–50× faster than MJX-JAX here), ``jax`` on an accelerator."""
    env = os.environ.get("MJX_CHOP_IMPL")
    if env:
        return env
    return "c" if jax.default_backend() == "cpu" else "jax"


def default_threads() -> int:
    """Native-backend threads when none are given: ``MJX_CHOP_THREADS`` (what ``mjx-chop
    --processes N`` sets for each of its processes: the cores ÷ N) or every core."""
    text = os.environ.get("MJX_CHOP_THREADS")
    if text:
        try:
            value = int(text)
        except ValueError:
            raise ConfigError(f"MJX_CHOP_THREADS={text!r} is not an integer") from None
        if value < 1:
            raise ConfigError(f"MJX_CHOP_THREADS={value} must be ≥ 1")
        return value
    return max(1, os.cpu_count() or 1)


class Backend:
    """Host-side holder of the compiled model; ``step`` and ``init`` are pure and jittable."""

    impl: str

    def __init__(self, model: mujoco.MjModel, n_substeps: int):
        if n_substeps < 1:
            raise ConfigError(f"n_substeps={n_substeps} must be ≥ 1")
        self.model = model
        self.n_substeps = n_substeps

    def init(self, qpos: jax.Array, qvel: jax.Array, ctrl: jax.Array, params: PhysicsParams | None = None) -> Physics:
        raise NotImplementedError

    def step(self, physics: Physics, ctrl: jax.Array, params: PhysicsParams | None = None) -> Physics:
        raise NotImplementedError


def _local_device(impl: str) -> jax.Device:
    """This process's first device MJX ``impl`` runs on (Warp: a CUDA GPU when there is one)."""
    if impl == "warp":
        gpus = [d for d in jax.local_devices() if d.platform == "gpu"]
        if gpus:
            return gpus[0]
        return jax.local_devices(backend="cpu")[0]
    return jax.local_devices()[0]


class MjxBackend(Backend):
    """MJX (JAX or Warp implementation)."""

    def __init__(self, model: mujoco.MjModel, n_substeps: int, impl: str = "jax"):
        super().__init__(model, n_substeps)
        self.impl = impl
        if impl == "warp":
            try:
                import mujoco_warp  # noqa: F401
                import warp  # noqa: F401
            except ImportError as e:
                raise ConfigError(
                    "impl 'warp' needs a CUDA GPU with warp-lang and mujoco-warp installed "
                    f"(pip install -e '.[warp]'): {e}; allowed here: jax, c"
                ) from e
            if jax.default_backend() != "gpu":
                raise ConfigError("impl 'warp' needs a CUDA GPU; this machine has none; allowed here: jax, c")
        if impl == "jax" and model.opt.noslip_iterations > 0:
            raise ConfigError(f"noslip_iterations={model.opt.noslip_iterations} cannot be honoured by impl 'jax' "
                              "(MJX-JAX has no noslip solver); allowed there: 0 — use impl 'c' for noslip")
        if model.opt.integrator == mujoco.mjtIntegrator.mjINT_DISCRETE:
            raise ConfigError(f"integrator 'discrete' cannot be honoured by impl {impl!r} (MJX has no discrete "
                              "integrator); allowed there: implicitfast, euler — use impl 'c' for discrete")
        # MJX's default device is jax.devices()[0], which under jax.distributed is process 0's;
        # every other process would then close over arrays it cannot address.
        self.device = _local_device(impl)
        self.mjx_model = mjx.put_model(model, device=self.device, impl=impl)

    def _model(self, params: PhysicsParams | None):
        return self.mjx_model if params is None else apply_to_mjx(self.mjx_model, params)

    def init(self, qpos: jax.Array, qvel: jax.Array, ctrl: jax.Array, params: PhysicsParams | None = None) -> Physics:
        m = self._model(params)
        data = mjx.make_data(self.mjx_model, device=self.device, impl=self.impl)
        data = data.replace(qpos=qpos, qvel=qvel, ctrl=ctrl)
        return _from_mjx(mjx.forward(m, data))

    def step(self, physics: Physics, ctrl: jax.Array, params: PhysicsParams | None = None) -> Physics:
        m = self._model(params)
        data = physics.mjx_data.replace(ctrl=ctrl)
        data = jax.lax.fori_loop(0, self.n_substeps, lambda _, d: mjx.step(m, d), data)
        return _from_mjx(data)


def _from_mjx(data: mjx.Data) -> Physics:
    return Physics(qpos=data.qpos, qvel=data.qvel, act=data.act, ctrl=data.ctrl, time=data.time,
                   sensordata=data.sensordata, qacc_warmstart=data.qacc_warmstart, mjx_data=data)


def batch_model(model: mujoco.MjModel) -> mujoco.MjModel:
    """The model a ``Batch`` is made from (the batch keeps its own copy): ``model`` itself, or,
    where its constraint Jacobian is left to MuJoCo (``auto``: dense below 60 dofs), a copy with
    the sparse one. On the tracking scene (nv 49, a tree of five finger chains) under the
    trainer's exploration, sparse made raw env steps ~10 % and PPO epochs ~16 % faster at 256
    envs (interleaved in one process) with the same contacts and solver iterations; states 2 s
    apart by 3e-14 rad."""
    if model.opt.jacobian != mujoco.mjtJacobian.mjJAC_AUTO:
        return model
    sparse = copy.copy(model)
    sparse.opt.jacobian = mujoco.mjtJacobian.mjJAC_SPARSE
    return sparse


class NativeBackend(Backend):
    """Native MuJoCo: ``mujoco.batch.Batch`` behind ``jax.pure_callback``.

    The callback receives every vmapped environment at once (``vmap_method="broadcast_all"``),
    so one C call steps the whole batch on ``nthread`` threads (results bit-identical at any
    thread count). The JAX-side ``Physics`` is the state: each call writes it into the batch's
    rows, steps, and reads the new state back (warm start included), so envs can be reset,
    selected or copied freely in JAX. One ``Batch`` per batch size is kept. Gradients do not
    flow through it.
    """

    impl = "c"

    def __init__(self, model: mujoco.MjModel, n_substeps: int, nthread: int | None = None):
        super().__init__(model, n_substeps)
        if nthread is not None and nthread < 1:
            raise ConfigError(f"nthread={nthread} must be ≥ 1 (native backend threads)")
        self.nthread = nthread or default_threads()
        self._batches: dict[int, mj_batch.Batch] = {}
        self._lock = threading.Lock()

    _FIELDS = ("qpos", "qvel", "act", "ctrl", "qacc_warmstart", "time", "sensordata")

    def _batch(self, n: int) -> mj_batch.Batch:
        if n not in self._batches:
            b = mj_batch.Batch(batch_model(self.model), nsim=n, nthread=min(self.nthread, n))
            # A non-persistent batch fills a bound field from the next call on (one bound between
            # calls reads zero until then), so every field is bound once, here, before any call.
            b.views = {f: b.bind(f) for f in self._FIELDS}
            self._batches[n] = b
        return self._batches[n]

    def _load(self, b: mj_batch.Batch, qpos, qvel, act, ctrl, warm, time, params: dict | None) -> None:
        b.views["qpos"][:] = qpos
        b.views["qvel"][:] = qvel
        b.views["ctrl"][:] = ctrl
        b.views["qacc_warmstart"][:] = warm
        b.views["time"][:] = time
        if self.model.na:
            b.views["act"][:] = act
        if params is not None:
            write_to_batch(b, self.model, params)
        elif b.expanded("pair_friction") is not None:  # an earlier call used params: back to the model's
            base = jax.tree.map(np.asarray, default_params(self.model))
            write_to_batch(b, self.model, {k: np.broadcast_to(getattr(base, k), (b.nsim,) + getattr(base, k).shape)
                                           for k in PARAM_NAMES})

    @staticmethod
    def _flat(a: np.ndarray, n: int) -> np.ndarray:
        return np.asarray(a, np.float64).reshape(n, -1)

    def _host_forward(self, qpos, qvel, ctrl, *param_leaves):
        m = self.model
        lead = qpos.shape[:-1]
        n = int(np.prod(lead)) if lead else 1
        params = self._param_dict(param_leaves, n)
        with self._lock:
            b = self._batch(n)
            self._load(b, self._flat(qpos, n), self._flat(qvel, n), 0.0, self._flat(ctrl, n), 0.0, 0.0, params)
            b.forward()
            sens = b.views["sensordata"].copy()
        return sens.reshape(*lead, m.nsensordata).astype(np.float32)

    def _param_dict(self, leaves, n: int) -> dict | None:
        if not leaves:
            return None
        return {name: np.asarray(v).reshape((n,) + np.shape(v)[len(np.shape(v)) - _PARAM_NDIM[name]:])
                for name, v in zip(PARAM_NAMES, leaves)}

    def _host_step(self, qpos, qvel, act, time, ctrl, warm, *param_leaves):
        m = self.model
        lead = qpos.shape[:-1]
        n = int(np.prod(lead)) if lead else 1
        params = self._param_dict(param_leaves, n)
        t0 = np.asarray(time, np.float64).reshape(n)
        bad_in = ~(np.all(np.isfinite(self._flat(qpos, n)), axis=1) & np.all(np.isfinite(self._flat(qvel, n)), axis=1))
        with self._lock:
            b = self._batch(n)
            act_in = self._flat(act, n) if m.na else 0.0
            self._load(b, self._flat(qpos, n), self._flat(qvel, n), act_in, self._flat(ctrl, n), self._flat(warm, n), t0,
                       params)
            failed = np.zeros(n, bool)
            try:
                b.step(None, self.n_substeps)
            except mj_batch.SimulationError as e:  # those sims keep their old state; mark them
                failed[np.asarray(e.ids, int)] = True
            out = [b.views[f].copy() for f in ("qpos", "qvel", "act", "time", "sensordata", "qacc_warmstart")]
        qp, qv, act, tm, sens, wm = out
        # MuJoCo resets a diverged MjData to qpos0 (time back to 0) instead of failing. Turn a
        # non-finite input or such a silent reset into NaN so the env marks the step unstable.
        bad = bad_in | failed | (np.abs(tm - (t0 + self.n_substeps * m.opt.timestep)) > 1e-6)
        qp[bad] = np.nan
        qv[bad] = np.nan
        f32 = np.float32 if qpos.dtype == np.float32 else np.float64
        return (qp.reshape(*lead, m.nq).astype(f32), qv.reshape(*lead, m.nv).astype(f32),
                act.reshape(*lead, m.na).astype(f32), tm.reshape(lead).astype(f32),
                sens.reshape(*lead, m.nsensordata).astype(f32), wm.reshape(*lead, m.nv).astype(f32))

    @staticmethod
    def _leaves(params: PhysicsParams | None) -> tuple:
        return () if params is None else tuple(getattr(params, k) for k in PARAM_NAMES)

    def init(self, qpos: jax.Array, qvel: jax.Array, ctrl: jax.Array, params: PhysicsParams | None = None) -> Physics:
        m = self.model
        dtype = jnp.result_type(float)
        sens = jax.pure_callback(
            self._host_forward, jax.ShapeDtypeStruct(qpos.shape[:-1] + (m.nsensordata,), jnp.float32),
            qpos, qvel, ctrl, *self._leaves(params), vmap_method="broadcast_all",
        )
        return Physics(
            qpos=qpos.astype(dtype), qvel=qvel.astype(dtype), act=jnp.zeros(qpos.shape[:-1] + (m.na,), dtype),
            ctrl=ctrl.astype(dtype), time=jnp.zeros(qpos.shape[:-1], dtype), sensordata=sens.astype(dtype),
            qacc_warmstart=jnp.zeros(qpos.shape[:-1] + (m.nv,), dtype),
        )

    def step(self, physics: Physics, ctrl: jax.Array, params: PhysicsParams | None = None) -> Physics:
        p = physics
        ctrl = ctrl.astype(p.ctrl.dtype)
        shapes = tuple(jax.ShapeDtypeStruct(a.shape, a.dtype) for a in
                       (p.qpos, p.qvel, p.act, p.time, p.sensordata, p.qacc_warmstart))
        qpos, qvel, act, time, sens, warm = jax.pure_callback(
            self._host_step, shapes, p.qpos, p.qvel, p.act, p.time, ctrl, p.qacc_warmstart, *self._leaves(params),
            vmap_method="broadcast_all",
        )
        return p.replace(qpos=qpos, qvel=qvel, act=act, time=time, sensordata=sens, ctrl=ctrl, qacc_warmstart=warm)


def make_backend(model: mujoco.MjModel, n_substeps: int, impl: str | None = None, nthread: int | None = None) -> Backend:
    """Backend for ``impl`` (default: ``default_impl()``)."""
    impl = impl or default_impl()
    if impl not in IMPLS:
        raise unknown("impl", impl, IMPLS)
    if impl == "c":
        return NativeBackend(model, n_substeps, nthread)
    return MjxBackend(model, n_substeps, impl)
