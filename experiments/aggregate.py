"""The aggregate across scenarios (issue 13), in the manner of rliable (Agarwal et al. 2021):
for IRAT against each baseline, the probability of improvement, and per method the
interquartile mean (IQM) of the normalised final team return, each with a stratified
bootstrap 95% interval.

* Final team return of a run: its mean team return (pi_T) over the evaluations of the last
  tenth of the run, as in the tables.
* Normalised per scenario by min-max over every run of every method in that scenario, so
  that each scenario weighs the same; 0 is the worst run there, 1 the best.
* IQM: the mean of the middle 50% of the normalised runs pooled over scenarios, each
  scenario weighing the same: a run of a scenario with n runs weighs 1/n of that scenario's
  share, so that a panel with 8 seeds counts as much as one with 4. With the same number of
  runs in every scenario, and a multiple of 4 runs in all, this is
  ``scipy.stats.trim_mean(x, 0.25)`` of the pooled runs, as rliable computes it; where the
  counts differ, the runs that straddle a quartile count in part.
* Probability of improvement ``P(X > Y)``: per scenario the fraction of (IRAT run, baseline
  run) pairs where IRAT's final return is higher, ties counting half, averaged over the
  scenarios.
* Stratified bootstrap: ``scipy.stats.bootstrap`` resamples the runs of every (scenario,
  method) with replacement, independently of each other (``paired=False``), 2,000 times,
  percentile intervals, a fixed seed.

rliable itself is not used: its ``arch`` dependency does not import with pandas 3.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from experiments import runfolder, stats

REPS = 2000


def final_returns(cmp_dir: Path) -> dict[str, np.ndarray]:
    """``{method: [seeds]}``: each run's mean team return over the last tenth."""
    return {run_dir.name: final_return(run_dir)
            for run_dir in sorted(p for p in cmp_dir.iterdir() if runfolder.is_complete(p))}


def final_return(run_dir: Path) -> np.ndarray:
    """Each seed's mean team return (pi_T) over the evaluations of the last tenth."""
    x, ev = runfolder.read_curves(run_dir, ("eval/team_return",))
    return ev["eval/team_return"][:, stats.last_tenth(x)].mean(1)


