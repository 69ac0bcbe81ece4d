"""A bound on a read that may never return: libhdf5 loops forever on some
damaged metadata (an attribute heap overwritten with 0xff, in a scan of
damaged psph files one position in a hundred), inside one call that holds
the GIL, so no Python thread, signal handler or timer of the process can run
or interrupt it.

:func:`end_process_after` starts a small watcher process (``python -S``, no
imports beyond the standard library's, a few milliseconds) that waits on a
pipe. The block ends normally: the pipe closes and the watcher leaves. The
block does not end in time: the watcher prints the message and ends this
process (SIGTERM, then SIGKILL), which under MPI ends the job.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from typing import Iterator

#: how long reading a restart file's metadata may take (milliseconds, even
#: for millions of particles; minutes only on a very slow file system)
RESTART_HEADER_SECONDS = 120.0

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


@contextlib.contextmanager
def end_process_after(seconds: float, message: str) -> Iterator[None]:
    """End this process with ``message`` on stderr if the block has not
    finished after ``seconds`` (0 or less: no bound)."""
    if seconds <= 0:
        yield
        return
    read_end, write_end = os.pipe()
    try:
        watcher = subprocess.Popen(
            [sys.executable, "-S", "-c", _WATCHER, str(os.getpid()), str(seconds), message],
            stdin=read_end, stdout=subprocess.DEVNULL, close_fds=True)
    finally:
        os.close(read_end)
    try:
        yield
    finally:
        os.close(write_end)  # the watcher sees the end of its input and leaves
        watcher.wait()
