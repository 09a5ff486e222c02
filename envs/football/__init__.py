"""The paper's half-court 5-vs-5 football (section 5.6), a pure-JAX point-mass simulation."""

from envs.football.env import ACTION_NAMES, ROLES, Football, FootballParams, FootballState
from envs.football.observation import GROUPS, OBS_DIM

__all__ = ["ACTION_NAMES", "GROUPS", "OBS_DIM", "ROLES", "Football", "FootballParams",
           "FootballState"]
