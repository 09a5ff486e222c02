"""Half-court 5-vs-5 football (the paper's section 5.6, appendix B.2), in pure JAX.

    env, params = envs.make("football")                 # discrete only: GRF's 19 actions
    obs, state = env.reset(key, params)                 # obs [4, 301]
    obs, state, rewards, done, info = env.step(key, state, actions, params)

The left team attacks the right goal (x = 1) with four controlled players, agents 0-3 =
CF, RM, LB, RB (players 1-4), and a scripted goalkeeper (player 0). The right team (players
5-9: goalkeeper, then CF, RM, LB, RB) is the rule-based bot of :mod:`envs.football.bot`.
Appendix B.2's task:

* start: left outfield players uniform in x [0.51, 0.65] x y [-0.42, 0.42], right outfield
  players in [0.66, 0.8] x [-0.24, 0.24], the keepers on their lines, the ball loose on the
  spot of a random left outfield player (``last_touch``), who gets it once he moves;
* end: a goal (``terminated``), the ball entering the left team's backcourt x < 0
  (``terminated``), or ``max_steps`` = 3,000 steps (``truncated``);
* ``team`` reward = 1 per goal; ``individual`` = table B.3's terms (:mod:`.rewards`);
  both times ``reward_scale`` (table B.5's reward scaling factor, 5; see below);
* ``info``: this step's ``goals``, and the left team's ``shots``, ``passes`` (kicks to a
  teammate) and ``tackles`` (balls won from a right carrier by a tackle or a slide), the
  figure-4 counts, plus ``possession_changes`` and every reward term by name.

Observation: table B.4's 14 groups (:mod:`.observation`), ``env.obs_groups`` gives their
boundaries. Critics see the concatenation of the four observations (the default hook).

Actions (GRF's 19): 0 idle, 1-8 directions (left, top-left, top, top-right, right,
bottom-right, bottom, bottom-left; "top" is y < 0), 9 long pass, 10 high pass, 11 short pass,
12 shot, 13 sprint, 14 release direction, 15 release sprint, 16 sliding, 17 dribble,
18 release dribble. As in GRF, a direction, sprint and dribble are sticky: they hold until
released (idle keeps them). ``env.action_mask(state)`` allows: idle and the directions
always; passes, the shot and dribble only to the ball carrier (no kick during a wind-up);
sliding only while the left
team does not have the ball; sprint / release sprint, dribble / release dribble, release
direction only when they change something. An illegal action is treated as idle.

The simulation runs in metres (GRF's units are anisotropic: 54.4 m per x-unit, 83.6 m per
y-unit, both measured) at one step = 0.1 s, with the constants measured on GRF 2.10.2
(``docs/football-engine-measurements.md``; :class:`FootballParams` marks what is not):

* players approach their wanted velocity exponentially (run 5.0 m/s, sprint 7.83 m/s; 5.14
  and 7.49 with the ball, 4.16 dribbling); 90 % of run speed after 6 steps, of sprint speed
  after ~14, a stop in ~5; turning falls out of the same rule; the tired factor grows 7.1e-4
  per metre and, as measured, neither recovers nor slows a player within an episode;
* a kick button starts a wind-up: the ball leaves 5 steps later (4 for a high pass) if the
  carrier still has it, at the speed and rise the real engine gave at the receiver's
  distance, with a small angular error; the receiver is the player GRF's own rating picks
  (:func:`pass_receiver`: the passer's direction decides, the keeper is a candidate), led by
  GRF's estimate of the pass's duration; a shot flies at 30 m/s toward the far side of the
  goal from the keeper, turned at most ``shot_turn`` from the shooter's direction, with a
  larger error;
* a loose ball flies (gravity, quadratic drag, GRF's bounce) or rolls (the fitted
  ``v' = v - (0.0062 v^2 + 0.117)`` m/s a step); an outfield player who is moving and whose
  distance to its path is within ``control_radius`` (0.6 m), while it is low enough, controls
  it with ``receive_left`` / ``receive_right`` a step, the pass's intended receiver with
  ``receive_target`` (measured on GRF; a standing player never does, as in GRF); the nearest
  of those who manage it has it; the kicker not for 3 steps; a new carrier cannot kick for
  ``control_delay`` steps (GRF's ball control); players keep ``body_gap`` apart;
* GRF's ball "magnet": while the ball is loose, the left player who can meet it first runs
  to where he meets it, whatever his action says (the real engine does this for its
  designated player), unless he is already within reach, and runs at the ball once there;
* duels: a right defender within ``tackle_radius`` of a left carrier wins the ball with
  ``tackle_right`` a step (fitted to the measured 9 in 10 runs at a defender lost), the keeper
  with ``keeper_tackle``, a left player with ``tackle_left``; against a dribbler half as
  often; a slide reaches ``slide_radius`` and succeeds with ``slide_success``, and a missed
  slide stuns the slider for ``slide_stun`` steps; the keeper holds a fast ball he reaches
  with ``save_prob`` (by the distance of the kick it came from), else is beaten and stunned;
* out of bounds: the ball over a side line or the goal line (not in the goal) goes to the
  nearest outfield player of the other team than the last to touch it (the keeper for a goal
  kick): a throw-in, corner or goal kick, shown in the game-mode one-hot for that step; at
  the right team's goal kicks and free kicks the players stand where GRF puts them;
* offside: a left outfield player is offside when beyond both the ball and the second-last
  right player; receiving a pass played while he was offside is a foul, and the right team
  gets the ball (a free kick).

Where this differs from GRF (besides being a 2-D point-mass model with a ball height):

* no animations beyond the kick wind-up and the control delay, no body contact beyond the
  gap, fouls other than offside, cards, headers, ball spin or the "knock-on" of dribble plus
  sprint; restarts are immediate, and only goal kicks and the right team's free kicks move
  players (GRF moves every player at every set piece); "game mode" is normal except on the
  step of a restart;
* the opponent is :mod:`.bot`, not GRF's C++ AI; ``opponent_strength`` (0.05, the paper's
  difficulty) scales the bot's tackles, saves and reactions by GRF's stat factor
  ``0.3 + 0.7 s`` relative to 0.05, but is not calibrated beyond the measurements at 0.05;
* the left goalkeeper is idle at his goal (the half court's play ends before reaching him);
* ``reward_scale`` multiplies both reward streams (the table's factor 5; the paper does not
  say whether it multiplies or divides); the ``info`` counts are never scaled.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from envs.core import Done, MultiAgentEnv, Rewards, uniform
from envs.football import bot, observation, rewards
from envs.football.physics import (
    DIRECTIONS,
    DT,
    GRF_SCALE,
    Y_M,
    ball_flight,
    closest_approach,
    interception_point,
    kick_velocity,
    move_players,
    norm,
    rotate,
    separate,
    to_grf,
    unit,
)

N_PLAYERS = 10
N_AGENTS = 4
ROLES = ("CF", "RM", "LB", "RB")
# Actions.
IDLE, LONG_PASS, HIGH_PASS, SHORT_PASS, SHOT = 0, 9, 10, 11, 12
SPRINT, RELEASE_DIRECTION, RELEASE_SPRINT = 13, 14, 15
SLIDING, DRIBBLE, RELEASE_DRIBBLE = 16, 17, 18
ACTION_NAMES = ("idle", "left", "top_left", "top", "top_right", "right", "bottom_right",
                "bottom", "bottom_left", "long_pass", "high_pass", "short_pass", "shot",
                "sprint", "release_direction", "release_sprint", "sliding", "dribble",
                "release_dribble")
# Game modes (GRF's order).
NORMAL, GOAL_KICK, FREE_KICK, CORNER, THROW_IN = 0, 2, 3, 4, 5
CONTROL = 9  # ``pending`` while a new carrier controls the ball (no kick yet)
N_SHARED = 20  # uniform draws per step for the shared events; then one per player
N_RANDOM = N_SHARED + N_PLAYERS
BALL_RADIUS = 0.11  # metres: GRF reports a ball at rest at z = 0.11


@struct.dataclass
class FootballParams:
    """Every constant of the env. Lengths in metres, speeds in metres per step (0.1 s)
    unless the name says m/s; areas and thresholds of the paper in GRF units. "Measured":
    on GRF 2.10.2 (``docs/football-engine-measurements.md``)."""

    max_steps: int = 3000
    opponent_strength: float = 0.05  # the bot's GRF-like difficulty in [0, 1]
    reward_scale: float = 5.0
    # --- appendix B.2, GRF units ---
    left_x: tuple = (0.51, 0.65)
    right_x: tuple = (0.66, 0.8)
    left_half_width: float = 0.42
    right_half_width: float = 0.24
    field_half_width: float = 0.42
    goal_line: float = 1.011  # measured (55 m)
    goal_half_width: float = 0.0443  # measured (3.7 m)
    goal_height: float = 2.5  # metres (GRF's goalHeight)
    rim_x: float = 1.04  # measured player limits
    rim_y: float = 0.468
    # --- players (measured) ---
    run_speed: float = 0.500  # 5.0 m/s
    sprint_speed: float = 0.783  # 7.83 m/s
    carry_run_speed: float = 0.514
    carry_sprint_speed: float = 0.749
    dribble_speed: float = 0.416
    accel_run: float = 0.33  # 90 % of run speed after 6 steps
    accel_sprint: float = 0.16  # 90 % of sprint speed after 13-16 steps
    brake: float = 0.5  # a sprinter stops in ~5 steps
    tired_per_metre: float = 7.1e-4  # no recovery, no effect on speed (measured up to 0.17)
    # --- ball (measured unless noted) ---
    carry_offset: float = 0.5  # the ball 0.44 m ahead running, 0.8-1.1 m sprinting
    gravity: float = 9.81  # m/s^2
    bounce: float = 0.62  # GRF's ball.cpp
    bounce_loss: float = 0.6  # m/s, ball.cpp
    min_bounce: float = 0.5  # m/s: slower bounces stop (not measured)
    air_drag: float = 0.0015  # 1/m: v' = v - c v^2 per step in m/s (ball.cpp's 0.015 v^2 /s)
    roll_quadratic: float = 0.0062  # rolling: v' = v - (0.0062 v^2 + 0.117) m/s
    roll_constant: float = 0.117
    roll_slow: float = 0.16  # m/s per step below roll_slow_below
    roll_slow_below: float = 2.0
    pass_distances: tuple = (12.0, 23.0, 34.0)  # receiver distances of the measurements
    # Short passes: the median speed and rise over the step after leaving of GRF 2.10.2's
    # scripted-play short passes, by the median distance to the player they went to (175
    # passes of four policies, tools/gfootball/grf_behaviour.py; GRF's own ball velocity as
    # they leave is up to 0.5 m/s higher in both)
    short_pass_distances: tuple = (4.3, 6.2, 10.4, 14.8, 20.2, 29.3, 39.3, 82.4)
    short_pass_speed: tuple = (11.3, 12.6, 13.6, 18.4, 19.2, 23.3, 23.7, 25.3)  # m/s
    short_pass_rise: tuple = (0.9, 0.8, 1.2, 1.7, 2.9, 4.5, 4.8, 5.3)  # vertical m/s
    long_pass_speed: tuple = (16.1, 27.6, 30.6)
    long_pass_rise: tuple = (1.6, 3.1, 5.9)
    high_pass_speed: tuple = (12.6, 18.1, 24.9)
    high_pass_rise: tuple = (4.4, 6.2, 8.0)
    shot_speed: float = 30.0
    shot_rise: float = 1.2
    kick_delay: int = 5  # steps from the button to the ball leaving (4 for a high pass)
    control_delay: int = 4  # measured: a carrier who kicks at once loses the ball most often
    # 9 steps after he gains it, GRF 2.10.2 (tools/gfootball/reception.py), less the wind-up
    high_pass_delay: int = 4
    pass_error: float = 0.04  # radians, uniform half-width (not measured)
    pass_reach: float = 80.0  # metres along the passer's direction from which the receiver
    # rating measures (GRF's AI_GetPass "manual target"); fitted to the player GRF 2.10.2's
    # short passes went to (tools/gfootball/grf_behaviour.py: it predicts 81 % of the pass
    # farmer's and 93 % of farm_forward's, the old facing rule 27 % and 49 %)
    shot_error: float = 0.15  # radians, uniform half-width (not measured)
    shot_turn: float = 0.314  # radians (0.1 pi): GRF's largest turn of a shot from the
    # shooter's input direction toward its auto-aimed one (humanoid.cpp, maxDeviationAngle)
    control_radius: float = 0.6  # possession registers at 0.46-0.53 m
    predict_decay: float = 0.93  # measured rolling factor a step at 8-15 m/s
    # Reception: per-step chance that a moving outfield player within control_radius of a
    # loose ball's path controls it, per team (measured on GRF 2.10.2's scripted-play
    # records, tools/gfootball/reception.py: about the same at every ball speed).
    receive_left: float = 0.39
    receive_right: float = 0.30
    # ... and the left player a pass was played to: GRF's intended receivers controlled 82 %
    # of the passes that came within their reach (51 passes of three policies), at this
    # engine's 1.3 steps in reach per such pass 0.75 a step (fitted;
    # tools/gfootball/grf_behaviour.py)
    receive_target: float = 0.75
    receive_min_speed: float = 0.5  # m/s; measured: a standing player never gets it
    control_height: float = 1.5  # not measured (no headers)
    body_gap: float = 0.72  # players never closer (measured: GRF's teammates under the pass
    # farmer, 0.5 % and 5 % percentiles 0.72 and 0.73 m; here they piled up at 0.05 m)
    kick_cooldown: int = 3  # steps the kicker cannot touch his kick (not measured)
    # --- duels ---
    tackle_radius: float = 1.0  # not measured
    tackle_right: float = 0.38  # per step in reach, at the paper's 0.05 (fits 9/10 and 7/10)
    tackle_left: float = 0.25  # not measured; with the next two, fitted to GRF's
    # random-policy possession changes and goals
    slide_radius: float = 2.5  # not measured
    slide_success: float = 0.3  # not measured
    slide_stun: int = 8  # not measured
    # --- keeper and bot (bot.py) ---
    keeper_radius: float = 2.5  # reach with a dive (not measured)
    keeper_height: float = 2.5
    keeper_out: float = 3.0
    keeper_rush: float = 12.0
    keeper_tackle: float = 0.3  # per step in reach: fits 8/10 runs at the keeper lost
    # He holds a fast ball he reaches with save_prob, by the distance (m) from the goal of
    # the kick it came from, at 0.05; fitted to GRF 2.10.2's scripted-play shots, which went in
    # 0.71 of the time from inside 16.5 m (21 shots), 0.42 from 16.5-22 m (26), 0.04 from
    # 22-30 m (28), never from further (28) (tools/gfootball/grf_behaviour.py)
    save_distances: tuple = (14.0, 19.0, 26.0, 35.0)
    save_prob: tuple = (0.17, 0.51, 0.91, 1.0)
    keeper_stun: int = 5
    react_min: float = 0.5
    contain_distance: float = 5.0  # measured: under the scripted policies GRF's nearest
    # defender is a median 3.1-6.5 m from a left carrier (6.0 for the pass farmer; 1.6 m
    # in a probe with a standing carrier); tools/gfootball/scripted_play.py records
    # Zonal defence: the right outfielders hold a line ``line_depth`` goal-side of ``focus``
    # (the ball's position averaged with weight ``focus_rate`` a step), ``line_spacing``
    # apart across, in their current order across the pitch; the one nearest the ball
    # contains or chases it. (GRF's team AI shifts a formation with the ball's position
    # averaged over 2-3.5 s, teamAIcontroller.cpp; its difficulty-0.05 defenders stood a
    # median 3.8-13.8 m from the nearest attacker under the pass farmer, where man-marking
    # at 2 m put this bot's in every passing lane: tools/gfootball/grf_behaviour.py.)
    focus_rate: float = 0.067  # 1 / (1.5 s): the mean age of GRF's 3 s average (a guess)
    # metres goal-side of focus, players 6-9 (CF, RM, LB, RB): GRF's four defenders stood a
    # median -1.7, 0.8, 2.2 and 3.4 m goal-side of a ball lying at an idle carrier's feet
    # (tools/gfootball/grf_behaviour.py); the backs hold the deepest of these
    line_depth: tuple = (0.0, 0.0, 3.4, 3.4)
    line_spacing: float = 6.0  # metres across: GRF's idle defenders stood 0.9, 6.2, 12.3
    # and 17.9 m across from the ball (tools/gfootball/grf_behaviour.py)
    mark_buffer: float = 4.0  # metres goal-side of his man (GRF's bufferDistance)
    # A ball lying at a standing left player's feet: the nearest defender stands
    # contain_loose off (measured: GRF's idle play, median 2.5 m) and takes it with
    # loose_steal a step (fitted: GRF's bot took the ball in 21 of 60 idle games)
    contain_loose: float = 2.5
    loose_steal: float = 0.0009
    press_radius: float = 3.0
    bot_pass_prob: float = 0.05
    # --- restarts the right team takes: where GRF 2.10.2 puts the left outfielders (agents
    # 0-3) at a free kick (43) and a goal kick (16), and the right ones (players 6-9) at a
    # goal kick; GRF units, medians (tools/gfootball/grf_behaviour.py) ---
    free_kick_left: tuple = ((-0.37, -0.22), (-0.46, -0.07), (-0.46, 0.07), (-0.37, 0.22))
    goal_kick_left: tuple = ((-0.34, -0.23), (-0.40, -0.08), (-0.40, 0.08), (-0.34, 0.23))
    goal_kick_right: tuple = ((0.41, 0.23), (0.51, 0.08), (0.51, -0.08), (0.41, -0.23))
    # --- table B.3 ---
    r_out_of_field: float = -0.02
    r_offside_enter: float = -0.04
    r_offside_stay: float = -0.01
    r_shot_good: float = 0.16
    shot_good_x: float = 0.66
    shot_good_half_width: float = 0.25
    r_shot_far: float = -0.08
    shot_far_x: float = 0.3
    r_pass_offside: float = -0.2
    r_pass_completed: float = 0.4
    r_pass_lost: float = -0.4
    r_backcourt: float = -0.3
    r_lost_ball: float = -0.03
    r_regained: float = 0.03


@struct.dataclass
class FootballState:
    """Positions and velocities in metres (per step); see :mod:`.physics`."""

    pos: jax.Array  # [10, 2]
    vel: jax.Array  # [10, 2] per step
    facing: jax.Array  # [10, 2] unit: the last direction of motion
    tired: jax.Array  # [10]
    stun: jax.Array  # [10] steps left unable to act or touch the ball
    ball: jax.Array  # [3]
    ball_vel: jax.Array  # [3]
    owner: jax.Array  # player with the ball, -1 if loose
    last_touch: jax.Array  # player who touched the ball last
    last_team: jax.Array  # team that had the ball last (0 left, 1 right)
    kick_timer: jax.Array  # steps before the last kicker may touch the ball again
    pending: jax.Array  # kind of the kick being wound up by the carrier (0: none; CONTROL)
    pending_timer: jax.Array  # steps until the ball leaves
    pass_from: jax.Array  # player whose pass is travelling, -1 if none
    pass_to: jax.Array  # the left player that pass was played to, -1 if none
    kick_distance: jax.Array  # metres from the right goal of the last kick's origin
    pass_offside: jax.Array  # [10] offside when that pass was played
    direction: jax.Array  # [4] the controlled players' sticky direction (0 = none, 1-8)
    sprint: jax.Array  # [4] bool
    dribble: jax.Array  # [4] bool
    history: jax.Array  # [4, 4] the last 4 actions, newest last
    bot_dir: jax.Array  # [10, 2] the scripted players' current movement direction
    focus: jax.Array  # [2] the ball's averaged position, where the bot's line shifts to
    in_play: jax.Array  # a player has had the ball since the reset
    game_mode: jax.Array
    step: jax.Array

    @property
    def offside(self) -> jax.Array:
        """``[10]`` in an offside position now (derived from the positions and the ball)."""
        return offside_flags(self.pos, self.ball)


def team_of(player):
    return jnp.where(player < 0, -1, player // 5)


def offside_flags(pos, ball):
    """``[10]``: left outfield players beyond both the ball and the second-last right
    player (the keeper counts), in the right team's half; the right team is never offside
    (it attacks the backcourt)."""
    second_last = jnp.sort(pos[5:, 0])[-2]
    line = jnp.maximum(second_last, ball[0])
    left = (jnp.arange(N_PLAYERS) >= 1) & (jnp.arange(N_PLAYERS) < 5)
    return left & (pos[:, 0] > line) & (pos[:, 0] > 0.0)


def pass_lead(distance):
    """Steps by which a pass leads its receiver ``distance`` metres away: GRF's estimate of a
    pass's duration, ``0.7 clip(0.3 + 0.05 d, 0, 1)^0.7`` seconds (AI_GetPass)."""
    return 0.7 * jnp.clip(0.3 + 0.05 * distance, 0.0, 1.0) ** 0.7 / DT


