"""Test-only reference engine: the IRAT authors' Multiwalker scene in Box2D 2.3.10.

The scene is the one of the authors' fork (github.com/MDrW/ICML2022-IRAT,
``irat_code/envs/sisl/walker/multi_walker.py``), on flat ground, with nothing of the
observation: what the comparison tests need are the bodies, the motors, the contact events and
the fork's team reward. It is not part of the package and needs ``Box2D`` (the ``dev`` extra);
import it after ``pytest.importorskip("Box2D")``.

* World: gravity (0, -10), one step ``world.Step(1/50, 180, 60)``.
* Hull: polygon (-30,9) (6,9) (34,1) (34,-8) (-30,-8) px / 30, density 5, friction 0.1,
  category 2 (collides with everything). Legs: boxes 8 x 34 px (upper) and 6.4 x 34 px (lower),
  density 1, category 2 / 0x20 with mask 1, so legs touch the ground only.
* Joints: hip from hull (0, -8/30) to the upper leg's top, limits [-0.8, 1.1]; knee from the
  upper leg's bottom to the lower leg's top, limits [-1.6, -0.1]. Motors: speed
  ``SPEED * sign(a)`` (hip 4, knee 6 rad/s), max torque ``80 |a|``.
* Package: box 240 s x 10 px with s = 2 / 1.75, density 1, friction 0.5, category 4, at
  (mean walker x, terrain_height + 3 leg_h). Ground: an edge chain of 50 terrain steps of
  14 px at height 400 / 30 / 4, friction 2.5.
* Walkers at x = 14/30 (10 + 10 i), y = terrain_height + 2 leg_h, legs rotated -/+0.05 rad and
  created below the hip as the fork creates them (off their anchors, so Box2D snaps them in);
  each hull gets a horizontal force U(-5, 5) N; ``reset`` then runs one zero-action step whose
  reward is dropped, as the fork's ``reset`` does.
* Events as the fork's contact listener: a walker has *fallen* when its hull begins contact with
  anything but the package; the package is *dropped* ("game over") when it begins contact with
  anything but a hull, or when the last walker's x < 0. ``team = 130/30 dx_package - 50 drop``;
  the episode ends on a drop, a fall, or the last walker passing (50 - 10) terrain steps.

``Scene(pose=...)`` instead builds the walkers already assembled in a given joint pose with the
lowest foot corner on the ground and no push, and the package at a given height, to compare a
controlled rest state with the JAX env started from the same pose.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import Box2D
import numpy as np
from Box2D import b2ContactListener, b2EdgeShape, b2FixtureDef, b2PolygonShape, b2RevoluteJointDef

SCALE = 30.0
FPS = 50
VELOCITY_ITERS, POSITION_ITERS = 180, 60
N_WALKERS = 2
MOTOR_TORQUE = 80.0
SPEED_HIP, SPEED_KNEE = 4.0, 6.0
HULL_POLY = [(-30, 9), (6, 9), (34, 1), (34, -8), (-30, -8)]
LEG_DOWN = -8 / SCALE
LEG_W, LEG_H = 8 / SCALE, 34 / SCALE
HIP_LIMITS, KNEE_LIMITS = (-0.8, 1.1), (-1.6, -0.1)
TERRAIN_STEP = 14 / SCALE
TERRAIN_HEIGHT = 400 / SCALE / 4
TERRAIN_STARTPAD = 20
TERRAIN_LENGTH = int(200 * N_WALKERS / 8)
PACKAGE_SCALE = N_WALKERS / 1.75
PACKAGE_LENGTH = 240 / SCALE * PACKAGE_SCALE
PACKAGE_HALF_H = 5 / SCALE
INITIAL_RANDOM = 5.0
PACKAGE_REWARD = 130 / SCALE  # team reward per metre of package progress (forward_reward 1)
DROP_REWARD = -50.0
FINISH_X = (TERRAIN_LENGTH - 10) * TERRAIN_STEP
# The fork creates each leg rotated side * 0.05 rad and leaves the joint definitions'
# referenceAngle to pybox2d, which sets it to angle(child) - angle(parent) at creation: the hip
# joints read angle(upper) - angle(hull) -/+ 0.05 (their limits too), the knees read 0 offset.
LEG_TILT = 0.05



def _segment(w, pos, angle, half_width, categoryBits):
    """A leg segment: a box of half-height LEG_H / 2 that collides with the terrain only."""
    return w.CreateDynamicBody(
        position=tuple(map(float, pos)),
        angle=angle,
        fixtures=b2FixtureDef(
            shape=b2PolygonShape(box=(half_width, LEG_H / 2)),
            density=1.0,
            restitution=0.0,
            categoryBits=categoryBits,
            maskBits=1,
        ),
    )


def _motor(w, body_a, body_b, anchor_a, speed, limits, reference):
    """A motorised, limited revolute joint onto the top of ``body_b``."""
    return w.CreateJoint(
        b2RevoluteJointDef(
            bodyA=body_a,
            bodyB=body_b,
            localAnchorA=anchor_a,
            localAnchorB=(0, LEG_H / 2),
            enableMotor=True,
            enableLimit=True,
            maxMotorTorque=MOTOR_TORQUE,
            motorSpeed=speed,
            lowerAngle=limits[0],
            upperAngle=limits[1],
            referenceAngle=reference,
        )
    )

class _Listener(b2ContactListener):
    """The fork's ContactDetector: falls, drops and lower-leg ground contact."""

    def __init__(self, scene: Scene):
        super().__init__()
        self.scene = scene

    def BeginContact(self, contact):  # noqa: N802 (Box2D's callback name)
        sc = self.scene
        a, b = contact.fixtureA.body, contact.fixtureB.body
        for i, hull in enumerate(sc.hulls):
            if (hull == a and b != sc.package) or (hull == b and a != sc.package):
                sc.fallen[i] = True
        if sc.package in (a, b):
            other = b if a == sc.package else a
            if other not in sc.hulls:
                sc.game_over = True
        self._legs(contact, True)

    def EndContact(self, contact):  # noqa: N802
        self._legs(contact, False)

    def _legs(self, contact, value):
        bodies = (contact.fixtureA.body, contact.fixtureB.body)
        for i, legs in enumerate(self.scene.legs):
            for k, leg in enumerate(legs[1::2]):
                if leg in bodies:
                    self.scene.leg_contact[i, k] = value


