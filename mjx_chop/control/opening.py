"""The hand motion that opens the chopsticks in physics: a hand reference the sticks can follow.

The grip IK's opening (``grip/opening.py``) is kinematic: it moves the fingers as if the sticks
were rigidly attached to the contacts. Played through the PD servos it does not open the pair
(the upper stick turned out of the pair's plane and the score fell, ``make tracking-learns``,
``hand_reference_open_loop``), so a policy rewarded for following both that hand reference and
the sticks' reference is asked for two incompatible things.

Here the opening is found in the simulator itself. An open-loop policy moves the hand's PD
targets along one direction v (n_hand,) rad, scaled by the maneuver's normalized opening
φ(t + lead)/φ_max, through the env's low-pass filter. The cross-entropy method chooses v to
maximize the sticks' part of the tracking reward (exp of the chop_pos, chop_rot and contact terms;
the hand term is left out: it is what this search defines). The hand's realized motion under
the best v, regressed on φ(t), gives dq/dφ (rad/rad), and the grip's hand reference becomes
q̃(t) = q_settled + φ(t)·dq/dφ: the way the hand moves when the sticks open as planned.
"""
from __future__ import annotations

import dataclasses
import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.control.tracking import Grip, TrackingEnv
from mjx_chop.errors import ConfigError
from mjx_chop.grip.maneuvers import opening_angles


@dataclasses.dataclass(frozen=True)
class OpeningSearch:
    """Cross-entropy search over hand-target directions v (rad)."""

    iterations: int = 16
    population: int = 32
    elite: int = 6
    init_std: float = 0.08  # rad, per joint
    max_target: float | None = None  # rad: |v| bound; None → the env's action range (limit × scale)
    std_momentum: float = 0.7  # std_{k+1} = m·std_k + (1 − m)·std(elite)
    lead_steps: int = 3  # control steps the targets lead φ(t): the filter and the servos lag
    seed: int = 0

    def validate(self) -> None:
        for name in ("iterations", "population", "elite"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}={getattr(self, name)} must be ≥ 1")
        if self.elite > self.population:
            raise ConfigError(f"elite={self.elite} must be ≤ population={self.population}")
        if not self.init_std > 0 or not (self.max_target is None or self.max_target > 0):
            raise ConfigError(f"init_std={self.init_std} and max_target={self.max_target} must be > 0")
        if not 0.0 <= self.std_momentum < 1.0:
            raise ConfigError(f"std_momentum={self.std_momentum} is out of range; allowed: [0, 1)")
        if self.lead_steps < 0:
            raise ConfigError(f"lead_steps={self.lead_steps} must be ≥ 0")


class OpeningResult(NamedTuple):
    """Per grip (leading B): ``direction`` (B, n_hand) rad, ``dq_dphi`` (B, n_hand) rad/rad,
    ``stick_score`` (B,) of the best direction, ``zero_stick_score`` (B,) of v = 0,
    ``fit_r2`` (B,) share of the realized hand motion that φ(t)·dq/dφ explains,
    ``history`` (iterations, B) best stick score per iteration."""

    direction: np.ndarray
    dq_dphi: np.ndarray
    stick_score: np.ndarray
    zero_stick_score: np.ndarray
    fit_r2: np.ndarray
    history: np.ndarray


def openings(env: TrackingEnv) -> np.ndarray:
    """(M, n_ref) φ(t) rad of each maneuver at the control rate (the grip's reference timing)."""
    c = env.config
    return np.stack([opening_angles(m, env.n_ref, c.scene.ctrl_dt, c.episode_steps * c.scene.ctrl_dt)
                     for m in c.maneuvers])


def normalized_openings(env: TrackingEnv) -> np.ndarray:
    """(M, n_ref) φ(t)/φ_max of each maneuver."""
    return openings(env) / np.array([m.max_opening for m in env.config.maneuvers])[:, None]


