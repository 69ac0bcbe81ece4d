"""Tests of psph.parallel.communicator: collectives, the serial stand-in, reducer."""

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from psph.base import reduce_array
from psph.base.reduce_array import parallel_reduce_array, serial_reduce_array
from psph.parallel.communicator import (
    SerialCommunicator,
    get_communicator,
    install_parallel_reducer,
)
from psph.parallel.testing import assert_all_ranks

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _expected(op, values):
    return {"sum": sum, "prod": math.prod, "max": max, "min": min}[op](values)


@pytest.mark.mpi
@pytest.mark.parametrize("op", ["sum", "prod", "max", "min"])
def test_allreduce_scalars_and_arrays(op):
    comm = get_communicator()
    P, r = comm.size, comm.rank
    vals = list(range(1, P + 1))
    problems = []
    got = comm.allreduce(r + 1, op)
    if got != _expected(op, vals) or type(got) is not int:
        problems.append(f"int: {got!r}")
    got = comm.allreduce(0.5 * (r + 1), op)
    want = _expected(op, [0.5 * v for v in vals])
    if not (isinstance(got, float) and got == pytest.approx(want)):
        problems.append(f"float: {got!r}")
    got = comm.allreduce(np.float64(r + 1), op)
    if not (isinstance(got, np.float64) and got == _expected(op, vals)):
        problems.append(f"np.float64: {got!r}")
    for dtype in (np.int64, np.float64, np.int32):
        a = (np.arange(6, dtype=dtype).reshape(2, 3) + 1) * (r + 1)
        got = comm.allreduce(a, op)
        want = np.array([_expected(op, [(k + 1) * v for v in vals]) for k in range(6)],
                        dtype=dtype).reshape(2, 3)
        if got.dtype != dtype or got.shape != (2, 3) or not np.array_equal(got, want):
            problems.append(f"{np.dtype(dtype)} array: {got!r}")
    assert_all_ranks(comm, problems, f"allreduce {op}")


@pytest.mark.mpi
def test_allreduce_rejects_unknown_op():
    comm = get_communicator()
    with pytest.raises(ValueError, match="unknown reduction 'mean'"):
        comm.allreduce(1.0, "mean")


@pytest.mark.mpi
def test_bcast_allgather_exscan():
    comm = get_communicator()
    P, r = comm.size, comm.rank
    problems = []
    if comm.bcast({"a": r}, root=P - 1) != {"a": P - 1}:
        problems.append("bcast")
    if comm.allgather(r * 10) != [q * 10 for q in range(P)]:
        problems.append("allgather")
    if comm.exscan_sum(r + 1) != r * (r + 1) // 2:
        problems.append(f"exscan_sum: {comm.exscan_sum(r + 1)}")
    assert_all_ranks(comm, problems)


@pytest.mark.mpi
def test_alltoallv_round_trip():
    comm = get_communicator()
    P, r = comm.size, comm.rank
    # Rank r sends q a buffer of r + 2q values (possibly none) identifying (r, q).
    send = [np.full(r + 2 * q, 100 * r + q, dtype=np.int64) for q in range(P)]
    recv = comm.alltoallv(send)
    problems = []
    for p in range(P):
        if not np.array_equal(recv[p], np.full(p + 2 * r, 100 * p + r)):
            problems.append(f"from rank {p}: {recv[p]}")
    back = comm.alltoallv(recv)
    if not all(np.array_equal(b, s) for b, s in zip(back, send)):
        problems.append("the round trip did not give the original buffers")
    # Rows of a (n, 3) float array keep their shape.
    rows = [np.arange(3 * (q + 1), dtype=np.float64).reshape(-1, 3) + r for q in range(P)]
    got = comm.alltoallv(rows)
    for p in range(P):
        want = np.arange(3 * (r + 1), dtype=np.float64).reshape(-1, 3) + p
        if got[p].shape != want.shape or not np.array_equal(got[p], want):
            problems.append(f"rows from rank {p}: {got[p]}")
    assert_all_ranks(comm, problems, "alltoallv")


