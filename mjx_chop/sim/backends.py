"""Physics backends behind one ``impl`` switch; all share the ``Physics`` state pytree.

* ``jax``  — MJX-JAX: the reference. Differentiable, vmappable over model fields.
* ``warp`` — MJX-Warp: CUDA GPUs only (needs ``warp-lang`` and ``mujoco-warp``).
* ``c``    — native MuJoCo: the whole batch is stepped by ``mujoco.rollout`` (threaded C) inside
  ``jax.pure_callback``. The fast path on CPU; **not differentiable**, model fields are fixed.

Every backend advances ``n_substeps`` physics steps of ``sim_dt`` per control step, holding
``ctrl`` constant, and returns the state after the last sub-step.
"""
from __future__ import annotations

import os
import threading
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx, rollout as mj_rollout

from mjx_chop.errors import ConfigError, unknown

IMPLS = ("jax", "warp", "c")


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
    """``c`` on CPU (measured ~15–25× faster than MJX-JAX here), ``jax`` on an accelerator."""
    env = os.environ.get("MJX_CHOP_IMPL")
    if env:
        return env
    return "c" if jax.default_backend() == "cpu" else "jax"


class Backend:
    """Host-side holder of the compiled model; ``step`` and ``init`` are pure and jittable."""

    impl: str

    def __init__(self, model: mujoco.MjModel, n_substeps: int):
        self.model = model
        self.n_substeps = n_substeps

    def init(self, qpos: jax.Array, qvel: jax.Array, ctrl: jax.Array) -> Physics:
        raise NotImplementedError

    def step(self, physics: Physics, ctrl: jax.Array) -> Physics:
        raise NotImplementedError


class MjxBackend(Backend):
    """MJX (JAX or Warp implementation). ``step`` accepts an optional batched ``mjx.Model``."""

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
        self.mjx_model = mjx.put_model(model, impl=impl)

    def init(self, qpos: jax.Array, qvel: jax.Array, ctrl: jax.Array) -> Physics:
        data = mjx.make_data(self.mjx_model, impl=self.impl)
        data = data.replace(qpos=qpos, qvel=qvel, ctrl=ctrl)
        data = mjx.forward(self.mjx_model, data)
        return _from_mjx(data)

    def step(self, physics: Physics, ctrl: jax.Array, model: mjx.Model | None = None) -> Physics:
        m = self.mjx_model if model is None else model
        data = physics.mjx_data.replace(ctrl=ctrl)

        def body(_: int, d: mjx.Data) -> mjx.Data:
            return mjx.step(m, d)

        data = jax.lax.fori_loop(0, self.n_substeps, body, data)
        return _from_mjx(data)


def _from_mjx(data: mjx.Data) -> Physics:
    return Physics(
        qpos=data.qpos,
        qvel=data.qvel,
        act=data.act,
        ctrl=data.ctrl,
        time=data.time,
        sensordata=data.sensordata,
        qacc_warmstart=data.qacc_warmstart,
        mjx_data=data,
    )


_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


