"""GP-UCB Bayesian optimization (paper Alg. 1; the original used GPy) in plain JAX.

Why our own GP: the problem is tiny (≤ 5 inputs, ≤ a few dozen evaluations), and ~80 lines of
JAX keep it jittable, dependency-free and deterministic; tinygp/gpjax would add a dependency for
the same Cholesky solve. The GP: constant mean, Matérn-5/2 kernel with one length scale per
input (ARD), Gaussian noise; inputs scaled to the unit cube, outputs standardized; the
hyper-parameters maximize the log marginal likelihood (Adam on their logs, several starts).

Acquisition: UCB μ + √β_t σ with β_t = ``beta_scale`` · 2 log(d t² π² / (6 δ)) (Srinivas et al.
2010, t = number of observations + 1), maximized over random candidates then refined by
projected gradient ascent. A batch of q proposals uses GP-BUCB (Desautels et al. 2014): each
pick is added as a "hallucinated" observation at its posterior mean, which shrinks σ around it
but leaves μ unchanged, and the next is picked from the updated posterior.

Feasible candidates (``BayesOpt.propose(..., pool=...)``): where only part of the box is worth
evaluating (a grip whose IK does not reach its contacts measures nothing), the acquisition is
maximized over a finite pool of points known to be feasible instead of the box — the initial
draws come from the pool too, and no pool point is proposed twice.
"""
from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax

from mjx_chop.errors import ConfigError


@dataclasses.dataclass(frozen=True)
class BOConfig:
    max_evals: int = 10  # per style (paper: at most 10)
    batch: int = 1  # q candidates proposed (and trained) together per round
    n_initial: int = 2  # evaluations before the GP is used: the default x, then uniform random
    beta_delta: float = 0.1
    beta_scale: float = 0.2  # the theoretical β is known to over-explore; 0.2 is a common scale
    n_candidates: int = 2048
    n_refine: int = 8
    refine_steps: int = 50
    fit_restarts: int = 4
    fit_steps: int = 150
    # IK-checked draws around the style's default x; the BO proposes only those whose IK reaches
    # every contact (``GripIK.feasible_pool``). 0: the whole box (then 4 of 10 standard-style
    # evaluations missed their contacts by 12–48 mm; issue 13).
    feasible_pool: int = 256

    def validate(self) -> None:
        if self.max_evals < 1 or self.batch < 1 or self.n_initial < 1:
            raise ConfigError(f"max_evals={self.max_evals}, batch={self.batch}, n_initial={self.n_initial} "
                              "must all be ≥ 1")
        if self.feasible_pool < 0:
            raise ConfigError(f"feasible_pool={self.feasible_pool} must be ≥ 0 (IK-checked draws; 0: the whole box)")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class GPParams:
    log_length: jax.Array  # (d,)
    log_amp: jax.Array  # ()
    log_noise: jax.Array  # ()


def matern52(a: jax.Array, b: jax.Array, p: GPParams) -> jax.Array:
    """(n, m) Matérn-5/2 kernel between unit-cube inputs a (n, d) and b (m, d)."""
    diff = (a[:, None, :] - b[None, :, :]) / jnp.exp(p.log_length)
    r = jnp.sqrt(jnp.sum(diff ** 2, axis=-1) + 1e-12)
    s5 = jnp.sqrt(5.0) * r
    return jnp.exp(2 * p.log_amp) * (1 + s5 + 5.0 / 3.0 * r ** 2) * jnp.exp(-s5)


