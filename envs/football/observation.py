"""Table B.4's observation: 14 groups of features per controlled player, one flat vector.

``GROUPS`` names the groups in order with their sizes; ``group_slices()`` gives their
boundaries in the flat vector (the football network's first layer has one private FC layer
per group). Distances' reciprocals are ``1 / (d + RECIPROCAL_EPS)`` so that they stay
bounded; cosines with a standing player's (zero) direction are 0. Not modelled here, so
zero in the vector: the ball's rotation and the yellow cards.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.football.physics import norm, unit

N_ACTIONS = 19
N_GAME_MODES = 7  # GRF's: normal, kick-off, goal kick, free kick, corner, throw-in, penalty
RECIPROCAL_EPS = 0.1
GROUPS = (
    ("ball", 9),  # position (3), direction (3), rotation (3, zero)
    ("ball_possession", 14),  # owning team one-hot (none, left, right), owner one-hot (none + 10)
    ("player", 11),  # left-team id one-hot (5), position, direction, tired, yellow card
    ("player_ball", 4),  # relative position, distance, reciprocal
    ("player_ball_player", 4),  # the same w.r.t. the ball carrier (zero when loose)
    ("player_teammates", 24),  # per teammate (4): rel pos, dist, recip, cos dir-dir, cos dir-pos
    ("player_opponents", 30),  # per opponent (5): the same
    ("left_team", 35),  # per player (5): position, direction, tired, offside, yellow card
    ("right_team", 35),
    ("special_players", 25),  # 2 nearest mates, 2 nearest opponents, right keeper: 5 each
    ("game_mode", N_GAME_MODES),
    ("action_mask", N_ACTIONS),
    ("action_sequence", 4 * N_ACTIONS),  # one-hot of the last 4 actions
    ("team_formation", 8),  # mean and variance of each team's positions
)
OBS_DIM = sum(size for _, size in GROUPS)


def group_slices() -> tuple[tuple[str, int, int], ...]:
    """``(name, start, stop)`` of every group in the flat observation."""
    out, start = [], 0
    for name, size in GROUPS:
        out.append((name, start, start + size))
        start += size
    return tuple(out)


def _relative(me, others, my_dir, their_dir=None):
    """Per other player: relative position (2), distance, reciprocal, [cos of directions],
    cos of my direction with the relative position."""
    rel = others - me
    d = norm(rel)
    cols = [rel, d[:, None], 1.0 / (d[:, None] + RECIPROCAL_EPS)]
    if their_dir is not None:
        cols.append(jnp.sum(unit(my_dir)[None] * unit(their_dir), -1, keepdims=True))
    cols.append(jnp.sum(unit(my_dir)[None] * unit(rel), -1, keepdims=True))
    return jnp.concatenate(cols, axis=-1)


def _team(s, ids):
    return jnp.concatenate([s.pos[ids], s.vel[ids], s.tired[ids, None],
                            s.offside[ids, None].astype(jnp.float32),
                            jnp.zeros((len(ids), 1))], axis=-1).reshape(-1)


def observe(s, mask) -> jax.Array:
    """``[4, OBS_DIM]``: each controlled player's (players 1-4) observation.
    ``mask [4, 19]`` is the action mask of this state."""
    left, right = jnp.arange(0, 5), jnp.arange(5, 10)
    owner_team = jnp.where(s.owner < 0, 0, 1 + s.owner // 5)
    shared = [
        jnp.concatenate([s.ball, s.ball_vel, jnp.zeros(3)]),
        jnp.concatenate([jax.nn.one_hot(owner_team, 3), jax.nn.one_hot(s.owner + 1, 11)]),
    ]
    left_info, right_info = _team(s, left), _team(s, right)
    formation = jnp.concatenate([s.pos[left].mean(0), s.pos[left].var(0),
                                 s.pos[right].mean(0), s.pos[right].var(0)])
    mode = jax.nn.one_hot(s.game_mode, N_GAME_MODES)
    carrier = s.pos[jnp.clip(s.owner, 0, 9)]

    def one(i, agent_mask, history):
        me, my_dir = s.pos[i], s.vel[i]
        player = jnp.concatenate([jax.nn.one_hot(i, 5), me, my_dir, s.tired[i, None],
                                  jnp.zeros(1)])
        rel_ball = s.ball[:2] - me
        d_ball = norm(rel_ball)
        player_ball = jnp.concatenate([rel_ball, d_ball[None],
                                       1.0 / (d_ball[None] + RECIPROCAL_EPS)])
        rel_car = jnp.where(s.owner >= 0, carrier - me, 0.0)
        d_car = jnp.where(s.owner >= 0, norm(carrier - me), 0.0)
        player_carrier = jnp.concatenate(
            [rel_car, d_car[None],
             jnp.where(s.owner >= 0, 1.0 / (d_car + RECIPROCAL_EPS), 0.0)[None]])
        mates = jnp.array([j for j in range(5)])  # the left team, self masked below
        mates_rel = _relative(me, s.pos[left], my_dir, s.vel[left])  # [5, 6]
        keep = jnp.argsort(jnp.where(mates == i, 99, mates))[:4]  # the other four, in order
        mates_rel = mates_rel[keep]
        opp_rel = _relative(me, s.pos[right], my_dir, s.vel[right])  # [5, 6]
        # Special players: two nearest teammates, two nearest opponents, the right keeper.
        near_m = jnp.argsort(mates_rel[:, 2])[:2]
        near_o = jnp.argsort(opp_rel[1:, 2])[:2] + 1
        special = jnp.concatenate([
            mates_rel[near_m][:, [0, 1, 2, 3, 5]], opp_rel[near_o][:, [0, 1, 2, 3, 5]],
            opp_rel[0:1][:, [0, 1, 2, 3, 5]]]).reshape(-1)
        return jnp.concatenate([
            *shared, player, player_ball, player_carrier, mates_rel.reshape(-1),
            opp_rel.reshape(-1), left_info, right_info, special, mode,
            agent_mask.astype(jnp.float32),
            jax.nn.one_hot(history, N_ACTIONS).reshape(-1), formation])

    return jax.vmap(one)(jnp.arange(1, 5), mask, s.history)
