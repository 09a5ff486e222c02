"""Many seeds (and sweep points) in one program, sharded over the devices present.

A batch of runs (seeds, or sweep points) is a leading axis on every input. The batch axis is
laid out over a 1-D ``Mesh`` named ``"seeds"``: each device gets ``B / D`` runs, and inside
a device those runs are either

* ``"vmap"``-ed: one program over a batch of runs (every matmul gains a batch dimension), the
  right choice on a GPU, whose cores would otherwise idle; or
* ``"map"``-ped: looped one after another with ``lax.map``, the right choice on a CPU device,
  which runs a program on one core. Measured on the 2-core development VM, 4 seeds over 2
  devices took 7% longer vmapped than looped; the likely cause (not profiled) is the batched
  program's working set, every run's activations and gradients at once.

``layout="auto"`` (the default everywhere) picks ``"map"`` when every device is a CPU and
``"vmap"`` otherwise. Either way every run's computation is independent of the others, so the
results agree up to float rounding (``tests/test_train.py`` checks both layouts).

XLA:CPU's concurrency-optimised thunk scheduler lets one program run independent ops on
other cores. Alone, one seed gains about 1.25x from the idle second core; but when every core
runs a device of its own, the devices' programs steal each other's cores, and two devices
gave only 0.74-0.89x of twice one device (the same two programs in two processes, each
pinned to a core, ran at 1.0x). ``import experiments`` therefore turns that scheduler off
whenever it gives XLA several host devices (``XLA_FLAGS``, read when JAX starts; it changes
which thread runs an op, not what it computes). With it off, N seeds over 2 devices ran at
1.00-1.03x of twice one seed alone, and 10-20% faster in total than with it on.

Several hosts: start every process with ``jax.distributed.initialize()`` (coordinator
address, process count and id from the launcher or the environment, e.g. SLURM; on CPU call
``jax.config.update("jax_cpu_collectives_implementation", "gloo")`` first), then call
:func:`train_many` with the same arguments on every process. ``jax.devices()`` then lists the
devices of all hosts, the mesh spans them, and each host computes the runs that live on its
own devices; gather results with ``jax.experimental.multihost_utils.process_allgather``
before writing files from process 0. ``tests/test_distributed.py`` runs this with two local
processes.
"""

from __future__ import annotations

import functools

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

LAYOUTS = ("auto", "vmap", "map")


def seed_mesh(devices=None) -> Mesh:
    """A 1-D mesh named ``"seeds"`` over ``devices`` (default: all devices)."""
    devices = jax.devices() if devices is None else devices
    return Mesh(np.asarray(devices), ("seeds",))


def usable_devices(batch: int, devices=None) -> list:
    """The largest prefix of ``devices`` whose length divides ``batch``."""
    devices = list(jax.devices() if devices is None else devices)
    n = len(devices)
    while batch % n:
        n -= 1
    return devices[:n]


def resolve_layout(layout: str, devices) -> str:
    """``"auto"`` -> ``"map"`` if every device is a CPU, else ``"vmap"``."""
    if layout not in LAYOUTS:
        raise ValueError(f"unknown layout {layout!r}; valid layouts: {', '.join(LAYOUTS)}")
    if layout == "auto":
        return "map" if all(d.platform == "cpu" for d in devices) else "vmap"
    return layout


def over_runs(fn, devices, layout: str = "auto"):
    """``fn`` applied to every run of a batch: ``(jitted, sharding)``.

    ``jitted(*args)`` takes arguments whose leaves all have the batch on axis 0 (length a
    multiple of ``len(devices)``) and returns ``fn``'s outputs batched the same way, sharded
    over ``devices`` by ``sharding``. Runs are vmapped or looped inside each device as
    ``layout`` says."""
    devices = list(devices)
    layout = resolve_layout(layout, devices)

    def local(*args):
        if layout == "vmap":
            return jax.vmap(fn)(*args)
        return jax.lax.map(lambda a: fn(*a), args)

    mesh = seed_mesh(devices)
    sharding = NamedSharding(mesh, PartitionSpec("seeds"))
    if len(devices) > 1:
        # each device runs ``local`` on its own share; no communication between them
        local = jax.shard_map(local, mesh=mesh, in_specs=PartitionSpec("seeds"),
                              out_specs=PartitionSpec("seeds"), check_vma=False)
    return jax.jit(local, in_shardings=sharding, out_shardings=sharding), sharding


def train_many(trainer, keys, hyper=None, devices=None, layout: str = "auto"):
    """``trainer.train(keys[i], hyper[i])`` for every ``i``, as one program sharded over
    ``devices`` (default: all).

    ``keys``: ``[B]`` typed keys; ``hyper``: ``None`` (the config's values for every run) or a
    :class:`Hyper` whose leaves are ``[B]`` arrays. Returns ``(states, metrics)`` with every leaf
    batched on axis 0.
    """
    batch = keys.shape[0]
    if hyper is None:
        hyper = jax.tree.map(lambda x: np.full((batch,), x, np.float32), trainer.config.hyper())
    devs = tuple(usable_devices(batch, devices))
    fn, sharding = _program(trainer, devs, layout)
    return fn(place(keys, sharding), place(hyper, sharding))


def place(tree, sharding):
    """Every leaf of ``tree`` (the same full value on every process) laid out by ``sharding``.
    On one host this is ``device_put``; across hosts each process places only the shards of
    its own devices."""
    if sharding.is_fully_addressable:
        return jax.device_put(tree, sharding)

    def leaf(x):
        if jax.dtypes.issubdtype(getattr(x, "dtype", None), jax.dtypes.prng_key):
            data = np.asarray(jax.random.key_data(x))
            return jax.random.wrap_key_data(leaf(data), impl=jax.random.key_impl(x))
        x = np.asarray(x)
        return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])

    return jax.tree.map(leaf, tree)


@functools.lru_cache(maxsize=16)
def _program(trainer, devices: tuple, layout: str):
    """The jitted program for a device tuple, cached so that repeated calls (a notebook
    re-running a sweep, several grids over one trainer) compile once."""
    return over_runs(trainer.train, devices, layout)