@dataclasses.dataclass
class StepResult:
    team: float
    individual: np.ndarray  # [N]: delta(-5 |hull angle|) - 5 fallen + 5 delta(hull x)
    fallen: np.ndarray  # [N] bool, sticky as in the fork
    dropped: bool
    finished: bool

    @property
    def done(self) -> bool:
        return bool(self.dropped or self.fallen.any() or self.finished)


class Scene:
    """One Box2D world with the fork's two walkers and package on flat ground.

    ``seed`` draws the reset push. ``pose``: optional joint angles (hip1, knee1, hip2, knee2)
    to start assembled and at rest instead of the fork's reset, with the package centre
    ``package_above_hull`` above the hull origins.
    """

    def __init__(self, seed: int = 0, pose=None, package_above_hull: float = LEG_H):
        self.rng = np.random.default_rng(seed)
        self.world = Box2D.b2World(gravity=(0, -10))
        self.listener = _Listener(self)
        self.world.contactListener = self.listener
        self.fallen = np.zeros(N_WALKERS, bool)
        self.game_over = False
        self.leg_contact = np.zeros((N_WALKERS, 2), bool)
        self._ground()
        xs = [TERRAIN_STEP * TERRAIN_STARTPAD / 2 + 10 * i * TERRAIN_STEP for i in range(N_WALKERS)]
        if pose is None:
            package_y = TERRAIN_HEIGHT + 3 * LEG_H
        else:
            package_y = _standing_height(pose) + package_above_hull
        self.package = self._package(float(np.mean(xs)), package_y)
        self.hulls, self.legs, self.joints = [], [], []
        for x0 in xs:
            self._walker(x0, pose)
        self._track()
        if pose is None:
            self.step(np.zeros((N_WALKERS, 4)))  # the fork's reset step, reward dropped

    # -- construction ----------------------------------------------------------------------
    def _ground(self):
        # Flat: the fork's random walk with its noise term off stays at TERRAIN_HEIGHT.
        for i in range(TERRAIN_LENGTH - 1):
            x0, x1 = i * TERRAIN_STEP, (i + 1) * TERRAIN_STEP
            edge = b2EdgeShape(vertices=[(x0, TERRAIN_HEIGHT), (x1, TERRAIN_HEIGHT)])
            self.world.CreateStaticBody(
                fixtures=b2FixtureDef(shape=edge, friction=2.5, categoryBits=1)
            )

    def _package(self, x, y):
        hx = 120 * PACKAGE_SCALE / SCALE
        box = b2PolygonShape(
            vertices=[
                (-hx, PACKAGE_HALF_H),
                (hx, PACKAGE_HALF_H),
                (hx, -PACKAGE_HALF_H),
                (-hx, -PACKAGE_HALF_H),
            ]
        )
        fix = b2FixtureDef(shape=box, density=1.0, friction=0.5, categoryBits=4, restitution=0.0)
        return self.world.CreateDynamicBody(position=(x, y), fixtures=fix)

    def _walker(self, x0, pose):
        w = self.world
        hull_shape = b2PolygonShape(vertices=[(x / SCALE, y / SCALE) for x, y in HULL_POLY])
        hull_fix = b2FixtureDef(
            shape=hull_shape, density=5.0, friction=0.1, categoryBits=2, restitution=0.0
        )
        if pose is None:
            y0 = TERRAIN_HEIGHT + 2 * LEG_H
            angles = [(s * LEG_TILT, s * LEG_TILT) for s in (-1, 1)]  # absolute (upper, lower)
        else:
            y0 = _standing_height(pose)
            angles = _segment_angles(pose)
        hull = w.CreateDynamicBody(position=(x0, y0), fixtures=hull_fix)
        if pose is None:
            hull.ApplyForceToCenter(
                (float(self.rng.uniform(-INITIAL_RANDOM, INITIAL_RANDOM)), 0), True
            )
        legs, joints = [], []
        for side, (a_up, a_lo) in zip((-1, 1), angles, strict=True):
            hip = np.array([x0, y0 + LEG_DOWN])
            if pose is None:  # the fork's placement: straight down, off the hip anchor
                up_pos = (x0, y0 - LEG_H / 2 - LEG_DOWN)
                lo_pos = (x0, y0 - LEG_H * 3 / 2 - LEG_DOWN)
            else:
                up_pos = hip + _down(a_up, LEG_H / 2)
                lo_pos = hip + _down(a_up, LEG_H) + _down(a_lo, LEG_H / 2)
            upper = _segment(w, up_pos, a_up, LEG_W / 2, categoryBits=2)
            joints.append(_motor(w, hull, upper, (0, LEG_DOWN), float(side), HIP_LIMITS,
                                 side * LEG_TILT))
            lower = _segment(w, lo_pos, a_lo, 0.8 * LEG_W / 2, categoryBits=0x20)
            joints.append(_motor(w, upper, lower, (0, -LEG_H / 2), 1.0, KNEE_LIMITS, 0.0))
            legs += [upper, lower]
        self.hulls.append(hull)
        self.legs.append(legs)
        self.joints.append(joints)

    def _track(self):
        self.prev_pkg_x = self.package.position.x
        self.prev_shaping = self._shaping()
        self.prev_hull_x = self.hull_state()[:, 0].copy()

    def _shaping(self):
        return np.array([-5.0 * abs(h.angle) for h in self.hulls])

    # -- state -----------------------------------------------------------------------------
    def hull_state(self) -> np.ndarray:
        """``[N, 3]`` hull body origin x, y and angle."""
        return np.array([[h.position.x, h.position.y, h.angle] for h in self.hulls])

    def joint_angles(self) -> np.ndarray:
        """``[N, 4]`` (hip1, knee1, hip2, knee2): angle(child) - angle(parent)."""
        return np.array([[j.angle for j in js] for js in self.joints])

    def joint_speeds(self) -> np.ndarray:
        return np.array([[j.speed for j in js] for js in self.joints])

    def package_state(self) -> np.ndarray:
        """``[3]`` package centre x, y and angle."""
        p = self.package
        return np.array([p.position.x, p.position.y, p.angle])

    # -- dynamics --------------------------------------------------------------------------
    def step(self, actions) -> StepResult:
        actions = np.asarray(actions, np.float64).reshape(N_WALKERS, 4)
        for js, a in zip(self.joints, actions, strict=True):
            for k, (joint, ak) in enumerate(zip(js, a, strict=True)):
                speed = SPEED_HIP if k % 2 == 0 else SPEED_KNEE
                joint.motorSpeed = float(speed * np.sign(ak))
                joint.maxMotorTorque = float(MOTOR_TORQUE * np.clip(abs(ak), 0.0, 1.0))
        self.world.Step(1.0 / FPS, VELOCITY_ITERS, POSITION_ITERS)
        pkg_x = self.package.position.x
        team = PACKAGE_REWARD * (pkg_x - self.prev_pkg_x)
        hull_x = self.hull_state()[:, 0]
        shaping = self._shaping()
        individual = (
            shaping - self.prev_shaping - 5.0 * self.fallen + 5.0 * (hull_x - self.prev_hull_x)
        )
        self._track()
        last_x = hull_x[-1]
        dropped = bool(self.game_over or last_x < 0)
        if dropped:
            team += DROP_REWARD
        return StepResult(
            team=float(team),
            individual=individual,
            fallen=self.fallen.copy(),
            dropped=dropped,
            finished=bool(last_x > FINISH_X),
        )


