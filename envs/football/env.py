"""Half-court 5-vs-5 football (the paper's section 5.6, appendix B.2), in pure JAX.

    env, params = envs.make("football")                 # discrete only: GRF's 19 actions
    obs, state = env.reset(key, params)                 # obs [4, 301]
    obs, state, rewards, done, info = env.step(key, state, actions, params)

The left team attacks the right goal (x = 1) with four controlled players, agents 0-3 =
CF, RM, LB, RB (players 1-4), and a scripted goalkeeper (player 0). The right team (players
5-9: goalkeeper, then CF, RM, LB, RB) is the rule-based bot of :mod:`envs.football.bot`.
Appendix B.2's task:

* start: left outfield players uniform in x [0.51, 0.65] x y [-0.42, 0.42], right outfield
  players in [0.66, 0.8] x [-0.24, 0.24], the keepers on their lines, the ball at the feet of
  a random left outfield player, who has it;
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
always; passes, the shot and dribble only to the ball carrier; sliding only while the left
team does not have the ball; sprint / release sprint, dribble / release dribble, release
direction only when they change something. An illegal action is treated as idle.

The simulation (one step = 0.1 s of game time, as GRF's 10 env steps per second):

* players accelerate by at most ``accel`` per step toward their wanted velocity: run speed,
  sprint speed, slower with the ball (``carry_factor``) and when dribbling
  (``dribble_factor``), slower the more tired (the tired factor grows while sprinting);
* a carried ball sits ``carry_offset`` in front of the carrier; a kicked ball flies and rolls
  (:mod:`.physics`): gravity, bounces, air drag, rolling friction;
* a loose ball is taken by the nearest player within ``control_radius`` while it is below
  ``control_height``; the kicker cannot touch it for ``kick_cooldown`` steps, so passes can be
  intercepted by whichever opponent reaches the ball first;
* passes go to the teammate the passer faces best (short: nearer ones preferred, long and
  high: farther ones), aimed at where he will be, with a small angular error;
* a shot is aimed at the goal's far side from the keeper with an angular error
  (``shot_error``), so its chance falls with distance and angle; the keeper, positioned
  between ball and goal, reaches balls within ``keeper_radius`` and holds a fast one with a
  probability that grows with the opponent strength, else is stunned for a few steps;
* a right defender touching the carrier (``tackle_radius``) takes the ball with a per-step
  probability (``tackle_min`` .. ``tackle_max`` with strength, halved against a dribbler); a
  left player does with ``tackle_left``; a slide reaches ``slide_radius`` and succeeds with
  ``slide_success``, and a missed slide stuns the slider for ``slide_stun`` steps;
* out of bounds: the ball over a side line or the goal line (not in the goal) goes to the
  nearest player of the other team than the last to touch it (a throw-in, corner or goal
  kick, shown in the game-mode one-hot for that step); play restarts at once;
* offside: a left outfield player is offside when beyond both the ball and the second-last
  right player; receiving a pass played while he was offside is a foul, and the right team
  gets the ball (a free kick).

Where this differs from GRF (besides being a 2-D point-mass model):

* no animations, body contact, fouls other than offside, cards, fatigue over a full match,
  ball spin or headers; restarts are immediate; "game mode" is normal except on the step
  of a restart;
* passes pick their receiver by facing and distance, not by GRF's engine heuristics;
  shot success comes from the angular error and the keeper model, not from GRF's ball
  physics against a 3-D goalkeeper animation;
* the opponent is :mod:`.bot`, not GRF's C++ AI; ``opponent_strength`` (0.05 as the paper's
  difficulty) plays the role of GRF's difficulty but is not calibrated to it;
* the left goalkeeper is idle at his goal (the half court's play ends before reaching him);
* the constants are GRF-like magnitudes, to be calibrated against the real engine
  (``docs/football-engine-measurements.md``); each is a field of :class:`FootballParams`;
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
from envs.football.physics import DIRECTIONS, ball_flight, kick_velocity, move_players, norm, unit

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
N_RANDOM = 24  # uniform draws per step


@struct.dataclass
class FootballParams:
    max_steps: int = 3000
    opponent_strength: float = 0.05  # the bot's strength in [0, 1] (the paper's difficulty)
    reward_scale: float = 5.0
    # --- start areas (appendix B.2) ---
    left_x: tuple = (0.51, 0.65)
    right_x: tuple = (0.66, 0.8)
    left_half_width: float = 0.42
    right_half_width: float = 0.24
    # --- pitch ---
    field_half_width: float = 0.42
    goal_half_width: float = 0.044
    goal_height: float = 0.1
    player_x_limit: float = 1.05
    player_y_limit: float = 0.47
    # --- players (units per step) ---
    run_speed: float = 0.010
    sprint_speed: float = 0.015
    accel: float = 0.003
    carry_factor: float = 0.9
    dribble_factor: float = 0.7
    tired_gain: float = 0.002
    tired_recover: float = 0.0005
    tired_slowdown: float = 0.3
    stun_damping: float = 0.7
    # --- ball ---
    carry_offset: float = 0.006
    gravity: float = 0.0098  # ball units per step^2
    bounce: float = 0.5
    min_bounce: float = 0.005
    air_drag: float = 0.99
    ground_friction: float = 0.94
    pass_reach: float = 0.7
    short_pass_min: float = 0.02
    short_pass_max: float = 0.05
    long_pass_speed: float = 0.045
    long_pass_loft: float = 0.5
    high_pass_speed: float = 0.035
    shot_speed: float = 0.08
    shot_vz: float = 0.01
    pass_error: float = 0.05  # radians (uniform half-width)
    shot_error: float = 0.12  # radians (uniform half-width) per unit of distance, plus 0.02
    control_radius: float = 0.015
    control_height: float = 0.03
    kick_cooldown: int = 3
    # --- duels ---
    tackle_radius: float = 0.012
    tackle_left: float = 0.2
    tackle_min: float = 0.05
    tackle_max: float = 0.4
    slide_radius: float = 0.03
    slide_success: float = 0.5
    slide_stun: int = 8
    # --- keeper and bot (bot.py) ---
    keeper_radius: float = 0.03
    keeper_height: float = 0.08
    keeper_out: float = 0.06
    save_min: float = 0.3
    save_max: float = 0.9
    fast_ball: float = 0.04
    keeper_stun: int = 5
    react_min: float = 0.5
    mark_distance: float = 0.04
    press_radius: float = 0.05
    bot_pass_prob: float = 0.2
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
    pass_from: jax.Array  # player whose pass is travelling, -1 if none
    pass_offside: jax.Array  # [10] offside when that pass was played
    offside: jax.Array  # [10] in an offside position now
    direction: jax.Array  # [4] the controlled players' sticky direction (0 = none, 1-8)
    sprint: jax.Array  # [4] bool
    dribble: jax.Array  # [4] bool
    history: jax.Array  # [4, 4] the last 4 actions, newest last
    bot_dir: jax.Array  # [10, 2] the scripted players' current movement direction
    game_mode: jax.Array
    step: jax.Array


def team_of(player):
    return jnp.where(player < 0, -1, player // 5)


def offside_flags(pos, ball):
    """``[10]``: left outfield players beyond both the ball and the second-last right
    player (the keeper counts); the right team is never offside (it attacks the backcourt)."""
    second_last = jnp.sort(pos[5:, 0])[-2]
    line = jnp.maximum(second_last, ball[0])
    left = (jnp.arange(N_PLAYERS) >= 1) & (jnp.arange(N_PLAYERS) < 5)
    return left & (pos[:, 0] > line) & (pos[:, 0] > 0.0)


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

    # -- reset -----------------------------------------------------------------------------
    def reset(self, key, params):
        u = uniform(key, (17,))
        (lx0, lx1), (rx0, rx1) = params.left_x, params.right_x
        left = jnp.stack([lx0 + (lx1 - lx0) * u[0:4],
                          params.left_half_width * (2.0 * u[4:8] - 1.0)], axis=1)
        right = jnp.stack([rx0 + (rx1 - rx0) * u[8:12],
                           params.right_half_width * (2.0 * u[12:16] - 1.0)], axis=1)
        pos = jnp.concatenate([jnp.array([[-1.0, 0.0]]), left, jnp.array([[1.0, 0.0]]), right])
        owner = 1 + jnp.minimum((u[16] * 4).astype(jnp.int32), 3)
        facing = jnp.zeros((N_PLAYERS, 2)).at[:5, 0].set(1.0).at[5:, 0].set(-1.0)
        ball = jnp.concatenate([pos[owner] + params.carry_offset * facing[owner], jnp.zeros(1)])
        state = FootballState(
            pos=pos, vel=jnp.zeros((N_PLAYERS, 2)), facing=facing, tired=jnp.zeros(N_PLAYERS),
            stun=jnp.zeros(N_PLAYERS, jnp.int32), ball=ball, ball_vel=jnp.zeros(3),
            owner=owner, last_touch=owner, last_team=jnp.int32(0), kick_timer=jnp.int32(0),
            pass_from=jnp.int32(-1), pass_offside=jnp.zeros(N_PLAYERS, bool),
            offside=offside_flags(pos, ball), direction=jnp.zeros(N_AGENTS, jnp.int32),
            sprint=jnp.zeros(N_AGENTS, bool), dribble=jnp.zeros(N_AGENTS, bool),
            history=jnp.zeros((N_AGENTS, 4), jnp.int32), bot_dir=jnp.zeros((N_PLAYERS, 2)),
            game_mode=jnp.int32(NORMAL), step=jnp.int32(0))
        return observation.observe(state, self.action_mask(state, params)), state

    # -- masks -----------------------------------------------------------------------------
    def action_mask(self, state, params=None) -> jax.Array:
        """``[4, 19]`` legal actions of the controlled players (module docstring)."""
        s = state
        has_ball = s.owner == jnp.arange(1, 5)
        left_has = team_of(s.owner) == 0
        free = s.stun[1:5] == 0
        always = jnp.ones(N_AGENTS, bool)
        cols = [always] * 9 + [has_ball & free] * 4 + [
            ~s.sprint, s.direction > 0, s.sprint, ~left_has & free,
            has_ball & ~s.dribble, s.dribble]
        return jnp.stack(cols, axis=1)

    # -- step ------------------------------------------------------------------------------
    def step(self, key, state, actions, params):
        p, s = params, state
        u = uniform(key, (N_RANDOM,))
        ids = jnp.arange(N_PLAYERS)
        legal = jnp.take_along_axis(self.action_mask(s, p), actions[:, None], 1)[:, 0]
        a = jnp.where(legal, actions, IDLE).astype(jnp.int32)
        strength = p.opponent_strength

        # 1. Sticky actions of the controlled players.
        is_dir = (a >= 1) & (a <= 8)
        direction = jnp.where(is_dir, a, jnp.where(a == RELEASE_DIRECTION, 0, s.direction))
        sprint = jnp.where(a == SPRINT, True, jnp.where(a == RELEASE_SPRINT, False, s.sprint))
        dribble = jnp.where(a == DRIBBLE, True, jnp.where(a == RELEASE_DRIBBLE, False,
                                                          s.dribble))
        dribble = dribble & (s.owner == jnp.arange(1, 5))

        # 2. The scripted players' intentions.
        bot_dir, bot_sprint, bot_kick, bot_target = bot.decide(s, p, u[:10], u[10], u[11])

        # 3. A kick by the carrier.
        kind_of_action = jnp.select([a == SHORT_PASS, a == LONG_PASS, a == HIGH_PASS, a == SHOT],
                                    [bot.SHORT, bot.LONG, bot.HIGH, bot.SHOT], 0)
        kinds = bot_kick.at[1:5].set(kind_of_action)
        carrier = jnp.clip(s.owner, 0, N_PLAYERS - 1)
        kind = jnp.where((s.owner >= 0) & (s.stun[carrier] == 0), kinds[carrier], 0)
        kicked = kind > 0
        origin = s.ball[:2]
        receiver = jnp.where(carrier >= 5, bot_target[carrier],
                             self._pass_receiver(s, carrier, kind))
        lead = jnp.clip(norm(s.pos[receiver] - origin) / 0.03, 0.0, 15.0)
        aim_pass = s.pos[receiver] + s.vel[receiver] * lead
        keeper_y = s.pos[bot.RIGHT_GK, 1]
        aim_shot = jnp.array([1.0, jnp.where(keeper_y >= origin[1], -0.7, 0.7)
                              * p.goal_half_width])
        is_shot = kind == bot.SHOT
        aim = jnp.where(is_shot, aim_shot, aim_pass)
        dist_goal = norm(bot.RIGHT_GOAL - origin)
        spread = jnp.where(is_shot, p.shot_error * dist_goal + 0.02, p.pass_error)
        angle = spread * (2.0 * u[12] - 1.0)
        rel = aim - origin
        c, sn = jnp.cos(angle), jnp.sin(angle)
        aim = origin + jnp.stack([c * rel[0] - sn * rel[1], sn * rel[0] + c * rel[1]])
        kick_vel = kick_velocity(kind, origin, aim, p)
        left_kick = kicked & (carrier >= 1) & (carrier <= 4)
        is_pass = kicked & ~is_shot
        ball_vel = jnp.where(kicked, kick_vel, s.ball_vel)
        owner = jnp.where(kicked, -1, s.owner)
        kick_timer = jnp.where(kicked, p.kick_cooldown, jnp.maximum(s.kick_timer - 1, 0))
        pass_from = jnp.where(is_pass, carrier, jnp.where(kicked, -1, s.pass_from))
        pass_offside = jnp.where(is_pass, s.offside, s.pass_offside)
        last_touch = jnp.where(kicked, carrier, s.last_touch)
        shot_from = jnp.where((left_kick & is_shot & (ids[1:5] == carrier))[:, None],
                              origin, jnp.nan)

        # 4. Slides by controlled players.
        sliding = (a == SLIDING)
        slide_reach = norm(s.pos[1:5] - s.ball[:2]) < p.slide_radius
        right_has = team_of(owner) == 1
        slide_hit = sliding & slide_reach & (right_has | (owner < 0)) & (
            u[13:17] < jnp.where(owner < 0, 1.0, p.slide_success))
        slider = jnp.argmax(slide_hit)
        slide_won = slide_hit.any()
        slide_tackle = slide_won & right_has
        stun = jnp.maximum(s.stun - 1, 0)
        stun = stun.at[1:5].set(jnp.where(sliding & ~slide_hit, p.slide_stun, stun[1:5]))
        tackled = jnp.where(slide_tackle, owner, -1)
        owner = jnp.where(slide_won, 1 + slider, owner)

        # 5. Movement.
        tired = s.tired
        want = bot_dir.at[1:5].set(jnp.asarray(DIRECTIONS)[direction])
        sprinting = bot_sprint.at[1:5].set(sprint)
        moving = norm(want) > 0
        speed = jnp.where(sprinting, p.sprint_speed, p.run_speed) * (
            1.0 - p.tired_slowdown * tired)
        with_ball = ids == owner
        speed = speed * jnp.where(with_ball, p.carry_factor, 1.0)
        dribbling = jnp.zeros(N_PLAYERS, bool).at[1:5].set(dribble)
        speed = speed * jnp.where(dribbling & with_ball, p.dribble_factor, 1.0)
        tired = jnp.clip(tired + jnp.where(sprinting & moving, p.tired_gain, -p.tired_recover),
                         0.0, 1.0)
        pos, vel = move_players(s.pos, s.vel, want, speed, stun > 0, p)
        facing = jnp.where((norm(vel) > 1e-4)[:, None], unit(vel), s.facing)

        # 6. The ball.
        owned = owner >= 0
        holder = jnp.clip(owner, 0, N_PLAYERS - 1)
        flown, flown_vel = ball_flight(s.ball, ball_vel, p)
        carried = jnp.concatenate([pos[holder] + p.carry_offset * facing[holder], jnp.zeros(1)])
        ball = jnp.where(owned & ~kicked, carried, flown)
        ball_vel = jnp.where(owned & ~kicked, jnp.concatenate([vel[holder], jnp.zeros(1)]),
                             flown_vel)

        # 7. Duels for a carried ball: the nearest opponent in reach may take it.
        carrier_team = team_of(owner)
        d_ball = norm(pos - ball[:2])
        opponent = (team_of(ids) != carrier_team) & (stun == 0) & owned & ~kicked
        opponent = opponent & (ids != bot.LEFT_GK)
        in_reach = opponent & (d_ball < p.tackle_radius)
        challenger = jnp.argmin(jnp.where(in_reach, d_ball, jnp.inf))
        carrier_dribbles = dribbling[holder]
        p_tackle = jnp.where(challenger >= 5, p.tackle_min + strength * (
            p.tackle_max - p.tackle_min), p.tackle_left)
        p_tackle = p_tackle * jnp.where(carrier_dribbles, 0.5, 1.0)
        steal = in_reach.any() & (u[17] < p_tackle) & ~slide_won
        tackled = jnp.where(steal, owner, tackled)
        owner = jnp.where(steal, challenger, owner)
        tackle_by_left = (steal & (challenger >= 1) & (challenger <= 4)) | slide_tackle

        # 8. A loose ball: the nearest player in reach takes it (a fast one may beat the keeper).
        loose = owner < 0
        keeper = ids == bot.RIGHT_GK
        reach = jnp.where(keeper, p.keeper_radius, p.control_radius)
        height = jnp.where(keeper, p.keeper_height, p.control_height)
        can = (d_ball < reach) & (ball[2] < height) & (stun == 0) & (ids != bot.LEFT_GK)
        can = can & ~((ids == last_touch) & (kick_timer > 0)) & loose
        taker = jnp.argmin(jnp.where(can, d_ball, jnp.inf))
        fast = norm(ball_vel[:2]) > p.fast_ball
        p_hold = jnp.where(fast & (taker == bot.RIGHT_GK),
                           p.save_min + strength * (p.save_max - p.save_min), 1.0)
        took = can.any() & (u[18] < p_hold)
        fumbled = can.any() & ~took & (taker == bot.RIGHT_GK)
        stun = stun.at[bot.RIGHT_GK].set(jnp.where(fumbled, p.keeper_stun, stun[bot.RIGHT_GK]))
        owner = jnp.where(took, taker, owner)

        # 9. Goal, backcourt, out of bounds, offside.
        goal = (ball[0] > 1.0) & (jnp.abs(ball[1]) <= p.goal_half_width) & (
            ball[2] < p.goal_height)
        backcourt = ball[0] < 0.0
        out_side = jnp.abs(ball[1]) > p.field_half_width
        out_end = (ball[0] > 1.0) & ~goal
        out = (out_side | out_end) & ~goal & ~backcourt
        touch_team = team_of(jnp.where(owner >= 0, owner, last_touch))
        award = 1 - touch_team
        restart_mode = jnp.where(out_side, THROW_IN, jnp.where(award == 0, CORNER, GOAL_KICK))
        new_owner = owner != s.owner
        received = new_owner & (owner >= 1) & (owner <= 4) & (pass_from >= 1) & (
            pass_from <= 4) & (owner != pass_from)
        foul = received & pass_offside[jnp.clip(owner, 0, 9)]
        mates_of = jnp.where(award == 0, (ids >= 1) & (ids <= 4), ids >= 6)
        d_spot = jnp.where(jnp.where(out, mates_of, ids >= 6), d_ball, jnp.inf)
        restart_to = jnp.where(out & out_end & (award == 1), bot.RIGHT_GK, jnp.argmin(d_spot))
        restart = out | foul
        owner = jnp.where(restart, restart_to, owner)
        game_mode = jnp.where(out, restart_mode, jnp.where(foul, FREE_KICK, NORMAL))
        # A carried ball (kept, won or given at a restart) is at the carrier's feet.
        holder = jnp.clip(owner, 0, N_PLAYERS - 1)
        spot = jnp.concatenate([pos[holder] + p.carry_offset * facing[holder], jnp.zeros(1)])
        ball = jnp.where(owner >= 0, spot, ball)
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
        last_team = jnp.where(owner >= 0, new_team, s.last_team)
        offside = offside_flags(pos, ball)
        into_back = backcourt & (team_of(last_touch) == 0)

        agents = ids[1:5]
        ev = rewards.Events(
            pos=pos[1:5], offside=offside[1:5], was_offside=s.offside[1:5], shot_from=shot_from,
            pass_completed=completed & (agents == passer),
            pass_lost=lost & (agents == passer), pass_offside=foul & (agents == passer),
            lost_ball=(agents == tackled) & (team_of(owner) == 1),
            regained=agents == regained_by, into_backcourt=into_back & (agents == last_touch))
        individual, terms = rewards.individual(ev, p)
        team = goal.astype(jnp.float32)

        history = jnp.concatenate([s.history[:, 1:], a[:, None]], axis=1)
        step = s.step + 1
        new = FootballState(
            pos=pos, vel=vel, facing=facing, tired=tired, stun=stun, ball=ball,
            ball_vel=ball_vel, owner=owner, last_touch=last_touch, last_team=last_team,
            kick_timer=jnp.where(gained, 0, kick_timer), pass_from=pass_from,
            pass_offside=pass_offside, offside=offside, direction=direction, sprint=sprint,
            dribble=dribble & (owner == agents), history=history, bot_dir=bot_dir,
            game_mode=game_mode, step=step)
        terminated = goal | backcourt
        truncated = (step >= p.max_steps) & ~terminated
        info = {
            "goals": team,
            "shots": (left_kick & is_shot).astype(jnp.float32),
            "passes": (left_kick & is_pass).astype(jnp.float32),
            "tackles": tackle_by_left.astype(jnp.float32),
            "possession_changes": possession_change.astype(jnp.float32),
            **{f"reward/{k}": v for k, v in terms.items()},
        }
        obs = observation.observe(new, self.action_mask(new, p))
        return (obs, new, Rewards(individual=individual * p.reward_scale,
                                  team=team * p.reward_scale),
                Done(terminated=terminated, truncated=truncated), info)

    def _pass_receiver(self, s, passer, kind):
        """The left teammate (players 1-4) a left passer aims at: the best facing one, short
        passes preferring near mates and long or high passes far ones."""
        mates = jnp.arange(1, 5)
        rel = s.pos[mates] - s.pos[passer]
        d = norm(rel)
        facing = jnp.sum(unit(rel) * s.facing[passer], axis=-1)
        score = facing + jnp.where(kind == bot.SHORT, -2.0 * d, 0.5 * d)
        score = jnp.where(mates == passer, -jnp.inf, score)
        return mates[jnp.argmax(score)]

