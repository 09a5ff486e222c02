"""A planar rigid-body solver built for exactly one scene: bipedal walkers carrying a box.

Each walker is a floating hull with two legs of two segments (hull -> upper leg -> lower leg,
twice), described in *reduced coordinates* ``q = (x, y, theta, hip1, knee1, hip2, knee2)``:
``(x, y)`` is the hull body origin, ``theta`` the hull angle, and the joint angles are
``angle(child) - angle(parent)`` as in Box2D. The joints therefore never drift apart, which a
maximal-coordinate solver (Box2D) only approaches with many iterations. The package is a free
box ``(x, y, theta)``.

One step (semi-implicit Euler, like Box2D's ``b2World.Step``):

1. unconstrained velocity: ``qd += dt M(q)^-1 (sum_k J_k^T m_k (g - Jdot_k qd))``, with the
   Coriolis / centripetal term ``Jdot_k qd = -sum_s phidot_s^2 r_s`` of a planar chain;
2. a velocity-level constraint solve by projected Gauss-Seidel over accumulated impulses
   ("sequential impulses", Box2D's velocity solver), warm-started with the previous step's
   impulses: motors (velocity servo with an impulse cap), joint limits, leg-ground contacts
   with Coulomb friction and hull-vertex / package contacts with friction. Penetration and limit
   violation are corrected with a Baumgarte velocity bias; approaching contacts are
   speculative (a row lets a point reach the surface within the step, not pass it);
3. ``q += dt qd``.

Rows act on the stacked generalised velocity ``v = [walker_0 (7), ..., walker_{N-1} (7),
package (3)]``. Everything here is per environment; batch with ``jax.vmap``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

WALKER_DOF = 7
PACKAGE_DOF = 3
N_SEG = 5  # hull, upper leg 1, lower leg 1, upper leg 2, lower leg 2
# Absolute angle of each segment as a combination of (theta, hip1, knee1, hip2, knee2).
SEG_ANGLES = np.array(
    [[1, 0, 0, 0, 0], [1, 1, 0, 0, 0], [1, 1, 1, 0, 0], [1, 0, 0, 1, 0], [1, 0, 0, 1, 1]],
    np.float32,
)
JOINT_DOFS = (3, 4, 5, 6)  # hip1, knee1, hip2, knee2 inside a walker's q


def rot(angle: jax.Array, v: jax.Array) -> jax.Array:
    """Rotate vectors ``v [..., 2]`` by ``angle`` (broadcast)."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def perp(v: jax.Array) -> jax.Array:
    """``omega x v`` for unit ``omega``: (-v_y, v_x)."""
    return jnp.stack([-v[..., 1], v[..., 0]], axis=-1)


def polygon_mass(vertices: np.ndarray, density: float):
    """Mass, centroid and inertia about the centroid of a convex polygon (Box2D's formula)."""
    v = np.asarray(vertices, np.float64)
    signed = sum(v[i - 1, 0] * v[i, 1] - v[i, 0] * v[i - 1, 1] for i in range(len(v)))
    if signed < 0:  # clockwise: Box2D's convex hull makes every polygon counter-clockwise
        v = v[::-1]
    area, cen, inertia = 0.0, np.zeros(2), 0.0
    for i in range(len(v)):
        e1, e2 = v[i], v[(i + 1) % len(v)]
        d = e1[0] * e2[1] - e1[1] * e2[0]
        a = 0.5 * d
        area += a
        cen += a * (e1 + e2) / 3.0
        intx2 = e1[0] ** 2 + e2[0] * e1[0] + e2[0] ** 2
        inty2 = e1[1] ** 2 + e2[1] * e1[1] + e2[1] ** 2
        inertia += (0.25 / 3.0) * d * (intx2 + inty2)
    cen /= area
    mass = density * area
    i_origin = density * inertia
    return mass, cen, i_origin - mass * float(cen @ cen)


