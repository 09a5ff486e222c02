"""Command-line experiments: ``run``, ``compare``, ``render`` and the notebook ``sweep`` API.

On a CPU, XLA runs one program mostly on one thread. Importing this package therefore asks
XLA for one host device per usable core (unless ``XLA_FLAGS`` already sets a device count,
or ``IRAT_HOST_DEVICES`` says how many; ``IRAT_HOST_DEVICES=1`` turns it off), and runs shard
the seeds over them: each core trains its share of the seeds inside the same program. It
must happen before JAX starts, which is why it lives here.

With several host devices it also turns off XLA:CPU's concurrency-optimised scheduler, which
lets one device's program run ops on the other cores: when every core has a device of its
own, the devices then steal each other's cores (``irat_jax/parallel.py`` has the figures).
A flag for it already in ``XLA_FLAGS`` wins.
"""

import os as _os

SCHEDULER_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler"


def _host_devices() -> None:
    flags = _os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" in flags:
        return
    wanted = _os.environ.get("IRAT_HOST_DEVICES")
    n = int(wanted) if wanted else len(_os.sched_getaffinity(0))
    if n > 1:
        flags = f"{flags} --xla_force_host_platform_device_count={n}"
        if SCHEDULER_FLAG not in flags:
            flags = f"{flags} {SCHEDULER_FLAG}=false"
        _os.environ["XLA_FLAGS"] = flags.strip()


_host_devices()
