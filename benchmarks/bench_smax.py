"""SMAX maps through the project's env API: env-steps per second at several batch sizes.

One env-step is one joint step of one environment (all allies, the heuristic enemies, SMAX's
8 world steps). Actions are uniform over each agent's available actions (the env's mask);
finished episodes reset inside the step (``envs.AutoReset``). What is timed is a jitted
``lax.scan`` of ``--steps`` vmapped steps, the median of ``--repeats`` runs after a warm-up.

    python benchmarks/bench_smax.py --batches 64,512
    python benchmarks/bench_smax.py --maps smax_10m_vs_11m --batches 64

Training throughput on 3s_vs_5z: ``python benchmarks/bench_train.py --scenario
smax_3s_vs_5z --seeds 1 --updates 2`` (the preset's 8 envs x 400 steps per update).
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import envs  # noqa: E402
from benchmarks.timing import compile_and_time  # noqa: E402


def rollout_fn(env, params, batch: int, steps: int):
    env = envs.AutoReset(env)

    def step(carry, key):
        obs, state = carry
        k_act, k_env = jax.random.split(key)
        logits = jnp.where(jax.vmap(env.action_mask)(state), 0.0, -1e9)
        actions = jax.random.categorical(k_act, logits)
        obs, state, rewards, done, _ = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
            jax.random.split(k_env, batch), state, actions, params)
        return (obs, state), rewards.team.sum() + done.episode_over.sum()

    @jax.jit
    def run(key):
        k_reset, k_steps = jax.random.split(key)
        carry = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_reset, batch), params)
        _, out = jax.lax.scan(step, carry, jax.random.split(k_steps, steps))
        return out.sum()

    return run


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--maps", default="smax_3s_vs_5z,smax_10m_vs_11m")
    ap.add_argument("--batches", default="64,512")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    print(f"jax {jax.__version__}, backend {jax.default_backend()}; {args.steps} steps per run, "
          f"median of {args.repeats}")
    print(f"{'map':>16} {'batch':>6} {'compile s':>9} {'run s':>7} {'env-steps/s':>12}")
    for name in args.maps.split(","):
        env, params = envs.make(name)
        for batch in [int(b) for b in args.batches.split(",")]:
            compile_s, times = compile_and_time(rollout_fn(env, params, batch, args.steps),
                                                args.repeats)
            t = statistics.median(times)
            print(f"{name:>16} {batch:6d} {compile_s:9.1f} {t:7.2f} "
                  f"{batch * args.steps / t:12,.0f}", flush=True)


if __name__ == "__main__":
    main()
