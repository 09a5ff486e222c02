"""Multiwalker: two bipedal walkers carrying a package, on a purpose-built planar solver."""

from envs.multiwalker.env import Multiwalker, MultiwalkerParams, MultiwalkerState

__all__ = ["Multiwalker", "MultiwalkerParams", "MultiwalkerState"]
