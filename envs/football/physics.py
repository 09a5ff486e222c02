"""Player and ball motion of the half-court football env, one env step (0.1 s) at a time.

The simulation runs in metres (x along the pitch, y across it, z up) and metres per step;
observations and the table B.3 thresholds are in GRF's units, which are anisotropic: one
x-unit is 54.4 m and one y-unit 83.6 m (measured on the real engine, see
``docs/football-engine-measurements.md``). :func:`to_grf` and :func:`from_grf` convert.
Every physical constant is a field of :class:`envs.football.env.FootballParams`; these
functions only integrate.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

X_M, Y_M = 54.4, 83.6  # metres per GRF observation unit along x and y (measured)
GRF_SCALE = np.array([X_M, Y_M], np.float32)
PREDICT_STEPS = 15  # the look-ahead along a loose ball's path, steps (a guess)
DT = 0.1  # seconds per env step (GRF: 10 steps per second, measured)

# GRF's eight directions (actions 1-8: left, top-left, top, top-right, right, bottom-right,
# bottom, bottom-left), unit vectors in metres; row 0 is "no direction". "Top" is y < 0.
_RAW = np.array([[0, 0], [-1, 0], [-1, -1], [0, -1], [1, -1], [1, 0], [1, 1], [0, 1], [-1, 1]],
                np.float32)
DIRECTIONS = _RAW / np.maximum(np.linalg.norm(_RAW, axis=1, keepdims=True), 1.0)


def to_grf(xy):
    """Metres -> GRF observation units (positions or per-step displacements)."""
    return xy / GRF_SCALE


def from_grf(xy):
    return xy * GRF_SCALE


def norm(v):
    return jnp.sqrt(jnp.sum(v * v, axis=-1) + 1e-12)


def unit(v):
    """``v / |v|``, and 0 where ``v`` is 0."""
    n = jnp.sqrt(jnp.sum(v * v, axis=-1, keepdims=True))
    return jnp.where(n > 1e-9, v / jnp.where(n > 1e-9, n, 1.0), 0.0)


def move_players(pos, vel, want_dir, speed, sprinting, stunned, p):
    """Velocities approach ``want_dir * speed`` exponentially: by ``accel_run`` or
    ``accel_sprint`` of the gap per step when speeding up or turning, ``brake`` when
    slowing to a stop (measured: 90 % of run speed after 6 steps, of sprint speed after
    13-16, a sprinter stopped in 5). A stunned player (after a slide) only slows down.
    Positions are kept inside the pitch's rim. ``[P, 2]`` arrays, ``speed [P]``."""
    target = want_dir * speed[:, None]
    stopping = norm(target) < 1e-6
    rate = jnp.where(stopping, p.brake, jnp.where(sprinting, p.accel_sprint, p.accel_run))
    rate = jnp.where(stunned, p.brake, rate)
    target = jnp.where(stunned[:, None], 0.0, target)
    vel = vel + (target - vel) * rate[:, None]
    vel = jnp.where(norm(vel)[:, None] < 1e-4, 0.0, vel)
    new = pos + vel
    lo = jnp.array([-X_M, -p.rim_y * Y_M])
    hi = jnp.array([p.rim_x * X_M, p.rim_y * Y_M])
    clipped = jnp.clip(new, lo, hi)
    vel = jnp.where(clipped != new, 0.0, vel)  # a player stopped by the rim loses that speed
    return clipped, vel


def roll(speed_mps, p):
    """One step of rolling deceleration of a ball at ``speed_mps`` (m/s), the least-squares
    fit to the real engine: ``v' = v - (c2 v^2 + c0)`` down to 2 m/s, then -0.16 m/s a step."""
    fast = speed_mps - (p.roll_quadratic * speed_mps**2 + p.roll_constant)
    slow = speed_mps - p.roll_slow
    return jnp.maximum(jnp.where(speed_mps >= p.roll_slow_below, fast, slow), 0.0)


