"""Spread with misleading individual rewards (paper section 5.2; reference ``simple_spread_ctr.py``,
``game_mode="easy"``).

Four agents and two landmarks, 25 steps. A landmark is *discovered* on the first step on which
at least two agents are within ``0.13`` (landmark radius 0.1 + agent radius 0.03) of it at
the same time; the team then gets ``+10`` for it, once per landmark (at most 20 per episode).

Individual reward of an agent: ``-min over undiscovered landmarks |p - p_l|``, and 0 once both
are discovered. It is computed from the discovery flags *before* this step's discoveries, as
the reference computes individual rewards before the team reward updates the flags. There is
no collision penalty (agents do collide physically with each other; landmarks do not collide).

Observation, 20 values: ``[v(2), p(2), landmark p - p(2x2), other agents p - p (3x2),
communication of the others (3x2, always zero: agents are silent)]``.

Physics: force ``5 a`` (the reference's sensitivity 5 with no accel), no speed cap.
Agents start in ``U(-1, 1)^2``, landmarks in ``0.9 U(-1, 1)^2``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from envs.core import Rewards
from envs.mpe.base import LandmarkEnv, ParticleParams, ParticleState


@struct.dataclass
class SpreadParams(ParticleParams):
    agent_size: float = 0.03
    landmark_size: float = 0.1
    force_gain: float = 5.0
    agent_spawn: float = 1.0
    landmark_spawn: float = 0.9
    min_discoverers: int = 2
    discovery_reward: float = 10.0


@struct.dataclass
class SpreadState(ParticleState):
    visited: jax.Array  # [n_landmarks] bool


@dataclasses.dataclass(frozen=True)
class Spread(LandmarkEnv):
    name = "spread"
    n_agents = 4
    n_landmarks = 2
    obs_dim = 20
    params_cls = SpreadParams

    def init_state(self, key, p):
        s = super().init_state(key, p)
        return SpreadState(pos=s.pos, vel=s.vel, t=s.t,
                           visited=jnp.zeros((self.n_landmarks,), bool))

    def rewards(self, prev_state, state, p):
        d = jnp.linalg.norm(
            self.agent_pos(state)[:, None, :] - self.landmark_pos(state)[None, :, :], axis=-1
        )  # [agents, landmarks]
        # Individual reward from the flags before this step's discoveries.
        unvisited_d = jnp.where(state.visited[None, :], jnp.inf, d)
        individual = jnp.where(jnp.all(state.visited), 0.0, -jnp.min(unvisited_d, axis=1))
        near = jnp.sum(d < p.landmark_size + p.agent_size, axis=0)
        found = (near >= p.min_discoverers) & ~state.visited
        team = p.discovery_reward * jnp.sum(found)
        visited = state.visited | found
        info = {"discovered": jnp.sum(visited)}
        state = state.replace(visited=visited)
        return Rewards(individual=individual, team=team), jnp.bool_(False), state, info