def _down(angle, length):
    """The vector ``R(angle) (0, -length)``."""
    return np.array([length * math.sin(angle), -length * math.cos(angle)])


def _segment_angles(pose):
    """Absolute (upper, lower) leg angles of a level walker whose joints read ``pose``: the hip
    joints carry the fork's reference angles -/+LEG_TILT."""
    hip1, knee1, hip2, knee2 = (float(v) for v in pose)
    up1, up2 = hip1 - LEG_TILT, hip2 + LEG_TILT
    return [(up1, up1 + knee1), (up2, up2 + knee2)]


def _standing_height(pose):
    """Hull origin height of a level walker in ``pose`` whose lowest leg corner is on the
    ground."""
    corners = [_foot_y(up, lo, sx) for up, lo in _segment_angles(pose) for sx in (-1.0, 1.0)]
    return TERRAIN_HEIGHT - min(corners)


def _foot_y(a_up, a_lo, sx):
    """Height of a lower-leg bottom corner below the hull origin of a level hull."""
    hip = np.array([0.0, LEG_DOWN])
    knee = hip + _down(a_up, LEG_H)
    corner = (
        knee
        + _down(a_lo, LEG_H)
        + np.array([sx * 0.4 * LEG_W * math.cos(a_lo), sx * 0.4 * LEG_W * math.sin(a_lo)])
    )
    return corner[1]


