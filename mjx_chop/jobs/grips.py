"""Grip-IK solutions as the tracking task's ``Grip``: one path for the BO candidates and for a
style's default grip."""
from __future__ import annotations

import dataclasses
import json
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.control.opening import OpeningSearch, search_opening, with_opening
from mjx_chop.control.tracking import Grip, TrackingEnv, make_grip, stack_grips
from mjx_chop.errors import unknown
from mjx_chop.grip.ik import GripIK
from mjx_chop.grip.opening import hand_opening
from mjx_chop.grip.styles import Style, parse_style


HAND_REFERENCES = ("physical", "ik", "static")


def grips_from_ik(env: TrackingEnv, ik: GripIK, style: Style, xs: np.ndarray, hand_reference: str = "physical",
                  search: OpeningSearch = OpeningSearch(), progress: bool = False) -> tuple[Grip, Any]:
    """IK for a batch of contact layouts ``xs`` (B, N) m → the stacked ``Grip`` (leading B) and
    the IK result (numpy). ``hand_reference``: "physical" → q̃_hand opens the way the hand moves
    when the sticks open in the simulator (``control.opening.search_opening``, ``search``), and
    ``Grip.drive`` holds the searched open-loop motion (the trainer's imitation warm start);
    "ik" → the grip IK's kinematic opening (``grip.opening``); "static" → the settled pose."""
    if hand_reference not in HAND_REFERENCES:
        raise unknown("hand_reference", hand_reference, HAND_REFERENCES)
    xs = jnp.asarray(xs, jnp.float32)
    sa = jax.tree.map(lambda a: jnp.stack([a] * len(xs)), ik.style_arrays(style))
    result = ik.solve_batch(xs, sa)
    opening, _ = hand_opening(ik, xs, sa, result)
    grips = []
    for i in range(len(xs)):
        sai = jax.tree.map(lambda a: a[i], sa)
        pts = np.asarray(ik.contact_points(xs[i], result.theta[i], sai))
        grips.append(make_grip(env, style, np.asarray(result.q[i]), pts,
                               opening[i] if hand_reference == "ik" else None))
    grips = stack_grips(grips)
    if hand_reference == "physical":
        found = search_opening(env, grips, search, progress)
        grips = with_opening(env, grips, found.dq_dphi, found.direction, search.lead_steps)
    return grips, jax.tree.map(np.asarray, result)


# default_grip's results in this process, by (task config, style, hand reference, search) as JSON.
_DEFAULT_GRIPS: dict[str, Grip] = {}


def default_grip(env: TrackingEnv, style_name: str = "standard", hand_reference: str = "physical",
                 search: OpeningSearch = OpeningSearch(), progress: bool = False) -> Grip:
    """The style's grip at its default x (the same arrays as a BO candidate at that x).

    Kept per process: it is a pure function of the task's config and the arguments (the env is
    built from its config), and tracing the IK and the opening costs 20–40 s each time — the
    benchmarks and the test suite ask for the same grip from many envs."""
    key = json.dumps([env.config.to_dict(), style_name, hand_reference, dataclasses.asdict(search)], sort_keys=True)
    if key not in _DEFAULT_GRIPS:
        ik = GripIK(env.mj_model, env.info)
        style = parse_style(style_name)
        grips, _ = grips_from_ik(env, ik, style, np.asarray(ik.default_x(style))[None], hand_reference, search,
                                 progress)
        _DEFAULT_GRIPS[key] = jax.tree.map(lambda a: a[0], grips)
    return _DEFAULT_GRIPS[key]
