"""Training throughput: env-steps per second of the whole IRAT update, for many seed counts.

The configuration is the paper's continuous Predator-Prey (8 envs x 25 steps per update,
10 epochs, 1 minibatch, GRU 64, chunks of 10). What is timed is ``Trainer.run`` for one
evaluation block (``--updates`` updates and the evaluation that closes it), jit-compiled; the
state is carried from run to run, so every timed call does real, fresh work. One env-step
is one joint step of one environment.

N seeds run as one program over D devices, laid out as ``irat_jax.parallel.over_runs`` does
(``--layout auto``: looped with ``lax.map`` inside each CPU device, vmapped on a GPU). For
each N the timed runs alternate with runs of one seed on one device, in the same process, so
that the machine's drift hits both alike; both times are medians of ``--repeats``. Printed
per N: the compile time, env-steps/s in total and per seed, ``vs D x 1``: the total rate over
D times the one-seed rate (1.0 means every device is as busy as one seed alone), ``vs
serial``: the same against one device, and memory (XLA's temp + argument + output bytes of
the compiled program, and the process's peak RSS so far).

It also prints the FLOPs of one env-step, counted by hand from the network shapes (see
``flops_per_env_step``), and the GFLOP/s that the one-seed rate implies.

    python benchmarks/bench_train.py --seeds 1,2,4,16,64 --host-devices 2
    python benchmarks/bench_train.py --seeds 4 --host-devices 2 --layout vmap
    python benchmarks/bench_train.py --method ir --scenario spread

The authors' PyTorch code, for the ratio in the README: see ``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import functools
import os
import platform
import resource
import statistics
import sys
import time
from pathlib import Path


def _host_devices_from_argv():
    """``--host-devices K`` must reach XLA before JAX starts: the same flags as
    ``import experiments`` sets for K host devices (with K > 1, XLA:CPU's concurrency-
    optimised scheduler off; ``--cpu-scheduler on`` keeps it)."""
    for i, a in enumerate(sys.argv):
        if a == "--host-devices" and i + 1 < len(sys.argv):
            os.environ["IRAT_HOST_DEVICES"] = sys.argv[i + 1]
        if a == "--cpu-scheduler" and i + 1 < len(sys.argv) and sys.argv[i + 1] == "on":
            os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                                       + " --xla_cpu_enable_concurrency_optimized_scheduler=true")
    os.environ.setdefault("IRAT_HOST_DEVICES", "1")


_host_devices_from_argv()
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402

import experiments  # noqa: E402, F401  (sets XLA_FLAGS before JAX starts)
from irat_jax import make_train, preset  # noqa: E402
from irat_jax.parallel import LAYOUTS, over_runs, resolve_layout, usable_devices  # noqa: E402


def _mib(n):
    return f"{n / 2**20:8.1f}"


def _net_flops(in_width, hidden, out_width):
    """Matmul FLOPs of one row through a trunk (Dense, Dense, GRU) and its head, forward:
    2 x (multiply-adds). Elementwise work (LayerNorm, gates) is left out."""
    macs = in_width * hidden + hidden * hidden + 2 * hidden * 3 * hidden + hidden * out_width
    return 2 * macs


def flops_per_env_step(trainer) -> dict:
    """FLOPs of one env-step of training, by hand: every actor on every agent's row and every
    critic on its rows, once in the rollout and ``epochs`` times forward + backward (taken as
    3x forward) in training, plus the evaluations' share. Every loop trip counts."""
    c, N, O = trainer.config, trainer.n_agents, trainer.obs_dim
    A = trainer.env.action_dim
    head = A if trainer.discrete else 2 * A  # logits, or mean and log-std
    actor = trainer.K * N * _net_flops(O, c.hidden, head)
    critic = sum(N * _net_flops(O, c.hidden, 1) if local else _net_flops(N * O, c.hidden, 1)
                 for local in trainer.critic_local)
    rollout = actor + critic
    training = c.epochs * 3 * (actor + critic)
    evaluation = actor * c.eval_envs * c.eval_steps / (c.eval_every * c.steps_per_update)
    return {"rollout": rollout, "training": training, "evaluation": evaluation,
            "total": rollout + training + evaluation}


