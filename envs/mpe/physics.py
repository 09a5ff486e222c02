"""Particle-world physics (the MPE core), vectorised over entities.

Follows the MPE core that the IRAT authors forked (github.com/MDrW/ICML2022-IRAT):

* contact force for every pair of colliding entities of which at least one is movable,
  ``F = c * (dp / |dp|) * k * log(1 + exp(-(|dp| - (r_a + r_b)) / k))``, split by the mass
  ratio when both are movable (every mass is 1 in the paper's scenarios, so the split is even);
* integration, in one of two orders (``integrator``):

  - ``"reference"`` (default; the original MPE core, which produced the paper's numbers):
    ``v <- v (1 - damping) + F/m dt``, clamp ``|v|`` to ``max_speed``, then ``p <- p + v dt``;
  - ``"mpe2"`` (the maintained ``mpe2`` package): ``p <- p + v dt`` with the old velocity,
    then the same velocity update and clamp.

Entities are rows of arrays: ``pos``/``vel`` ``[E, 2]``, and per-entity ``size``, ``mass``,
``movable``, ``collide``, ``max_speed`` (``inf`` for none) in :class:`EntityProps`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

INTEGRATORS = ("reference", "mpe2")


@struct.dataclass
class EntityProps:
    """Per-entity physical properties, each ``[E]``."""

    size: jax.Array
    mass: jax.Array
    movable: jax.Array
    collide: jax.Array
    max_speed: jax.Array


def pairwise_delta(pos: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``delta[a, b] = pos[a] - pos[b]`` and its norm ``dist[a, b]``."""
    delta = pos[:, None, :] - pos[None, :, :]
    dist = jnp.sqrt(jnp.sum(delta**2, axis=-1))
    return delta, dist


def collision_forces(
    pos: jax.Array, props: EntityProps, contact_force: float, contact_margin: float
) -> jax.Array:
    """Total soft-contact force on every entity, ``[E, 2]``.

    When ``props.movable`` and ``props.collide`` are concrete (NumPy) arrays, as the scenarios'
    :meth:`entity_props` give, the colliding pairs are known when tracing and only those are
    computed, each once (:func:`_static_pair_forces`); otherwise every ordered pair is.
    """
    if _is_static(props.movable) and _is_static(props.collide):
        return _static_pair_forces(pos, props, contact_force, contact_margin)
    n = pos.shape[0]
    delta, dist = pairwise_delta(pos)
    not_self = ~jnp.eye(n, dtype=bool)
    # The diagonal (and any exactly coincident pair) would divide by zero. delta is 0 there,
    # so dividing by 1 instead gives zero force rather than NaN.
    safe_dist = jnp.where(dist > 0.0, dist, 1.0)
    dist_min = props.size[:, None] + props.size[None, :]
    k = contact_margin
    penetration = jnp.logaddexp(0.0, -(safe_dist - dist_min) / k) * k
    force_ab = contact_force * delta / safe_dist[..., None] * penetration[..., None]
    both_collide = props.collide[:, None] & props.collide[None, :]
    receives = both_collide & not_self & props.movable[:, None]
    both_movable = props.movable[:, None] & props.movable[None, :]
    ratio = jnp.where(both_movable, props.mass[None, :] / props.mass[:, None], 1.0)
    return jnp.sum(jnp.where(receives[..., None], ratio[..., None] * force_ab, 0.0), axis=1)


def _is_static(x) -> bool:
    return isinstance(x, (np.ndarray, np.bool_, bool))


def _static_pair_forces(
    pos: jax.Array, props: EntityProps, contact_force: float, contact_margin: float
) -> jax.Array:
    """:func:`collision_forces` for masks known at trace time, the same formula term by term.

    Only the unordered pairs ``a < b`` that collide and of which one is movable are computed;
    the force on ``b`` from ``a`` is the exact negation of the one on ``a`` from ``b`` (the
    distance, penetration and scaling are symmetric). Each entity's contributions are then
    added in increasing order of the other entity, as the dense sum over ``b`` adds them, and
    an entity that receives none (immovable, or touching no collider) gets exact zeros.
    """
    movable = np.asarray(props.movable, bool)
    collide = np.asarray(props.collide, bool)
    n = pos.shape[0]
    pairs = [
        (a, b)
        for a in range(n)
        for b in range(a + 1, n)
        if collide[a] and collide[b] and (movable[a] or movable[b])
    ]
    if not pairs:
        return jnp.zeros_like(pos)
    # Rows of pos by static slices (a gather under vmap is slow on CPU).
    rows = [pos[i] for i in range(n)]
    delta = jnp.stack([rows[a] - rows[b] for a, b in pairs])  # [P, 2]
    dist = jnp.sqrt(jnp.sum(delta**2, axis=-1))
    safe_dist = jnp.where(dist > 0.0, dist, 1.0)
    size = props.size
    dist_min = jnp.stack([size[a] + size[b] for a, b in pairs])
    k = contact_margin
    penetration = jnp.logaddexp(0.0, -(safe_dist - dist_min) / k) * k
    force = contact_force * delta / safe_dist[:, None] * penetration[:, None]  # on a, from b
    mass = props.mass
    terms: list[list[jax.Array]] = [[] for _ in range(n)]
    for p, (a, b) in enumerate(pairs):
        # Appended in increasing order of the other entity: a is visited before b's own pairs.
        if movable[a]:
            f = force[p]
            terms[a].append(mass[b] / mass[a] * f if movable[a] and movable[b] else f)
        if movable[b]:
            f = -force[p]
            terms[b].append(mass[a] / mass[b] * f if movable[a] and movable[b] else f)
    out = []
    for e in range(n):
        acc = jnp.zeros((2,), pos.dtype)
        for t in terms[e]:
            acc = acc + t
        out.append(acc)
    return jnp.stack(out)


def clamp_speed(vel: jax.Array, max_speed: jax.Array) -> jax.Array:
    speed = jnp.sqrt(jnp.sum(vel**2, axis=-1, keepdims=True))
    too_fast = speed > max_speed[:, None]
    return jnp.where(too_fast, vel / jnp.where(too_fast, speed, 1.0) * max_speed[:, None], vel)


def integrate(
    pos: jax.Array,
    vel: jax.Array,
    force: jax.Array,
    props: EntityProps,
    dt: float,
    damping: float,
    integrator: str = "reference",
) -> tuple[jax.Array, jax.Array]:
    """One integration step for all movable entities; immovable ones keep their state."""
    if integrator not in INTEGRATORS:
        raise ValueError(
            f"unknown integrator {integrator!r}; valid choices: {', '.join(INTEGRATORS)}"
        )
    new_vel = vel * (1.0 - damping) + force / props.mass[:, None] * dt
    new_vel = clamp_speed(new_vel, props.max_speed)
    if integrator == "reference":
        new_pos = pos + new_vel * dt
    else:
        new_pos = pos + vel * dt
    movable = props.movable[:, None]
    return jnp.where(movable, new_pos, pos), jnp.where(movable, new_vel, vel)


def world_step(
    pos: jax.Array,
    vel: jax.Array,
    action_force: jax.Array,
    props: EntityProps,
    *,
    dt: float,
    damping: float,
    contact_force: float,
    contact_margin: float,
    integrator: str = "reference",
) -> tuple[jax.Array, jax.Array]:
    """Action forces (already scaled, ``[E, 2]``) plus contact forces, then integration."""
    force = action_force + collision_forces(pos, props, contact_force, contact_margin)
    return integrate(pos, vel, force, props, dt, damping, integrator)
