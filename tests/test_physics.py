"""Particle physics: parity with the maintained ``mpe2`` core, and the reference order by hand.

The mpe2 parity test re-injects the same state into both simulators before every step and
compares one step at a time, so float32 (ours) vs float64 (mpe2) error cannot accumulate.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from mpe2._mpe_utils.core import Agent, Landmark, World

from envs.mpe import physics

DT, DAMPING, CONTACT_FORCE, CONTACT_MARGIN = 0.1, 0.25, 100.0, 1e-3


def _step_fn(integrator):
    return jax.jit(
        functools.partial(
            physics.world_step,
            dt=DT,
            damping=DAMPING,
            contact_force=CONTACT_FORCE,
            contact_margin=CONTACT_MARGIN,
            integrator=integrator,
        )
    )


def _props(size, movable, collide, max_speed):
    return physics.EntityProps(
        size=jnp.asarray(size, jnp.float32),
        mass=jnp.ones(len(size), jnp.float32),
        movable=jnp.asarray(movable, bool),
        collide=jnp.asarray(collide, bool),
        max_speed=jnp.asarray([np.inf if m is None else m for m in max_speed], jnp.float32),
    )


# (sizes, movable, collide, max_speed) per entity, agents first (mpe2 puts agents before
# landmarks).
LAYOUTS = {
    # Predator-prey: 5 predators, 2 preys, 2 immovable obstacles; everything collides.
    "predator_prey": (
        [0.075] * 5 + [0.05] * 2 + [0.2] * 2,
        [True] * 7 + [False] * 2,
        [True] * 9,
        [1.0] * 5 + [1.3] * 2 + [None] * 2,
    ),
    # Spread-like: 4 small agents without a speed cap; landmarks do not collide.
    "spread": (
        [0.03] * 4 + [0.1] * 2,
        [True] * 4 + [False] * 2,
        [True] * 4 + [False] * 2,
        [None] * 6,
    ),
    # Attack-like, plus one non-colliding agent and a colliding landmark, to cover the masks.
    "mixed": (
        [0.1] * 3 + [0.08] + [0.15, 0.02],
        [True] * 4 + [False] * 2,
        [True, True, True, False, True, False],
        [None, 0.7, None, 0.5, None, None],
    ),
}


def _mpe2_world(size, movable, collide, max_speed):
    world = World()
    world.dim_c = 2
    world.dt, world.damping = DT, DAMPING
    world.contact_force, world.contact_margin = CONTACT_FORCE, CONTACT_MARGIN
    for i in range(len(size)):
        if movable[i]:
            e = Agent()
            e.silent = True
            e.u_noise = None
            world.agents.append(e)
        else:
            e = Landmark()
            world.landmarks.append(e)
        e.size, e.movable, e.collide, e.max_speed = size[i], movable[i], collide[i], max_speed[i]
        e.initial_mass = 1.0
    assert [e.movable for e in world.entities] == list(movable)
    return world


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_world_step_matches_mpe2(layout):
    size, movable, collide, max_speed = LAYOUTS[layout]
    n = len(size)
    props = _props(size, movable, collide, max_speed)
    world = _mpe2_world(size, movable, collide, max_speed)
    step = _step_fn("mpe2")
    rng = np.random.default_rng(sorted(LAYOUTS).index(layout))
    radii = np.asarray(size)
    box = 3.0 * radii[np.asarray(movable)].max()
    n_contacts = n_clamped = 0
    n_steps = 120
    for _ in range(n_steps):
        # Crowd the entities in a small box so that many pairs overlap; large forces and
        # velocities make the speed caps bind.
        pos = rng.uniform(-box, box, (n, 2)).astype(np.float32)
        vel = (rng.normal(0.0, 1.0, (n, 2)) * np.asarray(movable)[:, None]).astype(np.float32)
        force = rng.uniform(-15.0, 15.0, (n, 2)).astype(np.float32)
        force[~np.asarray(movable)] = 0.0
        for i, e in enumerate(world.entities):
            e.state.p_pos = pos[i].astype(np.float64)
            e.state.p_vel = vel[i].astype(np.float64)
        for i, a in enumerate(world.agents):
            a.action.u = force[i].astype(np.float64)
            a.state.c = np.zeros(world.dim_c)
        world.step()
        want_pos = np.stack([e.state.p_pos for e in world.entities])
        want_vel = np.stack([e.state.p_vel for e in world.entities])
        got_pos, got_vel = step(jnp.asarray(pos), jnp.asarray(vel), jnp.asarray(force), props)
        np.testing.assert_allclose(np.asarray(got_pos), want_pos, atol=1e-5, rtol=0)
        np.testing.assert_allclose(np.asarray(got_vel), want_vel, atol=1e-5, rtol=0)

        dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
        both = np.outer(collide, collide) & (np.add.outer(movable, movable) > 0)
        overlap = both & (dist < np.add.outer(radii, radii)) & ~np.eye(n, dtype=bool)
        n_contacts += int(np.triu(overlap).sum())
        for i, cap in enumerate(max_speed):
            if cap is not None and movable[i]:
                n_clamped += int(abs(np.linalg.norm(want_vel[i]) - cap) < 1e-9)
    # The comparison must have exercised contacts and speed clamping.
    print(f"{layout}: {n_contacts} contacts, {n_clamped} clamped speeds in {n_steps} steps")
    assert n_contacts >= n_steps
    if any(m is not None for m in max_speed):
        assert n_clamped >= n_steps


def test_integrators_differ():
    """The two orders give different positions (so the parity test checks the right one)."""
    props = _props([0.05], [True], [True], [None])
    pos, vel, force = jnp.zeros((1, 2)), jnp.array([[1.0, 0.0]]), jnp.array([[0.0, 2.0]])
    p_ref, v_ref = _step_fn("reference")(pos, vel, force, props)
    p_mpe2, v_mpe2 = _step_fn("mpe2")(pos, vel, force, props)
    np.testing.assert_allclose(v_ref, v_mpe2)
    np.testing.assert_allclose(p_mpe2, [[0.1, 0.0]], atol=1e-7)
    np.testing.assert_allclose(p_ref, [[0.075, 0.02]], atol=1e-7)
    with pytest.raises(ValueError, match="reference"):
        physics.integrate(pos, vel, force, props, DT, DAMPING, integrator="euler")


def test_reference_order_by_hand():
    """v <- 0.75 v + F dt, clamp, p <- p + v dt; checked over two steps with numbers worked by hand.

    Entity 0: free particle (no cap). Entity 1: capped at 1.0 and pushed past it. Entities 2
    and 3: a touching movable pair (radii 0.1, centres 0.15 apart). Entity 4: an immovable
    landmark far away. Everything is far from everything else, except the pair.
    """
    props = _props(
        [0.05, 0.05, 0.1, 0.1, 0.2],
        [True, True, True, True, False],
        [True] * 5,
        [None, 1.0, None, None, None],
    )
    pos = jnp.array([[0.1, -0.2], [5.0, 5.0], [-5.0, 0.0], [-4.85, 0.0], [5.0, -5.0]])
    vel = jnp.array([[0.3, 0.4], [0.8, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    force = jnp.array([[1.0, -2.0], [0.0, 9.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    step = _step_fn("reference")

    p1, v1 = step(pos, vel, force, props)
    p1, v1 = np.asarray(p1), np.asarray(v1)
    # Free particle: v = (0.225 + 0.1, 0.3 - 0.2), p = p0 + v dt.
    np.testing.assert_allclose(v1[0], [0.325, 0.1], atol=1e-6)
    np.testing.assert_allclose(p1[0], [0.1325, -0.19], atol=1e-6)
    # Clamped: unclamped v = (0.6, 0.9), |v| = sqrt(1.17), rescaled to speed 1.
    s = math.sqrt(1.17)
    np.testing.assert_allclose(v1[1], [0.6 / s, 0.9 / s], atol=1e-6)
    np.testing.assert_allclose(p1[1], [5.0 + 0.06 / s, 5.0 + 0.09 / s], atol=1e-6)
    # Contact: penetration k log(1 + exp((0.2 - 0.15) / k)), force 100 * pen along the
    # centre line, pushing the pair apart (entity 2 to -x, entity 3 to +x), split evenly.
    pen = 1e-3 * math.log1p(math.exp(0.05 / 1e-3))
    f = 100.0 * pen
    np.testing.assert_allclose(v1[2], [-f * 0.1, 0.0], atol=1e-5)
    np.testing.assert_allclose(v1[3], [+f * 0.1, 0.0], atol=1e-5)
    np.testing.assert_allclose(p1[2], [-5.0 - f * 0.01, 0.0], atol=1e-5)
    np.testing.assert_allclose(p1[3], [-4.85 + f * 0.01, 0.0], atol=1e-5)
    # Immovable landmark: untouched.
    np.testing.assert_array_equal(p1[4], [5.0, -5.0])
    np.testing.assert_array_equal(v1[4], [0.0, 0.0])

    # Second step, same forces.
    p2, v2 = step(jnp.asarray(p1), jnp.asarray(v1), force, props)
    p2, v2 = np.asarray(p2), np.asarray(v2)
    v_free = [0.75 * 0.325 + 0.1, 0.75 * 0.1 - 0.2]
    np.testing.assert_allclose(v2[0], v_free, atol=1e-6)
    p_free = [0.1325 + 0.1 * v_free[0], -0.19 + 0.1 * v_free[1]]
    np.testing.assert_allclose(p2[0], p_free, atol=1e-6)
    u = np.array([0.75 * 0.6 / s, 0.75 * 0.9 / s + 0.9])
    u = u / np.linalg.norm(u)  # |u| = 1.52... > 1, so clamped again
    np.testing.assert_allclose(v2[1], u, atol=1e-6)
    # The pair is now 0.15 + 2 f dt^2 apart; recompute its contact force by hand.
    gap = 0.15 + 2 * f * 0.01
    f2 = 100.0 * 1e-3 * math.log1p(math.exp((0.2 - gap) / 1e-3))
    vx = 0.75 * f * 0.1 + f2 * 0.1
    np.testing.assert_allclose(v2[3], [vx, 0.0], atol=1e-4)
    np.testing.assert_allclose(v2[2], [-vx, 0.0], atol=1e-4)


def test_contact_masks_by_hand():
    """No force between non-colliders, none received by immovables, coincident pair is finite."""
    k = 1e-3
    # 0 and 1 overlap but 1 does not collide; 2 overlaps the immovable landmark 3.
    props = _props([0.1, 0.1, 0.1, 0.1], [True, True, True, False], [True, False, True, True],
                   [None] * 4)
    pos = jnp.array([[0.0, 0.0], [0.05, 0.0], [3.0, 0.0], [3.0, 0.1]])
    f = np.asarray(physics.collision_forces(pos, props, 100.0, k))
    np.testing.assert_array_equal(f[:2], 0.0)
    pen = k * math.log1p(math.exp((0.2 - 0.1) / k))
    np.testing.assert_allclose(f[2], [0.0, -100.0 * pen], rtol=1e-5)
    np.testing.assert_array_equal(f[3], 0.0)
    # Two colliders at exactly the same point: no direction, so no force (and no NaN).
    same = jnp.array([[0.2, 0.2], [0.2, 0.2], [3.0, 0.0], [9.0, 9.0]])
    props_all = _props([0.1] * 4, [True] * 4, [True] * 4, [None] * 4)
    f = np.asarray(physics.collision_forces(same, props_all, 100.0, k))
    assert np.all(np.isfinite(f))
    np.testing.assert_array_equal(f[:2], 0.0)
