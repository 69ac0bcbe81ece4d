"""Ending this process from outside when it does not end by itself.

Some waits cannot be interrupted from inside the process: libhdf5 looping
forever on damaged metadata, MPI Abort that does not return, in calls that
may hold the GIL, so no Python thread, signal handler or timer of the
process can act. A small watcher process (``python -S``, no imports beyond
the standard library's, a few milliseconds to start) waits on a pipe from
this process: when the pipe closes (the block ended, or the process is
gone) it leaves; when ``seconds`` pass first it prints the message and ends
this process (SIGTERM, then SIGKILL), which under MPI ends the job.

- :func:`end_process_after`: a block that must end in time;
- :func:`end_process_unless_gone`: a process that must be gone in time (it
  is on its way out: an abort, the exit after a SIGTERM).
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from typing import Iterator

_WATCHER = """
import os, select, signal, sys, time
pid, seconds, message = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
ready, _, _ = select.select([sys.stdin], [], [], seconds)
if not ready:
    sys.stderr.write(message + "\\n")
    sys.stderr.flush()
    os.close(2)  # whoever reads this process's output is not kept waiting
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.kill(pid, sig)
            for _ in range(40):  # up to 2 s for it to end
                time.sleep(0.05)
                os.kill(pid, 0)
        except ProcessLookupError:
            break
"""



def _start_watcher(seconds: float, message: str) -> tuple[subprocess.Popen, int]:
    read_end, write_end = os.pipe()
    try:
        watcher = subprocess.Popen(
            [sys.executable, "-S", "-c", _WATCHER, str(os.getpid()), str(seconds), message],
            stdin=read_end, stdout=subprocess.DEVNULL, close_fds=True)
    finally:
        os.close(read_end)
    return watcher, write_end


@contextlib.contextmanager
def end_process_after(seconds: float, message: str) -> Iterator[None]:
    """End this process with ``message`` on stderr if the block has not
    finished after ``seconds`` (0 or less: no bound)."""
    if seconds <= 0:
        yield
        return
    watcher, write_end = _start_watcher(seconds, message)
    try:
        yield
    finally:
        os.close(write_end)  # the watcher sees the end of its input and leaves
        watcher.wait()


#: the watchers of :func:`end_process_unless_gone` (kept: their pipes stay
#: open until this process ends)
_ARMED: list[tuple[subprocess.Popen, int]] = []


def end_process_unless_gone(seconds: float, message: str) -> None:
    """End this process with ``message`` on stderr if it still exists
    ``seconds`` from now (0 or less: no bound). For a process that is ending
    (MPI Abort, the exit after SIGTERM) and must not hang on the way. Never
    raises: the process is leaving anyway."""
    if seconds <= 0:
        return
    try:
        _ARMED.append(_start_watcher(seconds, message))
    except Exception:  # noqa: BLE001, S110 - (no process to start: nothing to bound it)
        pass
