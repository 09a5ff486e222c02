"""Measure, from GRF's real engine (gfootball 2.10.2), the physical constants that the pure-JAX
half-court env (envs/football.py) needs. TEST/REFERENCE tool; run with the GRF venv's python:

    nice -n 10 /work/grf-venv/bin/python tools/gfootball/measure.py [--episodes 50] [--seed 0]

Its printout is what docs/football-engine-measurements.md reports. Two kinds of runs:

* probes: tiny scenarios registered in-process (modules injected as ``gfootball.scenarios.<name>``
  into ``sys.modules``, nothing written to disk), one controlled player doing one thing (run,
  sprint, turn, dribble, pass, shoot) on an otherwise empty half;
* rollouts of the paper's scenario (``irat_halfcourt``, 4 controlled players, backcourt end) under
  uniform random actions and the scripted policy of tests/grf_reference.py.

Units: GRF observation units (x: 1 unit = 54.4 m, y: 1 unit = 83.6 m, z in metres) per env step.
"""

from __future__ import annotations

import argparse
import os
import random
import sys
import time
import types
import warnings

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tests"))
import grf_reference as ref  # noqa: E402

X_M, Y_M = 54.4, 83.6  # metres per observation unit (defines.hpp X/Y_FIELD_SCALE)
PX, PY = 55.0 / 54.4, 2.36 * 36.0 / 83.6  # AddPlayer -> observation scale (see irat_halfcourt)
IDLE, LEFT, TOP, RIGHT, BOTTOM = 0, 1, 3, 5, 7
LONG_PASS, HIGH_PASS, SHORT_PASS, SHOT, SPRINT, RELEASE_DIR = 9, 10, 11, 12, 13, 14
DRIBBLE = 17
np.set_printoptions(precision=4, suppress=True, linewidth=120)


# ----------------------------------------------------------------------------- probe scenarios
def register_probe(name, left, right=(), ball=(0.0, 0.0), offsides=False):
    """Registers scenario ``name``: ``left``/``right`` = [(x, y, role_name)] field players in
    the LEFT-team frame (observation-like units before the engine's x*1.011, y*1.016 scale);
    each team also gets its goalie in its own goal (the left one not controllable)."""

    def build_scenario(builder):
        import gfootball.scenarios as S

        cfg = builder.config()
        cfg.game_duration = 400
        cfg.deterministic = False
        cfg.offsides = offsides
        cfg.right_team_difficulty = 0.05
        cfg.end_episode_on_score = True
        builder.SetBallPosition(*ball)
        builder.SetTeam(S.Team.e_Left)
        builder.AddPlayer(-1.0, 0.0, S.e_PlayerRole_GK, controllable=False)
        for x, y, role in left:
            builder.AddPlayer(x, y, getattr(S, "e_PlayerRole_" + role))
        builder.SetTeam(S.Team.e_Right)
        builder.AddPlayer(-1.0, 0.0, S.e_PlayerRole_GK)
        for x, y, role in right:
            builder.AddPlayer(-x, -y, getattr(S, "e_PlayerRole_" + role))

    mod = types.ModuleType("gfootball.scenarios." + name)
    mod.build_scenario = build_scenario
    sys.modules["gfootball.scenarios." + name] = mod
    return name


def probe_env(name):
    import gfootball.env as football_env

    n = len(PROBES[name]["left"])
    return football_env.create_environment(
        env_name=name, representation="raw", rewards="scoring",
        number_of_left_players_agent_controls=n, render=False)


PROBES = {}


def probe(name, left, right=(), ball=None, **kw):
    """A probe: ball at the first left player's feet unless ``ball`` is given."""
    if ball is None:
        ball = (left[0][0] * PX, left[0][1] * PY)
    PROBES[name] = dict(left=left, right=right)
    return register_probe(name, left, right, ball, **kw)


def run(name, schedule, n_steps, seed=0):
    """Runs probe ``name``; ``schedule(t, obs) -> action list``. Returns the list of raw
    observations o_0..o_T (shared part, agent 0's copy) plus the per-agent sticky flags."""
    random.seed(seed)
    env = probe_env(name)
    obs = env.reset()
    out = [obs[0]]
    for t in range(n_steps):
        obs, _, done, _ = env.step(schedule(t, obs))
        out.append(obs[0])
        if done:
            break
    env.close()
    return out


def arr(obs_list, key):
    return np.stack([np.asarray(o[key]) for o in obs_list])


def metres(d):
    """(.., 2) displacement in observation units -> metres."""
    d = np.asarray(d)
    return np.hypot(d[..., 0] * X_M, d[..., 1] * Y_M)


# ----------------------------------------------------------------------------------- sections
def section(title):
    print("\n== " + title)