def normalise(scores: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Min-max over every run of every method of one scenario."""
    allv = np.concatenate(list(scores.values()))
    lo, hi = allv.min(), allv.max()
    span = hi - lo if hi > lo else 1.0
    return {m: (v - lo) / span for m, v in scores.items()}


def iqm(tasks) -> float:
    """Interquartile mean of ``tasks`` (one array of runs per scenario, or one array for one
    scenario), each scenario weighing the same. The weights are integers (4 * lcm of the run
    counts / a run's scenario count), so the quartiles fall on exact boundaries."""
    from math import lcm

    tasks = [np.asarray(tasks, np.float64)] if np.ndim(tasks[0]) == 0 else [
        np.asarray(t, np.float64) for t in tasks]
    common = lcm(*(len(t) for t in tasks))
    values = np.concatenate(tasks)
    weights = np.concatenate([np.full(len(t), 4 * common // len(t)) for t in tasks])
    order = np.argsort(values, kind="stable")
    values, weights = values[order], weights[order]
    upper = np.cumsum(weights)
    quarter = len(tasks) * common  # a quarter of the total weight, 4 * len(tasks) * common
    inside = np.clip(np.minimum(upper, 3 * quarter) - np.maximum(upper - weights, quarter),
                     0, None)
    return float(inside @ values / (2 * quarter))


def probability_of_improvement(xs: list, ys: list) -> float:
    """``P(X > Y)`` averaged over scenarios: ``xs[t]``, ``ys[t]`` are scenario t's runs."""
    per_task = []
    for x, y in zip(xs, ys, strict=True):
        x, y = np.asarray(x)[:, None], np.asarray(y)[None, :]
        per_task.append(np.mean((x > y) + 0.5 * (x == y)))
    return float(np.mean(per_task))


def _interval(samples: list, statistic, confidence=0.95):
    """Stratified bootstrap interval; NaN when a group has fewer than 2 runs."""
    from scipy.stats import bootstrap

    if min(len(x) for x in samples) < 2:
        return float("nan"), float("nan")
    res = bootstrap(tuple(np.asarray(s, np.float64) for s in samples), statistic,
                    paired=False, vectorized=False, n_resamples=REPS,
                    confidence_level=confidence, method="percentile",
                    rng=np.random.default_rng(0))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def iqm_interval(tasks: list) -> tuple[float, float, float]:
    """IQM of the runs pooled over ``tasks`` (one array per scenario, each weighing the
    same), and its stratified bootstrap interval."""
    point = iqm(tasks)
    low, high = _interval(tasks, lambda *t: iqm(list(t)))
    return point, low, high


def poi_interval(xs: list, ys: list) -> tuple[float, float, float]:
    t = len(xs)
    point = probability_of_improvement(xs, ys)
    low, high = _interval(list(xs) + list(ys),
                          lambda *s: probability_of_improvement(s[:t], s[t:]))
    return point, low, high


def groups(folders, reference: str = "irat") -> dict[float, dict[Path, list[str]]]:
    """``{budget: {comparison folder: [methods]}}``: the comparison folders of ``folders``
    (one result folder, or several) that hold ``reference`` and another baseline finished
    at one budget, grouped by that budget. A budget is a fraction of the scenario's own
    budget in the paper (:func:`budget`), so that 2M steps of an MPE scenario and 6M of
    Multiwalker both count as the paper's. Ablation folders are left out. A scenario (and
    action) counts once per budget: where several folders hold it (seeds 0-3, seeds 4-7 and
    the 8 pooled), the one whose ``reference`` run has the most seeds, the first of those."""
    from irat_jax.config import BASELINES

    found, best = {}, {}
    folders = [Path(folders)] if isinstance(folders, (str, Path)) else list(map(Path, folders))
    for cmp_dir in runfolder.comparisons(folders):
        runs = [p for p in cmp_dir.iterdir() if p.name in BASELINES and runfolder.is_complete(p)]
        if reference not in {p.name for p in runs}:
            continue
        b = budget(cmp_dir / reference)
        same = [p.name for p in runs if budget(p) == b]
        if len(same) < 2:
            continue
        record = runfolder.read_record(cmp_dir / reference)
        task = (b, record["config"]["scenario"], record["config"].get("action"))
        n_seeds = len(record.get("seeds", ()))
        if task in best and best[task][1] >= n_seeds:
            continue
        if task in best:
            del found[b][best[task][0]]
        best[task] = (cmp_dir, n_seeds)
        found.setdefault(b, {})[cmp_dir] = same
    return found


def collect(folders, reference: str = "irat", at: float | None = None):
    """One budget group of :func:`groups` (``at``, default the one with the most
    scenarios): ``(scenarios, {method: [normalised final returns per scenario]}, budget)``
    for the baselines that every one of its scenarios has, normalised over those methods
    only. Runs of another budget are left out, never mixed in."""
    from irat_jax.config import BASELINES

    found = groups(folders, reference)
    if not found:
        return [], {}, None
    b = max(found, key=lambda k: len(found[k])) if at is None else at
    dirs = found[b]
    methods = [m for m in BASELINES if all(m in ms for ms in dirs.values())]
    tasks = {}
    names = [d.name for d in dirs]
    for d in dirs:  # a scenario's name, or its folder's too where two folders share it
        scores = final_returns(d)
        name = d.name if names.count(d.name) == 1 else f"{d.parent.name}/{d.name}"
        tasks[name] = normalise({m: scores[m] for m in methods})
    return list(tasks), {m: [tasks[s][m] for s in tasks] for m in methods}, b


def budget(run_dir: Path) -> float:
    """The env steps a run trained, as a fraction of its scenario's budget in the paper
    (the preset's ``total_steps``), rounded to 3 digits: 1.0 is the paper's budget."""
    from irat_jax.config import preset

    saved = runfolder.read_record(run_dir)["config"]
    steps = runfolder.read_curves(run_dir, ())[0][-1]
    paper = preset(saved["scenario"], saved.get("action")).total_steps
    return round(float(steps) / paper, 3)


def describe(b: float) -> str:
    """``budget``'s fraction in words, for the aggregate's heading."""
    return "the paper's budget" if b == 1.0 else f"{b:.3g} of the paper's budget"


def shown_budgets(folders, reference: str = "irat") -> list:
    """The budget groups an aggregate is given for: each with two or more scenarios, or
    the largest, where none has two (none where no folder has IRAT and a baseline)."""
    found = groups(folders, reference)
    several = [b for b in sorted(found) if len(found[b]) > 1]
    return several or ([max(found, key=lambda k: len(found[k]))] if found else [])


def figure_name(b: float) -> str:
    """The aggregate figure's file name at budget ``b`` (the paper's: ``aggregate.png``)."""
    return "aggregate.png" if b == 1.0 else f"aggregate-{b:g}.png"


def table(folders, reference: str = "irat") -> str | None:
    """The aggregate of every budget group with two or more scenarios (or of the largest
    group, where none has two), as markdown; None if ``folders`` hold no comparison with
    IRAT and another baseline."""
    tables = [_table(folders, reference, b) for b in shown_budgets(folders, reference)]
    tables = [t for t in tables if t]
    return "\n".join(tables) if tables else None


def _table(folders, reference: str, at: float | None) -> str | None:
    scenarios, by_method, b = collect(folders, reference, at)
    if not by_method or len(by_method) < 2:
        return None
    lines = [f"## Aggregate over {len(scenarios)} scenario(s) at {describe(b)} each: "
             f"{', '.join(scenarios)}",
             "",
             f"Normalised final team return (min-max per scenario over every run), "
             f"stratified bootstrap 95% intervals, {REPS:,} resamples.",
             "",
             f"| method | IQM | P({reference} > method) |", "|---|---|---|"]
    for m, tasks in by_method.items():
        q, lo, hi = iqm_interval(tasks)
        cell = "-"
        if m != reference:
            p, plo, phi = poi_interval(by_method[reference], tasks)
            cell = f"{p:.2f} [{plo:.2f}, {phi:.2f}]"
        lines.append(f"| {m} | {q:.2f} [{lo:.2f}, {hi:.2f}] | {cell} |")
    return "\n".join(lines) + "\n"


def figure(folders, path: Path, reference: str = "irat", at: float | None = None) -> bool:
    """IQM per method and P(reference > baseline), with their intervals, as one figure, for
    the budget group ``at`` (default: the one with the most scenarios)."""
    scenarios, by_method, budget_ = collect(folders, reference, at)
    if len(by_method) < 2:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(by_method)
    iq = [iqm_interval(by_method[m]) for m in methods]
    others = [m for m in methods if m != reference]
    pi = [poi_interval(by_method[reference], by_method[m]) for m in others]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 0.45 * len(methods) + 1.8))
    for ax, names, vals, xlabel in ((a, methods, iq, "IQM of normalised final team return"),
                                    (b, others, pi, f"P({reference} > baseline)")):
        y = np.arange(len(names))
        pts = np.array([v[0] for v in vals])
        err = np.array([[v[0] - v[1] for v in vals], [v[2] - v[0] for v in vals]])
        ax.errorbar(pts, y, xerr=err, fmt="o", capsize=3)
        ax.set_yticks(y, names)
        ax.set_xlabel(xlabel)
        ax.set_xlim(-0.05, 1.05)
    b.axvline(0.5, color="grey", lw=0.8, ls="--")
    a.invert_yaxis()
    b.invert_yaxis()
    title = f"{len(scenarios)} scenario(s) at {describe(budget_)} each: {', '.join(scenarios)}"
    fig.suptitle(textwrap.fill(title, 110) + "\nstratified bootstrap 95% intervals",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True
