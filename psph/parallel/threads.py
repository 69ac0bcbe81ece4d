"""How many OpenMP threads each rank of an MPI run with ``--openmp`` runs.

OpenMP's default is one thread per core of the machine for every process,
so ``mpiexec -n 2 ... --openmp`` on a 2-core machine runs 4 threads on 2
cores. libgomp's threads spin while they wait at the end of each loop, so a
thread that lost its core holds up the rest: such a run was 7-25 times
slower per step than the same run without ``--openmp`` (PySPH's
``elliptical_drop.py`` on 2 ranks). Giving each rank its share of the cores
its machine has avoids that; ``OMP_NUM_THREADS`` set by the user wins.
"""

from __future__ import annotations

import os
import socket
from typing import Any


def cores_per_rank(ranks_here: int, usable_cores: int, machine_cores: int) -> int:
    """The threads for one of ``ranks_here`` ranks on one machine.

    A rank that the launcher bound to some cores (``usable_cores`` below
    ``machine_cores``) runs one thread on each of them; an unbound rank gets
    an equal share of the machine's cores; never fewer than one.
    """
    if 0 < usable_cores < machine_cores:
        return usable_cores
    return max(1, machine_cores // max(1, ranks_here))


def _usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        return os.cpu_count() or 1


def threads_per_rank(comm: Any) -> int:
    """The OpenMP threads this rank should run so that the ranks on its
    machine together use each core once (collective: every rank calls it)."""
    host = socket.gethostname()
    ranks_here = comm.allgather(host).count(host)
    return cores_per_rank(ranks_here, _usable_cores(), os.cpu_count() or 1)
