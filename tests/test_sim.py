"""Simulation core on the reduced scene: MJX against native MuJoCo, grip hold, robustness,
non-finite handling, determinism. One compiled batched reset and one compiled rollout per backend
are shared by the module: tracing MJX's reset or step costs ~12 s each time even when the
persistent cache holds the compiled program."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_chop.errors import ConfigError
from mjx_chop.scene import reduced_config
from mjx_chop.sim.env import ChopsticksEnv, EnvConfig

# Named tolerances for MJX vs native MuJoCo after 100 physics steps (25 control steps of 4
# sub-steps) from the same state with the same controls. Contacts make the two engines
# diverge slowly (different collision and solver arithmetic, float32 vs float64).
HAND_QPOS_ATOL = 0.02  # rad
STICK_POS_ATOL = 0.005  # m (measured 2.9 mm with the IK grip keyframe)
# Grip hold: the keyframe grip keeps both stick tips within this distance of their start for
# HOLD_SECONDS (the measured drift is printed by the test).
HOLD_SECONDS = 5.0
HOLD_TIP_BOUND = 0.02  # m

N_COMPARE = 25  # control steps
BATCH = 8


def _rollout_fn(env: ChopsticksEnv):
    def rollout(states, actions):
        def body(s, a):
            s = jax.vmap(env.step)(s, a)
            return s, (s.physics.qpos, s.reward, s.done)

        return jax.lax.scan(body, states, actions)

    return jax.jit(rollout)


@pytest.fixture(scope="module")
def envs():
    cfg = reduced_config()
    return {impl: ChopsticksEnv(EnvConfig(scene=cfg, impl=impl, reset_noise=0.005)) for impl in ("jax", "c")}


@pytest.fixture(scope="module")
def rollouts(envs):
    return {impl: _rollout_fn(env) for impl, env in envs.items()}


@pytest.fixture(scope="module")
def resets(envs):
    """jit(vmap(reset)) per backend: keys (BATCH,) → states."""
    return {impl: jax.jit(jax.vmap(env.reset)) for impl, env in envs.items()}


def _tips_world(m: mujoco.MjModel, qpos: np.ndarray) -> np.ndarray:
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    return np.array([d.site("stick1_tip").xpos, d.site("stick2_tip").xpos])


def test_mjx_matches_native(envs, rollouts, resets) -> None:
    keys = jax.random.split(jax.random.key(0), BATCH)
    actions = 0.01 * jax.random.uniform(jax.random.key(1), (N_COMPARE, BATCH, envs["jax"].action_size), minval=-1, maxval=1)
    out = {}
    for impl in ("jax", "c"):
        _, (qpos, _, _) = rollouts[impl](resets[impl](keys), actions)
        out[impl] = np.asarray(qpos)
    env = envs["jax"]
    hand = np.asarray(env.hand_qadr)
    err_hand = np.abs(out["jax"][..., hand] - out["c"][..., hand]).max()
    m = env.mj_model
    adr = [m.jnt_qposadr[m.joint(f"stick{i}_free").id] for i in (1, 2)]
    err_stick = max(np.abs(out["jax"][..., a:a + 3] - out["c"][..., a:a + 3]).max() for a in adr)
    print(f"MJX vs native after {N_COMPARE * env.config.scene.n_substeps} physics steps: "
          f"hand qpos {err_hand:.2e} rad, stick position {err_stick:.2e} m")
    assert err_hand < HAND_QPOS_ATOL and err_stick < STICK_POS_ATOL


@pytest.mark.parametrize("impl", ["jax", "c"])
def test_grip_holds(envs, impl) -> None:
    env = ChopsticksEnv(EnvConfig(scene=reduced_config(), impl=impl))
    n = int(round(HOLD_SECONDS / env.dt))
    s = jax.jit(env.reset)(jax.random.key(0))
    tips0 = _tips_world(env.mj_model, np.asarray(s.physics.qpos))

    @jax.jit
    def hold(s):
        return jax.lax.scan(lambda s, _: (env.step(s, jnp.zeros(env.action_size)), None), s, None, length=n)[0]

    s = hold(s)
    drift = np.linalg.norm(_tips_world(env.mj_model, np.asarray(s.physics.qpos)) - tips0, axis=1)
    print(f"{impl}: stick tip drift after {HOLD_SECONDS} s: {1000 * drift[0]:.2f} mm, {1000 * drift[1]:.2f} mm")
    assert np.all(drift < HOLD_TIP_BOUND)


def test_random_actions_stay_finite(envs, rollouts, resets) -> None:
    """400 full-range random-action control steps (4 s) at batch 8 (MJX-JAX), as 16 calls of the
    module's 25-step rollout: no NaN anywhere, and no step was discarded as unstable."""
    env = envs["jax"]
    s = resets["jax"](jax.random.split(jax.random.key(3), BATCH))
    for k in jax.random.split(jax.random.key(4), 400 // N_COMPARE):
        s, _ = rollouts["jax"](s, jax.random.uniform(k, (N_COMPARE, BATCH, env.action_size), minval=-1, maxval=1))
        assert not np.any(np.asarray(s.metrics["unstable"]))
    assert np.all(np.isfinite(np.asarray(s.physics.qpos)))
    assert np.all(np.isfinite(np.asarray(s.physics.qvel)))
    assert np.all(np.isfinite(np.asarray(s.obs["state"])))


@pytest.mark.parametrize("impl", ["jax", "c"])
def test_nonfinite_state_is_done_not_propagated(envs, rollouts, resets, impl) -> None:
    """Env 3 of the batch starts with a NaN speed: each of its steps is done, unstable, reward 0,
    and discarded (its state stays the one before); the other envs step on unaffected."""
    env, bad = envs[impl], 3
    s = resets[impl](jax.random.split(jax.random.key(0), BATCH))
    bad_qvel = s.physics.qvel.at[bad, 3].set(jnp.nan)
    physics = s.physics.replace(qvel=bad_qvel)
    if impl == "jax":
        physics = physics.replace(mjx_data=physics.mjx_data.replace(qvel=bad_qvel))
    s_bad = s.replace(physics=physics)
    out, (qpos, reward, done) = rollouts[impl](s_bad, jnp.zeros((N_COMPARE, BATCH, env.action_size)))
    others = np.arange(BATCH) != bad
    assert np.all(np.asarray(done)[:, bad] == 1.0) and np.all(np.asarray(reward)[:, bad] == 0.0)
    assert float(out.metrics["unstable"][bad]) == 1.0
    assert not np.any(np.asarray(done)[0, others]) and not np.any(np.asarray(out.metrics["unstable"])[others])
    # the diverged steps are discarded: the state stays what it was before them
    np.testing.assert_array_equal(np.asarray(qpos)[:, bad], np.broadcast_to(np.asarray(s_bad.physics.qpos)[bad],
                                                                           np.asarray(qpos)[:, bad].shape))
    assert np.all(np.isfinite(np.asarray(out.physics.qpos)[others]))
    assert np.any(np.asarray(qpos)[-1, others] != np.asarray(s_bad.physics.qpos)[others])  # they moved


def test_same_key_same_state_bitwise(envs, rollouts, resets) -> None:
    env = envs["jax"]
    keys = jax.random.split(jax.random.key(7), BATCH)
    actions = jax.random.uniform(jax.random.key(8), (N_COMPARE, BATCH, env.action_size), minval=-1, maxval=1)
    runs = []
    for _ in range(2):
        s, _ = rollouts["jax"](resets["jax"](keys), actions)
        runs.append(np.asarray(s.physics.qpos))
    np.testing.assert_array_equal(runs[0], runs[1])
    other = resets["jax"](jax.random.split(jax.random.key(9), BATCH))
    assert not np.array_equal(np.asarray(other.physics.qpos), np.asarray(resets["jax"](keys).physics.qpos))


def test_backends_share_observation_layout(envs, resets) -> None:
    keys = jax.random.split(jax.random.key(0), BATCH)
    sj, sc = resets["jax"](keys), resets["c"](keys)
    assert sj.obs["state"].shape == sc.obs["state"].shape == (BATCH, envs["jax"].observation_size)
    # one env's values (the batch's others start with other hand noise; where a fingertip starts
    # pressed into a stick the two engines' touch readings differ by up to 0.09 at reset)
    np.testing.assert_allclose(np.asarray(sj.obs["state"][0]), np.asarray(sc.obs["state"][0]), atol=2e-3)


def test_unknown_impl_and_model_fields_on_native() -> None:
    with pytest.raises(ConfigError, match="unknown impl 'cuda'; allowed: jax, warp, c"):
        ChopsticksEnv(EnvConfig(scene=reduced_config(), impl="cuda"))
    if jax.default_backend() != "gpu":  # on a GPU machine with warp installed, warp is allowed
        with pytest.raises(ConfigError, match="needs a CUDA GPU"):
            ChopsticksEnv(EnvConfig(scene=reduced_config(), impl="warp"))
