"""Pure-JAX multi-agent environments with separate individual and team rewards.

    env, params = envs.make("attack", action="discrete", max_steps=25)
    obs, state = env.reset(key, params)
    obs, state, rewards, done, info = env.step(key, state, actions, params)

See :mod:`envs.core` for the API. This package knows nothing of the learner.
"""

from __future__ import annotations

from envs.core import ACTION_TYPES, AutoReset, Done, MultiAgentEnv, Rewards, replace_params
from envs.football import Football
from envs.mpe import Attack, PredatorPrey, PredatorPreyPositive, Spread
from envs.multiwalker import Multiwalker
from envs.smax import SMAX3sVs5z, SMAX10mVs11m

REGISTRY: dict[str, type[MultiAgentEnv]] = {
    "predator_prey": PredatorPrey,
    "predator_prey_positive": PredatorPreyPositive,
    "spread": Spread,
    "attack": Attack,
    "multiwalker": Multiwalker,
    "smax_3s_vs_5z": SMAX3sVs5z,
    "smax_10m_vs_11m": SMAX10mVs11m,
    "football": Football,
}


def names() -> list[str]:
    return sorted(REGISTRY)


def default_action(name: str) -> str:
    """The scenario's default action type: the first it supports."""
    return REGISTRY[name].supported_actions[0]


def make(name: str, action: str | None = None, **param_overrides):
    """Build ``(env, params)`` for a registered scenario (``action``: its default if None).

    ``param_overrides`` replace fields of the scenario's default params; an unknown scenario,
    action type or parameter raises ``ValueError`` naming the valid choices.
    """
    if name not in REGISTRY:
        raise ValueError(f"unknown scenario {name!r}; valid scenarios: {', '.join(names())}")
    cls = REGISTRY[name]
    action = cls.supported_actions[0] if action is None else action
    if action not in cls.supported_actions:
        raise ValueError(f"scenario {name!r} has no {action!r} actions; valid choices: "
                         f"{', '.join(cls.supported_actions)}")
    env = cls(action_type=action)
    params = replace_params(env.default_params(), param_overrides, name)
    return env, params


__all__ = [
    "ACTION_TYPES",
    "REGISTRY",
    "AutoReset",
    "Done",
    "MultiAgentEnv",
    "Rewards",
    "default_action",
    "make",
    "names",
]
