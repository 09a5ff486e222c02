"""The objective terms of IRAT and its baselines, one small pure function each.

Every function works per sample (arrays of one shape) and returns per-sample values; the
trainer averages them over valid samples. Objectives ``J`` are to be *maximised*; the trainer
minimises ``-J``. Notation: pi_I is the individual (behaviour) policy, pi_T the team policy.
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import optax


def ppo_clip(ratio, adv, eps):
    """PPO's clipped surrogate ``min(r A, clip(r, 1 - eps, 1 + eps) A)`` (paper section 2)."""
    chex.assert_equal_shape([ratio, adv])
    return jnp.minimum(ratio * adv, jnp.clip(ratio, 1.0 - eps, 1.0 + eps) * adv)


class IndividualTerms(NamedTuple):
    """Per-sample parts of pi_I's cooperation-oriented objective."""

    objective: jax.Array  # J: eq. 3-4 (or J_CLIP without ICP)
    sigma: jax.Array  # pi_I(a) / pi_T,old(a), eq. 1
    j_clip: jax.Array  # PPO's clipped surrogate of pi_I
    j_irat: jax.Array  # clip(sigma, low, high) A, eq. 2


def sigma_bounds(xi, sigma_clip="symmetric"):
    """The clip range of sigma in eq. 2: ``[1 - xi, 1 + xi]``, or ``[0, xi]`` for the authors'
    continuous-Attack variant ``sigma_clip="zero_to_xi"``."""
    if sigma_clip == "zero_to_xi":
        return 0.0, xi
    return 1.0 - xi, 1.0 + xi


def irat_individual(logp_new, logp_old, logp_team_old, adv, eps, xi, sigma_clip="symmetric",
                    use_icp=True, floor=-50.0) -> IndividualTerms:
    """The cooperation-oriented objective of pi_I, eq. 1-4, per sample.

    * ``sigma = pi_I(a) / pi_T,old(a)`` (eq. 1), in log space; pi_T's rollout-time log-prob is
      a constant (floored at ``floor`` as the reference does), the gradient flows through pi_I.
    * ``J_IRAT = clip(sigma, low, high) A`` (eq. 2, bounds from :func:`sigma_bounds`).
    * per sample ``max(J_CLIP, J_IRAT)`` where ``sigma <= 1`` (eq. 3) and ``min(J_CLIP, J_IRAT)``
      where ``sigma > 1`` (eq. 4), the switch taken on the value of sigma (no gradient).

    With ``use_icp`` false (ablations KL, KLTCP) it is plain ``J_CLIP``; the switch may be a
    traced 0/1 value.
    """
    chex.assert_equal_shape([logp_new, logp_old, logp_team_old, adv])
    ratio = jnp.exp(logp_new - logp_old)
    j_clip = ppo_clip(ratio, adv, eps)
    sigma = jnp.exp(logp_new - jnp.maximum(jax.lax.stop_gradient(logp_team_old), floor))
    low, high = sigma_bounds(xi, sigma_clip)
    j_irat = jnp.clip(sigma, low, high) * adv
    s = jax.lax.stop_gradient(sigma)
    j = jnp.where(s <= 1.0, jnp.maximum(j_clip, j_irat), jnp.minimum(j_clip, j_irat))
    return IndividualTerms(jnp.where(use_icp, j, j_clip), sigma, j_clip, j_irat)


class TeamTerms(NamedTuple):
    """Per-sample parts of pi_T's off-policy objective."""

    objective: jax.Array  # eq. 7's clipped surrogate (or rho A without TCP)
    rho: jax.Array  # pi_T(a) / pi_I,old(a), eq. 6
    unclipped: jax.Array  # rho A


def irat_team(logp_new, logp_behaviour_old, adv, zeta, use_tcp=True,
              floor=-50.0) -> TeamTerms:
    """The team policy's importance-sampled objective, eq. 6-7 without the KL term, per sample.

    ``rho = pi_T(a) / pi_I,old(a)`` (eq. 6), then ``min(rho A, clip(rho, 1 - zeta, 1 + zeta) A)``;
    with ``use_tcp`` false (ablations KL, KLICP) the unclipped ``rho A`` (the switch may be a
    traced 0/1 value).
    """
    chex.assert_equal_shape([logp_new, logp_behaviour_old, adv])
    rho = jnp.exp(logp_new - jnp.maximum(jax.lax.stop_gradient(logp_behaviour_old), floor))
    unclipped = rho * adv
    return TeamTerms(jnp.where(use_tcp, ppo_clip(rho, adv, zeta), unclipped), rho, unclipped)


