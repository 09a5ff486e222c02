"""Multiwalker (the paper's figure 2d) as a pure-JAX approximation of the IRAT authors' fork.

Two bipedal walkers carry a long package to the right (SISL multiwalker, as modified in
``irat_code/envs/sisl/walker/multi_walker.py`` of the authors' public repository,
github.com/MDrW/ICML2022-IRAT). Every constant is a field of :class:`MultiwalkerParams` with the
reference value (Box2D pixels divided by SCALE = 30).

Actions: ``[n_walkers, 4]`` in ``[-1, 1]`` = (hip1, knee1, hip2, knee2). As in Box2D each joint
motor is a velocity servo toward ``SPEED * sign(a)`` (hip 4, knee 6 rad/s) with its torque
capped at ``80 * |a|``; it is solved inside the velocity solver, not applied as a torque.

Observation of walker ``i``, 31 + 40 values (the fork's ``--one_hot`` layout, 71 dims):
``[hull angle, 2 omega / FPS, 0.12 vx, 0.08 vy, hip1, hip1' / 4, knee1 + 1, knee1' / 6,
lower-leg-1 ground contact, (same for leg 2), 10 lidar fractions, left neighbour (dx, dy),
right neighbour (dx, dy), package (dx, dy) (all divided by the package length, zeros for a
missing neighbour), package angle, one-hot id of size 40]``. Entries 24-29 get N(0, 1e-3)
noise and entry 30 N(0, 1e-3), drawn from the step key. Lidar ray ``k`` leaves the hull origin
in the world direction ``(sin(0.15 k), -cos(0.15 k))`` and, as in the fork, hits only the
ground, so it is computed analytically against the flat ground. The critic's global state is
the concatenation of the observations (the fork's ``share_obs``, 142 values).

Rewards per step, split as in the fork (``reward_mech local``, ``--ir_use_pos``):
``individual_i = delta(-5 |hull angle_i|) - 5 [walker i fell] + 5 delta(hull x_i)``;
``team = (130 / 30) delta(package x) - 50 [package touched the ground or last walker x < 0]``.
A fall (the hull touches the ground), a drop, or the last walker passing the finish line
``(terrain_length - 10) * 14 / 30 = 18.67 m`` terminates the episode. The fork had no time
limit; ``max_steps`` (default 500) truncates here, ``max_steps <= 0`` turns it off.

How this differs from Box2D (the fork's physics), every known way:

* Ground: flat at ``terrain_height``; the reference's gentle "grass" random walk (|dy| about
  0.15 m over 50 terrain steps) is not modelled. There is no terrain end wall.
* Solver: reduced coordinates per walker (joints cannot separate; Box2D's joints are soft
  constraints that converge with 180 velocity / 60 position iterations). Velocity solve by
  ``solver_iters`` projected Gauss-Seidel sweeps with warm starting; penetration and limit
  violation are corrected by a Baumgarte velocity bias (Box2D corrects positions in a separate
  position pass that adds no velocity). Contacts are speculative point contacts; Box2D's polygon
  skin (0.01 m), linear slop and max-translation / max-rotation clamps are not modelled.
* Contact geometry: legs touch the ground at the two bottom corners of each leg segment (upper
  legs too, for kneeling); hulls touch the package at the hull's three top vertices against
  the package's bottom face. Not modelled: package corners against a hull, contacts of a hull
  with another walker's hull, and the physical response of a hull or the package on the ground
  (these contacts are detected, within ``contact_tol``, and end the episode at once, as the
  fork's ``terminate_on_fall`` does; walkers never touch each other in the fork except hull
  to hull).
* Joint limits: one speculative unilateral row for the nearer limit, so a joint stops at its
  limit. Box2D's limit is not speculative and its position pass corrects only beyond
  b2_angularSlop (2 degrees), so a loaded Box2D joint rests up to 0.035 rad past the limit
  (measured: knee -1.633 crouched, hip 1.131 pushed); its limit state machine and 3x3 block
  solve are not reproduced either. (Modelling the slop was tried: it made a walker holding a
  standing pose fall under the reset push, which Box2D does not.)
  Motors are solved with the articulated effective mass.
* Reset: Box2D creates the legs 0.53 m off their hip anchors; the fork's zero-action step
  inside ``reset`` leaves the knee anchors still 0.2 m apart, and the next step's position pass
  snaps them in, crouching the walker. Joints cannot separate here, so reset starts from the
  state Box2D 2.3.10 reaches after that snap (measured on the fork's scene): joints
  ``initial_joints`` with speeds ``initial_joint_speeds``, hull level, the lowest foot corner
  ``initial_foot_gap`` above the ground (Box2D's 0.037 m less its 0.015 m resting skin), the
  package at ``terrain_height + 3 leg_h`` as in the reference. From there the zero-action
  collapse tracks Box2D's within a few centimetres (hull 5.26 m at step 30, Box2D 5.25). The
  agent's first action therefore acts on a settled pose, while in Box2D it acts during the
  snap (e.g. a = (-0.5, 0.5, ...) throws Box2D's knees past their limit in that step). The
  horizontal hull push ``U(-5, 5) N`` is applied as one step's velocity change on the hull
  mass, with the uniform drawn as ``erf(z / sqrt 2)`` of a normal shared with the
  observation noise. Step counts are one lower than the fork's (its snap step is our reset).
* Ground contact flags and fall / drop detection use a distance test (``contact_tol``)
  after the step, instead of Box2D's BeginContact callbacks.
* Hip angle reference: the fork creates its legs tilted by +-0.05 rad, and Box2D measures a
  revolute joint's angle from the bodies' angles at creation, so the fork's observed hip
  angle and its hip limits are offset by -+0.05 rad from the true leg angle. Here the hip
  angle is the true leg angle; at a given standing pose the hulls sit about 2.5 cm higher
  than in Box2D (found by the Box2D comparison in ``tests/test_multiwalker_box2d.py``).
* Lidar and observation as the fork; the one-hot id has the fork's 40 slots.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs.core import Done, MultiAgentEnv, Rewards
from envs.multiwalker import physics
from envs.multiwalker.physics import PACKAGE_DOF, WALKER_DOF

SCALE = 30.0
_HULL_PX = [(-30, 9), (6, 9), (34, 1), (34, -8), (-30, -8)]
HULL_POLY = tuple((x / SCALE, y / SCALE) for x, y in _HULL_PX)
HULL_TOP = (0, 1, 2)  # vertices that can touch the package from below
N_WALKERS = 2
MAX_AGENTS = 40  # the fork's one-hot size
N_LIDAR = 10
N_FEET = 8  # bottom corners of 4 leg segments
ROWS_PER_WALKER = 4 + 4 + 2 * N_FEET
ROWS_PACKAGE = 2 * len(HULL_TOP)  # per walker
LOWER_FEET = ((2, 3), (6, 7))  # foot points of lower leg 1 and lower leg 2

# Row layout of a walker: 4 motors, 4 limits, then (tangent, normal) per foot point; a
# friction (tangent) row is bounded by the impulse of the normal row that follows it.
WALKER_FRICTION_OF = tuple([-1] * 8 + [r for k in range(N_FEET) for r in (9 + 2 * k, -1)])


def package_friction_of(n_walkers: int) -> tuple[int, ...]:
    return tuple(r for k in range(n_walkers * len(HULL_TOP)) for r in (2 * k + 1, -1))


_HULL_MASS1, _HULL_COM, _HULL_I1 = physics.polygon_mass(np.array(HULL_POLY), 1.0)


@struct.dataclass
class MultiwalkerParams:
    # World and solver.
    dt: float = 1.0 / 50.0
    gravity: float = -10.0
    solver_iters: int = struct.field(pytree_node=False, default=12)
    baumgarte: float = 0.2
    contact_tol: float = 0.02  # distance that counts as touching (Box2D skins: 2 x 0.01 m)
    # Bodies (metres, kg / m^2); the hull polygon is the module constant HULL_POLY.
    hull_density: float = 5.0
    leg_w: float = 8.0 / SCALE
    leg_h: float = 34.0 / SCALE
    leg_down: float = -8.0 / SCALE
    lower_leg_width_ratio: float = 0.8
    leg_density: float = 1.0
    package_length: float = 240.0 / SCALE * N_WALKERS / 1.75
    package_height: float = 10.0 / SCALE
    package_density: float = 1.0
    # Friction (Box2D mixes sqrt(f1 f2)).
    friction_ground: float = 2.5
    friction_leg: float = 0.2
    friction_hull: float = 0.1
    friction_package: float = 0.5
    # Joints and motors.
    motor_torque: float = 80.0
    speed_hip: float = 4.0
    speed_knee: float = 6.0
    hip_limits: tuple = (-0.8, 1.1)
    knee_limits: tuple = (-1.6, -0.1)
    # Layout.
    terrain_height: float = 400.0 / SCALE / 4.0
    terrain_step: float = 14.0 / SCALE
    terrain_startpad: int = 20
    terrain_length: int = int(200 * N_WALKERS / 8)
    walker_spacing_steps: float = 10.0
    # Pose the fork's reset leaves (hip1, knee1, hip2, knee2) and its joint speeds: Box2D
    # creates the legs 0.53 m off their hip anchors and its position solver snaps them in, which
    # crouches the walker (measured with Box2D 2.3.10 on the fork's scene, see the docstring).
    initial_joints: tuple = (0.436, -0.885, 0.339, -0.884)
    initial_joint_speeds: tuple = (0.265, -0.502, 0.283, -0.538)
    initial_foot_gap: float = 0.022  # lowest foot corner above the ground
    initial_random: float = 5.0
    # Observation.
    fps: float = 50.0
    viewport_w: float = 600.0 / SCALE
    viewport_h: float = 400.0 / SCALE
    lidar_range: float = 160.0 / SCALE
    position_noise: float = 1e-3
    angle_noise: float = 1e-3
    # Rewards (IRAT's multiwalker_irat.sh) and the episode.
    forward_reward: float = 1.0
    package_reward_per_m: float = 130.0 / SCALE
    fall_reward: float = -5.0
    drop_reward: float = -50.0
    hull_angle_coef: float = 5.0
    position_reward: float = 5.0  # --ir_use_pos
    max_steps: int = 500


@struct.dataclass
class MultiwalkerState:
    q: jax.Array  # [N, 7] hull origin x, y, hull angle, hip1, knee1, hip2, knee2
    qd: jax.Array  # [N, 7]
    pkg: jax.Array  # [3] package centre x, y, angle
    pkg_d: jax.Array  # [3]
    lam_w: jax.Array  # [N, 24] impulses of the last step on walker rows (warm start)
    lam_p: jax.Array  # [N * 6] impulses of the last step on hull-package rows
    t: jax.Array


# Points on a walker are chains ``p + sum_s R(phi_s) c_s`` whose local vectors ``c_s`` are
# linear in the geometry parameters g = (1, leg_down, leg_h, leg_w / 2, lower leg half width);
# they are built once here as coefficient arrays [P, 5, 2, 5], and ``coef @ g`` gives chains.
_G = np.eye(5)
_ONE, _LD, _LH, _HW, _LW = _G
_ZERO = np.zeros(5)


def _chain(*parts):
    """A point as a [5, 2, 5] coefficient chain: ``parts`` are (segment, (x, y)) pairs."""
    out = np.zeros((physics.N_SEG, 2, 5))
    for seg, (x, y) in parts:
        out[seg] = np.stack([x, y])
    return out


def _build_chains():
    hip = (0, (_ZERO, _LD))
    com = [_chain((0, (_HULL_COM[0] * _ONE, _HULL_COM[1] * _ONE)))]
    feet, boxes = [], []
    for up, lo in ((1, 2), (3, 4)):
        knee = (up, (_ZERO, -_LH))
        com.append(_chain(hip, (up, (_ZERO, -_LH / 2))))
        com.append(_chain(hip, knee, (lo, (_ZERO, -_LH / 2))))
        feet += [_chain(hip, (up, (sx * _HW, -_LH))) for sx in (-1.0, 1.0)]
        feet += [_chain(hip, knee, (lo, (sx * _LW, -_LH))) for sx in (-1.0, 1.0)]
        corners = ((-1.0, 0.0), (1.0, 0.0), (1.0, -1.0), (-1.0, -1.0))
        boxes += [_chain(hip, (up, (sx * _HW, sy * _LH))) for sx, sy in corners]
        boxes += [_chain(hip, knee, (lo, (sx * _LW, sy * _LH))) for sx, sy in corners]
    verts = [_chain((0, (x * _ONE, y * _ONE))) for x, y in HULL_POLY]
    return {k: np.stack(v) for k, v in (("com", com), ("feet", feet), ("verts", verts),
                                         ("boxes", boxes + verts))}


_CHAINS = _build_chains()


@dataclasses.dataclass(frozen=True)
class Multiwalker(MultiAgentEnv):
    name = "multiwalker"
    n_agents = N_WALKERS
    obs_dim = 31 + MAX_AGENTS
    continuous_action_dim = 4
    params_cls = MultiwalkerParams
    supported_actions = ("continuous",)

    def __post_init__(self):
        if self.action_type != "continuous":
            raise ValueError(
                f"multiwalker has no {self.action_type!r} actions; valid choice: continuous"
            )

    # -- geometry --------------------------------------------------------------------------
    def _chains(self, p, which=("com", "feet", "verts")):
        """Point chains of one walker: COMs [5], foot corners [8], hull vertices [5] (and
        "boxes": the 4 corners of each leg segment, then the hull polygon, for drawing)."""
        hw = p.leg_w / 2
        g = jnp.stack([1.0, p.leg_down, p.leg_h, hw, hw * p.lower_leg_width_ratio])
        return tuple(jnp.asarray(_CHAINS[k], jnp.float32) @ g for k in which)

    def _mass_props(self, p):
        leg_area = p.leg_w * p.leg_h
        m_up = p.leg_density * leg_area
        m_lo = m_up * p.lower_leg_width_ratio
        i_up = m_up * (p.leg_w**2 + p.leg_h**2) / 12.0
        i_lo = m_lo * ((p.leg_w * p.lower_leg_width_ratio) ** 2 + p.leg_h**2) / 12.0
        m_hull = p.hull_density * _HULL_MASS1
        i_hull = p.hull_density * _HULL_I1
        masses = jnp.stack([m_hull, m_up, m_lo, m_up, m_lo])
        inertias = jnp.stack([i_hull, i_up, i_lo, i_up, i_lo])
        m_pkg = p.package_density * p.package_length * p.package_height
        i_pkg = m_pkg * (p.package_length**2 + p.package_height**2) / 12.0
        return masses, inertias, m_pkg, i_pkg

    def start_x(self, p):
        x0 = p.terrain_step * p.terrain_startpad / 2.0
        return x0 + jnp.arange(self.n_agents) * p.walker_spacing_steps * p.terrain_step

    def finish_x(self, p):
        return (p.terrain_length - 10) * p.terrain_step

    # -- API -------------------------------------------------------------------------------
    def reset(self, key, params):
        p = params
        n = self.n_agents
        # One draw serves the push and the observation noise (every PRNG call is a sizeable
        # piece of the compiled program): erf(z / sqrt 2) of a standard normal z is U(-1, 1).
        z = jax.random.normal(key, (n, 8))
        joints = jnp.asarray(p.initial_joints, jnp.float32)
        q = jnp.concatenate([jnp.zeros(3), joints])
        _, feet, _ = self._chains(p)
        foot_pos, _, _ = physics.chain_kinematics(q, jnp.zeros(WALKER_DOF), feet)
        y0 = p.terrain_height + p.initial_foot_gap - jnp.min(foot_pos[:, 1])
        lower = jnp.stack([foot_pos[list(ix), 1].min() for ix in LOWER_FEET]) + y0
        xs = self.start_x(p)
        q = jnp.tile(q, (n, 1)).at[:, 0].set(xs).at[:, 1].set(y0)
        masses, _, _, _ = self._mass_props(p)
        push = jax.scipy.special.erf(z[:, 7] / np.sqrt(2.0)) * p.initial_random
        qd = jnp.zeros((n, WALKER_DOF)).at[:, 0].set(push * p.dt / masses[0])
        qd = qd.at[:, 3:].set(jnp.asarray(p.initial_joint_speeds, jnp.float32))
        pkg_y = p.terrain_height + 3.0 * p.leg_h
        pkg = jnp.array([0.0, 0.0, 0.0]).at[0].set(jnp.mean(xs)).at[1].set(pkg_y)
        state = MultiwalkerState(
            q=q,
            qd=qd,
            pkg=pkg,
            pkg_d=jnp.zeros(PACKAGE_DOF),
            lam_w=jnp.zeros((n, ROWS_PER_WALKER)),
            lam_p=jnp.zeros(n * ROWS_PACKAGE),
            t=jnp.int32(0),
        )
        # The reset state's contact flags and hull velocity (the hull does not turn) follow from
        # the pose above; the full ``events`` would be a second copy of the kinematics.
        ev = {
            "leg_contact": jnp.broadcast_to(lower - p.terrain_height < p.contact_tol, (n, 2)),
            "hull_vel": qd[:, :2],
        }
        return self._observe(z[:, :7], state, p, ev), state

    def step(self, key, state, actions, params):
        p = params
        new = self.physics_step(state, actions, p)
        ev = self.events(new, p)
        shaping = lambda s: -p.hull_angle_coef * jnp.abs(s.q[:, 2])
        individual = (
            shaping(new)
            - shaping(state)
            + p.fall_reward * ev["fallen"]
            + p.position_reward * (new.q[:, 0] - state.q[:, 0])
        )
        last_x = new.q[-1, 0]
        dropped = ev["package_ground"] | (last_x < 0.0)
        team = p.forward_reward * p.package_reward_per_m * (new.pkg[0] - state.pkg[0])
        team = team + p.drop_reward * dropped
        finished = last_x > self.finish_x(p)
        terminated = dropped | jnp.any(ev["fallen"]) | finished
        truncated = (p.max_steps > 0) & (new.t >= p.max_steps) & ~terminated
        info = {"fallen": ev["fallen"], "dropped": dropped, "finished": finished}
        obs = self.observe(key, new, p, ev)
        rewards = Rewards(individual=individual, team=team)
        return obs, new, rewards, Done(terminated=terminated, truncated=truncated), info

    # -- physics ---------------------------------------------------------------------------
    def physics_step(self, state, actions, p) -> MultiwalkerState:
        n = self.n_agents
        dt = p.dt
        com, feet, verts = self._chains(p)
        top = verts[np.array(HULL_TOP)]
        masses, inertias, m_pkg, i_pkg = self._mass_props(p)

        def per_walker(q, qd):
            mass, force = physics.walker_dynamics(q, qd, com, masses, inertias, p.gravity)
            fpos, fjac, _ = physics.chain_kinematics(q, qd, feet)
            tpos, tjac, _ = physics.chain_kinematics(q, qd, top)
            return mass, force, fpos, fjac, tpos, tjac

        mass, force, fpos, fjac, tpos, tjac = jax.vmap(per_walker)(state.q, state.qd)
        # M is symmetric positive definite: a Cholesky solve is smaller to compile than inv.
        chol = jax.scipy.linalg.cho_factor(mass)
        minv = jax.vmap(lambda c: jax.scipy.linalg.cho_solve((c, False), jnp.eye(WALKER_DOF)))(
            chol[0]
        )  # [N, 7, 7]
        qd = state.qd + dt * jnp.einsum("nij,nj->ni", minv, force)
        pkg_d = state.pkg_d + dt * jnp.array([0.0, p.gravity, 0.0])

        # Walker rows: 4 motors, 4 limits, then (tangent, normal) for each foot point.
        a = jnp.clip(actions.astype(jnp.float32), -1.0, 1.0)
        speeds = jnp.array([p.speed_hip, p.speed_knee, p.speed_hip, p.speed_knee])
        eye = jnp.eye(WALKER_DOF)[np.array(physics.JOINT_DOFS)]  # [4, 7]
        motor_j = jnp.broadcast_to(eye, (n, 4, WALKER_DOF))
        motor_t = speeds * jnp.sign(a)
        motor_cap = p.motor_torque * jnp.abs(a) * dt

        lims = jnp.array([p.hip_limits, p.knee_limits, p.hip_limits, p.knee_limits])
        ang = state.q[:, 3:]
        gap_lo, gap_hi = ang - lims[:, 0], lims[:, 1] - ang
        use_lo = gap_lo < gap_hi
        lim_sign = jnp.where(use_lo, 1.0, -1.0)
        lim_j = motor_j * lim_sign[..., None]
        lim_t = physics.unilateral_target(jnp.where(use_lo, gap_lo, gap_hi), dt, p.baumgarte)

        foot_gap = fpos[..., 1] - p.terrain_height
        foot_n_t = physics.unilateral_target(foot_gap, dt, p.baumgarte)
        foot_j = jnp.stack([fjac[:, :, 0], fjac[:, :, 1]], axis=2)  # [N, 8, 2, 7]
        foot_t = jnp.stack([jnp.zeros_like(foot_n_t), foot_n_t], axis=2)
        mu_leg = jnp.sqrt(p.friction_leg * p.friction_ground)

        inf = jnp.full((n, 4), jnp.inf)
        zeros = jnp.zeros((n, 4))
        w_j = jnp.concatenate([motor_j, lim_j, foot_j.reshape(n, 2 * N_FEET, WALKER_DOF)], 1)
        w_t = jnp.concatenate([motor_t, lim_t, foot_t.reshape(n, 2 * N_FEET)], 1)
        foot_hi = jnp.broadcast_to(jnp.array([0.0, jnp.inf]), (n, N_FEET, 2)).reshape(n, -1)
        w_lo = jnp.concatenate([-motor_cap, zeros, jnp.zeros((n, 2 * N_FEET))], 1)
        w_hi = jnp.concatenate([motor_cap, inf, foot_hi], 1)
        foot_mu = jnp.broadcast_to(jnp.array([1.0, 0.0]), (n, N_FEET, 2)).reshape(n, -1)
        w_mu = jnp.concatenate([jnp.zeros((n, 8)), mu_leg * foot_mu], 1)
        walker_rows = {
            "jac": w_j,
            "w": jnp.einsum("nij,nmj->nmi", minv, w_j),
            "target": w_t,
            "lo": w_lo,
            "hi": w_hi,
            "mu": w_mu,
            "friction_of": WALKER_FRICTION_OF,
        }

        # Package rows: (tangent, normal) for each hull top vertex against the package bottom.
        rel = tpos - state.pkg[:2]  # [N, 3, 2]
        local = physics.rot(-state.pkg[2], rel)
        half_h = p.package_height / 2
        valid = (jnp.abs(local[..., 0]) <= p.package_length / 2) & (local[..., 1] < 0.0)
        normal = physics.rot(state.pkg[2], jnp.array([0.0, -1.0]))
        tangent = physics.rot(state.pkg[2], jnp.array([1.0, 0.0]))
        pkg_gap = -local[..., 1] - half_h
        own = jnp.eye(n)  # a package row acts on its own walker only

        def pkg_row(direction):
            wpart = jnp.einsum("d,nkdi->nki", direction, tjac)  # [N, 3, 7]
            wpart = jnp.einsum("nki,nw->nkwi", wpart, own)  # [N, 3, N, 7]
            ppart = -jnp.stack(
                [
                    jnp.broadcast_to(direction[0], rel.shape[:2]),
                    jnp.broadcast_to(direction[1], rel.shape[:2]),
                    jnp.einsum("d,nkd->nk", direction, physics.perp(rel)),
                ],
                axis=-1,
            )
            return wpart, ppart

        (tw, tp), (nw, np_) = pkg_row(tangent), pkg_row(normal)
        m_p = n * ROWS_PACKAGE
        jac_w = jnp.stack([tw, nw], axis=2).reshape(m_p, n, WALKER_DOF)
        jac_p = jnp.stack([tp, np_], axis=2).reshape(m_p, PACKAGE_DOF)
        pkg_inv = jnp.stack([1.0 / m_pkg, 1.0 / m_pkg, 1.0 / i_pkg])
        pkg_n_t = physics.unilateral_target(pkg_gap, dt, p.baumgarte)
        mu_hp = jnp.sqrt(p.friction_hull * p.friction_package)
        package_rows = {
            "jac_w": jac_w,
            "w_w": jnp.einsum("nij,mnj->mni", minv, jac_w),
            "jac_p": jac_p,
            "w_p": jac_p * pkg_inv,
            "target": jnp.stack([jnp.zeros_like(pkg_n_t), pkg_n_t], axis=-1).reshape(-1),
            "lo": jnp.zeros(m_p),
            "hi": jnp.stack(
                [jnp.zeros_like(pkg_gap), jnp.where(valid, jnp.inf, 0.0)], -1
            ).reshape(-1),
            "mu": jnp.stack(
                [jnp.where(valid, mu_hp, 0.0), jnp.zeros_like(pkg_gap)], -1
            ).reshape(-1),
            "friction_of": package_friction_of(n),
        }

        qd, pkg_d, lam_w, lam_p = physics.pgs_solve(
            walker_rows, package_rows, qd, pkg_d, state.lam_w, state.lam_p, p.solver_iters
        )
        return state.replace(
            q=state.q + dt * qd,
            qd=qd,
            pkg=state.pkg + dt * pkg_d,
            pkg_d=pkg_d,
            lam_w=lam_w,
            lam_p=lam_p,
            t=state.t + 1,
        )

    # -- observation -----------------------------------------------------------------------
    def geometry(self, state, p):
        """World positions: foot corners ``[N, 8, 2]``, hull vertices ``[N, 5, 2]``, hull COM
        velocity ``[N, 2]`` and package corners ``[4, 2]``."""
        com, feet, verts = self._chains(p)
        points = jnp.concatenate([feet, verts])  # both rigidly posed by q: one kinematics call
        pos = jax.vmap(lambda q: physics.chain_kinematics(q, jnp.zeros_like(q), points)[0])(
            state.q
        )
        fpos, vpos = pos[:, :N_FEET], pos[:, N_FEET:]
        # The hull COM moves with the hull: v + omega x R(theta) c.
        r_com = physics.rot(state.q[:, 2:3], com[0, 0][None, :])[:, 0]
        vcom = state.qd[:, :2] + state.qd[:, 2:3] * physics.perp(r_com)
        half = jnp.array([p.package_length / 2, p.package_height / 2])
        signs = jnp.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
        corners = state.pkg[:2] + physics.rot(state.pkg[2], signs * half)
        return fpos, vpos, vcom, corners

    def events(self, state, p):
        """Contact flags (lower legs on the ground ``[N, 2]``, hull on the ground ``[N]``,
        package on the ground) and the hull COM velocity ``[N, 2]`` the observation needs."""
        fpos, vpos, vcom, corners = self.geometry(state, p)
        g, tol = p.terrain_height, p.contact_tol
        lower = jnp.stack([fpos[:, list(ix), 1].min(axis=1) for ix in LOWER_FEET], axis=1)
        return {
            "leg_contact": lower - g < tol,  # [N, 2]
            "fallen": vpos[..., 1].min(axis=1) - g < tol,
            "package_ground": corners[:, 1].min() - g < tol,
            "hull_vel": vcom,
        }

    def observe(self, key, state, p, ev=None):
        ev = self.events(state, p) if ev is None else ev
        return self._observe(jax.random.normal(key, (self.n_agents, 7)), state, p, ev)

    def _observe(self, noise, state, p, ev):
        """The observation with standard-normal ``noise [N, 7]`` for entries 24-30."""
        n = self.n_agents
        vcom = ev["hull_vel"]
        q, qd = state.q, state.qd
        contact = ev["leg_contact"].astype(jnp.float32)
        legs = []
        for j, (hip, knee) in enumerate(((3, 4), (5, 6))):
            legs += [
                q[:, hip],
                qd[:, hip] / p.speed_hip,
                q[:, knee] + 1.0,
                qd[:, knee] / p.speed_knee,
                contact[:, j],
            ]
        hull = [
            q[:, 2],
            2.0 * qd[:, 2] / p.fps,
            0.3 * vcom[:, 0] * p.viewport_w / p.fps,
            0.3 * vcom[:, 1] * p.viewport_h / p.fps,
        ]
        angles = 1.5 * jnp.arange(N_LIDAR) / 10.0
        height = q[:, 1:2] - p.terrain_height
        lidar = jnp.clip(height / (jnp.cos(angles) * p.lidar_range), 0.0, 1.0)

        pos = q[:, :2]
        lp = p.package_length
        left = jnp.concatenate([pos[:1], pos[:-1]]) - pos
        right = jnp.concatenate([pos[1:], pos[-1:]]) - pos
        has_left = (jnp.arange(n) > 0)[:, None]
        has_right = (jnp.arange(n) < n - 1)[:, None]
        nb_noise = p.position_noise * noise[:, :4]
        left = jnp.where(has_left, left / lp + nb_noise[:, :2], 0.0)
        right = jnp.where(has_right, right / lp + nb_noise[:, 2:], 0.0)
        pkg = (state.pkg[:2] - pos) / lp + p.position_noise * noise[:, 4:6]
        pkg_ang = state.pkg[2] + p.angle_noise * noise[:, 6]
        one_hot = jnp.eye(n, MAX_AGENTS)
        cols = jnp.stack(hull + legs, axis=1)
        return jnp.concatenate(
            [cols, lidar, left, right, pkg, pkg_ang[:, None], one_hot], axis=1
        ).astype(jnp.float32)

    # -- drawing ---------------------------------------------------------------------------
    def draw(self, ax, state, params):
        """Draw one frame (ground, hulls, legs, package) on a matplotlib Axes in metres and set
        the axis limits around the scene. ``state`` is one unbatched state."""
        from matplotlib.patches import Polygon

        p = params
        (chains,) = self._chains(p, ("boxes",))
        pts = jax.vmap(lambda q: physics.chain_kinematics(q, jnp.zeros_like(q), chains)[0])(
            jnp.asarray(state.q)
        )
        pts = np.asarray(pts)
        _, _, _, corners = self.geometry(state, p)
        corners = np.asarray(corners)
        xs = np.concatenate([pts[..., 0].ravel(), corners[:, 0]])
        colors = ["tab:blue", "tab:orange", "tab:green", "tab:red"]
        g = float(p.terrain_height)
        x_lo, x_hi = float(xs.min()) - 1.0, float(xs.max()) + 1.0
        ax.fill_between([x_lo, x_hi], [g - 1.0, g - 1.0], [g, g], color="0.6", lw=0)
        ax.plot([x_lo, x_hi], [g, g], color="0.3", lw=1)
        for w in range(pts.shape[0]):
            c = colors[w % len(colors)]
            for leg in range(4):
                shade = 0.6 if leg in (0, 1) else 1.0  # far leg lighter
                ax.add_patch(
                    Polygon(pts[w, 4 * leg : 4 * leg + 4], closed=True, fc=c, ec="k",
                            lw=0.5, alpha=shade)
                )
            ax.add_patch(Polygon(pts[w, 16:], closed=True, fc=c, ec="k", lw=0.8))
        ax.add_patch(Polygon(corners, closed=True, fc="saddlebrown", ec="k", lw=0.8))
        ax.set_xlim(x_lo, x_hi)
        ax.set_ylim(g - 1.0, g - 1.0 + (x_hi - x_lo) * 0.5)
        ax.set_aspect("equal")
        return ax
