"""The scripted players: the right team's rule-based bot and both goalkeepers (metres).

The paper's right team is GRF's built-in C++ AI at difficulty 0.05. This module implements
behaviour of the same kind in its own way, as measured on the real engine at that
difficulty (``docs/football-engine-measurements.md``): the outfielder who can meet a loose
ball first runs to where he meets it; a carrier is contained from ``contain_distance``
goal-side (a standing carrier was never tackled; one running into a defender lost the ball 9
times in 10) and a ball lying at a standing left player's feet from ``contain_loose``; the
others hold a zonal line (:func:`zone`) that follows the ball's averaged position, each
keeping goal-side of his man once the ball is in play; the keeper holds the ball-goal line
and rushes a carrier who comes within ``keeper_rush``, and moves across to where a ball
flying at the goal will cross the line; a right carrier sprints for the left goal (the
backcourt end comes first) and passes to the freest teammate with probability
``bot_pass_prob`` a step while a left player is within ``press_radius``; the keeper with the
ball passes out long.
The left goalkeeper stays at his goal: the half court's play ends before reaching him.

Strength ``s`` in ``[0, 1]`` plays GRF's difficulty. GRF multiplies every stat of a team's
players by ``0.3 + 0.7 s`` (``player.cpp``); here :func:`stat` scales how often a bot
player reacts to the play, and, in env.py, its tackles and the keeper's saves, relative to
their measured values at the paper's 0.05.
"""

from __future__ import annotations

import jax.numpy as jnp

from envs.football.physics import X_M, Y_M, interception_point, norm, unit

LEFT_GK, RIGHT_GK = 0, 5
CONTROLLED = slice(1, 5)  # CF, RM, LB, RB of the left team
RIGHT_OUTFIELD = slice(6, 10)
SHORT, LONG, HIGH, SHOT = 1, 2, 3, 4
PAPER_STRENGTH = 0.05
LEFT_GOAL = jnp.array([-X_M, 0.0])
# Lateral offsets (metres) of the four right outfield players supporting a right attack.
_SUPPORT_Y = jnp.array([-17.0, -6.0, 6.0, 17.0])


def stat(strength):
    """GRF's stat multiplier of a team at difficulty ``strength``."""
    return 0.3 + 0.7 * strength


def right_goal(p):
    return jnp.array([p.goal_line * X_M, 0.0])


def freest(pos, candidates, opponents, exclude):
    """Index (into ``candidates``) of the candidate farthest from his nearest opponent,
    other than player ``exclude``."""
    gap = norm(pos[candidates][:, None, :] - pos[opponents][None, :, :]).min(axis=1)
    return jnp.argmax(jnp.where(candidates == exclude, -jnp.inf, gap))


def at_left_feet(ball, ball_vel, pos, p):
    """A loose ball slower than 2 m/s within ``control_radius`` of a left outfielder."""
    return (norm(pos[CONTROLLED] - ball).min() < p.control_radius) & (norm(ball_vel) < 0.2)


def zone(s, p):
    """``[4, 2]`` the right outfielders' places in their defensive line: ``line_depth``
    goal-side of the averaged ball ``s.focus``, ``line_spacing`` apart across the pitch in the
    order they stand in (the order-keeping assignment of players to places), inside the
    field and in front of their keeper. Once the ball is in play, each also keeps
    ``mark_buffer`` goal-side of the attacker of his rank across the pitch (GRF's defenders
    keep closer to the goal than their man; before the first touch they hold formation only,
    so GRF's idle attackers end up offside)."""
    y = s.pos[RIGHT_OUTFIELD, 1]
    rank = jnp.argsort(jnp.argsort(y)).astype(jnp.float32)
    half = p.field_half_width * Y_M - 2.0
    centre = jnp.clip(s.focus[1], -half + 1.5 * p.line_spacing, half - 1.5 * p.line_spacing)
    across = jnp.clip(centre + p.line_spacing * (rank - 1.5), -half, half)
    # his man: the attacker of the same rank across the pitch
    man_x = s.pos[CONTROLLED, 0][jnp.argsort(s.pos[CONTROLLED, 1])][rank.astype(jnp.int32)]
    depth = s.focus[0] + jnp.asarray(p.line_depth)
    depth = jnp.where(s.in_play, jnp.maximum(depth, man_x + p.mark_buffer), depth)
    depth = jnp.minimum(depth, p.goal_line * X_M - 4.0)
    return jnp.stack([depth, across], axis=1)