def _timed(fn, state, repeats_times):
    t0 = time.perf_counter()
    state = jax.block_until_ready(fn(state))
    repeats_times.append(time.perf_counter() - t0)
    return state


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--scenario", default="predator_prey")
    ap.add_argument("--action", default=None, help="default: the scenario's first")
    ap.add_argument("--method", default="irat")
    ap.add_argument("--seeds", default="1,4,16", help="comma-separated seed counts")
    ap.add_argument("--updates", type=int, default=25, help="updates per timed run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--host-devices", type=int, default=1,
                    help="CPU devices to shard the seeds over (default: %(default)s)")
    ap.add_argument("--cpu-scheduler", default="default", choices=("default", "on"),
                    help="'on' keeps XLA:CPU's concurrency-optimised scheduler with several "
                         "host devices (default: off there, as experiments sets it)")
    ap.add_argument("--layout", default="auto", choices=LAYOUTS,
                    help="seeds inside a device: looped, vmapped, or auto (default)")
    ap.add_argument("--peak-gflops", type=float, default=None,
                    help="one core's fp32 peak, to print the fraction of it")
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                    help="config overrides, e.g. chunk_len=0 epochs=5")
    args = ap.parse_args(argv)

    overrides = {}
    for item in args.set:
        k, _, v = item.partition("=")
        overrides[k] = type(getattr(preset(args.scenario, args.action), k))(v)
    base = preset(args.scenario, args.action, args.method, **overrides)
    config = base.replace(eval_every=args.updates,
                          total_steps=args.updates * base.steps_per_update)
    trainer = make_train(config)
    hyper = config.hyper()
    steps_per_run = args.updates * config.steps_per_update
    flops = flops_per_env_step(trainer)

    print(f"jax {jax.__version__}, backend {jax.default_backend()}, {jax.device_count()} "
          f"device(s), {platform.machine()}, {platform.processor() or '?'}, "
          f"{len(os.sched_getaffinity(0))} cores")
    print(f"{args.scenario}/{args.action}/{args.method}: {config.n_envs} envs x "
          f"{config.rollout_len} steps, {config.epochs} epochs, {config.n_minibatches} "
          f"minibatch(es), chunk {config.chunk}, hidden {config.hidden}; "
          f"{args.updates} updates per run, median of {args.repeats}")
    print("FLOPs per env-step (matmuls, by hand): " + ", ".join(
        f"{k} {v / 1e6:.2f}M" for k, v in flops.items()))
    print()
    header = (f"{'seeds':>5} {'dev':>3} {'layout':>6} {'compile s':>9} {'run s':>7} "
              f"{'1-seed s':>8} {'steps/s':>9} {'per seed':>8} {'vs D x 1':>8} "
              f"{'vs serial':>9} {'XLA MiB':>8} {'peak RSS MiB':>12}")
    print(header)
    print("-" * len(header))

    run1 = lambda s, h: trainer.run(s, h, 1)[0]
    one_dev = jax.devices()[:1]
    hyper1 = jax.tree.map(lambda x: jax.numpy.full((1,), x), hyper)
    init1, _ = over_runs(lambda k, h: trainer.init(k), one_dev, "vmap")

    block1, _ = over_runs(run1, one_dev, "vmap")
    state1 = init1(jax.random.split(jax.random.key(0), 1), hyper1)
    step1 = functools.partial(lambda s, f: f(s, hyper1), f=block1)
    state1 = jax.block_until_ready(step1(state1))  # compile and warm up
    one_rates = []
    for n in [int(s) for s in args.seeds.split(",")]:
        devices = usable_devices(n)
        layout = resolve_layout(args.layout, devices)
        init, sh = over_runs(lambda k, h: trainer.init(k), devices, layout)
        block, _ = over_runs(run1, devices, layout)
        hyper_n = jax.device_put(jax.tree.map(lambda x, n=n: jax.numpy.full((n,), x), hyper), sh)
        state = init(jax.device_put(jax.random.split(jax.random.key(0), n), sh), hyper_n)
        t0 = time.perf_counter()
        compiled = block.lower(state, hyper_n).compile()
        state = jax.block_until_ready(compiled(state, hyper_n))
        compile_s = time.perf_counter() - t0
        times, times1 = [], []
        stepn = functools.partial(lambda s, f, h: f(s, h), f=compiled, h=hyper_n)
        for _ in range(args.repeats):  # alternate: one seed, then n seeds
            state1 = _timed(step1, state1, times1)
            state = _timed(stepn, state, times)
        run_s, one_s = statistics.median(times), statistics.median(times1)
        one_rates.append(steps_per_run / one_s)
        mem = compiled.memory_analysis()
        xla = (mem.temp_size_in_bytes + mem.argument_size_in_bytes + mem.output_size_in_bytes
               if mem is not None else float("nan"))
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        total = n * steps_per_run / run_s
        D = len(devices)
        print(f"{n:5d} {D:3d} {layout:>6} {compile_s:9.1f} {run_s:7.2f} {one_s:8.2f} "
              f"{total:9,.0f} {total / n:8,.0f} {n * one_s / (D * run_s):8.2f} "
              f"{n * one_s / run_s:9.2f} {_mib(xla)} {_mib(rss):>12}", flush=True)
    rate = statistics.median(one_rates)
    gflops = rate * flops["total"] / 1e9
    peak = (f", {100 * gflops / args.peak_gflops:.0f}% of a {args.peak_gflops:g} GFLOP/s "
            "core" if args.peak_gflops else "")
    print(f"\none seed: median {rate:,.0f} env-steps/s over all its timed runs = "
          f"{gflops:.1f} GFLOP/s of matmuls{peak}")
    print("vs D x 1: total rate / (devices x one-seed rate), both timed alternately in this "
          "process; vs serial: the same against one device.")
    print(f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}")


if __name__ == "__main__":
    main()
