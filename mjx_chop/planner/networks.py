"""The grasping model's two networks (paper §6.1), their training, and safe weight files.

* configuration network: t_obj (6) → 2 × 512 tanh → N_c logits, softmax over the Euler bins,
  trained as multi-class classification on the PSO labels (cross-entropy);
* reachability network: 9-D lower-stick pose → 2 × 256 tanh → 1 logit, sigmoid, trained as
  binary classification on the arm-IK labels.

Weights are saved as msgpack (``flax.serialization``, no pickle) in float16 with a JSON sidecar
holding the architecture, training config and measured accuracy; loading checks every array's
shape against a fresh initialization and refuses anything else.
"""
from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import serialization

from mjx_chop.errors import ConfigError
from mjx_chop.io import atomic_write_bytes, write_json

DATA_DIR = os.path.join(os.path.dirname(__file__), "data")


class MLP(nn.Module):
    """Fully connected tanh network; returns logits (..., out)."""

    hidden: Sequence[int]
    out: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden:
            x = nn.tanh(nn.Dense(width)(x))
        return nn.Dense(self.out)(x)


@dataclasses.dataclass(frozen=True)
class NetSpec:
    """Architecture and training settings of one network."""

    name: str
    inputs: int
    hidden: tuple[int, ...]
    outputs: int
    learning_rate: float = 1e-3
    steps: int = 2000
    batch: int = 256
    weight_decay: float = 1e-4

    def module(self) -> MLP:
        return MLP(self.hidden, self.outputs)

    def init(self, key: jax.Array) -> Any:
        return self.module().init(key, jnp.zeros((1, self.inputs)))


CONFIG_NET = NetSpec("config_net", inputs=6, hidden=(512, 512), outputs=2000, learning_rate=1e-3, steps=1500,
                     batch=100)
REACH_NET = NetSpec("reach_net", inputs=9, hidden=(256, 256), outputs=1, learning_rate=3e-3, steps=6000,
                    batch=512)


def _loss_fn(spec: NetSpec):
    module = spec.module()
    if spec.outputs == 1:
        def loss(params, x, y):
            logits = module.apply(params, x)[..., 0]
            return jnp.mean(optax.sigmoid_binary_cross_entropy(logits, y.astype(jnp.float32)))
    else:
        def loss(params, x, y):
            logits = module.apply(params, x)
            return jnp.mean(optax.softmax_cross_entropy_with_integer_labels(logits, y))
    return loss


def train(spec: NetSpec, key: jax.Array, x: jax.Array, y: jax.Array,
          log_every: int = 0) -> tuple[Any, np.ndarray]:
    """Adam(W) on minibatches drawn with replacement; returns params and the loss curve (steps,)."""
    k_init, k_batch = jax.random.split(key)
    params = spec.init(k_init)
    schedule = optax.cosine_decay_schedule(spec.learning_rate, spec.steps)
    opt = optax.adamw(schedule, weight_decay=spec.weight_decay)
    loss = _loss_fn(spec)
    n = x.shape[0]
    batch = min(spec.batch, n)

    @jax.jit
    def chunk(params, state, keys):
        def step(carry, k):
            params, state = carry
            idx = jax.random.randint(k, (batch,), 0, n)
            value, grad = jax.value_and_grad(loss)(params, x[idx], y[idx])
            updates, state = opt.update(grad, state, params)
            return (optax.apply_updates(params, updates), state), value
        return jax.lax.scan(step, (params, state), keys)

    state = opt.init(params)
    keys = jax.random.split(k_batch, spec.steps)
    every = log_every or spec.steps
    curve = []
    for start in range(0, spec.steps, every):
        (params, state), values = chunk(params, state, keys[start:start + every])
        curve.append(np.asarray(values))
        if log_every:
            print(f"  {spec.name}: step {start + every}/{spec.steps} loss {float(values[-1]):.4f}", flush=True)
    return params, np.concatenate(curve)


def apply(spec: NetSpec, params: Any, x: jax.Array) -> jax.Array:
    """Probabilities: softmax over bins (..., N_c) or sigmoid (...,) for the reachability net."""
    logits = spec.module().apply(params, x)
    return jax.nn.sigmoid(logits[..., 0]) if spec.outputs == 1 else jax.nn.softmax(logits, axis=-1)


def save(spec: NetSpec, params: Any, path: str, meta: dict) -> str:
    """Write ``path`` (msgpack, float16) and ``path``.json (architecture + ``meta``), atomically."""
    half = jax.tree.map(lambda a: np.asarray(a, np.float16), params)
    atomic_write_bytes(path, serialization.msgpack_serialize(serialization.to_state_dict(half)))
    write_json({"name": spec.name, "inputs": spec.inputs, "hidden": list(spec.hidden), "outputs": spec.outputs,
                "dtype": "float16", **meta}, path + ".json")
    return path


def load(spec: NetSpec, path: str) -> Any:
    """Params from ``path``; a missing, corrupt or mismatching file is refused with the reason."""
    if not os.path.exists(path):
        raise ConfigError(f"weights {path!r} not found; run `make planner-train` to create them")
    template = spec.init(jax.random.key(0))
    try:
        with open(path, "rb") as f:
            raw = serialization.msgpack_restore(f.read())
    except Exception as exc:  # msgpack raises several types for corrupt bytes
        raise ConfigError(f"weights {path!r} are corrupt ({type(exc).__name__}: {exc})") from None
    want = jax.tree_util.tree_flatten_with_path(serialization.to_state_dict(template))[0]
    try:
        got = {jax.tree_util.keystr(p): v for p, v in jax.tree_util.tree_flatten_with_path(raw)[0]}
    except Exception:
        raise ConfigError(f"weights {path!r} are corrupt (not a parameter tree)") from None
    for p, v in want:
        k = jax.tree_util.keystr(p)
        if k not in got or np.shape(got[k]) != np.shape(v):
            raise ConfigError(f"weights {path!r} do not match {spec.name} {spec.hidden}: "
                              f"{k} is {np.shape(got.get(k)) if k in got else 'missing'}, want {np.shape(v)}")
    params = serialization.from_state_dict(template, raw)
    return jax.tree.map(lambda a: jnp.asarray(a, jnp.float32), params)