def decide(s, p, react_draw, pass_draw):
    """The scripted players' intentions this step.

    Returns ``want_dir [10, 2]`` (unit vectors; rows 1-4 unused), ``sprint [10]``,
    ``kick [10]`` (0 or SHORT/LONG/...) and ``kick_target [10]`` (a player index).
    ``react_draw [10]`` and ``pass_draw``: uniform draws in [0, 1)."""
    pos, ball = s.pos, s.ball[:2]
    goal = right_goal(p)
    right_ids = jnp.arange(6, 10)
    left_ids = jnp.arange(1, 5)
    owner_team = jnp.where(s.owner < 0, -1, s.owner // 5)
    carrier_pos = pos[jnp.clip(s.owner, 0, 9)]

    # Defending: the outfielder who can meet the ball first runs to where he meets it (GRF's
    # designated player: nearly every right reception in GRF's scripted play was his) or,
    # the ball at a left player's feet, contains him; the others hold the line (zone).
    speed = jnp.full(4, p.sprint_speed)
    meet, meet_steps = interception_point(ball, s.ball_vel[:2], pos[RIGHT_OUTFIELD], speed, p)
    chaser = jnp.argmin(meet_steps)
    # A slow loose ball within reach of a left player counts as his (GRF's team possession:
    # its difficulty-0.05 defenders mostly left a ball lying at an idle left player's feet).
    lying = (s.owner < 0) & at_left_feet(ball, s.ball_vel[:2], pos, p)
    contain = ball + jnp.where(lying, p.contain_loose, p.contain_distance) * unit(goal - ball)
    left_ball = (owner_team == 0) | lying
    chase = jnp.where(left_ball, contain, jnp.where(s.owner < 0, meet[chaser], ball))
    target_def = zone(s, p).at[chaser].set(chase)

    # Attacking: the carrier heads for the left goal, the rest spread out ahead of him.
    support = jnp.stack([jnp.full(4, carrier_pos[0] - 5.0), _SUPPORT_Y], axis=1)
    is_carrier = right_ids == s.owner
    target_att = jnp.where(is_carrier[:, None], LEFT_GOAL, support)

    attacking = owner_team == 1
    target = jnp.where(attacking, target_att, target_def)
    want = unit(target - pos[RIGHT_OUTFIELD])
    want = jnp.where((norm(target - pos[RIGHT_OUTFIELD]) < 0.3)[:, None], 0.0, want)

    # The right keeper: on the ball-goal line, or rushing a carrier who comes close.
    to_ball = ball - goal
    spot = goal + jnp.minimum(p.keeper_out, 0.3 * norm(to_ball)) * unit(to_ball)
    rush = (owner_team == 0) & (norm(to_ball) < p.keeper_rush)
    spot = jnp.where(rush, ball, spot)
    # A ball flying at the goal: move across to where it will cross the line.
    vx, vy = s.ball_vel[0], s.ball_vel[1]
    incoming = (s.owner < 0) & (vx > 0.5)
    cross_y = ball[1] + vy * (goal[0] - ball[0]) / jnp.where(incoming, vx, 1.0)
    spot = jnp.where(incoming, jnp.stack([goal[0] - 0.5, jnp.clip(cross_y, -5.0, 5.0)]), spot)
    spot = spot.at[0].set(jnp.minimum(spot[0], goal[0] - 1.0))  # never behind his line
    gk_want = unit(spot - pos[RIGHT_GK]) * (norm(spot - pos[RIGHT_GK]) > 0.2)
    gk_want = jnp.where(s.owner == RIGHT_GK, 0.0, gk_want)  # with the ball he stands and kicks
    lgk_want = unit(LEFT_GOAL - pos[LEFT_GK]) * (norm(LEFT_GOAL - pos[LEFT_GK]) > 0.2)

    computed = jnp.zeros((10, 2)).at[6:10].set(want).at[RIGHT_GK].set(gk_want)
    computed = computed.at[LEFT_GK].set(lgk_want)
    react = react_draw < p.react_min + (1.0 - p.react_min) * stat(p.opponent_strength)
    react = react | (jnp.arange(10) == RIGHT_GK) | (jnp.arange(10) == s.owner)
    want_dir = jnp.where(react[:, None], computed, s.bot_dir)

    sprint = jnp.zeros(10, bool).at[6:10].set(is_carrier | (jnp.arange(4) == chaser))
    sprint = sprint.at[RIGHT_GK].set(True)

    # Kicks: a pressed right carrier passes; the keeper always passes out.
    pressed = norm(pos[CONTROLLED] - carrier_pos).min() < p.press_radius
    mate = right_ids[freest(pos, right_ids, left_ids, s.owner)]
    carrier_is_gk = s.owner == RIGHT_GK
    passes = attacking & (carrier_is_gk | (pressed & (pass_draw < p.bot_pass_prob)))
    kick = jnp.zeros(10, jnp.int32).at[jnp.clip(s.owner, 0, 9)].set(
        jnp.where(passes & (s.owner >= 5), jnp.where(carrier_is_gk, LONG, SHORT), 0))
    kick_target = jnp.full(10, -1, jnp.int32).at[jnp.clip(s.owner, 0, 9)].set(mate)
    return want_dir, sprint, kick, kick_target
