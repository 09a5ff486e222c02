"""Command-line experiments: ``run``, ``compare``, ``render`` and the notebook ``sweep`` API.

On a CPU, XLA runs one program mostly on one thread. Importing this package therefore asks
XLA for one host device per usable core (unless ``XLA_FLAGS`` already sets a device count,
or ``IRAT_HOST_DEVICES`` says how many; ``IRAT_HOST_DEVICES=1`` turns it off), and runs shard
the seeds over them: each core trains its share of the seeds inside the same program. It
must happen before JAX starts, which is why it lives here.
"""

import os as _os


def _host_devices() -> None:
    flags = _os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" in flags:
        return
    wanted = _os.environ.get("IRAT_HOST_DEVICES")
    n = int(wanted) if wanted else len(_os.sched_getaffinity(0))
    if n > 1:
        _os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()


_host_devices()
