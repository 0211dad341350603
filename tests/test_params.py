"""Per-environment physics (``PhysicsParams``) on both backends, the noslip refusal, bad input,
and the native batch's determinism at 1 and 2 threads (reduced scene)."""
from __future__ import annotations


import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_chop.errors import ConfigError
from mjx_chop.scene import reduced_config
from mjx_chop.sim.env import ChopsticksEnv, EnvConfig
from mujoco import batch as mj_batch

from mjx_chop.sim.backends import batch_model
from mjx_chop.sim.params import PARAM_NAMES, batch_params, default_params, make_params, write_to_batch

BATCH = 4
STEPS = 10  # control steps (40 physics steps)
CHANGED = 2  # the env whose physics differs
KP_SCALE = 3.0  # hand servo stiffness in the changed env
# MJX vs native on the same change: the effect of tripling kp on the hand joints after 40
# physics steps, compared between engines (float32 vs float64, different solvers).
EFFECT_ATOL = 0.01  # rad
MIN_EFFECT = 0.04  # rad: the change must move the hand far more than the engines disagree


@pytest.fixture(scope="module")
def envs():
    return {impl: ChopsticksEnv(EnvConfig(scene=reduced_config(), impl=impl)) for impl in ("jax", "c")}


def _changed_params(env: ChopsticksEnv):
    base = default_params(env.mj_model)
    kp = np.tile(np.asarray(base.kp), (BATCH, 1))
    kp[CHANGED] *= KP_SCALE
    return batch_params(make_params(env.mj_model, env.impl, kp=kp), env.mj_model, BATCH)


def _rollout(env: ChopsticksEnv, params):
    """qpos (STEPS, BATCH, nq) under a fixed action sequence, with per-env ``params``."""
    actions = 0.3 * jnp.sin(jnp.arange(STEPS)[:, None, None] * 0.7 + jnp.arange(env.action_size)[None, None, :])
    actions = jnp.broadcast_to(actions, (STEPS, BATCH, env.action_size))

    axes = None if params is None else 0

    @jax.jit
    def run(params):
        s = jax.vmap(env.reset, in_axes=(0, axes))(jax.random.split(jax.random.key(0), BATCH), params)
        def body(s, a):
            s = jax.vmap(env.step, in_axes=(0, 0, axes))(s, a, params)
            return s, s.physics.qpos
        return jax.lax.scan(body, s, actions)[1]

    return np.asarray(run(params))


@pytest.fixture(scope="module")
def runs(envs):
    out = {}
    for impl, env in envs.items():
        base = batch_params(make_params(env.mj_model, impl), env.mj_model, BATCH)
        out[impl] = (_rollout(env, base), _rollout(env, _changed_params(env)))
    return out


@pytest.mark.parametrize("impl", ["jax", "c"])
def test_one_env_changed_changes_that_env_only(envs, runs, impl) -> None:
    base, changed = runs[impl]
    hand = np.asarray(envs[impl].hand_qadr)
    others = [i for i in range(BATCH) if i != CHANGED]
    np.testing.assert_allclose(changed[:, others], base[:, others], atol=1e-6, rtol=0)
    effect = np.abs(changed[:, CHANGED, hand] - base[:, CHANGED, hand]).max()
    print(f"{impl}: kp ×{KP_SCALE} moved the hand by up to {effect:.4f} rad")
    assert effect > MIN_EFFECT


def test_backends_agree_on_the_same_change(envs, runs) -> None:
    hand = np.asarray(envs["jax"].hand_qadr)
    effect = {impl: runs[impl][1][:, CHANGED, hand] - runs[impl][0][:, CHANGED, hand] for impl in runs}
    err = np.abs(effect["jax"] - effect["c"]).max()
    print(f"effect of kp ×{KP_SCALE}: MJX vs native differ by {err:.2e} rad")
    assert err < EFFECT_ATOL


