"""The scheduled coefficients of one update, a pure function of the update index.

Each coefficient is a :class:`irat_jax.config.Schedule` (start, end, length), declared in the
config and carried by :class:`irat_jax.config.Hyper` at the length the run uses; see
:meth:`Schedule.at` for the rule the authors' code follows.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

SCHEDULED = ("xi", "alpha", "beta", "zeta", "ent")


@struct.dataclass
class Coefficients:
    """The scheduled coefficients in force at one update."""

    xi: jnp.ndarray  # cooperation-oriented clip range of pi_I (eq. 2)
    alpha: jnp.ndarray  # KL coefficient of pi_I (eq. 5)
    beta: jnp.ndarray  # KL coefficient of pi_T (eq. 7)
    zeta: jnp.ndarray  # clip range of pi_T (eq. 7)
    ent: jnp.ndarray  # entropy coefficient of both policies


def coefficients(hyper, update) -> Coefficients:
    """Every scheduled coefficient of ``hyper`` at update ``update`` (0-based)."""
    return Coefficients(**{name: getattr(hyper, name).at(update) for name in SCHEDULED})
