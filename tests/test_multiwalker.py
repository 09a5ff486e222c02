"""Multiwalker approximation: observation layout, rewards and episode ends on hand-placed
states, the solver's physical properties, reference behaviours, batching and drawing.

Expected values are worked out here from the constants of the authors' fork (github.com/
MDrW/ICML2022-IRAT, ``irat_code/envs/sisl/walker/multi_walker.py``) and physics, never read
back from the env. The comparison with a real engine (Box2D) is in
``test_multiwalker_box2d.py``; docs/multiwalker-engines.md says why it is Box2D.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.multiwalker import env as mw
from envs.multiwalker import physics

STAND = jnp.array([-0.3, -0.1, 0.3, -0.1])


@functools.cache
def _env():
    return envs.make("multiwalker")


@functools.cache
def _jit_step():
    env, _ = _env()
    return jax.jit(env.step)


@functools.cache
def _jit_physics(n_steps):
    env, p = _env()

    def run(s, actions):
        def body(s, a):
            s = env.physics_step(s, a, p)
            return s, s

        return jax.lax.scan(body, s, actions)

    return jax.jit(run)


def _reset(seed=0):
    env, p = _env()
    return env.reset(jax.random.PRNGKey(seed), p)


def hold(s):
    """A servo toward a standing pose with the legs spread, ``a = 10 err - 0.5 speed``."""
    return jnp.clip(10.0 * (STAND - s.q[:, 3:]) - 0.5 * s.qd[:, 3:], -1.0, 1.0)


def standing_state(env, p):
    """Reset state with the joints in STAND and the feet on the ground, at rest."""
    _, s = env.reset(jax.random.PRNGKey(0), p)
    s = s.replace(q=s.q.at[:, 3:].set(STAND), qd=jnp.zeros_like(s.qd))
    (feet,) = env._chains(p, ("feet",))
    fpos, _, _ = physics.chain_kinematics(s.q[0], s.qd[0], feet)
    dy = p.terrain_height - fpos[:, 1].min()
    q = s.q.at[:, 1].add(dy)
    return s.replace(q=q, pkg=s.pkg.at[1].set(q[0, 1] + 34 / 30))  # package leg_h above hulls


# ----------------------------------------------------------------------------------------
# API, registry, observation layout
# ----------------------------------------------------------------------------------------


def test_registry_and_shapes():
    env, p = _env()
    assert "multiwalker" in envs.names()
    assert env.n_agents == 2 and env.obs_dim == 71 and env.action_dim == 4
    assert env.action_shape() == (2, 4)
    assert p.max_steps == 500 and p.dt == pytest.approx(0.02)
    obs, s = _reset()
    assert obs.shape == (2, 71) and obs.dtype == jnp.float32
    assert env.global_state(obs).shape == (142,)
    a = env.sample_actions(jax.random.PRNGKey(1))
    assert a.shape == (2, 4) and float(jnp.abs(a).max()) <= 1.0


def test_discrete_actions_rejected_with_valid_choice():
    with pytest.raises(ValueError, match="continuous"):
        envs.make("multiwalker", action="discrete")


def test_reference_masses():
    env, p = _env()
    masses, _, m_pkg, _ = env._mass_props(p)
    # Reference table: hull 5.422, upper leg 0.302, lower leg 0.242, package 3.048 kg.
    np.testing.assert_allclose(np.asarray(masses), [5.422, 0.302, 0.242, 0.302, 0.242], atol=2e-3)
    assert float(m_pkg) == pytest.approx(3.048, abs=2e-3)


# The pose the fork's reset leaves, measured with Box2D 2.3.10 on the fork's scene: hull origin
# 5.732 m with the lowest foot corner 0.037 m up (Box2D rests 0.015 m of polygon skin above the
# ground, which point contacts do not have), joints (hip1, knee1, hip2, knee2) and joint speeds.
B2D_RESET_HULL_Y = 5.732 - 0.015
B2D_RESET_JOINTS = [0.436, -0.885, 0.339, -0.884]
B2D_RESET_SPEEDS = [0.265, -0.502, 0.283, -0.538]


def test_reset_observation_layout():
    env, p = _env()
    obs, s = _reset()
    obs, q = np.asarray(obs), np.asarray(s.q)
    # Walkers at x = 4.667 + i * 4.667, hull level, in the crouch the fork's reset leaves.
    np.testing.assert_allclose(q[:, 0], [14 / 3, 28 / 3], atol=1e-5)
    np.testing.assert_allclose(q[:, 1], B2D_RESET_HULL_Y, atol=5e-3)
    np.testing.assert_allclose(q[:, 3:], [B2D_RESET_JOINTS] * 2, atol=2e-3)
    np.testing.assert_allclose(np.asarray(s.qd[:, 3:]), [B2D_RESET_SPEEDS] * 2, atol=2e-3)
    np.testing.assert_allclose(obs[:, 0], 0.0, atol=1e-7)  # hull angle
    np.testing.assert_allclose(obs[:, 4], 0.436, atol=2e-3)  # hip1
    np.testing.assert_allclose(obs[:, 5], 0.265 / 4, atol=1e-3)  # hip1 speed / 4
    np.testing.assert_allclose(obs[:, 6], 1 - 0.885, atol=2e-3)  # knee1 + 1
    np.testing.assert_allclose(obs[:, 7], -0.502 / 6, atol=1e-3)  # knee1 speed / 6
    np.testing.assert_allclose(obs[:, 9], 0.339, atol=2e-3)  # hip2
    # Feet hang 2.2 cm up, just past the 2 cm contact distance: no ground contact yet (Box2D's
    # flags also go off at the first step, the feet rising 3.5 cm after the reset snap).
    np.testing.assert_array_equal(obs[:, [8, 13]], 0.0)
    # Lidar: fraction = hull height / (cos(0.15 k) * 160/30), clipped to 1.
    h = q[0, 1] - 400 / 30 / 4
    want = np.minimum(h / (np.cos(0.15 * np.arange(10)) * 160 / 30), 1.0)
    np.testing.assert_allclose(obs[0, 14:24], want, rtol=1e-5)
    # Neighbours over the package length 9.143 m (zeros where there is none), noise 1e-3.
    lp = 240 / 30 * 2 / 1.75
    np.testing.assert_array_equal(obs[0, 24:26], 0.0)
    np.testing.assert_array_equal(obs[1, 26:28], 0.0)
    np.testing.assert_allclose(obs[0, 26:28], [(28 / 3 - 14 / 3) / lp, 0.0], atol=5e-3)
    np.testing.assert_allclose(obs[1, 24:26], [-(28 / 3 - 14 / 3) / lp, 0.0], atol=5e-3)
    # Package at x = 7, y = TERRAIN_HEIGHT + 3 LEG_H = 6.733 m.
    dy = (400 / 30 / 4 + 3 * 34 / 30 - B2D_RESET_HULL_Y) / lp
    np.testing.assert_allclose(obs[0, 28:30], [(7 - 14 / 3) / lp, dy], atol=5e-3)
    np.testing.assert_allclose(obs[1, 28:30], [(7 - 28 / 3) / lp, dy], atol=5e-3)
    # One-hot ids in the fork's 40 slots.
    np.testing.assert_array_equal(obs[:, 31:], np.eye(2, 40))


def test_observation_noise_comes_from_the_key():
    env, p = _env()
    _, s = _reset()
    a = np.asarray(env.observe(jax.random.PRNGKey(1), s, p))
    b = np.asarray(env.observe(jax.random.PRNGKey(2), s, p))
    noisy = np.zeros(71, bool)
    noisy[[26, 27, 28, 29, 30]] = True
    np.testing.assert_array_equal(a[0, ~noisy], b[0, ~noisy])
    d = a[0, noisy] - b[0, noisy]
    assert np.all(d != 0) and np.all(np.abs(d) < 1e-2)
    # The same key gives the same observation.
    np.testing.assert_array_equal(a, np.asarray(env.observe(jax.random.PRNGKey(1), s, p)))


# ----------------------------------------------------------------------------------------
# Rewards and episode ends (the fork's split)
# ----------------------------------------------------------------------------------------


def test_reward_split_on_a_quiet_step():
    env, p = _env()
    _, s = _reset()
    obs, s1, r, done, info = _jit_step()(jax.random.PRNGKey(0), s, jnp.zeros((2, 4)), p)
    q0, q1 = np.asarray(s.q), np.asarray(s1.q)
    want_ind = (
        -5 * np.abs(q1[:, 2]) + 5 * np.abs(q0[:, 2]) + 5 * (q1[:, 0] - q0[:, 0])
    )
    np.testing.assert_allclose(np.asarray(r.individual), want_ind, atol=1e-6)
    want_team = 130 / 30 * (float(s1.pkg[0]) - float(s.pkg[0]))
    assert float(r.team) == pytest.approx(want_team, abs=1e-6)
    assert not bool(done.terminated) and not bool(done.truncated)


def test_fall_costs_the_walker_and_ends_the_episode():
    env, p = _env()
    _, s = _reset()
    # Walker 1 upside down (legs up), its hull top 1 cm above the ground: a fall.
    s = s.replace(q=s.q.at[1, 1].set(p.terrain_height + 9 / 30 + 0.01).at[1, 2].set(math.pi))
    _, _, r, done, info = _jit_step()(jax.random.PRNGKey(0), s, jnp.zeros((2, 4)), p)
    assert bool(done.terminated)
    np.testing.assert_array_equal(np.asarray(info["fallen"]), [False, True])
    assert not bool(info["dropped"])
    # The fall is an individual -5 on walker 1; the team gets no fall penalty.
    assert float(r.individual[1]) < -4.5 and float(r.individual[0]) > -0.5
    # Upside down is no change of |hull angle| shaping beyond the step's own rotation.
    assert float(r.team) > -1.0


def test_drop_costs_the_team_50():
    env, p = _env()
    _, s = _reset()
    s = s.replace(pkg=s.pkg.at[1].set(p.terrain_height + 10 / 30 / 2 + 0.005))
    _, s1, r, done, info = _jit_step()(jax.random.PRNGKey(0), s, jnp.zeros((2, 4)), p)
    assert bool(done.terminated) and bool(info["dropped"])
    want = -50 + 130 / 30 * (float(s1.pkg[0]) - float(s.pkg[0]))
    assert float(r.team) == pytest.approx(want, abs=1e-4)


def test_finish_line_is_the_last_walker_past_18_67m():
    env, p = _env()
    assert float(env.finish_x(p)) == pytest.approx(40 * 14 / 30)
    _, s = _reset()
    shift = jnp.array([0.0, 18.7 - 28 / 3])  # only the last walker crosses
    s = s.replace(q=s.q.at[:, 0].add(shift))
    _, _, r, done, info = _jit_step()(jax.random.PRNGKey(0), s, jnp.zeros((2, 4)), p)
    assert bool(done.terminated) and bool(info["finished"])


def test_time_limit_truncates():
    env, p = _env()
    _, s = _reset()
    s = s.replace(t=jnp.int32(499))
    _, _, _, done, _ = _jit_step()(jax.random.PRNGKey(0), s, jnp.zeros((2, 4)), p)
    assert bool(done.truncated) and not bool(done.terminated)


# ----------------------------------------------------------------------------------------
# Solver properties
# ----------------------------------------------------------------------------------------


def _momentum(env, p, s, w):
    """Linear momentum [2] and angular momentum about the origin of walker ``w``."""
    masses, inertias, _, _ = (np.asarray(x, np.float64) for x in env._mass_props(p))
    (com,) = env._chains(p, ("com",))
    pos, jac, _ = physics.chain_kinematics(s.q[w], s.qd[w], com)
    vel = np.einsum("kdi,i->kd", np.asarray(jac, np.float64), np.asarray(s.qd[w], np.float64))
    pos = np.asarray(pos, np.float64)
    omega = np.asarray(mw.physics.SEG_ANGLES, np.float64) @ np.asarray(s.qd[w, 2:], np.float64)
    lin = (masses[:, None] * vel).sum(0)
    ang = (masses * (pos[:, 0] * vel[:, 1] - pos[:, 1] * vel[:, 0]) + inertias * omega).sum()
    return lin, ang


def test_free_flight_conserves_momentum_and_package_falls_freely():
    """High in the air nothing touches: walkers keep horizontal and angular momentum (about
    their centre of mass, gravity adds none), the package follows semi-implicit Euler."""
    env, p = _env()
    _, s = _reset()
    rng = np.random.default_rng(0)
    qd = np.concatenate(
        [rng.uniform(-2, 2, (2, 3)), rng.uniform(-0.5, 0.5, (2, 4))], axis=1
    ).astype(np.float32)
    q = s.q.at[:, 1].add(20.0).at[:, 3:].set(jnp.array([0.1, -0.8, 0.3, -0.9]))
    s = s.replace(q=q, qd=jnp.asarray(qd), pkg=s.pkg.at[1].add(60.0))
    n = 10
    s_end, traj = _jit_physics(n)(s, jnp.zeros((n, 2, 4)))
    # Stay inside the joint limits, so only gravity acts.
    assert np.all(np.asarray(traj.q[:, :, [4, 6]]) < -0.15)
    for w in range(2):
        lin0, _ = _momentum(env, p, s, w)
        lin1, _ = _momentum(env, p, s_end, w)
        m_tot = 5.422 + 2 * 0.302 + 2 * 0.242
        # Semi-implicit Euler in reduced coordinates conserves them only to O(dt^2) a step.
        assert lin1[0] == pytest.approx(lin0[0], rel=0.02, abs=2e-2)
        assert lin1[1] == pytest.approx(lin0[1] - m_tot * 10 * n * 0.02, rel=0.02, abs=2e-2)
        # Angular momentum about the moving centre of mass.
        def l_com(state, w=w):
            lin, ang = _momentum(env, p, state, w)
            masses, _, _, _ = (np.asarray(x, np.float64) for x in env._mass_props(p))
            (com,) = env._chains(p, ("com",))
            pos = np.asarray(physics.chain_kinematics(state.q[w], state.qd[w], com)[0])
            c = (masses[:, None] * pos).sum(0) / masses.sum()
            return ang - (c[0] * lin[1] - c[1] * lin[0])

        assert l_com(s_end) == pytest.approx(l_com(s), rel=0.03, abs=2e-2)
    # Package: v_k = -10 k dt, y_k = y_0 - 10 dt^2 k (k + 1) / 2.
    dt = 0.02
    assert float(s_end.pkg_d[1]) == pytest.approx(-10 * n * dt, rel=1e-5)
    assert float(s_end.pkg[1]) == pytest.approx(
        float(s.pkg[1]) - 10 * dt**2 * n * (n + 1) / 2, abs=1e-4
    )


def test_full_motor_reaches_its_speed_in_the_air():
    """A hip motor with |a| = 1 (80 N m) drives a light leg to 4 rad/s within a step or two,
    the velocity servo of Box2D; a small |a| caps the torque and it accelerates slowly."""
    env, p = _env()
    _, s = _reset()
    s = s.replace(q=s.q.at[:, 1].add(20.0), pkg=s.pkg.at[1].add(60.0))
    a = jnp.zeros((3, 2, 4)).at[:, :, 0].set(jnp.array([1.0, 0.01])[None, :])
    _, traj = _jit_physics(3)(s, a)
    hip_speed = np.asarray(traj.qd[:, :, 3] - 0.0)
    assert hip_speed[1, 0] == pytest.approx(4.0, abs=0.05)
    # 0.8 N m on the leg pair for 2 steps: far below 4 rad/s.
    assert abs(hip_speed[1, 1]) < 1.0


# ----------------------------------------------------------------------------------------
# Reference behaviours
# ----------------------------------------------------------------------------------------


def _policy_episode(policy, state, steps):
    env, p = _env()

    @jax.jit
    def run(state):
        def body(s, k):
            obs, s, r, done, info = env.step(k, s, policy(s), p)
            return s, (r.team, done.terminated, s.pkg, s.q)

        return jax.lax.scan(body, state, jax.random.split(jax.random.PRNGKey(0), steps))[1]

    return jax.tree.map(np.asarray, run(state))


def test_zero_action_collapse_falls_near_step_116():
    """The fork's walkers go limp under zero action: after 30 steps the hulls are at 5.25 m
    and the package at 5.73 m (the walkers crouched onto their knee limits), and the first
    fall ends the episode at step 116 (Box2D 2.3.10 on the fork's flat-ground scene: 114)."""
    _, s = _reset()
    team, term, pkg, q = _policy_episode(lambda s: jnp.zeros((2, 4)), s, 200)
    np.testing.assert_allclose(q[29, :, 1], 5.25, atol=0.05)
    assert float(pkg[29, 1]) == pytest.approx(5.73, abs=0.05)
    first = int(np.argmax(term)) + 1
    assert term.any() and 104 <= first <= 128, first


def test_package_rests_on_two_standing_walkers():
    env, p = _env()
    team, term, pkg, q = _policy_episode(hold, standing_state(env, p), 500)
    assert not term.any()
    y = pkg[:, 1]
    # Resting height: the package's centre lies half its height (5/30) above the mean of the
    # highest hull top vertex of each walker (vertices (-30, 9), (6, 9), (34, 1) px).
    top = np.array([[-30, 9], [6, 9], [34, 1]]) / 30
    th = q[:, :, 2:3]
    vy = q[:, :, 1:2] + np.sin(th) * top[:, 0] + np.cos(th) * top[:, 1]
    rest = vy.max(-1).mean(1) + 5 / 30
    gap = np.abs(y[100:] - rest[100:])
    assert np.median(gap) < 0.01 and np.quantile(gap, 0.98) < 0.03 and gap.max() < 0.06
    assert np.ptp(y[100:]) < 0.25  # the servo makes the walkers bob; no sinking or drop
    assert np.all(np.abs(pkg[:, 2]) < 0.05)
    # Joint limits hold within Baumgarte slack.
    assert np.all(q[:, :, [4, 6]] < -0.1 + 0.02)


def test_random_policy_episodes_match_the_reference_ranges():
    """Uniform random actions, measured as the reference was: auto-reset runs of 5,000 steps,
    no time limit (the fork has none), statistics over the episodes that end.

    Reference (the fork's physics, 3 x 5,000 steps): mean length 203, mean team return -4.9,
    4 of 46 episodes end by a drop (9 %). Box2D 2.3.10 on a re-creation of the fork's scene,
    16 x 5,000 steps, flat ground / grass: mean length 218 / 176, median 70 / 70, team return
    -5.1 / -4.0, drops 10.4 % / 8.9 %. Most episodes end by a fall within 50-110 steps; about
    one in ten lasts 300-2,000 steps, which carries the mean (and makes it noisy), so the median
    is bounded tightly and the mean loosely."""
    env, p = _env()
    p = p.replace(max_steps=0)
    auto = envs.AutoReset(env)
    batch, steps = 16, 5000

    @jax.jit
    def run(key):
        k0, k1 = jax.random.split(key)
        _, s = jax.vmap(auto.reset, in_axes=(0, None))(jax.random.split(k0, batch), p)

        def body(carry, k):
            s, ret, length = carry
            ka, ks = jax.random.split(k)
            a = jax.vmap(env.sample_actions)(jax.random.split(ka, batch))
            _, s, r, done, info = jax.vmap(auto.step, in_axes=(0, 0, 0, None))(
                jax.random.split(ks, batch), s, a, p
            )
            ret, length = ret + r.team, length + 1
            over = done.episode_over
            out = (over, ret, length, info["dropped"], done.truncated)
            return (s, jnp.where(over, 0.0, ret), jnp.where(over, 0, length)), out

        init = (s, jnp.zeros(batch), jnp.zeros(batch, jnp.int32))
        return jax.lax.scan(body, init, jax.random.split(k1, steps))[1]

    over, ret, length, dropped, trunc = (np.asarray(x) for x in run(jax.random.PRNGKey(0)))
    assert not trunc.any()
    n = over.sum()
    assert n > 150, n
    lengths, returns = length[over], ret[over]
    assert 60 <= np.median(lengths) <= 88, np.median(lengths)
    assert 130 <= lengths.mean() <= 320, lengths.mean()
    assert np.quantile(lengths, 0.1) >= 40, np.quantile(lengths, 0.1)
    assert -9.0 <= returns.mean() <= -2.5, returns.mean()
    assert 0.04 <= dropped[over].mean() <= 0.18, dropped[over].mean()


# ----------------------------------------------------------------------------------------
# Batching, determinism, drawing
# ----------------------------------------------------------------------------------------


def test_vmap_matches_single_steps_and_is_deterministic():
    env, p = _env()
    keys = jax.random.split(jax.random.PRNGKey(3), 3)
    obs, s = jax.vmap(env.reset, in_axes=(0, None))(keys, p)
    a = jax.vmap(env.sample_actions)(keys)
    step = _jit_step()
    v_out = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))(keys, s, a, p)
    for i in range(3):
        s_i = jax.tree.map(lambda x, i=i: x[i], s)
        one = step(keys[i], s_i, a[i], p)
        again = step(keys[i], s_i, a[i], p)
        for x, y, z in zip(
            jax.tree.leaves(one), jax.tree.leaves(again), jax.tree.leaves(v_out), strict=True
        ):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
            np.testing.assert_allclose(np.asarray(x), np.asarray(z[i]), rtol=1e-5, atol=1e-5)
    assert not np.allclose(np.asarray(obs[0]), np.asarray(obs[1]))


def test_draw_one_frame():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env, p = _env()
    _, s = _reset()
    fig, ax = plt.subplots()
    env.draw(ax, s, p)
    # 2 walkers x (4 legs + hull) + package.
    assert len(ax.patches) == 11
    x_lo, x_hi = ax.get_xlim()
    assert x_lo < 14 / 3 - 1 and x_hi > 28 / 3 + 1
    y_lo, y_hi = ax.get_ylim()
    assert y_lo < p.terrain_height < float(s.pkg[1]) < y_hi
    fig.canvas.draw()
    plt.close(fig)
    assert math.isfinite(x_lo)