def ball_flight(ball, ball_vel, p):
    """One step of a loose ball (metres, metres per step): in the air, gravity, quadratic
    air drag and bounces (restitution 0.62, minus 0.06 m/s, GRF's ``ball.cpp``); on the
    ground, :func:`roll`."""
    airborne = (ball[2] > 1e-6) | (ball_vel[2] > 1e-6)
    xy = ball[:2] + ball_vel[:2]
    g = p.gravity * DT * DT  # m/step per step
    z = ball[2] + ball_vel[2] - 0.5 * g  # the exact parabola over the step
    vz = ball_vel[2] - g
    landed = airborne & (z <= 0.0)
    # the speed it meets the ground with (the step's end speed would add up to a step of
    # gravity, enough to keep a ball bouncing for ever)
    impact = jnp.sqrt(ball_vel[2] ** 2 + 2.0 * g * jnp.maximum(ball[2], 0.0))
    bounce = impact * p.bounce - p.bounce_loss * DT
    vz = jnp.where(landed, jnp.where(bounce > p.min_bounce * DT, bounce, 0.0), vz)
    z = jnp.maximum(z, 0.0)
    vz = jnp.where(~airborne | (landed & (vz == 0.0)), 0.0, vz)
    s = norm(ball_vel[:2]) / DT  # m/s
    s_air = s - p.air_drag * s * s * DT
    s_new = jnp.where(airborne, s_air, roll(s, p))
    vxy = unit(ball_vel[:2]) * (jnp.maximum(s_new, 0.0) * DT)[..., None]
    return jnp.concatenate([xy, z[None]]), jnp.concatenate([vxy, vz[None]])


def kick_velocity(kind, origin, target, p):
    """``[3]`` velocity (m/step) of a kick from ``origin`` toward ``target`` (metres).

    ``kind``: 1 short pass, 2 long pass, 3 high pass, 4 shot. A pass's speed and rise are
    interpolated in the distance to the target from the real engine's measurements at 12,
    23 and 34 m (``pass_distances``; a short pass's at ``short_pass_distances``); a shot has
    one speed and rise. 0 gives zeros."""
    d = target - origin
    dist = norm(d)
    at = lambda table: jnp.interp(dist, jnp.asarray(p.pass_distances), jnp.asarray(table))
    short = lambda table: jnp.interp(dist, jnp.asarray(p.short_pass_distances),
                                     jnp.asarray(table))
    speed = jnp.select([kind == 1, kind == 2, kind == 3, kind == 4],
                       [short(p.short_pass_speed), at(p.long_pass_speed), at(p.high_pass_speed),
                        p.shot_speed], 0.0)
    rise = jnp.select([kind == 1, kind == 2, kind == 3, kind == 4],
                      [short(p.short_pass_rise), at(p.long_pass_rise), at(p.high_pass_rise),
                       p.shot_rise], 0.0)
    return jnp.concatenate([unit(d) * speed * DT, (rise * DT)[None]])


def interception_point(ball, ball_vel, pos, speed, p):
    """``[P, 2]`` where each player at ``pos`` can first meet a loose ball, and ``[P]`` in how
    many steps: the earliest of its predicted positions (decaying by ``predict_decay`` a
    step, for ``PREDICT_STEPS`` steps) that he can reach at ``speed [P]`` metres a step by
    then, else the last one (and the steps to run there after it).
    (GRF's designated player runs to where the ball will be, ``AI_GetToBallMovement``.)"""
    k = jnp.arange(1, PREDICT_STEPS + 1, dtype=jnp.float32)
    travelled = (1.0 - p.predict_decay**k) / (1.0 - p.predict_decay)
    path = ball + travelled[:, None] * ball_vel  # [K, 2]
    gap = norm(path[None] - pos[:, None])  # [P, K]
    ok = gap <= speed[:, None] * k[None]
    first = jnp.where(ok.any(1), jnp.argmax(ok, axis=1), PREDICT_STEPS - 1)
    steps = jnp.where(ok.any(1), first + 1.0, PREDICT_STEPS + gap[:, -1] / speed)
    return path[first], steps


def rotate(v, angle):
    """``v [2]`` turned counter-clockwise by ``angle`` radians."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def separate(pos, gap):
    """``pos [P, 2]`` with every pair closer than ``gap`` pushed apart along the line between
    them, each half the overlap (one pass: GRF's bodies collide; a point mass would not)."""
    d = pos[:, None, :] - pos[None, :, :]
    dist = norm(d)
    overlap = jnp.where(jnp.eye(pos.shape[0], dtype=bool), 0.0, jnp.maximum(gap - dist, 0.0))
    away = d / jnp.maximum(dist, 1e-6)[..., None]
    return pos + 0.5 * jnp.sum(overlap[..., None] * away, axis=1)


def closest_approach(a, b, points):
    """Distance of each of ``points [P, 2]`` to the segment ``a -> b`` (the ball's path in
    one step), so that a fast ball cannot pass a player between two steps unseen."""
    ab = b - a
    t = jnp.clip(jnp.sum((points - a) * ab, -1) / jnp.maximum(jnp.sum(ab * ab), 1e-9), 0.0, 1.0)
    return norm(points - (a + t[:, None] * ab))
