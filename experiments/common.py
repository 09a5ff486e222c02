"""What ``run``, ``compare`` and ``render`` share: config from the command line, the host loop
over compiled evaluation blocks, result files, checkpoints and the progress bar.

A run is ``S`` seeds in one ``vmap``-ed program. The host drives it one evaluation block at a
time (``eval_every`` updates and an evaluation, one compiled call), which is where the
progress bar, the result files, the checkpoints and the non-finite check happen; nothing
leaves the device inside a block. Checkpoints hold the whole batched trainer state, so a
resumed run continues with exactly the numbers an uninterrupted one would have produced.
"""

from __future__ import annotations

import csv
import functools
import io
import json
import math
import os
import shutil
import sys
import time
from dataclasses import asdict
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import envs
from irat_jax import config as cfg
from irat_jax import make_train
from irat_jax.config import CONFIG_FIELDS, METHODS, TrainConfig, preset
from irat_jax.parallel import over_runs, usable_devices

DEFAULT_STEPS = 50_000  # a small default budget; the paper's runs are 2M-10M steps


class UsageError(ValueError):
    """Bad input: printed as one line, exit status 2, nothing written."""


class NonFiniteError(RuntimeError):
    """A loss or parameter became NaN/inf."""


# ----------------------------------------------------------------------------- config
def parse_value(field: str, text: str):
    """Convert ``text`` to the type of ``TrainConfig.field``."""
    if field not in CONFIG_FIELDS:
        raise UsageError(f"unknown config field {field!r}; valid fields: "
                         f"{', '.join(CONFIG_FIELDS)}")
    default = getattr(TrainConfig(), field)
    try:
        if isinstance(default, bool):
            if text.lower() in ("1", "true", "yes", "on"):
                return True
            if text.lower() in ("0", "false", "no", "off"):
                return False
            raise ValueError(text)
        if isinstance(default, int):
            return int(float(text)) if float(text).is_integer() else int(text)
        if isinstance(default, float):
            return float(text)
        if isinstance(default, tuple):
            return tuple(json.loads(text))
        return text
    except ValueError:
        raise UsageError(f"{field}={text!r} is not a valid {type(default).__name__}") from None