def individual_policy_loss(logp_new, logp_old, logp_team_old, adv, kl, entropy, valid, *,
                           eps, xi, alpha, ent_coef, use_icp, use_kl,
                           sigma_clip="symmetric", floor=-50.0):
    """pi_I's loss, eq. 5 with the entropy bonus, over the valid samples:

        L_I = -E[J] + use_kl * alpha * E[KL(pi_T,old || pi_I)] - ent_coef * E[H(pi_I)]

    with ``J`` from :func:`irat_individual` and ``kl`` the per-sample KL of the team policy
    at rollout time to pi_I. Returns ``(loss, metrics)``."""
    mean = lambda x: masked_mean(x, valid)
    t = irat_individual(logp_new, logp_old, logp_team_old, adv, eps, xi, sigma_clip, use_icp,
                        floor)
    kl_term = use_kl * alpha * mean(kl)
    loss = -mean(t.objective) - ent_coef * mean(entropy) + kl_term
    low, high = sigma_bounds(xi, sigma_clip)
    return loss, {
        "surrogate": mean(t.objective),
        "sigma": mean(t.sigma),
        "sigma_clip_frac": mean(clip_fraction(t.sigma, low, high)),
        "icp_active_frac": mean((t.objective != t.j_clip).astype(jnp.float32)),
        "kl": mean(kl),
        "kl_term": kl_term,
    }


def team_policy_loss(logp_new, logp_behaviour_old, adv, kl, entropy, valid, *, zeta, beta,
                     ent_coef, use_tcp, use_kl, floor=-50.0):
    """pi_T's loss, eq. 7 with the entropy bonus, over the valid samples:

        L_T = -E[J_T] + use_kl * beta * E[KL(pi_I,old || pi_T)] - ent_coef * E[H(pi_T)]

    with ``J_T`` from :func:`irat_team` (pi_I's samples, importance-weighted) and ``kl`` the
    per-sample KL of the behaviour policy at rollout time to pi_T. Returns
    ``(loss, metrics)``."""
    mean = lambda x: masked_mean(x, valid)
    t = irat_team(logp_new, logp_behaviour_old, adv, zeta, use_tcp, floor)
    kl_term = use_kl * beta * mean(kl)
    loss = -mean(t.objective) - ent_coef * mean(entropy) + kl_term
    return loss, {
        "surrogate": mean(t.objective),
        "rho": mean(t.rho),
        "clip_frac": mean(clip_fraction(t.rho, 1 - zeta, 1 + zeta)),
        "tcp_active_frac": mean((t.objective != t.unclipped).astype(jnp.float32)),
        "kl": mean(kl),
        "kl_term": kl_term,
        "entropy": mean(entropy),
    }


def ppo_policy_loss(ratio, advantages, entropy, valid, *, eps, ent_coef):
    """The single actor's loss of the baselines: one PPO-clip objective per advantage in
    ``advantages`` (one for IR, TR, RS, Transfer and Multi-Critic's weighted sum; two for
    PCGrad, which combines their gradients by surgery) and the entropy bonus. Returns
    ``(parts, metrics)``: ``parts`` maps ``objective0``, ``objective1``, ... and ``entropy``
    to losses whose sum is the actor's loss."""
    mean = lambda x: masked_mean(x, valid)
    surrogates = [mean(ppo_clip(ratio, a, eps)) for a in advantages]
    parts = {f"objective{i}": -s for i, s in enumerate(surrogates)}
    parts["entropy"] = -ent_coef * mean(entropy)
    return parts, {"surrogate": sum(surrogates)}


def clipped_value_loss(value, value_old, target, clip, delta):
    """``max(huber(R - V), huber(R - V_clip))`` with ``V_clip = V_old + clip(V - V_old, +-clip)``
    (appendix B's critic loss with the reference's Huber, delta 10)."""
    chex.assert_equal_shape([value, value_old, target])
    v_clip = value_old + jnp.clip(value - value_old, -clip, clip)
    loss = optax.huber_loss(value, target, delta=delta)
    loss_clip = optax.huber_loss(v_clip, target, delta=delta)
    return jnp.maximum(loss, loss_clip)


def clip_fraction(ratio, low, high):
    """Fraction-of-samples indicator of a ratio lying outside ``[low, high]``."""
    return ((ratio < low) | (ratio > high)).astype(jnp.float32)


def masked_mean(x, mask):
    """Mean of ``x`` over the samples where ``mask`` is 1 (broadcast over trailing dims)."""
    mask = jnp.broadcast_to(mask, x.shape).astype(x.dtype)
    return jnp.sum(x * mask) / jnp.maximum(jnp.sum(mask), 1.0)
