"""A small communicator API over MPI, with a serial stand-in.

:func:`get_communicator` returns an :class:`MPICommunicator` (MPI's
``COMM_WORLD`` through mpi4py) when mpi4py imports, and a
:class:`SerialCommunicator` (rank 0 of 1) otherwise, so the same script runs
under ``python`` and under ``mpiexec -n N python``. Setting the environment
variable ``PSPH_NO_MPI=1`` forces the serial communicator.

Both classes have the same methods. Python objects go through mpi4py's
pickling (lowercase) methods; numpy arrays through its buffer (uppercase)
methods. Every call adds its wall time to ``comm_time`` and the bytes it sends
to other ranks to ``bytes_sent``, which the parallel manager reports.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from typing import Any, Callable, ContextManager, List, Protocol, Sequence, Tuple

import numpy as np

from psph.base import reduce_array

#: Reduction operations understood by :meth:`allreduce`.
OPS = ("sum", "prod", "max", "min")
#: the most bytes one round of :meth:`gatherv_flat` moves to the root (far
#: below 2**31: MPI counts and displacements are C ints)
GATHER_PIECE_BYTES = 2**30
#: the largest count or displacement an MPI call takes (a C ``int``); MPI-4
#: libraries have large-count calls, but MPI-3 ones (Open MPI 4, still usual
#: on clusters) make mpi4py refuse anything larger (OverflowError)
MAX_MPI_COUNT = 2**31 - 1


def byte_layout_unit(counts: Sequence[int], displs: Sequence[int]) -> int:
    """The number of bytes to count in, for an exchange of ``counts`` bytes
    at byte offsets ``displs``: 1 while every count and displacement fits an MPI count,
    else their greatest common divisor (a record's or a value's size at
    least), so that they do; a layout that no unit brings under
    :data:`MAX_MPI_COUNT` is an error naming its size.

    Each rank may count in its own unit: ``k`` items of a contiguous type of
    ``u`` bytes match ``k u`` bytes on the other side (MPI matches type
    signatures, not types), so no rank has to agree with another."""
    largest = max([0, *counts, *displs])
    if largest <= MAX_MPI_COUNT:
        return 1
    unit = int(np.gcd.reduce(np.asarray([*counts, *displs], dtype=np.int64)))
    if unit == 0 or largest // unit > MAX_MPI_COUNT:
        raise OverflowError(f"an exchange with a count or offset of {largest} bytes cannot be "
                            f"counted in MPI's C int: its pieces have no common size above "
                            f"{unit} bytes")
    return unit


#: the tag of :meth:`MPICommunicator.ialltoallv_bytes`'s messages (a pair of
#: ranks' messages of one tag arrive in the order sent, and nothing else of
#: psph's sends with it)
_EXCHANGE_TAG = 7320


def _pieces(start: int, count: int) -> list[tuple[int, int]]:
    """``(offset, bytes)`` of the messages that carry ``count`` bytes from
    ``start``: none for 0, else pieces of at most :data:`MAX_MPI_COUNT`
    (messages of one source and tag arrive in the order sent)."""
    step = MAX_MPI_COUNT
    return [(start + k, min(step, count - k)) for k in range(0, count, step)]


def _check_op(op: str) -> None:
    if op not in OPS:
        raise ValueError(f"communicator: unknown reduction {op!r}; use one of {list(OPS)}")


def _split(flat: np.ndarray, counts: np.ndarray) -> list[np.ndarray]:
    """Split ``flat`` into consecutive pieces of the given lengths."""
    edges = np.concatenate([[0], np.cumsum(counts)])
    return [flat[edges[i]:edges[i + 1]] for i in range(len(counts))]


def _flatten_buffers(buffers: Sequence[np.ndarray], size: int
                     ) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """Concatenate per-rank buffers (same dtype and trailing shape) into one."""
    if len(buffers) != size:
        raise ValueError(f"alltoallv: got {len(buffers)} send buffers for {size} ranks")
    arrays = [np.asarray(b) for b in buffers]
    dtypes = {a.dtype for a in arrays}
    if len(dtypes) != 1:
        raise TypeError(f"alltoallv: send buffers have different dtypes {sorted(map(str, dtypes))}")
    tails = {a.shape[1:] for a in arrays if a.ndim}
    if len(tails) > 1:
        raise ValueError(f"alltoallv: send buffers have different trailing shapes {tails}")
    tail = next(iter(tails), ())
    flat = np.concatenate([a.ravel() for a in arrays]) if arrays else np.empty(0)
    counts = np.array([a.size for a in arrays], dtype=np.int64)
    return np.ascontiguousarray(flat), counts, tail


#: per-rank byte counts and displacements of one side of an all-to-all
ByteLayout = Tuple[List[int], List[int]]


class _Timed:
    """Bookkeeping shared by both communicators.

    A step's *phases* are its stretches of work between two collectives:
    every rank waits at each collective for the slowest rank of the phase
    before it (the load balancer weighs them apart). While
    :attr:`phase_marks` is a list (:meth:`start_phases`), every outermost
    collective appends its entry and exit clocks to it.
    """

    def __init__(self) -> None:
        self.comm_time = 0.0
        self.bytes_sent = 0
        #: the entry and exit clocks of the collectives since
        #: :meth:`start_phases` (None: not recorded)
        self.phase_marks: list[float] | None = None
        self._depth = 0

    def start_phases(self) -> None:
        """Record the collectives' clocks from now on (see :meth:`take_phases`)."""
        if self.phase_marks is None:
            self.phase_marks = []
        else:
            self.phase_marks.clear()
        self._depth = 0

    def phase(self) -> int:
        """The phase the caller is in: the collectives made since the last
        :meth:`start_phases` or :meth:`take_phases` (0 when not recording)."""
        marks = self.phase_marks
        return len(marks) // 2 if marks is not None else 0

    def take_phases(self, start: float, end: float) -> list[float]:
        """The seconds of work of each phase between the clocks ``start``
        and ``end`` (perf_counter): from ``start`` to the first collective's
        entry, between one collective's exit and the next one's entry, and
        from the last exit to ``end``. The record starts again, empty."""
        marks = self.phase_marks
        if marks is None:
            return [end - start]
        out = [end - start] if not marks else \
            [marks[0] - start] + [marks[i + 1] - marks[i] for i in range(1, len(marks) - 1, 2)] \
            + [end - marks[-1]]
        marks.clear()
        return out


