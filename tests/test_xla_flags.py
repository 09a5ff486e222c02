"""``envs/xla_flags.py``: the project's XLA option is in place before JAX starts, kept out by
``IRAT_XLA_TREE_REDUCTION=1``, and a late import says that it came too late. Each case runs
in a fresh interpreter, since XLA reads its flags once per process."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# a product summed over 1,000 rows, as the bias and LayerNorm gradients are
PROBE = """
import jax, jax.numpy as jnp
f = jax.jit(lambda x, y: (jnp.tanh(x) * y).sum((1, 2)))
x = jnp.ones((2, 10, 100, 64))
print("reduce-window" in f.lower(x, x).compile().as_text())
"""


def probe(first: str, **env) -> subprocess.CompletedProcess:
    base = {k: v for k, v in os.environ.items()
            if k not in ("XLA_FLAGS", "IRAT_XLA_TREE_REDUCTION")}
    return subprocess.run([sys.executable, "-c", first + PROBE], cwd=ROOT, text=True,
                          capture_output=True, env={**base, **env}, timeout=300)


@pytest.mark.parametrize("first", ["import irat_jax\n", "import envs\n"])
def test_importing_the_project_turns_the_tree_reduction_off(first):
    out = probe(first)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False"], out.stdout
    kept = probe(first, IRAT_XLA_TREE_REDUCTION="1")
    assert kept.stdout.split() == ["True"], kept.stdout


def test_an_import_after_jax_started_warns_and_changes_nothing():
    out = probe("import jax.numpy as jnp\njnp.zeros(1).block_until_ready()\nimport irat_jax\n")
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True"], out.stdout
    assert "tree-reduction rewrite stays on" in out.stderr
