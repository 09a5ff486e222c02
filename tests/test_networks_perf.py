"""The hand-written GRU gradient (``networks.gru_scan``'s custom VJP) and the stacked critics
against JAX's own gradient of the plain implementations."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from irat_jax import make_train, preset
from irat_jax import networks as nets


def gru_reference(w_h, b_h, xi, start, h0, h_reset=None):
    """The plain GRU recurrence on ``xi [T, B, 3H]``, written apart from the module: one
    fused ``[H, 3H]`` matmul, JAX's own gradient, resets through ``stop_gradient``. What
    ``nets.gru_scan`` and its custom VJP must equal."""
    H = w_h.shape[0]
    if h_reset is None:
        h_reset = jnp.zeros(start.shape + (H,), h0.dtype)

    def step(h, inputs):
        xt, st, hr = inputs
        h = jnp.where(st[:, None], jax.lax.stop_gradient(hr), h)
        hh = h @ w_h + b_h
        rz = nets._sigmoid(xt[:, : 2 * H] + hh[:, : 2 * H])
        r, z = rz[:, :H], rz[:, H:]
        n = jnp.tanh(xt[:, 2 * H :] + r * hh[:, 2 * H :])
        h = (1.0 - z) * n + z * h
        return h, h

    return jax.lax.scan(step, h0, (xi, start, h_reset))


T, B, H = 7, 5, 8


def _inputs(seed, reset_rate=0.3):
    ks = jax.random.split(jax.random.key(seed), 7)
    return dict(
        w_h=jax.random.normal(ks[0], (H, 3 * H)) * 0.5,
        b_h=jax.random.normal(ks[1], (3 * H,)) * 0.2,
        xi=jax.random.normal(ks[2], (T, B, 3 * H)),
        h0=jax.random.normal(ks[3], (B, H)),
        start=jax.random.bernoulli(ks[4], reset_rate, (T, B)),
        w_y=jax.random.normal(ks[5], (T, B, H)),
        w_last=jax.random.normal(ks[6], (B, H)),
    )


def _loss(gru, d):
    def f(w_h, b_h, xi, h0):
        h, y = gru(w_h, b_h, xi, d["start"], h0)
        return jnp.sum(y * d["w_y"]) + jnp.sum(jnp.tanh(h) * d["w_last"])

    return f


def _custom(w_h, b_h, xi, start, h0, h_reset=None):
    """``nets.gru_scan`` on ``[T, B, ...]`` arrays: it takes and returns time-major rows."""
    rows = xi.reshape(-1, xi.shape[-1])
    h, y = nets.gru_scan(w_h, b_h, nets._split3(rows), start, h0, h_reset)
    return h, y.reshape(xi.shape[:-1] + y.shape[-1:])


@pytest.mark.parametrize("seed,reset_rate", [(0, 0.0), (1, 0.3), (2, 1.0)])
@pytest.mark.parametrize("jit", [False, True])
def test_gru_custom_vjp_matches_autodiff(seed, reset_rate, jit):
    d = _inputs(seed, reset_rate)
    args = (d["w_h"], d["b_h"], d["xi"], d["h0"])
    grad = lambda f: jax.grad(f, argnums=(0, 1, 2, 3))
    g_ref = grad(_loss(gru_reference, d))
    g_new = grad(_loss(_custom, d))
    if jit:
        g_ref, g_new = jax.jit(g_ref), jax.jit(g_new)
    for a, b in zip(g_ref(*args), g_new(*args), strict=True):
        np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-5)


def test_gru_forward_matches_reference():
    d = _inputs(3)
    h_ref, y_ref = gru_reference(d["w_h"], d["b_h"], d["xi"], d["start"], d["h0"])
    h_new, y_new = _custom(d["w_h"], d["b_h"], d["xi"], d["start"], d["h0"])
    np.testing.assert_allclose(y_new, y_ref, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(h_new, h_ref, rtol=1e-5, atol=1e-6)


def test_gru_custom_vjp_under_vmap():
    """The actors apply the GRU under ``vmap`` over stacked parameters."""
    ds = [_inputs(s) for s in (4, 5)]
    stack = lambda k: jnp.stack([d[k] for d in ds])
    d0 = ds[0]

    def total(gru):
        def f(w_h, b_h, xi, h0):
            h, y = jax.vmap(gru, in_axes=(0, 0, 0, None, 0))(w_h, b_h, xi, d0["start"], h0)
            return jnp.sum(y * d0["w_y"]) + jnp.sum(h**2)

        return jax.grad(f, argnums=(0, 1, 2, 3))(*(stack(k) for k in ("w_h", "b_h", "xi", "h0")))

    for a, b in zip(total(gru_reference), total(_custom), strict=True):
        np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-5)


def test_gru_module_matches_reference():
    """The flax module (three input matmuls) gives the reference outputs and gradients."""
    gru = nets.GRU(H)
    d = _inputs(6)
    x = jax.random.normal(jax.random.key(7), (T, B, 6))
    params = gru.init(jax.random.key(8), d["h0"], x.reshape(T * B, -1), d["start"])
    # non-zero biases so that every gradient path is exercised
    params = jax.tree.map(lambda p: p + 0.1, params)

    def ref(p):
        q = p["params"]
        h, y = gru_reference(q["w_h"], q["b_h"], x @ q["w_i"] + q["b_i"], d["start"], d["h0"])
        return jnp.sum(y * d["w_y"]) + jnp.sum(h**2)

    def new(p):
        h, y = gru.apply(p, d["h0"], x.reshape(T * B, -1), d["start"])
        y = y.reshape(T, B, H)
        return jnp.sum(y * d["w_y"]) + jnp.sum(h**2)

    np.testing.assert_allclose(new(params), ref(params), rtol=1e-5)
    for a, b in zip(jax.tree.leaves(jax.grad(ref)(params)), jax.tree.leaves(jax.grad(new)(params)),
                    strict=True):
        np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-5)


def test_stacked_critics_match_separate():
    """IRAT's two global-state critics applied as one vmap equal two separate applies."""
    config = preset("predator_prey", "continuous", "irat", n_envs=2, rollout_len=6, chunk_len=3,
                    eval_every=1, total_steps=12)
    tr = make_train(config)
    rs = jax.jit(tr.init)(jax.random.key(0))
    # make the two critics differ
    critics = (rs.params.critics[0],
               jax.tree.map(lambda p: p * 1.1 + 0.01, rs.params.critics[1]))
    n = tr.n_agents * tr.obs_dim
    x = jax.random.normal(jax.random.key(1), (4, 3, n))
    start = jnp.zeros((4, 3), bool).at[0].set(True).at[2, 1].set(True)
    h0 = [jax.random.normal(jax.random.key(2 + i), (3, config.hidden)) for i in range(2)]
    assert tr.critic_local == (False, False)

    def stacked(c):
        hs, vs = tr._apply_critics(c, [(h0[i], x, start) for i in range(2)])
        return sum(jnp.sum(v**2) + jnp.sum(h) for h, v in zip(hs, vs, strict=True))

    def separate(c):
        out = [tr.critic.apply(c[i], h0[i], x, start) for i in range(2)]
        return sum(jnp.sum(v**2) + jnp.sum(h) for h, v in out)

    np.testing.assert_allclose(jax.jit(stacked)(critics), jax.jit(separate)(critics), rtol=1e-6)

    # with per-critic restart states (the training batch's path)
    h_reset = [jax.random.normal(jax.random.key(5 + i), (4, 3, config.hidden)) for i in range(2)]
    hs, vs = jax.jit(lambda c: tr._apply_critics(
        c, [(h0[i], x, start, h_reset[i]) for i in range(2)]))(critics)
    for i in range(2):
        h_want, v_want = tr.critic.apply(critics[i], h0[i], x, start, h_reset[i])
        np.testing.assert_allclose(vs[i], v_want, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(hs[i], h_want, rtol=1e-5, atol=1e-6)
    assert float(jnp.abs(vs[0] - tr.critic.apply(critics[0], h0[0], x, start)[1]).max()) > 1e-4
    for a, b in zip(jax.tree.leaves(jax.jit(jax.grad(separate))(critics)),
                    jax.tree.leaves(jax.jit(jax.grad(stacked))(critics)), strict=True):
        # compiled separately, the two sum in different orders: float rounding only
        np.testing.assert_allclose(b, a, rtol=1e-4, atol=1e-5)


def test_gru_restarts_from_given_states():
    """Where ``start`` is set and ``h_reset`` given, the recurrence restarts from that state:
    the sequence equals a fresh run from ``h_reset[t]`` (no reset) beyond that step, and the
    custom gradient equals autodiff with the restart states treated as data."""
    d = _inputs(6, 0.0)
    h_reset = jax.random.normal(jax.random.key(60), (T, B, H))
    start = jnp.zeros((T, B), bool).at[3].set(True)
    _, y = _custom(d["w_h"], d["b_h"], d["xi"], start, d["h0"], h_reset)
    no_reset = jnp.zeros((T - 3, B), bool)
    _, y_tail = gru_reference(d["w_h"], d["b_h"], d["xi"][3:], no_reset, h_reset[3])
    np.testing.assert_allclose(y[3:], y_tail, rtol=1e-5, atol=1e-6)
    _, y_head = gru_reference(d["w_h"], d["b_h"], d["xi"][:3], start[:3], d["h0"])
    np.testing.assert_allclose(y[:3], y_head, rtol=1e-5, atol=1e-6)

    d = _inputs(7, 0.3)
    args = (d["w_h"], d["b_h"], d["xi"], d["h0"])

    def loss(gru):
        def f(w_h, b_h, xi, h0):
            h, y = gru(w_h, b_h, xi, d["start"], h0, h_reset)
            return jnp.sum(y * d["w_y"]) + jnp.sum(jnp.tanh(h) * d["w_last"])
        return jax.jit(jax.grad(f, argnums=(0, 1, 2, 3)))

    for a, b in zip(loss(gru_reference)(*args), loss(_custom)(*args), strict=True):
        np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("reverse", [False, True])
def test_time_loop_equals_scan(reverse):
    """The GRU's time loop (``fori_loop`` over blocks of time-major rows, outputs filled in
    place) against ``lax.scan`` over ``[T, B, ...]`` on a pytree carry and pytree outputs,
    alone and under ``vmap``: bitwise equal."""
    ks = jax.random.split(jax.random.key(11), 3)
    xs = (jax.random.normal(ks[0], (2, T, B, H)), jax.random.bernoulli(ks[1], 0.3, (2, T, B)))
    carry = {"h": jax.random.normal(ks[2], (2, B, H)), "n": jnp.zeros((2,), jnp.int32)}

    def step(c, x):
        v, flag = x
        h = jnp.where(flag[:, None], 0.0, jnp.tanh(c["h"] * 1.5 + v))
        return {"h": h, "n": c["n"] + jnp.sum(flag)}, (h, jnp.sum(h, axis=-1))

    def flat(tree):
        return jax.tree.map(lambda a: a.reshape((T * B,) + a.shape[2:]), tree)

    for vmapped in (False, True):
        loop = lambda c, x: nets._time_loop(step, c, flat(x), T, reverse=reverse)
        scan = lambda c, x: (lambda c, y: (c, flat(y)))(*jax.lax.scan(step, c, x,
                                                                     reverse=reverse))
        if vmapped:
            loop, scan = jax.vmap(loop), jax.vmap(scan)
            args = (carry, xs)
        else:
            args = jax.tree.map(lambda a: a[0], (carry, xs))
        got, want = jax.jit(loop)(*args), jax.jit(scan)(*args)
        for g, w in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
            assert g.shape == w.shape
            np.testing.assert_array_equal(g, w)


@pytest.mark.parametrize("shape, action_dim", [((10, 100, 64), 2), ((25, 8, 64), 5), ((7, 3), 1)])
def test_narrow_dot_gradient_matches_autodiff(shape, action_dim):
    """The actor heads' matmul (``nets.narrow_dot``): its value and its input's gradient are
    autodiff's own ops, so exactly equal; its weight gradient, ``(g^T x)^T``, equals
    autodiff's ``x^T g`` to float rounding (bitwise on the development CPU, where
    ``tools/bitwise_metrics.py`` checks the trained metrics), also under ``vmap`` over
    stacked heads as the actors use it."""
    kx, kw, kg = jax.random.split(jax.random.key(3), 3)
    x = jax.random.normal(kx, (2, *shape))
    w = jax.random.normal(kw, (2, shape[-1], action_dim))
    g = jax.random.normal(kg, (2, *shape[:-1], action_dim))

    def grads(dot):
        y, vjp = jax.vjp(jax.vmap(dot), x, w)
        return (y, *vjp(g))

    plain = lambda x, w: x @ w
    (y0, dx0, dw0), (y1, dx1, dw1) = jax.jit(lambda: grads(plain))(), jax.jit(
        lambda: grads(nets.narrow_dot))()
    np.testing.assert_array_equal(y1, y0)
    np.testing.assert_array_equal(dx1, dx0)
    np.testing.assert_allclose(dw1, dw0, rtol=1e-5, atol=1e-5)
    rows = lambda a: np.asarray(a, np.float64).reshape(2, -1, a.shape[-1])
    want = np.einsum("bkf,bka->bfa", rows(x), rows(g))
    np.testing.assert_allclose(dw1, want, rtol=1e-4, atol=1e-4)
