"""The multi-agent environment API shared by every scenario.

An environment is a small frozen Python object that holds only what fixes array *shapes*
(number of agents, observation size, action type). Everything else -- physics constants,
reward weights, episode limits -- lives in a ``flax.struct`` params dataclass, so it can be
changed, vmapped or swept without building a new object or recompiling for every value.

    obs, state = env.reset(key, params)
    obs, state, rewards, done, info = env.step(key, state, actions, params)

* ``obs`` is ``[n_agents, obs_dim]``; agents are an array axis throughout.
* ``actions`` is ``[n_agents, 2]`` floats (continuous force) or ``[n_agents]`` ints in
  ``0..4`` (discrete: no-op, +x, -x, +y, -y).
* ``rewards`` is :class:`Rewards`: the paper's reward vector ``(r^1..r^N, r_hat)``, i.e. a
  per-agent ``individual`` array ``[n_agents]`` and a scalar ``team`` reward.
* ``done`` is :class:`Done`: ``terminated`` (the task ended) and ``truncated`` (a time limit
  was reached) kept apart, so a learner can choose whether to bootstrap at a time limit.
* ``env.global_state(obs)`` is the centralised critic's input: by default the concatenation
  of all agents' observations in agent order, as in the reference code.

:class:`AutoReset` is the one wrapper that resets finished episodes inside ``step``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

ACTION_TYPES = ("continuous", "discrete")
N_DISCRETE_ACTIONS = 5


@struct.dataclass
class Rewards:
    """The reward vector of one step: ``individual`` is ``[n_agents]``, ``team`` a scalar."""

    individual: jax.Array
    team: jax.Array


@struct.dataclass
class Done:
    """Episode end, with termination (task over) and truncation (time limit) kept apart."""

    terminated: jax.Array
    truncated: jax.Array

    @property
    def episode_over(self) -> jax.Array:
        return jnp.logical_or(self.terminated, self.truncated)


def discrete_to_force(actions: jax.Array) -> jax.Array:
    """Map discrete actions ``0..4`` to unit 2-D controls, as the reference's one-hot encoding.

    The reference computes ``u_x = a[1] - a[2]`` and ``u_y = a[3] - a[4]`` from the one-hot
    vector, so 0 = no-op, 1 = +x, 2 = -x, 3 = +y, 4 = -y.
    """
    table = jnp.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    return table[actions]


@dataclasses.dataclass(frozen=True)
class MultiAgentEnv:
    """Base class: the static structure of an environment. Subclasses implement the dynamics.

    Attributes that fix shapes are dataclass fields (hashable, so an environment can be a
    static argument of ``jit``); numbers that do not are in :meth:`default_params`.
    """

    action_type: str = "continuous"

    # Subclasses set these as class attributes.
    name = "base"
    n_agents = 0
    obs_dim = 0
    params_cls = None

    def __post_init__(self):
        if self.action_type not in ACTION_TYPES:
            raise ValueError(
                f"unknown action type {self.action_type!r}; "
                f"valid choices: {', '.join(ACTION_TYPES)}"
            )

    # -- spaces ----------------------------------------------------------------------------
    @property
    def discrete(self) -> bool:
        return self.action_type == "discrete"

    @property
    def action_dim(self) -> int:
        """Number of logits (discrete) or of action components (continuous) per agent."""
        return N_DISCRETE_ACTIONS if self.discrete else self.continuous_action_dim

    continuous_action_dim = 2

    @property
    def state_dim(self) -> int:
        return self.n_agents * self.obs_dim

    def action_shape(self) -> tuple[int, ...]:
        return (self.n_agents,) if self.discrete else (self.n_agents, self.continuous_action_dim)

    def sample_actions(self, key: jax.Array) -> jax.Array:
        """Uniform random actions: categorical over 5, or U(-1, 1) per component."""
        if self.discrete:
            return jax.random.randint(key, (self.n_agents,), 0, N_DISCRETE_ACTIONS)
        return jax.random.uniform(
            key, (self.n_agents, self.continuous_action_dim), minval=-1.0, maxval=1.0
        )

    def default_params(self):
        return self.params_cls()

    # -- dynamics --------------------------------------------------------------------------
    def reset(self, key: jax.Array, params) -> tuple[jax.Array, Any]:
        raise NotImplementedError

    def step(self, key: jax.Array, state, actions: jax.Array, params):
        raise NotImplementedError

    def global_state(self, obs: jax.Array) -> jax.Array:
        """Centralised-critic input: all agents' observations concatenated, ``[state_dim]``."""
        return obs.reshape(obs.shape[:-2] + (-1,))


@dataclasses.dataclass(frozen=True)
class AutoReset:
    """Resets an episode inside ``step`` when it terminates or is truncated.

    The returned ``obs`` and ``state`` are those of the new episode; the observation that
    ended the old one is ``info["final_obs"]`` (needed to bootstrap at a time limit).
    ``rewards`` and ``done`` describe the step that was taken.
    """

    env: MultiAgentEnv

    def __getattr__(self, name):
        # Only reached for attributes the wrapper does not define itself.
        if name == "env":
            raise AttributeError(name)
        return getattr(self.env, name)

    def reset(self, key, params):
        return self.env.reset(key, params)

    def step(self, key, state, actions, params):
        key_step, key_reset = jax.random.split(key)
        obs, next_state, rewards, done, info = self.env.step(key_step, state, actions, params)
        reset_obs, reset_state = self.env.reset(key_reset, params)
        over = done.episode_over
        pick = lambda fresh, cont: jnp.where(over, fresh, cont)
        info = dict(info, final_obs=obs)
        obs = pick(reset_obs, obs)
        next_state = jax.tree.map(pick, reset_state, next_state)
        return obs, next_state, rewards, done, info


def replace_params(params, overrides: dict, env_name: str):
    """``params.replace(**overrides)`` with an error that lists the valid fields."""
    valid = [f.name for f in dataclasses.fields(params)]
    bad = sorted(set(overrides) - set(valid))
    if bad:
        raise ValueError(
            f"unknown parameter(s) {', '.join(map(repr, bad))} for environment {env_name!r}; "
            f"valid parameters: {', '.join(valid)}"
        )
    return params.replace(**overrides)
