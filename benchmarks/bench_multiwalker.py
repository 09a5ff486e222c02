"""Multiwalker throughput: env-steps per second of the pure-JAX approximation on this machine.

Runs ``jit(lax.scan(vmap(AutoReset(env).step)))`` for ``--steps`` steps with uniform random
actions drawn inside the scan, at each batch size; the observation and summed rewards are
carried so nothing is dead code. One env-step is one joint step of one environment (both
walkers). The compile time is tracing, lowering and XLA compilation of the whole rollout;
after one untimed warm-up run, the median of ``--repeats`` timed runs is reported. Also
reports whether the final observations of the batch are all finite.

    python benchmarks/bench_multiwalker.py --batches 1,512,4096 --steps 200 --repeats 3
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import envs  # noqa: E402


def rollout_fn(batch: int, steps: int, **overrides):
    env, params = envs.make("multiwalker", **overrides)
    auto = envs.AutoReset(env)
    v_step = jax.vmap(auto.step, in_axes=(0, 0, 0, None))
    v_act = jax.vmap(env.sample_actions)

    def rollout(key, params):
        k_reset, k_run = jax.random.split(key)
        obs, state = jax.vmap(auto.reset, in_axes=(0, None))(
            jax.random.split(k_reset, batch), params
        )

        def body(carry, k):
            state, _, acc, n_done = carry
            k_a, k_s = jax.random.split(k)
            actions = v_act(jax.random.split(k_a, batch))
            obs, state, r, done, _ = v_step(jax.random.split(k_s, batch), state, actions, params)
            acc = acc + r.team.sum() + r.individual.sum()
            return (state, obs, acc, n_done + done.episode_over.sum()), None

        carry = (state, obs, jnp.float32(0.0), jnp.int32(0))
        (_, obs, acc, n_done), _ = jax.lax.scan(body, carry, jax.random.split(k_run, steps))
        return obs, acc, n_done

    return rollout, (jax.random.PRNGKey(0), params)


def measure(batch: int, steps: int, repeats: int, **overrides):
    fn, args = rollout_fn(batch, steps, **overrides)
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    out = jax.block_until_ready(compiled(*args))  # warm-up run
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    finite = bool(np.all(np.isfinite(np.asarray(out[0]))) and np.isfinite(float(out[1])))
    return compile_s, statistics.median(times), finite, int(out[2])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", default="1,512,4096")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--solver-iters", type=int, default=None)
    args = ap.parse_args(argv)
    overrides = {} if args.solver_iters is None else {"solver_iters": args.solver_iters}
    print(f"jax {jax.__version__} on {platform.processor() or platform.machine()}, "
          f"{jax.device_count()} {jax.default_backend()} device(s); steps {args.steps}, "
          f"median of {args.repeats}")
    print(f"{'batch':>6} {'compile s':>10} {'run s':>8} {'env-steps/s':>12} {'episodes':>9} finite")
    for b in (int(x) for x in args.batches.split(",")):
        compile_s, run_s, finite, n_done = measure(b, args.steps, args.repeats, **overrides)
        rate = b * args.steps / run_s
        print(f"{b:>6} {compile_s:>10.2f} {run_s:>8.3f} {rate:>12,.0f} {n_done:>9} {finite}",
              flush=True)


if __name__ == "__main__":
    main()