def neg_log_marginal_likelihood(p: GPParams, x: jax.Array, y: jax.Array, weight: jax.Array) -> jax.Array:
    """−log p(y | x, θ) for standardized y; ``weight`` (n,) 0 masks padded rows."""
    k = matern52(x, x, p) * (weight[:, None] * weight[None, :])
    k = k + jnp.diag(jnp.exp(2 * p.log_noise) * weight + (1.0 - weight) + 1e-6)
    chol = jnp.linalg.cholesky(k)
    alpha = jax.scipy.linalg.cho_solve((chol, True), y * weight)
    nll = 0.5 * jnp.dot(y * weight, alpha) + jnp.sum(jnp.log(jnp.diag(chol)) * weight)
    nll += 0.5 * jnp.sum(weight) * jnp.log(2 * jnp.pi)
    # Weak priors keep length scales inside the cube's scale and the noise above 1e-3.
    prior = 0.5 * jnp.sum((p.log_length - jnp.log(0.3)) ** 2) + 0.5 * (p.log_noise - jnp.log(0.05)) ** 2
    return nll + prior


@functools.partial(jax.jit, static_argnames=("restarts", "steps"))
def fit_gp(key: jax.Array, x: jax.Array, y: jax.Array, weight: jax.Array, restarts: int = 4,
           steps: int = 150) -> GPParams:
    """Maximize the marginal likelihood from ``restarts`` random starts; returns the best."""
    d = x.shape[1]
    opt = optax.adam(0.05)

    def run(k: jax.Array) -> tuple[GPParams, jax.Array]:
        k1, k2 = jax.random.split(k)
        p = GPParams(jnp.log(jax.random.uniform(k1, (d,), minval=0.1, maxval=1.0)),
                     jnp.asarray(0.0), jnp.log(jax.random.uniform(k2, (), minval=0.01, maxval=0.2)))
        loss = functools.partial(neg_log_marginal_likelihood, x=x, y=y, weight=weight)

        def step(carry, _):
            p, s = carry
            g = jax.grad(loss)(p)
            u, s = opt.update(g, s, p)
            p = optax.apply_updates(p, u)
            p = GPParams(jnp.clip(p.log_length, jnp.log(0.02), jnp.log(5.0)), jnp.clip(p.log_amp, -3.0, 3.0),
                         jnp.clip(p.log_noise, jnp.log(1e-3), jnp.log(1.0)))
            return (p, s), None

        (p, _), _ = jax.lax.scan(step, (p, opt.init(p)), None, length=steps)
        return p, loss(p)

    ps, losses = jax.vmap(run)(jax.random.split(key, restarts))
    best = jnp.argmin(jnp.where(jnp.isfinite(losses), losses, jnp.inf))
    return jax.tree.map(lambda a: a[best], ps)


