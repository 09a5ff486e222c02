"""Pure-JAX multi-agent environments with separate individual and team rewards.

    env, params = envs.make("attack", action="discrete", max_steps=25)
    obs, state = env.reset(key, params)
    obs, state, rewards, done, info = env.step(key, state, actions, params)

See :mod:`envs.core` for the API. This package knows nothing of the learner.
"""

from __future__ import annotations

from envs.core import ACTION_TYPES, AutoReset, Done, MultiAgentEnv, Rewards, replace_params
from envs.mpe import Attack, PredatorPrey, PredatorPreyPositive, Spread
from envs.multiwalker import Multiwalker

REGISTRY: dict[str, type[MultiAgentEnv]] = {
    "predator_prey": PredatorPrey,
    "predator_prey_positive": PredatorPreyPositive,
    "spread": Spread,
    "attack": Attack,
    "multiwalker": Multiwalker,
}


def register(name: str, cls: type[MultiAgentEnv]) -> None:
    REGISTRY[name] = cls


def names() -> list[str]:
    return sorted(REGISTRY)


def make(name: str, action: str = "continuous", **param_overrides):
    """Build ``(env, params)`` for a registered scenario.

    ``param_overrides`` replace fields of the scenario's default params; an unknown scenario,
    action type or parameter raises ``ValueError`` naming the valid choices.
    """
    if name not in REGISTRY:
        raise ValueError(f"unknown scenario {name!r}; valid scenarios: {', '.join(names())}")
    env = REGISTRY[name](action_type=action)
    params = replace_params(env.default_params(), param_overrides, name)
    return env, params


__all__ = [
    "ACTION_TYPES",
    "REGISTRY",
    "AutoReset",
    "Done",
    "MultiAgentEnv",
    "Rewards",
    "make",
    "names",
    "register",
]
