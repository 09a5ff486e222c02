"""The objective terms of IRAT and its baselines, one small pure function each.

Every function works per sample (arrays of one shape) and returns per-sample values; the
trainer averages them over valid samples. Objectives ``J`` are to be *maximised*; the trainer
minimises ``-J``. Notation: pi_I is the individual (behaviour) policy, pi_T the team policy.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import optax


def ppo_clip(ratio, adv, eps):
    """PPO's clipped surrogate ``min(r A, clip(r, 1 - eps, 1 + eps) A)`` (paper section 2)."""
    chex.assert_equal_shape([ratio, adv])
    return jnp.minimum(ratio * adv, jnp.clip(ratio, 1.0 - eps, 1.0 + eps) * adv)


def irat_individual(logp_new, logp_old, logp_team_old, adv, eps, xi, sigma_clip="symmetric",
                    use_icp=True, floor=-50.0):
    """The cooperation-oriented objective of pi_I, eq. 1-5 without the KL term.

    * ``sigma = pi_I(a) / pi_T,old(a)`` (eq. 1), in log space; pi_T's rollout-time log-prob is
      a constant (floored at ``floor`` as the reference does), the gradient flows through pi_I.
    * ``J_IRAT = clip(sigma, 1 - xi, 1 + xi) A`` (eq. 2); ``sigma_clip="zero_to_xi"`` gives the
      reference's continuous-Attack variant ``clip(sigma, 0, xi) A``.
    * per sample ``max(J_CLIP, J_IRAT)`` where ``sigma <= 1`` (eq. 3) and ``min(J_CLIP, J_IRAT)``
      where ``sigma > 1`` (eq. 4), the switch taken on the value of sigma (no gradient).

    With ``use_icp`` false (ablations KL, KLTCP) it is plain ``J_CLIP``; the switch may be a
    traced 0/1 value.
    Returns ``(J, sigma, J_CLIP, J_IRAT)``.
    """
    chex.assert_equal_shape([logp_new, logp_old, logp_team_old, adv])
    ratio = jnp.exp(logp_new - logp_old)
    j_clip = ppo_clip(ratio, adv, eps)
    sigma = jnp.exp(logp_new - jnp.maximum(jax.lax.stop_gradient(logp_team_old), floor))
    low = 0.0 if sigma_clip == "zero_to_xi" else 1.0 - xi
    high = xi if sigma_clip == "zero_to_xi" else 1.0 + xi
    j_irat = jnp.clip(sigma, low, high) * adv
    s = jax.lax.stop_gradient(sigma)
    j = jnp.where(s <= 1.0, jnp.maximum(j_clip, j_irat), jnp.minimum(j_clip, j_irat))
    return jnp.where(use_icp, j, j_clip), sigma, j_clip, j_irat


def irat_team(logp_new, logp_behaviour_old, adv, zeta, use_tcp=True, floor=-50.0):
    """The team policy's importance-sampled objective, eq. 6-7 without the KL term.

    ``rho = pi_T(a) / pi_I,old(a)`` (eq. 6), then ``min(rho A, clip(rho, 1 - zeta, 1 + zeta) A)``;
    with ``use_tcp`` false (ablations KL, KLICP) the unclipped ``rho A`` (the switch may be a
    traced 0/1 value). Returns ``(J, rho)``.
    """
    chex.assert_equal_shape([logp_new, logp_behaviour_old, adv])
    rho = jnp.exp(logp_new - jnp.maximum(jax.lax.stop_gradient(logp_behaviour_old), floor))
    j = jnp.where(use_tcp, ppo_clip(rho, adv, zeta), rho * adv)
    return j, rho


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