class NativeBackend(Backend):
    """Native MuJoCo stepped in threaded batches by ``mujoco.rollout`` behind ``pure_callback``.

    The callback receives every vmapped environment at once (``vmap_method="broadcast_all"``),
    so one C call steps the whole batch on ``nthread`` threads. Gradients do not flow through it.
    """

    impl = "c"

    def __init__(self, model: mujoco.MjModel, n_substeps: int, nthread: int | None = None):
        super().__init__(model, n_substeps)
        self.nthread = nthread or max(1, os.cpu_count() or 1)
        self._datas = [mujoco.MjData(model) for _ in range(self.nthread)]
        self._rollout = mj_rollout.Rollout(nthread=self.nthread)
        self._lock = threading.Lock()
        self.nstate = mujoco.mj_stateSize(model, _STATE_SPEC)
        m = model
        # Offsets of the FULLPHYSICS components (time, qpos, qvel, act, ...) in the state vector.
        self._qpos = slice(1, 1 + m.nq)
        self._qvel = slice(1 + m.nq, 1 + m.nq + m.nv)
        self._act = slice(1 + m.nq + m.nv, 1 + m.nq + m.nv + m.na)
        self._tail = 1 + m.nq + m.nv + m.na  # remaining physics components, kept at reset values
        d = mujoco.MjData(m)
        tail = np.zeros(self.nstate)
        mujoco.mj_getState(m, d, tail, _STATE_SPEC)
        self._tail_values = tail[self._tail:].copy()

    def init(self, qpos: jax.Array, qvel: jax.Array, ctrl: jax.Array) -> Physics:
        m = self.model

        def forward(qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray) -> np.ndarray:
            lead = qpos.shape[:-1]
            qpos, qvel, ctrl = (np.asarray(a, np.float64).reshape(-1, a.shape[-1]) for a in (qpos, qvel, ctrl))
            out = np.zeros((qpos.shape[0], m.nsensordata))
            d = self._datas[0]
            for i in range(qpos.shape[0]):
                d.qpos[:], d.qvel[:], d.ctrl[:] = qpos[i], qvel[i], ctrl[i]
                # The constraint solver starts from qacc_warmstart, which the last rollout left
                # in this MjData; a fixed start keeps the sensors (touch) deterministic.
                d.qacc_warmstart[:] = 0.0
                d.act[:] = 0.0
                mujoco.mj_forward(m, d)
                out[i] = d.sensordata
            return out.reshape(*lead, m.nsensordata).astype(np.float32)

        dtype = jnp.result_type(float)
        sens = jax.pure_callback(
            forward, jax.ShapeDtypeStruct(qpos.shape[:-1] + (m.nsensordata,), jnp.float32), qpos, qvel, ctrl,
            vmap_method="broadcast_all",
        )
        return Physics(
            qpos=qpos.astype(dtype),
            qvel=qvel.astype(dtype),
            act=jnp.zeros(qpos.shape[:-1] + (m.na,), dtype),
            ctrl=ctrl.astype(dtype),
            time=jnp.zeros(qpos.shape[:-1], dtype),
            sensordata=sens.astype(dtype),
            qacc_warmstart=jnp.zeros(qpos.shape[:-1] + (m.nv,), dtype),
        )

    def _host_step(self, qpos: np.ndarray, qvel: np.ndarray, act: np.ndarray, time: np.ndarray, ctrl: np.ndarray,
                   warm: np.ndarray) -> tuple[np.ndarray, ...]:
        """Step a batch (any leading shape) by ``n_substeps``; the warm start goes in, not out
        (``mujoco.rollout`` does not return it, so each control step warm-starts from the last
        known acceleration guess of the caller)."""
        m = self.model
        lead = qpos.shape[:-1]
        flat = [np.asarray(a, np.float64).reshape(int(np.prod(lead)) if lead else 1, -1) for a in (qpos, qvel, act, ctrl, warm)]
        qpos_, qvel_, act_, ctrl_, warm_ = flat
        n = qpos_.shape[0]
        state = np.empty((n, self.nstate))
        state[:, 0] = np.asarray(time, np.float64).reshape(n)
        state[:, self._qpos], state[:, self._qvel] = qpos_, qvel_
        if m.na:
            state[:, self._act] = act_
        state[:, self._tail:] = self._tail_values
        control = np.repeat(ctrl_[:, None, :], self.n_substeps, axis=1)
        with self._lock:
            st, sens = self._rollout.rollout(
                m, self._datas, state, control, nstep=self.n_substeps, initial_warmstart=warm_,
                skip_checks=False,
            )
        last, sens = st[:, -1].copy(), sens[:, -1]
        # MuJoCo resets a diverged MjData to qpos0 (time back to 0) instead of failing. Turn a
        # non-finite input or such a silent reset into NaN so the env marks the step unstable.
        expected_time = state[:, 0] + self.n_substeps * m.opt.timestep
        bad = ~np.all(np.isfinite(state[:, 1:self._tail]), axis=1) | (np.abs(last[:, 0] - expected_time) > 1e-6)
        last[bad, 1:self._tail] = np.nan
        f32 = np.float32 if qpos.dtype == np.float32 else np.float64

        def shape(a: np.ndarray, k: int) -> np.ndarray:
            return a.reshape(*lead, k).astype(f32)

        return (
            shape(last[:, self._qpos], m.nq),
            shape(last[:, self._qvel], m.nv),
            shape(last[:, self._act], m.na),
            last[:, 0].reshape(lead).astype(f32),
            shape(sens, m.nsensordata),
        )

    def step(self, physics: Physics, ctrl: jax.Array) -> Physics:
        p = physics
        shapes = (
            jax.ShapeDtypeStruct(p.qpos.shape, p.qpos.dtype),
            jax.ShapeDtypeStruct(p.qvel.shape, p.qvel.dtype),
            jax.ShapeDtypeStruct(p.act.shape, p.act.dtype),
            jax.ShapeDtypeStruct(p.time.shape, p.time.dtype),
            jax.ShapeDtypeStruct(p.sensordata.shape, p.sensordata.dtype),
        )
        qpos, qvel, act, time, sens = jax.pure_callback(
            self._host_step, shapes, p.qpos, p.qvel, p.act, p.time, ctrl.astype(p.ctrl.dtype), p.qacc_warmstart,
            vmap_method="broadcast_all",
        )
        return p.replace(qpos=qpos, qvel=qvel, act=act, time=time, sensordata=sens, ctrl=ctrl.astype(p.ctrl.dtype))


def make_backend(model: mujoco.MjModel, n_substeps: int, impl: str | None = None, nthread: int | None = None) -> Backend:
    """Backend for ``impl`` (default: ``default_impl()``)."""
    impl = impl or default_impl()
    if impl not in IMPLS:
        raise unknown("impl", impl, IMPLS)
    if impl == "c":
        return NativeBackend(model, n_substeps, nthread)
    return MjxBackend(model, n_substeps, impl)