def play_direction(env: TrackingEnv, grip: Grip, direction: jax.Array, maneuver: jax.Array,
                   lead_steps: int) -> tuple[jax.Array, jax.Array, jax.Array]:
    """One maneuver with PD targets δq(t) = direction · φ(t + lead)/φ_max (the action inverts the
    low-pass filter, clipped at the action limit). Returns per step (T,): the sticks' reward
    (0 after the grip is lost), the full reward (same mask), and the hand pose (T, n_hand) rad."""
    c = env.config
    phi = jnp.asarray(normalized_openings(env), jnp.float32)
    stick_terms = [k for k in c.reward_scales if k != "hand"]

    def body(carry, t):
        s, alive = carry
        target = direction * phi[maneuver, jnp.minimum(t + lead_steps, env.n_ref - 1)]
        nxt = env.step(s, env.action_for(target, s.info["delta"]), grip)
        ok = (nxt.reward > 0).astype(jnp.float32)
        sticks = ok * jnp.exp(sum(nxt.metrics[f"reward/{k}"] for k in stick_terms))
        out = (sticks * alive, nxt.reward * alive, nxt.pipeline_state.qpos[env.base.hand_qadr])
        alive = alive * (1.0 - nxt.done * (1.0 - nxt.info["truncation"]))
        return (nxt, alive), out

    start = env.reset(jax.random.key(0), grip, maneuver)
    _, out = jax.lax.scan(body, (start, jnp.ones(())), jnp.arange(1, c.episode_steps + 1))
    return out


@functools.lru_cache(maxsize=8)
def _population_scores(env: TrackingEnv, lead_steps: int):
    """(cached per env: every BO round reuses one compile) jit: (grips (leading B), directions (B, P, n_hand)) → stick score (B, P), mean over maneuvers."""
    m_idx = jnp.arange(env.n_maneuvers)

    def per_direction(grip, v):
        sticks, _, _ = jax.vmap(lambda m: play_direction(env, grip, v, m, lead_steps))(m_idx)
        return jnp.mean(jnp.sum(sticks, axis=-1)) / env.config.episode_steps

    return jax.jit(jax.vmap(jax.vmap(per_direction, in_axes=(None, 0)), in_axes=(0, 0)))


@functools.lru_cache(maxsize=8)
def _hand_motion(env: TrackingEnv, lead_steps: int):
    """(cached per env) jit: (grips, directions (B, n_hand)) → hand poses (B, M, T, n_hand) rad."""
    m_idx = jnp.arange(env.n_maneuvers)

    def per_grip(grip, v):
        return jax.vmap(lambda m: play_direction(env, grip, v, m, lead_steps)[2])(m_idx)

    return jax.jit(jax.vmap(per_grip))


