# IRAT paper ("Individual Reward Assisted Multi-Agent RL", ICML 2022), appendix B.2:
# the 5-vs-5 half-court offense task.
#
# GRF scenario file (TEST-ONLY reference for envs/football.py). tools/gfootball/install.sh copies
# it into the installed gfootball/scenarios/ folder, after which it loads by name:
#   gfootball.env.create_environment(env_name="irat_halfcourt", ...)
# GRF re-runs build_scenario() on every reset, so every episode gets a fresh random layout.
#
# Layout (all in GRF's left-team frame: x in [-1, 1], left goal at x=-1, y in [-0.42, 0.42]):
#   left  team: goalie at (-1, 0) (not agent-controllable, built-in AI) + CF, RM, LB, RB with
#               x ~ U[0.51, 0.65], y ~ U[-0.42, 0.42];
#   right team: goalie in its goal (x=+1) + CF, RM, LB, RB with x ~ U[0.66, 0.8],
#               y ~ U[-0.24, 0.24], all driven by GRF's built-in AI at difficulty 0.05;
#   ball: on a uniformly chosen left non-goalie (the engine needs a few steps to hand him
#         possession; it is not instantaneous).
# The episode ends on a goal (end_episode_on_score) or after 3000 steps; the paper's third end
# condition (ball in the left team's backcourt, x < 0) is not an engine option and is applied
# by a wrapper (tests/grf_reference.py).
#
# Randomness: positions are drawn with Python's global `random` module, the same generator GRF
# itself uses to draw `game_engine_random_seed` for each episode (scenario_builder.py), so
# `random.seed(s)` before creating the env makes layouts and engine noise reproducible.
import random

# gfootball.scenarios' __init__ exposes the engine's Team and e_PlayerRole_* names.
from . import (
    Team,
    e_PlayerRole_CF,
    e_PlayerRole_GK,
    e_PlayerRole_LB,
    e_PlayerRole_RB,
    e_PlayerRole_RM,
)

LEFT_X = (0.51, 0.65)
LEFT_Y = (-0.42, 0.42)
RIGHT_X = (0.66, 0.8)
RIGHT_Y = (-0.24, 0.24)
# Order is the order of the players in the raw observation (index 0 is the goalie).
FIELD_ROLES = (e_PlayerRole_CF, e_PlayerRole_RM, e_PlayerRole_LB, e_PlayerRole_RB)

_PLAYER_X_SCALE = 55.0 / 54.4
_PLAYER_Y_SCALE = 2.36 * 36.0 / 83.6

# The layout drawn by the last build_scenario() call, in the left-team frame (for tests/tools).
LAST_LAYOUT = {}


def _draw(xr, yr):
    return random.uniform(*xr), random.uniform(*yr)


def build_scenario(builder):
    cfg = builder.config()
    cfg.game_duration = 3000
    cfg.right_team_difficulty = 0.05
    # left_team_difficulty stays at the engine default 1.0: the paper sets only the right team's.
    # (It is not only the AI's: Player::GetStat scales every stat of that team's players by
    # 0.3 + 0.7 * difficulty, player.cpp; GRF's stock 5_vs_5 sets both teams to 0.05.)
    cfg.deterministic = False
    cfg.end_episode_on_score = True
    # Offsides stay on (the engine default): table B.3 of the paper rewards offside behaviour.

    left = [_draw(LEFT_X, LEFT_Y) for _ in FIELD_ROLES]
    right = [_draw(RIGHT_X, RIGHT_Y) for _ in FIELD_ROLES]
    carrier = random.randrange(len(FIELD_ROLES))
    # The engine places a player at (x * 55 / 54.4, y * 2.36 * 36 / 83.6) in observation units
    # (pitchHalfW / X_FIELD_SCALE and FORMATION_Y_SCALE * pitchHalfH / Y_FIELD_SCALE in the C++
    # engine), while the ball is placed at exactly the given point; put it on the carrier's feet.
    bx, by = left[carrier]
    builder.SetBallPosition(bx * _PLAYER_X_SCALE, by * _PLAYER_Y_SCALE)
    LAST_LAYOUT.clear()
    LAST_LAYOUT.update(left=left, right=right, carrier=carrier, episode=builder.EpisodeNumber())

    builder.SetTeam(Team.e_Left)
    builder.AddPlayer(-1.0, 0.0, e_PlayerRole_GK, controllable=False)
    for (x, y), role in zip(left, FIELD_ROLES, strict=True):
        builder.AddPlayer(x, y, role)

    # The right team's AddPlayer coordinates are in its own mirrored frame: (x, y) -> (-x, -y).
    builder.SetTeam(Team.e_Right)
    builder.AddPlayer(-1.0, 0.0, e_PlayerRole_GK)
    for (x, y), role in zip(right, FIELD_ROLES, strict=True):
        builder.AddPlayer(-x, -y, role)
