"""The sensitivity table (issue 13): each departure of the authors' code from the paper's
equations, and the short-run budget, switched alone against the paper configuration, on the
same seeds and budget.

    python -m experiments.sensitivity --scenario spread --seeds 4 --out docs/results/sensitivity
    python -m experiments.sensitivity --table docs/results/sensitivity/spread-continuous

Settings (one folder each under ``OUT/<scenario>-<action>/``, one run folder per method):

* ``paper``: the paper's equations (``--variant paper``), the paper's schedule lengths, the
  preset's budget (2M steps for MPE, 6M for Multiwalker) unless ``--steps`` says otherwise;
* ``kl_mean``: the Gaussian KL averaged over action dimensions (departure 1);
* ``sigma_zero_to_xi``: sigma clipped to ``[0, xi]`` (departure 2; the authors used it on
  continuous Attack only, and it is switched here on any scenario to measure it);
* ``popart_reference``: the authors' frozen-head PopArt (departure 3);
* ``short_scaled``: a quarter of the budget with every schedule scaled to it (departure 4,
  the earlier 500k-step page's setting).

Every setting trains through ``experiments.compare --continue``, so a stopped table resumes
and finished settings are kept. The table gives, per setting and method, the mean team
return over the last tenth of the run with its 95% t-interval over seeds, and the change
from ``paper``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from experiments import aggregate, cli, compare, runfolder, stats

# setting -> --set overrides on top of the paper configuration (departure 4 also quarters
# the budget, see main)
SETTINGS: dict[str, tuple[str, ...]] = {
    "paper": (),
    "kl_mean": ("kl_reduction=mean",),
    "sigma_zero_to_xi": ("sigma_clip=zero_to_xi",),
    "popart_reference": ("value_norm=popart_reference",),
    "short_scaled": ("scale_schedules=true",),
}


def is_table(folder: Path) -> bool:
    """A sensitivity table's scenario folder: one folder per setting, each with run folders."""
    return any(runfolder.is_run(run) for s in SETTINGS if (folder / s).is_dir()
               for run in (folder / s).iterdir() if run.is_dir())


def setting_steps(setting: str, steps: int) -> int:
    return steps // 4 if setting == "short_scaled" else steps


def setting_config(scenario, method, action, steps, setting, extra=None):
    """The config one setting trains: the paper configuration with the setting's changes
    (``steps``: the paper setting's budget, None for the preset's)."""
    base = cli.build_config(scenario, method, action, steps, None, "paper", extra)
    return cli.build_config(scenario, method, action, setting_steps(setting, base.total_steps),
                            None, "paper", {**(extra or {}), **cli.parse_sets(SETTINGS[setting])})


def _seeds(run_dir: Path) -> list[int]:
    """The seeds of a run folder, in the order of its curves (metrics.csv's seed column)."""
    import csv

    return sorted({int(r["seed"]) for r in csv.DictReader((run_dir / "metrics.csv").open())})


def table(folder: Path) -> str:
    """The markdown table of one scenario's settings, from the run folders alone. A run
    still in progress (or stopped) is listed with its steps so far, marked unfinished."""
    rows, base = [], {}
    lines = ["| setting | method | env steps | seeds | team return, last tenth | change from "
             "paper |", "|---|---|---|---|---|---|"]
    for setting in SETTINGS:
        cmp_dir = folder / setting
        if not cmp_dir.is_dir():
            continue
        for run_dir in sorted(p for p in cmp_dir.iterdir() if (p / "metrics.csv").exists()):
            x, _ = runfolder.read_curves(run_dir, ())
            v, seeds = aggregate.final_return(run_dir), _seeds(run_dir)
            if setting == "paper":
                base[run_dir.name] = (v, seeds)
            steps = f"{int(x[-1]):,}" + ("" if runfolder.is_complete(run_dir) else " (unfinished)")
            rows.append((setting, run_dir.name, steps, v, seeds))
    for setting, method, steps, v, seeds in rows:
        m, ci = stats.mean_ci(v)
        change = "-"
        if setting != "paper" and method in base:
            b, b_seeds = base[method]
            if seeds == b_seeds:  # the same seeds: a paired difference
                d, dci = stats.mean_ci(v - b)
            else:
                d, dci = float(v.mean() - b.mean()), float("nan")
            change = f"{d:+.2f} ± {dci:.2f}"
        lines.append(f"| {setting} | {method} | {steps} | {len(v)} | {m:.2f} ± {ci:.2f} | "
                     f"{change} |")
    return "\n".join(lines) + "\n"