def chain_kinematics(q: jax.Array, qd: jax.Array, chains: jax.Array):
    """Positions, velocity Jacobians and bias accelerations of points on one walker.

    ``chains [P, 5, 2]`` gives every point as ``p + sum_s R(phi_s) chains[:, s]`` where ``phi_s``
    is the absolute angle of segment ``s``. Returns ``pos [P, 2]``, ``jac [P, 2, 7]`` (so that
    the point velocity is ``jac @ qd``) and ``bias [P, 2]`` (= ``Jdot qd``).
    """
    seg = jnp.asarray(SEG_ANGLES)
    phi = seg @ q[2:]
    phid = seg @ qd[2:]
    r = rot(phi[None, :], chains)  # [P, 5, 2]
    pos = q[:2] + r.sum(axis=1)
    j_ang = jnp.einsum("psd,sj->pdj", perp(r), seg)  # [P, 2, 5]
    eye = jnp.broadcast_to(jnp.eye(2), (chains.shape[0], 2, 2))
    jac = jnp.concatenate([eye, j_ang], axis=-1)
    bias = -jnp.einsum("s,psd->pd", phid**2, r)
    return pos, jac, bias


def walker_dynamics(q, qd, com_chains, masses, inertias, gravity):
    """Mass matrix ``M [7, 7]`` and generalised force ``f [7]`` (gravity minus velocity terms)."""
    _, jac, bias = chain_kinematics(q, qd, com_chains)  # [5, 2, 7], [5, 2]
    seg = jnp.asarray(SEG_ANGLES)
    j_rot = jnp.concatenate([jnp.zeros((N_SEG, 2)), seg], axis=-1)  # [5, 7]
    mass = jnp.einsum("k,kdi,kdj->ij", masses, jac, jac) + jnp.einsum(
        "k,ki,kj->ij", inertias, j_rot, j_rot
    )
    g = jnp.array([0.0, gravity])
    force = jnp.einsum("k,kdi,kd->i", masses, jac, g[None, :] - bias)
    return mass, force


def _clamp(lam, lo, hi, mu, friction_of):
    """Clamp impulses ``lam [..., m]`` to their bounds (friction rows: ``+-mu lam_normal``)."""
    lam = jnp.clip(lam, lo, hi)
    normal_idx = np.array([max(f, 0) for f in friction_of])
    is_fric = np.array([f >= 0 for f in friction_of])
    bound = mu * lam[..., normal_idx]
    return jnp.where(is_fric, jnp.clip(lam, -bound, bound), lam)


