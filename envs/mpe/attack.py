"""Attack with conflicting individual rewards (paper section 5.3; reference ``simple_attach.py``).

Three agents of radius 0.1 must reach one landmark of radius 0.02 at the same time. On the
first step on which all three are within ``0.12`` (= 0.02 + 0.1) of it, the team gets ``+20``
and the episode terminates.

Individual reward of agent ``a``:
``-|p_a - p_landmark| - sum over all agents b, a itself included, of [|p_a - p_b| < 0.2]``.
The reference counts the agent's contact with itself, so there is a constant ``-1`` on top of
``-1`` per overlapping teammate (``count_self_collision=False`` drops it). Because three
agents of radius 0.1 cannot all be within 0.12 of a point without overlapping, the individual
reward conflicts with the team goal.

Time limit: the reference's ``done_callback`` replaces the 25-step limit, so in training an
episode runs until it succeeds (``max_steps=0``, the default here). Set ``max_steps`` for a
limit; evaluation in the trainer always runs fresh episodes of a fixed length.

Observation, 14 values: ``[v(2), p(2), landmark p - p(2), other agents p - p (2x2),
communication of the others (2x2, always zero)]``.

Physics: force ``5 a``, no speed cap; agents collide with each other, the landmark does not
collide. Agents start in ``U(-1, 1)^2``, the landmark in ``0.9 U(-1, 1)^2``.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
from flax import struct

from envs.core import Rewards
from envs.mpe.base import LandmarkEnv, ParticleParams


@struct.dataclass
class AttackParams(ParticleParams):
    max_steps: int = 0
    agent_size: float = 0.1
    landmark_size: float = 0.02
    force_gain: float = 5.0
    agent_spawn: float = 1.0
    landmark_spawn: float = 0.9
    collision_penalty: float = 1.0
    count_self_collision: bool = True
    attack_reward: float = 20.0


@dataclasses.dataclass(frozen=True)
class Attack(LandmarkEnv):
    name = "attack"
    n_agents = 3
    n_landmarks = 1
    obs_dim = 14
    params_cls = AttackParams

    def rewards(self, prev_state, state, p):
        agents = self.agent_pos(state)
        target = self.landmark_pos(state)[0]
        d_target = jnp.linalg.norm(agents - target, axis=-1)
        d_pair = jnp.linalg.norm(agents[:, None, :] - agents[None, :, :], axis=-1)
        touching = d_pair < 2.0 * p.agent_size
        touching = jnp.where(
            jnp.eye(self.n_agents, dtype=bool), touching & p.count_self_collision, touching
        )
        individual = -d_target - p.collision_penalty * jnp.sum(touching, axis=1)
        success = jnp.all(d_target < p.landmark_size + p.agent_size)
        team = jnp.where(success, p.attack_reward, 0.0)
        info = {"success": success}
        return Rewards(individual=individual, team=team), success, state, info