def pass_receiver(s, passer, p):
    """The left player (0-4, the keeper included) a left passer plays to, rated as GRF rates
    its candidates: the smallest ``0.8 clip(|t - m| / 70 m, 0, 1)^0.8 + angle(t - me, d) / pi``,
    ``t`` the mate led by :func:`pass_lead`, ``d`` the passer's sticky direction (his facing
    without one) and ``m`` the point ``pass_reach`` metres along it. A carrier running back
    thus plays to his own keeper, as GRF's do (the ball then ends the episode in the
    backcourt)."""
    mates = jnp.arange(0, 5)
    agent = jnp.clip(passer - 1, 0, N_AGENTS - 1)
    has_dir = s.direction[agent] > 0
    d = jnp.where(has_dir, jnp.asarray(DIRECTIONS)[s.direction[agent]], s.facing[passer])
    d = unit(d)
    rel = s.pos[mates] - s.pos[passer]
    target = s.pos[mates] + s.vel[mates] * pass_lead(norm(rel))[:, None]
    manual = s.pos[passer] + p.pass_reach * d
    distance = 0.8 * jnp.clip(norm(target - manual) / 70.0, 0.0, 1.0) ** 0.8
    cos = jnp.sum(unit(target - s.pos[passer]) * d, axis=-1)
    angle = jnp.arccos(jnp.clip(cos, -1.0, 1.0)) / jnp.pi
    return mates[jnp.argmin(jnp.where(mates == passer, jnp.inf, distance + angle))]


