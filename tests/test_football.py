"""The half-court football env: table B.3's reward terms on hand-placed states, the start
areas, the end conditions, the masks, determinism and vmap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.football import observation
from envs.football.env import (
    CORNER,
    FREE_KICK,
    HIGH_PASS,
    IDLE,
    SHORT_PASS,
    SHOT,
    SLIDING,
    SPRINT,
    THROW_IN,
)
from envs.football.physics import GRF_SCALE, to_grf

ENV, PARAMS = envs.make("football")
STEP = jax.jit(ENV.step)
RIGHT, LEFT = 5, 1  # GRF's direction actions 5 (+x) and 1 (-x)


def place(left=None, right=None, owner=1, ball=None, vel=None, ball_vel=None, **fields):
    """A state with the given positions, in GRF units: ``left`` = players 1-4, ``right`` =
    players 6-9 (the keepers stay on their lines); the ball at the owner's feet unless given
    (``ball`` x, y in GRF units, z in metres; ``vel`` and ``ball_vel`` in GRF units per
    step). By default the right team stands deep on the top touchline (offside line at
    x = 0.96)."""
    _, s = ENV.reset(jax.random.key(0), PARAMS)
    pos = np.array(to_grf(s.pos))
    pos[1:5] = left if left is not None else [[0.5, 0.0], [0.5, 0.2], [0.4, -0.2], [0.4, 0.3]]
    pos[6:10] = right if right is not None else [[0.9, -0.41], [0.92, -0.41], [0.94, -0.41],
                                                 [0.96, -0.41]]
    pos = jnp.asarray(pos * GRF_SCALE, jnp.float32)
    metres3 = lambda v: jnp.asarray(np.asarray(v, np.float32) * np.r_[GRF_SCALE, 1.0])
    if ball is None:
        ball = jnp.concatenate([pos[owner] + PARAMS.carry_offset * s.facing[owner], jnp.zeros(1)])
    else:
        ball = metres3(ball)
    s = s.replace(pos=pos, owner=jnp.int32(owner), last_touch=jnp.int32(max(owner, 0)),
                  last_team=jnp.int32(0 if owner < 5 else 1), ball=ball,
                  vel=jnp.zeros((10, 2)) if vel is None else jnp.asarray(vel) * GRF_SCALE,
                  ball_vel=jnp.zeros(3) if ball_vel is None else metres3(ball_vel))
    return s.replace(**fields)


KICK = PARAMS.kick_delay + 1  # steps for a kick to leave the foot (the wind-up) and one more


def play(s, actions, n=1, params=PARAMS, key=0):
    """Step ``n`` times with fixed actions; per-step infos, rewards and dones stacked."""
    infos, rews, dones = [], [], []
    for t in range(n):
        _, s, r, d, info = STEP(jax.random.key(key * 1000 + t), s, jnp.asarray(actions), params)
        infos.append(info)
        rews.append(r)
        dones.append(d)
    stack = lambda xs: jax.tree.map(lambda *x: np.stack(x), *xs)
    return s, stack(infos), stack(rews), stack(dones)


def term(info, name):
    return info[f"reward/{name}"]


# -- table B.3 ---------------------------------------------------------------------------


def test_good_and_far_shots():
    s = place(left=[[0.8, 0.1], [0.5, 0.2], [0.4, -0.2], [0.4, 0.3]])
    _, info, rew, _ = play(s, [SHOT, IDLE, IDLE, IDLE], n=KICK)
    # The ball leaves after the wind-up: the reward and the count come on that step.
    t = PARAMS.kick_delay - 1
    np.testing.assert_allclose(term(info, "shooting/good_shot")[t], [0.16, 0, 0, 0])
    assert info["shots"][t] == 1 and info["shots"].sum() == 1
    s = place(left=[[0.2, 0.0], [0.5, 0.2], [0.4, -0.2], [0.4, 0.3]])
    _, info, _, _ = play(s, [SHOT, IDLE, IDLE, IDLE], n=KICK)
    np.testing.assert_allclose(term(info, "shooting/far_shot").sum(0), [-0.08, 0, 0, 0])
    # A shot from the middle of the pitch (0.5, 0.3) earns neither.
    s = place(left=[[0.5, 0.3], [0.5, 0.2], [0.4, -0.2], [0.4, 0.3]])
    _, info, _, _ = play(s, [SHOT, IDLE, IDLE, IDLE], n=KICK)
    assert info["shots"].sum() == 1
    assert term(info, "shooting/good_shot").sum() == 0
    assert term(info, "shooting/far_shot").sum() == 0


def test_good_shot_box_edges():
    """x > 0.66 and |y| <= 0.25: y = 0.25 counts, y = 0.26 and x = 0.65 do not."""
    for (x, y), fires in (((0.7, 0.25), True), ((0.7, -0.26), False), ((0.65, 0.0), False)):
        s = place(left=[[x, y], [0.5, 0.2], [0.4, -0.2], [0.4, 0.3]])
        _, info, _, _ = play(s, [SHOT, IDLE, IDLE, IDLE], n=KICK)
        assert (term(info, "shooting/good_shot")[:, 0].sum() == np.float32(0.16)) == fires, (x, y)


def test_completed_pass_and_reward_scale():
    # CF at (0.5, 0) faces +x; RM straight ahead at (0.62, 0); nobody else near.
    s = place(left=[[0.5, 0.0], [0.62, 0.0], [0.3, -0.3], [0.3, 0.3]])
    # (certain reception: the RM, moving to the ball as the magnet makes him, takes it)
    s, info, rew, _ = play(s, [SHORT_PASS, IDLE, IDLE, IDLE], n=30,
                           params=PARAMS.replace(receive_left=1.0))
    assert info["passes"].sum() == 1
    got = term(info, "passing/completed_pass")
    t = int(np.argmax(got[:, 0]))
    assert got[t, 0] == np.float32(0.4) and got.sum() == np.float32(0.4)
    assert int(s.owner) == 2
    # The env's rewards are the terms' sum times reward_scale (table B.5's factor 5).
    total = sum(v for k, v in info.items() if k.startswith("reward/"))
    np.testing.assert_allclose(rew.individual, PARAMS.reward_scale * total, rtol=1e-6)


def test_intercepted_pass_is_lost():
    # A right player stands on the line of the pass.
    right = [[0.56, 0.0], [0.35, -0.41], [0.4, -0.41], [0.45, -0.41]]
    s = place(left=[[0.5, 0.0], [0.65, 0.0], [0.3, -0.3], [0.3, 0.3]], right=right)
    s, info, _, _ = play(s, [SHORT_PASS, IDLE, IDLE, IDLE], n=KICK + 4,
                         params=PARAMS.replace(tackle_left=0.0, receive_right=1.0))
    lost = term(info, "passing/lost_pass")
    assert lost.sum() == np.float32(-0.4) and lost[:, 0].sum() == np.float32(-0.4)
    assert term(info, "passing/completed_pass").sum() == 0
    assert info["possession_changes"][int(np.argmin(lost[:, 0]))] == 1  # the right team has it


def test_offside_pass_is_a_foul():
    # The right outfield players stand at x <= 0.7, so the line is 0.7: RM at 0.85 is offside.
    right = [[0.7, -0.4], [0.6, -0.4], [0.55, 0.4], [0.5, 0.4]]
    s = place(left=[[0.6, 0.0], [0.85, 0.02], [0.3, -0.3], [0.3, 0.3]], right=right)
    assert bool(s.offside[2]) and not bool(s.offside[1])
    s, info, _, _ = play(s, [HIGH_PASS, IDLE, IDLE, IDLE], n=40,
                         params=PARAMS.replace(receive_left=1.0))
    off = term(info, "passing/offside_pass")
    assert off.sum() == np.float32(-0.2) and off[:, 0].sum() == np.float32(-0.2)
    assert term(info, "passing/completed_pass").sum() == 0
    t = int(np.argmin(off[:, 0]))
    assert int(np.asarray(info["possession_changes"])[t]) == 1
    assert int(s.owner) // 5 == 1


def test_offside_entered_then_stayed():
    # RM runs right from just behind the line (second-last defender at 0.7; ball at 0.5).
    right = [[0.7, -0.4], [0.6, -0.4], [0.55, 0.4], [0.5, 0.4]]
    vel = np.zeros((10, 2))
    vel[2, 0] = PARAMS.run_speed
    s = place(left=[[0.5, 0.0], [0.695, 0.1], [0.3, -0.3], [0.3, 0.3]], right=right,
              vel=vel, direction=jnp.array([0, RIGHT, 0, 0], jnp.int32))
    _, info, _, _ = play(s, [IDLE, IDLE, IDLE, IDLE], n=3, params=PARAMS.replace(react_min=0.0))
    entered, stayed = term(info, "position/offside_entered"), term(info, "position/offside_stayed")
    np.testing.assert_allclose(entered[:, 1], [-0.04, 0, 0])
    np.testing.assert_allclose(stayed[:, 1], [0, -0.01, -0.01])
    assert entered[:, [0, 2, 3]].sum() == 0 == stayed[:, [0, 2, 3]].sum()


def test_out_of_field_every_step_outside():
    s = place(left=[[0.5, 0.0], [0.5, 0.45], [-0.05, 0.0], [0.3, 0.3]])
    _, info, _, _ = play(s, [IDLE] * 4, n=2)
    np.testing.assert_allclose(term(info, "position/out_of_field"),
                               [[0, -0.02, -0.02, 0]] * 2)


def test_carrying_into_backcourt_ends_the_episode():
    vel = np.zeros((10, 2))
    vel[1, 0] = -PARAMS.run_speed
    s = place(left=[[0.004, 0.0], [0.5, 0.2], [0.4, -0.2], [0.4, 0.3]], vel=vel,
              direction=jnp.array([LEFT, 0, 0, 0], jnp.int32))
    s = s.replace(facing=s.facing.at[1].set(jnp.array([-1.0, 0.0])),
                  ball=s.ball.at[0].set(0.004 - PARAMS.carry_offset))
    _, info, rew, done = play(s, [LEFT, IDLE, IDLE, IDLE])
    assert bool(done.terminated[0]) and not bool(done.truncated[0])
    np.testing.assert_allclose(term(info, "possession/into_backcourt")[0], [-0.3, 0, 0, 0])
    assert rew.team[0] == 0


def test_tackles_lose_and_regain_the_ball():
    sure = PARAMS.replace(tackle_right=1.0, tackle_left=1.0, react_min=0.0)
    # A right player on the CF's ball takes it: -0.03 for the CF.
    right = [[0.51, 0.0], [0.35, -0.41], [0.4, -0.41], [0.45, -0.41]]
    s = place(right=right)
    s, info, _, _ = play(s, [IDLE] * 4, params=sure)
    np.testing.assert_allclose(term(info, "possession/lost_possession")[0], [-0.03, 0, 0, 0])
    assert int(s.owner) == 6 and info["tackles"][0] == 0
    # The CF takes it back at once: +0.03 and one tackle.
    s, info, _, _ = play(s, [IDLE] * 4, params=sure)
    np.testing.assert_allclose(term(info, "possession/regained_possession")[0], [0.03, 0, 0, 0])
    assert int(s.owner) == 1 and info["tackles"][0] == 1


def test_sliding_tackle_and_stun():
    right = [[0.52, 0.0], [0.35, -0.41], [0.4, -0.41], [0.45, -0.41]]
    s = place(right=right, owner=6, left=[[0.5, 0.0], [0.5, 0.2], [0.4, -0.2], [0.4, 0.3]])
    assert bool(ENV.action_mask(s)[0, SLIDING])
    won = PARAMS.replace(slide_success=1.0, tackle_right=0.0, tackle_left=0.0)
    s2, info, _, _ = play(s, [SLIDING, IDLE, IDLE, IDLE], params=won)
    assert int(s2.owner) == 1 and info["tackles"][0] == 1
    missed = won.replace(slide_success=0.0)
    s3, info, _, _ = play(s, [SLIDING, IDLE, IDLE, IDLE], params=missed)
    assert int(s3.owner) == 6 and int(s3.stun[1]) == PARAMS.slide_stun
    assert not bool(ENV.action_mask(s3)[0, SLIDING])


# -- restarts and ends -------------------------------------------------------------------


def test_goal_terminates_with_team_reward():
    s = place(owner=-1, ball=[0.97, 0.0, 0.0], ball_vel=[0.05, 0.0, 0.0],
              stun=jnp.zeros(10, jnp.int32).at[5].set(10), last_touch=jnp.int32(1))
    s = s.replace(pos=s.pos.at[5].set(jnp.array([1.0, 0.3]) * GRF_SCALE))  # off his line
    _, info, rew, done = play(s, [IDLE] * 4)
    assert bool(done.terminated[0]) and info["goals"][0] == 1
    assert rew.team[0] == PARAMS.reward_scale


def test_ball_out_over_the_touchline_is_a_throw_in_for_the_other_team():
    s = place(owner=-1, ball=[0.5, 0.41, 0.0], ball_vel=[0.0, 0.03, 0.0], last_touch=jnp.int32(1))
    s, info, _, done = play(s, [IDLE] * 4)
    assert int(s.game_mode) == THROW_IN and int(s.owner) >= 6 and not bool(done.terminated[0])
    # ... and over the goal line off a right player: a corner for the left team.
    s = place(owner=-1, ball=[0.99, 0.3, 0.0], ball_vel=[0.03, 0.0, 0.0], last_touch=jnp.int32(7))
    s, _, _, _ = play(s, [IDLE] * 4)
    assert int(s.game_mode) == CORNER and 1 <= int(s.owner) <= 4


def test_time_limit_truncates():
    s = place(step=jnp.int32(PARAMS.max_steps - 1))
    _, _, _, done = play(s, [IDLE] * 4)
    assert bool(done.truncated[0]) and not bool(done.terminated[0])


def test_game_mode_free_kick_after_offside():
    right = [[0.7, -0.4], [0.6, -0.4], [0.55, 0.4], [0.5, 0.4]]
    s = place(left=[[0.6, 0.0], [0.85, 0.02], [0.3, -0.3], [0.3, 0.3]], right=right)
    modes, sure = [], PARAMS.replace(receive_left=1.0)  # the offside RM takes the pass
    for t in range(40):
        _, s, _, _, _ = STEP(jax.random.key(t), s, jnp.array([HIGH_PASS if t == 0 else IDLE,
                                                              IDLE, IDLE, IDLE]), sure)
        modes.append(int(s.game_mode))
    assert FREE_KICK in modes


# -- start distribution --------------------------------------------------------------------


def test_start_areas_and_ball_owner():
    keys = jax.random.split(jax.random.key(3), 4000)
    _, s = jax.vmap(ENV.reset, in_axes=(0, None))(keys, PARAMS)
    grf = np.asarray(to_grf(s.pos))
    left, right = grf[:, 1:5], grf[:, 6:10]
    for pos, (x0, x1), h in ((left, (0.51, 0.65), 0.42), (right, (0.66, 0.8), 0.24)):
        x, y = pos[..., 0], pos[..., 1]
        assert x.min() >= x0 and x.max() <= x1 and np.abs(y).max() <= h
        assert x.min() < x0 + 0.01 and x.max() > x1 - 0.01 and np.abs(y).max() > h - 0.01
        assert abs(x.mean() - (x0 + x1) / 2) < 0.005 and abs(y.mean()) < 0.01
    # As in GRF's scenario, the ball lies loose on a uniformly chosen left outfield player's
    # spot (last_touch): nobody has it until he moves.
    assert np.all(np.asarray(s.owner) == -1)
    carriers = np.bincount(np.asarray(s.last_touch), minlength=10)
    assert carriers[[0, 5, 6, 7, 8, 9]].sum() == 0
    assert np.all(np.abs(carriers[1:5] / 4000 - 0.25) < 0.03), carriers
    gap = np.linalg.norm(np.asarray(s.ball[:, :2]) - np.asarray(s.pos)[
        np.arange(4000), np.asarray(s.last_touch)], axis=1)
    assert np.allclose(gap, 0.0, atol=1e-5)
    assert np.all(np.asarray(s.ball[:, 2]) == 0)


def test_a_standing_player_never_takes_the_ball_and_a_moving_one_does():
    """GRF's rule (measured: an idle player on the ball never gets it): the start carrier
    who idles never has the ball (and no right player is near enough to take it); once he
    moves (0.33 of run speed after one step, 1.65 m/s > receive_min_speed) he takes it,
    with receive_left = 1 on the first step he moves."""
    _, s = ENV.reset(jax.random.key(5), PARAMS)
    far = s.pos.at[6:10].set(s.pos[6:10] + jnp.array([15.0, 0.0]))  # defenders away
    s = s.replace(pos=far)
    me = int(s.last_touch) - 1
    s1, _, _, _ = play(s, [IDLE] * 4, n=10)
    assert int(s1.owner) == -1
    move = [IDLE] * 4
    move[me] = RIGHT
    s2, _, _, _ = play(s1, move, params=PARAMS.replace(receive_left=1.0))
    assert int(s2.owner) == me + 1


# -- masks --------------------------------------------------------------------------------


def test_masks_follow_possession_and_sticky_state():
    s = place()  # the CF has the ball
    m = np.asarray(ENV.action_mask(s))
    assert m[0, [SHOT, SHORT_PASS, HIGH_PASS, 9, 17]].all() and not m[0, SLIDING]
    assert not m[1:, [SHOT, SHORT_PASS, HIGH_PASS, 9, 17]].any()
    assert not m[:, SLIDING].any()  # the left team has the ball
    assert m[:, :9].all() and m[:, SPRINT].all() and not m[:, 15].any() and not m[:, 14].any()
    s = place(owner=6)
    m = np.asarray(ENV.action_mask(s))
    assert m[:, SLIDING].all() and not m[:, [SHOT, SHORT_PASS]].any()
    s, _, _, _ = play(place(), [SPRINT, RIGHT, IDLE, IDLE])
    m = np.asarray(ENV.action_mask(s))
    assert m[0, 15] and not m[0, SPRINT] and m[1, 14] and not m[0, 14]


def test_an_illegal_action_is_idle():
    s = place()
    a, _, _, _ = play(s, [IDLE, SHOT, IDLE, SLIDING])  # RM has no ball; LB cannot slide
    b, _, _, _ = play(s, [IDLE, IDLE, IDLE, IDLE])
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)


def test_random_play_keeps_invariants():
    """Random legal actions for 1,000 steps (about ten episodes): one owner at most, the
    ball at his feet, the observation finite, every count non-negative."""
    env = envs.AutoReset(ENV)

    def body(s, k):
        k1, k2 = jax.random.split(k)
        a = jax.random.categorical(k1, jnp.where(ENV.action_mask(s), 0.0, -1e9))
        obs, s2, r, d, info = env.step(k2, s, a, PARAMS)
        return s2, (obs, s2.owner, s2.ball, s2.pos, info, d.episode_over)

    _, s = ENV.reset(jax.random.key(1), PARAMS)
    _, (obs, owner, ball, pos, info, over) = jax.jit(lambda s: jax.lax.scan(
        body, s, jax.random.split(jax.random.key(2), 1000)))(s)
    assert np.isfinite(obs).all() and obs.shape == (1000, 4, observation.OBS_DIM)
    owned = np.asarray(owner) >= 0
    at_feet = np.linalg.norm(np.asarray(ball)[owned, :2] - np.asarray(pos)[owned,
                             np.asarray(owner)[owned]], axis=1)
    assert np.all(at_feet <= PARAMS.carry_offset + 1e-5)
    for k in ("goals", "shots", "passes", "tackles"):
        assert np.asarray(info[k]).min() >= 0
    assert np.asarray(over).sum() > 0  # episodes do end


# -- observation ----------------------------------------------------------------------------


def test_observation_groups_partition_the_vector():
    slices = ENV.obs_groups
    assert len(slices) == 14 and slices[0][1] == 0 and slices[-1][2] == ENV.obs_dim
    assert all(a[2] == b[1] for a, b in zip(slices, slices[1:], strict=False))
    obs, s = ENV.reset(jax.random.key(5), PARAMS)
    g = {name: obs[:, a:b] for name, a, b in slices}
    ball = np.r_[np.asarray(to_grf(s.ball[:2])), float(s.ball[2]) + 0.11]  # GRF's z at rest
    np.testing.assert_allclose(g["ball"][:, :3], np.broadcast_to(ball, (4, 3)), rtol=1e-6)
    np.testing.assert_array_equal(g["action_mask"], ENV.action_mask(s).astype(np.float32))
    # Player-ball: the relative position of the ball and its distance, per agent.
    rel = np.asarray(to_grf(s.ball[:2] - s.pos[1:5]))
    np.testing.assert_allclose(g["player_ball"][:, :2], rel, atol=1e-6)
    np.testing.assert_allclose(g["player_ball"][:, 2], np.linalg.norm(rel, axis=1), atol=1e-5)
    # The one-hot owner.
    assert g["ball_possession"][0, 3 + 1 + int(s.owner)] == 1


# -- determinism and vmap -------------------------------------------------------------------


def _rollout(key, n=50):
    obs, s = ENV.reset(key, PARAMS)

    def body(s, k):
        k1, k2 = jax.random.split(k)
        a = jax.random.categorical(k1, jnp.where(ENV.action_mask(s), 0.0, -1e9))
        obs, s, r, d, _ = envs.AutoReset(ENV).step(k2, s, a, PARAMS)
        return s, (obs, r.individual, r.team)

    return jax.lax.scan(body, s, jax.random.split(key, n))[1]


def test_determinism_and_vmap_equivalence():
    keys = jax.random.split(jax.random.key(11), 3)
    batched_fn = jax.jit(jax.vmap(_rollout))
    batched, again = batched_fn(keys), batched_fn(keys)
    one = [jax.jit(_rollout)(k) for k in keys]
    for i in range(3):
        for b, a, o in zip(batched, again, one[i], strict=True):
            np.testing.assert_array_equal(b[i], a[i])
            # (vmapped and unbatched XLA programs round differently: over 50 steps the
            # cosines of slow players' directions drift by up to 6e-6)
            np.testing.assert_allclose(b[i], o, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("bad", ["continuous"])
def test_football_is_discrete_only(bad):
    with pytest.raises(ValueError, match="valid choices: discrete"):
        envs.make("football", action=bad)


# -- the measured mechanics -------------------------------------------------------------------


def test_rolling_ball_follows_the_fitted_deceleration():
    """v' = v - (0.0062 v^2 + 0.117) m/s per step above 2 m/s, then -0.16 m/s: from 30 m/s
    the next speeds are 24.303 and 20.5211... (worked by hand), and 1.0 -> 0.84."""
    from envs.football.physics import ball_flight

    ball, vel = jnp.array([10.0, 0.0, 0.0]), jnp.array([3.0, 0.0, 0.0])  # 30 m/s
    ball, vel = ball_flight(ball, vel, PARAMS)
    np.testing.assert_allclose(float(vel[0]) * 10, 30 - (0.0062 * 900 + 0.117), rtol=1e-5)
    np.testing.assert_allclose(float(ball[0]), 13.0, rtol=1e-6)
    v1 = 24.303
    _, vel = ball_flight(ball, vel, PARAMS)
    np.testing.assert_allclose(float(vel[0]) * 10, v1 - (0.0062 * v1 * v1 + 0.117), rtol=1e-5)
    _, slow = ball_flight(ball, jnp.array([0.1, 0.0, 0.0]), PARAMS)
    np.testing.assert_allclose(float(slow[0]) * 10, 0.84, rtol=1e-5)


def test_a_kick_waits_for_the_wind_up_and_is_lost_with_the_ball():
    s = place()
    s1, info, _, _ = play(s, [SHORT_PASS, IDLE, IDLE, IDLE], n=1)
    assert int(s1.owner) == 1 and info["passes"].sum() == 0 and int(s1.pending) > 0
    assert not np.asarray(ENV.action_mask(s1))[0, 9:13].any()  # no second kick meanwhile
    # A right defender on the ball during the wind-up takes it, and the kick never happens.
    right = [[0.51, 0.0], [0.35, -0.41], [0.4, -0.41], [0.45, -0.41]]
    s = place(right=right)
    s2, info, _, _ = play(s, [SHORT_PASS, IDLE, IDLE, IDLE], n=KICK,
                          params=PARAMS.replace(tackle_right=1.0, tackle_left=0.0))
    assert info["passes"].sum() == 0 and int(s2.owner) >= 5


def test_the_nearest_left_player_runs_to_a_loose_ball_whatever_his_action():
    """GRF's magnet: the RM, nearest to a loose ball behind him, runs back to it under idle
    and even while his sticky direction says right."""
    s = place(owner=-1, ball=[0.45, 0.2, 0.0], last_touch=jnp.int32(7),
              direction=jnp.array([0, RIGHT, 0, 0], jnp.int32))
    s = s.replace(pos=s.pos.at[2].set(jnp.array([0.5, 0.2]) * GRF_SCALE))
    before = float(s.pos[2, 0])
    s2, _, _, _ = play(s, [IDLE, RIGHT, IDLE, IDLE], n=3)
    assert float(s2.pos[2, 0]) < before - 0.5  # moved back toward the ball, in metres


# GRF 2.10.2's travel times (docs/football-engine-measurements.md, measured with
# tools/gfootball/measure.py): steps after the ball leaves the foot until it has covered 0.2 and
# 0.4 x-units, for a receiver 0.62 x-units ahead (passes) and for a shot.
REAL_TRAVEL = {SHORT_PASS: (5, 9), 9: (5, 9.5), HIGH_PASS: (5, 11), SHOT: (5, 11)}


@pytest.mark.parametrize("action", sorted(REAL_TRAVEL))
def test_pass_and_shot_travel_times_match_the_real_engine(action):
    s = place(left=[[0.3, 0.0], [0.92, 0.0], [0.1, -0.3], [0.1, 0.3]])
    x0, left_at, reached = None, None, {}
    for t in range(40):
        _, s, _, _, _ = STEP(jax.random.key(t), s, jnp.array([action if t == 0 else IDLE,
                                                              IDLE, IDLE, IDLE]), PARAMS)
        if left_at is None and int(s.owner) < 0:
            left_at, x0 = t, float(s.ball[0]) - float(s.ball_vel[0])  # where it was kicked
        if left_at is not None:
            moved = (float(s.ball[0]) - x0) / 54.4
            for d in (0.2, 0.4):
                if moved >= d and d not in reached:
                    reached[d] = t - left_at + 1
    assert left_at == (PARAMS.high_pass_delay if action == HIGH_PASS else PARAMS.kick_delay) - 1
    # Within 3 steps. Measured here: short and long passes and the shot take 4 and 8 steps,
    # the high pass 5 and 10, against GRF's 5 and 9 to 11: the JAX ball runs a step ahead
    # (GRF reports a 5-frame average of its ball), the shot 3 steps at 0.4 (GRF's slows sooner).
    for d, real in zip((0.2, 0.4), REAL_TRAVEL[action], strict=True):
        assert abs(reached[d] - real) <= 3, (action, d, reached, real)


# -- issue 51's mechanisms, hand-worked -----------------------------------------------------


def test_bodies_are_pushed_apart_to_the_gap():
    from envs.football.physics import separate

    pos = jnp.array([[0.0, 0.0], [0.2, 0.0], [10.0, 10.0]])
    out = np.asarray(separate(pos, 0.72))
    # each of the pair moves half the 0.52 m overlap along the line between them
    np.testing.assert_allclose(out[0], [-0.26, 0.0], atol=1e-6)
    np.testing.assert_allclose(out[1], [0.46, 0.0], atol=1e-6)
    np.testing.assert_allclose(out[2], [10.0, 10.0])


def test_a_lofted_ball_lands_on_its_parabola_then_rolls():
    from envs.football.physics import ball_flight, roll

    ball, vel = jnp.zeros(3), jnp.array([2.0, 0.0, 0.29])  # 20 m/s, rising at 2.9 m/s
    heights, speeds = [], []
    for _ in range(30):
        ball, vel = ball_flight(ball, vel, PARAMS)
        heights.append(float(ball[2]))
        speeds.append(float(jnp.linalg.norm(vel[:2])) * 10.0)
    # the exact parabola: up 2.9^2 / (2 g) = 0.429 m, down after 2 x 2.9 / g = 0.59 s
    assert abs(max(heights[:6]) - 2.9**2 / (2 * 9.81)) < 0.01
    assert heights[5] == 0.0 and heights[4] > 0.0
    # one bounce at 0.62 x 2.9 - 0.6 = 1.2 m/s, the next below 0.5 m/s: then it rolls
    assert all(h == 0.0 for h in heights[12:])
    for a, b in zip(speeds[12:-1], speeds[13:], strict=True):
        assert abs(b - float(roll(a, PARAMS))) < 1e-3


def test_the_receiver_rating_follows_the_passers_direction():
    from envs.football.env import pass_receiver

    # CF (player 1) at x 30 m; RM 5 m behind him; LB ahead and 5 m across; RB far away.
    left = np.array([[30.0, 0.0], [25.0, 0.0], [35.0, 5.0], [30.0, 30.0]]) / np.asarray(GRF_SCALE)
    back = place(left=left, owner=1, direction=jnp.array([LEFT, 0, 0, 0]))
    # running back (direction left): the point 80 m along it is 4 m from the keeper at
    # -54 m: rating 0.8 (4/70)^0.8 + 0 = 0.08, against RM's 0.8 (75 m off, clipped) + 0
    assert int(pass_receiver(back, jnp.int32(1), PARAMS)) == 0
    ahead = back.replace(direction=jnp.array([RIGHT, 0, 0, 0]))
    # running forward: LB 75 m from the point (0.8) and 45 degrees off (0.25) beats RM and
    # the keeper, both straight behind (0.8 + 1.0)
    assert int(pass_receiver(ahead, jnp.int32(1), PARAMS)) == 3


def test_a_shot_turns_at_most_shot_turn_from_the_shooters_direction():
    # CF out wide at (0.75, -0.3), running right (+x), shoots: the goal is ~60 degrees off his
    # direction, so the shot leaves at shot_turn = 0.314 rad (0.1 pi) toward it (no error
    # drawn).
    s = place(left=[[0.75, -0.3], [0.5, 0.2], [0.4, -0.2], [0.4, 0.3]], owner=1,
              direction=jnp.array([RIGHT, 0, 0, 0]))
    params = PARAMS.replace(shot_error=0.0)
    for t in range(KICK + 1):
        before = s
        _, s, _, _, info = STEP(jax.random.key(t), s, jnp.array([SHOT if t == 0 else IDLE,
                                                              IDLE, IDLE, IDLE]), params)
        if float(info["shots"]) == 1.0:
            break
    assert float(info["shots"]) == 1.0 and int(before.owner) == 1
    v = np.asarray(s.ball_vel[:2])
    assert abs(np.arctan2(v[1], v[0]) - 0.314) < 1e-5


def test_the_left_team_stands_behind_halfway_at_the_right_teams_free_kick():
    right = [[0.7, -0.4], [0.6, -0.4], [0.55, 0.4], [0.5, 0.4]]
    s = place(left=[[0.6, 0.0], [0.85, 0.02], [0.3, -0.3], [0.3, 0.3]], right=right)
    sure = PARAMS.replace(receive_left=1.0, receive_target=1.0)  # the offside RM takes it
    for t in range(40):
        _, s, _, _, _ = STEP(jax.random.key(t), s, jnp.array([HIGH_PASS if t == 0 else IDLE,
                                                              IDLE, IDLE, IDLE]), sure)
        if int(s.game_mode) == FREE_KICK:
            break
    assert int(s.game_mode) == FREE_KICK and int(s.owner) >= 6
    np.testing.assert_allclose(np.asarray(to_grf(s.pos[1:5])), np.asarray(PARAMS.free_kick_left),
                               atol=1e-5)
