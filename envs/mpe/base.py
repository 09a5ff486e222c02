"""Shared machinery of the particle-world scenarios.

A scenario supplies its entity properties, reset distribution, scripted forces, observation
and reward functions; :class:`ParticleEnv` strings them into ``reset``/``step``. Entities are
ordered as in the reference worlds: learning agents, then scripted agents, then landmarks.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs.core import Done, MultiAgentEnv, Rewards, discrete_to_force, split, uniform
from envs.mpe import physics


@struct.dataclass
class ParticleParams:
    """World constants (the authors' multiagent/core.py World defaults) and the episode limit."""

    dt: float = 0.1
    damping: float = 0.25
    contact_force: float = 100.0
    contact_margin: float = 1e-3
    # Steps after which an episode is truncated; <= 0 means no time limit.
    max_steps: int = 25
    # "reference" (original MPE core: velocity first, then position) or "mpe2".
    integrator: str = struct.field(pytree_node=False, default="reference")


@struct.dataclass
class ParticleState:
    pos: jax.Array  # [E, 2]
    vel: jax.Array  # [E, 2]
    t: jax.Array  # steps taken in this episode


@dataclasses.dataclass(frozen=True)
class ParticleEnv(MultiAgentEnv):
    """A particle-world scenario. Subclasses define the hooks below."""

    n_scripted = 0
    n_landmarks = 0

    @property
    def n_entities(self) -> int:
        return self.n_agents + self.n_scripted + self.n_landmarks

    # -- hooks -----------------------------------------------------------------------------
    def entity_props(self, params) -> physics.EntityProps:
        raise NotImplementedError

    def agent_force(self, u: jax.Array, params) -> jax.Array:
        """Net force of the learning agents from their controls ``u`` ``[n_agents, 2]``."""
        raise NotImplementedError

    def scripted_force(self, key, state, params) -> tuple[jax.Array, ParticleState]:
        """Forces of the scripted agents ``[n_scripted, 2]`` (and their updated state)."""
        return jnp.zeros((self.n_scripted, 2)), state

    def init_state(self, key, params) -> ParticleState:
        raise NotImplementedError

    def observe(self, state, params) -> jax.Array:
        raise NotImplementedError

    def rewards(self, prev_state, state, params) -> tuple[Rewards, jax.Array, ParticleState, dict]:
        """``(rewards, terminated, state, info)`` after the physics step."""
        raise NotImplementedError

    # -- drawing ---------------------------------------------------------------------------
    def draw(self, ax, state, params):
        """Draw one frame on a matplotlib Axes, every entity a disc of its true radius:
        learning agents blue, scripted agents (preys) red, landmarks grey."""
        from matplotlib.patches import Circle

        size = jax.device_get(self.entity_props(params).size)
        pos = jax.device_get(state.pos)
        for i, (xy, r) in enumerate(zip(pos, size, strict=True)):
            if i < self.n_agents:
                colour = "tab:blue"
            elif i < self.n_agents + self.n_scripted:
                colour = "tab:red"
            else:
                colour = "0.6"
            ax.add_patch(Circle(tuple(xy), float(r), color=colour, alpha=0.85))
        ax.set_xlim(-1.6, 1.6)
        ax.set_ylim(-1.6, 1.6)
        ax.set_aspect("equal")

    # -- API -------------------------------------------------------------------------------
    def reset(self, key, params):
        state = self.init_state(key, params)
        return self.observe(state, params), state

    def controls(self, actions: jax.Array) -> jax.Array:
        if self.discrete:
            return discrete_to_force(actions)
        # The reference feeds the policy's Gaussian sample to the env unclipped.
        return actions.astype(jnp.float32)

    def step(self, key, state, actions, params):
        props = self.entity_props(params)
        f_agents = self.agent_force(self.controls(actions), params)
        f_scripted, state = self.scripted_force(key, state, params)
        f_landmarks = jnp.zeros((self.n_landmarks, 2))
        action_force = jnp.concatenate([f_agents, f_scripted, f_landmarks], axis=0)
        pos, vel = physics.world_step(
            state.pos,
            state.vel,
            action_force,
            props,
            dt=params.dt,
            damping=params.damping,
            contact_force=params.contact_force,
            contact_margin=params.contact_margin,
            integrator=params.integrator,
        )
        new_state = state.replace(pos=pos, vel=vel, t=state.t + 1)
        rewards, terminated, new_state, info = self.rewards(state, new_state, params)
        truncated = jnp.logical_and(params.max_steps > 0, new_state.t >= params.max_steps)
        done = Done(terminated=jnp.asarray(terminated), truncated=truncated & ~terminated)
        return self.observe(new_state, params), new_state, rewards, done, info

    # -- helpers for subclasses ------------------------------------------------------------
    def agent_pos(self, state):
        return state.pos[: self.n_agents]

    def landmark_pos(self, state):
        return state.pos[self.n_entities - self.n_landmarks :]

    def relative_to_self(self, state, rows: jax.Array) -> jax.Array:
        """``rows - p_self`` for every learning agent: ``[n_agents, len(rows), 2]``."""
        return rows[None, :, :] - self.agent_pos(state)[:, None, :]

    def others_relative(self, state, n_visible: int) -> jax.Array:
        """Positions of the other agents (first ``n_visible`` entities, world order) relative to
        each learning agent, ``[n_agents, n_visible - 1, 2]``."""
        idx = np.array(
            [[j for j in range(n_visible) if j != i] for i in range(self.n_agents)], np.int32
        )
        return state.pos[idx] - self.agent_pos(state)[:, None, :]


@dataclasses.dataclass(frozen=True)
class LandmarkEnv(ParticleEnv):
    """Spread and Attack: agents that move and collide with each other, landmarks that do
    neither, force ``force_gain * a`` with no speed cap; agents start in
    ``agent_spawn * U(-1, 1)^2`` and landmarks in ``landmark_spawn * U(-1, 1)^2``. The
    observation is ``[v(2), p(2), each landmark's p - p, each other agent's p - p,
    communication of the others (2 each, always zero: agents are silent)]``."""

    def entity_props(self, p):
        na, nl = self.n_agents, self.n_landmarks
        return physics.EntityProps(
            size=jnp.concatenate([jnp.full((na,), p.agent_size), jnp.full((nl,), p.landmark_size)]),
            # Static (NumPy) masks: physics computes only the colliding pairs.
            mass=np.ones((na + nl,), np.float32),
            movable=np.arange(na + nl) < na,
            collide=np.arange(na + nl) < na,
            max_speed=jnp.full((na + nl,), jnp.inf),
        )

    def agent_force(self, u, p):
        return p.force_gain * u

    def init_state(self, key, p):
        k_a, k_l = split(key)
        agents = p.agent_spawn * uniform(k_a, (self.n_agents, 2), -1.0, 1.0)
        lms = p.landmark_spawn * uniform(k_l, (self.n_landmarks, 2), -1.0, 1.0)
        pos = jnp.concatenate([agents, lms])
        return ParticleState(pos=pos, vel=jnp.zeros_like(pos), t=jnp.int32(0))

    def observe(self, state, p):
        na = self.n_agents
        flat = lambda x: x.reshape(na, -1)
        landmarks = self.relative_to_self(state, self.landmark_pos(state))
        others = self.others_relative(state, na)
        comm = jnp.zeros((na, 2 * (na - 1)))
        return jnp.concatenate(
            [state.vel[:na], state.pos[:na], flat(landmarks), flat(others), comm], axis=-1
        )