def fit_opening(env: TrackingEnv, grips: Grip, hand_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """dq/dφ (B, n_hand) rad/rad, least squares of the realized displacement q(t) − q_settled
    on φ(t) over every maneuver and step, and its R² (B,). ``hand_q`` (B, M, T, n_hand)."""
    phi = openings(env)[:, 1:env.config.episode_steps + 1]  # (M, T) rad, the steps played
    displacement = hand_q - np.asarray(grips.q_hand_ref)[:, :, :1]  # (B, M, T, n_hand)
    dq = np.einsum("bmtj,mt->bj", displacement, phi) / np.sum(phi ** 2)
    residual = displacement - phi[None, :, :, None] * dq[:, None, None]
    r2 = 1.0 - np.sum(residual ** 2, axis=(1, 2, 3)) / np.maximum(np.sum(displacement ** 2, axis=(1, 2, 3)), 1e-12)
    return dq, r2


def with_opening(env: TrackingEnv, grips: Grip, dq_dphi: np.ndarray, direction: np.ndarray | None = None,
                 lead_steps: int = OpeningSearch.lead_steps) -> Grip:
    """The grips (leading B) with hand reference q̃(t) = q̃(0) + φ(t)·dq/dφ, dq/dφ (B, n_hand), and,
    given the searched ``direction`` (B, n_hand) rad, its open-loop drive δq(t) = v·φ(t + lead)/φ_max
    (``Grip.drive``, what ``play_direction`` plays)."""
    phi = openings(env)  # (M, n_ref) rad
    settled = np.asarray(grips.q_hand_ref)[:, :, :1]  # (B, M, 1, n_hand)
    ref = settled + phi[None, :, :, None] * np.asarray(dq_dphi)[:, None, None, :]
    out = dataclasses.replace(grips, q_hand_ref=jnp.asarray(ref, grips.q_hand_ref.dtype))
    if direction is not None:
        norm = normalized_openings(env)
        led = norm[:, np.minimum(np.arange(env.n_ref) + lead_steps, env.n_ref - 1)]  # (M, n_ref)
        drive = led[None, :, :, None] * np.asarray(direction)[:, None, None, :]
        out = dataclasses.replace(out, drive=jnp.asarray(drive, grips.drive.dtype))
    return out


def cross_entropy_maximize(score: Callable[[np.ndarray], np.ndarray], batch: int, dim: int, bound: float,
                           search: OpeningSearch, progress: str | None = None
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Maximize B independent objectives over v ∈ [−bound, bound]^dim from v = 0. ``score``:
    (B, P, dim) → (B, P). Returns (best v (B, dim), best score (B,), score of v = 0 (B,),
    best score per iteration (iterations, B)). The mean is scored in every generation."""
    rng = np.random.default_rng(search.seed)
    mean = np.zeros((batch, dim))
    std = np.full((batch, dim), search.init_std)
    best_v, best_s = np.zeros((batch, dim)), np.full(batch, -np.inf)
    history, zero = [], np.zeros(batch)
    for it in range(search.iterations):
        v = np.clip(mean[:, None] + std[:, None] * rng.standard_normal((batch, search.population, dim)), -bound, bound)
        v[:, 0] = mean
        s = np.asarray(score(v))
        if it == 0:
            zero = s[:, 0]
        order = np.argsort(-s, axis=1)[:, :search.elite]
        elite = np.take_along_axis(v, order[..., None], axis=1)
        top = np.take_along_axis(s, order[:, :1], axis=1)[:, 0]
        better = top > best_s
        best_v[better] = elite[better, 0]
        best_s = np.maximum(best_s, top)
        mean = elite.mean(axis=1)
        std = search.std_momentum * std + (1.0 - search.std_momentum) * elite.std(axis=1) + 1e-3
        history.append(best_s.copy())
        if progress:
            print(f"{progress} {it + 1}/{search.iterations}: best " + " ".join(f"{x:.4f}" for x in best_s), flush=True)
    return best_v, best_s, zero, np.stack(history)


def search_opening(env: TrackingEnv, grips: Grip, search: OpeningSearch = OpeningSearch(),
                   progress: bool = False) -> OpeningResult:
    """Cross-entropy search of the hand direction that opens each grip's sticks (grips with a
    leading B; one compile for any B and any grips of this env)."""
    search.validate()
    b, n = grips.valid.shape[0], env.action_size
    bound = search.max_target or env.config.action_limit * env.config.action_scale
    scores = _population_scores(env, search.lead_steps)
    best_v, best_s, zero, history = cross_entropy_maximize(
        lambda v: scores(grips, jnp.asarray(v, jnp.float32)), b, n, bound, search,
        "opening search (stick score)" if progress else None)
    hand_q = np.asarray(_hand_motion(env, search.lead_steps)(grips, jnp.asarray(best_v, jnp.float32)))
    dq, r2 = fit_opening(env, grips, hand_q)
    return OpeningResult(direction=best_v, dq_dphi=dq, stick_score=best_s, zero_stick_score=zero,
                         fit_r2=r2, history=history)