def test_default_params_are_the_model_exactly(envs, runs) -> None:
    """Native: the model's own values, float32 in the pytree, reach the batch as the model's
    float64 values (a 1e-8 rounding of solimp alone changed 5 of 50 relocation outcomes), while a
    changed entry is written as given; a rollout passing them steps bit for bit like one passing
    none, also after changed params were written."""
    model = envs["c"].mj_model
    base = jax.tree.map(np.asarray, default_params(model))
    rounded = [name for name, field in (("pair_solimp", model.pair_solimp), ("pair_solref", model.pair_solref),
                                        ("body_mass", model.body_mass))
               if np.any(field.astype(np.float32).astype(np.float64) != field)]
    assert rounded, "the reduced scene must have parameters float32 cannot hold exactly"
    rows = {name: np.broadcast_to(getattr(base, name), (2,) + getattr(base, name).shape).copy() for name in PARAM_NAMES}
    rows["pair_solimp"][1, 0, 0] = 0.5
    batch = mj_batch.Batch(batch_model(model), nsim=2, nthread=1)
    write_to_batch(batch, model, rows)
    solimp = batch.expand("pair_solimp")
    np.testing.assert_array_equal(solimp[0], model.pair_solimp)
    assert solimp[1, 0, 0] == np.float32(0.5) and np.array_equal(solimp[1, 1:], model.pair_solimp[1:])
    for field, value in (("pair_friction", model.pair_friction), ("pair_solref", model.pair_solref),
                         ("opt.impratio", model.opt.impratio), ("actuator_gainprm", model.actuator_gainprm),
                         ("actuator_biasprm", model.actuator_biasprm), ("body_mass", model.body_mass),
                         ("body_inertia", model.body_inertia)):
        np.testing.assert_array_equal(batch.expand(field)[:], np.broadcast_to(value, (2,) + np.shape(value)), err_msg=field)

    plain = _rollout(envs["c"], None)
    np.testing.assert_array_equal(runs["c"][0], plain)
    assert np.abs(runs["c"][1][:, CHANGED] - plain[:, CHANGED]).max() > MIN_EFFECT


def test_noslip_refused_on_jax_and_honoured_on_native() -> None:
    env = ChopsticksEnv(EnvConfig(scene=reduced_config(noslip_iterations=10), impl="c"))
    assert env.mj_model.opt.noslip_iterations == 10
    with pytest.raises(ConfigError, match="noslip_iterations=10 cannot be honoured by impl 'jax'"):
        ChopsticksEnv(EnvConfig(scene=reduced_config(noslip_iterations=10), impl="jax"))
    with pytest.raises(ConfigError, match="noslip_iterations=5 cannot be honoured by impl 'jax'"):
        make_params(env.mj_model, "jax", noslip_iterations=5)
    make_params(env.mj_model, "c", noslip_iterations=5)  # allowed natively


def test_discrete_integrator_refused_on_mjx_and_built_natively() -> None:
    """MJX accepts a model with the discrete integrator and would step it as something else."""
    env = ChopsticksEnv(EnvConfig(scene=reduced_config(integrator="discrete"), impl="c"))
    assert env.mj_model.opt.integrator == mujoco.mjtIntegrator.mjINT_DISCRETE
    assert ChopsticksEnv(EnvConfig(scene=reduced_config(), impl="c")).mj_model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    with pytest.raises(ConfigError, match="integrator 'discrete' cannot be honoured by impl 'jax'"):
        ChopsticksEnv(EnvConfig(scene=reduced_config(integrator="discrete"), impl="jax"))


@pytest.mark.parametrize("change, message", [
    ({"pair_friction": -0.1}, r"pair_friction=-0.1 is out of range; allowed: ≥ 0"),
    ({"pair_solimp": [0.9, 1.2, 0.001, 0.5, 2.0]}, r"pair_solimp dwidth=1.2 is out of range; allowed: \(0, 1\)"),
    ({"pair_solimp": [0.0, 0.95, 0.001, 0.5, 2.0]}, r"pair_solimp d0=0 is out of range"),
    ({"impratio": 0.0}, r"impratio=0 is out of range; allowed: > 0"),
    ({"noslip_iterations": -1}, r"noslip_iterations=-1 is out of range"),
    ({"body_mass": -1.0}, r"body_mass=-1 is out of range"),
    ({"friction": 1.0}, r"unknown physics parameter\(s\) \['friction'\]"),
])
def test_bad_physics_parameters_are_refused(envs, change, message) -> None:
    with pytest.raises(ConfigError, match=message):
        make_params(envs["c"].mj_model, "c", **change)


def test_bad_thread_count_is_refused() -> None:
    with pytest.raises(ConfigError, match="nthread=0 must be ≥ 1"):
        ChopsticksEnv(EnvConfig(scene=reduced_config(), impl="c", nthread=0))


def test_native_batch_is_bitwise_identical_at_1_and_2_threads() -> None:
    out = []
    for nthread in (1, 2):
        env = ChopsticksEnv(EnvConfig(scene=reduced_config(), impl="c", nthread=nthread, reset_noise=0.01))
        params = batch_params(make_params(env.mj_model, "c", impratio=np.array([1.0, 2.0, 5.0, 10.0])), env.mj_model,
                              BATCH)
        out.append(_rollout(env, params))
    np.testing.assert_array_equal(out[0], out[1])
