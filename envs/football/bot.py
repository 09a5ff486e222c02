"""The scripted players: the right team's rule-based bot and both goalkeepers.

GRF's built-in AI is C++ in the engine; its behaviour is publicly described (and sketched in
``gfootball/env/players/bot.py``) as: press the ball carrier, shoot near goal, dribble toward
goal, pass when pressed. This module implements that behaviour in its own way, for the
half court, with one strength knob in ``[0, 1]`` in place of GRF's difficulty:

* the outfield player nearest the ball chases it (sprinting with probability ``strength``);
* the others mark the left attacker of the same role, standing ``mark_distance`` goal-side;
* a right carrier dribbles toward the left goal (x = -1) and, when a left player is within
  ``press_radius``, passes with probability ``bot_pass_prob`` per step to the teammate with
  the most space;
* the right goalkeeper stands on the line between the ball and the goal centre, at most
  ``keeper_out`` from the line; with the ball he passes to the freest teammate;
* the left goalkeeper stays on his line at (-1, 0): the half court's play never reaches him.

Strength scales how often a bot player reacts to the play (``react_min`` at 0, every step at
1), how likely its tackles succeed and how likely the keeper holds a fast shot (env.py).
"""

from __future__ import annotations

import jax.numpy as jnp

from envs.football.physics import norm, unit

LEFT_GK, RIGHT_GK = 0, 5
CONTROLLED = slice(1, 5)  # CF, RM, LB, RB of the left team
RIGHT_OUTFIELD = slice(6, 10)
SHORT, LONG, HIGH, SHOT = 1, 2, 3, 4
RIGHT_GOAL = jnp.array([1.0, 0.0])
LEFT_GOAL = jnp.array([-1.0, 0.0])
# Support positions of a right attack: lateral offsets of the four outfield players.
_SUPPORT_Y = jnp.array([-0.2, -0.07, 0.07, 0.2])


def freest(pos, candidates, opponents, exclude):
    """Index (into ``candidates``) of the candidate farthest from his nearest opponent,
    other than player ``exclude``."""
    gap = norm(pos[candidates][:, None, :] - pos[opponents][None, :, :]).min(axis=1)
    return jnp.argmax(jnp.where(candidates == exclude, -jnp.inf, gap))


def decide(s, p, react_draw, pass_draw, sprint_draw):
    """The scripted players' intentions this step.

    Returns ``want_dir [10, 2]`` (unit vectors, rows 1-4 unused), ``sprint [10]``,
    ``kick [10]`` (0 or SHORT/LONG/...) and ``kick_target [10]`` (a player index).
    ``react_draw [10]``, ``pass_draw``, ``sprint_draw``: uniform draws in [0, 1)."""
    pos, ball = s.pos, s.ball[:2]
    right_ids = jnp.arange(6, 10)
    left_ids = jnp.arange(1, 5)
    owner_team = jnp.where(s.owner < 0, -1, s.owner // 5)

    # Defending or contesting a loose ball: the nearest outfield player chases, others mark.
    d_ball = norm(pos[RIGHT_OUTFIELD] - ball)
    chaser = jnp.argmin(d_ball)
    mark = pos[CONTROLLED] + p.mark_distance * unit(RIGHT_GOAL - pos[CONTROLLED])
    target_def = mark.at[chaser].set(ball)

    # Attacking: the carrier heads for the left goal, the rest spread out ahead of him.
    carrier_pos = pos[jnp.clip(s.owner, 0, 9)]
    support = jnp.stack([jnp.full(4, carrier_pos[0] - 0.1), _SUPPORT_Y], axis=1)
    is_carrier = right_ids == s.owner
    target_att = jnp.where(is_carrier[:, None], LEFT_GOAL, support)

    attacking = owner_team == 1
    target = jnp.where(attacking, target_att, target_def)
    want = unit(target - pos[RIGHT_OUTFIELD])
    arrived = norm(target - pos[RIGHT_OUTFIELD]) < 0.01
    want = jnp.where(arrived[:, None], 0.0, want)

    # Goalkeepers.
    to_ball = ball - RIGHT_GOAL
    gk_spot = RIGHT_GOAL + jnp.minimum(p.keeper_out, 0.3 * norm(to_ball)) * unit(to_ball)
    gk_spot = gk_spot.at[0].set(jnp.minimum(gk_spot[0], 1.0 - 0.005))
    gk_want = unit(gk_spot - pos[RIGHT_GK]) * (norm(gk_spot - pos[RIGHT_GK]) > 0.003)
    lgk_want = unit(LEFT_GOAL - pos[LEFT_GK]) * (norm(LEFT_GOAL - pos[LEFT_GK]) > 0.003)

    computed = jnp.zeros((10, 2)).at[6:10].set(want).at[RIGHT_GK].set(gk_want)
    computed = computed.at[LEFT_GK].set(lgk_want)
    react = react_draw < p.react_min + p.opponent_strength * (1.0 - p.react_min)
    react = react | (jnp.arange(10) == RIGHT_GK) | (jnp.arange(10) == s.owner)
    want_dir = jnp.where(react[:, None], computed, s.bot_dir)

    sprint = jnp.zeros(10, bool).at[6 + chaser].set(
        (sprint_draw < p.opponent_strength) & ~attacking)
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
