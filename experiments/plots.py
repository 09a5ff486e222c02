"""The figures: one panel per metric against env steps, seeds drawn one by one when few,
else a bootstrap band (never an interval that leaves the data's range)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from experiments.stats import BAND_MIN_SEEDS, bootstrap_band, trailing_mean


def plot_curves(path: Path, curves: dict, title: str, smooth: int = 1):
    """The paper's figure-2 layout: team return per episode (top) and exp of the mean
    individual reward per step (bottom) against env steps (see :func:`plot_panels`).
    ``curves``: label -> (env_steps [E], team [S, E], exp_individual [S, E])."""
    plot_panels(path, {k: (x, (team, ind)) for k, (x, team, ind) in curves.items()},
                ("team reward per episode", "exp(mean individual reward per step)"), title,
                smooth)


def plot_panels(path: Path, curves: dict, ylabels: tuple, title: str, smooth: int = 1):
    """One panel per ``ylabels`` entry, stacked, against env steps: the mean across seeds,
    with each seed drawn thin when there are fewer than ``BAND_MIN_SEEDS``, else a bootstrap
    band. ``curves``: label -> (env_steps [E], (y [S, E] per panel)). With ``smooth`` > 1
    each seed's curve is first a trailing mean over that many evaluations, and the title
    says so."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(ylabels)
    fig, axes = plt.subplots(n, 1, figsize=(6, 3.25 * n), sharex=True)
    axes = np.atleast_1d(axes)
    counts = set()
    for label, (x, ys) in curves.items():
        for ax, y in zip(axes, ys, strict=True):
            y = trailing_mean(y, smooth)
            m = y.mean(0)
            (line,) = ax.plot(x, m, label=label)
            n_seeds = y.shape[0]
            counts.add(n_seeds)
            if 1 < n_seeds < BAND_MIN_SEEDS:  # too few for a band: the seeds themselves
                for seed_curve in y:
                    ax.plot(x, seed_curve, color=line.get_color(), lw=0.6, alpha=0.35)
            elif n_seeds >= BAND_MIN_SEEDS:
                low, high = bootstrap_band(y)
                ax.fill_between(x, low, high, color=line.get_color(), alpha=0.2)
    for ax, ylabel in zip(axes, ylabels, strict=True):
        ax.set_ylabel(ylabel)
    axes[-1].set_xlabel("environment steps")
    few, many = min(counts), max(counts)
    seeds = f"{few}" if few == many else f"{few}-{many}"
    lines = [title, f"mean of {seeds} seed(s)"
             + ("; thin lines: each seed" if 1 < few < BAND_MIN_SEEDS else "")
             + ("; band: 95% bootstrap interval" if many >= BAND_MIN_SEEDS else "")]
    if smooth > 1:
        lines.append(f"each seed a trailing mean of {smooth} evaluations")
    axes[0].set_title("\n".join(lines), fontsize=9)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
