"""Before/after check for a change that must not move any number: every method's metrics,
bitwise, on two scenarios, for the working tree against a git ref.

    python tools/bitwise_metrics.py --ref 43eaf05      # about 10 minutes on 2 idle cores

It checks the ref out into a temporary git worktree, trains the same tiny configuration of
every method (the 7 baselines and the 6 ablations) on continuous Spread and discrete Attack
in both trees, one seed each, on one CPU device, and compares every train and eval metric
with ``np.array_equal``. Exit status 0 when all are equal, 1 otherwise (listing them).

``--size preset`` runs each preset's own sizes instead, for 4 updates. XLA lays out a
program by its shapes, so a change can be bitwise neutral at the tiny sizes and not at the
real ones (PCGrad after the GRU time-loop change was such a case).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

DUMP = """
import sys, numpy as np, jax
from irat_jax import make_train, preset, BASELINES, ABLATIONS
tiny = dict(n_envs=2, rollout_len=10, epochs=2, eval_every=2, total_steps=80, eval_envs=2,
            eval_steps=10, chunk_len=5)
out = {}
for scenario, action in (("spread", "continuous"), ("attack", "discrete")):
    for method in dict.fromkeys(BASELINES + ABLATIONS):
        if sys.argv[2] == "tiny":
            config = preset(scenario, action, method, **tiny)
        else:  # the preset's own sizes, 4 updates
            config = preset(scenario, action, method)
            config = config.replace(eval_every=2, total_steps=4 * config.steps_per_update)
        _, metrics = jax.jit(make_train(config).train)(jax.random.key(7))
        for group, leaves in metrics.items():
            for name, value in leaves.items():
                out[f"{scenario}|{action}|{method}|{group}|{name}"] = np.asarray(value)
np.savez(sys.argv[1], **out)
"""


def dump(tree: Path, out: Path, size: str):
    env = dict(os.environ, PYTHONPATH=str(tree), JAX_PLATFORMS="cpu", IRAT_HOST_DEVICES="1")
    subprocess.run([sys.executable, "-c", DUMP, str(out), size], cwd=tree, env=env, check=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ref", required=True, help="the git commit to compare against")
    ap.add_argument("--cache", default=None, metavar="DIR",
                    help="keep the ref's metrics in DIR/<ref>.npz and reuse them next time")
    ap.add_argument("--size", default="tiny", choices=("tiny", "preset"),
                    help="tiny configurations (default), or each preset's own sizes for 4 "
                         "updates: slower, and it catches differences that depend on shapes")
    args = ap.parse_args(argv)
    name = args.ref if args.size == "tiny" else f"{args.ref}-{args.size}"
    cached = Path(args.cache) / f"{name}.npz" if args.cache else None
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        before = cached if cached is not None and cached.exists() else tmp / "before.npz"
        if not before.exists():
            subprocess.run(["git", "worktree", "add", "--detach", str(tmp / "before"), args.ref],
                           cwd=ROOT, check=True, capture_output=True)
            try:
                dump(tmp / "before", before, args.size)
            finally:
                subprocess.run(["git", "worktree", "remove", "--force", str(tmp / "before")],
                               cwd=ROOT, check=False, capture_output=True)
            if cached is not None:
                cached.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy(before, cached)
        dump(ROOT, tmp / "after.npz", args.size)
        a, b = np.load(before), np.load(tmp / "after.npz")
        missing = sorted(set(a.files) ^ set(b.files))
        differ = [k for k in sorted(set(a.files) & set(b.files))
                  if not np.array_equal(a[k], b[k], equal_nan=True)]
    runs = len({k.rsplit("|", 2)[0] for k in a.files})
    print(f"{len(a.files)} metrics of {runs} runs: {len(differ)} differ, "
          f"{len(missing)} in one tree only")
    for k in differ + missing:
        print("  ", k)
    return 1 if differ or missing else 0


if __name__ == "__main__":
    sys.exit(main())
