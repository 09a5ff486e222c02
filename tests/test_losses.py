"""Loss terms, KL, schedules, GAE, value normalisation and PCGrad against hand-worked values
or independent NumPy references."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from irat_jax import advantages as adv_lib
from irat_jax import losses
from irat_jax import networks as nets
from irat_jax.config import Schedule, preset
from irat_jax.pcgrad import pcgrad_sum, project_conflicting
from irat_jax.schedules import coefficients

JIT = pytest.mark.parametrize("jit", [False, True], ids=["eager", "jit"])


def maybe_jit(fn, jit, **kw):
    return jax.jit(fn, **kw) if jit else fn


# ------------------------------------------------------------------------------ PPO clip
@JIT
def test_ppo_clip_hand_worked(jit):
    ratio = jnp.array([0.5, 1.0, 1.5, 0.5, 1.5, 0.8, 1.2])
    adv = jnp.array([1.0, -1.0, 2.0, -1.0, -2.0, 1.0, 1.0])
    # min(rA, clip(r, .8, 1.2) A):
    #   .5*1=.5 vs .8 -> .5;  -1 vs -1 -> -1;  3 vs 2.4 -> 2.4;  -.5 vs -.8 -> -.8;
    #   -3 vs -2.4 -> -3;  at the edges .8 and 1.2 both terms agree.
    expected = [0.5, -1.0, 2.4, -0.8, -3.0, 0.8, 1.2]
    got = maybe_jit(losses.ppo_clip, jit)(ratio, adv, 0.2)
    np.testing.assert_allclose(got, expected, rtol=1e-6)


def test_ppo_clip_gradient_zero_outside_the_clip():
    # d/dr of min(rA, clip(r)A): A inside (or on the unclipped side), 0 when the clip binds.
    g = jax.vmap(jax.grad(losses.ppo_clip), in_axes=(0, 0, None))
    ratio = jnp.array([1.0, 1.5, 1.5, 0.5, 0.5])
    adv = jnp.array([2.0, 2.0, -2.0, 2.0, -2.0])
    np.testing.assert_allclose(g(ratio, adv, 0.2), [2.0, 0.0, -2.0, 2.0, 0.0])


# ------------------------------------------------------------------------------ IRAT
def _ind(sigma, ratio, adv, xi=0.3, eps=0.2, **kw):
    """irat_individual from probabilities: pi_I,old = 0.5, pi_I = 0.5 ratio,
    pi_T,old = pi_I / sigma."""
    p_old = jnp.full_like(jnp.asarray(adv, jnp.float32), 0.5)
    p_new = p_old * jnp.asarray(ratio)
    p_team = p_new / jnp.asarray(sigma)
    return losses.irat_individual(jnp.log(p_new), jnp.log(p_old), jnp.log(p_team),
                                  jnp.asarray(adv, jnp.float32), eps, xi, **kw)


@JIT
def test_irat_individual_both_branches(jit):
    fn = maybe_jit(lambda s, r, a: _ind(s, r, a), jit)
    # sigma = 0.5 <= 1 -> max(J_CLIP, J_IRAT); clip(0.5, 0.7, 1.3) = 0.7.
    #   A=+2: J_CLIP = 1*2 = 2,  J_IRAT = 1.4 -> 2;   A=-2: -2 vs -1.4 -> -1.4
    # sigma = 2 > 1 -> min; clip(2, .7, 1.3) = 1.3.
    #   A=+2: 2 vs 2.6 -> 2;   A=-2: -2 vs -2.6 -> -2.6
    # sigma = 1 exactly takes the max branch: J_IRAT = A = J_CLIP.
    # ratio 1.5 with sigma 0.9: J_CLIP = 1.2*2 = 2.4, J_IRAT = 0.9*2 = 1.8 -> max 2.4
    sigma = jnp.array([0.5, 0.5, 2.0, 2.0, 1.0, 0.9])
    ratio = jnp.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.5])
    adv = jnp.array([2.0, -2.0, 2.0, -2.0, 3.0, 2.0])
    j, s, j_clip, j_irat = fn(sigma, ratio, adv)
    np.testing.assert_allclose(s, sigma, rtol=1e-6)
    np.testing.assert_allclose(j_clip, [2.0, -2.0, 2.0, -2.0, 3.0, 2.4], rtol=1e-6)
    np.testing.assert_allclose(j_irat, [1.4, -1.4, 2.6, -2.6, 3.0, 1.8], rtol=1e-6)
    np.testing.assert_allclose(j, [2.0, -1.4, 2.0, -2.6, 3.0, 2.4], rtol=1e-6)


def test_irat_individual_clip_edges_and_variants():
    # sigma exactly on the clip edges 1 - xi and 1 + xi: J_IRAT = sigma * A.
    _, _, _, j_irat = _ind(jnp.array([0.7, 1.3]), jnp.ones(2), jnp.ones(2))
    np.testing.assert_allclose(j_irat, [0.7, 1.3], rtol=1e-6)
    # the reference's continuous-Attack variant: clip(sigma, 0, xi)
    _, _, _, j_irat = _ind(jnp.array([2.0, 0.3]), jnp.ones(2), jnp.ones(2), xi=0.5,
                           sigma_clip="zero_to_xi")
    np.testing.assert_allclose(j_irat, [0.5, 0.3], rtol=1e-6)
    # ICP off: plain PPO clip whatever sigma is
    j, _, j_clip, _ = _ind(jnp.array([0.5, 2.0]), jnp.ones(2), jnp.array([-2.0, -2.0]),
                           use_icp=False)
    np.testing.assert_allclose(j, j_clip)
    np.testing.assert_allclose(j, [-2.0, -2.0])


def test_irat_individual_gradient_flows_through_pi_I_only():
    # sigma = 0.5, ratio 1, A = -2: J = J_IRAT = clip(sigma) A with sigma clipped at 0.7
    # -> zero gradient. sigma = 0.9 inside the clip, A = -2: J = max(-2, -1.8) = J_IRAT,
    # dJ/dlogp_new = sigma * A = -1.8; pi_T's log-prob gets no gradient.
    def f(lp_new, lp_team, adv):
        return losses.irat_individual(lp_new, jnp.log(0.5), lp_team, adv, 0.2, 0.3)[0]

    for sigma, expected in [(0.5, 0.0), (0.9, -1.8)]:
        lp_new, lp_team = jnp.log(0.5), jnp.log(0.5 / sigma)
        g_new, g_team = jax.grad(f, argnums=(0, 1))(lp_new, lp_team, jnp.float32(-2.0))
        np.testing.assert_allclose(g_new, expected, rtol=1e-5, atol=1e-7)
        assert g_team == 0.0


def test_irat_individual_floors_the_team_log_prob():
    # pi_T,old(a) = e^-100 would give sigma = e^100 (inf); the floor keeps it at e^(lp + 50).
    _, s, _, _ = losses.irat_individual(jnp.float32(-1.0), jnp.float32(-1.0),
                                        jnp.float32(-100.0), jnp.float32(1.0), 0.2, 0.3)
    np.testing.assert_allclose(s, math.exp(49.0), rtol=1e-5)


@JIT
def test_irat_team_hand_worked(jit):
    fn = maybe_jit(losses.irat_team, jit, static_argnums=())
    # rho = pi_T / pi_I,old = [0.5, 1.5, 1.5, 1.0]; zeta 0.2
    lp_b = jnp.log(jnp.full(4, 0.4))
    lp_t = jnp.log(0.4 * jnp.array([0.5, 1.5, 1.5, 1.0]))
    adv = jnp.array([-1.0, 2.0, -2.0, 3.0])
    t = fn(lp_t, lp_b, adv, 0.2)
    np.testing.assert_allclose(t.rho, [0.5, 1.5, 1.5, 1.0], rtol=1e-6)
    # min(rho A, clip A): -.5 vs -.8 -> -.8;  3 vs 2.4 -> 2.4;  -3 vs -2.4 -> -3;  3
    np.testing.assert_allclose(t.objective, [-0.8, 2.4, -3.0, 3.0], rtol=1e-6)
    np.testing.assert_allclose(t.unclipped, [-0.5, 3.0, -3.0, 3.0], rtol=1e-6)
    t = fn(lp_t, lp_b, adv, 0.2, False)  # TCP off: rho A
    np.testing.assert_allclose(t.objective, [-0.5, 3.0, -3.0, 3.0], rtol=1e-6)


def test_individual_policy_loss_is_eq5():
    """L_I = -E[J] + alpha E[KL(pi_T,old || pi_I)] - c E[H], over valid samples only; the
    fourth sample is padding with huge values that must not count."""
    sigma, ratio = jnp.array([0.5, 2.0, 0.9, 1.0]), jnp.array([1.0, 1.0, 1.5, 1.0])
    adv = jnp.array([-2.0, 2.0, 2.0, 1e6])
    p_new = 0.5 * ratio
    args = (jnp.log(p_new), jnp.log(jnp.full(4, 0.5)), jnp.log(p_new / sigma), adv,
            jnp.array([0.1, 0.3, 0.2, 9.0]), jnp.array([1.0, 2.0, 3.0, 100.0]),
            jnp.array([1.0, 1.0, 1.0, 0.0]))
    kw = dict(eps=0.2, xi=0.3, alpha=0.5, ent_coef=0.01, use_icp=1.0, use_kl=1.0)
    # J (eq. 3-4, see test_irat_individual_both_branches): [-1.4, 2.0, 2.4], mean 1.0;
    # KL mean 0.2 -> 0.5 * 0.2 = 0.1; entropy mean 2 -> 0.01 * 2 = 0.02
    loss, m = losses.individual_policy_loss(*args, **kw)
    np.testing.assert_allclose(loss, -1.0 + 0.1 - 0.02, rtol=1e-6)
    np.testing.assert_allclose([m["surrogate"], m["kl"], m["kl_term"]], [1.0, 0.2, 0.1],
                               rtol=1e-6)
    np.testing.assert_allclose(m["sigma"], (0.5 + 2.0 + 0.9) / 3, rtol=1e-6)
    # sigma 0.5 and 2.0 lie outside [0.7, 1.3]; only the first sample's J differs from J_CLIP
    np.testing.assert_allclose([m["sigma_clip_frac"], m["icp_active_frac"]], [2 / 3, 1 / 3],
                               rtol=1e-6)
    loss, m = losses.individual_policy_loss(*args, **{**kw, "use_kl": 0.0})
    np.testing.assert_allclose([loss, m["kl_term"]], [-1.02, 0.0], rtol=1e-6)
    # without ICP, J is PPO's clip: [-2, 2, 2.4], mean 0.8
    loss, m = losses.individual_policy_loss(*args, **{**kw, "use_icp": 0.0})
    np.testing.assert_allclose([loss, m["icp_active_frac"]], [-0.8 + 0.1 - 0.02, 0.0],
                               rtol=1e-6)


def test_team_policy_loss_is_eq7():
    """L_T = -E[min(rho A, clip(rho, 1 +- zeta) A)] + beta E[KL(pi_I,old || pi_T)] - c E[H]."""
    lp_b = jnp.log(jnp.full(3, 0.4))
    lp_t = jnp.log(0.4 * jnp.array([0.5, 1.5, 1.0]))
    args = (lp_t, lp_b, jnp.array([-1.0, 2.0, 3.0]), jnp.array([0.2, 0.4, 0.6]), jnp.ones(3),
            jnp.ones(3))
    kw = dict(zeta=0.2, beta=2.0, ent_coef=0.1, use_tcp=1.0, use_kl=1.0)
    # J_T = [-0.8, 2.4, 3.0], mean 4.6 / 3; KL mean 0.4 -> 0.8; entropy 1 -> 0.1
    loss, m = losses.team_policy_loss(*args, **kw)
    np.testing.assert_allclose(loss, -4.6 / 3 + 0.8 - 0.1, rtol=1e-6)
    np.testing.assert_allclose([m["rho"], m["clip_frac"], m["tcp_active_frac"]],
                               [1.0, 2 / 3, 2 / 3], rtol=1e-6)
    loss, _ = losses.team_policy_loss(*args, **{**kw, "use_tcp": 0.0})  # rho A: mean 5.5 / 3
    np.testing.assert_allclose(loss, -5.5 / 3 + 0.8 - 0.1, rtol=1e-6)


def test_clipped_value_loss_hand_worked():
    # V = 2, V_old = 0, R = 3, clip 0.2: V_clip = 0.2; huber(1) = 0.5, huber(2.8) = 3.92 -> 3.92
    # V = 0, R = 30, delta 10: 0.5 * 10^2 + 10 * (30 - 10) = 250 for both -> 250
    v = jnp.array([2.0, 0.0])
    got = losses.clipped_value_loss(v, jnp.zeros(2), jnp.array([3.0, 30.0]), 0.2, 10.0)
    np.testing.assert_allclose(got, [3.92, 250.0], rtol=1e-6)


def test_masked_mean_and_clip_fraction():
    x = jnp.array([[1.0, 2.0], [3.0, 100.0]])
    mask = jnp.array([[1.0, 1.0], [1.0, 0.0]])
    np.testing.assert_allclose(losses.masked_mean(x, mask), 2.0)
    frac = losses.clip_fraction(jnp.array([0.7, 0.8, 1.0, 1.2, 1.3]), 0.8, 1.2)
    np.testing.assert_array_equal(frac, [1, 0, 0, 0, 1])


# ------------------------------------------------------------------------------ KL
def test_gaussian_kl_matches_monte_carlo():
    key = jax.random.key(0)
    p = nets.DistParams(jnp.array([0.3, -1.0, 0.5]), jnp.log(jnp.array([0.5, 1.2, 0.8])))
    q = nets.DistParams(jnp.array([0.0, -0.5, 1.0]), jnp.log(jnp.array([0.7, 1.0, 0.6])))
    x = nets.sample(jax.tree.map(lambda a: jnp.broadcast_to(a, (400_000, 3)), p), key, False)
    mc = jnp.mean(nets.log_prob(p, x, False) - nets.log_prob(q, x, False))
    exact = nets.kl(p, q, False, "sum")
    np.testing.assert_allclose(exact, mc, rtol=0.02)
    np.testing.assert_allclose(nets.kl(p, q, False, "mean"), exact / 3, rtol=1e-6)
    # closed form, per dimension: log(sq/sp) + (sp^2 + (mp - mq)^2) / (2 sq^2) - 1/2
    sp, sq = np.exp(np.asarray(p.b)), np.exp(np.asarray(q.b))
    closed = np.log(sq / sp) + (sp**2 + (np.asarray(p.a) - np.asarray(q.a)) ** 2) / (2 * sq**2)
    np.testing.assert_allclose(exact, np.sum(closed - 0.5), rtol=1e-5)


def test_categorical_kl_matches_monte_carlo():
    p = nets.DistParams(jnp.log(jnp.array([0.1, 0.2, 0.3, 0.3, 0.1])), jnp.zeros((0,)))
    q = nets.DistParams(jnp.log(jnp.array([0.3, 0.3, 0.2, 0.1, 0.1])), jnp.zeros((0,)))
    x = nets.sample(jax.tree.map(lambda a: jnp.broadcast_to(a, (200_000,) + a.shape), p),
                    jax.random.key(1), True)
    mc = jnp.mean(nets.log_prob(p, x, True) - nets.log_prob(q, x, True))
    exact = nets.kl(p, q, True)
    pp, qq = np.array([0.1, 0.2, 0.3, 0.3, 0.1]), np.array([0.3, 0.3, 0.2, 0.1, 0.1])
    np.testing.assert_allclose(exact, np.sum(pp * np.log(pp / qq)), rtol=1e-5)
    np.testing.assert_allclose(exact, mc, rtol=0.03)


# ------------------------------------------------------------------------------ schedules
@pytest.mark.parametrize(
    "update, expected", [(0, 3.0), (2500, 2.375), (5000, 1.75), (10_000, 0.5), (25_000, 0.5)]
)
def test_linear_schedule(update, expected):
    xi = Schedule(3.0, 0.5, 10_000)
    np.testing.assert_allclose(xi.at(update), expected, rtol=1e-6)
    np.testing.assert_allclose(jax.jit(lambda s, u: s.at(u))(xi, update), expected, rtol=1e-6)


def test_preset_schedules_follow_the_paper_table():
    # Spread (continuous): xi 3 -> 0.5 over 10k, alpha 0.2 -> 2 over 10k, beta 1.5 -> 0 over 8k,
    # entropy 0.2 -> 0.05 over 9k.
    config = preset("spread")
    coef = coefficients
    hyper = config.hyper()
    c = coef(hyper, 4000)
    np.testing.assert_allclose(c.xi, 3.0 - 2.5 * 0.4, rtol=1e-6)
    np.testing.assert_allclose(c.alpha, 0.2 + 1.8 * 0.4, rtol=1e-6)
    np.testing.assert_allclose(c.beta, 1.5 * (1 - 4000 / 8000), rtol=1e-6)
    np.testing.assert_allclose(c.ent, 0.2 - 0.15 * 4000 / 9000, rtol=1e-6)
    end = coef(hyper, 50_000)
    np.testing.assert_allclose([end.xi, end.alpha, end.beta, end.ent], [0.5, 2.0, 0.0, 0.05],
                               rtol=1e-6, atol=1e-7)
    # scale_schedules compresses every length by n_updates / 10_000
    short = preset("spread", total_steps=8 * 25 * 100, scale_schedules=True)
    assert short.n_updates == 100
    assert short.schedule("beta") == Schedule(1.5, 0.0, 80)
    np.testing.assert_allclose(coefficients(short.hyper(), 50).xi, 1.75, rtol=1e-6)


# ------------------------------------------------------------------------------ GAE
def _gae_numpy(r, v, v_next, term, over, gamma, lam):
    T = r.shape[0]
    adv = np.zeros_like(r)
    running = np.zeros_like(r[0])
    for t in reversed(range(T)):
        delta = r[t] + gamma * (1 - term[t]) * v_next[t] - v[t]
        running = delta + gamma * lam * (1 - over[t]) * running
        adv[t] = running
    return adv, adv + v


def test_gae_matches_numpy_loop():
    rng = np.random.default_rng(0)
    T, B = 25, 6
    r, v, v_next = (rng.normal(size=(T, B)).astype(np.float32) for _ in range(3))
    over = rng.random((T, B)) < 0.15
    term = over & (rng.random((T, B)) < 0.5)  # some ends are time limits (not terminal)
    got = adv_lib.gae(jnp.asarray(r), jnp.asarray(v), jnp.asarray(v_next), jnp.asarray(term),
                      jnp.asarray(over), 0.99, 0.95)
    want = _gae_numpy(r, v, v_next, term.astype(np.float32), over.astype(np.float32), 0.99, 0.95)
    np.testing.assert_allclose(got[0], want[0], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(got[1], want[1], rtol=1e-5, atol=1e-5)


def test_gae_one_step_by_hand():
    # r = 1, V = 0.5, V_next = 2, gamma .9, lambda .8, no end: A = 1 + .9*2 - .5 = 2.3
    adv, ret = adv_lib.gae(jnp.ones((1, 1)), jnp.full((1, 1), 0.5), jnp.full((1, 1), 2.0),
                           jnp.zeros((1, 1)), jnp.zeros((1, 1)), 0.9, 0.8)
    np.testing.assert_allclose(adv, [[2.3]], rtol=1e-6)
    np.testing.assert_allclose(ret, [[2.8]], rtol=1e-6)


def test_standardise():
    x = jnp.array([1.0, 2.0, 3.0, 4.0])
    y = adv_lib.standardise(x, 1.0)
    np.testing.assert_allclose(y, (np.arange(1, 5) - 2.5) / (np.std(np.arange(1, 5)) + 1e-5),
                               rtol=1e-6)


# ------------------------------------------------------------------------------ PopArt
def test_value_norm_moments_by_hand():
    stats = adv_lib.ValueNorm.create().update(jnp.array([1.0, 3.0]), 1.0, 0.5)
    # mean = .5*2 = 1, debias .5 -> 2; mean_sq = .5 * 5 -> 5; var = 5 - 4 = 1
    mean, std = stats.moments()
    np.testing.assert_allclose([mean, std], [2.0, 1.0], rtol=1e-6)


def test_popart_rescale_preserves_unnormalised_outputs():
    rng = np.random.default_rng(1)
    head = {"kernel": jnp.asarray(rng.normal(size=(8, 1)), jnp.float32),
            "bias": jnp.asarray(rng.normal(size=(1,)), jnp.float32)}
    y = jnp.asarray(rng.normal(size=(16, 8)), jnp.float32)
    old = adv_lib.ValueNorm.create().update(jnp.asarray(rng.normal(3, 2, 64)), 1.0, 0.9)
    new = old.update(jnp.asarray(rng.normal(-5, 7, 64)), 1.0, 0.9)
    assert abs(float(new.moments()[0] - old.moments()[0])) > 1.0
    before = adv_lib.denormalize(old, y @ head["kernel"] + head["bias"], "popart")
    h2 = adv_lib.popart_rescale(head, old, new)
    after = adv_lib.denormalize(new, y @ h2["kernel"] + h2["bias"], "popart")
    np.testing.assert_allclose(after, before, rtol=1e-4, atol=1e-4)


class _AuthorsPopArt:
    """NumPy transcription of the rule the authors' ``PopArt.update`` follows, written from
    its arithmetic: moments in place, ``stddev`` stored (1 at first), the head rescaled by
    the stored std, and the bias's mean term zero because ``old_mean`` is the same tensor as
    the updated mean."""

    def __init__(self, kernel, bias, beta):
        self.w, self.b, self.beta = np.array(kernel, np.float64), np.array(bias, np.float64), beta
        self.mean = self.mean_sq = self.debias = 0.0
        self.stddev = 1.0

    def update(self, x):
        old_stddev = self.stddev
        self.mean = self.beta * self.mean + (1 - self.beta) * np.mean(x)
        self.mean_sq = self.beta * self.mean_sq + (1 - self.beta) * np.mean(np.square(x))
        self.debias = self.beta * self.debias + (1 - self.beta)
        self.stddev = max(np.sqrt(self.mean_sq - self.mean**2), 1e-4)
        old_mean = self.mean  # aliased: the updated tensor
        self.w = self.w * old_stddev / self.stddev
        self.b = (old_stddev * self.b + old_mean - self.mean) / self.stddev


def test_reference_popart_update_matches_the_authors_rule():
    rng = np.random.default_rng(3)
    kernel, bias = rng.normal(size=(4, 1)), rng.normal(size=(1,))
    ref = _AuthorsPopArt(kernel, bias, beta=0.9)
    head = {"kernel": jnp.asarray(kernel, jnp.float32), "bias": jnp.asarray(bias, jnp.float32)}
    stats = adv_lib.ValueNorm.create()
    for loc, scale in [(5.0, 2.0), (-3.0, 4.0), (10.0, 0.5)]:
        x = rng.normal(loc, scale, 32)
        ref.update(x)
        head, stats = adv_lib.reference_popart_update(head, stats, jnp.asarray(x, jnp.float32),
                                                      1.0, 0.9)
        np.testing.assert_allclose(head["kernel"], ref.w, rtol=1e-4)
        np.testing.assert_allclose(head["bias"], ref.b, rtol=1e-4)
        np.testing.assert_allclose([stats.mean, stats.mean_sq, stats.debias],
                                   [ref.mean, ref.mean_sq, ref.debias], rtol=1e-5)
    # normalising still uses the debiased moments
    mean, std = stats.moments()
    np.testing.assert_allclose(mean, ref.mean / ref.debias, rtol=1e-5)


@pytest.mark.slow
def test_reference_popart_head_is_only_rescaled_in_training():
    """With the authors' PopArt the optimiser never moves the value heads: after training,
    each head is its initial value times sd_0 / sd_final = 1 / (stored std) (the rescales
    telescope), while the trunk has learned."""
    from irat_jax import make_train, preset

    config = preset("spread", value_norm="popart_reference", n_envs=2, rollout_len=10,
                    epochs=2, eval_every=2, total_steps=80, eval_envs=2, eval_steps=10,
                    chunk_len=5)
    trainer = make_train(config)
    rs0 = trainer.init(jax.random.key(0))
    rs, _ = jax.jit(trainer.train)(jax.random.key(0))
    for c0, c1, stats in zip(rs0.params.critics, rs.params.critics, rs.value_norms,
                             strict=True):
        sd = float(adv_lib._stored_std(stats))
        for name in ("kernel", "bias"):
            np.testing.assert_allclose(c1["params"]["head"][name],
                                       np.asarray(c0["params"]["head"][name]) / sd, rtol=1e-4)
        trunk0, trunk1 = (jax.tree.leaves(c["params"]["Trunk_0"]) for c in (c0, c1))
        assert any(not np.allclose(a, b) for a, b in zip(trunk0, trunk1, strict=True))


# ------------------------------------------------------------------------------ PCGrad
def test_pcgrad_hand_worked():
    g1 = {"w": jnp.array([1.0, 0.0])}
    g2 = {"w": jnp.array([-1.0, 1.0])}
    # g1.g2 = -1 < 0: g1' = g1 + (1/2) g2 = [.5, .5]; g2' = g2 + (1/1) g1 = [0, 1]
    p1, p2, conflict = project_conflicting(g1, g2)
    assert bool(conflict)
    np.testing.assert_allclose(p1["w"], [0.5, 0.5])
    np.testing.assert_allclose(p2["w"], [0.0, 1.0])
    # each projection is orthogonal to the *original* other gradient
    assert abs(float(jnp.dot(p1["w"], g2["w"]))) < 1e-7
    assert abs(float(jnp.dot(p2["w"], g1["w"]))) < 1e-7
    total, _ = pcgrad_sum(g1, g2)
    np.testing.assert_allclose(total["w"], [0.5, 1.5])


def test_pcgrad_leaves_agreeing_gradients_alone():
    g1 = {"a": jnp.array([1.0, 2.0]), "b": jnp.array([[0.5]])}
    g2 = {"a": jnp.array([0.5, -0.1]), "b": jnp.array([[1.0]])}
    p1, p2, conflict = project_conflicting(g1, g2)
    assert not bool(conflict)
    for k in g1:
        np.testing.assert_array_equal(p1[k], g1[k])
        np.testing.assert_array_equal(p2[k], g2[k])
