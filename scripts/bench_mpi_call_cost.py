"""What one MPI call costs of its own after a stretch of work, and why.

The 2-rank dam break's sync points take 25-90 us after the last rank has
entered them, where the same call in a tight loop takes a few. This script
times that cost one candidate cause at a time. Each of ``--calls`` times,
every rank works for ``--work`` us (the kind of work: ``--kind``), the
**late rank** (the last one) ``--late`` us more, so that the others wait in
the call for that long; then every rank makes the call. Per row rank 0
prints medians over the calls (us) of:

- ``own``: the late rank's time in the call (it waits for nobody: what the
  call itself costs it);
- ``after``: the early ranks' exit less the late rank's entry (how long the
  call still holds a rank that has waited in it);
- ``again``: the late rank's time in the same call made once more at once
  (a call right after a call).

``--kind``: ``numpy`` (sums of 1 MB, going round ``--touch`` MB, 3.2 by
default, as an SPH pass streams memory; the last stretch in short passes over
32 kB, to end on time),
``spin`` (a bare Python loop), ``sleep`` (the core idles: ``time.sleep``).
``--wait``: how an early rank waits for the late one, ``block`` (in the
blocking call) or ``test`` (the nonblocking call, polled with ``MPI_Test``
from Python, on every rank) or ``spin`` (a Python loop until the late rank's entry is due,
read from the shared clock, then the blocking call: the ranks enter
together). ``--calls-of``: ``Allreduce`` (one float64, preallocated
buffers), ``allreduce`` (a pickled Python float), ``psph`` (psph's
``MPICommunicator.allreduce`` of one float64, the watchdog's marks
included), ``Alltoallv`` / ``psph-alltoallv`` (``--bytes`` each way, raw
and through psph's ``alltoallv_bytes``: the domain update's), ``Sendrecv``
(8 bytes with the neighbour), ``Isend`` (8 bytes,
``Isend``/``Irecv`` then ``Waitall``), ``Sendrecv-bytes`` and
``Isend-bytes`` (the same with ``--bytes``), ``psph-marks`` and
``psph-marks-alltoallv`` (the bare ``Allreduce`` / ``Alltoallv`` inside psph's
marks: its clocks and the watchdog's, without psph's argument handling),
``Barrier``, ``shm`` (no MPI: a handshake through a shared-memory page, spun on in Python; 2 ranks),
``Iprobe`` (one ``MPI_Iprobe`` with no message to find: a pass of MPI's
progress engine, no peer) and ``numpy`` (three small NumPy operations: no
MPI, no peer), the last two to tell a cold code path from communication.

MPI settings (MPICH CVARs, ``MPI4PY_RC_THREAD_LEVEL``) are set in the
environment of the ``mpiexec`` command; ``--watchdog`` starts psph's
collective watchdog thread as a run does.

Usage::

    mpiexec -n 2 python scripts/bench_mpi_call_cost.py [--work 0 2000] \\
        [--late 0 200] [--kind numpy spin sleep] [--wait block test spin] \\
        [--calls-of Allreduce Sendrecv] [--calls 200] [--rounds 3] [--watchdog]
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import time
from typing import Any, Callable

import numpy as np

from psph.parallel.communicator import MPICommunicator

CALLS = ("Allreduce", "allreduce", "psph", "Sendrecv", "Isend", "Barrier", "Alltoallv",
         "psph-alltoallv", "Sendrecv-bytes", "Isend-bytes", "psph-marks", "psph-marks-alltoallv",
         "shm", "Iprobe", "numpy")
#: calls that wait for no peer (their "after" means nothing)
LOCAL = ("Iprobe", "numpy")
KINDS = ("numpy", "spin", "sleep")
WAITS = ("block", "test", "spin")


#: float64 values of one pass of the numpy work (1 MB)
CHUNK = 131072
_cursor = [0]


def work_buffer(rank: int, n: int, huge: bool) -> np.ndarray:
    """``n`` random float64 for the numpy work, in huge pages or not (NumPy
    advises the kernel to use huge pages for arrays of 4 MB or more)."""
    from numpy._core import multiarray

    multiarray._set_madvise_hugepage(huge)  # type: ignore[attr-defined]
    base = np.empty(max(n, (5 << 20) // 8) if huge else n)
    base[:] = np.random.default_rng(rank).random(base.size)
    return base[:n]


def work_until(deadline: float, kind: str, junk: np.ndarray) -> None:
    """Busy (or, ``sleep``, idle) until the clock reads ``deadline``."""
    if kind == "numpy":
        while time.perf_counter() < deadline - 600e-6:
            at = _cursor[0]  # (1 MB passes, going round the whole of ``junk``)
            junk[at:at + CHUNK].sum()
            _cursor[0] = at + CHUNK if at + 2 * CHUNK <= junk.size else 0
        while time.perf_counter() < deadline - 30e-6:
            junk[:4096].sum()  # (the last stretch in short passes, to end on time)
    elif kind == "sleep":
        left = deadline - time.perf_counter() - 100e-6
        if left > 0:
            time.sleep(left)
    while time.perf_counter() < deadline:
        pass


def shared_flag_exchange(comm: MPICommunicator) -> Callable[[], None]:
    """A 2-rank handshake without MPI: each rank writes a counter into its
    own cache line of a shared ``/dev/shm`` file, then spins in Python until
    the other's counter has caught up (what MPI's shared-memory transport
    does at its core, without MPI)."""
    if comm.size != 2:
        raise SystemExit("--calls-of shm: 2 ranks only")
    path = f"/dev/shm/psph_bench_mpi_call_cost_{comm.mpi_comm.bcast(time.time_ns(), root=0)}"
    if comm.rank == 0:
        np.zeros(32, dtype=np.int64).tofile(path)
    comm.mpi_comm.Barrier()
    flags = np.memmap(path, dtype=np.int64, mode="r+", shape=(32,))
    comm.mpi_comm.Barrier()
    if comm.rank == 0:
        os.unlink(path)
    mine, theirs = (0, 16) if comm.rank == 0 else (16, 0)
    count = [0]

    def exchange() -> None:
        count[0] += 1
        n = count[0]
        flags[mine] = n
        while flags[theirs] < n:
            pass
    return exchange


def make_call(comm: MPICommunicator, name: str, nbytes: int = 32000
              ) -> tuple[Callable[[], None], Callable[[], Any]]:
    """(the blocking call, the nonblocking call returning a request)."""
    MPI, raw = comm.MPI, comm.mpi_comm
    rank, size = comm.rank, comm.size
    send, recv = np.zeros(1), np.zeros(1)
    right, left = (rank + 1) % size, (rank - 1) % size
    if name == "Allreduce":
        return (lambda: raw.Allreduce(send, recv, op=MPI.MAX),
                lambda: raw.Iallreduce(send, recv, op=MPI.MAX))
    if name == "allreduce":
        return (lambda: raw.allreduce(1.0, op=MPI.MAX),
                lambda: raw.Iallreduce(send, recv, op=MPI.MAX))
    if name == "psph":
        return (lambda: comm.allreduce(send, "max"),
                lambda: raw.Iallreduce(send, recv, op=MPI.MAX))
    if name == "psph-marks":  # psph's marks (clock, watchdog) around the bare call
        def marked() -> None:
            t0 = comm._tic()
            raw.Allreduce(send, recv, op=MPI.MAX)
            comm._toc(t0)
        return marked, lambda: raw.Iallreduce(send, recv, op=MPI.MAX)
    if name == "Sendrecv":
        return (lambda: raw.Sendrecv(send, right, 5, recv, left, 5),
                lambda: MPI.Request  # (no single request: not used with --wait test)
                )
    if name == "Isend":
        def post() -> Any:
            return [raw.Irecv(recv, left, 6), raw.Isend(send, right, 6)]
        return (lambda: MPI.Request.Waitall(post()), post)
    if name == "Barrier":
        return raw.Barrier, raw.Ibarrier
    if name in ("Sendrecv-bytes", "Isend-bytes"):
        sbytes = np.zeros(nbytes, dtype=np.uint8)
        rbytes = np.empty_like(sbytes)
        if name == "Sendrecv-bytes":
            return (lambda: raw.Sendrecv(sbytes, right, 7, rbytes, left, 7)), lambda: None

        def post_bytes() -> Any:
            return [raw.Irecv(rbytes, left, 8), raw.Isend(sbytes, right, 8)]
        return (lambda: MPI.Request.Waitall(post_bytes())), post_bytes
    if name in ("Alltoallv", "psph-alltoallv", "psph-marks-alltoallv"):
        counts = [0 if q == rank else nbytes for q in range(size)]
        displs = np.concatenate([[0], np.cumsum(counts)[:-1]]).tolist()
        sbuf = np.zeros(sum(counts), dtype=np.uint8)
        rbuf = np.empty_like(sbuf)
        spec = [(sbuf, (counts, displs), MPI.BYTE), (rbuf, (counts, displs), MPI.BYTE)]
        if name == "psph-alltoallv":
            layout = (counts, displs)
            return (lambda: comm.alltoallv_bytes(sbuf, layout, rbuf, layout),
                    lambda: raw.Ialltoallv(*spec))
        if name == "psph-marks-alltoallv":
            def marked_exchange() -> None:
                t0 = comm._tic()
                raw.Alltoallv(*spec)
                comm._toc(t0)
            return marked_exchange, lambda: raw.Ialltoallv(*spec)
        return (lambda: raw.Alltoallv(*spec)), lambda: raw.Ialltoallv(*spec)
    if name == "shm":
        return shared_flag_exchange(comm), lambda: None
    if name == "Iprobe":  # no message: one pass of MPI's progress engine, no peer
        def probe() -> None:
            raw.Iprobe(MPI.ANY_SOURCE, 9999)
        return probe, lambda: None
    if name == "numpy":  # no MPI, no peer: a few small NumPy operations
        def small() -> None:
            np.add(send, 1.0, out=recv)
            np.maximum(recv, send, out=recv)
            float(recv[0])
        return small, lambda: None
    raise ValueError(f"unknown call {name!r}: one of {', '.join(CALLS)}")


def measure(comm: MPICommunicator, name: str, work_us: float, late_us: float, kind: str,
            wait: str, calls: int, junk: np.ndarray, nbytes: int = 32000
            ) -> tuple[float, float, float] | None:
    """(own, after, again) medians in us on rank 0; None elsewhere."""
    MPI = comm.MPI
    blocking, post = make_call(comm, name, nbytes)
    late_rank = comm.size - 1
    is_late = comm.rank == late_rank
    if wait == "test" and name in ("Sendrecv", "Sendrecv-bytes", "allreduce", "shm", "Iprobe",
                                   "numpy"):
        # (no nonblocking form: mpi4py's pickled allreduce is no MPI_Allreduce)
        wait = "block"
    entry, exit_, again = np.empty(calls), np.empty(calls), np.empty(calls)
    comm.mpi_comm.Barrier()
    start = time.perf_counter()
    for i in range(calls):
        work_until(start + work_us * 1e-6, kind, junk)
        if is_late:
            work_until(start + (work_us + late_us) * 1e-6, kind, junk)
        elif wait == "spin":  # in Python until the late rank is due, then in MPI together
            work_until(start + (work_us + late_us) * 1e-6, "spin", junk)
        entry[i] = t = time.perf_counter()
        if wait == "test":  # (every rank: a nonblocking collective matches no blocking one)
            reqs = post()
            reqs = reqs if isinstance(reqs, list) else [reqs]
            while not MPI.Request.Testall(reqs):
                pass
        else:
            blocking()
        exit_[i] = t1 = time.perf_counter()
        blocking()
        again[i] = time.perf_counter() - t1
        del t
        start = time.perf_counter()
    every: Any = comm.mpi_comm.gather((entry, exit_, again), root=0)
    if comm.rank != 0:
        return None
    late_entry, late_exit, late_again = every[late_rank]
    own = np.median(late_exit - late_entry) * 1e6
    after = np.median(np.concatenate([x - late_entry for r, (_, x, _) in enumerate(every)
                                      if r != late_rank])) * 1e6
    return float(own), float(after), float(np.median(late_again) * 1e6)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--work", type=float, nargs="+", default=[0.0, 2000.0],
                   help="us of work before each call")
    p.add_argument("--late", type=float, nargs="+", default=[200.0],
                   help="us the late rank works more")
    p.add_argument("--kind", nargs="+", default=["numpy"], choices=KINDS)
    p.add_argument("--wait", nargs="+", default=["block"], choices=WAITS)
    p.add_argument("--calls-of", nargs="+", default=["Allreduce"], choices=CALLS)
    p.add_argument("--calls", type=int, default=200)
    p.add_argument("--touch", type=float, default=3.2, help="MB the numpy work streams")
    p.add_argument("--pages", choices=("small", "huge"), default="small",
                   help="the numpy work's buffer in 4 kB pages (NumPy's own "
                        "transparent-huge-page advice off) or in huge pages (advised)")
    p.add_argument("--bytes", type=int, default=32000,
                   help="bytes each way of Alltoallv, psph-alltoallv, *-bytes")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--watchdog", action="store_true", help="start psph's watchdog thread")
    args = p.parse_args()
    comm = MPICommunicator()
    if comm.size < 2:
        raise SystemExit("bench_mpi_call_cost: run it under mpiexec -n 2")
    if args.watchdog:
        comm.start_watchdog()
    junk = work_buffer(comm.rank, max(4096, int(args.touch * 1e6 / 8)), args.pages == "huge")
    rows: dict[tuple[Any, ...], list[tuple[float, float, float]]] = {}
    combos = list(itertools.product(args.calls_of, args.kind, args.wait, args.work, args.late))
    for _ in range(args.rounds):
        for combo in combos:
            got = measure(comm, combo[0], combo[3], combo[4], combo[1], combo[2],
                          args.calls, junk, args.bytes)
            if got is not None:
                rows.setdefault(combo, []).append(got)
    if comm.rank == 0:
        level = {comm.MPI.THREAD_SINGLE: "single", comm.MPI.THREAD_FUNNELED: "funneled",
                 comm.MPI.THREAD_SERIALIZED: "serialized",
                 comm.MPI.THREAD_MULTIPLE: "multiple"}[comm.MPI.Query_thread()]
        print(f"{comm.size} ranks, thread level {level}, numpy work over {args.touch:g} MB "
              f"({args.pages} pages), "
              f"watchdog "
              f"{'on' if comm.watchdog else 'off'}; {args.calls} calls x {args.rounds} "
              "rounds; us, medians over calls, then over rounds (own / after / again)")
        for (name, kind, wait, work, late), vals in rows.items():
            own, after, again = (statistics.median(v[k] for v in vals) for k in range(3))
            spread = f"{min(v[0] for v in vals):.1f}-{max(v[0] for v in vals):.1f}"
            shown = "     -" if name in LOCAL else f"{after:6.1f}"
            print(f"  {name:9s} {kind:5s} wait {wait:5s} work {work:6.0f} late {late:5.0f}: "
                  f"own {own:6.1f} ({spread})  after {shown}  again {again:6.1f}")
    comm.mpi_comm.Barrier()


if __name__ == "__main__":
    main()
