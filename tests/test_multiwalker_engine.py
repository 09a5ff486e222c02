"""Multiwalker in brax's generalized pipeline: a record of an engine that could not hold the scene.

The reference engine for Multiwalker is Box2D 2.3.10, the engine of the authors' fork:
``tests/box2d_multiwalker.py`` re-creates the fork's scene and ``tests/test_multiwalker_box2d.py``
compares our env with it (zero-action fall, package rest height, random-action episodes). The
brax scene below was the first attempt at an engine check; it does not reproduce the fork
(the package drops after about 115 steps under the hold controller, hulls sink into the ground),
so its tests stay ``xfail`` and slow, kept only to show what brax does on this scene. It also
omits the fork's hip reference angles (pybox2d sets each hip joint's ``referenceAngle`` to the
legs' creation tilt of -/+0.05 rad). Do not read a pass or fail here as a statement about our
env.

The reference scene is built here for the tests only (MJCF, x-z plane, hinge axes along -y so
that angles are counter-clockwise as in Box2D): per walker a hull on two slide joints and a
hinge, two legs of an upper and a lower box with hip and knee hinges at the reference limits;
a package on two slide joints and a hinge; a ground plane. Masses and inertias are set to the
Box2D values. Collision filtering follows the authors' fork: legs touch only the ground, hulls
touch the package and the ground. The hull polygon is approximated by two boxes, and friction
is set per geom so MuJoCo's max-rule gives the Box2D mixed values that matter (leg-ground
0.707, hull-package 0.224). The motors are velocity servos toward ``SPEED * sign(a)`` with the
torque clipped to ``80 |a|``, recomputed at every 2 ms substep (Box2D solves the same servo
implicitly). One env step is 10 substeps of 2 ms.

brax's pipelines are slow on this CPU (about 25 s to compile, hundreds of env-steps/s), so
these tests are marked slow: ``pytest -m slow tests/test_multiwalker_engine.py``.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.multiwalker import Multiwalker
from envs.multiwalker import env as mw

SUBSTEPS = 10


def _mjcf(p) -> str:
    masses, inertias, m_pkg, i_pkg = (np.asarray(x) for x in Multiwalker()._mass_props(p))
    com = mw._HULL_COM
    lh, hw = p.leg_h, p.leg_w / 2
    lw = hw * p.lower_leg_width_ratio
    s = mw.SCALE
    hip_lo, hip_hi = p.hip_limits
    knee_lo, knee_hi = p.knee_limits
    mu_leg = np.sqrt(p.friction_leg * p.friction_ground)
    mu_hp = np.sqrt(p.friction_hull * p.friction_package)

    def inertial(m, i, pos="0 0 0"):
        return f'<inertial pos="{pos}" mass="{m:.6f}" diaginertia="{i:.6f} {i:.6f} {i:.6f}"/>'

    def leg(name, k):
        return f"""
        <body name="upper{name}" pos="0 0 {p.leg_down:.6f}">
          <joint name="hip{name}" type="hinge" axis="0 -1 0" limited="true"
                 range="{hip_lo} {hip_hi}"/>
          {inertial(masses[1 + 2 * k], inertias[1 + 2 * k], f"0 0 {-lh / 2:.6f}")}
          <geom type="box" size="{hw:.6f} 0.1 {lh / 2:.6f}" pos="0 0 {-lh / 2:.6f}"
                contype="1" conaffinity="0" friction="{mu_leg:.4f} 0.005 0.0001"/>
          <body name="lower{name}" pos="0 0 {-lh:.6f}">
            <joint name="knee{name}" type="hinge" axis="0 -1 0" limited="true"
                   range="{knee_lo} {knee_hi}"/>
            {inertial(masses[2 + 2 * k], inertias[2 + 2 * k], f"0 0 {-lh / 2:.6f}")}
            <geom type="box" size="{lw:.6f} 0.1 {lh / 2:.6f}" pos="0 0 {-lh / 2:.6f}"
                  contype="1" conaffinity="0" friction="{mu_leg:.4f} 0.005 0.0001"/>
          </body>
        </body>"""

    # Hull polygon (-30,9) (6,9) (34,1) (34,-8) (-30,-8) px as two boxes.
    box_a = ((-30 + 6) / 2 / s, (9 - 8) / 2 / s, 36 / 2 / s, 17 / 2 / s)
    box_b = ((6 + 34) / 2 / s, (1 - 8) / 2 / s, 28 / 2 / s, 9 / 2 / s)

    def hull_geom(b):
        return (f'<geom type="box" size="{b[2]:.6f} 0.1 {b[3]:.6f}" pos="{b[0]:.6f} 0 '
                f'{b[1]:.6f}" contype="2" conaffinity="3" friction="{mu_hp:.4f} 0.005 0.0001"/>')

    walkers = ""
    for w in range(2):
        walkers += f"""
      <body name="hull{w}" pos="0 0 0">
        <joint name="x{w}" type="slide" axis="1 0 0"/>
        <joint name="y{w}" type="slide" axis="0 0 1"/>
        <joint name="a{w}" type="hinge" axis="0 -1 0"/>
        {inertial(masses[0], inertias[0], f"{com[0]:.6f} 0 {com[1]:.6f}")}
        {hull_geom(box_a)}
        {hull_geom(box_b)}
        {leg(f"{w}_1", 0)}
        {leg(f"{w}_2", 1)}
      </body>"""
    motors = "".join(
        f'<motor joint="{j}{w}_{k}" gear="1" ctrllimited="false"/>'
        for w in range(2)
        for k in (1, 2)
        for j in ("hip", "knee")
    )
    return f"""