def step_duration():
    section("1. env step duration")
    name = probe("p_time", [(-0.5, 0.0, "CF")], ball=(0.0, 0.3))
    obs = run(name, lambda t, o: [IDLE], 20)
    sl = arr(obs, "steps_left")
    print(f"steps_left per step: {np.unique(-np.diff(sl))} (game_duration 3000 -> 3001 at reset)")
    print("physics: physics_steps_per_frame = 10 engine frames of 10 ms per env step (config.py,"
          " game_env.cpp); consistent with section 2: a plain run tops out at 0.00919 x-u/step ="
          " 0.500 m/step, the engine's walkVelocity 5.0 m/s (gamedefines.hpp) over 0.1 s")


HOLDER_XY = (-0.8, 0.35)


def holder_probe(name, runner_xy):
    """Agent 0 = the runner at ``runner_xy``; agent 1 = a team-mate who takes the ball at his
    feet (one step right, then release direction) and then stands still with it. With the ball
    in his own team's possession the runner is never the engine's 'designated possession
    player', so its movement is purely manual (no ball magnet: playercontroller.cpp
    _MovementCommand)."""
    return probe(name, [(*runner_xy, "CF"), (*HOLDER_XY, "RM")],
                 ball=(HOLDER_XY[0] * PX, HOLDER_XY[1] * PY))


T0 = 3  # first step of the runner's schedule in a holder probe


def holder_run(name, runner, n):
    """Runs a holder probe; ``runner(t)`` gives the runner's action from step T0 on (t from 0)."""
    def sched(t, o):
        h = RIGHT if t == 0 else RELEASE_DIR if t == 1 else IDLE
        return [IDLE if t < T0 else runner(t - T0), h]
    return run(name, sched, n + T0)[T0:]


def speed_profile(name, first, action, n=40, player=1):
    """Runner (left player 1) sends ``first`` once and then ``action``: positions, per-step
    displacement, reported direction and tired factor from that first step on."""
    obs = holder_run(name, lambda t: first if t == 0 else action, n)
    pos = arr(obs, "left_team")[:, player]
    vel = np.diff(pos, axis=0)
    rep = arr(obs, "left_team_direction")[1:, player]
    tired = arr(obs, "left_team_tired_factor")[:, player]
    return pos, vel, rep, tired, obs


def summarise_run(label, vel, start=1):
    v = vel[start:]
    m = metres(v)
    top_m = np.median(m[-10:])
    top_x, top_y = np.median(np.abs(v[-10:, 0])), np.median(np.abs(v[-10:, 1]))
    reach = int(np.argmax(m >= 0.9 * top_m)) + 1
    reach99 = int(np.argmax(m >= 0.99 * top_m)) + 1
    print(f"{label:32s} top {top_x:.5f} x-u, {top_y:.5f} y-u /step = {top_m * 10:.2f} m/s;"
          f" 90%/99% of top after {reach}/{reach99} steps; m/s by step:"
          f" {np.round(m[:10] * 10, 1)}")
    return top_m


def player_motion():
    section("2. player motion (runner without the ball; a team-mate holds it far away)")
    name = holder_probe("p_run", (-0.6, 0.0))
    out = {}
    for label, first, act in [("run right (5)", RIGHT, RIGHT),
                              ("sprint right (13, then 5)", SPRINT, RIGHT),
                              ("run bottom (7)", BOTTOM, BOTTOM),
                              ("sprint bottom (13, then 7)", SPRINT, BOTTOM),
                              ("sprint top (13, then 3)", SPRINT, TOP),
                              ("sprint bottom_right (13, then 6)", SPRINT, 6)]:
        pos, vel, rep, tired, _ = speed_profile(name, first, act)
        summarise_run(label, vel, start=1 if first != act else 0)
        out[label] = (vel, rep, tired)
    vel, rep, tired = out["sprint right (13, then 5)"]
    print(f"   left_team_direction vs the step's position difference: max |diff|"
          f" {np.abs(rep[5:] - vel[5:]).max():.5f} units (direction = displacement per step;"
          f" positions are 5-frame averages so it leads by ~0.02 s)")
    print(f"   sign of y: bottom (7) mean dy {out['run bottom (7)'][0][5:, 1].mean():+.5f},"
          f" top (3) mean dy {out['sprint top (13, then 3)'][0][5:, 1].mean():+.5f}"
          " (top = -y, as bot.py maps it)")
    d = out["sprint bottom_right (13, then 6)"][0][-10:]
    print(f"   diagonal: |dx|/|dy| = {np.median(np.abs(d[:, 0] / d[:, 1])):.3f} (isotropic in"
          f" metres would be {Y_M / X_M:.3f})")
    for label, stop in (("release_direction (14)", RELEASE_DIR), ("idle (0)", IDLE),
                        ("release_sprint (15)", 15), ("reverse: left (1)", LEFT)):
        obs = holder_run(name, lambda t, s=stop: SPRINT if t == 0 else RIGHT if t < 30 else s,
                         45)
        v = metres(np.diff(arr(obs, "left_team")[:, 1], axis=0)) * 10
        print(f"after 30 steps of sprint right, {label:22s}: m/s {np.round(v[29:43], 2)}")
    return out["sprint right (13, then 5)"][2], out["run right (5)"][2]


