"""Sweeps across processes and hosts on JAX's multi-process runtime.

``hrijax reproduce --num-processes N --process-id I --coordinator HOST:PORT`` (or
``--cluster`` under a launcher JAX recognizes: SLURM, Open MPI, ...) joins the
processes with ``jax.distributed.initialize``; the results store then deals the cells
out round-robin among them (:class:`hrijax.runner.store.ResultStore`, ``process=``),
each process shards its own cells over its local devices, and process 0 writes the
tables. The store's folder must be shared (one file system); CPU processes talk over
gloo.
"""

from __future__ import annotations

from typing import NamedTuple

import jax

__all__ = ["DistributedArgsError", "Processes", "barrier", "initialize", "shutdown"]


class DistributedArgsError(ValueError):
    """Inconsistent --num-processes / --process-id / --coordinator."""


class Processes(NamedTuple):
    """This process's ``index`` among ``count``."""

    index: int
    count: int


def initialize(
    num_processes: int | None = None,
    process_id: int | None = None,
    coordinator: str | None = None,
    *,
    cluster: bool = False,
) -> Processes:
    """Join the other processes (no-op for one). Call before any JAX computation."""
    if cluster:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize()
        jax.devices()
        return Processes(jax.process_index(), jax.process_count())
    if num_processes is None or num_processes == 1:
        if process_id not in (None, 0) or coordinator is not None:
            raise DistributedArgsError("--process-id/--coordinator need --num-processes > 1")
        return Processes(0, 1)
    if num_processes < 1:
        raise DistributedArgsError(f"--num-processes must be >= 1, got {num_processes}")
    if process_id is None or not 0 <= process_id < num_processes:
        raise DistributedArgsError(
            f"--process-id must be in [0, {num_processes}), got {process_id}"
        )
    if not coordinator or ":" not in coordinator:
        raise DistributedArgsError(
            f"--coordinator must be HOST:PORT (process 0's), got {coordinator!r}"
        )
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator, num_processes=num_processes, process_id=process_id)
    jax.devices()  # every process brings up its backend now: the first JAX op would wait for all
    return Processes(process_id, num_processes)


def barrier(name: str) -> None:
    """Wait until every process gets here (no-op for one process)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def shutdown() -> None:
    if jax.process_count() > 1:
        jax.distributed.shutdown()
