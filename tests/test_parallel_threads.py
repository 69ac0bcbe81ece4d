"""OpenMP threads per rank under MPI (psph.parallel.threads) and the
application's use of it with --openmp."""

import argparse
import os

import pytest

from psph.parallel import threads
from psph.solver.application import Application


class _Ranks:
    """A stand-in communicator: ``size`` ranks, ``here`` of them on this machine."""

    def __init__(self, size, here, rank=0):
        self.size, self.here, self.rank = size, here, rank

    def allgather(self, obj):
        return [obj] * self.here + ["another-machine"] * (self.size - self.here)


def test_cores_are_shared_among_the_ranks_of_a_machine():
    assert threads.cores_per_rank(2, 2, 2) == 1
    assert threads.cores_per_rank(2, 8, 8) == 4
    assert threads.cores_per_rank(3, 8, 8) == 2
    assert threads.cores_per_rank(5, 2, 2) == 1  # more ranks than cores: one each
    # A rank the launcher bound to 3 of 8 cores runs 3 threads.
    assert threads.cores_per_rank(2, 3, 8) == 3


def test_ranks_on_other_machines_do_not_count(monkeypatch):
    monkeypatch.setattr(threads, "_usable_cores", lambda: 8)
    monkeypatch.setattr(threads.os, "cpu_count", lambda: 8)
    assert threads.threads_per_rank(_Ranks(size=4, here=2)) == 4


def _app(openmp, comm):
    app = Application.__new__(Application)
    app.options = argparse.Namespace(openmp=openmp)
    app.comm = comm
    return app


@pytest.fixture
def two_cores(monkeypatch):
    monkeypatch.setattr(threads, "_usable_cores", lambda: 2)
    monkeypatch.setattr(threads.os, "cpu_count", lambda: 2)
    # setenv first, so that the end of the test restores the variable as it was
    monkeypatch.setenv("OMP_NUM_THREADS", "")
    monkeypatch.delenv("OMP_NUM_THREADS")


def test_openmp_on_two_ranks_of_two_cores_runs_one_thread_each(two_cores):
    """OpenMP's default (a thread per core in every rank) ran mpiexec -n 2
    --openmp 7-25 times slower than without --openmp on 2 cores."""
    _app(True, _Ranks(size=2, here=2))._share_cores_among_ranks()
    assert os.environ["OMP_NUM_THREADS"] == "1"


def test_the_users_thread_count_and_runs_without_mpi_or_openmp_are_left_alone(
        two_cores, monkeypatch):
    _app(False, _Ranks(size=2, here=2))._share_cores_among_ranks()
    _app(True, _Ranks(size=1, here=1))._share_cores_among_ranks()
    assert "OMP_NUM_THREADS" not in os.environ
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    _app(True, _Ranks(size=2, here=2))._share_cores_among_ranks()
    assert os.environ["OMP_NUM_THREADS"] == "2"