def pgs_solve(walker_rows, package_rows, v_w, v_p, lam_w, lam_p, iters: int):
    """Projected Gauss-Seidel over accumulated impulses ("sequential impulses").

    Two groups of rows, each a dict with ``target [..., m]``, ``lo``, ``hi``, ``mu`` and a static
    ``friction_of`` tuple (index of the normal row whose impulse bounds a friction row, else -1):

    * ``walker_rows``: rows on one walker's own velocity, ``jac`` ``[N, m, 7]`` and
      ``w = M^-1 jac^T`` ``[N, m, 7]``. Row ``r`` of every walker is solved at once: walkers
      share no degree of freedom, so this is exactly sequential.
    * ``package_rows``: rows coupling a walker and the package, ``jac_w``/``w_w`` ``[m, N, 7]``
      and ``jac_p``/``w_p`` ``[m, 3]``, solved one after another.

    Row ``i`` wants ``jac[i] . v == target[i]`` with its impulse kept in bounds. ``lam_w``
    ``[N, m]`` and ``lam_p`` ``[m]`` warm-start the impulses (clamped, then applied to ``v``).
    """
    wr, pr = walker_rows, package_rows
    lam_w = _clamp(lam_w, wr["lo"], wr["hi"], wr["mu"], wr["friction_of"])
    lam_p = _clamp(lam_p, pr["lo"], pr["hi"], pr["mu"], pr["friction_of"])
    v_w = v_w + jnp.einsum("nmi,nm->ni", wr["w"], lam_w) + jnp.einsum(
        "mni,m->ni", pr["w_w"], lam_p
    )
    v_p = v_p + pr["w_p"].T @ lam_p

    def inv(d):
        return jnp.where(d > 1e-9, 1.0 / jnp.maximum(d, 1e-9), 0.0)

    inv_w = inv(jnp.sum(wr["jac"] * wr["w"], axis=-1))  # [N, m]
    inv_p = inv(
        jnp.einsum("mni,mni->m", pr["jac_w"], pr["w_w"]) + jnp.sum(pr["jac_p"] * pr["w_p"], -1)
    )
    n_w, n_p = wr["target"].shape[-1], pr["target"].shape[-1]

    # Rows are looped over (lax.scan), not unrolled: the solver's program stays small and
    # compiles in a fraction of the time. Row data lead with the row axis so a step slices it.
    def bounds(fric_of, lo, hi):
        fric_of = np.asarray(fric_of)
        return jnp.asarray(np.where(fric_of >= 0, fric_of, 0)), jnp.asarray(fric_of >= 0), lo, hi

    w_f, w_is_f, _, _ = bounds(wr["friction_of"], None, None)
    p_f, p_is_f, _, _ = bounds(pr["friction_of"], None, None)
    w_xs = (
        jnp.arange(n_w),
        jnp.swapaxes(wr["jac"], 0, 1),  # [m, N, 7]
        jnp.swapaxes(wr["w"], 0, 1),
        wr["target"].T,  # [m, N]
        wr["lo"].T,
        wr["hi"].T,
        wr["mu"].T,
        inv_w.T,
        w_f,
        w_is_f,
    )
    p_xs = (
        jnp.arange(n_p), pr["jac_w"], pr["w_w"], pr["jac_p"], pr["w_p"], pr["target"],
        pr["lo"], pr["hi"], pr["mu"], inv_p, p_f, p_is_f,
    )

    def walker_row(carry, x):
        v_w, lam = carry  # [N, 7], [m, N]
        i, jac, w, target, lo, hi, mu, inv_d, f, is_f = x
        old = lam[i]
        new = old + (target - jnp.sum(jac * v_w, axis=-1)) * inv_d
        b = mu * lam[f]
        new = jnp.clip(new, jnp.where(is_f, -b, lo), jnp.where(is_f, b, hi))
        return (v_w + w * (new - old)[:, None], lam.at[i].set(new)), None

    def package_row(carry, x):
        v_w, v_p, lam = carry  # [N, 7], [3], [m]
        i, jac_w, w_w, jac_p, w_p, target, lo, hi, mu, inv_d, f, is_f = x
        old = lam[i]
        new = old + (target - jnp.sum(jac_w * v_w) - jnp.sum(jac_p * v_p)) * inv_d
        b = mu * lam[f]
        new = jnp.clip(new, jnp.where(is_f, -b, lo), jnp.where(is_f, b, hi))
        d = new - old
        return (v_w + w_w * d, v_p + w_p * d, lam.at[i].set(new)), None

    def sweep(_, carry):
        v_w, v_p, lam_w, lam_p = carry
        (v_w, lam_w), _ = jax.lax.scan(walker_row, (v_w, lam_w), w_xs)
        (v_w, v_p, lam_p), _ = jax.lax.scan(package_row, (v_w, v_p, lam_p), p_xs)
        return v_w, v_p, lam_w, lam_p

    init = (v_w, v_p, lam_w.T, lam_p)
    v_w, v_p, lam_w, lam_p = jax.lax.fori_loop(0, iters, sweep, init)
    return v_w, v_p, lam_w.T, lam_p


def unilateral_target(gap, dt, baumgarte):
    """Velocity a unilateral row must reach: speculative when apart, Baumgarte when violated."""
    return jnp.where(gap >= 0.0, -gap / dt, -baumgarte * gap / dt)
