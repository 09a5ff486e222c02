"""The half-court football env: env-steps per second at several batch sizes.

One env-step is one joint step of one game: the 4 controlled players' actions, the scripted
right team and keepers, the ball, the rewards of table B.3 and the 4 observations of table
B.4. Actions are uniform over each player's legal actions (the env's mask), drawn inside
the scan from one uniform per player (``envs.core.uniform``, the fused Threefry: a
Gumbel draw per logit, as ``jax.random.categorical`` takes, costs more than the env);
finished episodes reset inside the step (``envs.AutoReset``). What is timed is a jitted
``lax.scan`` of ``--steps`` vmapped steps; the median of ``--repeats`` runs after a compile
run is reported.

    python benchmarks/bench_football.py --batches 1,1024
    python benchmarks/bench_football.py --batches 1024,4096 --steps 200 --repeats 5

GRF's own engine runs a few hundred steps per second per process (about
290 for 5_vs_5 with 4 controlled players, measured on this 2-core VM).
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import envs  # noqa: E402
from benchmarks.timing import compile_and_time  # noqa: E402
from envs.core import split, uniform  # noqa: E402


def rollout_fn(env, params, batch: int, steps: int):
    auto = envs.AutoReset(env)

    def step(carry, key):
        obs, state, acc = carry
        k_act, k_env = split(key)
        # Uniform over the legal actions: one draw per player picks the k-th legal action.
        mask = jax.vmap(env.action_mask)(state)
        legal = jnp.cumsum(mask, axis=-1)
        k = (uniform(k_act, (batch, env.n_agents)) * legal[..., -1]).astype(jnp.int32)
        actions = jnp.argmax(mask & (legal == k[..., None] + 1), axis=-1)
        obs, state, rewards, done, info = jax.vmap(auto.step, in_axes=(0, 0, 0, None))(
            split(k_env, batch), state, actions, params)
        acc = acc + rewards.team.sum() + rewards.individual.sum() + info["shots"].sum()
        return (obs, state, acc), None

    @jax.jit
    def run(key):
        k_reset, k_steps = jax.random.split(key)
        obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_reset, batch),
                                                            params)
        (obs, _, acc), _ = jax.lax.scan(step, (obs, state, jnp.float32(0.0)),
                                        jax.random.split(k_steps, steps))
        return obs.sum() + acc

    return run


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batches", default="1,1024", help="comma-separated batch sizes")
    ap.add_argument("--steps", type=int, default=100, help="steps per timed run")
    ap.add_argument("--repeats", type=int, default=5, help="timed runs (median reported)")
    args = ap.parse_args(argv)
    try:
        batches = [int(b) for b in args.batches.split(",")]
    except ValueError:
        ap.error(f"--batches must be comma-separated integers, got {args.batches!r}")
    if min(batches) < 1 or args.steps < 1 or args.repeats < 1:
        ap.error("--batches, --steps and --repeats must be >= 1")
    env, params = envs.make("football")
    print(f"jax {jax.__version__}, backend {jax.default_backend()}, {jax.device_count()} "
          f"device(s), {platform.processor() or platform.machine()}; {args.steps} steps per "
          f"run, median of {args.repeats} after a compile run; random legal actions")
    print(f"{'batch':>6} {'compile s':>9} {'run s':>8} {'env-steps/s':>12} {'min..max':>20}")
    for batch in batches:
        compile_s, times = compile_and_time(rollout_fn(env, params, batch, args.steps),
                                            args.repeats)
        t = statistics.median(times)
        rates = sorted(batch * args.steps / x for x in times)
        print(f"{batch:6d} {compile_s:9.1f} {t:8.3f} {batch * args.steps / t:12,.0f} "
              f"{rates[0]:>9,.0f}..{rates[-1]:<9,.0f}", flush=True)


if __name__ == "__main__":
    main()
