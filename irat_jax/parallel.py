"""Many seeds (and sweep points) in one program, sharded over the devices present.

``train_many`` runs ``vmap(trainer.train)`` over a leading batch axis of keys (and, for a
sweep, of :class:`~irat_jax.config.Hyper` leaves). With one device it is plain ``jit(vmap)``;
with several, the batch axis is laid out over a 1-D ``Mesh`` named ``"seeds"`` with
``NamedSharding``, so each device trains its share of the seeds inside the same program and
the results are those of one device (each seed's computation is independent).

Several hosts: start every process with ``jax.distributed.initialize()`` (coordinator
address, process count and id from the launcher or the environment, e.g. SLURM), then call
``train_many`` with the same arguments on every process. ``jax.devices()`` then lists the
devices of all hosts, the mesh spans them, and each host computes the seeds that live on
its own devices; gather results with ``jax.experimental.multihost_utils.process_allgather``
before writing files from process 0. Nothing else changes.
"""

from __future__ import annotations

import functools

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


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


def train_many(trainer, keys, hyper=None, devices=None):
    """``vmap(trainer.train)(keys, hyper)`` as one program, sharded over ``devices``.

    ``keys``: ``[B]`` typed keys; ``hyper``: ``None`` (the config's values for every run) or a
    :class:`Hyper` whose leaves are ``[B]`` arrays. Returns ``(states, metrics)`` with every leaf
    batched on axis 0.
    """
    batch = keys.shape[0]
    if hyper is None:
        hyper = jax.tree.map(lambda x: np.full((batch,), x, np.float32), trainer.config.hyper())
    devs = tuple(usable_devices(batch, devices))
    fn, sharding = _program(trainer, devs)
    if sharding is not None:
        keys = jax.device_put(keys, sharding)
        hyper = jax.device_put(hyper, sharding)
    return fn(keys, hyper)


@functools.lru_cache(maxsize=16)
def _program(trainer, devices: tuple):
    """The jitted ``vmap(trainer.train)`` for a device tuple, cached so that repeated calls
    (a notebook re-running a sweep, several grids over one trainer) compile once."""
    fn = jax.vmap(trainer.train)
    if len(devices) == 1:
        return jax.jit(fn), None
    sharding = NamedSharding(seed_mesh(list(devices)), PartitionSpec("seeds"))
    return jax.jit(fn, in_shardings=(sharding, sharding), out_shardings=sharding), sharding
