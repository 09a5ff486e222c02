"""Player and ball motion of the half-court football env, one env step (0.1 s) at a time.

Positions are in GRF's observation units (x in [-1, 1] along the pitch, y in [-0.42, 0.42]
across it), speeds in units per step. The ball's height ``z`` and vertical speed are in the
same units as the engine reports ``ball[2]``. Every constant is a field of
:class:`envs.football.env.FootballParams`; these functions only integrate.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

# GRF's eight directions (actions 1-8: left, top-left, top, top-right, right, bottom-right,
# bottom, bottom-left), unit vectors; row 0 is "no direction". GRF's "top" is y < 0.
_RAW = np.array([[0, 0], [-1, 0], [-1, -1], [0, -1], [1, -1], [1, 0], [1, 1], [0, 1], [-1, 1]],
                np.float32)
DIRECTIONS = _RAW / np.maximum(np.linalg.norm(_RAW, axis=1, keepdims=True), 1.0)


def norm(v):
    return jnp.sqrt(jnp.sum(v * v, axis=-1) + 1e-12)


def unit(v):
    """``v / |v|``, and 0 where ``v`` is 0."""
    n = jnp.sqrt(jnp.sum(v * v, axis=-1, keepdims=True))
    return jnp.where(n > 1e-9, v / jnp.where(n > 1e-9, n, 1.0), 0.0)


def move_players(pos, vel, want_dir, speed, stunned, p):
    """Accelerate each player toward ``want_dir * speed`` by at most ``p.accel`` per step
    (a stunned player, e.g. after a slide, only coasts and slows down), then move and keep
    him inside the physical area around the half court. ``[P, 2]`` arrays, ``speed [P]``."""
    dv = want_dir * speed[:, None] - vel
    dv_n = norm(dv)[:, None]
    dv = dv * jnp.minimum(1.0, p.accel / jnp.maximum(dv_n, 1e-9))
    vel = jnp.where(stunned[:, None], vel * p.stun_damping, vel + dv)
    pos = pos + vel
    lo = jnp.array([-1.0, -p.player_y_limit])
    hi = jnp.array([p.player_x_limit, p.player_y_limit])
    new = jnp.clip(pos, lo, hi)
    vel = jnp.where(new != pos, 0.0, vel)  # a player stopped by the boundary loses that speed
    return new, vel


def ball_flight(ball, ball_vel, p):
    """One step of a loose ball: gravity and bounces in the air, air drag, rolling friction on
    the ground. ``ball [3]`` = (x, y, z), ``ball_vel [3]`` per step."""
    airborne = (ball[2] > 1e-6) | (ball_vel[2] > 1e-6)
    xy = ball[:2] + ball_vel[:2]
    z = ball[2] + ball_vel[2]
    vz = ball_vel[2] - p.gravity
    landed = airborne & (z <= 0.0)
    bounce = -vz * p.bounce
    vz = jnp.where(landed, jnp.where(bounce > p.min_bounce, bounce, 0.0), vz)
    z = jnp.maximum(z, 0.0)
    on_ground = ~airborne | (landed & (vz == 0.0))
    vz = jnp.where(on_ground, 0.0, vz)
    vxy = ball_vel[:2] * jnp.where(airborne, p.air_drag, p.ground_friction)
    vxy = jnp.where(norm(vxy) < 1e-5, 0.0, vxy)  # a rolling ball comes to rest
    return jnp.concatenate([xy, z[None]]), jnp.concatenate([vxy, vz[None]])


def ground_pass_speed(dist, p):
    """Initial speed of a rolling pass over ``dist``: the ball has spent ``p.pass_reach`` of
    its rolling range (``v0 / (1 - friction)``) when it arrives, within GRF-like bounds."""
    v0 = dist * (1.0 - p.ground_friction) / p.pass_reach
    return jnp.clip(v0, p.short_pass_min, p.short_pass_max)


def lofted_vz(dist, speed, p):
    """Vertical speed that lands a ball kicked at horizontal ``speed`` after ``dist``: the
    flight's step count ``T`` solves ``speed * (1 - drag^T) / (1 - drag) = dist`` (air drag
    per step), and ``z_T = T vz - g T (T - 1) / 2 = 0`` gives ``vz = g (T - 1) / 2``."""
    reach = jnp.clip(dist * (1.0 - p.air_drag) / speed, 0.0, 0.95)
    steps = jnp.where(p.air_drag < 1.0, jnp.log1p(-reach) / jnp.log(p.air_drag), dist / speed)
    steps = jnp.clip(jnp.round(steps), 2.0, 60.0)
    return 0.5 * p.gravity * (steps - 1.0)


def kick_velocity(kind, origin, target, p):
    """``[3]`` velocity of a kick from ``origin`` toward ``target`` (both ``[2]``).

    ``kind``: 1 short pass (rolling), 2 long pass (driven, low arc), 3 high pass (lofted,
    lands near the target), 4 shot (hard, slightly rising). 0 gives zeros."""
    d = target - origin
    dist = norm(d)
    u = unit(d)
    short = ground_pass_speed(dist, p)
    long_vz = lofted_vz(dist * p.long_pass_loft, p.long_pass_speed, p)
    high_vz = lofted_vz(dist, p.high_pass_speed, p)
    speed = jnp.select([kind == 1, kind == 2, kind == 3, kind == 4],
                       [short, p.long_pass_speed, p.high_pass_speed, p.shot_speed], 0.0)
    vz = jnp.select([kind == 2, kind == 3, kind == 4], [long_vz, high_vz, p.shot_vz], 0.0)
    return jnp.concatenate([u * speed, vz[None]])


def rotate(v, angle):
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]])
