"""Gradient surgery (PCGrad, Yu et al. 2020) for two objectives, as the reference applies it.

All parameter tensors are flattened into one vector per objective. When the two gradients
conflict (``g1 . g2 < 0``) each is projected onto the normal plane of the *original* other:

    g1' = g1 - (g1 . g2 / |g2|^2) g2,    g2' = g2 - (g1 . g2 / |g1|^2) g1

otherwise both are kept. The caller sums the results (and any other gradient, e.g. entropy).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree


def project_conflicting(g1, g2, eps=1e-12):
    """Return ``(g1', g2', conflict)`` for two gradient pytrees of the same structure."""
    v1, unravel = ravel_pytree(g1)
    v2, _ = ravel_pytree(g2)
    dot = jnp.dot(v1, v2)
    conflict = dot < 0.0
    p1 = v1 - dot / jnp.maximum(jnp.dot(v2, v2), eps) * v2
    p2 = v2 - dot / jnp.maximum(jnp.dot(v1, v1), eps) * v1
    v1 = jnp.where(conflict, p1, v1)
    v2 = jnp.where(conflict, p2, v2)
    return unravel(v1), unravel(v2), conflict


def pcgrad_sum(g1, g2):
    """``g1' + g2'`` after surgery, and whether the pair conflicted."""
    a, b, conflict = project_conflicting(g1, g2)
    return jax.tree.map(jnp.add, a, b), conflict
