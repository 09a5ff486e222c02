"""Predator-Prey (paper section 5.1; reference ``simple_tag_tr.py`` and ``simple_tag_trop.py``).

Five learning predators chase two faster scripted preys among two obstacles for 25 steps.

Observation of a predator, 24 values:
``[v_self(2), p_self(2), obstacle p - p_self (2x2), other agents p - p_self (6x2: the other
four predators, then the two preys), prey velocities (2x2)]``.

Rewards (reference, which differs from the paper's text):

* individual, per predator and step: ``-0.1 * min_prey |p - p_prey| + 5 * #preys it touches``
  (the paper has no 0.1 factor). ``individual_reward="inverse_distance"`` gives appendix C.1's
  positive reward ``1 / (0.05 + d_min) + 5 * #preys it touches`` (``predator_prey_positive``).
* team, every step: ``20`` for every prey touched by at least two predators at once. It is
  paid on every step the condition holds (up to 40 per step), not once per episode as the
  paper's text suggests.

"Touch" is ``|p_a - p_b| < r_a + r_b`` (0.125 for a predator and a prey).

Physics: the reference multiplies the action by ``accel`` twice, so the net force is
``9 a`` for predators (accel 3) and ``16 U`` for preys (accel 4); ``double_accel=False``
gives the upstream MPE's single factor. Predators' speed is capped at 1.0, preys' at 1.3.

Prey policy: ``prey_policy="random"`` (default, the reference's ``"random"`` agent policy)
draws a fresh uniform action ``U(-1, 1)^2`` every step. The paper describes a prey that
"randomly samples a point in the environment": ``prey_policy="point"`` is our reading of that,
a random-waypoint prey that steers at full control toward a uniform point of ``[-1, 1]^2`` and
draws a new point when it is within its own radius of it. (The reference's unused
``prey_policy`` scoring of 1000 candidate points is not reproduced.)
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs.core import Rewards, split, uniform
from envs.mpe import physics
from envs.mpe.base import ParticleEnv, ParticleParams, ParticleState

PREY_POLICIES = ("random", "point")
INDIVIDUAL_REWARDS = ("negative_distance", "inverse_distance")


@struct.dataclass
class PredatorPreyParams(ParticleParams):
    predator_size: float = 0.075
    prey_size: float = 0.05
    obstacle_size: float = 0.2
    predator_accel: float = 3.0
    prey_accel: float = 4.0
    # The reference scales the control by accel twice (environment.py and core.py).
    double_accel: bool = True
    predator_max_speed: float = 1.0
    prey_max_speed: float = 1.3
    agent_spawn: float = 1.0  # agents and preys start in U(-a, a)^2
    obstacle_spawn: float = 0.9  # obstacles start in U(-b, b)^2
    distance_coef: float = 0.1  # negative_distance: -coef * d_min
    inverse_eps: float = 0.05  # inverse_distance: 1 / (eps + d_min)
    hit_reward: float = 5.0
    team_reward: float = 20.0
    min_hunters: int = 2
    individual_reward: str = struct.field(pytree_node=False, default="negative_distance")
    prey_policy: str = struct.field(pytree_node=False, default="random")


@struct.dataclass
class PredatorPreyState(ParticleState):
    prey_target: jax.Array  # [n_preys, 2], used by prey_policy="point"


@dataclasses.dataclass(frozen=True)
class PredatorPrey(ParticleEnv):
    name = "predator_prey"
    n_agents = 5
    n_scripted = 2
    n_landmarks = 2
    obs_dim = 24
    params_cls = PredatorPreyParams

    def entity_props(self, p):
        na, ns, nl = self.n_agents, self.n_scripted, self.n_landmarks
        full = lambda n, v: jnp.full((n,), v, jnp.float32)
        return physics.EntityProps(
            size=jnp.concatenate([full(na, p.predator_size), full(ns, p.prey_size),
                                  full(nl, p.obstacle_size)]),
            # Static (NumPy) masks: physics computes only the colliding pairs.
            mass=np.ones((self.n_entities,), np.float32),
            movable=np.arange(self.n_entities) < na + ns,
            collide=np.ones((self.n_entities,), bool),
            max_speed=jnp.concatenate([full(na, p.predator_max_speed),
                                       full(ns, p.prey_max_speed), full(nl, jnp.inf)]),
        )

    @staticmethod
    def _gain(accel, p):
        return jnp.where(p.double_accel, accel * accel, accel)

    def agent_force(self, u, p):
        return self._gain(p.predator_accel, p) * u

    def scripted_force(self, key, state, p):
        if p.prey_policy not in PREY_POLICIES:
            raise ValueError(f"unknown prey_policy {p.prey_policy!r}; valid: {PREY_POLICIES}")
        gain = self._gain(p.prey_accel, p)
        if p.prey_policy == "random":
            u = uniform(key, (self.n_scripted, 2), -1.0, 1.0)
            return gain * u, state
        prey_pos = state.pos[self.n_agents : self.n_agents + self.n_scripted]
        # jax.random here, not the fused uniform: fused, XLA rounds the steering below
        # differently (a few ulp), and this policy's trajectories are kept bit-for-bit.
        fresh = jax.random.uniform(key, (self.n_scripted, 2), minval=-1.0, maxval=1.0)
        reached = jnp.linalg.norm(state.prey_target - prey_pos, axis=-1) < p.prey_size
        target = jnp.where(reached[:, None], fresh, state.prey_target)
        heading = target - prey_pos
        u = heading / jnp.maximum(jnp.linalg.norm(heading, axis=-1, keepdims=True), 1e-6)
        return gain * u, state.replace(prey_target=target)

    def init_state(self, key, p):
        k_agents, k_obstacles, k_target = split(key, 3)
        n_moving = self.n_agents + self.n_scripted
        agents = uniform(k_agents, (n_moving, 2), -1.0, 1.0)
        obstacles = uniform(k_obstacles, (self.n_landmarks, 2), -1.0, 1.0)
        pos = jnp.concatenate([p.agent_spawn * agents, p.obstacle_spawn * obstacles])
        target = uniform(k_target, (self.n_scripted, 2), -1.0, 1.0)
        return PredatorPreyState(
            pos=pos, vel=jnp.zeros_like(pos), t=jnp.int32(0), prey_target=target
        )

    def observe(self, state, p):
        na, ns = self.n_agents, self.n_scripted
        vel_self = state.vel[:na]
        pos_self = state.pos[:na]
        obstacles = self.relative_to_self(state, self.landmark_pos(state))
        others = self.others_relative(state, na + ns)
        prey_vel = jnp.broadcast_to(state.vel[na : na + ns][None], (na, ns, 2))
        flat = lambda x: x.reshape(na, -1)
        return jnp.concatenate(
            [vel_self, pos_self, flat(obstacles), flat(others), flat(prey_vel)], axis=-1
        )

    def hits(self, state, p):
        """``[n_predators, n_preys]`` booleans: predator i touches prey j."""
        na, ns = self.n_agents, self.n_scripted
        prey = state.pos[na : na + ns]
        d = jnp.linalg.norm(state.pos[:na, None, :] - prey[None, :, :], axis=-1)
        return d < p.predator_size + p.prey_size, d

    def rewards(self, prev_state, state, p):
        if p.individual_reward not in INDIVIDUAL_REWARDS:
            raise ValueError(
                f"unknown individual_reward {p.individual_reward!r}; valid: {INDIVIDUAL_REWARDS}"
            )
        hit, d = self.hits(state, p)
        d_min = jnp.min(d, axis=1)
        n_hit = jnp.sum(hit, axis=1)
        if p.individual_reward == "negative_distance":
            shaping = -p.distance_coef * d_min
        else:
            shaping = 1.0 / (p.inverse_eps + d_min)
        individual = shaping + p.hit_reward * n_hit
        caught = jnp.sum(hit, axis=0) >= p.min_hunters  # per prey
        team = p.team_reward * jnp.sum(caught)
        info = {"catches": jnp.sum(caught), "hits": jnp.sum(n_hit)}
        return Rewards(individual=individual, team=team), jnp.bool_(False), state, info


@dataclasses.dataclass(frozen=True)
class PredatorPreyPositive(PredatorPrey):
    """Appendix C.1: individual reward ``1 / (0.05 + d_min) + 5 * #preys touched``."""

    name = "predator_prey_positive"

    def default_params(self):
        return PredatorPreyParams(individual_reward="inverse_distance")
