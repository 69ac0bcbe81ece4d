"""End the whole MPI job when one rank fails.

Without this, a rank that raises leaves the others waiting forever in their
next collective. With it, the failing rank prints::

    psph: rank R of N failed: <ExceptionType>: <message>

and its traceback to stderr, then calls MPI Abort, which ends every rank.
In a serial run exceptions propagate as usual.

``sys.exit()`` never reaches ``sys.excepthook``: one rank leaving with any
code, 0 included, used to leave the others waiting forever. Inside
:func:`abort_on_exception` and :func:`end_job_on_exit` (which the
:class:`~psph.solver.application.Application` wraps its set-up and run in), a
``SystemExit`` on one rank ends the job with::

    psph: rank R of N called sys.exit(C) at <file>:<line> in <function>; ...

and the exit status C. An exit that every rank takes at the same point (a
bad command line, ``--print-source``) raises :class:`CollectiveExit` and
passes through. Anywhere else, the collective watchdog
(:mod:`psph.parallel.watchdog`) ends the job when another rank waits for the
one that left.
"""

from __future__ import annotations

import sys
import traceback
from contextlib import contextmanager
from types import TracebackType
from typing import Iterator

from .communicator import Communicator, get_communicator, launched_by_mpi


def failure_message(comm: Communicator, exc_type: type[BaseException],
                    exc: BaseException, tb: TracebackType | None) -> str:
    """The text printed for an exception: the psph line, then the traceback
    (none for Ctrl-C, whose traceback only says where the rank was)."""
    if issubclass(exc_type, KeyboardInterrupt):
        # (psph's Terminated: SIGTERM, which the time loop turns into one)
        how = "terminated (SIGTERM)" if getattr(exc, "psph_how", "").startswith(
            "terminated") else "interrupted (Ctrl-C, SIGINT)"
        return f"psph: rank {comm.rank} of {comm.size} was {how}; the whole job ends"
    if getattr(exc, "psph_reported", False):
        # (psph said what happened, and where the traceback is, already)
        return (f"psph: rank {comm.rank} of {comm.size} stopped on the {exc_type.__name__} "
                "said above; the whole job ends")
    head = f"psph: rank {comm.rank} of {comm.size} failed: {exc_type.__name__}: {exc}"
    body = "".join(traceback.format_exception(exc_type, exc, tb))
    return f"{head}\n{body}"


class CollectiveExit(SystemExit):
    """An exit that every rank takes at the same point (it ends no job)."""


def _exit_code(exc: SystemExit) -> int:
    if exc.code is None:
        return 0
    return exc.code if isinstance(exc.code, int) else 1