def at_feet(pos, facing, holder, p):
    return jnp.concatenate([pos[holder] + p.carry_offset * facing[holder], jnp.zeros(1)])


@dataclasses.dataclass(frozen=True)
class Football(MultiAgentEnv):
    """The paper's 5-vs-5 half-court offense: 4 controlled left players against the bot."""

    action_type: str = "discrete"
    name = "football"
    n_agents = N_AGENTS
    obs_dim = observation.OBS_DIM
    params_cls = FootballParams
    supported_actions = ("discrete",)
    has_action_mask = True
    obs_groups = observation.group_slices()
    eval_counts = ("goals", "shots", "passes", "tackles")  # summed per game by the evaluation

    def __post_init__(self):
        if self.action_type not in self.supported_actions:
            raise ValueError(f"{self.name}: action type {self.action_type!r} is not supported; "
                             f"valid choices: {', '.join(self.supported_actions)}")

    @property
    def action_dim(self) -> int:
        return observation.N_ACTIONS

    def sample_actions(self, key):
        return jax.random.randint(key, (N_AGENTS,), 0, observation.N_ACTIONS)

    def observe(self, state, params=None) -> jax.Array:
        """``[4, OBS_DIM]``, table B.4, in GRF's units."""
        return observation.observe(_in_grf_units(state), self.action_mask(state, params))

    # -- reset -----------------------------------------------------------------------------
    def reset(self, key, params):
        u = uniform(key, (17,))
        (lx0, lx1), (rx0, rx1) = params.left_x, params.right_x
        left = jnp.stack([lx0 + (lx1 - lx0) * u[0:4],
                          params.left_half_width * (2.0 * u[4:8] - 1.0)], axis=1)
        right = jnp.stack([rx0 + (rx1 - rx0) * u[8:12],
                           params.right_half_width * (2.0 * u[12:16] - 1.0)], axis=1)
        keepers = jnp.array([[-1.0, 0.0], [params.goal_line, 0.0]])
        pos = jnp.concatenate([keepers[:1], left, keepers[1:], right]) * GRF_SCALE
        carrier = 1 + jnp.minimum((u[16] * 4).astype(jnp.int32), 3)
        facing = jnp.zeros((N_PLAYERS, 2)).at[:5, 0].set(1.0).at[5:, 0].set(-1.0)
        # As in GRF's scenario: the ball lies loose on the carrier's spot; he gets it once
        # he moves (measured: after median 3 steps; never while he stands).
        ball = jnp.concatenate([pos[carrier], jnp.zeros(1)])
        state = FootballState(
            pos=pos, vel=jnp.zeros((N_PLAYERS, 2)), facing=facing, tired=jnp.zeros(N_PLAYERS),
            stun=jnp.zeros(N_PLAYERS, jnp.int32), ball=ball, ball_vel=jnp.zeros(3),
            owner=jnp.int32(-1), last_touch=carrier, last_team=jnp.int32(0),
            kick_timer=jnp.int32(0),
            pending=jnp.int32(0), pending_timer=jnp.int32(0),
            pass_from=jnp.int32(-1), pass_to=jnp.int32(-1), kick_distance=jnp.float32(0.0),
            pass_offside=jnp.zeros(N_PLAYERS, bool),
            direction=jnp.zeros(N_AGENTS, jnp.int32),
            sprint=jnp.zeros(N_AGENTS, bool), dribble=jnp.zeros(N_AGENTS, bool),
            history=jnp.zeros((N_AGENTS, 4), jnp.int32), bot_dir=jnp.zeros((N_PLAYERS, 2)),
            focus=ball[:2], in_play=jnp.bool_(False), game_mode=jnp.int32(NORMAL),
            step=jnp.int32(0))
        return self.observe(state, params), state

    # -- masks -----------------------------------------------------------------------------
    def action_mask(self, state, params=None) -> jax.Array:
        """``[4, 19]`` legal actions of the controlled players (module docstring)."""
        s = state
        has_ball = s.owner == jnp.arange(1, 5)
        left_has = team_of(s.owner) == 0
        free = s.stun[1:5] == 0
        can_kick = has_ball & free & (s.pending == 0)
        always = jnp.ones(N_AGENTS, bool)
        cols = [always] * 9 + [can_kick] * 4 + [
            ~s.sprint, s.direction > 0, s.sprint, ~left_has & free,
            has_ball & ~s.dribble, s.dribble]
        return jnp.stack(cols, axis=1)

    # -- step ------------------------------------------------------------------------------
    def step(self, key, state, actions, params):
        p, s = params, state
        u = uniform(key, (N_RANDOM,))
        ids = jnp.arange(N_PLAYERS)
        agents = ids[1:5]
        # an illegal action, or an integer outside 0..18, is idle
        inside = (actions >= 0) & (actions < observation.N_ACTIONS)
        legal = jnp.take_along_axis(self.action_mask(s, p), jnp.where(inside, actions, 0)[:, None],
                                    1)[:, 0] & inside
        a = jnp.where(legal, actions, IDLE).astype(jnp.int32)
        power = bot.stat(p.opponent_strength) / bot.stat(bot.PAPER_STRENGTH)

        # 1. Sticky actions of the controlled players.
        is_dir = (a >= 1) & (a <= 8)
        direction = jnp.where(is_dir, a, jnp.where(a == RELEASE_DIRECTION, 0, s.direction))
        sprint = jnp.where(a == SPRINT, True, jnp.where(a == RELEASE_SPRINT, False, s.sprint))
        dribble = jnp.where(a == DRIBBLE, True, jnp.where(a == RELEASE_DRIBBLE, False,
                                                          s.dribble))
        dribble = dribble & (s.owner == agents)

        # 2. The scripted players' intentions.
        bot_dir, bot_sprint, bot_kick, bot_target = bot.decide(s, p, u[:10], u[10])

        # 3. Kicks: a button starts the carrier's wind-up; the ball leaves kick_delay steps
        # later if he still has it.
        requested = jnp.select([a == SHORT_PASS, a == LONG_PASS, a == HIGH_PASS, a == SHOT],
                               [bot.SHORT, bot.LONG, bot.HIGH, bot.SHOT], 0)
        carrier = jnp.clip(s.owner, 0, N_PLAYERS - 1)
        request = bot_kick.at[1:5].set(requested)[carrier]
        request = jnp.where((s.owner >= 0) & (s.stun[carrier] == 0) & (s.pending == 0),
                            request, 0)
        delay = jnp.where(request == bot.HIGH, p.high_pass_delay, p.kick_delay)
        pending = jnp.where(request > 0, request, s.pending)
        timer = jnp.where(request > 0, delay, s.pending_timer) - 1
        kicked = (pending > 0) & (pending != CONTROL) & (timer <= 0) & (s.owner >= 0)
        pending = jnp.where((pending == CONTROL) & (timer <= 0), 0, pending)
        kind = jnp.where(kicked, pending, 0)
        pending = jnp.where(kicked, 0, pending)
        timer = jnp.where(kicked, 0, jnp.maximum(timer, 0))
        origin = s.ball[:2]
        receiver = jnp.where(carrier >= 5, bot_target[carrier],
                             pass_receiver(s, carrier, p))
        aim_pass = s.pos[receiver] + s.vel[receiver] * pass_lead(
            norm(s.pos[receiver] - s.pos[carrier]))
        goal = bot.right_goal(p)
        keeper_y = s.pos[bot.RIGHT_GK, 1]
        far_post = jnp.where(keeper_y >= origin[1], -0.6, 0.6) * p.goal_half_width * Y_M
        is_shot = kind == bot.SHOT
        aim = jnp.where(is_shot, goal.at[1].set(far_post), aim_pass)
        # GRF turns a shot toward the goal by at most shot_turn from the shooter's direction
        # (his sticky direction, his facing without one): a shot from out wide while
        # running straight at the goal line goes wide.
        agent = jnp.clip(carrier - 1, 0, N_AGENTS - 1)
        heading = unit(jnp.where(s.direction[agent] > 0,
                                 jnp.asarray(DIRECTIONS)[s.direction[agent]], s.facing[carrier]))
        to_aim = aim - origin
        turn = jnp.arctan2(heading[0] * to_aim[1] - heading[1] * to_aim[0], heading @ to_aim)
        shot_dir = rotate(heading, jnp.clip(turn, -p.shot_turn, p.shot_turn))
        aim = jnp.where(is_shot & (carrier >= 1) & (carrier <= 4),
                        origin + norm(to_aim) * shot_dir, aim)
        angle = jnp.where(is_shot, p.shot_error, p.pass_error) * (2.0 * u[11] - 1.0)
        aim = origin + rotate(aim - origin, angle)
        left_kick = kicked & (carrier >= 1) & (carrier <= 4)
        is_pass = kicked & ~is_shot
        ball_vel = jnp.where(kicked, kick_velocity(kind, origin, aim, p), s.ball_vel)
        owner = jnp.where(kicked, -1, s.owner)
        kick_timer = jnp.where(kicked, p.kick_cooldown, jnp.maximum(s.kick_timer - 1, 0))
        pass_from = jnp.where(is_pass, carrier, jnp.where(kicked, -1, s.pass_from))
        pass_to = jnp.where(left_kick & is_pass, receiver, jnp.where(kicked, -1, s.pass_to))
        kick_distance = jnp.where(kicked, norm(origin - goal), s.kick_distance)
        pass_offside = jnp.where(is_pass, s.offside, s.pass_offside)
        last_touch = jnp.where(kicked, carrier, s.last_touch)
        shot_from = jnp.where((left_kick & is_shot & (agents == carrier))[:, None],
                              to_grf(s.pos[1:5]), jnp.nan)

        # 4. Slides by controlled players (a one-step button).
        sliding = a == SLIDING
        slide_reach = norm(s.pos[1:5] - s.ball[:2]) < p.slide_radius
        right_has = team_of(owner) == 1
        slide_hit = sliding & slide_reach & (right_has | (owner < 0)) & (
            u[12:16] < jnp.where(owner < 0, 1.0, p.slide_success))
        slider = jnp.argmax(slide_hit)
        slide_won = slide_hit.any()
        slide_tackle = slide_won & right_has
        stun = jnp.maximum(s.stun - 1, 0)
        stun = stun.at[1:5].set(jnp.where(sliding & ~slide_hit, p.slide_stun, stun[1:5]))
        tackled = jnp.where(slide_tackle, owner, -1)
        owner = jnp.where(slide_won, 1 + slider, owner)

        # 5. Movement. GRF's "magnet": the left player nearest a loose ball runs to it,
        # whatever his action says.
        want = bot_dir.at[1:5].set(jnp.asarray(DIRECTIONS)[direction])
        # The magnet's player is the one who can meet the ball first (GRF's designated
        # possession player); one already within control_radius is not steered (GRF's idle
        # carrier with the ball at his feet never moves to it, measured).
        eligible = (stun[1:5] == 0) & ~((agents == last_touch) & (kick_timer > 0))
        meet, meet_steps = interception_point(s.ball[:2], s.ball_vel[:2], s.pos[1:5],
                                              jnp.where(sprint, p.sprint_speed, p.run_speed),
                                              p)
        first = jnp.argmin(jnp.where(eligible, meet_steps, jnp.inf))
        magnet = (owner < 0) & (agents == first + 1) & eligible & (
            norm(s.pos[1:5] - s.ball[:2]) > p.control_radius)
        # Once at the meeting point he runs at the ball (GRF's receivers meet it; one who
        # stood waiting would never control it: standing players do not, measured).
        toward = jnp.where((norm(meet - s.pos[1:5]) < 1.0)[:, None], s.ball[:2] - s.pos[1:5],
                           meet - s.pos[1:5])
        want = want.at[1:5].set(jnp.where(magnet[:, None], unit(toward), want[1:5]))
        sprinting = bot_sprint.at[1:5].set(sprint)
        with_ball = ids == owner
        dribbling = jnp.zeros(N_PLAYERS, bool).at[1:5].set(dribble)
        speed = jnp.where(with_ball, jnp.where(sprinting, p.carry_sprint_speed,
                                               p.carry_run_speed),
                          jnp.where(sprinting, p.sprint_speed, p.run_speed))
        speed = jnp.where(dribbling & with_ball, p.dribble_speed, speed)
        pos, vel = move_players(s.pos, s.vel, want, speed, sprinting, stun > 0, p)
        pos = separate(pos, p.body_gap)
        tired = jnp.minimum(s.tired + p.tired_per_metre * norm(pos - s.pos), 0.99)
        facing = jnp.where((norm(vel) > 1e-3)[:, None], unit(vel), s.facing)

        # 6. The ball.
        owned = owner >= 0
        holder = jnp.clip(owner, 0, N_PLAYERS - 1)
        flown, flown_vel = ball_flight(s.ball, ball_vel, p)
        ball = jnp.where(owned, at_feet(pos, facing, holder, p), flown)
        ball_vel = jnp.where(owned, jnp.concatenate([vel[holder], jnp.zeros(1)]), flown_vel)

        # 7. Duels for a carried ball: the nearest opponent in reach may take it.
        carrier_team = team_of(owner)
        d_ball = norm(pos - ball[:2])
        opponent = (team_of(ids) != carrier_team) & (stun == 0) & owned
        # (a keeper holding the ball cannot be tackled)
        in_reach = opponent & (d_ball < p.tackle_radius) & (ids != bot.LEFT_GK) & (
            owner != bot.RIGHT_GK)
        challenger = jnp.argmin(jnp.where(in_reach, d_ball, jnp.inf))
        p_tackle = jnp.select([challenger == bot.RIGHT_GK, challenger >= 5],
                              [p.keeper_tackle * power, p.tackle_right * power], p.tackle_left)
        p_tackle = p_tackle * jnp.where(dribbling[holder], 0.5, 1.0)
        steal = in_reach.any() & (u[16] < p_tackle) & ~slide_won
        tackled = jnp.where(steal, owner, tackled)
        owner = jnp.where(steal, challenger, owner)
        tackle_by_left = (steal & (challenger >= 1) & (challenger <= 4)) | slide_tackle

        # 8. A loose ball: the nearest player to its path this step takes it, if low enough;
        # the keeper holds one he reaches with probability save_prob (else is beaten).
        loose = owner < 0
        keeper = ids == bot.RIGHT_GK
        reach = jnp.where(keeper, p.keeper_radius, p.control_radius)
        height = jnp.where(keeper, p.keeper_height, p.control_height)
        path = closest_approach(s.ball[:2], ball[:2], pos)
        can = (path < reach) & (ball[2] < height) & (stun == 0) & (ids != bot.LEFT_GK)
        can = can & ~((ids == last_touch) & (kick_timer > 0)) & loose
        # An outfield player in reach controls the ball with a per-step chance (measured on
        # GRF, per team), and only while he is moving; the keeper holds a fast ball with
        # save_prob.
        ball_speed = norm(jnp.where(kicked, ball_vel, s.ball_vel)[:2]) / DT  # incoming, m/s
        moving = norm(vel) > p.receive_min_speed * DT
        p_take = jnp.where(ids >= 5, p.receive_right, p.receive_left)
        p_take = jnp.where(ids == pass_to, p.receive_target, p_take)
        fast = ball_speed > 10.0  # a shot or a hard pass
        save = jnp.interp(kick_distance, jnp.asarray(p.save_distances),
                          jnp.asarray(p.save_prob))
        p_keeper = jnp.where(fast, jnp.minimum(save * power, 1.0), 1.0)
        p_take = jnp.where(keeper, p_keeper, jnp.where(moving, p_take, 0.0))
        # Each tries on his own; the nearest to the path of those who manage it has it.
        tries = can & (u[N_SHARED:] < p_take)
        taker = jnp.argmin(jnp.where(tries, path, jnp.inf))
        took = tries.any()
        beaten = can[bot.RIGHT_GK] & ~tries[bot.RIGHT_GK] & fast
        stun = stun.at[bot.RIGHT_GK].set(jnp.where(beaten, p.keeper_stun, stun[bot.RIGHT_GK]))
        owner = jnp.where(took, taker, owner)
        # A ball lying at a standing left player's feet: the right player containing it
        # within contain_loose takes it with loose_steal a step.
        lying = (owner < 0) & bot.at_left_feet(ball[:2], ball_vel[:2], pos, p)
        d_right = jnp.where((ids >= 6) & (stun == 0), d_ball, jnp.inf)
        steal_loose = lying & (d_right.min() < p.contain_loose + 0.5) & (u[17] < p.loose_steal)
        stealer = jnp.argmin(d_right)
        owner = jnp.where(steal_loose, stealer, owner)
        # he steps in to the ball, next to the standing player, who may win it back in a duel
        # (GRF's contested ball passes to and fro: 2.7 possession changes per 1,000 idle steps)
        step_in = ball[:2] - p.carry_offset * unit(ball[:2] - pos[stealer])
        pos = pos.at[stealer].set(jnp.where(steal_loose, step_in, pos[stealer]))
        holder = jnp.clip(owner, 0, N_PLAYERS - 1)
        ball = jnp.where(owner >= 0, at_feet(pos, facing, holder, p), ball)

        # 9. Goal, backcourt, out of bounds, offside (in GRF units).
        bx, by = to_grf(ball[:2])
        goal_scored = (bx > p.goal_line) & (jnp.abs(by) <= p.goal_half_width) & (
            ball[2] < p.goal_height) & (owner != bot.RIGHT_GK)
        backcourt = bx < 0.0
        out_side = jnp.abs(by) > p.field_half_width
        out_end = (bx > p.goal_line) & ~goal_scored
        out = (out_side | out_end) & ~goal_scored & ~backcourt
        touch_team = team_of(jnp.where(owner >= 0, owner, last_touch))
        award = 1 - touch_team
        restart_mode = jnp.where(out_side, THROW_IN, jnp.where(award == 0, CORNER, GOAL_KICK))
        received = (owner != s.owner) & (owner >= 1) & (owner <= 4) & (pass_from >= 1) & (
            pass_from <= 4) & (owner != pass_from)
        foul = received & pass_offside[jnp.clip(owner, 0, 9)]
        d_ball = norm(pos - ball[:2])
        mates_of = jnp.where(award == 0, (ids >= 1) & (ids <= 4), ids >= 6)
        d_spot = jnp.where(jnp.where(out, mates_of, ids >= 6), d_ball, jnp.inf)
        restart_to = jnp.where(out & out_end & (award == 1), bot.RIGHT_GK, jnp.argmin(d_spot))
        restart = out | foul
        owner = jnp.where(restart, restart_to, owner)
        game_mode = jnp.where(out, restart_mode, jnp.where(foul, FREE_KICK, NORMAL))
        # GRF moves players to set-piece places at a restart. At the right team's goal kicks
        # and free kicks (offside: GRF's commonest restarts here) the left team stands at
        # free_kick_left / goal_kick_left, behind the halfway line, and at a goal kick the
        # right outfielders at goal_kick_right; other restarts move nobody.
        moved_left = restart & (award == 1) & ((game_mode == GOAL_KICK) | (game_mode == FREE_KICK))
        moved_left = moved_left | (foul & (team_of(restart_to) == 1))
        moved_right = restart & (game_mode == GOAL_KICK)
        spots = lambda xy: jnp.asarray(xy, jnp.float32) * GRF_SCALE
        left_spots = jnp.where(game_mode == GOAL_KICK, spots(p.goal_kick_left),
                               spots(p.free_kick_left))
        pos = pos.at[1:5].set(jnp.where(moved_left, left_spots, pos[1:5]))
        pos = pos.at[6:10].set(jnp.where(moved_right, spots(p.goal_kick_right), pos[6:10]))
        moved = jnp.zeros(N_PLAYERS, bool).at[1:5].set(moved_left).at[6:10].set(moved_right)
        vel = jnp.where(moved[:, None], 0.0, vel)
        # A carried ball (kept, won or given at a restart) is at the carrier's feet.
        holder = jnp.clip(owner, 0, N_PLAYERS - 1)
        ball = jnp.where(owner >= 0, at_feet(pos, facing, holder, p), ball)
        ball_vel = jnp.where(owner >= 0, jnp.concatenate([vel[holder], jnp.zeros(1)]),
                             ball_vel)
        ball_vel = jnp.where(restart, 0.0, ball_vel)

        # Possession bookkeeping.
        gained = (owner >= 0) & (owner != s.owner)
        last_touch = jnp.where(owner >= 0, owner, last_touch)
        new_team = team_of(owner)
        possession_change = gained & (new_team != s.last_team)
        regained_by = jnp.where(gained & (new_team == 0) & (s.last_team == 1) & ~restart,
                                owner, -1)
        pass_done = gained & (pass_from >= 0)
        completed = pass_done & received & ~foul
        lost = pass_done & (pass_from <= 4) & (pass_from >= 1) & (new_team == 1) & ~foul
        passer = pass_from
        pass_from = jnp.where(gained, -1, pass_from)
        pass_to = jnp.where(gained, -1, pass_to)
        last_team = jnp.where(owner >= 0, new_team, s.last_team)
        offside = offside_flags(pos, ball)
        into_back = backcourt & (team_of(last_touch) == 0)
        # A wind-up ends when its kicker no longer has the ball.
        # A new carrier first controls the ball: no kick for control_delay steps.
        keep = owner == s.owner
        pending = jnp.where(gained, CONTROL, jnp.where(keep, pending, 0))
        timer = jnp.where(gained, p.control_delay, jnp.where(keep, timer, 0))

        ev = rewards.Events(
            pos=to_grf(pos[1:5]), offside=offside[1:5], was_offside=s.offside[1:5],
            shot_from=shot_from, pass_completed=completed & (agents == passer),
            pass_lost=lost & (agents == passer), pass_offside=foul & (agents == passer),
            lost_ball=(agents == tackled) & (team_of(owner) == 1),
            regained=agents == regained_by, into_backcourt=into_back & (agents == last_touch))
        individual, terms = rewards.individual(ev, p)
        team = goal_scored.astype(jnp.float32)

        history = jnp.concatenate([s.history[:, 1:], a[:, None]], axis=1)
        step = s.step + 1
        new = FootballState(
            pos=pos, vel=vel, facing=facing, tired=tired, stun=stun, ball=ball,
            ball_vel=ball_vel, owner=owner, last_touch=last_touch, last_team=last_team,
            kick_timer=jnp.where(gained, 0, kick_timer), pending=pending,
            pending_timer=timer, pass_from=pass_from, pass_to=pass_to,
            kick_distance=kick_distance,
            pass_offside=pass_offside,
            direction=direction, sprint=sprint,
            dribble=dribble & (owner == agents), history=history, bot_dir=bot_dir,
            focus=s.focus + p.focus_rate * (ball[:2] - s.focus), in_play=s.in_play | (owner >= 0),
            game_mode=game_mode, step=step)
        terminated = goal_scored | backcourt
        truncated = (step >= p.max_steps) & ~terminated
        info = {
            "goals": team,
            "shots": (left_kick & is_shot).astype(jnp.float32),
            "passes": (left_kick & is_pass).astype(jnp.float32),
            "tackles": tackle_by_left.astype(jnp.float32),
            "possession_changes": possession_change.astype(jnp.float32),
            **{f"reward/{k}": v for k, v in terms.items()},
        }
        return (self.observe(new, p), new,
                Rewards(individual=individual * p.reward_scale, team=team * p.reward_scale),
                Done(terminated=terminated, truncated=truncated), info)

def _in_grf_units(s: FootballState) -> FootballState:
    """The state as GRF's observations give it: positions and per-step directions in GRF
    units, the ball's height in metres above its resting height (0.11 m, as GRF reports)."""
    ball = jnp.concatenate([to_grf(s.ball[:2]), s.ball[2:] + BALL_RADIUS])
    ball_vel = jnp.concatenate([to_grf(s.ball_vel[:2]), s.ball_vel[2:]])
    return s.replace(pos=to_grf(s.pos), vel=to_grf(s.vel), ball=ball, ball_vel=ball_vel)


