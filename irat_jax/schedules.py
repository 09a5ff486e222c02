"""Coefficient schedules as pure functions of the update index (reference section 3.5).

The reference moves every coefficient by ``(start - end) / N`` after each update and clamps
it at ``end``; update ``k`` (0-based) therefore uses ``start + (end - start) * min(k / N, 1)``.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct


def linear(start, end, length, update):
    """Linear from ``start`` at update 0 to ``end`` at update ``length``, then constant."""
    frac = jnp.clip(jnp.asarray(update, jnp.float32) / length, 0.0, 1.0)
    return start + (end - start) * frac


@struct.dataclass
class Coefficients:
    """The scheduled coefficients in force at one update."""

    xi: jnp.ndarray
    alpha: jnp.ndarray
    beta: jnp.ndarray
    zeta: jnp.ndarray
    ent: jnp.ndarray


def make_schedules(config):
    """Build ``coefficients(hyper, update) -> Coefficients`` once from the static config."""
    names = ("xi", "alpha", "beta", "zeta", "ent")
    lengths = {name: config.schedule_length(name) for name in names}

    def coefficients(hyper, update) -> Coefficients:
        value = lambda name: linear(
            getattr(hyper, f"{name}_start"), getattr(hyper, f"{name}_end"), lengths[name], update
        )
        return Coefficients(**{name: value(name) for name in lengths})

    return coefficients
