"""Atomic file writing: a hidden temporary file, renamed once complete and on disk.

A file is written in steps, which the collective writer spreads over ranks
(rank 0 begins, reserves and commits, every rank writes in between):
:func:`begin` checks the directory and names the temporary file,
:func:`reserve_space` makes sure the disk has room for all of it,
:func:`commit` puts it on disk and renames it, :func:`discard` removes it
after a failure. :func:`_atomic_write` does begin, write, commit for one
process.

Why reserve: written through HDF5's own file driver, a write that fails
(a full disk) leaves the library with an open file it cannot close, which
crashes the process at exit. So before HDF5 writes a byte, the whole file's
size is claimed from the file system (``posix_fallocate``, which fails at
once with a clean ``OSError`` on a full disk or an exhausted quota) and
given back: a full disk then stops the run cleanly, naming the last good
output. (Another process filling the disk in the moment between the claim
and the write can still defeat this.) Building the file in memory first
would avoid that too, but needs the whole file's size in memory on one
rank, which the output path must never do.

The temporary name ``.<name>.tmp-<pid>`` records the writer's process id,
so that a later run can remove the ones whose writer is gone
(:func:`remove_stale_temporaries`).

A temporary file's name is *held* (:func:`hold`, :func:`release`) by every
process that writes it, the collective writer's ranks included, while it
is being written: an interrupted rank that ends an MPI job with MPI Abort
removes the files it holds first (:func:`discard_held`, run by
:meth:`MPICommunicator.abort <psph.parallel.communicator.MPICommunicator.abort>`).
MPI kills the other ranks at once, so the one that created the file (rank
0, waiting for the others' parts) could not: after Ctrl-C under MPI the
hidden file stayed until the next run in that directory.
"""

from __future__ import annotations

import errno
import os
import re
from typing import Callable

from ...parallel.communicator import call_before_abort
from .layout import OutputWriteError

_TEMPORARY = re.compile(r"^\..+\.tmp-(\d+)$")

#: the temporary files this process is writing (or helps write)
_HELD: set[str] = set()


def hold(tmp: str) -> None:
    """``tmp`` is being written: :func:`discard_held` removes it."""
    _HELD.add(tmp)


def release(tmp: str) -> None:
    """``tmp`` is renamed or removed: no longer this process's to remove."""
    _HELD.discard(tmp)


#: (directory, process ids): the output directory of this process's MPI job
#: and its ranks on this machine, whose temporary files an abort removes
_JOB: tuple[str, frozenset[int]] | None = None


def set_job_writers(directory: str, pids: set[int] | frozenset[int]) -> None:
    """The run's output directory and the process ids of its ranks on this
    machine: a rank that ends the job with MPI Abort also removes their
    temporary files there (rank 0's XDMF file, which it writes alone, is
    cut off by the kill as well)."""
    global _JOB
    _JOB = (os.path.abspath(directory), frozenset(pids))


def discard_held() -> list[str]:
    """Remove every temporary file this process holds, and those of its
    job's ranks in the job's output directory (an MPI job ends); returns
    their names."""
    removed = []
    for tmp in sorted(_HELD):
        if os.path.exists(tmp):
            discard(tmp)
            removed.append(tmp)
    _HELD.clear()
    if _JOB is not None:
        directory, pids = _JOB
        try:
            names = sorted(os.listdir(directory))
        except OSError:
            names = []
        for name in names:
            m = _TEMPORARY.match(name)
            if m is not None and int(m.group(1)) in pids:
                discard(os.path.join(directory, name))
                removed.append(os.path.join(directory, name))
    return removed


call_before_abort(discard_held)


def _temporary_name(path: str) -> str:
    head, tail = os.path.split(path)
    return os.path.join(head, f".{tail}.tmp-{os.getpid()}")


def begin(path: str, what: str) -> str:
    """The temporary name to write ``path`` under (its directory must exist)."""
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise FileNotFoundError(f"cannot write {what} {path!r}: directory {directory!r} "
                                "does not exist")
    return _temporary_name(path)


def reserve_space(tmp: str, nbytes: int) -> None:
    """Make sure ``nbytes`` can be written to the new file ``tmp``.

    Claims the space (creating ``tmp``), then gives it back, leaving ``tmp``
    empty for HDF5 to write. Raises ``OSError`` (``ENOSPC``, ``EDQUOT``)
    when the file system has no room. File systems without
    ``posix_fallocate`` are checked against their free space instead.
    """
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0),
                 0o644)
    try:
        if nbytes > 0:
            fallocate = getattr(os, "posix_fallocate", None)
            try:
                if fallocate is None:
                    raise OSError(errno.ENOSYS, "posix_fallocate is not available")
                fallocate(fd, 0, int(nbytes))
                os.ftruncate(fd, 0)
            except OSError as exc:
                if exc.errno not in (errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):
                    raise
                st = os.statvfs(os.path.dirname(os.path.abspath(tmp)))
                if st.f_bavail * st.f_frsize < nbytes:
                    raise OSError(errno.ENOSPC, f"No space left on device ({nbytes} bytes "
                                  f"needed, {st.f_bavail * st.f_frsize} free)") from None
    finally:
        os.close(fd)


def commit(tmp: str, path: str) -> None:
    """Flush ``tmp`` to disk, then rename it to ``path``."""
    # The data must be on disk before the rename makes it visible, or a
    # machine crash could leave a complete name over incomplete data.
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)


def discard(tmp: str) -> None:
    """Remove a temporary file, if it is there."""
    try:
        os.remove(tmp)
    except FileNotFoundError:
        pass


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def remove_stale_temporaries(directory: str) -> list[str]:
    """Remove the hidden temporary files in ``directory`` whose writer
    process is gone (killed while writing); returns their names.

    Call it while holding the directory's lock
    (:mod:`psph.solver.io.lock`), so that no live writer of another machine
    is in the directory.
    """
    removed: list[str] = []
    try:
        names = os.listdir(directory)
    except FileNotFoundError:
        return removed
    for name in sorted(names):
        m = _TEMPORARY.match(name)
        if m is None:
            continue
        pid = int(m.group(1))
        if pid == os.getpid() or _pid_alive(pid):
            continue  # being written
        try:
            os.remove(os.path.join(directory, name))
        except FileNotFoundError:
            continue
        removed.append(name)
    return removed


def _atomic_write(path: str, write: Callable[[str], None], what: str,
                  size: int = 0) -> None:
    """Reserve ``size`` bytes, call ``write(tmp)``, then rename ``tmp`` to
    ``path``; on error remove ``tmp``."""
    tmp = begin(path, what)
    hold(tmp)
    try:
        reserve_space(tmp, size)
        write(tmp)
        commit(tmp, path)
    except BaseException as exc:
        discard(tmp)
        if isinstance(exc, Exception):
            raise OutputWriteError(f"could not write {what} {path!r}: "
                                   f"{type(exc).__name__}: {exc}") from exc
        raise
    finally:
        release(tmp)
