"""Training throughput: env-steps per second of the whole IRAT update, 1, 4 and 16 seeds.

The configuration is the paper's continuous Predator-Prey (8 envs x 25 steps per update,
10 epochs, 1 minibatch, GRU 64, chunks of 10). What is timed is ``Trainer.run`` for one
evaluation block (``--updates`` updates and the evaluation that closes it), jit-compiled,
for ``S`` seeds in one ``vmap``-ed program; the state is carried from run to run, so every
timed call does real, fresh work. One env-step is one joint step of one environment.

For each seed count it prints the compile time, the median of ``--repeats`` timed runs as
total env-steps/s and per seed, the ratio to running the seeds one after another
(``S x`` the one-seed time, measured in the same process), and memory: XLA's temp +
argument + output bytes of the compiled program, and the process's peak RSS so far.

    python benchmarks/bench_train.py --seeds 1,4,16 --updates 25 --repeats 3
    python benchmarks/bench_train.py --method ir --scenario spread
    python benchmarks/bench_train.py --host-devices 2   # seeds sharded over 2 CPU devices

With ``--host-devices K`` XLA is given K host devices and the seeds are sharded over them
(as ``experiments.run`` does by default on a CPU, one device per core); "vs serial" still
compares with one seed on one device, measured in the same process.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import statistics
import sys
import time
from pathlib import Path


def _host_devices_from_argv():
    """``--host-devices K`` must reach XLA before JAX is imported."""
    for i, a in enumerate(sys.argv):
        if a == "--host-devices" and i + 1 < len(sys.argv):
            n = sys.argv[i + 1]
            os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                                       + f" --xla_force_host_platform_device_count={n}")


_host_devices_from_argv()

import jax  # noqa: E402
from jax.sharding import NamedSharding, PartitionSpec  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from irat_jax import make_train, preset  # noqa: E402
from irat_jax.parallel import seed_mesh, usable_devices  # noqa: E402


def _mib(n):
    return f"{n / 2**20:8.1f}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--scenario", default="predator_prey")
    ap.add_argument("--action", default="continuous")
    ap.add_argument("--method", default="irat")
    ap.add_argument("--seeds", default="1,4,16", help="comma-separated seed counts")
    ap.add_argument("--updates", type=int, default=25, help="updates per timed run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--host-devices", type=int, default=1,
                    help="CPU devices to shard the seeds over (default: %(default)s)")
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                    help="config overrides, e.g. chunk_len=0 epochs=5")
    args = ap.parse_args(argv)

    overrides = {}
    for item in args.set:
        k, _, v = item.partition("=")
        overrides[k] = type(getattr(preset(args.scenario, args.action), k))(v)
    config = preset(args.scenario, args.action, args.method, eval_every=args.updates,
                    total_steps=args.updates * 8 * 25, **overrides)
    trainer = make_train(config)
    hyper = config.hyper()
    steps_per_run = args.updates * config.steps_per_update

    print(f"jax {jax.__version__}, backend {jax.default_backend()}, {jax.device_count()} "
          f"device(s), {platform.machine()}, {len(os.sched_getaffinity(0))} cores")
    print(f"{args.scenario}/{args.action}/{args.method}: {config.n_envs} envs x "
          f"{config.rollout_len} steps, {config.epochs} epochs, {config.n_minibatches} "
          f"minibatch(es), chunk {config.chunk}, hidden {config.hidden}; "
          f"{args.updates} updates per run, median of {args.repeats}")
    print()
    header = (f"{'seeds':>5} {'compile s':>9} {'run s':>8} {'steps/s':>10} {'per seed':>9} "
              f"{'vs serial':>9} {'XLA MiB':>8} {'peak RSS MiB':>12}")
    print(header)
    print("-" * len(header))

    one_seed_s = None
    for n in [int(s) for s in args.seeds.split(",")]:
        keys = jax.random.split(jax.random.key(0), n)
        sh = NamedSharding(seed_mesh(usable_devices(n)), PartitionSpec("seeds"))
        state = jax.jit(jax.vmap(lambda k: trainer.init(k, hyper)), out_shardings=sh)(
            jax.device_put(keys, sh))
        block = jax.jit(jax.vmap(lambda s: trainer.run(s, hyper, 1)[0]), in_shardings=sh,
                        out_shardings=sh)
        t0 = time.perf_counter()
        compiled = block.lower(state).compile()
        state = jax.block_until_ready(compiled(state))
        compile_s = time.perf_counter() - t0
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            state = jax.block_until_ready(compiled(state))
            times.append(time.perf_counter() - t0)
        run_s = statistics.median(times)
        if n == 1:
            one_seed_s = run_s
        mem = compiled.memory_analysis()
        xla = (mem.temp_size_in_bytes + mem.argument_size_in_bytes + mem.output_size_in_bytes
               if mem is not None else float("nan"))
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        total = n * steps_per_run / run_s
        serial = f"{n * one_seed_s / run_s:9.2f}" if one_seed_s else f"{'-':>9}"
        print(f"{n:5d} {compile_s:9.1f} {run_s:8.2f} {total:10,.0f} {total / n:9,.0f} "
              f"{serial} {_mib(xla)} {_mib(rss):>12}", flush=True)
    print("\nvs serial: (seeds x one-seed run time) / this run time; above 1 means one vmapped "
          "program beats running the seeds one after another.")


if __name__ == "__main__":
    main()
