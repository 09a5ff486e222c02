"""Environment throughput: env-steps per second of every registered scenario.

Each measurement runs ``jit(lax.scan(vmap(AutoReset(env).step)))`` for ``--steps`` steps with
uniform random actions drawn inside the scan, at each batch size. The observation and the
summed rewards are carried through the scan so that nothing is dead code. One env-step is one
joint step of one environment (all agents). The first call is the compile run (its time is
printed as the compile time); then the median of ``--repeats`` timed runs is reported.

If ``jaxmarl`` can be imported, JaxMARL's ``MPE_simple_spread_v3`` (continuous actions, its
built-in auto-reset) is measured the same way, both with its defaults (3 agents, 3 landmarks)
and with our Spread's sizes (4 agents, 2 landmarks), and the ratio spread / JaxMARL is printed.

    python benchmarks/bench_envs.py --batches 1,64,1024,8192 --steps 100 --repeats 3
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import envs  # noqa: E402


def _time(fn, args, repeats):
    """(compile seconds, median run seconds) of ``jax.jit(fn)(*args)``."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    jax.block_until_ready(compiled(*args))  # the compile run
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    return compile_s, statistics.median(times)


def ours(name, batch, steps):
    """Rollout function and its arguments for our scenario ``name``."""
    env, params = envs.make(name)
    auto = envs.AutoReset(env)
    v_step = jax.vmap(auto.step, in_axes=(0, 0, 0, None))
    v_act = jax.vmap(env.sample_actions)

    def rollout(key, params):
        k_reset, k_run = jax.random.split(key)
        obs, state = jax.vmap(auto.reset, in_axes=(0, None))(
            jax.random.split(k_reset, batch), params
        )

        def body(carry, k):
            state, _, acc = carry
            k_a, k_s = jax.random.split(k)
            actions = v_act(jax.random.split(k_a, batch))
            obs, state, r, _, _ = v_step(jax.random.split(k_s, batch), state, actions, params)
            return (state, obs, acc + r.team.sum() + r.individual.sum()), None

        carry = (state, obs, jnp.float32(0.0))
        (_, obs, acc), _ = jax.lax.scan(body, carry, jax.random.split(k_run, steps))
        return obs, acc

    return rollout, (jax.random.PRNGKey(0), params)


def jaxmarl_spread(batch, steps, **kwargs):
    import jaxmarl

    env = jaxmarl.make("MPE_simple_spread_v3", action_type="Continuous", **kwargs)
    agents = env.agents
    a_dim = env.action_space(agents[0]).shape[0]
    v_step = jax.vmap(env.step)

    def rollout(key):
        k_reset, k_run = jax.random.split(key)
        obs, state = jax.vmap(env.reset)(jax.random.split(k_reset, batch))

        def body(carry, k):
            state, _, acc = carry
            k_a, k_s = jax.random.split(k)
            # Box(0, 1, (5,)) per agent, the JaxMARL continuous action space.
            u = jax.random.uniform(k_a, (len(agents), batch, a_dim))
            actions = {a: u[i] for i, a in enumerate(agents)}
            obs, state, r, _, _ = v_step(jax.random.split(k_s, batch), state, actions)
            return (state, obs, acc + sum(x.sum() for x in r.values())), None

        carry = (state, obs, jnp.float32(0.0))
        (_, obs, acc), _ = jax.lax.scan(body, carry, jax.random.split(k_run, steps))
        return obs, acc

    return rollout, (jax.random.PRNGKey(0),)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batches", default="1,64,1024,8192",
                        help="comma-separated batch sizes (default: %(default)s)")
    parser.add_argument("--steps", type=int, default=100, help="steps per timed run")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs (median reported)")
    parser.add_argument("--scenarios", default=",".join(envs.names()),
                        help="comma-separated scenarios (default: all registered)")
    parser.add_argument("--no-jaxmarl", action="store_true", help="skip the JaxMARL comparison")
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.steps < 1:
        parser.error("--steps and --repeats must be >= 1")
    batches = [int(b) for b in args.batches.split(",")]
    scenarios = [s for s in args.scenarios.split(",") if s]
    for s in scenarios:
        if s not in envs.REGISTRY:
            parser.error(f"unknown scenario {s!r}; valid: {', '.join(envs.names())}")

    print(f"jax {jax.__version__}, backend {jax.default_backend()}, devices {jax.devices()}, "
          f"{platform.processor() or platform.machine()}")
    print(f"steps per run {args.steps}, median of {args.repeats} runs after a compile run; "
          "continuous actions, AutoReset\n")

    candidates = {s: (lambda b, s=s: ours(s, b, args.steps)) for s in scenarios}
    jaxmarl_note = None
    if not args.no_jaxmarl:
        try:
            import jaxmarl  # noqa: F401

            candidates["jaxmarl_spread(3a,3l)"] = lambda b: jaxmarl_spread(b, args.steps)
            candidates["jaxmarl_spread(4a,2l)"] = lambda b: jaxmarl_spread(
                b, args.steps, num_agents=4, num_landmarks=2
            )
        except Exception as e:  # ImportError or a broken install
            jaxmarl_note = f"skipped JaxMARL: cannot import jaxmarl ({type(e).__name__}: {e})"
    else:
        jaxmarl_note = "skipped JaxMARL (--no-jaxmarl)"

    header = f"{'scenario':<24}{'batch':>7}{'env-steps/s':>15}{'run s':>10}{'compile s':>11}"
    print(header)
    print("-" * len(header))
    rate = {}
    for label, build in candidates.items():
        for b in batches:
            fn, fargs = build(b)
            compile_s, run_s = _time(fn, fargs, args.repeats)
            rate[label, b] = b * args.steps / run_s
            print(f"{label:<24}{b:>7}{rate[label, b]:>15,.0f}{run_s:>10.4f}{compile_s:>11.2f}",
                  flush=True)
    if jaxmarl_note:
        print("\n" + jaxmarl_note)
    elif "spread" in scenarios:
        print("\nratio spread / JaxMARL simple_spread (> 1: ours is faster)")
        print(f"{'batch':>7}{'vs 3a,3l (default)':>22}{'vs 4a,2l (same sizes)':>24}")
        for b in batches:
            r3 = rate["spread", b] / rate["jaxmarl_spread(3a,3l)", b]
            r4 = rate["spread", b] / rate["jaxmarl_spread(4a,2l)", b]
            print(f"{b:>7}{r3:>22.2f}{r4:>24.2f}")


if __name__ == "__main__":
    main()