def exit_message(comm: Communicator, exc: SystemExit) -> str:
    """The text printed when one rank calls ``sys.exit`` during a run."""
    frames = traceback.extract_tb(exc.__traceback__)
    user = [f for f in frames if "contextlib" not in f.filename]
    where = f" at {user[-1].filename}:{user[-1].lineno} in {user[-1].name}" if user else ""
    text = "" if isinstance(exc.code, int) or exc.code is None else f" ({exc.code})"
    return (f"psph: rank {comm.rank} of {comm.size} called sys.exit({exc.code!r}){where}"
            f"{text}; the other ranks cannot go on without it, so the whole job ends "
            f"with status {_exit_code(exc)}.\n"
            + "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)))


def _is_clean_exit(exc: BaseException) -> bool:
    return isinstance(exc, CollectiveExit)


def _note_exit(comm: Communicator, exc: SystemExit) -> None:
    wd = getattr(comm, "watchdog", None)
    if wd is not None:
        frames = traceback.extract_tb(exc.__traceback__)
        where = f" at {frames[-1].filename}:{frames[-1].lineno}" if frames else ""
        wd.note_exit(f"with sys.exit({exc.code!r}){where}")


@contextmanager
def end_job_on_exit(comm: Communicator | None = None) -> Iterator[None]:
    """A block in which ``sys.exit`` on one rank ends the whole job.

    Other exceptions pass through unchanged (the hook of
    :func:`install_abort_on_exception` deals with them), and so does a
    :class:`CollectiveExit` and anything in a serial run.
    """
    comm = get_communicator() if comm is None else comm
    try:
        yield
    except SystemExit as exc:
        if not comm.is_parallel or _is_clean_exit(exc):
            raise
        comm.abort(exit_message(comm, exc), _exit_code(exc))
        raise


def _ranks_text(ranks: list[int], size: int) -> str:
    if len(ranks) == size:
        return f"all {size} ranks"
    return (f"rank {ranks[0]}" if len(ranks) == 1
            else "ranks " + ", ".join(map(str, ranks))) + f" of {size}"


def start_failure_message(reports: list[tuple[str, str, bool, str] | None], size: int,
                          prog: str = "psph") -> str:
    """The one message of a start-up block that failed on some ranks.

    ``reports[r]`` is rank r's ``(type name, message, usage, traceback)`` or
    None. Bad option values (``usage``) read as argparse's errors do,
    ``PROG: error: MESSAGE``. Anything else: the first failing rank's
    traceback (once, however many ranks raised it), then the error and the
    ranks it happened on (each rank's own message where they differ)."""
    failed = [(r, rep) for r, rep in enumerate(reports) if rep is not None]
    said: dict[tuple[str, str], list[int]] = {}
    for r, (name, message, _, _) in failed:
        said.setdefault((name, message), []).append(r)
    ranks = [r for r, _ in failed]
    where = "" if len(ranks) == size else f" (on {_ranks_text(ranks, size)})"
    if all(rep[2] for _, rep in failed) and len(said) == 1:
        (_, message), = said
        return f"{prog}: error: {message}{where}"
    first_rank, first = failed[0]
    text = (f"rank {first_rank}'s traceback:\n" if size > 1 else "") + first[3].rstrip()
    if len(said) == 1:
        (name, message), = said
        return (f"{text}\npsph: the run could not start on {_ranks_text(ranks, size)}: "
                f"{name}: {message}; the whole job ends")
    lines = [f"  rank {r}: {rep[0]}: {rep[1]}" for r, rep in failed[:4]]
    if len(failed) > 4:
        lines.append(f"  ... and {len(failed) - 4} more ranks")
    return (f"{text}\npsph: the run could not start on {_ranks_text(ranks, size)}; "
            "the whole job ends:\n" + "\n".join(lines))


@contextmanager
def agree_on_start_errors(comm: Communicator | None = None,
                          usage_errors: tuple[type[BaseException], ...] = (),
                          prog: str | None = None) -> Iterator[None]:
    """A block of a run's start that every rank runs and that holds no
    collective call: an exception in it on any rank ends every rank, with
    one message, printed by rank 0, and a non-zero status.

    Every rank checks its command line, creates its particles or reads a
    restart file alike, so they usually all fail alike: each printed the
    same traceback, once per rank. Here the ranks first compare their
    outcomes (one ``allgather``), and rank 0 says what failed and where
    (:func:`start_failure_message`); every rank then leaves with
    :class:`CollectiveExit` (status 1, or 2 for ``usage_errors``: bad option
    values, said as argparse says them, ``PROG: error: MESSAGE``, with no
    traceback, serially too). Serially any other error propagates unchanged.
    """
    comm = get_communicator() if comm is None else comm
    error: Exception | None = None
    try:
        yield
    except Exception as exc:  # noqa: BLE001 - agreed on below
        error = exc
    settle_start_outcome(comm, error, usage_errors, prog)


def settle_start_outcome(comm: Communicator, error: Exception | None,
                         usage_errors: tuple[type[BaseException], ...] = (),
                         prog: str | None = None) -> None:
    """This rank's outcome of a start-up block (``error``, None for none),
    compared with every other rank's (one ``allgather``, under MPI): when
    any failed, rank 0 says it once (:func:`start_failure_message`) and
    every rank leaves with :class:`CollectiveExit`; see
    :func:`agree_on_start_errors`, which calls it at its block's end. Every
    rank must call it at the same point, those that failed and those that
    did not (the failing rank in its ``except``, the others where their
    block went on to its next collective)."""
    prog = prog or (sys.argv[0].rsplit("/", 1)[-1] if sys.argv and sys.argv[0] else "psph")
    usage = error is not None and isinstance(error, usage_errors)
    if not comm.is_parallel:
        if error is None:
            return
        if usage:
            print(f"{prog}: error: {error}", file=sys.stderr, flush=True)
            raise CollectiveExit(2) from None
        raise error
    report = None if error is None else (
        type(error).__name__, str(error), usage,
        "".join(traceback.format_exception(type(error), error, error.__traceback__)))
    reports = comm.allgather(report)
    failed = [rep for rep in reports if rep is not None]
    if not failed:
        return
    if comm.rank == 0:
        print(start_failure_message(reports, comm.size, prog), file=sys.stderr, flush=True)
    raise CollectiveExit(2 if all(rep[2] for rep in failed) else 1) from None


def install_abort_on_exception(comm: Communicator | None = None) -> None:
    """Make an uncaught exception on any rank abort the whole job.

    Replaces ``sys.excepthook`` when the run has more than one rank; does
    nothing in a serial run.
    """
    comm = get_communicator() if comm is None else comm
    if not comm.is_parallel:
        return
    previous = sys.excepthook

    def hook(exc_type: type[BaseException], exc: BaseException,
             tb: TracebackType | None) -> None:
        if _is_clean_exit(exc):
            previous(exc_type, exc, tb)
            return
        if getattr(exc, "psph_reported", False) and getattr(exc, "psph_every_rank", False):
            # Every rank stopped on the same error (a failed output, which
            # the writer agrees on), and rank 0 said it: each rank ends with
            # status 1, as after a start-up error, none waiting for another.
            return
        comm.abort(failure_message(comm, exc_type, exc, tb), 1)

    hook.psph_previous = previous  # type: ignore[attr-defined]
    hook.psph_abort_comm = comm  # type: ignore[attr-defined]
    sys.excepthook = hook


def guard_from_start() -> None:
    """Under an MPI launcher, start MPI and end the whole job on a rank's
    uncaught exception from the moment psph's application module is
    imported, not only once :meth:`Application.setup` runs.

    Before, a rank that failed between ``import`` and ``setup()`` (an import
    that fails on one node, a scene's ``initialize()``, the script's own
    module-level code) left without starting MPI, and the other ranks waited
    for it in MPI's start-up forever, with nothing printed. Started here on
    every rank, MPI lets the failing rank end the job (this hook), and a rank
    that leaves with ``sys.exit`` is seen by the others' collective watchdog.
    Nothing happens in a process that no launcher started or with
    ``PSPH_NO_MPI=1``. A run whose application is given a one-rank
    communicator inside a larger job keeps it: its crash ends the job too
    (the job's other ranks may wait for it).
    """
    if not launched_by_mpi():
        return
    comm = get_communicator()
    if comm.is_parallel and getattr(sys.excepthook, "psph_abort_comm", None) is not comm:
        install_abort_on_exception(comm)
        sys.excepthook.psph_start_guard = True  # type: ignore[attr-defined]


@contextmanager
def abort_on_exception(comm: Communicator | None = None) -> Iterator[None]:
    """A block whose exception, on any rank, aborts the whole job.

    In a serial run the exception is re-raised unchanged. ``sys.exit`` (any
    code) on one rank ends the job too; a :class:`CollectiveExit` passes
    through on every rank.

    Examples
    --------
    >>> from psph.parallel import abort_on_exception
    >>> with abort_on_exception():
    ...     pass
    """
    comm = get_communicator() if comm is None else comm
    try:
        yield
    except BaseException as exc:
        if not comm.is_parallel or _is_clean_exit(exc):
            raise
        if isinstance(exc, SystemExit):
            _note_exit(comm, exc)
            comm.abort(exit_message(comm, exc), _exit_code(exc))
        else:
            comm.abort(failure_message(comm, type(exc), exc, exc.__traceback__), 1)
        raise  # only reached if abort returned (it does not under MPI)