def parse_sets(items) -> dict:
    out = {}
    for item in items or []:
        if "=" not in item:
            raise UsageError(f"--set expects FIELD=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        out[k.strip()] = parse_value(k.strip(), v.strip())
    return out


def build_config(scenario, method, action, steps, eval_every=None, variant="paper",
                 sets=None) -> TrainConfig:
    if scenario not in envs.REGISTRY:
        raise UsageError(f"unknown scenario {scenario!r}; valid scenarios: "
                         f"{', '.join(envs.names())}")
    if method not in METHODS:
        raise UsageError(f"unknown method {method!r}; valid methods: {', '.join(METHODS)}")
    if steps is not None and steps <= 0:
        raise UsageError(f"--steps must be positive, got {steps}")
    overrides = dict(sets or {})
    for name, flag in (("scenario", "--scenario"), ("action", "--action"),
                       ("method", "--method")):
        if name in overrides:
            raise UsageError(f"--set {name}=...: choose the {name} with {flag}, not --set")
    if steps is not None:
        overrides["total_steps"] = steps
    if eval_every is not None:
        if eval_every <= 0:
            raise UsageError(f"--eval-every must be positive, got {eval_every}")
        overrides["eval_every"] = eval_every
    elif steps is not None and "eval_every" not in overrides:
        overrides.update(_fit_eval_interval(scenario, method, action, variant, overrides))
    try:
        return preset(scenario, action, method, variant=variant, **overrides)
    except ValueError as e:
        raise UsageError(str(e)) from None


def _fit_eval_interval(scenario, method, action, variant, overrides) -> dict:
    """``{"eval_every": n}`` when ``--steps`` is shorter than one of the preset's evaluation
    intervals (football's is 488 updates): five evaluations over the run instead, said on
    stderr. Empty otherwise, or when the config is invalid anyway (its own error follows)."""
    try:
        base = preset(scenario, action, method, variant=variant,
                      **{k: v for k, v in overrides.items() if k != "total_steps"})
    except ValueError:
        return {}
    updates = overrides["total_steps"] // base.steps_per_update
    if updates >= base.eval_every or updates < 1:
        return {}
    every = max(1, updates // 5)
    print(f"note: --steps {overrides['total_steps']:,} is shorter than the preset's evaluation "
          f"interval ({base.eval_every} updates); evaluating every {every} updates",
          file=sys.stderr)
    return {"eval_every": every}


def check_seeds(seeds: int, checkpoint_every: int = 0):
    if seeds <= 0:
        raise UsageError(f"--seeds must be a positive integer, got {seeds}")
    if checkpoint_every < 0:
        raise UsageError(f"--checkpoint-every must be 0 (no checkpoints) or a positive number "
                         f"of evaluations, got {checkpoint_every}")


def load_run_config(out: Path) -> tuple[TrainConfig, list[int]]:
    """The config and seeds a run folder's ``config.json`` recorded."""
    saved = json.loads((Path(out) / "config.json").read_text())
    fields = dict(saved["config"])
    fields["env_overrides"] = tuple(tuple(x) for x in fields.get("env_overrides", ()))
    return TrainConfig(**fields), list(saved["seeds"])


def versions() -> dict:
    import flax
    import optax

    try:
        from importlib.metadata import version

        project = version("irat-jax")
    except Exception:  # noqa: BLE001 - not installed as a distribution
        project = "unknown"
    return {"jax": jax.__version__, "jaxlib": jax.lib.__version__ if hasattr(jax, "lib") else "",
            "flax": flax.__version__, "optax": optax.__version__, "irat_jax": project,
            "commit": source_commit(),
            "python": sys.version.split()[0], "backend": jax.default_backend()}


def source_commit() -> str:
    """The git commit of the code that runs (``+dirty`` if its tracked files differ from it),
    or ``"unknown"`` outside a git checkout."""
    import subprocess

    root = Path(__file__).resolve().parents[1]
    try:
        run = lambda *a: subprocess.run(["git", *a], cwd=root, capture_output=True, text=True,
                                        timeout=10, check=True).stdout.strip()
        commit = run("rev-parse", "HEAD")
        dirty = run("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return commit + ("+dirty" if dirty else "")


# ----------------------------------------------------------------------------- files
def atomic_write(path: Path, text: str):
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def prepare_out(out: Path, overwrite: bool):
    if out.exists() and any(out.iterdir()):
        if not overwrite:
            raise UsageError(f"output folder {str(out)!r} already holds files; pass --overwrite "
                             f"to replace it or --resume {out} to continue it")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)


def _t95(n: int) -> float:
    """Two-sided 95% Student-t quantile for ``n - 1`` degrees of freedom."""
    table = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306,
             9: 2.262, 10: 2.228, 15: 2.131, 20: 2.086, 30: 2.042}
    df = n - 1
    if df in table:
        return table[df]
    below = [k for k in table if k <= df]
    return table[max(below)] if df < 30 else 1.96


def mean_ci(x) -> tuple[float, float]:
    """Mean and half-width of the 95% confidence interval across seeds."""
    x = np.asarray(x, np.float64)
    if x.size < 2:
        return float(x.mean()), float("nan")
    return float(x.mean()), float(_t95(x.size) * x.std(ddof=1) / math.sqrt(x.size))


EVAL_COLUMNS = ("eval/team_return", "eval/team_return_individual_policy",
                "eval/exp_individual_reward", "eval/exp_individual_reward_individual_policy")


def metric_rows(config: TrainConfig, seeds: list[int], evals: dict, train: dict) -> list[dict]:
    """One row per seed per evaluation. ``evals`` leaves ``[S, n_evals_done + 1]``; ``train``
    leaves ``[S, n_updates_done]``; the train columns are means over the block before each
    evaluation (empty for the evaluation before training)."""
    n_eval = next(iter(evals.values())).shape[1]
    rows = []
    for s, seed in enumerate(seeds):
        for e in range(n_eval):
            row = {"seed": seed, "eval": e, "update": e * config.eval_every,
                   "env_steps": e * config.eval_every * config.steps_per_update}
            for k, v in evals.items():
                row[k] = float(v[s, e])
            for k, v in train.items():
                if e == 0:
                    row[k] = ""
                else:
                    block = v[s, (e - 1) * config.eval_every: e * config.eval_every]
                    row[k] = float(np.mean(block))
            rows.append(row)
    return rows


def write_csv(path: Path, rows: list[dict]):
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(path, buf.getvalue())


def read_curves(run_dir: Path, columns=("eval/team_return", "eval/exp_individual_reward")):
    """A run folder's evaluations from its ``metrics.csv``: ``(env_steps [E], {column:
    [S, E]})`` with one row per seed, in seed order."""
    rows = list(csv.DictReader((Path(run_dir) / "metrics.csv").open()))
    seeds = sorted({int(r["seed"]) for r in rows})
    by_seed = {s: [r for r in rows if int(r["seed"]) == s] for s in seeds}
    n_e = {len(v) for v in by_seed.values()}
    if len(n_e) != 1:
        raise ValueError(f"{run_dir}/metrics.csv: seeds have different numbers of evaluations "
                         f"{sorted(n_e)}")
    first = by_seed[seeds[0]]
    x = np.array([float(r["env_steps"]) for r in first])
    return x, {k: np.array([[float(r[k]) for r in by_seed[s]] for s in seeds])
               for k in columns}


def summarise(config, seeds, evals, wall_s, steps_done, status) -> dict:
    out = {"status": status, "seeds": seeds, "n_seeds": len(seeds), "wall_time_s": wall_s,
           "env_steps_per_seed": steps_done,
           "env_steps_per_s": steps_done * len(seeds) / wall_s if wall_s > 0 else None,
           "metrics": {}}
    for k in EVAL_COLUMNS:
        v = np.asarray(evals[k])
        final_m, final_ci = mean_ci(v[:, -1])
        best = v.max(axis=1)
        best_m, best_ci = mean_ci(best)
        out["metrics"][k] = {"final_mean": final_m, "final_ci95": final_ci,
                             "best_mean": best_m, "best_ci95": best_ci,
                             "final_per_seed": v[:, -1].tolist()}
    return out


def trailing_mean(y, k: int):
    """Each seed's curve ``y [S, E]`` averaged over its last ``k`` evaluations (fewer at the
    start, where there are fewer): a causal moving mean, so no point sees later ones."""
    y = np.asarray(y, np.float64)
    if k <= 1:
        return y
    c = np.cumsum(y, axis=1)
    lagged = np.concatenate([np.zeros((y.shape[0], k)), c[:, :-k]], axis=1)[:, : y.shape[1]]
    return (c - lagged) / np.minimum(np.arange(1, y.shape[1] + 1), k)


BAND_MIN_SEEDS = 5  # fewer seeds are drawn one by one: no interval from 2-4 is worth a band


def bootstrap_band(y, confidence: float = 0.95):
    """Percentile-bootstrap interval of the mean across seeds at every x (``y [S, X]``): it
    stays within the range of the data, unlike a t-interval from few seeds. Fixed resampling
    seed, so a figure re-draws identically."""
    from scipy.stats import bootstrap

    res = bootstrap((np.asarray(y, np.float64),), np.mean, axis=0, n_resamples=2000,
                    confidence_level=confidence, method="percentile",
                    rng=np.random.default_rng(0))
    return res.confidence_interval.low, res.confidence_interval.high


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


# ----------------------------------------------------------------------------- checkpoints
def _to_saveable(state):
    return state.replace(key=jax.random.key_data(state.key))


def _from_saved(state):
    return state.replace(key=jax.random.wrap_key_data(state.key))


def save_checkpoint(out: Path, state, evals, train, block: int):
    """Orbax checkpoint of the batched state and the metrics so far (orbax writes to a
    temporary folder and renames it when complete); the previous one is removed after."""
    import orbax.checkpoint as ocp

    ckpt_dir = out / "checkpoints"
    ckpt_dir.mkdir(exist_ok=True)
    target = ckpt_dir / f"block_{block:06d}"
    ck = ocp.StandardCheckpointer()
    ck.save(target.resolve(), {"state": _to_saveable(state), "evals": evals, "train": train,
                               "block": np.asarray(block, np.int64)}, force=True)
    ck.wait_until_finished()
    for old in ckpt_dir.glob("block_*"):
        if old != target and old.is_dir():
            shutil.rmtree(old, ignore_errors=True)


def latest_checkpoint(out: Path) -> Path | None:
    found = sorted((out / "checkpoints").glob("block_*")) if (out / "checkpoints").exists() else []
    found = [p for p in found if p.is_dir() and not p.name.endswith(".tmp")]
    return found[-1] if found else None


def load_checkpoint(path: Path, template_state, evals_t, train_t):
    import orbax.checkpoint as ocp

    abstract = jax.tree.map(
        ocp.utils.to_shape_dtype_struct,
        {"state": _to_saveable(template_state), "evals": evals_t, "train": train_t,
         "block": np.zeros((), np.int64)},
    )
    try:
        restored = ocp.StandardCheckpointer().restore(path.resolve(), abstract)
    except Exception as e:  # orbax raises many kinds; the user needs the folder, not the trace
        raise UsageError(f"checkpoint {str(path)!r} cannot be read ({type(e).__name__}); it "
                         f"is the only one kept, so the run cannot resume: start it again "
                         f"with --overwrite") from None
    return _from_saved(restored["state"]), restored["evals"], restored["train"], \
        int(restored["block"])


# ----------------------------------------------------------------------------- progress
class Progress:
    """A one-line progress bar on stderr, only when it is a terminal and not quiet."""

    def __init__(self, total_updates: int, steps_per_update: int, n_seeds: int, quiet: bool):
        self.total, self.spu, self.n = total_updates, steps_per_update, n_seeds
        self.on = (not quiet) and sys.stderr.isatty()
        self.t0 = time.perf_counter()

    def update(self, done: int, team_return: float, start_done: int = 0):
        if not self.on:
            return
        el = time.perf_counter() - self.t0
        rate = (done - start_done) * self.spu * self.n / el if el > 0 else 0.0
        left = (self.total - done) * (el / max(done - start_done, 1))
        width = 24
        fill = int(width * done / max(self.total, 1))
        sys.stderr.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {done}/{self.total} updates "
                         f"| {rate:,.0f} env-steps/s | team return {team_return:.3g} "
                         f"| {left:,.0f}s left ")
        sys.stderr.flush()

    def close(self):
        if self.on:
            sys.stderr.write("\n")