@pytest.mark.mpi
def test_alltoallv_flat_and_gatherv():
    comm = get_communicator()
    P, r = comm.size, comm.rank
    counts = np.array([q + 1 for q in range(P)])
    buf = np.concatenate([np.full(q + 1, r + 0.25 * q) for q in range(P)])
    recv, rcounts = comm.alltoallv_flat(buf, counts)
    want = np.concatenate([np.full(r + 1, p + 0.25 * r) for p in range(P)])
    problems = []
    if not np.array_equal(recv, want) or not np.array_equal(rcounts, np.full(P, r + 1)):
        problems.append("alltoallv_flat")
    recv2, _ = comm.alltoallv_flat(buf, counts, recvcounts=rcounts)
    if not np.array_equal(recv2, want):
        problems.append("alltoallv_flat with known counts")
    g, gc = comm.gatherv_flat(np.full(r, r, dtype=np.int32), root=0)
    if r == 0:
        if not np.array_equal(g, np.repeat(np.arange(P), np.arange(P))) or \
                not np.array_equal(gc, np.arange(P)):
            problems.append(f"gatherv_flat: {g}")
    elif g is not None:
        problems.append("gatherv_flat gave data off the root")
    # In rounds of at most 8 bytes (one int32 per rank per round): the same.
    g2, gc2 = comm.gatherv_flat(np.full(r, r, dtype=np.int32), root=P - 1, max_bytes=8)
    if r == P - 1 and (not np.array_equal(g2, np.repeat(np.arange(P), np.arange(P)))
                       or not np.array_equal(gc2, np.arange(P))):
        problems.append(f"gatherv_flat in small rounds: {g2}")
    assert_all_ranks(comm, problems)


class _Mpi3Comm:
    """An mpi4py communicator that notes each count or displacement above
    the (patched) C int limit, which mpi4py over an MPI-3 library refuses
    (OverflowError; noted rather than raised, so that the other ranks do
    not wait for ever in the exchange)."""

    def __init__(self, inner, limit):
        self.inner, self.limit, self.refused = inner, limit, []

    def Alltoallv(self, send, recv):
        for _, (counts, displs), _ in (send, recv):
            if max([0, *counts, *displs]) > self.limit:
                self.refused.append(max([*counts, *displs]))
        self.inner.Alltoallv(send, recv)

    def __getattr__(self, name):
        return getattr(self.inner, name)


@pytest.mark.mpi
def test_exchanges_beyond_the_c_int_limit_count_in_larger_units(monkeypatch):
    """With the limit at 100 bytes (so a few records are "beyond 2**31"),
    the record exchange of migration and halos and the halo refresh's byte
    exchange still deliver every byte, on a library that refuses big counts."""
    from psph.parallel import communicator as cm

    comm = get_communicator()
    P, r = comm.size, comm.rank
    monkeypatch.setattr(cm, "MAX_MPI_COUNT", 100)
    mpi3 = _Mpi3Comm(comm.mpi_comm, 100)
    monkeypatch.setattr(comm, "mpi_comm", mpi3)
    rec = np.dtype([("gid", np.int64), ("x", np.float64), ("tag", np.int32)])  # 20 bytes
    counts = np.array([3 + 2 * q + r for q in range(P)])         # 60 to 200 bytes each
    buf = np.zeros(counts.sum(), dtype=rec)
    buf["gid"] = np.concatenate([np.full(c, 100 * r + q) for q, c in enumerate(counts)])
    buf["x"] = np.arange(buf.size) + 0.5
    problems = []
    recv, rcounts = comm.alltoallv_flat(buf, counts)
    want = np.concatenate([np.full(3 + 2 * r + p, 100 * p + r) for p in range(P)])
    if not np.array_equal(recv["gid"], want) or list(rcounts) != [3 + 2 * r + p for p in
                                                                  range(P)]:
        problems.append(f"alltoallv_flat: {recv['gid']}")
    # Bytes with layouts of 12-byte rows (the refresh): 108 + 12 q bytes to rank q.
    sc = [12 * (9 + q) for q in range(P)]
    sd = [sum(sc[:q]) for q in range(P)]
    rc = [12 * (9 + r)] * P
    rd = [sum(rc[:q]) for q in range(P)]
    send = np.concatenate([np.full(c, (r * P + q) % 251, dtype=np.uint8)
                           for q, c in enumerate(sc)])
    got = np.empty(sum(rc), dtype=np.uint8)
    comm.alltoallv_bytes(send, (sc, sd), got, (rc, rd))
    want = np.concatenate([np.full(c, (p * P + r) % 251, dtype=np.uint8)
                           for p, c in enumerate(rc)])
    if not np.array_equal(got, want):
        problems.append("alltoallv_bytes")
    if mpi3.refused:
        problems.append(f"counts or displacements {mpi3.refused} above the C int limit")
    assert_all_ranks(comm, problems, "large counts")


