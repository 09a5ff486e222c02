"""Generalised advantage estimation and value normalisation.

GAE (Schulman et al. 2016, paper section 2), as a reverse scan over time:

    delta_t = r_t + gamma * (1 - terminal_t) * V_next_t - V_t
    A_t     = delta_t + gamma * lambda * (1 - episode_over_t) * A_{t+1}

where ``V_next_t`` is ``V_{t+1}`` or, at a time-limit end with bootstrapping on, the value of
the final observation. The reference treats time-limit ends as terminal (no bootstrap).

Value normalisation: ``"popart"`` (van Hasselt et al. 2016) keeps debiased running moments of
the returns, learns values in normalised space, and when the moments move rescales the critic's
output layer so that its *unnormalised* predictions are unchanged. The head stays trainable (the
reference's PopArt froze it by accident; this one does not). ``"running"`` normalises targets
with the same moments but never touches the head; ``"none"`` is the identity.

``"popart_reference"`` is the authors' PopArt as it ran (their ``algorithms/utils/popart.py``):
the head is frozen (its parameters are replaced after the optimiser was built, so only the
trunk learns), the moments are updated in every value-loss call with that minibatch's returns,
and the head is rescaled with the *non-debiased* standard deviation, ``sqrt(mean_sq - mean^2)``
clamped at 1e-4 (1 before the first update), without the mean shift: their "old" mean is the
same tensor as the new one, updated in place. Normalising still uses the debiased moments. See
:func:`reference_popart_update`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


def gae(rewards, values, next_values, terminal, episode_over, gamma, lam):
    """Advantages and returns, all arrays ``[T, ...]`` (time first)."""

    def step(carry, xs):
        r, v, v_next, term, over = xs
        delta = r + gamma * (1.0 - term) * v_next - v
        adv = delta + gamma * lam * (1.0 - over) * carry
        return adv, adv

    xs = (rewards, values, next_values, terminal.astype(rewards.dtype),
          episode_over.astype(rewards.dtype))
    _, adv = jax.lax.scan(step, jnp.zeros_like(rewards[0]), xs, reverse=True)
    return adv, adv + values


def standardise(x, mask, eps=1e-5):
    """``(x - mean) / (std + eps)`` over the valid samples, as the reference's buffer does."""
    m = jnp.broadcast_to(mask, x.shape).astype(x.dtype)
    n = jnp.maximum(jnp.sum(m), 1.0)
    mean = jnp.sum(x * m) / n
    var = jnp.sum(((x - mean) ** 2) * m) / n
    return (x - mean) / (jnp.sqrt(var) + eps)


@struct.dataclass
class ValueNorm:
    """Debiased exponential moments of the returns (the reference's PopArt statistics)."""

    mean: jax.Array
    mean_sq: jax.Array
    debias: jax.Array

    @classmethod
    def create(cls):
        return cls(jnp.float32(0.0), jnp.float32(0.0), jnp.float32(0.0))

    def moments(self, var_floor=1e-2):
        d = jnp.maximum(self.debias, 1e-5)
        mean = self.mean / d
        var = jnp.maximum(self.mean_sq / d - mean**2, var_floor)
        return mean, jnp.sqrt(var)

    def update(self, x, mask, beta):
        m = jnp.broadcast_to(mask, x.shape).astype(x.dtype)
        n = jnp.maximum(jnp.sum(m), 1.0)
        batch_mean = jnp.sum(x * m) / n
        batch_sq = jnp.sum(x**2 * m) / n
        return ValueNorm(
            mean=beta * self.mean + (1.0 - beta) * batch_mean,
            mean_sq=beta * self.mean_sq + (1.0 - beta) * batch_sq,
            debias=beta * self.debias + (1.0 - beta),
        )


def normalize(stats: ValueNorm, x, kind: str):
    if kind == "none":
        return x
    mean, std = stats.moments()
    return (x - mean) / std


def denormalize(stats: ValueNorm, x, kind: str):
    if kind == "none":
        return x
    mean, std = stats.moments()
    return x * std + mean


def popart_rescale(head: dict, old: ValueNorm, new: ValueNorm) -> dict:
    """Rescale a ``Dense(1)`` head (``kernel``, ``bias``) so that ``denormalize(head(y))`` is the
    same under the new statistics as it was under the old ones."""
    mu_old, sd_old = old.moments()
    mu_new, sd_new = new.moments()
    return {
        "kernel": head["kernel"] * sd_old / sd_new,
        "bias": (sd_old * head["bias"] + mu_old - mu_new) / sd_new,
    }


def _stored_std(stats: ValueNorm):
    """The reference's ``PopArt.stddev``: ones at first, then the non-debiased std of the
    moments, clamped at 1e-4."""
    var = jnp.maximum(stats.mean_sq - stats.mean**2, 0.0)
    return jnp.where(stats.debias > 0, jnp.maximum(jnp.sqrt(var), 1e-4), 1.0)


def reference_popart_update(head: dict, stats: ValueNorm, x, mask, beta):
    """The authors' ``PopArt.update(x)``: ``(head, stats)`` after one update with ``x``.

    The moments move as in :meth:`ValueNorm.update`; the head becomes ``kernel * sd_old /
    sd_new`` and ``bias * sd_old / sd_new`` with the stored non-debiased std (no mean term:
    in their code ``old_mean`` aliases the mean that is updated in place)."""
    new = stats.update(x, mask, beta)
    old_sd, new_sd = _stored_std(stats), _stored_std(new)
    return {"kernel": head["kernel"] * old_sd / new_sd,
            "bias": old_sd * head["bias"] / new_sd}, new

