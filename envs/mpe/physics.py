"""Particle-world physics (the MPE core), vectorised over entities.

Follows the MPE core that the IRAT authors forked (reference section 1.0):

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
    """Total soft-contact force on every entity, ``[E, 2]``."""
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