Controller = Callable[[Scene, int], np.ndarray]


def run(scene: Scene, controller: Controller, steps: int, stop_on_done: bool = True) -> dict:
    """Step ``scene`` with ``controller(scene, t) -> [N, 4]`` for up to ``steps`` steps.

    Returns arrays over the steps taken (T <= steps): ``hull [T, N, 3]``, ``package [T, 3]``,
    ``joints [T, N, 4]``, ``fallen [T, N]``, ``dropped [T]``, ``team [T]``,
    ``individual [T, N]``, and ``length`` (steps until the first ``done``, or T) with
    ``team_return`` (sum of team reward over those steps).
    """
    out = {k: [] for k in ("hull", "package", "joints", "fallen", "dropped", "team", "individual")}
    length = None
    for t in range(steps):
        r = scene.step(controller(scene, t))
        out["hull"].append(scene.hull_state())
        out["package"].append(scene.package_state())
        out["joints"].append(scene.joint_angles())
        out["fallen"].append(r.fallen)
        out["dropped"].append(r.dropped)
        out["team"].append(r.team)
        out["individual"].append(r.individual)
        if r.done and length is None:
            length = t + 1
            if stop_on_done:
                break
    res = {k: np.asarray(v) for k, v in out.items()}
    res["length"] = len(res["team"]) if length is None else length
    res["team_return"] = float(res["team"][: res["length"]].sum())
    return res


def random_episodes(n_episodes: int, max_steps: int = 500, seed: int = 0) -> dict:
    """``n_episodes`` fork resets, each run under i.i.d. U(-1, 1) actions until done or
    ``max_steps``. Returns ``length [E]``, ``team_return [E]``, ``dropped [E]``,
    ``fallen [E]`` (any walker) and ``truncated [E]``."""
    rng = np.random.default_rng(seed)
    keys = ("length", "team_return", "dropped", "fallen", "truncated")
    out = {k: [] for k in keys}
    for _ in range(n_episodes):
        scene = Scene(seed=int(rng.integers(2**31)))
        act = rng.uniform(-1.0, 1.0, (max_steps, N_WALKERS, 4))
        res = run(scene, lambda s, t, act=act: act[t], max_steps)
        n = res["length"]
        out["length"].append(n)
        out["team_return"].append(res["team_return"])
        out["dropped"].append(bool(res["dropped"][n - 1]))
        out["fallen"].append(bool(res["fallen"][n - 1].any()))
        out["truncated"].append(
            not (res["dropped"][n - 1] or res["fallen"][n - 1].any()) and n == max_steps
        )
    return {k: np.asarray(v) for k, v in out.items()}