<mujoco model="multiwalker_reference">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="{p.dt / SUBSTEPS}" gravity="0 0 {p.gravity}" iterations="8"/>
  <worldbody>
    <geom name="ground" type="plane" size="100 1 0.1" pos="0 0 {p.terrain_height:.6f}"
          contype="1" conaffinity="1" friction="0 0.005 0.0001"/>
    {walkers}
    <body name="package" pos="0 0 0">
      <joint name="px" type="slide" axis="1 0 0"/>
      <joint name="py" type="slide" axis="0 0 1"/>
      <joint name="pa" type="hinge" axis="0 -1 0"/>
      {inertial(m_pkg, i_pkg)}
      <geom type="box" size="{p.package_length / 2:.6f} 0.1 {p.package_height / 2:.6f}"
            contype="2" conaffinity="3" friction="{mu_hp:.4f} 0.005 0.0001"/>
    </body>
  </worldbody>
  <actuator>{motors}</actuator>
</mujoco>"""


def build_reference(p):
    from brax.io import mjcf

    return mjcf.loads(_mjcf(p))


SERVO_GAIN = 50.0  # N m per rad/s toward the motor speed, before the 80 |a| cap


def _to_env_state(ps, template):
    q, qd = ps.q, ps.qd
    return template.replace(
        q=q[:14].reshape(2, 7), qd=qd[:14].reshape(2, 7), pkg=q[14:], pkg_d=qd[14:]
    )


def rollout_reference(sys, p, state0, policy, steps: int):
    """Run the brax scene from our env state ``state0`` under ``policy(state) -> [2, 4]``.

    Returns per step: package y, fallen [2] and package-on-ground flags, judged by the env's
    own distance tests on the engine's state.
    """
    from brax.generalized import pipeline

    env = Multiwalker()
    speeds = jnp.array([p.speed_hip, p.speed_knee, p.speed_hip, p.speed_knee])
    joint_dofs = jnp.array([7 * w + 3 + j for w in range(2) for j in range(4)])
    q0 = jnp.concatenate([state0.q.reshape(-1), state0.pkg])
    qd0 = jnp.concatenate([state0.qd.reshape(-1), state0.pkg_d])
    ps0 = pipeline.init(sys, q0, qd0)

    def env_step(ps, _):
        s = _to_env_state(ps, state0)
        a = jnp.clip(policy(s), -1.0, 1.0)
        target = (speeds * jnp.sign(a)).reshape(-1)
        cap = (p.motor_torque * jnp.abs(a)).reshape(-1)

        def sub(ps, _):
            tau = jnp.clip(SERVO_GAIN * (target - ps.qd[joint_dofs]), -cap, cap)
            return pipeline.step(sys, ps, tau), None

        ps, _ = jax.lax.scan(sub, ps, None, length=SUBSTEPS)
        s = _to_env_state(ps, state0)
        ev = env.events(s, p)
        return ps, (s.pkg[1], ev["fallen"], ev["package_ground"], s.q[:, 1])

    _, out = jax.lax.scan(env_step, ps0, None, length=steps)
    return out


def rollout_ours(env, p, state0, policy, steps: int):
    def body(s, k):
        s = env.physics_step(s, policy(s), p)
        ev = env.events(s, p)
        return s, (s.pkg[1], ev["fallen"], ev["package_ground"], s.q[:, 1])

    _, out = jax.lax.scan(body, state0, None, length=steps)
    return out


STAND = jnp.array([-0.3, -0.1, 0.3, -0.1])


def _hold(s):
    return jnp.clip(10.0 * (STAND - s.q[:, 3:]) - 0.5 * s.qd[:, 3:], -1.0, 1.0)


@pytest.fixture(scope="module")
def scene():
    from test_multiwalker import standing_state

    env = Multiwalker()
    p = env.default_params()
    return env, p, build_reference(p), standing_state(env, p)


@pytest.mark.slow
@pytest.mark.xfail(reason="brax scene not faithful (package drops at ~115 steps); "
                   "Box2D is the reference: test_multiwalker_box2d.py", strict=False)
def test_package_rest_height_matches_engine(scene):
    env, p, sys, s0 = scene
    ref = jax.jit(functools.partial(rollout_reference, sys, p, policy=_hold, steps=500))(s0)
    ours = rollout_ours(env, p, s0, _hold, 500)
    assert not np.asarray(ref[2]).any() and not np.asarray(ours[2]).any()
    np.testing.assert_allclose(np.asarray(ours[0])[100:], np.asarray(ref[0])[100:], atol=0.05)


@pytest.mark.slow
@pytest.mark.xfail(reason="brax scene not faithful (hull sinks into the ground); "
                   "Box2D is the reference: test_multiwalker_box2d.py", strict=False)
def test_zero_action_fall_step_matches_engine(scene):
    env, p, sys, _ = scene
    _, s0 = env.reset(jax.random.PRNGKey(0), p)
    zero = lambda s: jnp.zeros((2, 4))
    ref = jax.jit(functools.partial(rollout_reference, sys, p, policy=zero, steps=200))(s0)
    ours = rollout_ours(env, p, s0, zero, 200)
    first = lambda f: int(np.argmax(np.asarray(f).any(-1))) + 1
    assert abs(first(ours[1]) - first(ref[1])) <= 20