# ----------------------------------------------------------------------------- the run
def run(config: TrainConfig, n_seeds: int, base_seed: int, out: Path, *, resume=False,
        quiet=False, checkpoint_every=1, label=None, echo=print, env=None,
        max_blocks=None) -> dict:
    """Train ``n_seeds`` seeds in one program and write the run folder. Returns the summary.

    Seeds are ``base_seed, base_seed + 1, ...``; seed ``s`` uses ``jax.random.key(s)``.
    ``max_blocks`` stops after that many evaluation blocks of this call (as an interruption
    would; used by the resume test). ``env`` replaces the registered scenario.
    """
    label = label or config.method
    return run_group({label: config}, n_seeds, base_seed, {label: Path(out)}, resume=resume,
                     quiet=quiet, checkpoint_every=checkpoint_every, echo=echo, env=env,
                     max_blocks=max_blocks)[label]


def run_group(configs: dict, n_seeds: int, base_seed: int, outs: dict, *, resume=False,
              quiet=False, checkpoint_every=1, echo=print, env=None,
              max_blocks=None) -> dict:
    """Several runs that share one compiled program (``TrainConfig.program_key``: IRAT and
    its ablations, or IR/TR/RS/Transfer), ``n_seeds`` seeds each, trained side by side in one
    vmapped program; each writes its own run folder ``outs[label]``, exactly as :func:`run`
    would. Returns ``{label: summary}``. Resuming is for a single run only."""
    labels = list(configs)
    first = configs[labels[0]]
    for name in labels[1:]:
        if configs[name].program_key() != first.program_key():
            raise UsageError(f"run {name!r} does not share a program with {labels[0]!r}; "
                             f"only methods of one family can run together: irat and its "
                             f"ablations, or ir, tr, rs and transfer")
    if resume and len(labels) > 1:
        raise UsageError("resuming is supported for one run at a time")
    outs = {name: Path(outs[name]) for name in labels}
    S, n_runs = n_seeds, len(labels) * n_seeds
    seeds = [base_seed + i for i in range(n_seeds)]
    rows_of = {name: slice(i * S, (i + 1) * S) for i, name in enumerate(labels)}
    keys = jnp.stack([jax.random.key(s) for _ in labels for s in seeds])
    hyper = jax.tree.map(lambda *x: np.asarray(x, np.float32),
                         *(configs[name].hyper() for name in labels for _ in seeds))
    t_compile = time.perf_counter()
    devices, sharding, init, block_fn, block = _program(first.program_key(), n_runs, env)
    hyper = jax.device_put(hyper, sharding)
    state, eval0 = init(jax.device_put(keys, sharding), hyper)
    echo(f"compiled in {time.perf_counter() - t_compile:.1f}s; {n_runs} run(s) on "
         f"{len(devices)} {jax.default_backend()} device(s)")
    evals = {k: np.asarray(v)[:, None] for k, v in eval0.items()}
    train = None
    start_block = 0

    if resume:
        out = outs[labels[0]]
        ckpt = latest_checkpoint(out)
        if ckpt is None:
            raise UsageError(f"--resume {str(out)!r}: no checkpoint found in {out}/checkpoints")
        # templates of the shapes saved at that block
        n_done = int(ckpt.name.split("_")[1])
        t_shape = jax.eval_shape(block_fn, state, hyper)[1][0]
        evals_t = {k: np.zeros((n_seeds, n_done + 1), np.float32) for k in evals}
        train_t = {k: np.zeros((n_seeds, n_done * first.eval_every), np.float32)
                   for k in t_shape}
        state, evals, train, start_block = load_checkpoint(ckpt, state, evals_t, train_t)
        state = jax.device_put(state, sharding)
        evals = {k: np.asarray(v) for k, v in evals.items()}
        train = {k: np.asarray(v) for k, v in train.items()}
        echo(f"resuming {out} from evaluation block {start_block}/{first.n_evals}")
    else:
        for name in labels:
            atomic_write(outs[name] / "config.json", json.dumps(
                {"config": asdict(configs[name]), "seeds": seeds, "label": name,
                 "devices": [str(d) for d in devices], "versions": versions()},
                indent=2, default=str))

    part = lambda tree, name: jax.tree.map(lambda x: x[rows_of[name]], tree)
    progress = Progress(first.n_updates, first.steps_per_update, n_runs, quiet)
    t0 = time.perf_counter()
    status = "complete"
    failed = None  # the run whose non-finite value stopped the program
    try:
        for b in range(start_block, first.n_evals):
            if max_blocks is not None and b - start_block >= max_blocks:
                status = "interrupted"
                break
            new_state, (tm, em) = block(state, hyper)
            tm = {k: np.asarray(v)[:, 0] for k, v in tm.items()}  # [R, eval_every]
            em = {k: np.asarray(v) for k, v in em.items()}  # [R, 1]
            bad = _first_non_finite(tm, new_state)
            if bad is not None:
                r, u = bad
                failed = labels[r // S]
                raise NonFiniteError(
                    f"non-finite loss or parameter in {labels[r // S]!r} seed {seeds[r % S]} "
                    f"at update {b * first.eval_every + u}; kept the metrics and the last good "
                    f"checkpoint up to update {b * first.eval_every}")
            state = new_state
            train = tm if train is None else {k: np.concatenate([train[k], tm[k]], 1)
                                              for k in tm}
            evals = {k: np.concatenate([evals[k], em[k]], 1) for k in evals}
            save = checkpoint_every and ((b + 1) % checkpoint_every == 0
                                         or b + 1 == first.n_evals)
            for name in labels:
                write_csv(outs[name] / "metrics.csv", metric_rows(
                    configs[name], seeds, part(evals, name), part(train, name)))
                if save:
                    save_checkpoint(outs[name], part(state, name), part(evals, name),
                                    part(train, name), b + 1)
            progress.update((b + 1) * first.eval_every,
                            float(np.mean(em["eval/team_return"][:, -1])),
                            start_block * first.eval_every)
    except NonFiniteError:
        status = "non-finite"
        raise
    except KeyboardInterrupt:
        status = "interrupted"
        raise
    finally:
        progress.close()
        wall = time.perf_counter() - t0
        steps_done = (evals["eval/team_return"].shape[1] - 1) * first.eval_every \
            * first.steps_per_update
        summaries = {}
        for name in labels:
            ev, out = part(evals, name), outs[name]
            own = status if failed in (None, name) else f"stopped: {failed} non-finite"
            summaries[name] = summarise(configs[name], seeds, ev, wall, steps_done, own)
            if len(labels) > 1:  # the program's speed is shared by all its runs
                summaries[name]["runs_in_program"] = len(labels)
            atomic_write(out / "summary.json", json.dumps(summaries[name], indent=2))
            if train is not None or start_block == 0:
                plot_curves(out / "curves.png", {name: (
                    np.arange(ev["eval/team_return"].shape[1]) * first.eval_every
                    * first.steps_per_update, ev["eval/team_return"],
                    ev["eval/exp_individual_reward"])},
                    f"{first.scenario} ({first.action})")
    return summaries


@functools.lru_cache(maxsize=8)
def _program(config: TrainConfig, n_runs: int, env=None):
    """The compiled programs of ``n_runs`` runs of ``config``'s program (the traced
    :class:`Hyper` is an input, one row per run; ``config`` is a program key, whose own
    scalars are blanked, so its trainer is not handed out), cached per (config, runs, env)
    within the process, so a resumed or repeated run in the same process (notebooks, tests)
    does not recompile."""
    trainer = make_train(config, env=env)
    # runs sharded over the devices (CPU: one host device per core, see experiments/__init__),
    # looped or vmapped inside each as irat_jax.parallel.resolve_layout picks
    devices = usable_devices(n_runs)
    init, sharding = over_runs(lambda k, h: trainer.initial_eval(trainer.init(k, h)), devices)
    block_fn = jax.vmap(lambda s, h: trainer.run(s, h, 1))  # for shapes only
    block, _ = over_runs(lambda s, h: trainer.run(s, h, 1), devices)
    hyper = jax.tree.map(lambda x: jax.ShapeDtypeStruct((n_runs,), np.float32,
                                                        sharding=sharding), config.hyper())
    keys = jax.ShapeDtypeStruct((n_runs,), jax.random.key(0).dtype, sharding=sharding)
    state = jax.eval_shape(init, keys, hyper)[0]
    block = block.lower(state, hyper).compile()
    return devices, sharding, init, block_fn, block


def _first_non_finite(train_metrics: dict, state):
    """``(seed index, update within the block)`` of the first non-finite value, else None."""
    losses = np.stack([v for k, v in train_metrics.items()
                       if k.startswith(("pi_I/", "pi_T/", "value/", "grad_norm/"))], -1)
    bad_updates = ~np.isfinite(losses).all(-1)  # [S, U]
    params_ok = np.stack([np.isfinite(np.asarray(x)).reshape(x.shape[0], -1).all(-1)
                          for x in jax.tree.leaves(state.params)], -1).all(-1)  # [S]
    for s in range(bad_updates.shape[0]):
        if bad_updates[s].any():
            return s, int(np.argmax(bad_updates[s]))
        if not params_ok[s]:
            return s, bad_updates.shape[1] - 1
    return None


def add_common_args(ap, method_default="irat"):
    ap.add_argument("--scenario", default="attack",
                    help=f"one of: {', '.join(envs.names())} (default: %(default)s)")
    ap.add_argument("--action", default=None,
                    help="continuous or discrete (default: the scenario's first: continuous, "
                         "or discrete for the SMAX maps)")
    ap.add_argument("--steps", type=int, default=DEFAULT_STEPS,
                    help="env steps per seed (default: %(default)s; the paper used 2M-10M)")
    ap.add_argument("--seeds", type=int, default=2,
                    help="seeds, vmapped in one program (default: %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="base seed (default: %(default)s)")
    ap.add_argument("--eval-every", type=int, default=None,
                    help="updates between evaluations (default: the preset's, 25)")
    ap.add_argument("--variant", default="paper", choices=cfg.VARIANTS,
                    help="paper equations, or the reference code's departures "
                         "(default: %(default)s)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override any config field, e.g. --set xi_end=0.3 (repeatable)")
    ap.add_argument("--checkpoint-every", type=int, default=1,
                    help="evaluations between checkpoints, 0 for none (default: %(default)s)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap
