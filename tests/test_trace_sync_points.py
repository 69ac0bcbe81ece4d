"""scripts/trace_sync_points.py: the waits at each of a step's collectives,
from every rank's entry and exit times (synthetic records here; the script
itself runs under mpiexec, see docs/performance.md)."""

import os
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "scripts"))

import trace_sync_points as tsp  # noqa: E402


def two_ranks(steps: int = 4):
    """Rank 1 comes 0.3 s late to the time step's allreduce (it worked 0.3 s
    longer since the last refresh), rank 0 0.1 s late to the refresh (0.1 s
    more work after the allreduce); every call takes 0.2 s after the last
    entry. The second step is a check's: it has one allreduce more."""
    ranks = [[], []]
    for s in range(steps):
        t = 3.0 * s
        for r, rec in enumerate(ranks):
            rec.append(("step", t, t, t / 2, t / 2))
            a = t + 1.0 + (0.3 if r == 1 else 0.0)
            rec.append(("allreduce", a, t + 1.5, a / 2, (t + 1.5) / 2))
            b = t + 2.0 + (0.1 if r == 0 else 0.0)
            rec.append(("alltoallv_bytes", b, t + 2.3, b / 2, (t + 2.3) / 2))
            if s == 1:
                rec.append(("allreduce", t + 2.4, t + 2.5, (t + 2.4) / 2, (t + 2.5) / 2))
    for rec in ranks:
        rec.append(("step", 3.0 * steps, 3.0 * steps, 1.5 * steps, 1.5 * steps))
    return ranks


def test_the_waits_at_each_sync_point_and_the_work_before_it():
    out = tsp.analyse(two_ranks())
    (plain, check) = out["kinds"]
    assert plain["calls"] == ["allreduce", "alltoallv_bytes"] and plain["steps"] == 3
    assert check["calls"] == ["allreduce", "alltoallv_bytes", "allreduce"]
    assert plain["wall_mean"] == pytest.approx(3.0)
    first, second = out["sync_points"]
    # the first step has no collective before its allreduce: 2 of 3 steps
    assert first["call"] == "allreduce" and first["steps"] == 2
    assert first["wait_median"] == pytest.approx([0.3, 0.0])
    assert first["last_share"] == [0.0, 1.0]
    assert first["latency_median"] == pytest.approx(0.2)
    # (rank 0 waited in it 0.3 s more than rank 1)
    assert first["inside_median"] == pytest.approx([0.5, 0.2])
    # since the refresh of the step before (or the check's allreduce)
    assert first["work_wall_median"][1] - first["work_wall_median"][0] == pytest.approx(0.3)
    assert second["call"] == "alltoallv_bytes" and second["steps"] == 3
    assert second["wait_median"] == pytest.approx([0.0, 0.1])
    assert second["last_share"] == [1.0, 0.0]
    assert second["latency_median"] == pytest.approx(0.2)
    assert second["work_wall_median"] == pytest.approx([0.6, 0.5])
    assert second["work_cpu_median"] == pytest.approx([0.3, 0.25])
    text = tsp.summarise(out)
    assert "3 x [allreduce, alltoallv_bytes]" in text
    assert "2. alltoallv_bytes (3 steps): wait mean 0.0 / 100000.0" in text


def test_ranks_that_made_other_calls_are_an_error():
    ranks = two_ranks(2)
    ranks[1][2] = ("alltoallv_flat",) + ranks[1][2][1:]
    with pytest.raises(ValueError, match="different calls"):
        tsp.analyse(ranks)


def test_the_calls_of_a_communicator_are_recorded_once_each():
    """Every timed call (MPICommunicator's _tic and _toc), by the name of the
    method that timed it; a call made inside another is part of the outer one."""
    import time

    class Comm:
        comm_time = 0.0

        def _tic(self):
            return time.perf_counter()

        def _toc(self, t0):
            self.comm_time += time.perf_counter() - t0

        def outer(self):
            t0 = self._tic()
            self.inner()
            self._toc(t0)

        def inner(self):
            t0 = self._tic()
            self._toc(t0)

    comm = Comm()
    records = []
    tsp.record_calls(comm, records)
    comm.inner()
    comm.outer()
    assert [r[0] for r in records] == ["inner", "outer"]
    assert all(r[1] <= r[2] and r[3] <= r[4] for r in records)
    assert comm.comm_time > 0  # (the hooks still time the calls)