def posterior(p: GPParams, x: jax.Array, y: jax.Array, weight: jax.Array, xs: jax.Array,
              noise_weight: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
    """Posterior mean and standard deviation (standardized units) at xs (m, d)."""
    nw = weight if noise_weight is None else noise_weight
    k = matern52(x, x, p) * (weight[:, None] * weight[None, :])
    k = k + jnp.diag(jnp.exp(2 * p.log_noise) * nw + (1.0 - weight) + 1e-6)
    chol = jnp.linalg.cholesky(k)
    ks = matern52(xs, x, p) * weight[None, :]
    mean = ks @ jax.scipy.linalg.cho_solve((chol, True), y * weight)
    v = jax.scipy.linalg.solve_triangular(chol, ks.T, lower=True)
    var = jnp.exp(2 * p.log_amp) - jnp.sum(v ** 2, axis=0)
    return mean, jnp.sqrt(jnp.maximum(var, 1e-12))


def beta(t: int | jax.Array, d: int, cfg: BOConfig) -> jax.Array:
    return cfg.beta_scale * 2.0 * jnp.log(d * jnp.asarray(t, jnp.float32) ** 2 * jnp.pi ** 2 / (6 * cfg.beta_delta))


@functools.partial(jax.jit, static_argnames=("q", "cfg"))
def propose_unit(key: jax.Array, x: jax.Array, y: jax.Array, weight: jax.Array, q: int, cfg: BOConfig) -> jax.Array:
    """q GP-BUCB proposals in the unit cube from observations x (n, d) in [0, 1]^d, y (n,) to
    maximize (padded rows: weight 0). Returns (q, d)."""
    d = x.shape[1]
    n_obs = jnp.sum(weight)
    mu_y, sd_y = jnp.sum(y * weight) / n_obs, jnp.sqrt(jnp.sum(((y - jnp.sum(y * weight) / n_obs) * weight) ** 2) / n_obs)
    ys = (y - mu_y) / jnp.maximum(sd_y, 1e-9) * weight
    k_fit, k_cand = jax.random.split(key)
    p = fit_gp(k_fit, x, ys, weight, cfg.fit_restarts, cfg.fit_steps)
    b = beta(n_obs + 1, d, cfg)

    def pick(carry, k):
        xa, ya, wa, na = carry  # na: 1 for real observations (with noise), 0 for hallucinated

        def ucb(z):
            m, s = posterior(p, xa, ya, wa, z, na)
            return m + jnp.sqrt(b) * s

        cand = jax.random.uniform(k, (cfg.n_candidates, d))
        vals = ucb(cand)
        top = cand[jnp.argsort(-vals)[: cfg.n_refine]]
        opt = optax.adam(0.02)

        def refine(z):
            def step(carry, _):
                z, s = carry
                g = jax.grad(lambda zz: -ucb(zz[None])[0])(z)
                u, s = opt.update(g, s, z)
                return (jnp.clip(optax.apply_updates(z, u), 0.0, 1.0), s), None
            (z, _), _ = jax.lax.scan(step, (z, opt.init(z)), None, length=cfg.refine_steps)
            return z

        refined = jax.vmap(refine)(top)
        best = refined[jnp.argmax(ucb(refined))]
        mean, _ = posterior(p, xa, ya, wa, best[None], na)
        # Hallucinate the pick at its posterior mean (noise-free) in the first free (padded) row.
        slot = jnp.argmin(wa)
        xa, ya, wa, na = xa.at[slot].set(best), ya.at[slot].set(mean[0]), wa.at[slot].set(1.0), na.at[slot].set(0.0)
        return (xa, ya, wa, na), best

    pad = q
    xa = jnp.concatenate([x, jnp.zeros((pad, d))])
    ya = jnp.concatenate([ys, jnp.zeros(pad)])
    wa = jnp.concatenate([weight, jnp.zeros(pad)])
    _, picks = jax.lax.scan(pick, (xa, ya, wa, wa), jax.random.split(k_cand, q))
    return picks


@functools.partial(jax.jit, static_argnames=("q", "cfg"))
def propose_pool_unit(key: jax.Array, x: jax.Array, y: jax.Array, weight: jax.Array, pool: jax.Array,
                      available: jax.Array, q: int, cfg: BOConfig) -> jax.Array:
    """q GP-BUCB picks among ``pool`` (M, d) unit-cube points where ``available`` (M,) is 1
    (observations as ``propose_unit``). Returns their indices (q,) into the pool; a pick is not
    available to the next."""
    d = x.shape[1]
    n_obs = jnp.sum(weight)
    mu_y = jnp.sum(y * weight) / n_obs
    sd_y = jnp.sqrt(jnp.sum(((y - mu_y) * weight) ** 2) / n_obs)
    ys = (y - mu_y) / jnp.maximum(sd_y, 1e-9) * weight
    p = fit_gp(key, x, ys, weight, cfg.fit_restarts, cfg.fit_steps)
    b = beta(n_obs + 1, d, cfg)

    def pick(carry, _):
        xa, ya, wa, na, avail = carry
        m, s = posterior(p, xa, ya, wa, pool, na)
        i = jnp.argmax(jnp.where(avail > 0, m + jnp.sqrt(b) * s, -jnp.inf))
        slot = jnp.argmin(wa)
        xa, ya, wa, na = xa.at[slot].set(pool[i]), ya.at[slot].set(m[i]), wa.at[slot].set(1.0), na.at[slot].set(0.0)
        return (xa, ya, wa, na, avail.at[i].set(0.0)), i

    xa = jnp.concatenate([x, jnp.zeros((q, d))])
    ya = jnp.concatenate([ys, jnp.zeros(q)])
    wa = jnp.concatenate([weight, jnp.zeros(q)])
    _, picks = jax.lax.scan(pick, (xa, ya, wa, wa, available), None, length=q)
    return picks


class BayesOpt:
    """Host-side GP-UCB over a box [lower, upper]^d (maximization). Observations are padded to
    ``capacity`` rows so every proposal reuses one compiled program."""

    def __init__(self, lower: np.ndarray, upper: np.ndarray, cfg: BOConfig = BOConfig(), capacity: int = 64):
        cfg.validate()
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        if np.any(self.upper <= self.lower):
            raise ConfigError(f"BO box is empty: lower={self.lower.tolist()}, upper={self.upper.tolist()}")
        self.cfg, self.capacity = cfg, capacity

    def to_unit(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x, float) - self.lower) / (self.upper - self.lower)

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        return self.lower + np.clip(np.asarray(u, float), 0.0, 1.0) * (self.upper - self.lower)

    def propose(self, key: jax.Array, xs: np.ndarray, ys: np.ndarray, q: int, pool: np.ndarray | None = None
                ) -> np.ndarray:
        """q points to evaluate next given the history (xs (n, d) box coordinates, ys (n,)).
        ``pool`` (M, d) box coordinates: choose among these feasible points only (never one
        already in the history, never one twice); M ≥ n + q."""
        n, d = len(ys), len(self.lower)
        if n + q > self.capacity:
            raise ConfigError(f"BO history of {n} + {q} exceeds its capacity {self.capacity}")
        if pool is not None:
            return self._propose_from_pool(key, xs, ys, q, np.asarray(pool, float))
        if n < self.cfg.n_initial or n == 0:
            return self.from_unit(np.asarray(jax.random.uniform(key, (q, d))))
        x, y, w = self._padded(xs, ys, q)
        u = propose_unit(key, x, y, w, q, self.cfg)
        return self.from_unit(np.asarray(u))

    def _padded(self, xs: np.ndarray, ys: np.ndarray, q: int) -> tuple[jax.Array, jax.Array, jax.Array]:
        n, d = len(ys), len(self.lower)
        x, y, w = np.zeros((self.capacity - q, d)), np.zeros(self.capacity - q), np.zeros(self.capacity - q)
        x[:n], y[:n], w[:n] = self.to_unit(xs), ys, 1.0
        return jnp.asarray(x, jnp.float32), jnp.asarray(y, jnp.float32), jnp.asarray(w, jnp.float32)

    def _propose_from_pool(self, key: jax.Array, xs: np.ndarray, ys: np.ndarray, q: int, pool: np.ndarray) -> np.ndarray:
        n = len(ys)
        if pool.ndim != 2 or pool.shape[1] != len(self.lower):
            raise ConfigError(f"pool has shape {pool.shape}; expected (M, {len(self.lower)})")
        used = np.zeros(len(pool), bool)
        if n:  # pool points already evaluated (the history holds them exactly)
            used = np.any(np.all(np.abs(pool[:, None] - np.asarray(xs, float)[None]) < 1e-9, axis=-1), axis=1)
        if np.sum(~used) < q:
            raise ConfigError(f"the feasible pool has {int(np.sum(~used))} unused points for {q} proposals; "
                              "draw a larger pool")
        if n < self.cfg.n_initial or n == 0:
            free = np.flatnonzero(~used)
            picks = np.asarray(jax.random.choice(key, len(free), (q,), replace=False))
            return pool[free[picks]]
        # a fixed pool size per BO keeps one compile: pad with unavailable copies to a power of 2
        size = int(2 ** np.ceil(np.log2(len(pool))))
        padded = np.concatenate([pool, np.repeat(pool[:1], size - len(pool), 0)])
        avail = np.concatenate([~used, np.zeros(size - len(pool), bool)]).astype(np.float32)
        x, y, w = self._padded(xs, ys, q)
        idx = propose_pool_unit(key, x, y, w, jnp.asarray(self.to_unit(padded), jnp.float32), jnp.asarray(avail), q,
                                self.cfg)
        return pool[np.asarray(idx)]
