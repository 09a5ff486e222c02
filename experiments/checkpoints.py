"""Orbax checkpoints of the whole batched trainer state and the metrics so far, so a resumed
run continues with exactly the numbers an uninterrupted one would have produced."""

from __future__ import annotations

import shutil
from pathlib import Path

import jax
import numpy as np

from experiments.cli import UsageError


def _to_saveable(state):
    return state.replace(key=jax.random.key_data(state.key))


def _from_saved(state):
    return state.replace(key=jax.random.wrap_key_data(state.key))


def save_checkpoint(out: Path, state, evals, train, block: int, wall_time_s: float = 0.0):
    """Orbax checkpoint of the batched state, the metrics so far and the run's wall time up
    to this block, all parts together (orbax writes to a temporary folder and renames it
    when complete); the previous one is removed after."""
    import orbax.checkpoint as ocp

    ckpt_dir = out / "checkpoints"
    ckpt_dir.mkdir(exist_ok=True)
    target = ckpt_dir / f"block_{block:06d}"
    ck = ocp.StandardCheckpointer()
    ck.save(target.resolve(), {"state": _to_saveable(state), "evals": evals, "train": train,
                               "block": np.asarray(block, np.int64),
                               "wall_time_s": np.asarray(wall_time_s, np.float32)}, force=True)
    ck.wait_until_finished()
    for old in ckpt_dir.glob("block_*"):
        if old != target and old.is_dir():
            shutil.rmtree(old, ignore_errors=True)


def latest_checkpoint(out: Path) -> Path | None:
    found = sorted((out / "checkpoints").glob("block_*")) if (out / "checkpoints").exists() else []
    found = [p for p in found if p.is_dir() and not p.name.endswith(".tmp")]
    return found[-1] if found else None


def load_checkpoint(path: Path, template_state, evals_t, train_t):
    """The state, metrics, block and wall time saved at ``path``, in the templates' shapes.
    A metric of the templates that the checkpoint lacks (one the code logs since it was
    written, as SMAX's ``eval/battles``) comes back as NaN for the evaluations before it; a
    checkpoint written before the wall time was saved gives None for it."""
    import orbax.checkpoint as ocp

    ck = ocp.StandardCheckpointer()
    try:
        saved = ck.metadata(path.resolve())
        saved = getattr(saved, "item_metadata", saved)
        keep = {part: {k: v for k, v in tmpl.items() if k in saved[part]}
                for part, tmpl in (("evals", evals_t), ("train", train_t))}
        scalars = {"block": np.zeros((), np.int64)}
        if "wall_time_s" in saved:
            scalars["wall_time_s"] = np.zeros((), np.float32)
        abstract = jax.tree.map(
            ocp.utils.to_shape_dtype_struct,
            {"state": _to_saveable(template_state), **keep, **scalars},
        )
        restored = ck.restore(path.resolve(), abstract)
    except Exception as e:  # orbax raises many kinds; the user needs the folder, not the trace
        raise UsageError(f"checkpoint {str(path)!r} cannot be read ({type(e).__name__}); it "
                         f"is the only one kept, so the run cannot resume: start it again "
                         f"with --overwrite") from None
    evals, train = ({k: restored[part][k] if k in restored[part]
                     else np.full(np.shape(v), np.nan, np.float32) for k, v in tmpl.items()}
                    for part, tmpl in (("evals", evals_t), ("train", train_t)))
    wall = float(restored["wall_time_s"]) if "wall_time_s" in restored else None
    return _from_saved(restored["state"]), evals, train, int(restored["block"]), wall
