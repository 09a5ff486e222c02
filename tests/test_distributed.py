"""Past one machine: two processes joined by ``jax.distributed`` train 4 seeds as one program,
and the results equal the same seeds trained in one process on 2 host devices.

Slow (two JAX processes and a third for the reference, each compiling the program); run with
``python -m pytest -m slow tests/test_distributed.py``.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = textwrap.dedent("""
    import sys
    import jax
    import numpy as np
    mode, out = sys.argv[1], sys.argv[2]
    if mode != "single":
        pid, port = int(mode), sys.argv[3]
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(coordinator_address=f"127.0.0.1:{port}", num_processes=2,
                                   process_id=pid)
        assert jax.process_count() == 2 and len(jax.local_devices()) == 1
    assert jax.device_count() == 2, jax.devices()
    from jax.experimental import multihost_utils
    from irat_jax import make_train, preset
    from irat_jax.parallel import train_many
    config = preset("spread", "continuous", "irat", n_envs=2, rollout_len=10, epochs=2,
                    eval_every=2, total_steps=80, eval_envs=2, eval_steps=10, chunk_len=5)
    _, metrics = train_many(make_train(config), jax.random.split(jax.random.key(3), 4))
    flat = {f"{group}|{name}": v for group in metrics for name, v in metrics[group].items()}
    if mode == "single":
        np.savez(out, **{k: np.asarray(v) for k, v in flat.items()})
    else:
        gathered = {k: np.asarray(multihost_utils.process_allgather(v, tiled=True))
                    for k, v in flat.items()}
        if jax.process_index() == 0:
            np.savez(out, **gathered)
    print("OK", flush=True)
""")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(devices: int) -> dict:
    flags = [f for f in os.environ.get("XLA_FLAGS", "").split()
             if not f.startswith("--xla_force_host_platform_device_count")]
    flags.append(f"--xla_force_host_platform_device_count={devices}")
    return dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS=" ".join(flags),
                PYTHONPATH=str(ROOT))


@pytest.mark.slow
def test_two_processes_equal_two_host_devices(tmp_path):
    port = str(_free_port())
    multi, single = tmp_path / "multi.npz", tmp_path / "single.npz"
    procs = [subprocess.Popen([sys.executable, "-c", SCRIPT, str(i), str(multi), port],
                              cwd=ROOT, env=_env(1), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for i in range(2)]
    try:
        outs = [p.communicate(timeout=480) for p in procs]
    finally:
        for p in procs:
            p.kill()
    for p, (out, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0 and "OK" in out, err[-3000:]
    ref = subprocess.run([sys.executable, "-c", SCRIPT, "single", str(single)], cwd=ROOT,
                         env=_env(2), capture_output=True, text=True, timeout=480)
    assert ref.returncode == 0 and "OK" in ref.stdout, ref.stderr[-3000:]
    a, b = np.load(multi), np.load(single)
    assert sorted(a.files) == sorted(b.files) and len(a.files) > 10
    for k in a.files:
        assert a[k].shape[0] == 4, k
        # each device runs the same per-seed program in both set-ups: equal to the bit
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
