"""IK benchmark: every style × K random candidates in one batched call vs one call per candidate."""
from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.grip.ik import GripIK
from mjx_chop.grip.styles import enumerate_styles
from mjx_chop.io import provenance, write_json
from mjx_chop.scene import build, reduced_config


def run(hand: str = "standard", candidates: int = 16, out: str | None = None, seed: int = 0, log=print) -> dict:
    m, info = build(reduced_config(morphology=hand))
    ik = GripIK(m, info)
    styles = enumerate_styles(len(ik.fingers))
    rng = np.random.default_rng(seed)
    x = rng.uniform(*ik.x_range, (len(styles) * candidates, len(ik.fingers))).astype(np.float32)
    sas = [ik.style_arrays(s) for s in styles for _ in range(candidates)]
    sa = jax.tree.map(lambda *a: jnp.stack(a), *sas)
    batch = len(sas)
    t = time.perf_counter()
    compiled = ik.solve_batch.lower(jnp.asarray(x), sa).compile()
    compile_batch = time.perf_counter() - t
    jax.block_until_ready(compiled(jnp.asarray(x), sa))
    t = time.perf_counter()
    res = compiled(jnp.asarray(x), sa)
    jax.block_until_ready(res)
    batch_s = time.perf_counter() - t
    single = jax.jit(ik.solve)
    t = time.perf_counter()
    one = single.lower(jnp.asarray(x[0]), sas[0]).compile()
    compile_single = time.perf_counter() - t
    jax.block_until_ready(one(jnp.asarray(x[0]), sas[0]))
    per_solve = np.zeros(batch)
    t = time.perf_counter()
    for i in range(batch):
        t_i = time.perf_counter()
        jax.block_until_ready(one(jnp.asarray(x[i]), sas[i]))
        per_solve[i] = time.perf_counter() - t_i
    single_s = time.perf_counter() - t
    residual = np.asarray(res.residual)
    penetration = np.asarray(res.penetration)
    mask = np.asarray(sa.mask) > 0
    per_style = {}
    for k, st in enumerate(styles):
        rows = slice(k * candidates, (k + 1) * candidates)
        touching = mask[rows]
        worst = np.where(touching, residual[rows], 0.0).max(axis=1)  # per candidate
        per_style[str(st)] = {
            "name": st.name, "single_solve_ms_median": float(1e3 * np.median(per_solve[rows])),
            "batched_ms_per_solve": float(1e3 * batch_s / batch),
            "candidates_all_contacts_reached": int(np.sum(worst < 1e-3)),
            "max_residual_mm_median": float(1e3 * np.median(worst)),
            "max_penetration_mm": float(1e3 * np.where(touching, penetration[rows], 0.0).max()),
        }
    result = {
        "hand": hand, "styles": len(styles), "candidates_per_style": candidates, "batch": batch,
        "iterations": ik.iterations, "device": jax.devices()[0].device_kind,
        "compile_batched_s": compile_batch, "batched_s": batch_s,
        "compile_single_s": compile_single, "one_at_a_time_s": single_s,
        "speedup_batched_vs_one_at_a_time": single_s / batch_s,
        "fraction_of_contacts_reached": float(np.mean(residual[mask] < 1e-3)),
        "per_style": per_style,
    }
    log(f"IK {len(styles)} styles × {candidates} candidates = {batch} solves ({ik.iterations} L-BFGS iterations)")
    log(f"  batched: {batch_s:.2f} s after a {compile_batch:.1f} s compile ({1000 * batch_s / batch:.1f} ms per solve)")
    log(f"  one at a time: {single_s:.2f} s after a {compile_single:.1f} s compile ({1000 * single_s / batch:.1f} ms per solve)")
    log(f"  batched / one-at-a-time speed ratio: {single_s / batch_s:.2f}; contacts reached (<1 mm) at random x: "
        f"{100 * result['fraction_of_contacts_reached']:.0f} %")
    log(f"  {'style':<10} {'name':<16} {'single ms':>9} {'reached':>8} {'median max resid mm':>20} {'max pen mm':>10}")
    for key, row in per_style.items():
        log(f"  {key:<10} {row['name'] or '-':<16} {row['single_solve_ms_median']:>9.1f} "
            f"{row['candidates_all_contacts_reached']:>4}/{candidates:<3} {row['max_residual_mm_median']:>20.2f} "
            f"{row['max_penetration_mm']:>10.3f}")
    if out:
        write_json({**result, "provenance": provenance()}, out)
    return result