def magnet():
    section("2b. ball magnet (use_magnet=True, the default): lone player, loose ball 0.5 x-u"
            " right and 0.35 y-u down of him")
    name = probe("p_magnet", [(-0.5, 0.0, "CF")], ball=(0.0, 0.35))
    for label, act in (("idle (0)", IDLE), ("right (5)", RIGHT), ("left (1)", LEFT),
                       ("top (3)", TOP)):
        obs = run(name, lambda t, o, a=act: [a], 15)
        pos, ball = arr(obs, "left_team")[:, 1], arr(obs, "ball")[0, :2]
        d = pos[-1] - pos[0]
        ang = np.degrees(np.arctan2(d[1] * Y_M, d[0] * X_M))
        to_ball = np.degrees(np.arctan2((ball - pos[0])[1] * Y_M, (ball - pos[0])[0] * X_M))
        print(f"{label:10s}: moved {metres(d):5.1f} m in 15 steps at heading {ang:+6.1f} deg"
              f" (ball at {to_ball:+.1f} deg)")
    print("   -> with the ball loose and this player the one the engine expects to reach it first"
          " (its 'designated possession player'), the agent's direction is overridden by the way"
          " to the ball (playercontroller.cpp _MovementCommand, autoBias 1); with the ball in his"
          " own team's possession (the holder probes) the input is followed exactly")


