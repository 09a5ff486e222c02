"""Multiwalker checked against a real physics engine: the authors' scene in Box2D 2.3.10.

The reference is ``box2d_multiwalker.py`` (the IRAT fork's bodies, joints, motors, filtering,
contact events and team reward, flat ground), run in the same test as our env; no expected
figure is written down here, each comparison is between the two engines' outputs.

* Zero action: the walkers go limp and a fall ends the episode; our fall step is within a few
  steps of Box2D's (median over 8 resets of each), and the hull and package heights at step 30
  are within 0.05 m.
* Standing: both engines start from the same assembled pose with the package dropped onto the
  hulls and run a bracing controller (knees driven straight against their limit, hips servoed
  to the pose); the package's height stays within a few centimetres of Box2D's for 500 steps.
* Random actions: episode length (median and mean) and team return of i.i.d. U(-1, 1) actions
  over the same number of episodes in both engines, each capped at the same number of steps,
  agree within a band of 3 bootstrap standard errors of the difference plus a model
  tolerance (5 % of Box2D's median, 10 % of its mean, 0.5 team reward). Ground friction 0.3
  instead of 2.5, or motor torque 30 instead of 80, fails this band at 256 episodes.

Step alignment: the fork's ``reset`` runs one zero-action step with the legs created off their
anchors, and Box2D's *next* step snaps them in; our reset starts from the state after that snap
(see ``envs/multiwalker/env.py``), so our step ``k`` is Box2D's step ``k + 1``.

The larger random-action comparison is slow: ``pytest -m slow tests/test_multiwalker_box2d.py``.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip(
    "Box2D", reason="Box2D 2.3.10 (the dev extra) is the reference engine for these tests"
)

import box2d_multiwalker as b2d  # noqa: E402
from test_multiwalker import standing_state  # noqa: E402

import envs  # noqa: E402

OFFSET = 1  # our step k is Box2D's step k + 1 (the reset snap, see the module docstring)
STAND = np.array([-0.3, -0.1, 0.3, -0.1])
HIP_GAIN = 2.0


# ----------------------------------------------------------------------------------------
# Zero action: the collapse and the fall
# ----------------------------------------------------------------------------------------

SEEDS = 8
ZERO_STEPS = 300


@functools.cache
def _ours_zero():
    env, p = envs.make("multiwalker", max_steps=0)

    def one(key):
        k0, ks = jax.random.split(key)
        _, s = env.reset(k0, p)

        def body(s, k):
            _, s2, _, done, info = env.step(k, s, jnp.zeros((2, 4)), p)
            return s2, (s2.q[:, 1], s2.pkg[1], done.terminated, info["fallen"], info["dropped"])

        return jax.lax.scan(body, s, jax.random.split(ks, ZERO_STEPS))[1]

    out = jax.jit(jax.vmap(one))(jax.random.split(jax.random.PRNGKey(0), SEEDS))
    return jax.device_get(out)


def test_zero_action_collapse_and_fall_match_box2d():
    hull_y, pkg_y, term, fallen, dropped = _ours_zero()
    ours_fall = term.argmax(axis=1) + 1
    assert term.any(axis=1).all(), "our walkers never fell under zero action"
    rows = np.arange(SEEDS)
    assert fallen[rows, ours_fall - 1].any(axis=1).all(), "our episodes did not end by a fall"
    before = np.arange(ZERO_STEPS)[None] < ours_fall[:, None]
    assert not (dropped & before).any(), "our package touched the ground before the fall"

    ref_fall, ref_hull, ref_pkg = [], [], []
    for seed in range(SEEDS):
        res = b2d.run(b2d.Scene(seed=seed), lambda s, t: np.zeros((2, 4)), ZERO_STEPS)
        assert res["length"] < ZERO_STEPS and res["fallen"][-1].any() and not res["dropped"].any()
        ref_fall.append(res["length"])
        ref_hull.append(res["hull"][29, :, 1])  # Box2D step 30
        ref_pkg.append(res["package"][29, 1])
    ref_fall = np.array(ref_fall)

    ours = np.median(ours_fall) + OFFSET
    ref = np.median(ref_fall)
    assert abs(ours - ref) <= 5, (ours_fall + OFFSET, ref_fall)
    at30 = 30 - OFFSET - 1  # our step 29, index 28
    np.testing.assert_allclose(hull_y[:, at30].mean(0), np.mean(ref_hull, 0), atol=0.05)
    np.testing.assert_allclose(pkg_y[:, at30].mean(), np.mean(ref_pkg), atol=0.05)


# ----------------------------------------------------------------------------------------
# Standing: the package at rest on two braced walkers
# ----------------------------------------------------------------------------------------

REST_STEPS = 500
LANDED = 50  # the package, dropped 0.67 m onto the hulls, has landed by then in both


def _brace(angles):
    """Knees at +1 (toward straight, held by their -0.1 limit), hips ``2 (pose - angle)``.

    The test suite's ``hold`` (``10 err - 0.5 speed`` on every joint) saturates on the
    velocity servo and chatters at about 4 rad/s in Box2D and here alike; this one comes to
    rest in both."""
    a = HIP_GAIN * (STAND - angles)
    a[..., 1::2] = 1.0
    return np.clip(a, -1.0, 1.0)


@functools.cache
def _ours_rest():
    env, p = envs.make("multiwalker")
    s0 = standing_state(env, p)
    stand = jnp.asarray(STAND)

    def brace(s):
        a = jnp.clip(HIP_GAIN * (stand - s.q[:, 3:]), -1.0, 1.0)
        return a.at[:, 1::2].set(1.0)

    def body(s, _):
        s = env.physics_step(s, brace(s), p)
        ev = env.events(s, p)
        return s, (s.pkg, s.q[:, :3], ev["fallen"], ev["package_ground"])

    run = jax.jit(lambda s: jax.lax.scan(body, s, None, length=REST_STEPS)[1])
    return jax.device_get(run(s0))


def test_package_rest_height_matches_box2d():
    pkg, hull, fallen, on_ground = _ours_rest()
    ref = b2d.run(
        b2d.Scene(pose=STAND),
        lambda s, t: _brace(s.joint_angles()),
        REST_STEPS,
        stop_on_done=False,
    )
    assert not ref["fallen"].any() and not ref["dropped"].any(), "Box2D walkers did not stand"
    assert not fallen.any() and not on_ground.any(), "our walkers did not stand"
    ours_y, ref_y = pkg[LANDED:, 1], ref["package"][LANDED:, 1]
    # At rest on the hulls in both: the hull top is 9 px above the hull origin.
    for y, h in ((ours_y, hull[LANDED:, :, 1]), (ref_y, ref["hull"][LANDED:, :, 1])):
        gap = y - h.mean(axis=1)
        assert np.all(np.abs(gap - (9 / 30 + 5 / 30)) < 0.05), gap
    np.testing.assert_allclose(ours_y, ref_y, atol=0.05)
    assert np.abs(pkg[LANDED:, 2]).max() < 0.05 and np.abs(ref["package"][LANDED:, 2]).max() < 0.05
    # Neither engine lets the package slide off: it stays over both walkers.
    for x in (pkg[:, 0], ref["package"][:, 0]):
        assert np.abs(x - 7.0).max() < 1.0


# ----------------------------------------------------------------------------------------
# Random actions: episode lengths and team returns
# ----------------------------------------------------------------------------------------


@functools.cache
def _ours_random_fn(max_steps: int):
    env, p = envs.make("multiwalker", max_steps=max_steps)

    def episode(key):
        k0, ka, ks = jax.random.split(key, 3)
        _, s = env.reset(k0, p)

        def body(c, k):
            s, alive, length, ret = c
            ka, kstep = jax.random.split(k)
            a = jax.random.uniform(ka, (2, 4), minval=-1.0, maxval=1.0)
            _, s, r, done, _ = env.step(kstep, s, a, p)
            ret = ret + jnp.where(alive, r.team, 0.0)
            length = length + alive
            alive = alive & ~(done.terminated | done.truncated)
            return (s, alive, length, ret), None

        c0 = (s, jnp.bool_(True), jnp.int32(0), jnp.float32(0.0))
        (_, _, length, ret), _ = jax.lax.scan(body, c0, jax.random.split(ks, max_steps))
        return length, ret

    return jax.jit(jax.vmap(episode))


def _bootstrap_se(x, stat, rng, n=400):
    idx = rng.integers(len(x), size=(n, len(x)))
    return float(np.std([stat(x[i]) for i in idx]))


def _compare_random(n_episodes: int, max_steps: int):
    lengths, returns = jax.device_get(
        _ours_random_fn(max_steps)(jax.random.split(jax.random.PRNGKey(1), n_episodes))
    )
    ref = b2d.random_episodes(n_episodes, max_steps, seed=1)
    rng = np.random.default_rng(0)
    # (statistic, model tolerance): relative for lengths, absolute for the team return.
    checks = {
        "median length": (lengths, ref["length"], np.median, 0.05 * np.median(ref["length"])),
        "mean length": (lengths, ref["length"], np.mean, 0.10 * np.mean(ref["length"])),
        "team return": (returns, ref["team_return"], np.mean, 0.5),
    }
    report, bad = {}, []
    for name, (ours, theirs, stat, tol) in checks.items():
        se = np.hypot(_bootstrap_se(ours, stat, rng), _bootstrap_se(theirs, stat, rng))
        diff = float(stat(ours) - stat(theirs))
        report[name] = (
            round(float(stat(ours)), 2),
            round(float(stat(theirs)), 2),
            round(tol + 3 * se, 2),
        )
        if abs(diff) > tol + 3 * se:
            bad.append(name)
    print("ours, Box2D, band:", report)
    assert not bad, (bad, report)
    # Both engines end most random episodes by a fall, long before the cap.
    for x in (lengths, ref["length"]):
        assert np.median(x) < max_steps / 2


def test_random_actions_match_box2d():
    _compare_random(n_episodes=256, max_steps=500)


@pytest.mark.slow
def test_random_actions_match_box2d_long():
    """More episodes and the fork's long episodes (it had no time limit): 2,000-step cap."""
    _compare_random(n_episodes=1024, max_steps=2000)
