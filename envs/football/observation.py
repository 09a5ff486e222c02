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
import numpy as np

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


# Each controlled player's (players 1-4) teammates, the other four left players, in order.
_MATES = np.array([[j for j in range(5) if j != i] for i in range(1, 5)])
_SPECIAL_COLS = np.array([0, 1, 2, 3, 5])  # rel pos, dist, recip, cos(my dir, rel pos)


def _relative(me, my_dir, others, their_dir):
    """``[4, K, 6]`` per agent and other player: relative position (2), distance,
    reciprocal, cosine of the two directions, cosine of my direction with the relative
    position. ``me, my_dir [4, 2]``, ``others, their_dir [4, K, 2]``."""
    rel = others - me[:, None]
    d = norm(rel)[..., None]
    mine = unit(my_dir)[:, None]
    return jnp.concatenate([
        rel, d, 1.0 / (d + RECIPROCAL_EPS),
        jnp.sum(mine * unit(their_dir), -1, keepdims=True),
        jnp.sum(mine * unit(rel), -1, keepdims=True)], axis=-1)


def _two_nearest(rel):
    """``[4, 2, F]``: the rows of ``rel [4, K, F]`` with the two smallest distances
    (column 2), nearest first (two argmins: no sort)."""
    d = rel[..., 2]
    first = jnp.argmin(d, axis=-1)
    second = jnp.argmin(jnp.where(jnp.arange(d.shape[-1]) == first[:, None], jnp.inf, d), -1)
    idx = jnp.stack([first, second], axis=-1)
    return jnp.take_along_axis(rel, idx[..., None], axis=1)


def _team(s, ids):
    return jnp.concatenate([s.pos[ids], s.vel[ids], s.tired[ids, None],
                            s.offside[ids, None].astype(jnp.float32),
                            jnp.zeros((len(ids), 1))], axis=-1).reshape(-1)


def observe(s, mask) -> jax.Array:
    """``[4, OBS_DIM]``: each controlled player's (players 1-4) observation.
    ``mask [4, 19]`` is the action mask of this state."""
    n = 4
    tile = lambda x: jnp.broadcast_to(x, (n,) + x.shape)
    owner_team = jnp.where(s.owner < 0, 0, 1 + s.owner // 5)
    ball = jnp.concatenate([s.ball, s.ball_vel, jnp.zeros(3)])
    possession = jnp.concatenate([jax.nn.one_hot(owner_team, 3),
                                  jax.nn.one_hot(s.owner + 1, 11)])
    left_info, right_info = _team(s, np.arange(5)), _team(s, np.arange(5, 10))
    formation = jnp.concatenate([s.pos[:5].mean(0), s.pos[:5].var(0),
                                 s.pos[5:].mean(0), s.pos[5:].var(0)])
    mode = jax.nn.one_hot(s.game_mode, N_GAME_MODES)

    me, my_dir = s.pos[1:5], s.vel[1:5]
    player = jnp.concatenate([np.eye(5, dtype=np.float32)[1:5], me, my_dir,
                              s.tired[1:5, None], jnp.zeros((n, 1))], axis=-1)
    rel_ball = s.ball[:2] - me
    d_ball = norm(rel_ball)[:, None]
    player_ball = jnp.concatenate([rel_ball, d_ball, 1.0 / (d_ball + RECIPROCAL_EPS)], -1)
    owned = s.owner >= 0
    rel_car = jnp.where(owned, s.pos[jnp.clip(s.owner, 0, 9)] - me, 0.0)
    d_car = norm(rel_car)[:, None]
    player_carrier = jnp.where(owned, jnp.concatenate(
        [rel_car, d_car, 1.0 / (d_car + RECIPROCAL_EPS)], -1), 0.0)
    mates = _relative(me, my_dir, s.pos[_MATES], s.vel[_MATES])  # [4, 4, 6]
    opponents = _relative(me, my_dir, tile(s.pos[5:]), tile(s.vel[5:]))  # [4, 5, 6]
    # Special players: two nearest teammates, two nearest opponents, the right keeper.
    special = jnp.concatenate([_two_nearest(mates), _two_nearest(opponents[:, 1:]),
                               opponents[:, :1]], axis=1)[..., _SPECIAL_COLS]
    history = jax.nn.one_hot(s.history, N_ACTIONS).reshape(n, -1)
    return jnp.concatenate([
        tile(ball), tile(possession), player, player_ball, player_carrier,
        mates.reshape(n, -1), opponents.reshape(n, -1), tile(left_info), tile(right_info),
        special.reshape(n, -1), tile(mode), mask.astype(jnp.float32), history,
        tile(formation)], axis=-1)
