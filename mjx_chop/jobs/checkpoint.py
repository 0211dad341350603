"""Train states on disk: any pytree of arrays (typed PRNG keys included) as one npz, written
atomically, read back against a template of the same structure (no pickle). Shared by the
sweep and relocation jobs."""
from __future__ import annotations

import io
import json
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.errors import ConfigError
from mjx_chop.io import atomic_write_bytes


def _to_arrays(tree: Any) -> list[np.ndarray]:
    leaves = jax.tree.leaves(tree)
    return [np.asarray(jax.random.key_data(leaf) if jnp.issubdtype(leaf.dtype, jax.dtypes.prng_key) else leaf)
            for leaf in leaves]


def save_state(path: str, tree: Any, extra: dict) -> None:
    """``tree``'s leaves (keys as their raw data) and the JSON-able ``extra`` as ``path`` (npz)."""
    buf = io.BytesIO()
    np.savez(buf, **{f"leaf_{i}": a for i, a in enumerate(_to_arrays(tree))}, extra=np.asarray(json.dumps(extra)))
    atomic_write_bytes(path, buf.getvalue())


def load_state(path: str, template: Any) -> tuple[Any, dict]:
    """(the tree ``save_state`` wrote, shaped like ``template``, and its ``extra``). A state of
    another shape is refused with a ConfigError."""
    leaves, treedef = jax.tree.flatten(template)
    with np.load(path, allow_pickle=False) as z:
        if len([k for k in z.files if k.startswith("leaf_")]) != len(leaves):
            raise ConfigError(f"{path} holds a state of another structure; pass --overwrite to start over")
        arrays = [z[f"leaf_{i}"] for i in range(len(leaves))]
        extra = json.loads(str(z["extra"]))
    out = []
    for leaf, a in zip(leaves, arrays):
        if jnp.issubdtype(leaf.dtype, jax.dtypes.prng_key):
            out.append(jax.random.wrap_key_data(jnp.asarray(a), impl=jax.random.key_impl(leaf)))
        else:
            if a.shape != leaf.shape:
                raise ConfigError(f"{path} holds a state of another shape ({a.shape} vs {leaf.shape}); "
                                  "pass --overwrite to start over")
            out.append(jnp.asarray(a, leaf.dtype))
    return jax.tree.unflatten(treedef, out), extra