@pytest.mark.mpi
@pytest.mark.parametrize("limit", [None, 8])
def test_a_posted_byte_exchange_delivers_what_the_blocking_one_does(monkeypatch, limit):
    """``ialltoallv_bytes`` then ``wait_exchange`` (the overlapped halo
    refresh) gives the bytes ``alltoallv_bytes`` gives: blocks of every size
    to every rank, none to some, this rank's own block; blocks above the
    count limit (``limit``) go in pieces. ``test_exchange`` says
    True once it is complete."""
    from psph.parallel import communicator as cm

    comm = get_communicator()
    P, r = comm.size, comm.rank
    # rank r sends 7 (r + q) bytes to rank q, none to rank (r + 1) % P
    def count(p, q):
        return 0 if q == (p + 1) % P and P > 1 else 7 * (p + q) + 5
    sc = [count(r, q) for q in range(P)]
    rc = [count(p, r) for p in range(P)]
    sd = [sum(sc[:q]) for q in range(P)]
    rd = [sum(rc[:p]) for p in range(P)]
    send = np.concatenate([np.full(c, (31 * r + q) % 251, dtype=np.uint8)
                           for q, c in enumerate(sc)])
    want = np.empty(sum(rc), dtype=np.uint8)
    comm.alltoallv_bytes(send, (sc, sd), want, (rc, rd))
    if limit is not None:
        monkeypatch.setattr(cm, "MAX_MPI_COUNT", limit)
        if not [start for start, n in cm._pieces(3, 20)] == [3, 11, 19]:
            raise AssertionError(f"pieces of 20 bytes at most {limit}: {cm._pieces(3, 20)}")
    got = np.full(sum(rc), 255, dtype=np.uint8)
    request = comm.ialltoallv_bytes(send, (sc, sd), got, (rc, rd))
    comm.barrier()  # (every rank has posted)
    comm.wait_exchange(request)
    problems = [] if np.array_equal(got, want) else [f"rank {r} got other bytes"]
    if not comm.test_exchange(request):
        problems.append("test_exchange after the wait")
    expect = np.concatenate([np.full(c, (31 * p + r) % 251, dtype=np.uint8)
                             for p, c in enumerate(rc)])
    if not np.array_equal(want, expect):
        problems.append("alltoallv_bytes")
    assert_all_ranks(comm, problems, "posted byte exchange")


def test_a_layout_no_unit_brings_under_the_limit_is_an_overflow_error(monkeypatch):
    from psph.parallel import communicator as cm

    assert cm.byte_layout_unit([2**31 - 1, 5], [0, 2**31 - 1]) == 1
    assert cm.byte_layout_unit([2**31, 2**32], [0, 2**31]) == 2**31
    assert cm.byte_layout_unit([212 * 2**30, 212], [0, 212 * 2**30]) == 212
    with pytest.raises(OverflowError, match="2147483648 bytes"):
        cm.byte_layout_unit([2**31, 2**30 + 1], [0, 2**31])


@pytest.mark.mpi
def test_parallel_reduce_array_after_install():
    comm = get_communicator()
    P, r = comm.size, comm.rank
    try:
        install_parallel_reducer(comm)
        problems = []
        local = np.arange(r + 1, dtype=np.float64)  # 0..r
        total = parallel_reduce_array(serial_reduce_array(local, "sum"), "sum")
        if total != sum(q * (q + 1) / 2 for q in range(P)):
            problems.append(f"sum: {total}")
        if parallel_reduce_array(serial_reduce_array(local, "max"), "max") != P - 1:
            problems.append("max")
        if parallel_reduce_array(float(r), "min") != 0.0:
            problems.append("min")
        vec = parallel_reduce_array(np.array([r, 1.0]), "sum")
        if not np.array_equal(vec, [P * (P - 1) / 2, P]):
            problems.append(f"array: {vec}")
        if parallel_reduce_array(2.0, "prod") != 2.0 ** P:
            problems.append("prod")
        assert_all_ranks(comm, problems, "parallel_reduce_array")
    finally:
        reduce_array.set_parallel_reducer(None)


# -- serial --------------------------------------------------------------------
def test_serial_communicator_api():
    c = SerialCommunicator()
    assert (c.rank, c.size, c.is_parallel) == (0, 1, False)
    c.barrier()
    assert c.bcast([1, 2]) == [1, 2]
    assert c.allgather("a") == ["a"]
    assert c.exscan_sum(7) == 0
    a = np.arange(4.0)
    for op in ("sum", "prod", "max", "min"):
        out = c.allreduce(a, op)
        assert np.array_equal(out, a) and out is not a
        assert c.allreduce(3, op) == 3
    with pytest.raises(ValueError, match="unknown reduction"):
        c.allreduce(1, "avg")
    (back,) = c.alltoallv([np.arange(6).reshape(2, 3)])
    assert np.array_equal(back, np.arange(6).reshape(2, 3))
    with pytest.raises(ValueError, match="2 send buffers for 1 ranks"):
        c.alltoallv([a, a])
    recv, counts = c.alltoallv_flat(a, [3])
    assert np.array_equal(recv, a[:3]) and counts.tolist() == [3]
    with pytest.raises(SystemExit) as info:
        c.abort("stop", 3)
    assert info.value.code == 3


def test_install_reducer_serial_is_a_no_op():
    install_parallel_reducer(SerialCommunicator())
    assert reduce_array._parallel_reducer is None
    assert parallel_reduce_array(5.0, "sum") == 5.0


@pytest.mark.parametrize("how", ["no-mpi4py", "env", "no-launcher"])
def test_get_communicator_without_mpi(how):
    """Without mpi4py, with PSPH_NO_MPI=1, or in a process no MPI launcher
    started, get_communicator is serial and MPI is not initialised."""
    code = ("import sys\n"
            + ("sys.modules['mpi4py'] = None\n" if how == "no-mpi4py" else "")
            + "from psph.parallel import get_communicator, SerialCommunicator\n"
              "c = get_communicator()\n"
              "assert isinstance(c, SerialCommunicator), type(c)\n"
              "assert 'mpi4py.MPI' not in sys.modules\n"
              "print('serial', c.rank, c.size)\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PMI_", "HYDRA", "MPI"))}
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    if how == "env":
        env["PSPH_NO_MPI"] = "1"
        env["PMI_RANK"] = "0"  # even under a launcher
    elif how == "no-mpi4py":
        env["PSPH_MPI"] = "1"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "serial 0 1"


def test_get_communicator_with_psph_mpi():
    """PSPH_MPI=1 makes a process no launcher started a one-rank MPI job."""
    code = ("from psph.parallel import get_communicator, MPICommunicator\n"
            "c = get_communicator()\n"
            "assert isinstance(c, MPICommunicator), type(c)\n"
            "print('mpi', c.rank, c.size)\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PMI_", "HYDRA", "MPI"))}
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    env["PSPH_MPI"] = "1"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "mpi 0 1"
