"""The XLA option every program of the project runs with, set before JAX starts its backends.

XLA:CPU's tree-reduction rewrite turns each reduction over more than 32 elements into a
reduce-window and a second reduce, and its CPU emitter runs those reduce-windows at about
1 ns an element. In the training pass they are the bias and LayerNorm gradients, about 10% of
an update. The pass is XLA:CPU's (GPU programs run their own, differently named), so turning
it off leaves a GPU program as it was. It changes the order of float sums: metrics differ in
their last bits from a process that keeps the rewrite. ``IRAT_XLA_TREE_REDUCTION=1`` keeps
it, and so does any ``xla_disable_hlo_passes`` already in ``XLA_FLAGS``.

XLA reads its flags once, when JAX starts its backends, and importing jaxmarl (SMAX) starts
them. So ``envs`` (imported by ``irat_jax`` before anything else) applies this first thing,
and warns when it comes too late: the numbers would then not be those of the CLI.
"""

from __future__ import annotations

import os
import warnings

NO_TREE_REDUCTION = "--xla_disable_hlo_passes=tree_reduction_rewriter"


def apply() -> None:
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_disable_hlo_passes" in flags or os.environ.get("IRAT_XLA_TREE_REDUCTION") == "1":
        return
    from jax._src import xla_bridge

    if xla_bridge.backends_are_initialized():
        warnings.warn("JAX started its backends before envs or irat_jax was imported, so XLA's "
                      "CPU tree-reduction rewrite stays on: training runs slower, and its "
                      "metrics differ in their last bits from a process that imports irat_jax "
                      "first (envs/xla_flags.py)", stacklevel=2)
        return
    os.environ["XLA_FLAGS"] = f"{flags} {NO_TREE_REDUCTION}".strip()


apply()
