"""Contact-parameter sweeps as one compiled program, and domain randomization (issue 14)."""
from __future__ import annotations

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_chop.errors import ConfigError
from mjx_chop.jobs.checkpoint import load_state
from mjx_chop.jobs.sweep import SweepConfig, SweepProgram, parse_values, run_sweep
from mjx_chop.sim.params import DomainRandomization, default_params

# Two impratio settings far apart, one seed each; tiny budget on a 20-step task.
TINY = SweepConfig(param="impratio", hand_reference="ik", values=(0.5, 10.0), seeds=(0,), envs_per_group=4, num_epochs=2, epochs_per_call=1,
                   episode_steps=20, hidden=(32, 32))


@pytest.fixture(scope="module")
def program() -> SweepProgram:
    return SweepProgram(TINY)


def test_each_group_trains_on_its_own_physics(program) -> None:
    """Group k of the vmapped sweep = a standalone trainer with setting k (same key): the same
    first epoch (later epochs part by float rounding of the batched matmuls, which the contact
    dynamics amplify) and the same deterministic evaluation; the two settings differ."""
    p = program
    state = p.init(p.keys, p.grip, p.physics)
    _, metrics = p.run_epochs(state, p.grip, p.physics)
    ev = p.evaluate(state.normalizer, state.params, p.grip, p.physics)
    run_one, init_one, eval_one = jax.jit(p.trainer.run_epochs), jax.jit(p.trainer.init), jax.jit(p.trainer.evaluate)
    for g in range(TINY.n_groups):
        phys = jax.tree.map(lambda a: a[g], p.physics)
        alone = init_one(p.keys[g], p.grip, phys)
        _, m_alone = run_one(alone, p.grip, phys)
        np.testing.assert_allclose(np.asarray(metrics["reward"][g]), np.asarray(m_alone["reward"]), rtol=1e-5)
        ev_alone = eval_one(alone.normalizer, alone.params, p.grip, phys)
        np.testing.assert_allclose(np.asarray(ev.qpos[g]), np.asarray(ev_alone.qpos), atol=1e-4)
    q = np.asarray(ev.qpos)
    assert np.max(np.abs(q[0] - q[1])) > 1e-4  # impratio 0.5 vs 10 moved the hands differently


def test_sweep_compiles_once_and_resumes_to_the_same_result(program, tmp_path) -> None:
    straight = run_sweep(TINY, str(tmp_path / "a"), throughput=False, log=lambda m: None, program=program)
    assert straight["compiles"] == 1
    assert set(straight) >= {"values", "final_scores", "seeds", "compiles", "max_penetration_m"}
    assert len(straight["final_scores"]) == 2 and len(straight["curves"]["eval_score"]) == 2
    # killed after the first call, then the same command again
    assert run_sweep(TINY, str(tmp_path / "b"), stop_after=1, throughput=False, log=lambda m: None,
                     program=program) is None
    resumed = run_sweep(TINY, str(tmp_path / "b"), throughput=False, log=lambda m: None, program=program)
    assert resumed["final_scores"] == straight["final_scores"]
    assert resumed["curves"]["eval_score"] == straight["curves"]["eval_score"]
    assert program.traces == 1  # three runs, one training program
    with open(tmp_path / "b" / "sweep.json") as f:
        assert json.load(f)["provenance"]["commit"]
    assert os.path.exists(tmp_path / "b" / "sweep.png")
    # a resume with another config is refused, not mixed in
    other = SweepConfig(**{**TINY.__dict__, "values": (0.5, 2.0)})
    with pytest.raises(ConfigError, match="another config"):
        run_sweep(other, str(tmp_path / "b"), throughput=False, log=lambda m: None)


def test_checkpoint_round_trip_keeps_keys_and_refuses_other_shapes(tmp_path) -> None:
    from mjx_chop.jobs.checkpoint import save_state

    tree = {"k": jax.random.split(jax.random.key(3), 2), "x": jnp.arange(3.0)}
    save_state(str(tmp_path / "s.npz"), tree, {"calls": 1})
    back, extra = load_state(str(tmp_path / "s.npz"), tree)
    assert extra == {"calls": 1}
    np.testing.assert_array_equal(jax.random.key_data(back["k"]), jax.random.key_data(tree["k"]))
    with pytest.raises(ConfigError, match="another shape"):
        load_state(str(tmp_path / "s.npz"), {"k": tree["k"], "x": jnp.arange(4.0)})


@pytest.mark.parametrize("param,values,match", [
    ("stiffness", [1.0], "sweep parameter"),
    ("solimp", [[0.85, 1.2, 0.001]], "out of range"),
    ("solimp", [[0.9, 0.95]], "ragged"),
    ("solimp", [[0.9, 0.95, 0.001], [0.9, 0.95]], "ragged"),
    ("impratio", [], "non-empty"),
    ("impratio", [0.0], "out of range"),
    ("friction", [-0.1], "out of range"),
    ("impratio", "[1, 2", "not JSON"),
    ("impratio", [1.0, 1.0], "repeat"),
])
def test_bad_sweep_values_are_refused(param, values, match) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_values(param, values)


