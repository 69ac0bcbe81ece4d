"""A watcher for MPI's start-up: a rank left waiting for a rank that never
starts MPI ends with a message instead of hanging.

A rank that fails before it imports psph (an ``ImportError`` in the user's
script above ``import psph``, a syntax error in a module only that rank
imports) exits without having started MPI. MPICH's ``mpiexec`` does not end
the job for that, and the other ranks wait for it in ``MPI_Init`` forever.
``MPI_Init`` holds the GIL, so no Python thread or signal handler of the
waiting process can act; a separate process must.

:func:`watch_mpi_start` forks a small watcher just before psph starts MPI
(under an MPI launcher only). It waits on a pipe:

- MPI has started (the block ended): the pipe closes, the watcher leaves at
  once and is reaped (it is never left behind);
- this rank ended in any other way (killed, crashed): the pipe closes too,
  and the watcher leaves;
- MPI has not started within the timeout: the watcher prints::

      psph: rank 0 of 2: MPI did not start within 60 s: another rank probably
      failed before starting MPI; see its error above ...

  and ends this rank (SIGTERM, then SIGKILL), which ends the job.

The timeout is :data:`DEFAULT_TIMEOUT` seconds; ``PSPH_MPI_START_TIMEOUT``
sets it (0 turns the watcher off). Time during which the watcher itself was
stopped (Ctrl-Z, a debugger, a job frozen by the system) does not count, so
a stopped and resumed job is not ended for it.

The fork costs about 1 ms; the watcher does nothing but wait in ``poll``.
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import threading
import time
import warnings
from typing import Iterator

from .watchdog import seconds_from_environment

#: seconds a rank may wait in MPI's start-up before the watcher ends it
DEFAULT_TIMEOUT = 60.0

#: the environment variable that sets the timeout (seconds; 0: no watcher)
TIMEOUT_VARIABLE = "PSPH_MPI_START_TIMEOUT"

#: the watcher's clock counts in slices of at most this many seconds; a
#: slice that took much longer (the watcher was stopped) counts as this long
_SLICE = 0.5

#: seconds between SIGTERM and SIGKILL
_TERM_GRACE = 5.0

#: (rank, size) environment variables of the usual launchers
_RANK_VARIABLES = (("PMI_RANK", "PMI_SIZE"), ("OMPI_COMM_WORLD_RANK", "OMPI_COMM_WORLD_SIZE"),
                   ("PMIX_RANK", "PMIX_SIZE"), ("SLURM_PROCID", "SLURM_NTASKS"),
                   ("MV2_COMM_WORLD_RANK", "MV2_COMM_WORLD_SIZE"), ("PALS_RANKID", "PALS_SIZE"))


def start_timeout() -> float:
    """The timeout set by ``PSPH_MPI_START_TIMEOUT`` (or the default);
    0 means no watcher."""
    return seconds_from_environment(TIMEOUT_VARIABLE, DEFAULT_TIMEOUT,
                                    "the MPI start-up watcher")


def _who() -> str:
    """``rank R of N`` from the launcher's environment (MPI has not started)."""
    for rank, size in _RANK_VARIABLES:
        if rank in os.environ:
            of = f" of {os.environ[size]}" if size in os.environ else ""
            return f"rank {os.environ[rank]}{of}"
    return f"process {os.getpid()}"


def timeout_message(seconds: float) -> str:
    """What the watcher prints when MPI has not started in time."""
    return (f"psph: {_who()}: MPI did not start within {seconds:g} s: another rank "
            "probably failed before starting MPI; see its error above. This rank is "
            f"ended so that the job ends ({TIMEOUT_VARIABLE} sets the timeout in "
            "seconds, 0 turns it off).\n")


def _watch(read_end: int, parent: int, seconds: float, message: bytes) -> None:
    """The watcher's whole life (in the forked child; never returns)."""
    try:
        # Ctrl-C reaches the whole process group: it is the rank's to handle,
        # and the rank's end closes the pipe
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        poller = select.poll()
        poller.register(read_end, select.POLLIN | select.POLLHUP)
        waited = 0.0
        while waited < seconds:
            step = min(_SLICE, seconds - waited)
            t0 = time.monotonic()
            if poller.poll(step * 1000.0):
                os._exit(0)  # MPI started, or the rank ended
            waited += min(time.monotonic() - t0, step + 0.1)
        if os.getppid() != parent:
            os._exit(0)  # the rank is gone (and a new process may have its pid)
        os.write(2, message)
        os.kill(parent, signal.SIGTERM)
        if not poller.poll(_TERM_GRACE * 1000.0) and os.getppid() == parent:
            os.kill(parent, signal.SIGKILL)
    finally:  # whatever happens, the watcher never returns into the rank's code
        os._exit(0)


_last_pid: int | None = None


def last_watcher_pid() -> int | None:
    """The process id of the last watcher this process forked (for tests:
    it must be gone once MPI has started)."""
    return _last_pid


def _reap(pid: int) -> None:
    with contextlib.suppress(ChildProcessError):
        os.waitpid(pid, 0)


class StartWatcher:
    """A forked watcher that ends this process unless :meth:`stop` comes
    within ``seconds`` (see the module's docstring)."""

    def __init__(self, seconds: float) -> None:
        self.seconds = float(seconds)
        message = timeout_message(self.seconds).encode("utf-8", "replace")
        parent = os.getpid()
        read_end, write_end = os.pipe()
        with warnings.catch_warnings():
            # Python >= 3.12 warns on fork with threads running (numpy's BLAS
            # pool): the child only polls, writes and kills, holding no lock
            warnings.simplefilter("ignore", DeprecationWarning)
            pid = os.fork()
        if pid == 0:
            os.close(write_end)
            _watch(read_end, parent, self.seconds, message)
        os.close(read_end)
        #: the watcher's process id (None once it is stopped)
        self.pid: int | None = pid
        global _last_pid
        _last_pid = pid
        self._write_end = write_end

    def stop(self) -> None:
        """Tell the watcher to leave and reap it (never blocks on it)."""
        if self.pid is None:
            return
        pid, self.pid = self.pid, None
        os.close(self._write_end)
        try:
            done, _ = os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            return
        if done == 0:  # still leaving: reap it when it has, without waiting here
            threading.Thread(target=_reap, args=(pid,), daemon=True,
                             name="psph-start-watcher-reaper").start()


@contextlib.contextmanager
def watch_mpi_start(seconds: float | None = None) -> Iterator[StartWatcher | None]:
    """A block (MPI's start-up) that must end within ``seconds`` (default:
    :func:`start_timeout`; 0: no watcher), else this process is ended with
    :func:`timeout_message`."""
    seconds = start_timeout() if seconds is None else float(seconds)
    if seconds <= 0:
        yield None
        return
    watcher = StartWatcher(seconds)
    try:
        yield watcher
    finally:
        watcher.stop()
