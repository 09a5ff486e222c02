"""GRF 2.10.2's behaviour under scripted play, measured from saved records: the numbers behind
``FootballParams``' receiver rating, short-pass speeds, zonal defence, restart places, body gap,
intended receivers and the bot's steals of a lying ball.

    nice -n 10 /work/grf-venv/bin/python tools/gfootball/scripted_play.py --engine grf \\
        --episodes 60 --seed 0 --out /tmp/grf.json --records /tmp/grfrec
    python tools/gfootball/grf_behaviour.py /tmp/grfrec            # GRF's numbers
    python tools/gfootball/scripted_play.py --engine jax --episodes 200 --out /tmp/jax.json \\
        --records /tmp/jaxrec
    python tools/gfootball/grf_behaviour.py /tmp/jaxrec            # the same for this env

Records are ``grf_reference.rollout``'s format (one row per observation, positions in GRF
units), one ``<policy>.npz`` per policy of ``scripted_play.POLICY_NAMES``. The receiver
rating needs GRF's ``sticky`` and ``left_team_direction`` fields and is skipped without them.
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import reception  # noqa: E402
import scripted_play as sp  # noqa: E402

XY = reception.XY  # metres per GRF unit
_owner = reception._owner  # 0-4 left, 5-9 right, -1 loose
# Sticky direction flags 0-7 = actions 1-8, as unit vectors in metres (y down the screen).
_DIRS = np.array([(-1, 0), (-1, -1), (0, -1), (1, -1), (1, 0), (1, 1), (0, 1), (-1, 1)], float)
_DIRS /= np.linalg.norm(_DIRS, axis=1, keepdims=True)
AIM_TOLERANCE = math.radians(8.0)  # a pass "went to" the player within this of its direction


def _angle(v):
    return math.atan2(v[1], v[0])


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def short_passes(rec):
    """One dict per short pass (the ball leaving a left carrier who pressed 11 within
    ``sp.KICK_WINDOW`` steps, faster than ``sp.KICK_SPEED``): the episode's rows, the last
    owned row ``t``, passer ``o`` (1-4), the player ``target`` (0-4) it went to (-1 if none
    within ``AIM_TOLERANCE``), its ``distance`` (m), ``speed`` and ``rise`` (m/s, the position
    change over the step after it leaves, gravity's step included), GRF's own
    ``engine_speed`` and ``engine_rise`` (its ``ball_direction`` on the first loose row, as
    ``measure.py``'s probes read it; NaN without it) and the next owner ``new``."""
    out, owner = [], _owner(rec)
    for e in np.unique(rec["episode"]):
        idx = np.flatnonzero(rec["episode"] == e)
        own, acts = owner[idx], rec["actions"][idx]
        left, ball = rec["left_team"][idx] * XY, rec["ball"][idx]
        pressed = np.full(5, -10**9)
        for t in range(len(idx) - 3):
            o = own[t]
            if not 1 <= o <= 4:
                continue
            if acts[t, o - 1] == sp.SHORT_PASS:
                pressed[o] = t
            leaves = own[t + 1] < 0 and sp._ball_speed(ball, t + 1) > sp.KICK_SPEED
            if not (leaves and t - pressed[o] < sp.KICK_WINDOW):
                continue
            v = (ball[t + 2, :2] - ball[t + 1, :2]) * XY
            # GRF's own ball velocity on the first loose row, where the records have it
            bdir = rec["ball_direction"][idx[t + 1]] * 10.0 if "ball_direction" in rec else None
            err = [math.inf if m == o else abs(_wrap(_angle(left[t, m] - left[t, o]) - _angle(v)))
                   for m in range(5)]
            target = int(np.argmin(err)) if min(err) < AIM_TOLERANCE else -1
            later = np.flatnonzero(own[t + 1:] >= 0)
            out.append(dict(rows=idx, t=t, o=int(o), target=target,
                            distance=float(np.linalg.norm(left[t, target] - left[t, o]))
                            if target >= 0 else math.nan,
                            speed=float(np.linalg.norm(v)) * 10.0,
                            rise=float(ball[t + 2, 2] - ball[t + 1, 2]) * 10.0,
                            engine_speed=math.nan if bdir is None else float(
                                np.linalg.norm(bdir[:2] * XY)),
                            engine_rise=math.nan if bdir is None else float(bdir[2]),
                            new=int(own[t + 1 + later[0]]) if len(later) else -1,
                            end=t + 1 + (later[0] if len(later) else len(idx) - t - 2)))
            pressed[o] = -10**9
    return out


def rating_choice(pos, mov, o, direction, reach):
    """The player (0-4) GRF's rating picks (``envs.football.env.pass_receiver``):
    ``pos, mov [5, 2]`` metres and m/s, passer ``o``, unit ``direction``."""
    lead = 0.7 * np.clip(0.3 + 0.05 * np.linalg.norm(pos - pos[o], axis=1), 0, 1) ** 0.7
    target = pos + mov * lead[:, None]
    manual = pos[o] + reach * direction
    dist = 0.8 * np.clip(np.linalg.norm(target - manual, axis=1) / 70.0, 0, 1) ** 0.8
    rel = target - pos[o]
    cos = rel @ direction / np.maximum(np.linalg.norm(rel, axis=1), 1e-9)
    score = dist + np.arccos(np.clip(cos, -1, 1)) / math.pi
    score[o] = math.inf
    return int(np.argmin(score))


def facing_choice(pos, mov, o):
    """The rule the env used before: best facing outfield mate, near ones preferred."""
    facing = mov[o] / max(np.linalg.norm(mov[o]), 1e-9)
    best, pick = -math.inf, -1
    for m in range(1, 5):
        if m != o:
            rel = pos[m] - pos[o]
            score = rel @ facing / np.linalg.norm(rel) - np.linalg.norm(rel) / 20.0
            best, pick = max((best, pick), (score, m))
    return pick


def receiver_fit(recs, reaches=(20.0, 40.0, 60.0, 80.0, 100.0)):
    """Per policy and ``pass_reach``: the share of the aimed short passes whose receiver the
    rating predicts, from the passer's sticky direction at the last owned row (his movement
    without one); and the facing rule's share."""
    rows = {}
    for name, rec in recs.items():
        if "sticky" not in rec or "left_team_direction" not in rec:
            return None
        cases = []
        for ps in short_passes(rec):
            if ps["target"] < 0:
                continue
            i = ps["rows"][ps["t"]]
            pos, mov = rec["left_team"][i] * XY, rec["left_team_direction"][i] * XY * 10.0
            flags = rec["sticky"][i, ps["o"] - 1][:8]
            d = _DIRS[int(np.argmax(flags))] if flags.any() else mov[ps["o"]] / max(
                np.linalg.norm(mov[ps["o"]]), 1e-9)
            cases.append((pos, mov, ps["o"], d, ps["target"]))
        if cases:
            rows[name] = {r: np.mean([rating_choice(p, m, o, d, r) == t
                                      for p, m, o, d, t in cases]) for r in reaches}
            rows[name]["facing"] = np.mean([facing_choice(p, m, o) == t
                                            for p, m, o, _, t in cases])
            rows[name]["n"] = len(cases)
    return rows


def pass_speeds(recs, bins=(0, 5, 8, 12, 18, 25, 35, 60, 100)):
    """Median speed and rise (m/s) of aimed short passes by the distance to their target."""
    ps = [p for rec in recs.values() for p in short_passes(rec) if p["target"] >= 0]
    d = np.array([p["distance"] for p in ps])
    out = []
    for lo, hi in zip(bins[:-1], bins[1:], strict=True):
        m = (d >= lo) & (d < hi)
        if m.any():
            inside = [p for p, k in zip(ps, m, strict=True) if k]
            med = [float(np.median([p[key] for p in inside]))
                   for key in ("speed", "rise", "engine_speed", "engine_rise")]
            out.append((lo, hi, int(m.sum()), float(np.median(d[m])), *med))
    return out


def intended_receivers(recs):
    """Per policy: of the passes aimed at an outfield mate that came within his reach at least
    once (``reception``'s chance: path within 0.6 m, ball below 1.5 m, he moving), the share he
    controlled, and the mean steps in reach before it was decided."""
    out = {}
    for name, rec in recs.items():
        got = steps = n = 0
        owner = _owner(rec)
        for ps in short_passes(rec):
            if ps["target"] < 1:
                continue
            idx = ps["rows"]
            left, ball = rec["left_team"][idx] * XY, rec["ball"][idx]
            chances = 0
            for k in range(ps["t"] + 1, min(ps["end"], len(idx) - 1)):
                a = ball[k, :2] * XY
                b = a + (a - ball[k - 1, :2] * XY)
                near = reception._segment_distance(a, b, left[k + 1, ps["target"]][None])[0]
                moving = np.linalg.norm(left[k + 1, ps["target"]] - left[k, ps["target"]]) * 10
                if near < reception.REACH and moving > reception.MOVING and (
                        ball[k, 2] < reception.HIGH):
                    chances += 1
                    if owner[idx[k + 1]] == ps["target"]:
                        break
            if chances:
                n += 1
                steps += chances
                got += ps["new"] == ps["target"]
        if n:
            out[name] = (n, got / n, steps / n)
    return out


def defence(rec, left_has=True, t_min=0):
    """Medians over rows (step >= ``t_min``, the left team owning the ball, or it loose) of the
    right outfielders' sorted x-offsets goal-side of the ball, sorted distances across from
    it, and sorted distances to the nearest left outfielder (metres)."""
    own = rec["ball_owned_team"]
    t = np.concatenate([np.arange(c) for c in np.bincount(rec["episode"])])
    m = (t >= t_min) & ((own == 0) if left_has else (own < 0))
    right, left = rec["right_team"][m][:, 1:5] * XY, rec["left_team"][m][:, 1:5] * XY
    ball = rec["ball"][m][:, :2] * XY
    dx = np.sort(right[..., 0] - ball[:, None, 0], axis=1)
    across = np.sort(np.abs(right[..., 1] - ball[:, None, 1]), axis=1)
    gap = np.linalg.norm(right[:, :, None] - left[:, None], axis=-1).min(2)
    return int(m.sum()), np.median(dx, 0), np.median(across, 0), np.median(np.sort(gap, 1), 0)


def set_pieces(recs):
    """Median places (GRF units) of the left outfielders on the first row of each right goal
    kick (mode 2) and free kick (mode 3) the right team takes, and how many."""
    places = {2: [], 3: []}
    for rec in recs.values():
        mode, ep = rec["game_mode"], rec["episode"]
        for i in range(1, len(ep)):
            if ep[i] == ep[i - 1] and mode[i - 1] == 0 and mode[i] in places:
                # the left team defends it: its nearest player is not at the ball
                ball = rec["ball"][i, :2] * XY
                if np.linalg.norm(rec["left_team"][i, 1:5] * XY - ball, axis=1).min() > 3.0:
                    places[int(mode[i])].append(rec["left_team"][i, 1:5])
    return {m: (len(v), np.median(v, 0) if v else None) for m, v in places.items()}


def body_gap(rec):
    """Percentiles 0.5, 1, 5 % of the distances between left outfielders (metres)."""
    left = rec["left_team"][:, 1:5] * XY
    d = np.concatenate([np.linalg.norm(left[:, i] - left[:, j], axis=1)
                        for i in range(4) for j in range(i + 1, 4)])
    return np.percentile(d, [0.5, 1, 5])


def right_took(rec):
    """Share of episodes in which a right player had the ball."""
    own, ep = rec["ball_owned_team"], rec["episode"]
    return float(np.mean([(own[ep == e] == 1).any() for e in np.unique(ep)]))


def main(folder):
    recs = {}
    for name in sp.POLICY_NAMES:
        path = os.path.join(folder, name + ".npz")
        if os.path.exists(path):
            with np.load(path) as f:
                recs[name] = dict(f)
    if not recs:
        print(f"grf_behaviour: no <policy>.npz records in {folder!r}; valid policies: "
              f"{', '.join(sp.POLICY_NAMES)}", file=sys.stderr)
        return 2
    moving = {k: v for k, v in recs.items() if k not in ("idle", "farm_still")}
    print(f"records: {folder} ({', '.join(recs)})")
    fit = receiver_fit(moving)
    if fit is None:
        print("\nreceiver rating: skipped (no sticky / left_team_direction fields)")
    else:
        print("\nreceiver rating (share of aimed short passes whose receiver it predicts)")
        for name, row in fit.items():
            reach = "  ".join(f"{r:.0f} m {row[r]:.2f}" for r in row if isinstance(r, float))
            print(f"  {name:16s} n={row['n']:3d}  pass_reach {reach}  |  facing rule "
                  f"{row['facing']:.2f}")
    print("\nshort passes by distance to their target: n, median distance, speed and rise over "
          "the step after leaving (m/s), the engine's own velocity then")
    passing = {k: v for k, v in recs.items() if k != "idle"}
    for lo, hi, n, d, v, r, ev, er in pass_speeds(passing):
        print(f"  {lo:3.0f}-{hi:<3.0f} m: n={n:3d}  d {d:5.1f}  speed {v:5.1f}  rise {r:4.1f}  "
              f"|  engine {ev:5.1f}, {er:4.1f}")
    print("\nintended receivers: passes within their reach, share controlled, steps in reach")
    for name, (n, share, steps) in intended_receivers(moving).items():
        print(f"  {name:16s} n={n:3d}  controlled {share:.2f}  steps in reach {steps:.2f}")
    print("\ndefence: right outfielders' x goal-side of the ball, y across from it, distance "
          "to the nearest attacker (m, sorted)")
    for name, rec in recs.items():
        t_min = 60 if name in ("idle", "farm_still") else 0
        for left_has in (True, False):
            n, dx, across, gap = defence(rec, left_has, t_min)
            if n:
                label = "left ball" if left_has else "loose"
                print(f"  {name:16s} {label:9s} n={n:5d}  dx {np.round(dx, 1)}  across "
                      f"{np.round(across, 1)}  nearest attacker {np.round(gap, 1)}")
    print("\nset pieces the right team takes: left outfielders' median places (GRF units)")
    for mode, (n, place) in set_pieces(recs).items():
        label = {2: "goal kick", 3: "free kick"}[mode]
        print(f"  {label}: n={n}" + ("" if place is None else
                                     "  " + "  ".join(f"({x:.2f}, {y:.2f})" for x, y in place)))
    if "farm_to_carrier" in recs:
        print("\nbody gap: left outfielders' distances under farm_to_carrier, percentiles "
              f"0.5/1/5 %: {np.round(body_gap(recs['farm_to_carrier']), 2)} m")
    for name in ("idle", "farm_still"):
        if name in recs:
            print(f"bot took the ball in {right_took(recs[name]):.2f} of the {name} games")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        print("usage: python tools/gfootball/grf_behaviour.py RECORDS_DIR", file=sys.stderr)
        sys.exit(2)
    sys.exit(main(sys.argv[1]))
