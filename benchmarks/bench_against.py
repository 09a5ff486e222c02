"""One seed's training rate, this working tree against another commit, measured side by side.

It checks ``--ref`` out into a temporary git worktree, copies this tree's ``one_seed.py``
into it (so both sides are timed by the same script, which uses only the API every commit
has had), and then alternates: one ``one_seed.py`` process on the ref's code, one on this
tree's code, ``--rounds`` times. Each process compiles, then times ``--repeats`` runs of
``--updates`` updates and prints its median. Separate processes, alternated, so that the
machine's drift hits both sides alike. It prints every process's rate, the median of each
side, and their ratio.

    python benchmarks/bench_against.py --ref 1073a0c
    python benchmarks/bench_against.py --ref main --rounds 5 -- --method ir --scenario spread
    python benchmarks/bench_against.py --ref e10061d --rounds 5   # main when issue 17 was filed

Arguments after ``--`` go to ``one_seed.py`` on both sides.
"""

from __future__ import annotations

import argparse
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RATE = re.compile(r"one seed: median ([\d,]+) env-steps/s")


def _git(*args, cwd=ROOT):
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True,
                          text=True).stdout.strip()


def one_seed_rate(tree: Path, args) -> float:
    cmd = [sys.executable, str(tree / "benchmarks" / "one_seed.py"),
           "--updates", str(args.updates), "--repeats", str(args.repeats), *args.extra]
    out = subprocess.run(cmd, cwd=tree, capture_output=True, text=True)
    match = RATE.search(out.stdout)
    if out.returncode or not match:
        sys.exit(f"one_seed.py failed in {tree} (exit {out.returncode}):\n"
                 f"{out.stdout[-2000:]}{out.stderr[-2000:]}")
    return float(match.group(1).replace(",", ""))


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--ref", required=True, help="the commit to compare against (any git ref)")
    ap.add_argument("--rounds", type=int, default=3, help="processes per side")
    ap.add_argument("--updates", type=int, default=25, help="updates per timed run")
    ap.add_argument("--repeats", type=int, default=5, help="timed runs per process")
    args = ap.parse_args(argv)
    args.extra = extra
    try:
        ref = _git("rev-parse", "--short", f"{args.ref}^{{commit}}")
    except subprocess.CalledProcessError:
        sys.exit(f"--ref {args.ref!r}: not a commit of {ROOT}")
    here = _git("rev-parse", "--short", "HEAD")
    dirty = " + uncommitted changes" if _git("status", "--porcelain", "--untracked-files=no") \
        else ""
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "ref"
        _git("worktree", "add", "--detach", str(tree), ref)
        try:
            shutil.copy(ROOT / "benchmarks" / "one_seed.py", tree / "benchmarks")
            sides = {f"ref {ref}": tree, f"this tree ({here}{dirty})": ROOT}
            rates = {name: [] for name in sides}
            for r in range(args.rounds):
                for name, path in sides.items():
                    rates[name].append(one_seed_rate(path, args))
                    print(f"round {r + 1}: {name:<40} {rates[name][-1]:8,.0f} env-steps/s",
                          flush=True)
        finally:
            _git("worktree", "remove", "--force", str(tree))
    medians = {name: statistics.median(v) for name, v in rates.items()}
    print()
    for name, m in medians.items():
        print(f"median {name:<40} {m:8,.0f} env-steps/s")
    old, new = medians.values()
    print(f"this tree / ref: {new / old:.3f}x (one seed, {args.rounds} processes per side, "
          f"each the median of {args.repeats} runs of {args.updates} updates)")


if __name__ == "__main__":
    main()
