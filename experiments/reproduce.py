"""The paper's MPE comparisons in one command, and the figures re-drawn from result folders.

    python -m experiments.reproduce --budget cpu  --out docs/results     # what fits a 2-core CPU
    python -m experiments.reproduce --budget paper --out runs/paper      # 2M steps (a GPU)
    python -m experiments.reproduce --figures docs/results               # re-draw, no training

``--figures`` also draws the two panels of figure 3 (``curves-clip-terms.png``,
``curves-kl-terms.png``) wherever a folder holds all the ablations.

For each scenario it runs ``experiments.compare`` on the baselines (figure 2), and on
Predator-Prey also the ablations (figure 3), writing ``OUT/<scenario>-<action>[-ablations]/``
with one run folder per method (``metrics.csv``, ``summary.json``, ``curves.png``), a combined
``curves.png`` and ``summary.md``. Every method uses the paper's preset for the scenario; with
``--budget cpu`` the schedules are scaled to the shorter run (``scale_schedules``), with
``--budget paper`` they keep the paper's lengths. On a GPU the methods that share a program
(irat and its ablations; ir, tr, rs, transfer) train side by side in one (``--fuse``).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import jax
import numpy as np

from experiments import common, compare

BUDGETS = {"paper": 2_000_000, "cpu": 500_000, "smoke": 20_000}
SCENARIOS = ("predator_prey", "spread", "attack")
# The two panels of the paper's figure 3: the clip terms, and the KL terms.
ABLATION_PANELS = {"clip-terms": ("kl", "klicp", "kltcp", "irat"),
                   "kl-terms": ("cp", "iklcp", "tklcp", "irat")}


def jobs(scenarios, actions, ablations=True):
    for action in actions:
        for scenario in scenarios:
            yield f"{scenario}-{action}", scenario, action, "baselines"
        if ablations and "predator_prey" in scenarios:
            yield f"predator_prey-{action}-ablations", "predator_prey", action, "ablations"


def redraw(folder: Path) -> int:
    """Re-draw every comparison figure under ``folder`` from its committed metrics.csv files."""
    n = 0
    for cmp_dir in sorted(p for p in folder.iterdir() if p.is_dir()):
        curves = {}
        for run_dir in sorted(p for p in cmp_dir.iterdir() if (p / "metrics.csv").exists()):
            rows = list(csv.DictReader((run_dir / "metrics.csv").open()))
            seeds = sorted({int(r["seed"]) for r in rows})
            shape = (len(seeds), len(rows) // len(seeds))

            def get(k, rows=rows, shape=shape):
                return np.array([float(r[k]) for r in rows]).reshape(shape)

            x = get("env_steps")[0]
            curves[run_dir.name] = (x, get("eval/team_return"),
                                    get("eval/exp_individual_reward"))
        if curves:
            cfg = json.loads((next(iter(sorted(cmp_dir.glob("*/config.json"))))).read_text())
            c = cfg["config"]
            title = f"{c['scenario']} ({c['action']})"
            common.plot_curves(cmp_dir / "curves.png", curves, title)
            n += 1
            for panel, methods in ABLATION_PANELS.items():
                if all(m in curves for m in methods):
                    common.plot_curves(cmp_dir / f"curves-{panel}.png",
                                       {m: curves[m] for m in methods}, f"{title}: {panel}")
                    n += 1
    print(f"re-drew {n} figure(s) under {folder}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.reproduce", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--budget", default="cpu", choices=BUDGETS,
                    help="env steps per run: paper 2M, cpu 500k, smoke 20k (default: %(default)s)")
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--actions", default="continuous", help="continuous,discrete")
    ap.add_argument("--no-ablations", action="store_true")
    ap.add_argument("--out", default="docs/results")
    ap.add_argument("--overwrite", action="store_true")
    ap.add_argument("--fuse", default="auto", choices=("auto", "yes", "no"),
                    help="train the methods that share a program side by side in one "
                         "(compare --fuse); auto: on a GPU or TPU, not on a CPU, where "
                         "separate 4-seed programs sharded over the cores are faster "
                         "(default: %(default)s)")
    ap.add_argument("--figures", default=None, metavar="DIR",
                    help="only re-draw the figures of the result folders in DIR")
    args = ap.parse_args(argv)
    if args.figures:
        return redraw(Path(args.figures))
    steps = BUDGETS[args.budget]
    fuse = args.fuse == "yes" or (args.fuse == "auto" and jax.default_backend() != "cpu")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    actions = [a.strip() for a in args.actions.split(",") if a.strip()]
    for name, scenario, action, methods in jobs(scenarios, actions, not args.no_ablations):
        argv_c = ["--scenario", scenario, "--action", action, "--methods", methods,
                  "--seeds", str(args.seeds), "--steps", str(steps), "--out", str(out / name),
                  "--checkpoint-every", "0", "--quiet"]
        if args.budget != "paper":
            argv_c += ["--set", "scale_schedules=true"]
        if args.overwrite:
            argv_c.append("--overwrite")
        if fuse:
            argv_c.append("--fuse")
        print(f"== {name}: {methods}, {args.seeds} seeds x {steps:,} steps", flush=True)
        code = compare.main(argv_c)
        if code:
            return code
    return 0


if __name__ == "__main__":
    sys.exit(main())