class SerialCommunicator(_Timed):
    """The communicator of a run without MPI: rank 0 of 1.

    Every collective returns what a one-rank MPI run would.
    """

    rank = 0
    size = 1
    is_parallel = False
    #: no collective watchdog in a serial run
    watchdog = None

    def start_watchdog(self, timeout: float | None = None) -> None:
        """Nothing to watch in a serial run."""
        return None

    def barrier(self) -> None:
        """Nothing to wait for."""

    def bcast(self, obj: Any, root: int = 0) -> Any:
        """Return ``obj``."""
        return obj

    def allreduce(self, value: Any, op: str = "sum") -> Any:
        """Return ``value`` (a copy for arrays)."""
        _check_op(op)
        if isinstance(value, np.ndarray):
            return value.copy()
        return value

    def allgather(self, obj: Any) -> list[Any]:
        """Return ``[obj]``."""
        return [obj]

    def gather(self, obj: Any, root: int = 0) -> list[Any]:
        """Return ``[obj]``."""
        return [obj]

    def exscan_sum(self, value: int) -> int:
        """The sum over lower ranks: 0."""
        return 0

    def split(self, color: int) -> "SerialCommunicator":
        """A communicator of the ranks with the same ``color``: this one."""
        return SerialCommunicator()

    def send(self, obj: Any, dest: int, tag: int = 0) -> None:
        """Point-to-point messages need a second rank."""
        raise ValueError(f"send: a serial run has no rank {dest} to send to")

    def recv(self, source: int, tag: int = 0) -> Any:
        """Point-to-point messages need a second rank."""
        raise ValueError(f"recv: a serial run has no rank {source} to receive from")

    def alltoall(self, objs: Sequence[Any]) -> list[Any]:
        """Return ``list(objs)`` (one object, for rank 0)."""
        if len(objs) != 1:
            raise ValueError(f"alltoall: got {len(objs)} objects for 1 rank")
        return list(objs)

    def alltoallv(self, send_buffers: Sequence[np.ndarray]) -> list[np.ndarray]:
        """Return a copy of the one buffer (sent to oneself)."""
        flat, counts, tail = _flatten_buffers(send_buffers, 1)
        return [flat.copy().reshape((-1,) + tail)]

    def alltoallv_flat(self, sendbuf: np.ndarray, sendcounts: Sequence[int] | np.ndarray,
                       recvcounts: Sequence[int] | np.ndarray | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Return a copy of the first ``sendcounts[0]`` items and the counts."""
        counts = np.asarray(sendcounts, dtype=np.int64)
        if counts.size != 1:
            raise ValueError(f"alltoallv_flat: got {counts.size} send counts for 1 rank")
        return np.array(np.asarray(sendbuf)[:counts[0]], copy=True), counts.copy()

    def alltoallv_bytes(self, sendbuf: np.ndarray, send_layout: ByteLayout,
                        recvbuf: np.ndarray, recv_layout: ByteLayout) -> None:
        """Copy this rank's block of ``sendbuf`` into ``recvbuf``."""
        (sc, sd), (rc, rd) = send_layout, recv_layout
        if sc[0] != rc[0]:
            raise ValueError(f"alltoallv_bytes: sending {sc[0]} bytes to oneself but "
                             f"expecting {rc[0]}")
        recvbuf[rd[0]:rd[0] + rc[0]] = sendbuf[sd[0]:sd[0] + sc[0]]

    def ialltoallv_bytes(self, sendbuf: np.ndarray, send_layout: ByteLayout,
                         recvbuf: np.ndarray, recv_layout: ByteLayout) -> Any:
        """:meth:`alltoallv_bytes`, done at once (nothing to wait for)."""
        self.alltoallv_bytes(sendbuf, send_layout, recvbuf, recv_layout)
        return None

    def test_exchange(self, request: Any) -> bool:
        """True: a serial exchange is complete when posted."""
        return True

    def wait_exchange(self, request: Any) -> None:
        """Nothing to wait for."""

    def gatherv_flat(self, sendbuf: np.ndarray, root: int = 0,
                     max_bytes: int = GATHER_PIECE_BYTES) -> tuple[np.ndarray, np.ndarray]:
        """Return a copy of ``sendbuf`` and its length."""
        buf = np.asarray(sendbuf)
        return buf.copy(), np.array([buf.size], dtype=np.int64)

    def abort(self, message: str = "", code: int = 1) -> None:
        """Print ``message`` to stderr and exit with ``code``."""
        if message:
            sys.stderr.write(message.rstrip("\n") + "\n")
            sys.stderr.flush()
        raise SystemExit(code)

    def wtime(self) -> float:
        return time.perf_counter()


#: seconds MPI Abort has to end the job before the rank is ended from outside
ABORT_GRACE = 10.0

_BEFORE_ABORT: list[Callable[[], object]] = []


def call_before_abort(clean_up: Callable[[], object]) -> None:
    """Run ``clean_up()`` (once registered, each time) when this rank ends
    the job with MPI Abort: MPI then kills every rank at once, so a rank
    holding a half-written file's name must remove it first (the output
    writer's hidden temporary files, :mod:`psph.solver.io.atomic`)."""
    if clean_up not in _BEFORE_ABORT:
        _BEFORE_ABORT.append(clean_up)


def run_before_abort() -> None:
    """The :func:`call_before_abort` clean-ups; their errors are ignored
    (the job is ending: a clean-up must not stop the abort)."""
    for clean_up in list(_BEFORE_ABORT):
        try:
            clean_up()
        except Exception:  # noqa: BLE001, S110
            pass


class MPICommunicator(_Timed):
    """The communicator API over an mpi4py communicator (``COMM_WORLD`` by default).

    Parameters
    ----------
    mpi_comm
        An ``mpi4py.MPI.Comm``; ``MPI.COMM_WORLD`` when None.
    """

    is_parallel: bool

    def __init__(self, mpi_comm: Any = None) -> None:
        super().__init__()
        from mpi4py import MPI

        self.MPI = MPI
        self.mpi_comm = MPI.COMM_WORLD if mpi_comm is None else mpi_comm
        self.rank = self.mpi_comm.Get_rank()
        self.size = self.mpi_comm.Get_size()
        self.is_parallel = self.size > 1
        self._ops = {"sum": MPI.SUM, "prod": MPI.PROD, "max": MPI.MAX, "min": MPI.MIN}
        #: the :class:`psph.parallel.watchdog.Watchdog` of this communicator, if any
        self.watchdog: Any = None

    def start_watchdog(self, timeout: float | None = None) -> Any:
        """Watch this communicator's collectives (collective; see
        :mod:`psph.parallel.watchdog`). Returns the watchdog (None when MPI
        was not initialised with ``MPI_THREAD_MULTIPLE`` or the run is serial)."""
        if self.watchdog is None and self.is_parallel and \
                self.MPI.Query_thread() >= self.MPI.THREAD_MULTIPLE:
            from .watchdog import Watchdog
            self.watchdog = Watchdog(self, timeout)
        elif self.watchdog is not None and timeout is not None:
            self.watchdog.timeout = float(timeout)
        return self.watchdog

    def _tic(self, collective: bool = True) -> float:
        if self.watchdog is not None:
            self.watchdog.enter(collective)
        now = time.perf_counter()
        if self.phase_marks is not None:
            if self._depth == 0:  # (a call inside another is part of it)
                self.phase_marks.append(now)
            self._depth += 1
        return now

    def _toc(self, t0: float) -> None:
        if self.watchdog is not None:
            self.watchdog.leave()
        now = time.perf_counter()
        self.comm_time += now - t0
        if self.phase_marks is not None and self._depth > 0:
            self._depth -= 1
            if self._depth == 0:
                self.phase_marks.append(now)

    def barrier(self) -> None:
        """Wait for all ranks."""
        t0 = self._tic()
        self.mpi_comm.Barrier()
        self._toc(t0)

    def bcast(self, obj: Any, root: int = 0) -> Any:
        """Rank ``root``'s ``obj``, on every rank."""
        t0 = self._tic()
        out = self.mpi_comm.bcast(obj, root=root)
        self._toc(t0)
        return out

    def allreduce(self, value: Any, op: str = "sum") -> Any:
        """Combine ``value`` over all ranks with ``op`` ('sum', 'prod', 'max', 'min').

        numpy arrays (and numpy scalars) are reduced elementwise with MPI's
        buffer ``Allreduce`` and come back as the same type; Python scalars
        come back as Python scalars.
        """
        _check_op(op)
        t0 = self._tic()
        if isinstance(value, (np.ndarray, np.generic)):
            send = np.asarray(value)  # (ascontiguousarray would make 0-d arrays 1-d)
            if not send.flags.c_contiguous:
                send = send.copy()
            recv = np.empty_like(send)
            self.mpi_comm.Allreduce(send, recv, op=self._ops[op])
            out: Any = recv if isinstance(value, np.ndarray) else recv[()]
        elif type(value) in (float, int, bool) and not (type(value) is int and
                                                         abs(value) >= 2**62):
            # Python numbers through the buffer path too: mpi4py's pickling
            # allreduce keeps the GIL while it waits, which would silence
            # the watchdog thread.
            kind = float if type(value) is float else int
            send = np.array(value, dtype=np.float64 if kind is float else np.int64)
            recv = np.empty_like(send)
            self.mpi_comm.Allreduce(send, recv, op=self._ops[op])
            number: float | int | bool = kind(recv[()])
            if type(value) is bool and op in ("max", "min"):
                number = bool(number)
            out = number
        else:
            out = self.mpi_comm.allreduce(value, op=self._ops[op])
        self._toc(t0)
        return out

    def allgather(self, obj: Any) -> list[Any]:
        """The list of every rank's ``obj``, on every rank."""
        t0 = self._tic()
        out = self.mpi_comm.allgather(obj)
        self._toc(t0)
        return out

    def gather(self, obj: Any, root: int = 0) -> list[Any] | None:
        """The list of every rank's ``obj`` on ``root``; None elsewhere."""
        t0 = self._tic()
        out = self.mpi_comm.gather(obj, root=root)
        self._toc(t0)
        return out

    def exscan_sum(self, value: int) -> int:
        """The sum of ``value`` over the ranks below this one (0 on rank 0)."""
        t0 = self._tic()
        out = self.mpi_comm.exscan(int(value), op=self.MPI.SUM)
        self._toc(t0)
        return 0 if out is None else int(out)

    def split(self, color: int) -> "MPICommunicator":
        """A new communicator of the ranks that pass the same ``color``
        (collective; ranks keep their order)."""
        return MPICommunicator(self.mpi_comm.Split(int(color), self.rank))

    def send(self, obj: Any, dest: int, tag: int = 0) -> None:
        """Send a small Python object to rank ``dest`` (pickled; blocking)."""
        t0 = self._tic(collective=False)
        self.mpi_comm.send(obj, dest=dest, tag=tag)
        self._toc(t0)

    def recv(self, source: int, tag: int = 0) -> Any:
        """Receive the object that rank ``source`` sent with :meth:`send`."""
        t0 = self._tic(collective=False)
        out = self.mpi_comm.recv(source=source, tag=tag)
        self._toc(t0)
        return out

    def alltoall(self, objs: Sequence[Any]) -> list[Any]:
        """Send ``objs[q]`` to rank q; return the objects received, by source."""
        if len(objs) != self.size:
            raise ValueError(f"alltoall: got {len(objs)} objects for {self.size} ranks")
        t0 = self._tic()
        out = self.mpi_comm.alltoall(list(objs))
        self._toc(t0)
        return out

    def alltoallv(self, send_buffers: Sequence[np.ndarray]) -> list[np.ndarray]:
        """Send ``send_buffers[q]`` to rank q; return the buffers received, by source.

        All ranks must send buffers of one dtype and one trailing shape
        (``(n, *tail)``); the received buffers have that dtype and shape.
        """
        flat, counts, tail = _flatten_buffers(send_buffers, self.size)
        recv, rcounts = self.alltoallv_flat(flat, counts)
        width = int(np.prod(tail)) if tail else 1
        return [piece.reshape((-1,) + tail) if width else piece
                for piece in _split(recv, rcounts)]

    def alltoallv_flat(self, sendbuf: np.ndarray, sendcounts: Sequence[int] | np.ndarray,
                       recvcounts: Sequence[int] | np.ndarray | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
        """All-to-all of one contiguous buffer grouped by destination rank.

        Parameters
        ----------
        sendbuf
            1-D array; items ``[sum(sendcounts[:q]), sum(sendcounts[:q+1]))``
            go to rank q.
        sendcounts
            Items for each rank.
        recvcounts
            Items expected from each rank, when already known (saves one
            all-to-all of the counts).

        Returns
        -------
        recvbuf, recvcounts
            The items received, grouped by source rank, and their counts.
        """
        buf = np.ascontiguousarray(sendbuf).ravel()
        counts = np.asarray(sendcounts, dtype=np.int64)
        if counts.size != self.size:
            raise ValueError(f"alltoallv_flat: got {counts.size} send counts for "
                             f"{self.size} ranks")
        if counts.sum() > buf.size:
            raise ValueError(f"alltoallv_flat: send counts add up to {counts.sum()} but the "
                             f"buffer has {buf.size} items")
        t0 = self._tic()
        if recvcounts is None:
            rcounts = np.empty(self.size, dtype=np.int64)
            self.mpi_comm.Alltoall(counts, rcounts)
        else:
            rcounts = np.asarray(recvcounts, dtype=np.int64)
        item = buf.dtype.itemsize
        recv = np.empty(int(rcounts.sum()), dtype=buf.dtype)
        sb, rb = counts * item, rcounts * item
        sd = np.concatenate([[0], np.cumsum(sb)[:-1]])
        rd = np.concatenate([[0], np.cumsum(rb)[:-1]])
        self._alltoallv_bytes(buf.view(np.uint8), (sb.tolist(), sd.tolist()),
                              recv.view(np.uint8), (rb.tolist(), rd.tolist()))
        self.bytes_sent += int(sb.sum() - sb[self.rank])
        self._toc(t0)
        return recv, rcounts

    def alltoallv_bytes(self, sendbuf: np.ndarray, send_layout: ByteLayout,
                        recvbuf: np.ndarray, recv_layout: ByteLayout) -> None:
        """All-to-all of raw bytes with layouts known on both sides.

        The cheapest exchange, for a pattern repeated every step (halo
        refreshes): no counts are exchanged and nothing is allocated.

        Parameters
        ----------
        sendbuf, recvbuf
            Contiguous uint8 buffers.
        send_layout, recv_layout
            ``(counts, displacements)`` in bytes, one per rank (lists of int).
        """
        t0 = self._tic()
        self._alltoallv_bytes(sendbuf, send_layout, recvbuf, recv_layout)
        self.bytes_sent += sum(send_layout[0]) - send_layout[0][self.rank]
        self._toc(t0)

    def ialltoallv_bytes(self, sendbuf: np.ndarray, send_layout: ByteLayout,
                         recvbuf: np.ndarray, recv_layout: ByteLayout) -> Any:
        """:meth:`alltoallv_bytes` posted, not waited for: the exchange travels
        while this rank works on, and :meth:`wait_exchange` completes it
        (until then neither buffer may be touched). Collective: every rank
        posts it, and waits for it, in the same order among its other
        collectives. Returns the request.

        Made of point-to-point ``Isend``/``Irecv`` to and from the ranks with
        bytes to exchange (this rank's own block is copied at once), not
        ``MPI_Ialltoallv``: MPICH moves a non-blocking collective on only
        inside MPI calls, so its data would wait for the receiver's wait,
        whereas a message within the eager limit leaves at its ``Isend``
        (docs/performance.md, "Two ranks: the walls' refresh overlapped").
        A block larger than an MPI count goes in pieces
        (:func:`_pieces`), which both sides cut alike."""
        t0 = self._tic()
        (sc, sd), (rc, rd) = send_layout, recv_layout
        me, comm = self.rank, self.mpi_comm
        if sc[me] != rc[me]:
            raise ValueError(f"ialltoallv_bytes: sending {sc[me]} bytes to this rank "
                             f"but expecting {rc[me]}")
        byte = self.MPI.BYTE
        requests: list[Any] = [
            comm.Irecv([recvbuf[start:start + n], byte], source=q, tag=_EXCHANGE_TAG)
            for q in range(self.size) if q != me for start, n in _pieces(rd[q], rc[q])]
        requests += [
            comm.Isend([sendbuf[start:start + n], byte], dest=q, tag=_EXCHANGE_TAG)
            for q in range(self.size) if q != me for start, n in _pieces(sd[q], sc[q])]
        recvbuf[rd[me]:rd[me] + rc[me]] = sendbuf[sd[me]:sd[me] + sc[me]]
        self.bytes_sent += sum(sc) - sc[self.rank]
        self._toc(t0)
        return requests

    def test_exchange(self, request: Any) -> bool:
        """Whether a posted exchange (:meth:`ialltoallv_bytes`) is complete
        (``MPI_Testall``, which also lets MPI move it on); local, not counted
        among the collectives."""
        return bool(self.MPI.Request.Testall(request))

    def wait_exchange(self, request: Any) -> None:
        """Complete a posted exchange (:meth:`ialltoallv_bytes`): a wait for
        the other ranks' messages, timed and watched as a collective."""
        t0 = self._tic()
        self.MPI.Request.Waitall(request)
        self._toc(t0)

    def _alltoallv_bytes(self, sendbuf: np.ndarray, send_layout: ByteLayout,
                         recvbuf: np.ndarray, recv_layout: ByteLayout) -> None:
        """``Alltoallv`` of bytes, counted in bytes while the counts fit a C
        int, else in a larger unit on either side (:func:`byte_layout_unit`),
        so totals beyond 2**31 bytes pass on MPI-3 libraries too."""
        args, types = self._byte_arguments(sendbuf, send_layout, recvbuf, recv_layout)
        try:
            self.mpi_comm.Alltoallv(*args)
        finally:
            for kind in types:
                kind.Free()

    def _byte_arguments(self, sendbuf: np.ndarray, send_layout: ByteLayout,
                        recvbuf: np.ndarray, recv_layout: ByteLayout
                        ) -> tuple[list[Any], list[Any]]:
        """The buffer arguments of an ``Alltoallv`` of bytes (see
        :meth:`_alltoallv_bytes`) and the datatypes made for them (to free)."""
        args = []
        types = []
        for buf, (counts, displs) in ((sendbuf, send_layout), (recvbuf, recv_layout)):
            unit = byte_layout_unit(counts, displs)
            if unit == 1:
                args.append([buf, (counts, displs), self.MPI.BYTE])
                continue
            kind = self.MPI.BYTE.Create_contiguous(unit).Commit()
            types.append(kind)
            args.append([buf, ([c // unit for c in counts], [d // unit for d in displs]),
                         kind])
        return args, types

    def gatherv_flat(self, sendbuf: np.ndarray, root: int = 0,
                     max_bytes: int = GATHER_PIECE_BYTES
                     ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Concatenate every rank's 1-D ``sendbuf`` (one dtype) on ``root``.

        ``root`` then holds everyone's data: for tests and small arrays only
        (psph's output and restart never gather). The data moves in rounds
        in which no rank sends more than ``max_bytes // size`` bytes, so no
        MPI count or displacement (C ints) can overflow, whatever the total.

        Returns the buffer and the counts per rank on ``root``, ``(None,
        None)`` elsewhere.
        """
        buf = np.ascontiguousarray(sendbuf).ravel()
        t0 = self._tic()
        counts = self.mpi_comm.allgather(int(buf.size))
        item = buf.dtype.itemsize
        piece = max(1, int(max_bytes) // (self.size * item))  # items per rank per round
        rounds = -(-max(counts) // piece) if max(counts) else 0
        mine = buf.view(np.uint8)
        recv = np.empty(sum(counts), dtype=buf.dtype) if self.rank == root else None
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        for k in range(rounds):
            lo = [min(c, k * piece) for c in counts]
            n = [min(c, (k + 1) * piece) - a for c, a in zip(counts, lo)]
            part = mine[lo[self.rank] * item:(lo[self.rank] + n[self.rank]) * item]
            if self.rank == root:
                assert recv is not None
                rb = [c * item for c in n]
                rd = np.concatenate([[0], np.cumsum(rb)[:-1]]).tolist()
                tmp = np.empty(sum(rb), dtype=np.uint8)
                self.mpi_comm.Gatherv(part, [tmp, (rb, rd), self.MPI.BYTE], root=root)
                flat = recv.view(np.uint8)
                for q in range(self.size):
                    at = (int(starts[q]) + lo[q]) * item
                    flat[at:at + rb[q]] = tmp[rd[q]:rd[q] + rb[q]]
            else:
                self.mpi_comm.Gatherv(part, None, root=root)
                self.bytes_sent += part.size
        self._toc(t0)
        if recv is None:
            return None, None
        return recv, np.asarray(counts, dtype=np.int64)

    def abort(self, message: str = "", code: int = 1) -> None:
        """Print ``message`` to stderr and end every rank of the job (MPI Abort),
        after the :func:`call_before_abort` clean-ups."""
        run_before_abort()
        if message:
            sys.stderr.write(message.rstrip("\n") + "\n")
        sys.stderr.flush()
        sys.stdout.flush()
        # MPI Abort that does not return (seen after a SIGTERM) would keep
        # the rank, and the job, for good: past ABORT_GRACE a watcher
        # process ends the rank, and mpiexec then the others.
        from ..base.process_deadline import end_process_unless_gone
        end_process_unless_gone(
            ABORT_GRACE, f"psph: rank {self.rank} of {self.size}: MPI Abort has not ended "
            f"the job within {ABORT_GRACE:g} s; the rank is ended from outside (and "
            "mpiexec then ends the other ranks)")
        # MPI_Abort makes the launcher kill every rank at once; give it a moment
        # to forward what this rank just printed, or the message can be lost.
        time.sleep(0.25)
        self.mpi_comm.Abort(code)

    def wtime(self) -> float:
        return self.MPI.Wtime()


class Communicator(Protocol):
    """What psph needs of a communicator (:class:`SerialCommunicator` and
    :class:`MPICommunicator` have it; so may a test's stand-in).

    ``rank`` and ``size`` say where this process is; ``comm_time`` and
    ``bytes_sent`` count the time and bytes of the calls. The collectives
    are the methods of :class:`MPICommunicator`, documented there.
    """

    rank: int
    size: int
    is_parallel: bool
    comm_time: float
    bytes_sent: int
    phase_marks: list[float] | None

    def start_phases(self) -> None: ...

    def phase(self) -> int: ...

    def take_phases(self, start: float, end: float) -> list[float]: ...

    def barrier(self) -> None: ...

    def bcast(self, obj: Any, root: int = 0) -> Any: ...

    def allreduce(self, value: Any, op: str = "sum") -> Any: ...

    def allgather(self, obj: Any) -> list[Any]: ...

    def gather(self, obj: Any, root: int = 0) -> list[Any] | None: ...

    def exscan_sum(self, value: int) -> int: ...

    def alltoall(self, objs: Sequence[Any]) -> list[Any]: ...

    def alltoallv(self, send_buffers: Sequence[np.ndarray]) -> list[np.ndarray]: ...

    def alltoallv_flat(self, sendbuf: np.ndarray, sendcounts: Sequence[int] | np.ndarray,
                       recvcounts: Sequence[int] | np.ndarray | None = None
                       ) -> tuple[np.ndarray, np.ndarray]: ...

    def alltoallv_bytes(self, sendbuf: np.ndarray, send_layout: ByteLayout,
                        recvbuf: np.ndarray, recv_layout: ByteLayout) -> None: ...

    def ialltoallv_bytes(self, sendbuf: np.ndarray, send_layout: ByteLayout,
                         recvbuf: np.ndarray, recv_layout: ByteLayout) -> Any: ...

    def test_exchange(self, request: Any) -> bool: ...

    def wait_exchange(self, request: Any) -> None: ...

    def gatherv_flat(self, sendbuf: np.ndarray, root: int = 0,
                     max_bytes: int = GATHER_PIECE_BYTES
                     ) -> tuple[np.ndarray | None, np.ndarray | None]: ...

    def abort(self, message: str = "", code: int = 1) -> None: ...

    def wtime(self) -> float: ...

    def start_watchdog(self, timeout: float | None = None) -> Any: ...

_COMM: Communicator | None = None


#: Environment variables that an MPI launcher gives the processes it starts
#: (MPICH's Hydra and Intel MPI: PMI_*; PMIx launchers such as Open MPI's
#: prterun and Slurm's srun --mpi=pmix: PMIX_RANK; Open MPI: OMPI_COMM_WORLD_*;
#: MVAPICH2: MV2_COMM_WORLD_*; Slurm job steps: SLURM_PROCID; Cray: ALPS_APP_PE,
#: PALS_RANKID).
LAUNCHER_VARIABLES = ("PMI_RANK", "PMI_SIZE", "PMI_FD", "PMIX_RANK", "OMPI_COMM_WORLD_SIZE",
                      "OMPI_COMM_WORLD_RANK", "MV2_COMM_WORLD_SIZE", "SLURM_PROCID",
                      "ALPS_APP_PE", "PALS_RANKID")


def launched_by_mpi() -> bool:
    """True when an MPI launcher started this process (or ``PSPH_MPI=1``)."""
    if os.environ.get("PSPH_MPI", "") not in ("", "0"):
        return True
    return any(name in os.environ for name in LAUNCHER_VARIABLES)


def _watch_start() -> ContextManager[Any]:
    """The watcher of MPI's start-up, when this process has not started MPI
    yet (the user's script may have imported ``mpi4py.MPI`` itself)."""
    if "mpi4py.MPI" in sys.modules:
        return contextlib.nullcontext()
    from .start_watch import watch_mpi_start  # not imported by serial runs
    return watch_mpi_start()


def get_communicator() -> Communicator:
    """This process's communicator (created once, then reused).

    An :class:`MPICommunicator` over ``COMM_WORLD`` when an MPI launcher
    started the process (:func:`launched_by_mpi`) and mpi4py imports, else a
    :class:`SerialCommunicator`. ``PSPH_NO_MPI=1`` forces the serial one,
    ``PSPH_MPI=1`` MPI without a launcher's variables. A process that no
    launcher started would be a one-rank MPI job anyway; not importing
    mpi4py there saves initialising MPI (about 0.1 s of every serial start).

    Under a launcher, MPI's start-up is watched (:mod:`psph.parallel.start_watch`):
    a rank still waiting in it after ``PSPH_MPI_START_TIMEOUT`` seconds (60 by
    default) is ended with a message, since another rank probably failed
    before starting MPI.
    """
    global _COMM
    if _COMM is None:
        if os.environ.get("PSPH_NO_MPI", "") not in ("", "0") or not launched_by_mpi():
            _COMM = SerialCommunicator()
        else:
            try:
                # MPI_Init holds the GIL: a rank that never starts MPI (it
                # failed before importing psph) would keep this one waiting
                # in it forever, so a forked watcher ends it after a timeout
                with _watch_start():
                    import mpi4py  # noqa: F401
                    from mpi4py import MPI  # noqa: F401
            except ImportError:
                _COMM = SerialCommunicator()
            else:
                _COMM = MPICommunicator()
                _COMM.start_watchdog()
    return _COMM


def install_parallel_reducer(comm: Communicator | None = None) -> None:
    """Make :func:`psph.base.reduce_array.parallel_reduce_array` an allreduce.

    Does nothing when the run has one rank (``parallel_reduce_array`` then
    returns its argument).
    """
    comm = get_communicator() if comm is None else comm
    if comm.size > 1:
        reduce_array.set_parallel_reducer(lambda value, op: comm.allreduce(value, op))
