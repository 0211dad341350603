"""A style's IK grip at its default contact layout, as the tracking task's ``Grip``."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mjx_chop.control.tracking import Grip, TrackingEnv, make_grip
from mjx_chop.grip.ik import GripIK
from mjx_chop.grip.pose import solve_styles
from mjx_chop.grip.opening import hand_opening
from mjx_chop.grip.styles import parse_style


def default_grip(env: TrackingEnv, style_name: str = "standard") -> Grip:
    """The style's grip at default x, with the IK's opening motion as hand reference."""
    ik = GripIK(env.mj_model, env.info)
    style = parse_style(style_name)
    closed = solve_styles(ik, [style])
    r = jax.tree.map(lambda a: a[0], closed)
    x = jnp.asarray(ik.default_x(style), jnp.float32)
    sa = ik.style_arrays(style)
    pts = np.asarray(ik.contact_points(x, r.theta, sa))
    opening, _ = hand_opening(ik, x[None], jax.tree.map(lambda a: a[None], sa), closed)
    return make_grip(env, style, np.asarray(r.q), pts, opening[0])
