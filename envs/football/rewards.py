"""Table B.3's individual rewards, one function per rule, each ``[4]`` (CF, RM, LB, RB).

Every function reads plain arrays of what happened this step (:class:`Events`, made by the
env), so each rule can be tested on a hand-placed situation. The weights are fields of the
env's params. Where the table's wording leaves a choice, the docstring says what is done.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

N_CONTROLLED = 4


@struct.dataclass
class Events:
    """What one step did, from the controlled players' side. Per-player arrays are ``[4]``."""

    pos: jax.Array  # positions after the step, [4, 2]
    offside: jax.Array  # in an offside position after the step, [4] bool
    was_offside: jax.Array  # ... before the step
    shot_from: jax.Array  # position of this step's shot by that player, NaN if none, [4, 2]
    pass_completed: jax.Array  # that player's pass reached a teammate (not offside), [4]
    pass_lost: jax.Array  # that player's pass ended with the right team in possession, [4]
    pass_offside: jax.Array  # that player's pass reached a teammate in an offside position, [4]
    lost_ball: jax.Array  # that player was tackled (lost the ball while carrying it), [4]
    regained: jax.Array  # that player won the ball while the right team had it last, [4]
    into_backcourt: jax.Array  # that player last touched the ball when it entered x < 0, [4]


def out_of_field(ev: Events, p) -> jax.Array:
    """-0.02 for every step a player is outside the playing field (the half court
    x in [0, 1], y in [-0.42, 0.42])."""
    x, y = ev.pos[:, 0], ev.pos[:, 1]
    outside = (x < 0.0) | (x > 1.0) | (jnp.abs(y) > p.field_half_width)
    return p.r_out_of_field * outside


def offside_entered(ev: Events, p) -> jax.Array:
    """-0.04 on the step a player goes beyond the offside line."""
    return p.r_offside_enter * (ev.offside & ~ev.was_offside)


def offside_stayed(ev: Events, p) -> jax.Array:
    """-0.01 for every further step a player stays in an offside position."""
    return p.r_offside_stay * (ev.offside & ev.was_offside)


def good_shot(ev: Events, p) -> jax.Array:
    """+0.16 for a shot from x > 0.66 with |y| <= 0.25."""
    x, y = ev.shot_from[:, 0], ev.shot_from[:, 1]
    return p.r_shot_good * ((x > p.shot_good_x) & (jnp.abs(y) <= p.shot_good_half_width))


def far_shot(ev: Events, p) -> jax.Array:
    """-0.08 for a shot from x < 0.3."""
    return p.r_shot_far * (ev.shot_from[:, 0] < p.shot_far_x)


def offside_pass(ev: Events, p) -> jax.Array:
    """-0.2 to the passer when his pass reaches a teammate who was in an offside position
    when it was played (the referee then gives the ball to the right team)."""
    return p.r_pass_offside * ev.pass_offside


def completed_pass(ev: Events, p) -> jax.Array:
    """+0.4 to the passer when the ball passes from him to another left player."""
    return p.r_pass_completed * ev.pass_completed


def lost_pass(ev: Events, p) -> jax.Array:
    """-0.4 to the passer when the right team is the next to get the ball after his pass
    (interception, or a restart awarded to them)."""
    return p.r_pass_lost * ev.pass_lost


def into_backcourt(ev: Events, p) -> jax.Array:
    """-0.3 to the left player who last touched the ball when it entered the backcourt."""
    return p.r_backcourt * ev.into_backcourt


def lost_possession(ev: Events, p) -> jax.Array:
    """-0.03 to the ball carrier when a right player takes the ball from him."""
    return p.r_lost_ball * ev.lost_ball


def regained_possession(ev: Events, p) -> jax.Array:
    """+0.03 to the left player who gets the ball when the right team had it last."""
    return p.r_regained * ev.regained


TERMS = {
    "position/out_of_field": out_of_field,
    "position/offside_entered": offside_entered,
    "position/offside_stayed": offside_stayed,
    "shooting/good_shot": good_shot,
    "shooting/far_shot": far_shot,
    "passing/offside_pass": offside_pass,
    "passing/completed_pass": completed_pass,
    "passing/lost_pass": lost_pass,
    "possession/into_backcourt": into_backcourt,
    "possession/lost_possession": lost_possession,
    "possession/regained_possession": regained_possession,
}


def individual(ev: Events, p) -> tuple[jax.Array, dict]:
    """The sum of table B.3's terms, ``[4]``, and each term by name."""
    terms = {name: fn(ev, p).astype(jnp.float32) for name, fn in TERMS.items()}
    return sum(terms.values()), terms