def test_paper_solimp_values_parse() -> None:
    assert parse_values("solimp", "[[0.85, 0.9, 0.001], [0.99, 0.999, 0.001]]")[1] == [0.99, 0.999, 0.001]
    assert parse_values("impratio", [0.5, 1, 10]) == [0.5, 1.0, 10.0]


# ----------------------------------------------------------------------------- domain randomization
def test_domain_randomization_ranges_and_determinism(program) -> None:
    m = program.env.mj_model
    base = default_params(m)
    dr = DomainRandomization(friction=(0.5, 1.5), mass=(0.8, 1.2), kp=(0.9, 1.1))
    keys = jax.random.split(jax.random.key(0), 256)
    draws = jax.jit(jax.vmap(dr.sample, in_axes=(0, None)))(keys, base)
    again = jax.jit(jax.vmap(dr.sample, in_axes=(0, None)))(keys, base)
    for a, b in zip(jax.tree.leaves(draws), jax.tree.leaves(again)):
        np.testing.assert_array_equal(a, b)
    f = np.asarray(draws.pair_friction[:, :, 0]) / np.asarray(base.pair_friction[:, 0])
    assert f.min() >= 0.5 - 1e-6 and f.max() <= 1.5 + 1e-6 and f.max() - f.min() > 0.8  # spans the range
    np.testing.assert_allclose(f, np.broadcast_to(f[:, :1], f.shape), rtol=1e-5)  # one factor per episode
    np.testing.assert_array_equal(draws.pair_friction[:, :, 2:], np.broadcast_to(base.pair_friction[:, 2:],
                                                                                 draws.pair_friction[:, :, 2:].shape))
    mass = np.asarray(draws.body_mass[:, 1:]) / np.asarray(base.body_mass[1:])
    assert mass.min() >= 0.8 - 1e-6 and mass.max() <= 1.2 + 1e-6
    np.testing.assert_array_equal(draws.kv, np.broadcast_to(base.kv, draws.kv.shape))  # kv range off
    with pytest.raises(ConfigError, match="friction"):
        DomainRandomization(friction=(1.2, 0.8)).validate()


def test_trainer_draws_physics_per_episode(program) -> None:
    from mjx_chop.control.ppo import make_train

    dr = DomainRandomization(friction=(0.5, 1.5))
    tr = make_train(program.env, program.ppo, randomize=dr)
    ts = jax.jit(tr.init)(jax.random.key(0), program.grip)
    f = np.asarray(ts.env_physics.pair_friction[:, 0, 0])
    assert f.shape == (program.ppo.num_envs,) and len(np.unique(f)) == len(f)
    ts2, metrics = jax.jit(tr.run_epochs)(ts, program.grip)
    assert np.all(np.isfinite(np.asarray(metrics["reward"])))
    assert np.any(np.asarray(ts2.env_physics.pair_friction) != np.asarray(ts.env_physics.pair_friction))  # episodes ended


def test_relocation_sweep_trains_each_setting_on_its_own_physics_and_resumes(tmp_path) -> None:
    """Task "relocate" (the suite's two-task synthetic relocation run, tiny trainer): one
    compile for a straight and a stopped-and-resumed sweep, the same result both ways; each
    group's evaluation follows its own physics (swapping the settings swaps the rollouts), and
    the two impratio settings move the sticks differently."""
    from test_relocation import tiny_relocation_run

    env, run_cfg, fake_setup = tiny_relocation_run()
    cfg = SweepConfig(param="impratio", values=(0.5, 10.0), seeds=(0,), task="relocate", relocate=run_cfg,
                      envs_per_group=4, num_epochs=2, epochs_per_call=1, hidden=(32, 32))
    prog = SweepProgram(cfg)
    straight = run_sweep(cfg, str(tmp_path / "a"), throughput=False, log=lambda m: None, program=prog,
                         make_setup=fake_setup)
    assert run_sweep(cfg, str(tmp_path / "b"), stop_after=1, throughput=False, log=lambda m: None, program=prog,
                     make_setup=fake_setup) is None
    resumed = run_sweep(cfg, str(tmp_path / "b"), throughput=False, log=lambda m: None, program=prog,
                        make_setup=lambda *a: pytest.fail("a resume must reuse the run's setup.npz"))
    assert prog.traces == 1
    for name in ("env_steps", "train_reward", "episode_len"):
        assert resumed["curves"][name] == straight["curves"][name]
    assert resumed["final_scores"] == straight["final_scores"]
    assert straight["curves"]["episode_len"] == [100, 110]  # the relocation run's curriculum
    assert len(straight["open_loop_success"]) == 2 and straight["eval_tasks"] == 2
    with open(tmp_path / "b" / "sweep.json") as f:
        assert json.load(f)["provenance"]["commit"]
    assert os.path.exists(tmp_path / "b" / "sweep.png") and os.path.exists(tmp_path / "b" / "setup.npz")
    # group g plays under setting g: swapping the groups' physics swaps their rollouts
    open_loop = prog.evaluate_relocation(None)
    prog.physics = jax.tree.map(lambda a: a[::-1], prog.physics)
    swapped = prog.evaluate_relocation(None)
    np.testing.assert_allclose(swapped["qpos"], open_loop["qpos"][::-1], atol=1e-6)
    assert np.max(np.abs(open_loop["qpos"][0] - open_loop["qpos"][1])) > 1e-5
