"""Multi-process sweeps on JAX's own distributed runtime (``jax.distributed``).

Each process initialises ``jax.distributed`` (coordinator address, process count and
id from flags, or detected from the cluster environment — SLURM, Open MPI, … — by JAX
itself), then runs its share of the sweep (``part = process_index``,
``parts = process_count``) on its *local* devices and writes its own HDF5 files. The
processes meet at barriers of the coordination service (after the packings are
prepared, after the runs), and process 0 merges the parts. No scheduler of our own:
placement and launch are the cluster's (``srun``), coordination is JAX's.
"""

from __future__ import annotations

import os
from typing import Callable, NamedTuple

from jamshear.checks import ParameterError


class Cluster(NamedTuple):
    part: int  # this process's index
    parts: int  # number of processes
    barrier: Callable[[str], None]


def initialize(coordinator: str | None = None, num_processes: int | None = None,
               process_id: int | None = None) -> Cluster:
    """Initialise ``jax.distributed`` and return this process's part of the work.

    With no arguments JAX detects the cluster (e.g. ``SLURM_*`` variables); otherwise
    all three of ``coordinator`` ("host:port"), ``num_processes`` and ``process_id``
    must be given (or set as ``JAMSHEAR_COORDINATOR``, ``JAMSHEAR_NUM_PROCESSES``,
    ``JAMSHEAR_PROCESS_ID``).
    """
    import jax

    coordinator = coordinator or os.environ.get("JAMSHEAR_COORDINATOR")
    if num_processes is None and "JAMSHEAR_NUM_PROCESSES" in os.environ:
        num_processes = int(os.environ["JAMSHEAR_NUM_PROCESSES"])
    if process_id is None and "JAMSHEAR_PROCESS_ID" in os.environ:
        process_id = int(os.environ["JAMSHEAR_PROCESS_ID"])
    explicit = [coordinator is not None, num_processes is not None, process_id is not None]
    if any(explicit) and not all(explicit):
        raise ParameterError("--coordinator, --num-processes and --process-id must be given "
                             "together (or none, to let JAX detect the cluster)")
    if all(explicit):
        if not (0 <= process_id < num_processes):
            raise ParameterError(f"process_id={process_id} is outside [0, {num_processes - 1}]")
        jax.distributed.initialize(coordinator, num_processes, process_id,
                                   initialization_timeout=300)
    else:
        jax.distributed.initialize()
    part, parts = jax.process_index(), jax.process_count()

    def barrier(name: str) -> None:
        # JAX's public barrier: a tiny all-reduce over every device of every process,
        # which returns only when all processes have reached it (no timeout of its own:
        # the cluster's job time limit ends a hung sweep).
        from jax.experimental import multihost_utils

        if parts > 1:
            multihost_utils.sync_global_devices(name)

    return Cluster(part, parts, barrier)
