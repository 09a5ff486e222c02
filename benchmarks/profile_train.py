"""Where one seed's update spends its time on XLA:CPU: a profile of the compiled program, by
kind of operation and by how often each runs.

It traces ``--updates`` updates of the paper's Predator-Prey IRAT configuration (as
``bench_train.py`` times them) with ``jax.profiler``, reads the trace's events back (the
thunks XLA:CPU ran, one event each) and prints, per update:

- the number of thunks, and their summed time by kind: matmuls (``dot``), reductions,
  copies and transposes, scan outputs (``dynamic-update-slice``), other element-wise fusions;
- the same by how many times per update each thunk ran, which says where it sits: once per
  epoch (the loss, its gradient, the optimiser), once per GRU step in training, once per
  rollout or evaluation step;
- the slowest thunks, with their HLO shapes.

The tracer's own cost inflates short thunks, so the sums exceed the untraced time, and with
XLA:CPU's concurrency scheduler on (one device) two thunks may overlap. Read the shares, not
the milliseconds.

    python benchmarks/profile_train.py
    python benchmarks/profile_train.py --top 30 --kind matmul
    python benchmarks/profile_train.py --xla-option xla_disable_hlo_passes=tree_reduction_rewriter
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import os
import re
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("IRAT_HOST_DEVICES", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402

import experiments  # noqa: E402, F401  (sets XLA_FLAGS before JAX starts)
from irat_jax import make_train, preset  # noqa: E402

# events that contain other events, or are not XLA thunks (runtime scopes: C++ names)
_CONTAINERS = re.compile(r"^(ThunkExecutor|while|conditional|call|\$|PjitFunction|Slinky)|::")

KINDS = (  # first match wins
    ("matmul", re.compile(r"^(dot|dot_general)\b")),
    ("reduction", re.compile(r"reduce|ynn_fusion")),
    ("copy/transpose", re.compile(r"copy|transpose")),
    ("scan output", re.compile(r"dynamic-update-slice")),
    ("element-wise", re.compile(r".")),
)


def kind(name: str) -> str:
    return next(k for k, pattern in KINDS if pattern.search(name))


def _option(text):
    key, _, value = text.partition("=")
    if not value:
        raise argparse.ArgumentTypeError(f"--xla-option {text!r}: expected KEY=VALUE")
    return key, {"true": True, "false": False}.get(value.lower(), value)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--scenario", default="predator_prey")
    ap.add_argument("--method", default="irat")
    ap.add_argument("--updates", type=int, default=5, help="updates traced")
    ap.add_argument("--top", type=int, default=20, help="slowest thunks to list")
    ap.add_argument("--kind", default=None, choices=[k for k, _ in KINDS],
                    help="list the slowest thunks of this kind only")
    ap.add_argument("--xla-option", type=_option, action="append", default=[],
                    metavar="KEY=VALUE", help="an XLA compiler option for this program")
    args = ap.parse_args(argv)

    config = preset(args.scenario, None, args.method)
    trainer = make_train(config)
    hyper = config.hyper()
    update = jax.jit(lambda rs: trainer._update(rs, hyper)[0])
    state = jax.jit(trainer.init)(jax.random.key(0))
    compiled = update.lower(state).compile(compiler_options=dict(args.xla_option))
    state = jax.block_until_ready(compiled(state))
    hlo = compiled.as_text()

    with tempfile.TemporaryDirectory() as out:
        with jax.profiler.trace(out, create_perfetto_trace=True):
            for _ in range(args.updates):
                state = jax.block_until_ready(compiled(state))
        path = glob.glob(f"{out}/**/*.trace.json.gz", recursive=True)[0]
        events = [e for e in json.load(gzip.open(path))["traceEvents"] if e.get("ph") == "X"]

    time_of, runs_of = collections.Counter(), collections.Counter()
    for e in events:
        if not _CONTAINERS.match(e["name"]):
            time_of[e["name"]] += e["dur"] / 1e3 / args.updates  # ms per update
            runs_of[e["name"]] += 1
    total = sum(time_of.values())
    n_thunks = sum(runs_of.values()) / args.updates
    c = config
    print(f"{args.scenario}/{args.method}: {c.n_envs} envs x {c.rollout_len} steps, "
          f"{c.epochs} epochs, chunk {c.chunk}; {args.updates} updates traced; "
          f"options {dict(args.xla_option) or 'none'}")
    print(f"{n_thunks:,.0f} thunks per update, {total:.1f} ms of thunk time per update "
          "(traced)\n")

    def table(title, groups):
        print(f"{title:<34} {'ms/update':>9} {'share':>6} {'thunks':>7}")
        for g, ms in sorted(groups[0].items(), key=lambda kv: -kv[1]):
            print(f"{g:<34} {ms:9.2f} {100 * ms / total:5.1f}% {groups[1][g]:7,.0f}")
        print()

    by_kind = collections.Counter(), collections.Counter()
    by_trips = collections.Counter(), collections.Counter()
    for name, ms in time_of.items():
        per_update = runs_of[name] / args.updates
        by_kind[0][kind(name)] += ms
        by_kind[1][kind(name)] += per_update
        trips = f"runs {per_update:g}x per update"
        by_trips[0][trips] += ms
        by_trips[1][trips] += per_update
    table("by kind", by_kind)
    table("by trips (epochs, GRU steps, ...)", by_trips)

    print(f"slowest {args.top} {args.kind or ''} thunks: ms/update, runs per update, us per run, "
          "HLO")
    listed = [(n, ms) for n, ms in time_of.most_common() if args.kind in (None, kind(n))]
    for name, ms in listed[: args.top]:
        m = re.search(r"%" + re.escape(name) + r" = (\S+ [\w-]+\([^)]*\))", hlo)
        runs = runs_of[name] / args.updates
        print(f"{ms:7.2f} {runs:6g}x {1e3 * ms / runs:8.1f}  {name:<30} {m.group(1) if m else '?'}")


if __name__ == "__main__":
    main()
