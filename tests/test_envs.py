"""Scenario tests: rewards, observations, episode ends, action types, batching and the registry.

Expected values are worked out here from hand-placed states and the reference formulas
of the authors' MPE scenarios (github.com/MDrW/ICML2022-IRAT), never read back from the env.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.core import discrete_to_force
from envs.mpe.base import ParticleState
from envs.mpe.predator_prey import PredatorPreyState
from envs.mpe.spread import SpreadState

SCENARIOS = ("predator_prey", "predator_prey_positive", "spread", "attack")
OBS_DIM = {"predator_prey": 24, "predator_prey_positive": 24, "spread": 20, "attack": 14}
N_AGENTS = {"predator_prey": 5, "predator_prey_positive": 5, "spread": 4, "attack": 3}


def _state(name, pos, vel=None, t=0, visited=None):
    """A state dataclass built directly from hand-placed positions (entity order as the env)."""
    pos = jnp.asarray(pos, jnp.float32)
    vel = jnp.zeros_like(pos) if vel is None else jnp.asarray(vel, jnp.float32)
    t = jnp.int32(t)
    if name.startswith("predator_prey"):
        return PredatorPreyState(pos=pos, vel=vel, t=t, prey_target=jnp.zeros((2, 2)))
    if name == "spread":
        visited = jnp.zeros(2, bool) if visited is None else jnp.asarray(visited, bool)
        return SpreadState(pos=pos, vel=vel, t=t, visited=visited)
    return ParticleState(pos=pos, vel=vel, t=t)


def _norm(a, b):
    return float(np.linalg.norm(np.asarray(a, np.float64) - np.asarray(b, np.float64)))


# ----------------------------------------------------------------------------------------
# Predator-prey rewards
# ----------------------------------------------------------------------------------------

PRED_FAR = [(-0.8, -0.8), (0.5, -0.5)]
OBSTACLES = [(-0.5, 0.6), (0.6, -0.9)]


def _pp_rewards(name, predators, preys):
    env, params = envs.make(name)
    s = _state(name, list(predators) + list(preys) + OBSTACLES)
    rewards, terminated, _, info = env.rewards(s, s, params)
    return np.asarray(rewards.individual), float(rewards.team), bool(terminated), info


def _pp_expected_individual(predators, preys, positive):
    out = []
    for p in predators:
        d = [_norm(p, q) for q in preys]
        hits = sum(di < 0.075 + 0.05 for di in d)
        shaping = 1.0 / (0.05 + min(d)) if positive else -0.1 * min(d)
        out.append(shaping + 5.0 * hits)
    return np.array(out)


def test_predator_prey_two_hunters_catch_one_prey():
    preys = [(0.0, 0.0), (0.8, 0.8)]
    # Predators 0 and 1 touch prey 0 (distance 0.1 < 0.125); predator 2 alone touches prey 1.
    predators = [(0.1, 0.0), (-0.1, 0.0), (0.8, 0.9)] + PRED_FAR
    ind, team, terminated, info = _pp_rewards("predator_prey", predators, preys)
    assert team == pytest.approx(20.0)
    assert not terminated
    assert int(info["catches"]) == 1
    # Hitting predators: -0.1 * 0.1 + 5.
    np.testing.assert_allclose(ind[:3], [4.99, 4.99, 4.99], atol=1e-6)
    # Predator 3 at (-0.8, -0.8): nearest prey is (0, 0).
    assert ind[3] == pytest.approx(-0.1 * math.hypot(0.8, 0.8), abs=1e-6)
    np.testing.assert_allclose(ind, _pp_expected_individual(predators, preys, False), atol=1e-6)


def test_predator_prey_lone_hunter_and_double_catch():
    preys = [(0.0, 0.0), (0.8, 0.8)]
    # Every prey touched by exactly one predator: no team reward.
    alone = [(0.1, 0.0), (0.3, 0.3), (0.8, 0.9)] + PRED_FAR
    ind, team, _, _ = _pp_rewards("predator_prey", alone, preys)
    assert team == 0.0
    np.testing.assert_allclose(ind[[0, 2]], [4.99, 4.99], atol=1e-6)
    # Predators just outside the touch radius (0.13 > 0.125): no hit.
    near_miss = [(0.13, 0.0), (-0.13, 0.0), (0.8, 0.93)] + PRED_FAR
    ind, team, _, _ = _pp_rewards("predator_prey", near_miss, preys)
    assert team == 0.0
    np.testing.assert_allclose(ind[:3], [-0.013, -0.013, -0.013], atol=1e-6)
    # Both preys touched by two predators: 2 x 20.
    both = [(0.1, 0.0), (-0.1, 0.0), (0.8, 0.9), (0.8, 0.7), (0.5, -0.5)]
    ind, team, _, info = _pp_rewards("predator_prey", both, preys)
    assert team == pytest.approx(40.0)
    assert int(info["catches"]) == 2
    np.testing.assert_allclose(ind[:4], [4.99] * 4, atol=1e-6)
    # One predator touching both preys at once gets 5 per prey.
    preys_close = [(0.0, 0.0), (0.1, 0.0)]
    middle = [(0.05, 0.0), (3.0, 3.0), (-3.0, 3.0), (3.0, -3.0), (-3.0, -3.0)]
    ind, team, _, _ = _pp_rewards("predator_prey", middle, preys_close)
    assert team == 0.0
    assert ind[0] == pytest.approx(-0.1 * 0.05 + 10.0, abs=1e-6)


def test_predator_prey_positive_individual():
    preys = [(0.0, 0.0), (0.8, 0.8)]
    predators = [(0.1, 0.0), (-0.1, 0.0), (0.8, 0.9)] + PRED_FAR
    ind, team, _, _ = _pp_rewards("predator_prey_positive", predators, preys)
    assert team == pytest.approx(20.0)
    # 1 / (0.05 + 0.1) + 5 for the hitting predators.
    np.testing.assert_allclose(ind[:3], [1 / 0.15 + 5] * 3, rtol=1e-5)
    assert ind[3] == pytest.approx(1.0 / (0.05 + math.hypot(0.8, 0.8)), rel=1e-5)
    np.testing.assert_allclose(ind, _pp_expected_individual(predators, preys, True), rtol=1e-5)


# ----------------------------------------------------------------------------------------
# Spread rewards
# ----------------------------------------------------------------------------------------

LANDMARKS = [(0.2, 0.3), (-0.6, -0.4)]


def _spread_rewards(agents, visited):
    env, params = envs.make("spread")
    s = _state("spread", list(agents) + LANDMARKS, visited=visited)
    rewards, terminated, new_s, info = env.rewards(s, s, params)
    assert not bool(terminated)
    return np.asarray(rewards.individual), float(rewards.team), np.asarray(new_s.visited)


def test_spread_single_agent_discovers_nothing():
    agents = [(0.25, 0.3), (0.9, 0.9), (-0.9, 0.9), (0.9, -0.9)]
    ind, team, visited = _spread_rewards(agents, [False, False])
    assert team == 0.0
    assert not visited.any()
    assert ind[0] == pytest.approx(-0.05, abs=1e-6)


def test_spread_discovery_once_and_individual_flags():
    # Agents 0 and 1 are within 0.13 of landmark 0 (0.05 and 0.12 away); 2 and 3 far.
    agents = [(0.25, 0.3), (0.2, 0.18), (0.9, 0.9), (0.9, -0.9)]
    d_l1 = [_norm(a, LANDMARKS[1]) for a in agents]
    d_l0 = [_norm(a, LANDMARKS[0]) for a in agents]
    ind, team, visited = _spread_rewards(agents, [False, False])
    assert team == pytest.approx(10.0)
    np.testing.assert_array_equal(visited, [True, False])
    # Individual reward from the flags *before* the discovery: nearest of both landmarks.
    np.testing.assert_allclose(ind, -np.minimum(d_l0, d_l1), atol=1e-6)
    assert ind[0] == pytest.approx(-0.05, abs=1e-6)

    # Next step, both still there: no second payment; landmark 0 no longer counts.
    ind, team, visited = _spread_rewards(agents, [True, False])
    assert team == 0.0
    np.testing.assert_array_equal(visited, [True, False])
    np.testing.assert_allclose(ind, -np.asarray(d_l1), atol=1e-6)

    # Both landmarks visited: individual reward is 0.
    ind, team, _ = _spread_rewards(agents, [True, True])
    assert team == 0.0
    np.testing.assert_array_equal(ind, 0.0)


def test_spread_two_discoveries_in_one_step():
    agents = [(0.25, 0.3), (0.15, 0.3), (-0.55, -0.4), (-0.65, -0.4)]
    ind, team, visited = _spread_rewards(agents, [False, False])
    assert team == pytest.approx(20.0)
    np.testing.assert_array_equal(visited, [True, True])
    np.testing.assert_allclose(ind, [-0.05] * 4, atol=1e-6)
    # The agent-landmark threshold is 0.1 + 0.03: at 0.14 nobody discovers anything.
    agents = [(0.34, 0.3), (0.06, 0.3), (0.9, 0.9), (0.9, -0.9)]
    _, team, visited = _spread_rewards(agents, [False, False])
    assert team == 0.0 and not visited.any()


def test_spread_step_pays_once_end_to_end():
    env, params = envs.make("spread")
    # Agents 0.1 apart (> 2 x 0.03, so no contact force), both 0.05 from landmark 0.
    agents = [(0.15, 0.3), (0.25, 0.3), (0.9, 0.9), (0.9, -0.9)]
    s = _state("spread", agents + LANDMARKS)
    zero = jnp.zeros((4, 2))
    step = jax.jit(env.step)
    _, s1, r1, d1, _ = step(jax.random.PRNGKey(0), s, zero, params)
    _, s2, r2, d2, _ = step(jax.random.PRNGKey(1), s1, zero, params)
    np.testing.assert_allclose(np.asarray(s2.pos), np.asarray(s.pos), atol=1e-6)
    assert float(r1.team) == pytest.approx(10.0)
    assert float(r2.team) == 0.0
    d_l1 = [_norm(a, LANDMARKS[1]) for a in agents]
    np.testing.assert_allclose(np.asarray(r2.individual), -np.asarray(d_l1), atol=1e-5)
    assert int(s2.t) == 2 and not bool(d2.terminated) and not bool(d2.truncated)


# ----------------------------------------------------------------------------------------
# Attack rewards
# ----------------------------------------------------------------------------------------

TARGET = (0.3, -0.2)


def _ring(radius, angles_deg):
    return [
        (TARGET[0] + radius * math.cos(math.radians(a)),
         TARGET[1] + radius * math.sin(math.radians(a)))
        for a in angles_deg
    ]


def _attack_rewards(agents, **overrides):
    env, params = envs.make("attack", **overrides)
    s = _state("attack", list(agents) + [TARGET])
    rewards, terminated, _, info = env.rewards(s, s, params)
    return np.asarray(rewards.individual), float(rewards.team), bool(terminated)


def test_attack_success():
    # All three 0.1 from the landmark (< 0.12), pairwise 0.1 * sqrt(3) = 0.173 apart (< 0.2).
    agents = _ring(0.1, [0, 120, 240])
    ind, team, terminated = _attack_rewards(agents)
    assert team == pytest.approx(20.0)
    assert terminated
    # -distance - (itself + two overlapping teammates).
    np.testing.assert_allclose(ind, [-0.1 - 3.0] * 3, atol=1e-6)
    ind, _, _ = _attack_rewards(agents, count_self_collision=False)
    np.testing.assert_allclose(ind, [-0.1 - 2.0] * 3, atol=1e-6)


def test_attack_two_of_three():
    agents = _ring(0.1, [0, 120]) + [(TARGET[0] + 0.7, TARGET[1])]
    ind, team, terminated = _attack_rewards(agents)
    assert team == 0.0
    assert not terminated
    np.testing.assert_allclose(ind, [-0.1 - 2.0, -0.1 - 2.0, -0.7 - 1.0], atol=1e-6)
    # Just outside the landmark radius (0.125 > 0.12) for one agent: no success.
    agents = _ring(0.1, [0, 120]) + _ring(0.125, [240])
    _, team, terminated = _attack_rewards(agents)
    assert team == 0.0 and not terminated


def test_attack_success_end_to_end_with_autoreset():
    # Without contact forces the hand-placed agents stay put during the physics step.
    env, params = envs.make("attack", contact_force=0.0)
    s = _state("attack", _ring(0.1, [0, 120, 240]) + [TARGET], t=7)
    key = jax.random.PRNGKey(3)
    obs, s1, r, done, info = jax.jit(env.step)(key, s, jnp.zeros((3, 2)), params)
    assert bool(done.terminated) and not bool(done.truncated)
    assert float(r.team) == pytest.approx(20.0)
    assert bool(info["success"])

    auto = envs.AutoReset(env)
    obs_a, s_a, r_a, done_a, info_a = jax.jit(auto.step)(key, s, jnp.zeros((3, 2)), params)
    assert bool(done_a.terminated)
    k_step, k_reset = jax.random.split(key)
    raw_obs = jax.jit(env.step)(k_step, s, jnp.zeros((3, 2)), params)[0]
    reset_obs, reset_state = jax.jit(env.reset)(k_reset, params)
    np.testing.assert_allclose(np.asarray(info_a["final_obs"]), np.asarray(raw_obs), atol=1e-6)
    np.testing.assert_allclose(np.asarray(obs_a), np.asarray(reset_obs), atol=1e-6)
    np.testing.assert_allclose(np.asarray(s_a.pos), np.asarray(reset_state.pos), atol=1e-6)
    assert int(s_a.t) == 0
    assert float(r_a.team) == pytest.approx(20.0)


# ----------------------------------------------------------------------------------------
# Rewards are computed on the post-step state (end to end, random motion)
# ----------------------------------------------------------------------------------------


def _numpy_rewards(name, pos, visited):
    """The reference formulas in numpy, on positions ``pos``; returns (individual, team)."""
    pos = np.asarray(pos, np.float64)
    if name.startswith("predator_prey"):
        pred, prey = pos[:5], pos[5:7]
        d = np.linalg.norm(pred[:, None] - prey[None], axis=-1)
        hit = d < 0.125
        shaping = 1 / (0.05 + d.min(1)) if name.endswith("positive") else -0.1 * d.min(1)
        return shaping + 5 * hit.sum(1), 20.0 * np.sum(hit.sum(0) >= 2)
    if name == "spread":
        ag, lm = pos[:4], pos[4:]
        d = np.linalg.norm(ag[:, None] - lm[None], axis=-1)
        ind = np.zeros(4) if visited.all() else -np.where(visited[None], np.inf, d).min(1)
        found = ((d < 0.13).sum(0) >= 2) & ~visited
        return ind, 10.0 * found.sum()
    ag, lm = pos[:3], pos[3]
    d = np.linalg.norm(ag - lm, axis=-1)
    touching = np.linalg.norm(ag[:, None] - ag[None], axis=-1) < 0.2
    return -d - touching.sum(1), 20.0 * float(np.all(d < 0.12))


@pytest.mark.parametrize("name", SCENARIOS)
def test_rewards_use_post_step_state(name):
    env, params = envs.make(name)
    step = jax.jit(env.step)
    key = jax.random.PRNGKey(11)
    _, s = env.reset(key, params)
    # Crowd the world so contacts, hits and discoveries can occur.
    s = s.replace(pos=s.pos * 0.15, vel=jax.random.normal(key, s.vel.shape) * 0.5)
    moved = 0.0
    for i in range(8):
        k_act, k_step = jax.random.split(jax.random.fold_in(key, i))
        prev = s
        a = 2.0 * env.sample_actions(k_act)
        _, s, r, _, _ = step(k_step, s, a, params)
        visited = np.asarray(prev.visited) if name == "spread" else None
        ind, team = _numpy_rewards(name, s.pos, visited)
        np.testing.assert_allclose(np.asarray(r.individual), ind, atol=1e-4)
        assert float(r.team) == pytest.approx(team)
        moved = max(moved, float(jnp.abs(s.pos - prev.pos).max()))
    assert moved > 0.01  # pre- and post-step rewards would differ


# ----------------------------------------------------------------------------------------
# Observations
# ----------------------------------------------------------------------------------------


def _rand_state(name, n_entities, seed):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-1, 1, (n_entities, 2))
    vel = rng.uniform(-1, 1, (n_entities, 2))
    return _state(name, pos, vel), pos.astype(np.float32), vel.astype(np.float32)


def test_predator_prey_observation_layout():
    env, params = envs.make("predator_prey")
    s, pos, vel = _rand_state("predator_prey", 9, 0)
    obs = np.asarray(env.observe(s, params))
    assert obs.shape == (5, 24) == (env.n_agents, env.obs_dim)
    for i in range(5):
        np.testing.assert_allclose(obs[i, 0:2], vel[i], atol=1e-6)
        np.testing.assert_allclose(obs[i, 2:4], pos[i], atol=1e-6)
        # Obstacles (entities 7, 8) relative to self.
        np.testing.assert_allclose(obs[i, 4:6], pos[7] - pos[i], atol=1e-6)
        np.testing.assert_allclose(obs[i, 6:8], pos[8] - pos[i], atol=1e-6)
        # The other 4 predators, then the 2 preys, in world order.
        others = [j for j in range(7) if j != i]
        assert others[-2:] == [5, 6]
        for slot, j in enumerate(others):
            got = obs[i, 8 + 2 * slot : 10 + 2 * slot]
            np.testing.assert_allclose(got, pos[j] - pos[i], atol=1e-6)
        # Prey velocities last.
        np.testing.assert_allclose(obs[i, 20:22], vel[5], atol=1e-6)
        np.testing.assert_allclose(obs[i, 22:24], vel[6], atol=1e-6)


@pytest.mark.parametrize("name, n_agents, n_landmarks", [("spread", 4, 2), ("attack", 3, 1)])
def test_spread_attack_observation_layout(name, n_agents, n_landmarks):
    env, params = envs.make(name)
    s, pos, vel = _rand_state(name, n_agents + n_landmarks, 1)
    obs = np.asarray(env.observe(s, params))
    dim = 4 + 2 * n_landmarks + 4 * (n_agents - 1)
    assert dim == {"spread": 20, "attack": 14}[name]
    assert obs.shape == (n_agents, dim) == (env.n_agents, env.obs_dim)
    for i in range(n_agents):
        np.testing.assert_allclose(obs[i, 0:2], vel[i], atol=1e-6)
        np.testing.assert_allclose(obs[i, 2:4], pos[i], atol=1e-6)
        for li in range(n_landmarks):
            np.testing.assert_allclose(
                obs[i, 4 + 2 * li : 6 + 2 * li], pos[n_agents + li] - pos[i], atol=1e-6
            )
        base = 4 + 2 * n_landmarks
        others = [j for j in range(n_agents) if j != i]
        for slot, j in enumerate(others):
            got = obs[i, base + 2 * slot : base + 2 * slot + 2]
            np.testing.assert_allclose(got, pos[j] - pos[i], atol=1e-6)
        np.testing.assert_array_equal(obs[i, base + 2 * len(others) :], 0.0)  # silent comm


def test_global_state_is_concatenated_obs():
    env, params = envs.make("spread")
    obs, _ = env.reset(jax.random.PRNGKey(0), params)
    gs = np.asarray(env.global_state(obs))
    assert gs.shape == (80,) == (env.state_dim,)
    np.testing.assert_array_equal(gs[20:40], np.asarray(obs)[1])


# ----------------------------------------------------------------------------------------
# Episode ends
# ----------------------------------------------------------------------------------------


@functools.cache
def _rollout_fn(env, n_steps, auto):
    e = envs.AutoReset(env) if auto else env

    @jax.jit
    def run(key, params):
        _, s = e.reset(key, params)

        def body(s, k):
            k_a, k_s = jax.random.split(k)
            _, s, _, done, _ = e.step(k_s, s, env.sample_actions(k_a), params)
            return s, (done.terminated, done.truncated, s.t)

        return jax.lax.scan(body, s, jax.random.split(key, n_steps))[1]

    return run


def _rollout(env, params, key, n_steps, auto=False):
    """Random-action rollout; returns stacked (done.terminated, done.truncated, state.t)."""
    return [np.asarray(x) for x in _rollout_fn(env, n_steps, auto)(key, params)]


@pytest.mark.parametrize("name", ["predator_prey", "spread"])
def test_time_limit_truncates_at_25(name):
    env, params = envs.make(name)
    term, trunc, t = _rollout(env, params, jax.random.PRNGKey(0), 25)
    assert not term.any()
    np.testing.assert_array_equal(trunc, np.arange(1, 26) >= 25)
    np.testing.assert_array_equal(t, np.arange(1, 26))
    # With AutoReset the episode restarts after step 25 and truncates again at 50.
    term, trunc, t = _rollout(env, params, jax.random.PRNGKey(0), 60, auto=True)
    assert np.flatnonzero(trunc).tolist() == [24, 49]
    assert t[24] == 0 and t[25] == 1 and t[49] == 0


def test_attack_has_no_time_limit_by_default():
    env, params = envs.make("attack")
    term, trunc, t = _rollout(env, params, jax.random.PRNGKey(0), 200, auto=True)
    assert not trunc.any()
    if not term.any():  # random actions essentially never succeed
        np.testing.assert_array_equal(t, np.arange(1, 201))
    env, params = envs.make("attack", max_steps=25)
    term, trunc, t = _rollout(env, params, jax.random.PRNGKey(0), 200, auto=True)
    if not term.any():
        assert np.flatnonzero(trunc).tolist() == list(range(24, 200, 25))
    assert trunc[24] and not trunc[:24].any()


def test_autoreset_final_obs_at_time_limit():
    env, params = envs.make("predator_prey")
    auto_step, step = jax.jit(envs.AutoReset(env).step), jax.jit(env.step)
    _, s = env.reset(jax.random.PRNGKey(0), params)
    s = s.replace(t=jnp.int32(24))
    key, a = jax.random.PRNGKey(5), env.sample_actions(jax.random.PRNGKey(6))
    obs, s1, _, done, info = auto_step(key, s, a, params)
    assert bool(done.truncated) and not bool(done.terminated)
    k_step, k_reset = jax.random.split(key)
    raw_obs, raw_state, _, _, _ = step(k_step, s, a, params)
    reset_obs, reset_state = env.reset(k_reset, params)
    np.testing.assert_allclose(np.asarray(info["final_obs"]), np.asarray(raw_obs), atol=1e-6)
    np.testing.assert_allclose(np.asarray(obs), np.asarray(reset_obs), atol=1e-6)
    np.testing.assert_allclose(np.asarray(s1.pos), np.asarray(reset_state.pos), atol=1e-6)
    assert int(s1.t) == 0
    # Not done: AutoReset passes the step through.
    s = s.replace(t=jnp.int32(3))
    obs, s1, _, done, info = auto_step(key, s, a, params)
    raw_obs, raw_state, _, _, _ = step(k_step, s, a, params)
    assert not bool(done.episode_over)
    np.testing.assert_allclose(np.asarray(obs), np.asarray(raw_obs), atol=1e-6)
    np.testing.assert_allclose(np.asarray(info["final_obs"]), np.asarray(raw_obs), atol=1e-6)
    assert int(s1.t) == 4


# ----------------------------------------------------------------------------------------
# Discrete vs continuous actions
# ----------------------------------------------------------------------------------------


def test_discrete_action_table():
    np.testing.assert_array_equal(
        np.asarray(discrete_to_force(jnp.arange(5))),
        [[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]],
    )
    # out of range is the no-op, jitted or not (plain indexing would make 7 and -1 act as -y)
    for fn in (discrete_to_force, jax.jit(discrete_to_force)):
        np.testing.assert_array_equal(np.asarray(fn(jnp.array([7, -1, 5]))), np.zeros((3, 2)))


@pytest.mark.parametrize("name", SCENARIOS)
def test_discrete_step_equals_continuous_unit_step(name):
    env_d, params = envs.make(name, action="discrete")
    env_c, _ = envs.make(name)
    assert env_d.action_dim == 5 and env_c.action_dim == 2
    key = jax.random.PRNGKey(2)
    _, s = env_d.reset(key, params)
    n = env_d.n_agents
    a_d = jnp.arange(n) % 5
    unit = {0: (0, 0), 1: (1, 0), 2: (-1, 0), 3: (0, 1), 4: (0, -1)}
    a_c = jnp.array([unit[int(k)] for k in a_d], jnp.float32)
    step_d, step_c = jax.jit(env_d.step), jax.jit(env_c.step)
    out_d = step_d(key, s, a_d, params)
    out_c = step_c(key, s, a_c, params)
    for x, y in zip(jax.tree.leaves(out_d), jax.tree.leaves(out_c), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # And the actions matter: a different action gives a different state.
    out_other = step_d(key, s, (a_d + 1) % 5, params)
    assert not np.allclose(np.asarray(out_other[1].pos), np.asarray(out_d[1].pos))


# ----------------------------------------------------------------------------------------
# jit, vmap, determinism
# ----------------------------------------------------------------------------------------


# predator_prey_positive differs from predator_prey only in its reward formula (tested above).
BATCH_SCENARIOS = ("predator_prey", "spread", "attack")


@pytest.mark.parametrize("name", BATCH_SCENARIOS)
def test_vmap_1024_envs(name):
    env, params = envs.make(name)
    auto = envs.AutoReset(env)
    batch = 1024

    @jax.jit
    def run(key):
        k_reset, k_run = jax.random.split(key)
        obs, s = jax.vmap(auto.reset, in_axes=(0, None))(jax.random.split(k_reset, batch), params)

        def body(s, k):
            k_a, k_s = jax.random.split(k)
            a = jax.vmap(env.sample_actions)(jax.random.split(k_a, batch))
            obs, s, r, done, _ = jax.vmap(auto.step, in_axes=(0, 0, 0, None))(
                jax.random.split(k_s, batch), s, a, params
            )
            return s, (obs, r.individual, r.team, done.truncated)

        return obs, jax.lax.scan(body, s, jax.random.split(k_run, 5))[1]

    obs0, (obs, ind, team, trunc) = run(jax.random.PRNGKey(0))
    n, d = N_AGENTS[name], OBS_DIM[name]
    assert obs0.shape == (batch, n, d)
    assert obs.shape == (5, batch, n, d)
    assert ind.shape == (5, batch, n) and team.shape == (5, batch) and trunc.shape == (5, batch)
    for x in (obs0, obs, ind, team):
        assert np.all(np.isfinite(np.asarray(x)))
    # Different envs got different keys.
    assert np.unique(np.asarray(obs0[:, 0, 2])).size > batch // 2


@pytest.mark.parametrize("name", BATCH_SCENARIOS)
def test_determinism(name):
    env, params = envs.make(name)

    @jax.jit
    def trajectory(key):
        e = envs.AutoReset(env)
        obs, s = e.reset(key, params)

        def body(s, k):
            k_a, k_s = jax.random.split(k)
            obs, s, r, _, _ = e.step(k_s, s, env.sample_actions(k_a), params)
            return s, (obs, r.individual, r.team)

        return jax.lax.scan(body, s, jax.random.split(key, 30))[1]

    a = trajectory(jax.random.PRNGKey(0))
    b = trajectory(jax.random.PRNGKey(0))
    c = trajectory(jax.random.PRNGKey(1))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert not np.allclose(np.asarray(a[0]), np.asarray(c[0]))


def test_prey_moves_randomly():
    """The scripted preys get a fresh random force each step, driven by the step key."""
    env, params = envs.make("predator_prey")
    _, s = env.reset(jax.random.PRNGKey(0), params)
    zero, step = jnp.zeros((5, 2)), jax.jit(env.step)
    s1 = step(jax.random.PRNGKey(1), s, zero, params)[1]
    s2 = step(jax.random.PRNGKey(2), s, zero, params)[1]
    prey_v1, prey_v2 = np.asarray(s1.vel[5:7]), np.asarray(s2.vel[5:7])
    assert np.abs(prey_v1).max() > 0 and not np.allclose(prey_v1, prey_v2)
    # Net prey force 16 U with U in [-1, 1]^2: |dv| <= 1.6 per component before the 1.3 cap.
    assert np.abs(prey_v1).max() <= 1.3 + 1e-6


# ----------------------------------------------------------------------------------------
# Registry
# ----------------------------------------------------------------------------------------


def test_registry_contents():
    assert set(SCENARIOS) <= set(envs.REGISTRY)
    for name in SCENARIOS:
        env, params = envs.make(name)
        assert env.obs_dim == OBS_DIM[name] and env.n_agents == N_AGENTS[name]
    _, params = envs.make("predator_prey_positive")
    assert params.individual_reward == "inverse_distance"
    _, params = envs.make("attack")
    assert params.max_steps <= 0
    _, params = envs.make("attack", max_steps=25)
    assert params.max_steps == 25


def test_registry_errors_list_valid_choices():
    with pytest.raises(ValueError) as e:
        envs.make("no_such_env")
    for name in SCENARIOS:
        assert name in str(e.value)
    with pytest.raises(ValueError) as e:
        envs.make("spread", bogus_param=1)
    msg = str(e.value)
    assert "bogus_param" in msg
    for field in ("max_steps", "agent_size", "discovery_reward", "dt"):
        assert field in msg
    with pytest.raises(ValueError) as e:
        envs.make("attack", action="multibinary")
    assert "continuous" in str(e.value) and "discrete" in str(e.value)
