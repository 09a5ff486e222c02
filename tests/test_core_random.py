"""``envs.core.split`` / ``uniform`` (Threefry with the rounds unrolled) against ``jax.random``:
bit-for-bit, for raw and typed keys, eagerly, under jit and under vmap."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from envs.core import split, uniform


@pytest.mark.parametrize("typed", [False, True], ids=["raw", "typed"])
def test_split_and_uniform_match_jax_random(typed):
    make = jax.random.key if typed else jax.random.PRNGKey
    data = jax.random.key_data if typed else (lambda k: k)
    for seed in (0, 1, 12345, 2**31 - 1):
        key = make(seed)
        for num in (1, 2, 3, 17):
            np.testing.assert_array_equal(data(split(key, num)), data(jax.random.split(key, num)))
            np.testing.assert_array_equal(data(jax.jit(split, static_argnums=1)(key, num)),
                                          data(jax.random.split(key, num)))
        for shape, lo, hi in (((5,), 0.0, 1.0), ((4, 2), -1.0, 1.0), ((3, 7), -2.5, 0.5),
                              ((6,), -0.5, 0.5), ((2, 3), 1.0, 5.0)):
            want = jax.random.uniform(key, shape, minval=lo, maxval=hi)
            np.testing.assert_array_equal(uniform(key, shape, lo, hi), want)
            got = jax.jit(lambda k, s=shape, a=lo, b=hi: uniform(k, s, a, b))(key)
            np.testing.assert_array_equal(got, want)


def test_vmapped_keys_match():
    keys = jax.random.split(jax.random.key(3), 64)
    got = jax.vmap(lambda k: uniform(k, (2, 2), -1.0, 1.0))(keys)
    want = jax.vmap(lambda k: jax.random.uniform(k, (2, 2), minval=-1.0, maxval=1.0))(keys)
    np.testing.assert_array_equal(got, want)
    sub = jax.vmap(lambda k: jax.random.key_data(split(k, 3)))(keys)
    ref = jax.vmap(lambda k: jax.random.key_data(jax.random.split(k, 3)))(keys)
    np.testing.assert_array_equal(sub, ref)