def figure(folder: Path, smooth: int = 1) -> bool:
    """``curves.png`` in a scenario's table folder: every setting's runs on one figure (a
    curve per setting, or per setting and method where several methods ran), so the table's
    changes can be seen as they built up over the run. False where no setting has a run."""
    from experiments import plots

    runs = [run for setting in SETTINGS for run in sorted((folder / setting).glob("*"))
            if (run / "metrics.csv").exists() and (run / "config.json").exists()]
    if not runs:
        return False
    one_method = len({run.name for run in runs}) == 1
    curves = {}
    for run in runs:
        x, ev = runfolder.read_curves(run)
        label = run.parent.name if one_method else f"{run.parent.name}: {run.name}"
        curves[label] = (x, ev["eval/team_return"], ev["eval/exp_individual_reward"])
    c = json.loads((runs[0] / "config.json").read_text())["config"]
    plots.plot_curves(folder / "curves.png", curves,
                      f"{c['scenario']} ({c['action']}): the sensitivity settings", smooth)
    return True


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.sensitivity", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="spread")
    ap.add_argument("--action", default=None)
    ap.add_argument("--methods", default="irat", help="comma-separated (default: irat)")
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--steps", type=int, default=None,
                    help="env steps of the paper setting (default: the preset's budget)")
    ap.add_argument("--settings", default=",".join(SETTINGS),
                    help=f"which settings (default: all of {', '.join(SETTINGS)})")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="extra config changes for every setting (e.g. a smaller test)")
    ap.add_argument("--out", default="docs/results/sensitivity")
    ap.add_argument("--table", default=None, metavar="DIR",
                    help="print the table of DIR (a scenario folder) and exit")
    args = ap.parse_args(argv)
    if args.table:
        folder = Path(args.table)
        if not folder.is_dir():
            print(f"error: --table {folder}: not a folder", file=sys.stderr)
            return 2
        print(table(folder))
        return 0
    settings = [s.strip() for s in args.settings.split(",") if s.strip()]
    try:
        bad = [s for s in settings if s not in SETTINGS]
        if bad:
            raise cli.UsageError(f"unknown setting(s) {', '.join(map(repr, bad))}; valid "
                                 f"settings: {', '.join(SETTINGS)}")
        cli.check_seeds(args.seeds)
        methods = cli.parse_methods(args.methods)
        extra = cli.parse_sets(args.set)
        steps = args.steps
        for method in methods:  # every run's config is built (and checked) before training
            base = setting_config(args.scenario, method, args.action, steps, "paper", extra)
            for setting in settings:
                setting_config(args.scenario, method, args.action, steps, setting, extra)
    except cli.UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    action = base.action
    steps = base.total_steps if steps is None else steps
    folder = Path(args.out) / f"{args.scenario}-{action}"
    for setting in settings:
        n = setting_steps(setting, steps)
        argv_c = ["--scenario", args.scenario, "--action", action, "--methods",
                  ",".join(methods), "--seeds", str(args.seeds), "--steps", str(n),
                  "--variant", "paper", "--continue", "--quiet", "--out", str(folder / setting)]
        for item in (*args.set, *SETTINGS[setting]):
            argv_c += ["--set", item]
        print(f"== {folder.name} / {setting}: {', '.join(methods)}, {args.seeds} seeds x "
              f"{n:,} steps", flush=True)
        code = compare.main(argv_c)
        if code:
            return code
    print(table(folder))
    return 0


if __name__ == "__main__":
    sys.exit(main())