def boundaries_and_fatigue():
    section("2c. pitch limits for players, and speed vs tiredness")
    name = holder_probe("p_bound", (0.5, 0.0))
    for label, act in (("top (3)", TOP), ("bottom (7)", BOTTOM), ("right (5)", RIGHT)):
        obs = holder_run(name, lambda t, a=act: SPRINT if t == 0 else a, 90)
        pos = arr(obs, "left_team")[:, 1]
        print(f"sprint {label:10s} for 90 steps from (0.5, 0): ends at {pos[-1]}, extreme"
              f" x {pos[:, 0].max():.3f}, y {pos[:, 1].min():+.3f} / {pos[:, 1].max():+.3f}")
    name = holder_probe("p_zigzag", (-0.6, -0.3))
    legs = 8

    def zig(t):
        return SPRINT if t == 0 else RIGHT if (t // 45) % 2 == 0 else LEFT
    obs = holder_run(name, zig, 45 * legs)
    pos = arr(obs, "left_team")[:, 1]
    tired = arr(obs, "left_team_tired_factor")[:, 1]
    sp = metres(np.diff(pos, axis=0)) * 10
    tops = [np.median(sp[45 * k + 30: 45 * k + 44]) for k in range(legs)]
    print(f"zig-zag sprint, 45-step legs: top speed per leg m/s {np.round(tops, 2)} at tired"
          f" {np.round(tired[[45 * k + 44 for k in range(legs)]], 3)}")


def turning():
    section("3. turning (sprint right for 30 steps, then a new direction, still sprinting)")
    name = holder_probe("p_turn", (-0.6, 0.0))
    for label, new in [("reverse: left (1)", LEFT), ("90 deg: bottom (7)", BOTTOM),
                       ("45 deg: bottom_right (6)", 6)]:
        obs = holder_run(name, lambda t, a=new: SPRINT if t == 0 else RIGHT if t < 30 else a,
                         60)
        v = np.diff(arr(obs, "left_team")[:, 1], axis=0)[29:]
        vm = np.stack([v[:, 0] * X_M, v[:, 1] * Y_M], -1)  # metres / step, obs signs
        target = np.array({LEFT: (-1, 0), BOTTOM: (0, 1), 6: (1, 1)}[new], float)
        target /= np.linalg.norm(target)
        sp = np.hypot(vm[:, 0], vm[:, 1])
        cos = (vm @ target) / np.maximum(sp, 1e-9)
        ok = cos > np.cos(np.radians(15))
        aligned = int(np.argmax(ok)) + 1 if ok.any() else -1
        fast = ok & (sp >= 0.9 * sp[-5:].mean())
        full = int(np.argmax(fast)) + 1 if fast.any() else -1
        ang = np.degrees(np.arctan2(vm[:, 1], vm[:, 0]))
        print(f"{label:26s} heading within 15 deg after {aligned} steps, and at 90% speed after"
              f" {full}; speed m/s {np.round(sp[:12] * 10, 1)}; heading deg {np.round(ang[:12])}")


def with_ball():
    section("4. running with the ball (carrier starts with the ball at his feet)")
    name = probe("p_carry", [(-0.5, 0.0, "CF")])
    for label, sched in [
        ("run right with ball (5)", lambda t, o: [RIGHT]),
        ("sprint right with ball", lambda t, o: [RIGHT] if t == 0 else [SPRINT] if t == 1
         else [RIGHT]),
        ("dribble (17) + right", lambda t, o: [RIGHT] if t == 0 else [DRIBBLE] if t == 1
         else [RIGHT]),
        ("dribble (17) + sprint + right", lambda t, o: [RIGHT] if t == 0 else [DRIBBLE]
         if t == 1 else [SPRINT] if t == 2 else [RIGHT]),
    ]:
        obs = run(name, sched, 50)
        pos = arr(obs, "left_team")[:, 1]
        own = arr(obs, "ball_owned_team")
        ball = arr(obs, "ball")
        vel = np.diff(pos, axis=0)
        first = int(np.argmax(own == 0))
        kept = bool((own[first:] == 0).all())
        gap = metres(ball[first:, :2] - pos[first:])
        summarise_run(label, vel, start=2)
        print(f"   possession from step {first}, kept to the end: {kept}; ball-carrier distance"
              f" m: median {np.median(gap):.2f}, max {gap.max():.2f}")
    obs = run(name, lambda t, o: [RIGHT] if t < 8 else [IDLE if t < 10 else RELEASE_DIR], 30)
    own = arr(obs, "ball_owned_team")
    print(f"carrier stops (14): keeps ball {bool((own[10:] == 0).all())}")


def kick_run(name, kick, n=60, pre=6):
    """Agent 0 runs right with the ball for ``pre`` steps, presses ``kick`` once as soon as he
    owns the ball, then idles; other agents idle. Returns the observations and the press step."""
    press = {}

    def sched(t, o):
        acts = [IDLE] * len(o)
        if t >= pre and o[0]["ball_owned_team"] == 0 and "t" not in press:
            press["t"] = t
            acts[0] = kick
        elif "t" not in press:
            acts[0] = RIGHT
        return acts

    return run(name, sched, n, seed=1), press.get("t")


def release(obs, t_press):
    """Index of the first loose observation after the press, and of the next owned one."""
    own = arr(obs, "ball_owned_team")
    p = t_press + 1
    rel = p + int(np.argmax(own[p:] == -1))
    later = np.nonzero(own[rel:] != -1)[0]
    return rel, (rel + later[0] if len(later) else len(own))


def kicks():
    section("5. passes and shots (carrier runs right with the ball for 6 steps, presses the button"
            " once, then idles; the receiver stands idle straight ahead, d = his x-distance from"
            " the carrier at the press)")
    for kick, kname in [(SHORT_PASS, "short_pass 11"), (LONG_PASS, "long_pass 9"),
                        (HIGH_PASS, "high_pass 10")]:
        for d in (0.2, 0.4, 0.6):
            # the carrier covers ~0.05 units before the press
            name = probe(f"p_pass_{kick}_{d}", [(-0.5, 0.0, "CF"), (-0.45 + d, 0.0, "RM")])
            obs, tp = kick_run(name, kick)
            if tp is None:
                print(f"{kname} d={d}: never had the ball")
                continue
            ball, bdir = arr(obs, "ball"), arr(obs, "ball_direction")
            lt, own = arr(obs, "left_team"), arr(obs, "ball_owned_team")
            pl = arr(obs, "ball_owned_player")
            rel, got = release(obs, tp)
            dd = lt[tp, 2, 0] - lt[tp, 1, 0]
            start = ball[rel - 1, :2]
            trav = np.abs(ball[rel:got, 0] - start[0])
            t02 = int(np.argmax(trav >= 0.2)) + 1 if (trav >= 0.2).any() else "-"
            t04 = int(np.argmax(trav >= 0.4)) + 1 if (trav >= 0.4).any() else "-"
            who = ("receiver" if pl[got] == 2 else "kicker" if pl[got] == 1 else f"player {pl[got]}"
                   ) if got < len(own) and own[got] == 0 else "nobody/opponent"
            print(f"{kname:13s} d={dd:.2f}: loose {rel - tp} steps after the press; v0"
                  f" {metres(bdir[rel, :2]) * 10:4.1f} m/s = {abs(bdir[rel, 0]):.4f} x-u/step, vz0"
                  f" {bdir[rel, 2] * 10:+4.1f} m/s; z peak {ball[rel:got, 2].max():4.2f} m;"
                  f" steps to travel 0.2 / 0.4 x-u: {t02} / {t04}; owned again after"
                  f" {got - rel} steps ({who})")
    for x0 in (0.2, 0.4):
        name = probe(f"p_shot_{x0}", [(x0, 0.0, "CF")])
        obs, tp = kick_run(name, SHOT)
        ball, bdir, score = arr(obs, "ball"), arr(obs, "ball_direction"), arr(obs, "score")
        rel, got = release(obs, tp)
        own, pl = arr(obs, "ball_owned_team"), arr(obs, "ball_owned_player")
        who = ("right goalie" if own[got] == 1 and pl[got] == 0 else f"team {own[got]} player"
               f" {pl[got]}") if got < len(own) else "nobody"
        print(f"shot 12 from x={ball[rel - 1, 0]:.2f}: loose {rel - tp} steps after the press; v0"
              f" {metres(bdir[rel, :2]) * 10:4.1f} m/s = {abs(bdir[rel, 0]):.4f} x-u/step, vz0"
              f" {bdir[rel, 2] * 10:+4.1f} m/s; z peak {ball[rel:got, 2].max():4.2f} m; travels"
              f" {ball[got - 1, 0] - ball[rel - 1, 0]:.3f} x-u in {got - rel} steps, then owned by"
              f" {who} at x={ball[min(got, len(own) - 1), 0]:.3f}; goal: {bool(score[-1][0])}")
    # a free shot on an empty pitch: the ball rolls to a stop (used for the rolling fit)
    name = probe("p_roll", [(-0.6, 0.0, "CF")])
    obs, tp = kick_run(name, SHOT, n=90)
    ball, bdir = arr(obs, "ball"), arr(obs, "ball_direction")
    rel, got = release(obs, tp)
    trav = np.abs(ball[rel:got, 0] - ball[rel - 1, 0])
    t = [int(np.argmax(trav >= x)) + 1 if (trav >= x).any() else "-" for x in (0.2, 0.4)]
    print(f"free ground shot from x=-0.6 (nobody ahead): v0 {metres(bdir[rel, :2]) * 10:.1f} m/s;"
          f" steps to travel 0.2 / 0.4 x-u: {t[0]} / {t[1]}; rolls {trav[-1]:.3f} x-u in"
          f" {got - rel} steps before the kicker (who chases it on his own) owns it again")
    # the high pass's free flight (receiver at 0.6)
    return ball[rel:got], bdir[rel:got]


def rolling(data):
    section("6. rolling ball (the free ground shot above; loose, z < 0.13 m)")
    ball, bdir = data
    v = metres(bdir[:, :2]) * 10
    ok = ball[:, 2] < 0.13
    k = np.nonzero(ok[:-1] & ok[1:] & (v[:-1] > 0.2))[0]
    vs, fs, dvs = v[k], v[k + 1] / v[k], v[k + 1] - v[k]
    for lo, hi in ((15, 35), (8, 15), (4, 8), (2, 4), (0.2, 2)):
        m = (vs >= lo) & (vs < hi)
        if m.any():
            print(f"speed {lo:>4}-{hi:<3} m/s: per-step factor v(t+1)/v(t) = {fs[m].mean():.3f},"
                  f" dv = {dvs[m].mean():+.2f} m/s per step (n={m.sum()})")
    A = np.stack([vs**2, np.ones_like(vs)], -1)
    coef, *_ = np.linalg.lstsq(A, -dvs, rcond=None)
    print(f"least-squares per 0.1 s step: v' = v - ({coef[0]:.4f} v^2 + {coef[1]:.3f}) m/s"
          " (source per 10 ms: v -= (0.015 drag + 0.04 friction) v^2 dt + 1.6 dt, ball.cpp,"
          " i.e. ~ v - (0.0055 v^2 + 0.16) per 0.1 s)")
    stop = np.nonzero(v < 0.05)[0]
    print(f"from {v[0]:.1f} m/s to rest in {stop[0] if len(stop) else '>' + str(len(v))} steps,"
          f" {metres(ball[-1, :2] - ball[0, :2]):.1f} m = {abs(ball[-1, 0] - ball[0, 0]):.3f} x-u")


def possession_gain():
    section("7. gaining a loose ball (player runs at a still ball)")
    for label, first in (("run", RIGHT), ("sprint", SPRINT)):
        name = probe(f"p_gain_{label}", [(-0.3, 0.0, "CF")], ball=(0.0, 0.0))
        obs = run(name, lambda t, o, f=first: [f if t == 0 else RIGHT], 60)
        own = arr(obs, "ball_owned_team")
        k = int(np.argmax(own == 0))
        pos = arr(obs, "left_team")[:, 1]
        ball = arr(obs, "ball")
        dist = metres(ball[:, :2] - pos)
        print(f"{label}: possession at step {k}; player-ball distance then {dist[k]:.2f} m"
              f" ({dist[k] / X_M:.4f} x-u), one step before {dist[k - 1]:.2f} m"
              f" ({dist[k - 1] / X_M:.4f} x-u)")


def tackles(n_seeds=10):
    section(f"7b. difficulty-0.05 defenders vs a carrier ({n_seeds} seeds each; steps from the"
            " carrier's first owned step until the right team owns the ball)")
    cases = [
        ("carrier stands still, CB 0.1 x-u ahead", [(0.5, 0.0, "CF")], [(0.6, 0.0, "CB")],
         lambda t: RIGHT if t == 0 else RELEASE_DIR),
        ("carrier stands still, CB 0.03 x-u ahead", [(0.5, 0.0, "CF")], [(0.53, 0.0, "CB")],
         lambda t: RIGHT if t == 0 else RELEASE_DIR),
        ("carrier runs right at a CB 0.15 ahead", [(0.45, 0.0, "CF")], [(0.6, 0.0, "CB")],
         lambda t: RIGHT),
        ("carrier sprints right at a CB 0.15 ahead", [(0.45, 0.0, "CF")], [(0.6, 0.0, "CB")],
         lambda t: RIGHT if t == 0 else SPRINT if t == 1 else RIGHT),
        ("carrier runs at the goalie alone (from x=0.75)", [(0.75, 0.0, "CF")], [],
         lambda t: RIGHT),
    ]
    for label, left, right, act in cases:
        name = probe("p_tackle_" + str(abs(hash(label)) % 10**6), left, right)
        lost, gk, goals = [], 0, 0
        for seed in range(n_seeds):
            obs = run(name, lambda t, o, a=act: [a(t)], 80, seed=seed)
            own, pl = arr(obs, "ball_owned_team"), arr(obs, "ball_owned_player")
            sc = arr(obs, "score")
            first = int(np.argmax(own == 0))
            k = np.nonzero(own[first:] == 1)[0]
            lost.append(k[0] if len(k) else np.inf)
            gk += int(len(k) > 0 and pl[first + k[0]] == 0)
            goals += int(sc[-1][0] > 0)
        lost = np.array(lost)
        fin = lost[np.isfinite(lost)]
        print(f"{label:46s}: lost within 80 steps in {len(fin)}/{n_seeds}, after median"
              f" {np.median(fin) if len(fin) else float('nan'):.0f} steps (min"
              f" {fin.min() if len(fin) else float('nan'):.0f}); by the goalie {gk}; runs with a"
              f" left goal within the 80 steps {goals}")


def fatigue(t_sprint, t_run):
    section("8. tired factor (obs left_team_tired_factor = 1 - fatigueFactorInv)")
    name = holder_probe("p_tired", (-0.6, -0.3))
    obs = holder_run(name, lambda t: SPRINT if t == 0 else RIGHT if t < 30 else RELEASE_DIR, 70)
    tt = arr(obs, "left_team_tired_factor")[:, 1]
    pos = arr(obs, "left_team")[:, 1]
    dist = metres(np.diff(pos, axis=0))
    k = slice(15, 29)
    per_m = np.diff(tt)[k].sum() / dist[k].sum()
    print(f"sprint: tired after 0/10/20/30 steps {np.round(t_sprint[[0, 10, 20, 30]], 4)}; at top"
          f" speed +{np.median(np.diff(t_sprint)[15:]):.2e} per step")
    print(f"run (5, no sprint): after 0/10/20/30 steps {np.round(t_run[[0, 10, 20, 30]], 4)};"
          f" +{np.median(np.diff(t_run)[15:]):.2e} per step at top speed")
    print(f"growth per metre covered: {per_m:.2e} (source: 3e-5 (2 - stamina) / 0.25 per metre,"
          " player.cpp); standing still after the sprint, tired at steps 30/50/70:"
          f" {np.round(tt[[30, 50, 70]], 4)} (no recovery while in play; only at half time)")
    print("range: [0, 0.99] (fatigueFactorInv clamped to [0.01, 1], player.cpp / playerbase.hpp)")


def sticky():
    section("9. sticky actions")
    from gfootball.env import config, football_action_set

    cfg = config.Config({"action_set": "default"})
    print("sticky (obs['sticky_actions'] order):",
          [a._name for a in football_action_set.get_sticky_actions(cfg)])
    print("one-step buttons (reset every step by the engine): long_pass, high_pass, short_pass,"
          " shot, sliding; release_direction / release_sprint / release_dribble clear the sticky"
          " ones; idle changes nothing")


# ------------------------------------------------------------------------ scenario rollouts
def scenario_stats(policy, n, seed):
    t0 = time.time()
    r = ref.rollout(policy, n, seed)
    wall = time.time() - t0
    L = r["ep_length"]
    sc = r["ep_score"]
    ends = np.bincount(r["ep_end"], minlength=3)
    print(f"\n-- {policy}: {n} episodes (seed {seed}, backcourt end on), {L.sum()} steps in"
          f" {wall:.0f} s")
    print(f"episode length: mean {L.mean():.0f}, median {np.median(L):.0f}, p10"
          f" {np.percentile(L, 10):.0f}, p90 {np.percentile(L, 90):.0f}, min {L.min()},"
          f" max {L.max()}")
    print(f"ends: time {ends[0]}, goal {ends[1]}, backcourt {ends[2]}; goals per game: left"
          f" {sc[:, 0].mean():.3f}, right {sc[:, 1].mean():.3f}")
    ep, own, pl = r["episode"], r["ball_owned_team"], r["ball_owned_player"]
    changes, steals, gk_steals, left_steps, first_own, gaps, near = [], [], [], [], [], [], []
    for e in range(n):
        m = np.nonzero(ep == e)[0]
        o, p = own[m], pl[m]
        idx = np.nonzero(o != -1)[0]
        ch = st = gk = 0
        for a, b in zip(idx[:-1], idx[1:], strict=True):
            if o[a] != o[b]:
                ch += 1
                if o[a] == 0:
                    st += 1
                    gk += int(p[b] == 0)
                    gaps.append(b - a - 1)
                    # the winner's distance to the losing carrier at the carrier's last owned step
                    near.append(metres(r["right_team"][m[a], p[b]] - r["left_team"][m[a], p[a]]))
        changes.append(ch), steals.append(st), gk_steals.append(gk)
        left_steps.append((o == 0).sum())
        carrier = r["ep_carrier"][e] + 1
        got = np.nonzero((o == 0) & (p == carrier))[0]
        first_own.append(got[0] if len(got) else -1)
    gaps, near = np.array(gaps), np.array(near)
    fo = np.array(first_own)
    print(f"possession changes (owning team flips, loose spells skipped) per episode: mean"
          f" {np.mean(changes):.2f}; left->right {np.mean(steals):.2f} per episode ="
          f" {100 * np.sum(steals) / max(1, np.sum(left_steps)):.2f} per 100 left-owned steps;"
          f" {np.sum(gk_steals)} of {np.sum(steals)} won by the right goalie")
    if len(gaps):
        ch = (near < 2.0) & (gaps <= 5)
        print(f"   left->right: ball loose in between for median {np.median(gaps):.0f} steps;"
              f" {ch.sum()} of {len(gaps)} ({ch.mean():.0%}) look like challenges (winner within"
              f" 2 m of the carrier, ball loose <= 5 steps) ->"
              f" {100 * ch.sum() / max(1, np.sum(left_steps)):.2f} tackles per 100 left-owned"
              " steps")
    print(f"steps until the designated carrier owns the ball: median {np.median(fo[fo >= 0]):.0f},"
          f" never {np.sum(fo < 0)} of {n}")
    gm = np.bincount(r["game_mode"], minlength=7)
    print(f"observations per game_mode (0 normal,1 kickoff,2 goal kick,3 free kick,4 corner,5 throw"
          f" in,6 penalty): {gm.tolist()}")
    print(f"max tired factor seen: {r['left_tired'].max():.3f} (left), {r['right_tired'].max():.3f}"
          " (right)")
    same = (ep[1:] == ep[:-1]) & (r["game_mode"][1:] == 0) & (r["game_mode"][:-1] == 0)
    for side in ("left_team", "right_team"):
        sp = metres(np.diff(r[side], axis=0))[same] * 10  # m/s, (steps, 5)
        sp = np.where(sp < 12, sp, np.nan)  # drop set-piece teleports
        print(f"{side} speed m/s, 99th percentile per slot (GK, CF, RM, LB, RB):"
              f" {np.round(np.nanpercentile(sp, 99, axis=0), 2)}")
    return r


def gain_distances(records):
    section("10. distance at which possession is gained (scenario rollouts)")
    d_all = []
    for r in records:
        ep, own, pl = r["episode"], r["ball_owned_team"], r["ball_owned_player"]
        for k in range(1, len(ep)):
            if ep[k] == ep[k - 1] and own[k] != -1 and own[k - 1] == -1 and r["game_mode"][k] == 0:
                team = r["left_team"] if own[k] == 0 else r["right_team"]
                d_all.append(metres(r["ball"][k, :2] - team[k, pl[k]]))
    d = np.array(d_all)
    print(f"{len(d)} loose->owned events: ball-owner distance at the first owned observation m:"
          f" p10 {np.percentile(d, 10):.2f}, median {np.median(d):.2f}, p90"
          f" {np.percentile(d, 90):.2f}, max {d.max():.2f} (x-units: median"
          f" {np.median(d) / X_M:.4f}, max {d.max() / X_M:.4f})")


def goal_mouth(records):
    section("11. goal mouth (where goals and balls out over the goal line cross x = 1.011;"
            " before a goal kick / corner, in the rollouts)")
    goals, outs = [], []
    line = 55 / X_M
    for r in records:
        ep, b, bd, gm = r["episode"], r["ball"], r["ball_direction"], r["game_mode"]
        sc = r["score"].sum(1)
        for k in range(1, len(ep)):
            if ep[k] != ep[k - 1] or b[k - 1, 0] < 0.5:
                continue
            j = k - 1  # the last observation before the goal / the stoppage
            # extrapolate along the ball's direction to the goal line x = 1.011
            tc = (line - b[j, 0]) / bd[j, 0] if bd[j, 0] > 1e-6 else np.nan
            yc = b[j, 1] + tc * bd[j, 1] if 0 <= tc <= 3 else b[j, 1]
            zc = b[j, 2] + (tc * bd[j, 2] if 0 <= tc <= 3 else 0)
            if sc[k] > sc[j]:  # the goal's own observation has the ball back at (0, 0)
                goals.append((b[j, 0], yc, zc))
            elif gm[j] == 0 and gm[k] in (2, 4):
                outs.append((b[j, 0], yc, zc))
    g, o = np.array(goals).reshape(-1, 3), np.array(outs).reshape(-1, 3)
    if len(g):
        print(f"goals: {len(g)}; |y| where the ball crosses x = 1.011 (extrapolated from the last"
              f" observation before the goal, x {g[:, 0].min():.3f}..{g[:, 0].max():.3f}): max"
              f" {np.abs(g[:, 1]).max():.4f}; z there max {g[:, 2].max():.2f} m. The goal's own"
              " observation already shows the ball back on the centre spot (0, 0)")
    if len(o):
        low = o[o[:, 2] < 2.3]
        print(f"balls out over the goal line (goal kick / corner): {len(o)}; smallest |y| at the"
              f" line of one below the bar (z < 2.3 m): "
              f"{np.abs(low[:, 1]).min() if len(low) else float('nan'):.4f}")
    print(f"source: goalHalfWidth 3.7 m -> {3.7 / Y_M:.4f} y-units, goal line pitchHalfW 55 m ->"
          f" x = {55 / X_M:.4f}, goalHeight 2.5 m (gamedefines.hpp)")


def set_pieces(records):
    section("13. set pieces in the rollouts (game_mode != 0)")
    names = {1: "kick off", 2: "goal kick", 3: "free kick", 4: "corner", 5: "throw in",
             6: "penalty"}
    stats = {}
    for r in records:
        ep, gm, b, lt = r["episode"], r["game_mode"], r["ball"], r["left_team"]
        own = r["ball_owned_team"]
        k = 1
        while k < len(ep):
            if ep[k] == ep[k - 1] and gm[k] != 0 and gm[k - 1] == 0:
                j = k
                while j + 1 < len(ep) and ep[j + 1] == ep[k] and gm[j + 1] == gm[k]:
                    j += 1
                jump = np.abs(lt[k, 1:] - lt[k - 1, 1:]).max()
                nxt = own[j + 1:j + 30][(ep[j + 1:j + 30] == ep[k]) & (own[j + 1:j + 30] != -1)]
                row = (j - k + 1, b[k], jump, nxt[0] if len(nxt) else -1)
                stats.setdefault(gm[k], []).append(row)
                k = j + 1
            else:
                k += 1
    after, n_with = [], 0
    for r in records:
        for e in np.unique(r["episode"]):
            m = np.nonzero(r["episode"] == e)[0]
            k = np.nonzero(r["game_mode"][m] == 2)[0]
            if len(k):
                n_with += 1
                if r["ep_end"][e] == ref.END_BACKCOURT:
                    after.append(len(m) - 1 - k[-1])
    if n_with:
        print(f"episodes with a goal kick: {n_with}; of them ended in the backcourt {len(after)},"
              f" median {np.median(after):.0f} steps after the goal kick")
    for m, rows in sorted(stats.items()):
        dur = np.array([x[0] for x in rows])
        bp = np.array([x[1] for x in rows])
        jump = np.array([x[2] for x in rows])
        taker = np.array([x[3] for x in rows])
        print(f"{names.get(m, m):9s}: {len(rows)} times; lasts {np.median(dur):.0f} steps (median,"
              f" max {dur.max()}); ball placed e.g. at {np.round(bp[0], 3)}, |x| range"
              f" {np.abs(bp[:, 0]).min():.3f}..{np.abs(bp[:, 0]).max():.3f}; left players moved"
              f" up to {np.median(jump):.3f} x/y-u (median) in that one step; next owner team 1 in"
              f" {np.mean(taker == 1):.0%}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    t0 = time.time()
    import gfootball
    import gfootball.env  # noqa: F401  (imports gym, which resets the warning filters)

    warnings.filterwarnings("ignore")

    print(f"gfootball {getattr(gfootball, '__version__', '2.10.2')} at"
          f" {os.path.dirname(gfootball.__file__)}; python {sys.version.split()[0]}")
    step_duration()
    t_sprint, t_run = player_motion()
    magnet()
    boundaries_and_fatigue()
    turning()
    with_ball()
    rolling(kicks())
    possession_gain()
    tackles()
    fatigue(t_sprint, t_run)
    sticky()
    section("12. the paper's scenario (irat_halfcourt) under two policies")
    recs = [scenario_stats(p, args.episodes, args.seed) for p in ("random", "scripted")]
    gain_distances(recs)
    goal_mouth(recs)
    set_pieces(recs)
    print(f"\ntotal wall time {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
