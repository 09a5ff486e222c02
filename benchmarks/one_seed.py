"""One seed's training rate, through the API that every commit of this project has had.

``bench_against.py`` copies this script into the commit it compares against, so that both
sides are timed by the same code, also for commits older than ``bench_train.py``'s current
imports. It uses only ``preset``, ``make_train``, ``Trainer.init``, ``Trainer.run`` and
``TrainConfig.hyper``; nothing from ``experiments`` (whose XLA flags changed over time), so
both sides run on JAX's defaults: one CPU device, XLA's scheduler as shipped.

What is timed is what ``bench_train.py --seeds 1`` times: ``Trainer.run`` for one evaluation
block of ``--updates`` updates, jit-compiled, the state carried from run to run. It prints
every run and the median, in the line ``bench_against.py`` reads.

    python benchmarks/one_seed.py --updates 25 --repeats 5
"""

from __future__ import annotations

import argparse
import inspect
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402

from irat_jax import make_train, preset  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--scenario", default="predator_prey")
    ap.add_argument("--action", default="continuous")
    ap.add_argument("--method", default="irat")
    ap.add_argument("--updates", type=int, default=25, help="updates per timed run")
    ap.add_argument("--repeats", type=int, default=5, help="timed runs")
    args = ap.parse_args(argv)

    base = preset(args.scenario, args.action, args.method)
    config = base.replace(eval_every=args.updates,
                          total_steps=args.updates * base.steps_per_update)
    trainer = make_train(config)
    hyper = config.hyper()
    # early commits took the schedules' values at initialisation
    takes_hyper = len(inspect.signature(trainer.init).parameters) > 1
    state = jax.jit(lambda k: trainer.init(k, hyper) if takes_hyper else trainer.init(k))(
        jax.random.key(0))
    block = jax.jit(lambda s: trainer.run(s, hyper, 1)[0])
    state = jax.block_until_ready(block(state))  # compile and warm up
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        state = jax.block_until_ready(block(state))
        times.append(time.perf_counter() - t0)
    steps = args.updates * config.steps_per_update
    print("runs (s): " + ", ".join(f"{t:.3f}" for t in times))
    print(f"one seed: median {steps / statistics.median(times):,.0f} env-steps/s "
          f"({args.scenario}/{args.action}/{args.method}, {args.updates} updates per run, "
          f"jax {jax.__version__}, {jax.device_count()} device(s))")


if __name__ == "__main__":
    main()
