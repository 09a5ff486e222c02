"""The timing loop the env benchmarks share: a compile run, then ``repeats`` timed runs."""

from __future__ import annotations

import time

import jax


def compile_and_time(run, repeats: int) -> tuple[float, list[float]]:
    """``(compile seconds, [run seconds])`` of ``run(key)``: the first call (with key 0)
    compiles, the timed ones get keys 1..repeats so that each does fresh work."""
    t0 = time.perf_counter()
    jax.block_until_ready(run(jax.random.key(0)))
    compile_s = time.perf_counter() - t0
    times = []
    for r in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(run(jax.random.key(r + 1)))
        times.append(time.perf_counter() - t0)
    return compile_s, times
