"""A bound on a read that may never return: libhdf5 loops forever on some
damaged metadata (an attribute heap overwritten with 0xff, in a scan of
damaged psph files one position in a hundred), inside one call that holds
the GIL, so no Python thread, signal handler or timer of the process can run
or interrupt it.

:func:`end_process_after` (:mod:`psph.base.process_deadline`) starts a small
watcher process that waits on a pipe. The block ends normally: the pipe
closes and the watcher leaves. The block does not end in time: the watcher
prints the message and ends this process (SIGTERM, then SIGKILL), which
under MPI ends the job.
"""

from __future__ import annotations

from ...base.process_deadline import end_process_after

__all__ = ["RESTART_HEADER_SECONDS", "end_process_after"]

#: how long reading a restart file's metadata may take (milliseconds, even
#: for millions of particles; minutes only on a very slow file system)
RESTART_HEADER_SECONDS = 120.0
