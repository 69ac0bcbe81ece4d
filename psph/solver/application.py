"""Applications: a scene, its equations and solver, behind a command line.

As in PySPH, a user subclasses :class:`Application` and overrides
``create_particles``, ``create_equations``, ``create_solver`` (and optionally
``create_domain``, ``create_probes``, ``add_user_options``,
``consume_user_options``, ``post_step``, ``post_process``); then::

    if __name__ == '__main__':
        app = DamBreak2D()
        app.run()
        app.post_process(app.info_filename)

Or, as in PySPH, the application returns a :class:`psph.sph.scheme.Scheme`
from ``create_scheme()`` and configures its solver in ``configure_scheme()``
(``self.scheme.configure_solver(kernel=..., tf=...)``); the scheme's equations
and solver are then used unless ``create_equations`` / ``create_solver`` are
overridden, and its command-line options join the application's. The order
of the calls is PySPH's: in ``__init__``, ``initialize()``,
``create_scheme()``, the scheme's ``add_user_options``, ``add_user_options``;
after parsing, the scheme's ``consume_user_options(options)``,
``consume_user_options()``, ``configure_scheme()``. ``create_particles``
should call ``self.scheme.setup_properties(arrays)`` as in PySPH; psph also
checks the scheme's arrays exist and adds properties it needs that are
missing (:meth:`psph.sph.scheme.Scheme.check_particles`).

The same script runs serially (``python app.py``) and on MPI ranks
(``mpiexec -n 4 python app.py``), and output files are the same either way.
Particles made by ``create_particles`` (the whole scene, as in PySPH) are
spread from rank 0 by :mod:`psph.parallel`; a large scene instead defines
``create_particles_share(share)``, which every rank calls to create only its
own share (a :class:`psph.solver.share.Share`), so that no rank ever holds
the whole scene. Output files leave the ranks without a gather (each rank
writes its rows in turn, :func:`psph.solver.io.dump`) and a restart reads
on each rank only its share of the file (:func:`psph.solver.io.load_share`).
"""

from __future__ import annotations

import argparse
import contextlib
import dis
import faulthandler
import fnmatch
import functools
import glob
import inspect
import json
import logging
import math
import os
import re
import signal
import sys
import threading
import time
import traceback
import warnings
from typing import TYPE_CHECKING, Any, Callable, Iterator, NoReturn, Sequence, TypeVar

import numpy as np

from ..base import kernels as kernels_module
from ..base.errors import OptionError
from ..base.particle_array import ParticleArray
from ..base.read_only import reads_only
from ..parallel.communicator import Communicator, SerialCommunicator, get_communicator
from ..parallel.guard import guard_from_start as _guard_from_start
from . import io
from .share import Share
from .solver import (
    OUTPUT_SETTINGS_WITHOUT_EFFECT,
    Solver,
    input_errors,
    merge_input_errors,
    raise_input_error,
)

if TYPE_CHECKING:
    from ..parallel.manager import ParallelManager

logger = logging.getLogger("psph")

# Under mpiexec, MPI starts here on every rank, so that a rank failing
# before setup() ends the job instead of leaving the others waiting in MPI's
# start-up (psph.parallel.guard.guard_from_start).
_guard_from_start()


class UndeclaredProductWarning(UserWarning):
    """A scene wrote a product file it does not list in its ``products``."""


class UndeclaredProductError(ValueError):
    """A scene's code writes a product file, under a name written out in it,
    that the scene does not list in its ``products`` (found at set-up)."""


#: a product named in the code: ``self.product_path("name")`` or
#: ``self.save_figure(fig, "name")``
_PRODUCT_CALL = re.compile(r"""self\.(?:product_path\(\s*|save_figure\(\s*[\w.\[\]]+\s*,\s*)"""
                           r"""(?P<q>["'])(?P<name>[^"'\\{}]+)(?P=q)""")


def _named_products(cls: type) -> list[tuple[str, str, int]]:
    """``(name, file, line)`` of each product file the methods of ``cls``
    (and of its bases outside psph) write under a name written out in the
    code. Read from the classes' files with a pattern, not parsed: it costs
    well under a millisecond at set-up."""
    found = []
    for klass in cls.__mro__:
        if klass is object or klass.__module__.split(".")[0] == "psph":
            continue
        try:
            path = inspect.getsourcefile(klass)
            with open(path or "") as fh:
                text = fh.read()
        except (OSError, TypeError):
            continue  # (a class made in an interpreter session: nothing to read)
        here = os.path.realpath(str(path))
        spans = []
        for obj in vars(klass).values():
            func = inspect.unwrap(getattr(obj, "__func__", obj))
            # (only the methods written in the class's file: one taken from
            # elsewhere, ``create_particles = Application.create_particles``,
            # spans lines of another file)
            if inspect.isfunction(func) and \
                    os.path.realpath(func.__code__.co_filename) == here:
                code = func.__code__
                # (dis.findlinestarts, not code.co_lines: that is Python 3.10's)
                last = max((line for _, line in dis.findlinestarts(code)
                            if line is not None), default=code.co_firstlineno)
                spans.append((code.co_firstlineno, last))
        for match in _PRODUCT_CALL.finditer(text):
            line = 1 + text.count("\n", 0, match.start())
            if any(first <= line <= last for first, last in spans):
                found.append((match["name"], str(path), line))
    return found

KERNELS = {name: getattr(kernels_module, name) for name in kernels_module.list_all_kernels()}

#: PySPH's ``-v`` levels.
LOG_LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING,
              "error": logging.ERROR, "critical": logging.CRITICAL,
              "none": logging.CRITICAL + 10}

#: PySPH's ``--nnps`` choices (psph has one neighbour search for all of them).
NNPS_NAMES = ["box", "ll", "sh", "esh", "ci", "sfc", "comp_tree", "strat_hash",
              "strat_sfc", "tree", "gpu_octree"]

#: PySPH options psph accepts but that change nothing in psph, and why:
#: (flags, argparse keywords, the reason said when the option is given).
ACCEPTED_OPTIONS: list[tuple[tuple[str, ...], dict[str, Any], str]] = [
    (("--detailed-output",), {"action": "store_true"},
     OUTPUT_SETTINGS_WITHOUT_EFFECT["detailed_output"]),
    (("--output-dump-remote",), {"action": "store_true"},
     OUTPUT_SETTINGS_WITHOUT_EFFECT["output_dump_remote"]),
    (("--omp-schedule",), {"default": None}, "psph's OpenMP loops use a guided schedule"),
    (("--opencl",), {"action": "store_true"}, "psph has no OpenCL backend"),
    (("--cuda",), {"action": "store_true"}, "psph has no CUDA backend"),
    (("--use-local-memory",), {"action": "store_true"}, "psph has no OpenCL backend"),
    (("--spatial-hash-sub-factor",), {"type": int, "default": None},
     "psph has one neighbour search (a cell-linked list)"),
    (("--approximate-nnps",), {"action": "store_true"},
     "psph has one neighbour search (a cell-linked list)"),
    (("--spatial-hash-table-size",), {"type": int, "default": None},
     "psph has one neighbour search (a cell-linked list)"),
    (("--stratified-grid-num-levels",), {"type": int, "default": None},
     "psph has one neighbour search (a cell-linked list)"),
    (("--tree-leaf-max-particles",), {"type": int, "default": None},
     "psph has one neighbour search (a cell-linked list)"),
    (("--fixed-h",), {"action": "store_true"},
     "psph's neighbour search re-bins with the current h at every update"),
    (("--cache-nnps",), {"action": "store_true"},
     "psph's neighbour search keeps its cells between stages by itself"),
    (("--sort-gids",), {"action": "store_true"},
     "psph's parallel results match serial ones without sorting neighbours"),
    (("--with-zoltan",), {"action": "store_true"},
     "psph decomposes with its own recursive coordinate bisection, not Zoltan"),
    (("--zoltan-lb-method",), {"default": None}, "psph does not use Zoltan"),
    (("--rcb-lock",), {"action": "store_true"}, "psph does not use Zoltan"),
    (("--rcb-reuse",), {"action": "store_true"}, "psph does not use Zoltan"),
    (("--rcb-rectilinear",), {"action": "store_true"}, "psph does not use Zoltan"),
    (("--rcb-set-direction",), {"type": int, "default": None}, "psph does not use Zoltan"),
    (("--zoltan-weights",), {"action": "store_false", "default": True,
                             "dest": "zoltan_weights"}, "psph does not use Zoltan"),
    (("--ghost-layers",), {"type": float, "default": None},
     "psph's halo is the kernel's radius plus --halo-skin"),
    (("--lb-freq",), {"type": int, "default": None},
     "psph rebalances when the measured imbalance persists, not on a clock"),
    (("--zoltan-debug-level",), {"default": None}, "psph does not use Zoltan"),
    (("--update-cell-sizes",), {"action": "store_true"},
     "psph's halo follows the current h by itself"),
    (("--parallel-scale-factor",), {"type": float, "default": None},
     "psph's halo is the kernel's radius plus --halo-skin"),
    (("--parallel-output-mode",), {"choices": ["collected", "distributed"], "default": None},
     OUTPUT_SETTINGS_WITHOUT_EFFECT["parallel_output_mode"]),
    (("--interactive",), {"action": "store_true"}, "psph has no solver interfaces"),
    (("--xml-rpc",), {"default": None}, "psph has no solver interfaces"),
    (("--multiproc",), {"default": None}, "psph has no solver interfaces"),
    (("--octree-leaf-size",), {"default": None}, "psph has no GPU octree"),
    (("--octree-elementwise-nnps",), {"action": "store_true"}, "psph has no GPU octree"),
]


def _accepted_dest(flags: tuple[str, ...], kw: dict[str, Any]) -> str:
    return kw.get("dest") or flags[-1].lstrip("-").replace("-", "_")


def _add_accepted_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group(
        "PySPH options without effect in psph",
        "accepted so that PySPH command lines run; each one given is reported")
    for flags, kw, why in ACCEPTED_OPTIONS:
        group.add_argument(*flags, **kw, help=f"no effect: {why}")


def _is_overridden(obj: Any, base: type, name: str) -> bool:
    return getattr(type(obj), name, None) is not getattr(base, name, None)

F = TypeVar("F", bound=Callable[..., Any])


def _number(kind: type, low: float, strict: bool, what: str) -> Callable[[str], Any]:
    """An argparse type: a finite number of ``kind`` above ``low``."""
    def convert(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
        if not math.isfinite(value) or value < low or (strict and value == low):
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return value
    convert.__name__ = kind.__name__
    return convert


positive_float = _number(float, 0.0, True, "a positive finite number")
non_negative_float = _number(float, 0.0, False, "a finite number >= 0")
non_negative_int = _number(int, 0, False, "an integer >= 0")
positive_int = _number(int, 0, True, "a positive integer")


class _Parser(argparse.ArgumentParser):
    """The command line is the same on every rank: its errors (and --help)
    exit every rank alike, printed once (by rank 0)."""

    def _print_message(self, message: str, file: Any = None) -> None:
        from ..parallel.communicator import get_communicator
        if get_communicator().rank == 0:
            super()._print_message(message, file)

    def exit(self, status: int = 0, message: str | None = None) -> Any:
        from ..parallel.guard import CollectiveExit
        if message:
            self._print_message(message, sys.stderr)
        raise CollectiveExit(status)

    def _get_value(self, action: argparse.Action, arg_string: str) -> Any:
        # "nan" and "inf" convert with type=float but are never a meant
        # value of an option (and NaN slips past every range check, as
        # ``x <= 0`` is False): a plain float option must be finite.
        value = super()._get_value(action, arg_string)
        if action.type is float and not math.isfinite(value):
            raise argparse.ArgumentError(action, f"must be a finite number, got {arg_string!r}")
        return value


def _end_job_on_exit(method: F) -> F:
    """``sys.exit`` on one rank inside ``method`` ends the whole MPI job, and
    Ctrl-C ends it with one line (:func:`_report_interrupt`), not a
    traceback."""
    @functools.wraps(method)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        from ..parallel.guard import end_job_on_exit
        try:
            with end_job_on_exit():
                return method(*args, **kwargs)
        except KeyboardInterrupt as exc:
            _report_interrupt(exc)
            if isinstance(exc, Terminated):
                _end_soon_after_sigterm()
            if isinstance(exc, Terminated) and not get_communicator().is_parallel:
                # (under MPI the rank's hook ends the job with its own line)
                raise SystemExit(128 + signal.SIGTERM) from None
            raise
    return wrapper  # type: ignore[return-value]


def _end_soon_after_sigterm(grace: float | None = None) -> None:
    """The run stopped on SIGTERM and the process is on its way out (serial:
    ``SystemExit(143)``; under MPI: the job's abort). The time loop's
    watcher (:func:`_backstop_after_sigterm`) stood down when the loop
    ended; a hang after it (MPI Abort that does not return, an exit handler,
    a write to a file system that does not answer) kept the process that
    SIGTERM was meant to end. It now has ``grace`` seconds
    (:data:`SIGTERM_GRACE`) to be gone, or it is ended from outside with a
    message (:func:`psph.base.process_deadline.end_process_unless_gone`)."""
    from ..base.process_deadline import end_process_unless_gone
    grace = SIGTERM_GRACE if grace is None else grace
    end_process_unless_gone(
        grace, f"psph: process {os.getpid()} got SIGTERM and its run stopped, but the "
        f"process has not ended within {grace:g} s (blocked on its way out: in MPI Abort, "
        "an exit handler or a final write); it is ended now")


class Terminated(KeyboardInterrupt):
    """SIGTERM during the time loop (a batch system's time limit, ``kill``,
    ``mpiexec`` passing on its own SIGTERM) ends the run as Ctrl-C does: the
    run says at which iteration it stopped and which output file is the
    last complete one, instead of vanishing mid-step with nothing said. A
    serial run then exits with status 143 (128 + SIGTERM); under MPI the
    rank ends the whole job."""

    #: how psph's messages name the interruption
    psph_how = "terminated (SIGTERM)"


def _how(exc: BaseException) -> str:
    """``interrupted (Ctrl-C)`` or ``terminated (SIGTERM)``."""
    return getattr(exc, "psph_how", "interrupted (Ctrl-C)")


class _LogFileFormatter(logging.Formatter):
    """The log file's lines: time, level, the logger's name and the message
    (``INFO psph: ...``, ``DEBUG psph.parallel: load imbalance ...``), the
    name left out where the message starts with it already (psph's own
    messages say ``psph: ...``, as the console shows them)."""

    def __init__(self) -> None:
        super().__init__("%(asctime)s %(levelname)s %(psph_name)s%(message)s")

    def format(self, record: logging.LogRecord) -> str:
        named = record.getMessage().startswith(record.name + ":")
        record.psph_name = "" if named else f"{record.name}: "
        return super().format(record)


def _report_interrupt(exc: KeyboardInterrupt) -> None:
    """Ctrl-C outside the time loop (which says where it stopped itself):
    one line that says what was interrupted. The KeyboardInterrupt goes on
    (the exit status stays that of SIGINT, 130); in a serial run its
    traceback, which only says where Python was, is not printed (under MPI
    the rank's hook prints its own line and ends the job)."""
    if not getattr(exc, "psph_reported", False):
        frames = traceback.extract_tb(exc.__traceback__)
        names = {f.name for f in frames}
        if any(os.sep + "codegen" + os.sep in f.filename for f in frames):
            what = ("while compiling the equations; no half-built module is kept (the next "
                    "run compiles them again); no output file was written")
        elif "post_process" in names:
            # (--post-process DIR, from setup: the run's files are only read)
            what = "while post-processing; the output files it reads are unchanged"
        elif "setup" in names:
            what = "during set-up, before the first step; no output file was written"
        else:
            what = ("after the last step, while finishing the run; its output files are "
                    "complete")
        logger.error("psph: %s %s", _how(exc), what)
        exc.psph_reported = True  # type: ignore[attr-defined]
    if get_communicator().is_parallel:
        return
    _quiet_reported_errors()


def _quiet_reported_errors() -> None:
    """A serial run's uncaught exception that psph has said in its own words
    (``psph_reported``: Ctrl-C, a failed output) ends the process with no
    traceback after it (status 1, or 130 for Ctrl-C); the exception itself
    goes on to the caller as before. (Under MPI the rank's hook,
    :func:`psph.parallel.guard.install_abort_on_exception`, does this.)"""
    previous = sys.excepthook
    if getattr(previous, "psph_quiet_interrupt", False):
        return

    def hook(exc_type: type[BaseException], value: BaseException, tb: Any) -> None:
        if getattr(value, "psph_reported", False):
            return  # psph has said what happened
        previous(exc_type, value, tb)

    hook.psph_quiet_interrupt = True  # type: ignore[attr-defined]
    sys.excepthook = hook


def _report_output_failure(exc: io.OutputWriteError, comm: Communicator,
                           log_file: str | None) -> None:
    """An output that could not be written (a full disk) ends the run with
    one message, as Ctrl-C does: which file, why, the last good output and
    what to do next. Every rank raised the same error (the writer agrees on
    it), so rank 0 says it once; an error of one rank alone (its directory)
    is said by that rank, whose hook then ends the job. The traceback goes
    to the log file, and to the console with ``-v`` (``--loglevel debug``)."""
    every_rank = getattr(exc, "psph_every_rank", False)
    if not every_rank or comm.rank == 0:
        last = getattr(exc, "psph_last_output", None)
        ranks = f" (on all {comm.size} ranks)" if every_rank and comm.size > 1 else ""
        then = (f"continue with --restart {last}" if last else "run it again")
        where = f"in {log_file}, and " if log_file else ""
        logger.error("psph: OutputWriteError%s: %s\npsph: make room for the output (or "
                     "write it elsewhere with -d DIR), then %s (the traceback: %son the "
                     "console with -v)", ranks, exc, then, where)
        logger.debug("psph: the traceback of the output that failed:", exc_info=exc)
    exc.psph_reported = True  # type: ignore[attr-defined]
    if not comm.is_parallel:
        _quiet_reported_errors()


def _enable_faulthandler() -> bool:
    """Turn on :mod:`faulthandler` (a crash in compiled code prints where
    Python was) on ``sys.stderr``, or, when that has no file descriptor (a
    notebook's stream, ``contextlib.redirect_stderr`` to a ``StringIO``), on
    the process's own standard error. Returns whether it is on: a process
    with neither runs without it rather than failing its set-up."""
    for stream in (sys.stderr, sys.__stderr__):
        if stream is None:
            continue
        try:
            faulthandler.enable(file=stream, all_threads=False)
            return True
        except (AttributeError, OSError, ValueError):
            continue  # (io.UnsupportedOperation: no fileno())
    return False


@contextlib.contextmanager
def _interrupt_between_steps(solver: Solver) -> Iterator[None]:
    """Ctrl-C (SIGINT) stops the run even when Python drops its
    KeyboardInterrupt: one that arrives while a weakref callback or a
    ``__del__`` runs (h5py's objects have them) is printed as "Exception
    ignored" and the run went on. The handler notes the signal, and the
    solver raises KeyboardInterrupt before its next step if it was dropped.
    SIGTERM, where nobody has set a handler for it, stops the run the same
    way with :class:`Terminated` (by default it ended the process at once,
    with no word of where the run was). Only in the main thread, and SIGINT
    only where it has Python's own handler."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    handled = []
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        handled.append(signal.SIGINT)
    if signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
        handled.append(signal.SIGTERM)
    if not handled:
        yield
        return
    caught: list[int] = []

    def interruption(signum: int) -> KeyboardInterrupt:
        return Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()

    def handler(signum: int, frame: Any) -> None:
        caught.append(signum)
        raise interruption(signum)

    @reads_only
    def raise_if_caught(solver: Any) -> None:
        if caught:
            raise interruption(caught[0])


    unraisable = sys.unraisablehook

    def quiet_dropped_interrupt(info: Any) -> None:
        # The interruption Python drops in a weakref callback or __del__ (h5py's
        # WeakValueDictionary) was noted by the handler and stops the run
        # (before its next step, or as the loop ends): its "Exception
        # ignored ... KeyboardInterrupt" traceback, on some ranks, said nothing
        # more. Any other unraisable error is printed as before.
        if caught and isinstance(info.exc_value, KeyboardInterrupt):
            return
        unraisable(info)

    previous = {signum: signal.signal(signum, handler) for signum in handled}
    if signal.SIGTERM in handled:
        _RUNS_SIGNALS["handler"] = handler
    solver.pre_step_callbacks.insert(0, raise_if_caught)
    sys.unraisablehook = quiet_dropped_interrupt
    try:
        with _backstop_after_sigterm() if signal.SIGTERM in handled else \
                contextlib.nullcontext():
            yield
        if caught:
            # dropped after the last step's check (in the final output's
            # h5py callbacks, say): it still stops the run, as it was meant to
            raise interruption(caught[0])
    finally:
        if sys.unraisablehook is quiet_dropped_interrupt:
            sys.unraisablehook = unraisable
        _RUNS_SIGNALS.pop("handler", None)
        for signum, was in previous.items():
            signal.signal(signum, was)
        solver.pre_step_callbacks.remove(raise_if_caught)


#: what the time loop of this process set up for SIGTERM (its handler, the
#: watcher's wakeup pipe), which a process forked during the run must not keep
_RUNS_SIGNALS: dict[str, Any] = {}


def _drop_the_runs_sigterm_in_a_child() -> None:
    """A process forked during the run (a worker of a ``multiprocessing``
    pool that a tool or callback starts) ends on SIGTERM as before, as
    ``Pool.terminate`` (and the end of a ``with Pool()`` block) expects: it
    keeps neither psph's handler (which printed a Terminated traceback in
    each worker) nor the wakeup pipe, whose byte made the parent's watcher
    end the parent, its run going well, after the grace time."""
    handler = _RUNS_SIGNALS.pop("handler", None)
    pipe = _RUNS_SIGNALS.pop("pipe", None)
    with contextlib.suppress(ValueError):  # (not the main thread: nothing to undo)
        if handler is not None and signal.getsignal(signal.SIGTERM) is handler:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
        if pipe is not None:
            signal.set_wakeup_fd(-1)
    if pipe is not None:
        # (its write end, open in the parent while the run lasts; the read
        # end the watcher may have closed, and the number be another file's)
        with contextlib.suppress(OSError):
            os.close(pipe[1])


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_drop_the_runs_sigterm_in_a_child)


#: seconds a process has after SIGTERM to end its run itself (it takes
#: milliseconds) before :func:`_backstop_after_sigterm` ends it
SIGTERM_GRACE = 30.0


@contextlib.contextmanager
def _backstop_after_sigterm(grace: float | None = None) -> Iterator[None]:
    """Python runs a signal's handler only when the main thread runs Python
    code: a main thread blocked for good (an MPI call whose partner never
    comes, an endless loop in compiled code) would ignore the SIGTERM that
    used to end the process. A thread woken by the signal (through the
    :func:`signal.set_wakeup_fd` pipe) ends the process with status 143 if
    the block has not ended ``grace`` seconds later. Nothing is done where the wakeup
    descriptor is someone else's (an event loop's). Main thread only."""
    grace = SIGTERM_GRACE if grace is None else grace
    read_end, write_end = os.pipe()
    os.set_blocking(write_end, False)
    old = signal.set_wakeup_fd(write_end, warn_on_full_buffer=False)
    if old != -1:
        signal.set_wakeup_fd(old)
        os.close(read_end)
        os.close(write_end)
        yield
        return

    # set when the block ends: the main thread ran Python code after the
    # signal, so it is not blocked; what it does next (a script that catches
    # the Terminated and works on) is its own
    ended = threading.Event()

    def watch() -> None:
        try:
            while True:
                try:
                    data = os.read(read_end, 64)
                except OSError:
                    return
                if not data:
                    return  # the block ended without SIGTERM
                if signal.SIGTERM in data:
                    break
        finally:
            os.close(read_end)
        if ended.wait(grace):
            return
        os.write(2, (f"psph: process {os.getpid()} got SIGTERM and its run has not ended "
                     f"within {grace:g} s (its main thread is blocked in an MPI call or "
                     "compiled code); the process ends now\n").encode())
        os._exit(128 + signal.SIGTERM)

    threading.Thread(target=watch, name="psph-sigterm-backstop", daemon=True).start()
    _RUNS_SIGNALS["pipe"] = (read_end, write_end)
    try:
        yield
    finally:
        ended.set()
        _RUNS_SIGNALS.pop("pipe", None)
        signal.set_wakeup_fd(-1)
        os.close(write_end)


def peak_rss_mib() -> float:
    """This process's peak resident memory so far, in MiB (0 where unknown)."""
    try:
        import resource
    except ImportError:  # not on POSIX
        return 0.0
    kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kib / (1024.0 * 1024.0) if sys.platform == "darwin" else kib / 1024.0


class Application:
    """Base class of psph applications (scenes).

    Parameters
    ----------
    fname
        Base name of output files (default: the script's name).
    output_dir
        Output directory (default ``<fname>_output``).
    domain
        A periodic :class:`psph.base.nnps.DomainManager` (or use
        :meth:`create_domain`).
    comm
        The psph communicator to run on (:mod:`psph.parallel.communicator`);
        by default every rank of the job.
    """

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        # A ported PySPH script calls post_process itself, after run(): Ctrl-C
        # there ends with one line too, and sys.exit on one rank ends the job.
        method = cls.__dict__.get("post_process")
        if inspect.isfunction(method) and not getattr(method, "_psph_guarded", False):
            guarded = _end_job_on_exit(method)
            guarded._psph_guarded = True  # type: ignore[attr-defined]
            cls.post_process = guarded  # type: ignore[method-assign]

    def __init__(self, fname: str | None = None, output_dir: str | None = None,
                 domain: Any = None, comm: Any = None) -> None:
        if fname is None:
            fname = os.path.splitext(os.path.basename(sys.argv[0] or "psph"))[0] or "psph"
        self.fname = fname
        # (a run given another name writes its products under that name)
        self._default_fname = fname
        self.output_dir = output_dir or f"{fname}_output"
        self.domain = domain
        self.args: list[str] = []
        self.options: argparse.Namespace = argparse.Namespace()
        self.particles: list[ParticleArray] = []
        self.solver: Solver | None = None
        self.equations: list[Any] = []
        #: the communicator (a one-rank one until :meth:`setup`, and in serial runs)
        self.comm: Communicator = SerialCommunicator()
        #: wall seconds of the run's parts before its restart (from the
        #: restart file; None if it has none recorded, 0 for a run that
        #: did not restart)
        self.wall_before: float | None = 0.0
        self._run_start: float | None = None
        #: the log file rank 0 writes (None: none)
        self._log_file: str | None = None
        self._run_comm = comm
        self.parallel_manager: ParallelManager | None = None
        self.nnps: Any = None
        self.tools: list[Any] = []
        self.scheme: Any = None
        #: the run's :class:`psph.solver.probes.ProbeRecorder` (None without probes)
        self.probes: Any = None
        self.arg_parse = self._make_parser()
        # PySPH's order: constants, the scheme, its options, then the scene's.
        self.initialize()
        self.scheme = self.create_scheme()
        if self.scheme is not None:
            # "resolve": the schemes of a SchemeChooser may share options.
            self.scheme.add_user_options(self.arg_parse.add_argument_group(
                "SPH scheme options", conflict_handler="resolve"))
        self.add_user_options(self.arg_parse.add_argument_group("scene options"))

    # -- to override ------------------------------------------------------------------
    def initialize(self) -> None:
        """Set scene constants (called first in ``__init__``, before
        :meth:`create_scheme` and the command-line options)."""

    def create_scheme(self) -> Any:
        """Return a :class:`psph.sph.scheme.Scheme` (or ``SchemeChooser``) to
        take the equations, solver and options from, or None (the default)."""
        return None

    def configure_scheme(self) -> None:
        """Configure ``self.scheme`` once the command line is known, usually
        with ``self.scheme.configure_solver(kernel=..., tf=..., ...)``."""

    def add_user_options(self, group: argparse._ArgumentGroup) -> None:
        """Add the scene's own command-line options to ``group``."""

    def consume_user_options(self) -> None:
        """Read ``self.options`` after parsing (set derived scene constants).

        A value the scene cannot run with is an :class:`OptionError`
        (``raise OptionError(f"--dx must be in (0, 0.25], got {o.dx}")``):
        the run says it as argparse says a bad option, once, status 2. Any
        other exception here keeps its traceback (a bug, not a bad value)."""

    def create_particles(self) -> list[ParticleArray]:
        """The whole scene's particle arrays (PySPH's way).

        Under MPI, psph calls this on every rank and keeps rank 0's
        particles, which it spreads over the ranks: fine for small scenes.
        Large scenes define :meth:`create_particles_share` instead; this
        method then returns the whole scene made by it.
        """
        if self._creates_shares():
            return list(self.create_particles_share(Share()))
        raise NotImplementedError("the application must define create_particles() "
                                  "(or create_particles_share())")

    def create_particles_share(self, share: Share) -> list[ParticleArray]:
        """This rank's share of the scene's particle arrays.

        Define this instead of :meth:`create_particles` for a scene too large
        to create on one rank. Every rank calls it with its
        :class:`~psph.solver.share.Share` and returns the same arrays (by
        name, properties and output arrays), holding only its own particles:
        the ``share.rank``-th of ``share.size`` consecutive pieces of the
        whole scene's particles, in the whole scene's order (``share.grid``,
        ``share.indices`` and ``share.range`` give such pieces; a small array
        may also be made whole on rank 0 and empty elsewhere). psph then
        numbers each array's particles (``gid``) in rank order, which is
        the serial order, and moves them to the ranks that own their
        region. A serial run calls it with ``Share()``, the whole scene.
        """
        raise NotImplementedError("the application must define create_particles() "
                                  "(or create_particles_share())")

    def _creates_shares(self) -> bool:
        return type(self).create_particles_share is not Application.create_particles_share

    def create_equations(self) -> list[Any]:
        """The groups of equations (default: the scheme's)."""
        if self.scheme is not None:
            return self.scheme.get_equations()
        raise NotImplementedError("the application must define create_equations() "
                                  "(or create_scheme())")

    def create_solver(self) -> Solver:
        """The solver (default: the scheme's, made by its ``configure_solver``)."""
        if self.scheme is not None:
            solver = self.scheme.get_solver()
            if solver is None:
                raise RuntimeError(
                    f"{type(self).__name__}: the scheme {type(self.scheme).__name__} has "
                    "no solver: call self.scheme.configure_solver(...) in "
                    "configure_scheme() (or define create_solver())")
            return solver
        raise NotImplementedError("the application must define create_solver() "
                                  "(or create_scheme())")

    def create_domain(self) -> Any:
        """A periodic DomainManager, or None (the default)."""
        return self.domain

    def create_probes(self) -> Any:
        """Pressure probes and water-level gauges to record during the run:
        a :class:`psph.solver.probes.ProbeRecorder`, or a list of probes
        (recorded every ``--probe-interval`` of simulated time, default
        :attr:`probe_interval`). None or ``[]`` (the default): none."""
        return None

    #: simulated time between probe samples when create_probes returns a list
    #: (0: after every step)
    probe_interval: float = 0.0
    #: scene options (dests) that change only what is reported (a summary
    #: file, a plot), not the physics: a restart need not repeat them
    report_options: tuple[str, ...] = ()
    #: the files the scene itself writes into its output directory under
    #: fixed names (figures, tables, histories: its products), as names or
    #: glob patterns relative to the directory. A new run sets an earlier
    #: run's products aside with its outputs (``--overwrite`` deletes
    #: them), so that they are never mixed with the new run's;
    #: :meth:`product_path` warns of a name not listed here.
    products: tuple[str, ...] = ()

    def product_files(self) -> list[str]:
        """The names (or glob patterns) of the scene's products in its output
        directory (see :attr:`products`); override when they depend on the
        options."""
        return list(self.products)

    def product_name(self, name: str) -> str:
        """The file name of the product ``name`` (or of a pattern) of this
        run: ``name`` itself for a run under the scene's own name, and
        ``<fname>_<name>`` for a run given another one (``--fname``), so
        that two runs in one directory never write or set aside each
        other's products."""
        return self._product_name_of(self.fname, name)

    def _product_name_of(self, fname: str, name: str) -> str:
        return name if fname == self._default_fname else f"{fname}_{name}"

    def _companion_names(self, fname: str) -> list[str]:
        """The names of the files beside the numbered ones of run ``fname``:
        its probe series, ``.info``, XDMF and XDMF index files."""
        from .probes import series_filename
        return [os.path.basename(series_filename(self.output_dir, fname)), f"{fname}.info",
                f"{fname}.xdmf", f"{fname}.index.hdf"]

    def _files_of_other_runs(self) -> list[str]:
        """The names of the files in the output directory that belong to
        the other runs there (other ``--fname``): their companions and
        products, which a new run of this name must not set aside even
        where one of its own products' patterns matches them."""
        if not os.path.isdir(self.output_dir):
            return []
        names = os.listdir(self.output_dir)
        keep: list[str] = []
        for run in sorted(io.series.run_names(self.output_dir) - {self.fname}):
            keep += self._companion_names(run) + [f"{run}.log"]
            patterns = [self._product_name_of(run, p) for p in self.product_files()]
            keep += [n for n in names if any(fnmatch.fnmatchcase(n, p) for p in patterns)]
        return keep

    def product_path(self, name: str) -> str:
        """The path of the product ``name`` in the output directory (created
        if needed), to write it there.

        A ``name`` that is not one of :meth:`product_files` is still
        written (the figure or table of a long run is not lost for a missing
        declaration), with an :class:`UndeclaredProductWarning`: a new run
        would not set an earlier run's copy of it aside, so an old copy could
        be taken for the new run's. The test suite turns that warning into
        an error, so the examples declare every product. A name spelled out
        in the scene's code is checked at set-up, before any step
        (:class:`UndeclaredProductError`).
        """
        patterns = self.product_files()
        if not any(fnmatch.fnmatchcase(name, pattern) for pattern in patterns):
            warnings.warn(
                f"{type(self).__name__}: the product file {name!r} is not among the "
                f"scene's products {patterns}: written, but a new run will not set "
                f"an earlier run's copy aside (add it to the class's 'products')",
                UndeclaredProductWarning, stacklevel=2)
        os.makedirs(self.output_dir, exist_ok=True)
        return os.path.join(self.output_dir, self.product_name(name))

    def _check_named_products(self) -> None:
        """Before any step: a product the scene's code writes under a name
        written out in it (``self.product_path("table.txt")``,
        ``self.save_figure(fig, "plot.png")``) must be one of
        :meth:`product_files`, or the run would end with its result written
        under a name a new run does not set aside. A name made at run time
        is checked when it is written (:meth:`product_path`)."""
        patterns = self.product_files()
        for name, path, line in _named_products(type(self)):
            if not any(fnmatch.fnmatchcase(name, pattern) for pattern in patterns):
                raise UndeclaredProductError(
                    f"{type(self).__name__} writes the product file {name!r} ({path}, line "
                    f"{line}), which is not among its products {patterns}: add it to the "
                    f"class's 'products' (a new run sets an earlier run's products aside, "
                    f"and only those)")

    def configure_solver(self) -> None:
        """Adjust the solver after the command line was applied."""

    def post_process(self, info_fname_or_directory: str) -> None:
        """Analyse the output after the run: ``info_fname_or_directory`` is the
        run's info file or its output directory (read it with
        :meth:`read_info`; :attr:`output_files` lists the output)."""

    def post_process_unsupported(self, why: str) -> NoReturn:
        """End ``--post-process DIR`` with a message saying why this scene
        cannot analyse an earlier run from its files (``why``), rather than
        silently doing nothing; exits with status 1."""
        script = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else type(self).__name__
        raise SystemExit(f"{script}: --post-process is not supported by "
                         f"{type(self).__name__}: {why}; its report is printed at the "
                         f"end of a run (rerun it, or restart from its last output)")

    def pre_step(self, solver: Solver) -> None:
        """Called before every step (when overridden, as in PySPH)."""

    def post_step(self, solver: Solver) -> None:
        """Called after every step (when overridden, as in PySPH)."""

    def post_stage(self, current_time: float, dt: float, stage: int) -> None:
        """Called after every stage of the integrator (when overridden)."""

    def create_tools(self) -> list[Any]:
        """Tools (:class:`psph.solver.tools.Tool`) whose ``pre_step``,
        ``post_step`` and ``post_stage`` run with the solver's."""
        return []

    def add_tool(self, tool: Any) -> None:
        """Run ``tool``'s overridden ``pre_step``/``post_step``/``post_stage``."""
        from .tools import Tool
        self._add_callbacks(tool, Tool)
        self.tools.append(tool)

    def customize_output(self) -> None:
        """Called at the end of :meth:`setup` (PySPH uses it to configure its
        viewer; output properties can also be changed here)."""

    def create_nnps(self) -> Any:
        """A neighbour search to use instead of the default, or None. psph has
        one neighbour search; an object returned here other than psph's
        :class:`psph.base.nnps.LinkedListNNPS` is reported and not used."""
        return None

    def create_inlet_outlet(self, particle_arrays: dict[str, ParticleArray]) -> Any:
        """Inlets and outlets: not in psph (see the README)."""
        return []

    # -- PySPH's helpers --------------------------------------------------------------
    @property
    def info_filename(self) -> str:
        """The run's info file (JSON: fname, output_dir, args, completed...)."""
        return os.path.abspath(os.path.join(self.output_dir, f"{self.fname}.info"))

    @property
    def output_files(self) -> list[str]:
        """The run's output files, in order."""
        return io.get_files(self.output_dir, self.fname)

    @property
    def num_procs(self) -> int:
        return self.comm.size

    def read_info(self, fname_or_dir: str, keep: Sequence[str] = ()) -> dict[str, Any]:
        """Read a run's info file (or, in a directory, the one of this run's
        name, ``<fname>.info``, or the directory's only one),
        parse that run's command line again and point :attr:`output_dir` at
        the directory the file is in. Returns the info dictionary.

        ``keep`` names options (attributes of :attr:`options`, such as a
        scene's ``json`` and ``no_plot``) whose values from this command
        line win over the run's: what a ``--post-process`` reports, not
        what the run was."""
        kept = {k: getattr(self.options, k) for k in keep}
        path = os.fspath(fname_or_dir)
        if os.path.isdir(path):
            path = self._info_file_in(path)
        with open(path) as fh:
            info = json.load(fh)
        self.args = list(info.get("args", self.args))
        self._parse(self.args, post_process=False)
        for k, v in kept.items():
            setattr(self.options, k, v)
        self.fname = info.get("fname", self.fname)
        info_dir = os.path.dirname(os.path.abspath(path))
        out = info.get("output_dir", self.output_dir)
        if os.path.realpath(out) != os.path.realpath(info_dir):
            out = info["output_dir"] = info_dir  # the directory was moved
        self.output_dir = self.options.output_dir = out
        return info

    def _info_file_in(self, directory: str) -> str:
        """The info file of this run's name (:attr:`fname`, ``--fname``) in
        ``directory``, or its only one: a directory may hold the runs of
        several names, and the first of them is not the one asked for."""
        found = sorted(glob.glob(os.path.join(glob.escape(directory), "*.info")))
        if not found:
            raise FileNotFoundError(f"read_info: no .info file in {directory!r}")
        own = os.path.join(directory, f"{self.fname}.info")
        if os.path.isfile(own):
            return own
        if len(found) == 1:
            return found[0]
        runs = ", ".join(os.path.basename(f)[:-5] for f in found)
        raise FileNotFoundError(
            f"read_info: no {self.fname}.info in {directory!r}, which holds the runs "
            f"{runs}: name one with --fname NAME, or pass its .info file")

    def _mayavi_config(self, code: str) -> None:
        """Write ``code`` (dedented) to ``mayavi_config.py`` in the output
        directory unless that file exists (PySPH's viewer reads it; psph
        keeps it so that such scripts run)."""
        import textwrap
        path = os.path.join(self.output_dir, "mayavi_config.py")
        if self.comm.rank == 0 and not os.path.exists(path):
            os.makedirs(self.output_dir, exist_ok=True)
            with open(path, "w") as fh:
                fh.write(textwrap.dedent(code))

    def dump_code(self, file: Any) -> None:
        """Write the generated Cython source to the open ``file``."""
        assert self.solver is not None
        file.write(self.solver._ae.print_source())

    # -- command line --------------------------------------------------------------------
    def _make_parser(self) -> argparse.ArgumentParser:
        p = _Parser(description=(self.__class__.__doc__ or "").strip()
                                    .split("\n")[0] or None)
        add = p.add_argument
        add("-d", "--directory", dest="output_dir", default=None,
            help="output directory (default: <name>_output)")
        add("-o", "--fname", default=None, help="base name of the output files")
        add("--tf", type=non_negative_float, default=None, help="final time")
        add("--dt", "--timestep", dest="dt", type=positive_float, default=None,
            help="time step (the first if adaptive)")
        add("--n-damp", type=non_negative_int, default=None,
            help="damp the time step of this many first steps (as PySPH)")
        add("--reorder-freq", type=non_negative_int, default=None,
            help="reorder particles in space-filling order every this many steps")
        add("--pfreq", type=non_negative_int, default=None,
            help="output every this many iterations (0: only the first and last)")
        add("--balance-interval", type=positive_int, default=None,
            help="under MPI, check the load balance every this many steps (default 50; "
                 "the first check is after the first step)")
        add("--max-steps", type=non_negative_int, default=None,
            help="stop after this many steps")
        add("--disable-output", action="store_true", help="write no output files")
        add("--overwrite", action="store_true",
            help="delete the output files of an earlier run in the output directory (its "
                 "numbered files, probe series, .info and XDMF files; after a restart "
                 "from one of its files, its later outputs) instead of moving them into "
                 "<fname>_superseded_<n>/")
        add("--openmp", action="store_true", default=False,
            help="run loops on OpenMP threads")
        add("--no-openmp", dest="openmp", action="store_false",
            help="run loops on one thread (the default)")
        add("--no-symmetric-pairs", dest="symmetric_pairs", action="store_false",
            default=True,
            help="evaluate every pair of neighbours from both sides with the equations' "
                 "loop, never once with their loop_pair (to compare the two)")
        add("--kernel", choices=sorted(KERNELS), default=None, help="the SPH kernel")
        # The last of the two wins, as in PySPH (a run script that appends
        # its user's options to its own defaults relies on it).
        add("--adaptive-timestep", dest="adaptive_timestep", action="store_true",
            default=None, help="adapt the time step")
        add("--no-adaptive-timestep", dest="adaptive_timestep", action="store_false",
            help="keep the time step fixed")
        add("--cfl", type=positive_float, default=None,
            help="CFL number for the adaptive step")
        add("--output-at-times", type=float, nargs="+", default=None,
            help="times at which to write output")
        add("--restart", "--restart-file", dest="restart", default=None, metavar="FILE",
            help="continue the run from this output file")
        add("--rescale-dt", type=positive_float, default=1.0,
            help="scale the time step by this factor on restart")
        add("--post-process", default=None, metavar="DIR_OR_INFO",
            help="only post-process this output (directory or .info file) and exit")
        add("--io-buffer", type=float, default=None, metavar="MIB",
            help="largest piece of particle data a rank moves to or from a file at "
                 f"once, in MiB (default {io.DEFAULT_BUFFER_BYTES / 2**20:g})")
        add("--restart-override", action="store_true",
            help="restart even from a file of another scene or other scene parameters "
                 "(the particles come from the file; the summary lists the differences)")
        add("--no-progress", action="store_true", help="no progress line")
        add("--deterministic", action="store_true",
            help="MPI load balance by the cost model only, so that repeated runs on "
                 "the same number of ranks give bitwise equal results (a rank slowed "
                 "by another job is not relieved)")
        add("--balance-cut-error", action="store_true",
            help="under MPI, probe each core's speed at the load checks and correct a "
                 "steady imbalance found with every core at speed (the cut's own error) "
                 "without waiting for it to cost a rebalance; off by default, as on 2 "
                 "ranks of a 2-core machine it measured no gain (docs/parallel.md)")
        add("--overlap-halo", action="store_true",
            help="under MPI, post the halo refreshes inside the evaluation that the plan "
                 "can overlap (the Adami walls' refresh) and complete them after the "
                 "fluid's own pair loop; the same results bit for bit; off by default, "
                 "as on 2 ranks of a 2-core machine it measured no faster "
                 "(docs/performance.md)")
        add("--probe-interval", type=float, default=None,
            help="simulated time between samples of the probes and gauges")
        add("--halo-skin", type=non_negative_float, default=0.3,
            help="MPI halo and periodic ghost skin as a fraction of the interaction "
                 "radius: halos and ghosts are rebuilt only after particles moved half "
                 "of it (0: every stage)")
        add("--collective-timeout", type=non_negative_float, default=None, metavar="SECONDS",
            help="MPI runs: end the job, naming the rank that did not arrive, when one "
                 "collective waits longer than this (default $PSPH_COLLECTIVE_TIMEOUT or "
                 "1800; 0: never)")
        add("-q", "--quiet", action="store_true", help="print only warnings and errors")
        add("--verbose", action="store_true", help="print debug messages")
        add("-v", "--loglevel", nargs="?", const="debug", default=None,
            choices=sorted(LOG_LEVELS), help="log level of the console (PySPH's -v)")
        add("--logfile", default=None,
            help="log file (default <output_dir>/<fname>.log; '' for none)")
        add("-l", "--print-log", action="store_true", help="(PySPH's; psph always prints)")
        add("--nnps", choices=NNPS_NAMES, default="ll",
            help="PySPH's neighbour search names; psph has one search (a cell-linked "
                 "list), which every name selects")
        _add_accepted_options(p)
        add("-z", "--compress-output", action="store_true",
            help="gzip the output files' datasets (PySPH's option; restarts and the "
                 "psph command read them as any other)")
        add("--print-source", action="store_true",
            help="print the generated Cython source and exit")
        return p

    def set_args(self, args: Sequence[str]) -> None:
        """The command line that :meth:`setup` and :meth:`run` parse when
        given none (PySPH's; by default ``sys.argv[1:]``)."""
        self._set_args = list(args)

    def _parse(self, argv: Sequence[str] | None, post_process: bool = True,
               agreed: bool = False) -> None:
        if argv is None:
            argv = getattr(self, "_set_args", None)
        self.args = list(sys.argv[1:] if argv is None else argv)
        self.options = self.arg_parse.parse_args(self.args)
        o = self.options
        if o.output_dir:
            self.output_dir = o.output_dir
        if o.fname:
            self.fname = o.fname
        if post_process and o.post_process:
            # PySPH's --post-process: analyse an earlier run and stop. Every
            # rank stops here, and none before the others are done: a plain
            # SystemExit on a rank whose post_process returns at once (rank >
            # 0) ended the whole job while rank 0 was still writing.
            from ..parallel.guard import CollectiveExit
            self.post_process(o.post_process)
            if self.comm.size > 1:
                self.comm.barrier()
            raise CollectiveExit(0)
        # A bad option value (an OptionError of consume_user_options) is
        # said as argparse says a bad option, once, with status 2 on every
        # rank; any other error there (a scene's bug) with its traceback,
        # as any other start-up error, once too (``agreed``: the run's
        # set-up, where every rank parses; not a post-processing's own parse).
        from ..parallel.guard import agree_on_start_errors
        ranks = self.comm if agreed else SerialCommunicator()
        with agree_on_start_errors(ranks, usage_errors=(OptionError,),
                                   prog=self.arg_parse.prog):
            if self.scheme is not None:
                self.scheme.consume_user_options(o)
            self.consume_user_options()
        with agree_on_start_errors(ranks, prog=self.arg_parse.prog):
            if self.scheme is not None:
                self.configure_scheme()
            if agreed:
                self._check_named_products()

    # -- logging ---------------------------------------------------------------------------
    def _setup_logging(self) -> None:
        o = self.options
        level = logging.DEBUG if o.verbose else logging.WARNING if o.quiet else logging.INFO
        if o.loglevel is not None:
            level = LOG_LEVELS[o.loglevel]
        root = logging.getLogger("psph")
        root.setLevel(logging.DEBUG)
        for h in list(root.handlers):
            if getattr(h, "_psph", False):
                root.removeHandler(h)
                h.close()
        self._log_file = None
        rank = self.comm.rank
        console = logging.StreamHandler(sys.stdout)
        console.setLevel(level if rank == 0 else logging.WARNING)
        console.setFormatter(logging.Formatter("%(message)s" if rank == 0 else
                                               f"[rank {rank}] %(message)s"))
        console._psph = True  # type: ignore[attr-defined]
        root.addHandler(console)
        if rank == 0 and o.logfile != "":
            os.makedirs(self.output_dir, exist_ok=True)
            self._log_file = o.logfile or os.path.join(self.output_dir, f"{self.fname}.log")
            fh = logging.FileHandler(self._log_file, mode="a")
            fh.setLevel(logging.DEBUG)
            fh.setFormatter(_LogFileFormatter())
            fh._psph = True  # type: ignore[attr-defined]
            root.addHandler(fh)
        root.propagate = False

    # -- parallel ------------------------------------------------------------------------
    def _setup_parallel(self) -> None:
        from ..parallel.communicator import install_parallel_reducer
        self.comm = get_communicator() if self._run_comm is None else self._run_comm
        # Reductions (parallel_reduce_array) span this run's ranks: none
        # beyond this one for a serial run, even inside a larger MPI job.
        if self.comm.size == 1:
            from ..base.reduce_array import set_parallel_reducer
            set_parallel_reducer(None)
        else:
            install_parallel_reducer(self.comm)
        # An uncaught exception ends the whole MPI job: this run's ranks, and
        # for a run on a one-rank communicator inside a larger job (one of
        # several serial runs, say) the job's, whose other ranks may wait for
        # this one in their own collectives (the hook of
        # psph.parallel.guard.guard_from_start, kept).
        job = self.comm if self.comm.size > 1 else get_communicator()
        if job.size > 1:
            from ..parallel.guard import install_abort_on_exception
            if getattr(sys.excepthook, "psph_abort_comm", None) is not job:
                install_abort_on_exception(job)
        # A crash in compiled code (a segmentation fault: an equation that
        # indexes past an array, a C library) prints where Python was, on the
        # rank that crashed, before the process dies (and the launcher ends
        # the job); without it the run ends with the signal's name only.
        if not faulthandler.is_enabled():
            _enable_faulthandler()

    def _probe_restart_file(self, path: str) -> None:
        """Rank 0 reads the restart file's metadata under a bound
        (:mod:`psph.solver.io.deadline`): libhdf5 loops forever on some
        damaged metadata, where a serial restart hung and an MPI one waited
        for the collective watchdog. Its errors are left to the read that
        follows, which names them as before. Collective."""
        from .io import deadline
        if self.comm.rank == 0:
            seconds = deadline.RESTART_HEADER_SECONDS
            with deadline.end_process_after(
                    seconds, f"psph: reading the metadata of the restart file {path!r} has "
                    f"not finished in {seconds:.0f} s: the file is damaged (libhdf5 loops "
                    "forever on some damaged HDF5 metadata), so the run is stopped; "
                    "restart from another output file"):
                try:
                    io.file_info(path)
                except Exception:
                    pass
        if self.comm.size > 1:
            self.comm.barrier()

    def _share_cores_among_ranks(self) -> None:
        """With ``--openmp`` under MPI, each rank runs its share of its
        machine's cores in OpenMP threads (OpenMP's default, every core for
        every rank, oversubscribes the cores; see
        :mod:`psph.parallel.threads`), unless ``OMP_NUM_THREADS`` is set.
        Before anything compiled with OpenMP is loaded, so libgomp reads it."""
        if not self.options.openmp or self.comm.size == 1:
            return
        from ..parallel.threads import threads_per_rank
        threads = threads_per_rank(self.comm)  # collective
        if os.environ.get("OMP_NUM_THREADS", "").strip():
            return
        os.environ["OMP_NUM_THREADS"] = str(threads)
        if self.comm.rank == 0:
            logger.info("psph: --openmp on %d ranks: %d OpenMP thread%s per rank, the "
                        "cores of each machine shared among its ranks (set OMP_NUM_THREADS "
                        "to choose)", self.comm.size, threads, "" if threads == 1 else "s")

    # -- the run ---------------------------------------------------------------------------
    @_end_job_on_exit
    def setup(self, argv: Sequence[str] | None = None) -> None:
        """Parse the command line, create everything and compile.

        PySPH's order: the solver, the equations, then the particles."""
        self._setup_parallel()
        self._parse(argv, agreed=True)  # (and the named products are checked)
        if self.comm.size > 1 and self.options.collective_timeout is not None:
            self.comm.start_watchdog(self.options.collective_timeout)
        self._lock_output_directory()
        if self.comm.size > 1:
            # A rank that ends the job (Ctrl-C, an error) removes the hidden
            # temporary files of the job's ranks on its machine: MPI Abort
            # kills the rank writing one before it can (io.atomic).
            import socket
            here = socket.gethostname()
            ranks = self.comm.allgather((here, os.getpid()))
            io.atomic.set_job_writers(self.output_dir,
                                      {pid for host, pid in ranks if host == here})
        self._setup_logging()
        if self.comm.rank > 0:
            # every rank generates the same code: one copy of its warnings is enough
            from ..codegen.plan import RankDependentWriteWarning
            warnings.filterwarnings("ignore", category=RankDependentWriteWarning)
        self._report_accepted_options()
        self._share_cores_among_ranks()
        if self._stale_temporaries:
            logger.info("psph: removed %d temporary files left in %s by runs that were "
                        "killed while writing: %s", len(self._stale_temporaries),
                        self.output_dir, ", ".join(self._stale_temporaries))
        o = self.options
        rank, size = self.comm.rank, self.comm.size
        # The set-up's parts that hold no collective call are agreed on
        # (agree_on_start_errors): an error in one, on any rank, ends every
        # rank with one message (a missing restart file said once, not once
        # per rank). Between them: the collectives that number the shares
        # and probe the restart file.
        from ..parallel.guard import agree_on_start_errors
        with agree_on_start_errors(self.comm):
            buffer_bytes = self._io_buffer_bytes()
            # PySPH's order: the solver, the equations, then the particles.
            self.solver = solver = self.create_solver()
            if solver is None:
                raise RuntimeError(f"{type(self).__name__}.create_solver() returned None")
            self.equations = list(self.create_equations())
            # Under MPI, each rank keeps only its share: the particles it created
            # as its share, or read from its rows of the restart file; the
            # parallel manager then moves them to their owners.
            per_rank = self._creates_shares()
            if _is_overridden(self, Application, "create_inlet_outlet"):
                raise NotImplementedError(
                    f"{type(self).__name__}.create_inlet_outlet: psph has no inlets or "
                    "outlets (see the README's list of PySPH modules psph does not have)")
            restart_data = None
            if o.restart:
                # No scene is created: each rank reads its rows of the file. A
                # scene made by shares gives its arrays' layout (an empty share)
                # to check the file against; one made whole is not made at all.
                if per_rank:
                    self.particles = list(self.create_particles_share(Share.nothing()))
            elif per_rank:
                self.particles = list(self.create_particles_share(Share(rank, size)))
            else:
                self.particles = list(self.create_particles())
        if o.restart:
            self._probe_restart_file(o.restart)  # collective
        elif per_rank:
            self._number_shares()  # collective
        with agree_on_start_errors(self.comm):
            if o.restart:
                restart_data = io.load_share(o.restart, rank, size, buffer_bytes=buffer_bytes)
                self.particles = self._particles_from_restart(
                    restart_data["arrays"], restart_data.get("parameters"))
                per_rank = True
            if self.scheme is not None:
                self.scheme.check_particles(self.particles)
            self._apply_options(solver)
            solver.set_io_buffer(buffer_bytes)
            self.configure_solver()
            if restart_data is not None:
                self._check_restart_scene(restart_data)
            domain = periodic_domain = self.domain if self.domain is not None \
                else self.create_domain()
            self.domain = domain
            self.nnps = self.create_nnps()
            if self.nnps is not None:
                logger.info("psph: create_nnps returned %s; psph uses its own neighbour "
                            "search", type(self.nnps).__name__)
            # (this rank's particles, before they move: the errors of
            # Solver.check_inputs said once, not once per rank)
            wrong = input_errors(self.particles)
            if not (per_rank and self.comm.size > 1):
                raise_input_error(wrong)
        if per_rank and self.comm.size > 1:
            # Each rank has its own share: the run's count of wrong
            # particles and its first one (of the lowest rank), said once.
            wrong = merge_input_errors(self.comm.allgather(wrong),  # collective
                                       [pa.name for pa in self.particles])
            with agree_on_start_errors(self.comm):
                raise_input_error(wrong)
        if self.comm.size > 1:
            from ..parallel.manager import ParallelManager
            if rank != 0 and not per_rank:
                for pa in self.particles:
                    pa.remove_particles(range(pa.get_number_of_particles()))
            pm = ParallelManager(self.particles, solver.dim,
                                 radius_scale=solver.kernel.radius_scale, comm=self.comm,
                                 domain=domain, skin=self.options.halo_skin)
            pm.distribute()
            solver.set_parallel_manager(pm)
            self.parallel_manager = pm
            domain = None
        elif domain is not None and hasattr(domain, "skin"):
            # Periodic ghosts keep the halo's skin (kept while they hold).
            domain.skin = self.options.halo_skin
        if o.print_source:
            from ..sph.acceleration_eval import AccelerationEval
            # Planning only: printing the source compiles nothing.
            integrator = solver._integ
            ae = AccelerationEval(self.particles, self.equations, solver.kernel,
                                  dim=solver.dim, steppers=integrator.steppers,
                                  stages=integrator.stage_names(), openmp=o.openmp,
                                  build=False, symmetric=o.symmetric_pairs,
                                  overlap_refreshes=o.overlap_halo)
            if rank == 0:
                print(ae.print_source())
            from ..parallel.guard import CollectiveExit
            raise CollectiveExit(0)
        solver.parameters = self._parameters()
        solver.setup(self.particles, self.equations, domain=domain, openmp=o.openmp,
                     symmetric=o.symmetric_pairs, overlap_halo=o.overlap_halo)
        if restart_data is not None:
            solver.load_restart_state(restart_data["solver_data"])
            before = restart_data["solver_data"].get("wall_time")
            self.wall_before = float(before) if isinstance(before, (int, float)) else None
            if o.rescale_dt != 1.0:
                solver.dt *= o.rescale_dt
                solver._dt_undamped *= o.rescale_dt
        # Every output file records the run's wall time so far, all its parts.
        solver.state_hooks.append(self._wall_state)
        # The info file names each output as it is complete: a process killed
        # outright (kill -9, the OOM killer, a lost node) says nothing more.
        solver.output_hooks.append(self._record_output)
        # (before the probes, which start their series file)
        self._set_aside_earlier_outputs(restart_data)
        self._setup_probes(periodic_domain, restart_data)
        summary = self._particle_summary()  # collective: every rank calls it
        if rank == 0:
            bi = solver._ae.build_info
            assert bi is not None
            logger.info("psph: %s, %s, %s", self.fname, summary,
                        f"compiled in {bi.seconds:.2f} s" if bi.compiled
                        else f"loaded cached module in {bi.seconds:.3f} s")
        self._add_callbacks(self, Application)
        for tool in self.create_tools() or []:
            self.add_tool(tool)
        self._write_info(0.0, completed=False)
        self.customize_output()

    def _set_aside_earlier_outputs(self, restart_data: dict | None) -> None:
        """Rank 0 moves the files of an earlier run in the output directory
        into a folder of their own (:func:`io.set_aside_outputs`: its
        numbered outputs, probe series, ``.info`` and XDMF files), once the
        solver is set up: a new run (or a restart from a middle file, or
        into another directory) would otherwise replace some of them and
        leave the rest in its series. A restart from a file of this
        directory keeps the files up to its own, and the folder gets copies
        of the series and ``.info`` it continues. ``--overwrite`` deletes
        them instead. Collective: the other ranks wait, and an error on
        rank 0 is raised on every rank."""
        if self.options.disable_output:
            return
        error = None
        if self.comm.rank == 0:
            try:
                self._set_aside_on_root(restart_data)
            except OSError as exc:
                error = f"{type(exc).__name__}: {exc}"
        if self.comm.size > 1:
            error = self.comm.bcast(error, root=0)
        if error is not None:
            raise io.OutputDirectoryError(
                f"cannot set aside the earlier run's files in the output directory "
                f"{self.output_dir!r}: {error}")

    def _set_aside_on_root(self, restart_data: dict | None) -> None:
        after = None
        if restart_data is not None:
            here = os.path.realpath(self.output_dir)
            if os.path.dirname(os.path.realpath(self.options.restart)) == here:
                after = int(restart_data["solver_data"]["iteration"])
        companions = self._companion_names(self.fname)
        overwrite = bool(self.options.overwrite)
        folder, moved = io.set_aside_outputs(self.output_dir, self.fname, after,
                                             companions=companions, remove=overwrite,
                                             products=[self.product_name(p) for p in
                                                       self.product_files()],
                                             keep=self._files_of_other_runs())
        if not moved:
            return
        listed = f"{moved[0]}{f' ... {moved[-1]}' if len(moved) > 1 else ''}"
        if overwrite:
            logger.warning("psph: %s held %d output files of an earlier run (%s); they "
                           "were deleted (--overwrite)", self.output_dir, len(moved), listed)
        else:
            logger.warning("psph: %s held %d output files of an earlier run (%s); this run "
                           "would have replaced or mixed with them, so they were moved, "
                           "unchanged, to %s (with its probe series, .info, XDMF and "
                           "product files; --overwrite deletes them instead)", self.output_dir,
                           len(moved), listed, folder)

    def _add_callbacks(self, obj: Any, base: type) -> None:
        """PySPH's rule: a ``pre_step``/``post_step``/``post_stage`` runs if
        ``obj`` overrides the one of ``base``."""
        assert self.solver is not None
        if _is_overridden(obj, base, "pre_step"):
            self.solver.add_pre_step_callback(obj.pre_step)
        if _is_overridden(obj, base, "post_step"):
            self.solver.add_post_step_callback(obj.post_step)
        if _is_overridden(obj, base, "post_stage"):
            self.solver._integ.set_post_stage_callback(obj.post_stage)

    def _report_accepted_options(self) -> None:
        """Say which PySPH options given change nothing in psph."""
        defaults = self.arg_parse.parse_args([])
        for flags, kw, why in ACCEPTED_OPTIONS:
            dest = _accepted_dest(flags, kw)
            if getattr(self.options, dest) != getattr(defaults, dest):
                logger.info("psph: option %s has no effect: %s", flags[-1], why)
        if self.options.nnps != "ll":
            logger.info("psph: --nnps %s: psph has one neighbour search (a cell-linked "
                        "list)", self.options.nnps)

    def _io_buffer_bytes(self) -> int:
        mib = self.options.io_buffer
        if mib is None:
            return io.DEFAULT_BUFFER_BYTES
        if not mib > 0:
            raise ValueError(f"--io-buffer must be a positive number of MiB, got {mib!r}")
        return max(1, int(mib * 2**20))

    def _number_shares(self) -> None:
        """Give the particles of every rank's share their serial ``gid``:
        the count of the lower ranks' particles plus their index."""
        names = [pa.name for pa in self.particles]
        if len(set(names)) != len(names):
            raise ValueError(f"create_particles_share returned two arrays of one name: "
                             f"{names}")
        if self.comm.size > 1:
            everyone = self.comm.allgather(sorted(names))
            if any(other != everyone[0] for other in everyone):
                bad = next(r for r, other in enumerate(everyone) if other != everyone[0])
                raise ValueError(f"create_particles_share returned arrays {everyone[0]} on "
                                 f"rank 0 but {everyone[bad]} on rank {bad}: every rank "
                                 "must return the same arrays (empty ones are fine)")
        for pa in sorted(self.particles, key=lambda a: a.name):
            n = pa.get_number_of_particles()
            first = self.comm.exscan_sum(n)
            pa.properties["gid"][:] = np.arange(first, first + n, dtype=np.int64)

    def _setup_probes(self, domain: Any, restart_data: dict | None) -> None:
        from .probes import ProbeRecorder
        probes = self.create_probes()
        if not probes:
            return
        if not isinstance(probes, ProbeRecorder):
            interval = self.options.probe_interval
            probes = ProbeRecorder(list(probes), interval=self.probe_interval
                                   if interval is None else interval)
        elif self.options.probe_interval is not None:
            probes.interval = float(self.options.probe_interval)
        assert self.solver is not None
        probes.attach(self.solver, domain=domain,
                      restart_file=self.options.restart,
                      restart_state=None if restart_data is None
                      else restart_data["solver_data"])
        self.probes = probes

    def _particle_summary(self) -> str:
        counts = {pa.name: pa.num_real_particles for pa in self.particles}
        counts = {k: int(self.comm.allreduce(v, "sum")) for k, v in counts.items()}
        total = sum(counts.values())
        ranks = f" on {self.comm.size} ranks" if self.comm.size > 1 else ""
        return f"{total} particles ({', '.join(f'{k}: {v}' for k, v in counts.items())}){ranks}"

    def _particles_from_restart(self, loaded: dict[str, ParticleArray],
                                parameters: dict[str, Any] | None = None
                                ) -> list[ParticleArray]:
        """The restart file's arrays; checked against the scene's layout
        (``self.particles``, empty arrays) when there is one. When they do
        not fit, the error says first which scene wrote the file, if another."""
        if not self.particles:
            return list(loaded.values())
        scene = (parameters or {}).get("scene")
        written_by = scene.get("application") if isinstance(scene, dict) else None
        this = type(self).__name__
        cause = (f" (it was written by the scene {written_by!r}, this run is {this!r})"
                 if written_by is not None and written_by != this else
                 self._restart_option_differences(parameters))
        names = [pa.name for pa in self.particles]
        missing = [n for n in names if n not in loaded]
        if missing:
            raise io.RestartMismatchError(
                f"restart file {self.options.restart!r}{cause} has no particle array "
                f"{missing[0]!r} (it has {sorted(loaded)})")
        out = []
        for pa in self.particles:
            new = loaded[pa.name]
            for prop in pa.properties:
                if prop not in new.properties:
                    raise io.RestartMismatchError(
                        f"restart file {self.options.restart!r}{cause}: array "
                        f"{pa.name!r} lacks property {prop!r}")
            new.set_output_arrays([p for p in pa.output_property_arrays
                                   if p in new.properties])
            out.append(new)
        return out

    def _restart_option_differences(self, parameters: dict[str, Any] | None) -> str:
        """The scene options in which a restart file of this scene differs
        from this run, as a note for an error (empty when none differ): a
        file made with another option (such as another wall model) lacks
        arrays or properties, and the option is the cause to name."""
        if self.solver is None or not isinstance((parameters or {}).get("scene"), dict):
            return ""
        diffs = [d for d in io.restart_mismatches(parameters, self._scene_record())
                 if d.startswith("option ")]
        return f" (it was made with other options: {'; '.join(diffs)})" if diffs else ""

    def _apply_options(self, solver: Solver) -> None:
        o = self.options
        solver.set_output_directory(self.output_dir)
        solver.set_output_fname(self.fname)
        if o.tf is not None:
            solver.set_final_time(o.tf)
        if o.dt is not None:
            solver.set_time_step(o.dt)
        if o.pfreq is not None:
            solver.set_print_freq(o.pfreq)
        if o.max_steps is not None:
            solver.set_max_steps(o.max_steps)
        if o.n_damp is not None:
            solver.set_n_damp(o.n_damp)
        if o.reorder_freq is not None:
            solver.reorder_freq = int(o.reorder_freq)
        if o.balance_interval is not None:
            solver.balance_interval = int(o.balance_interval)
        if o.disable_output:
            solver.set_disable_output(True)
        if o.compress_output:
            solver.set_compress_output(True)
        if o.kernel is not None:
            solver.kernel = KERNELS[o.kernel](dim=solver.dim)
        if o.adaptive_timestep is not None:
            solver.set_adaptive_timestep(o.adaptive_timestep)
        if o.cfl is not None:
            solver.set_cfl(o.cfl)
        if o.output_at_times is not None:
            solver.set_output_at_times(o.output_at_times)
        solver.show_progress = not (o.quiet or o.no_progress)
        if o.deterministic:
            solver.set_deterministic(True)
        if o.balance_cut_error:
            solver.balance_cut_error = True

    # -- one run per output directory; restart provenance --------------------------------
    def _lock_output_directory(self) -> None:
        """Rank 0 takes the output directory's lock (and removes temporary
        files of dead writers); every rank raises if another run owns it."""
        from .io.lock import DirectoryLock
        self._stale_temporaries: list[str] = []
        error = None
        if self.comm.rank == 0:
            lock = DirectoryLock(self.output_dir)
            try:
                lock.acquire()
                self._output_lock: DirectoryLock | None = lock
                self._stale_temporaries = io.remove_stale_temporaries(self.output_dir)
            except (io.DirectoryInUseError, io.OutputDirectoryError) as exc:
                error = (isinstance(exc, io.OutputDirectoryError), str(exc))
        if self.comm.size > 1:
            error = self.comm.bcast(error)
        if error is not None:
            unwritable, message = error
            raise (io.OutputDirectoryError if unwritable else io.DirectoryInUseError)(message)

    def _release_output_directory(self) -> None:
        lock = getattr(self, "_output_lock", None)
        if lock is not None:
            lock.release()
            self._output_lock = None

    def _scene_options(self) -> dict[str, Any]:
        """The values of the scene's and the scheme's own options."""
        dests: set[str] = set()
        for group in self.arg_parse._action_groups:
            if group.title in ("scene options", "SPH scheme options"):
                dests.update(a.dest for a in group._group_actions)
        dests -= set(self.report_options)
        return {d: getattr(self.options, d) for d in sorted(dests)
                if hasattr(self.options, d) and isinstance(
                    getattr(self.options, d), (int, float, str, bool, list, type(None)))}

    def _scene_record(self) -> dict[str, Any]:
        s = self.solver
        assert s is not None
        return io.scene_record(self.__class__.__name__, s.dim, repr(s.kernel),
                               self._scene_options())

    def _check_restart_scene(self, restart_data: dict[str, Any]) -> None:
        """A restart file of another scene or other scene parameters is an
        error, unless ``--restart-override``; then the differences are logged
        and recorded in the run's parameters and info file."""
        diffs = io.restart_mismatches(restart_data.get("parameters"), self._scene_record())
        self.restart_record = {"file": os.path.abspath(self.options.restart),
                               "t": float(restart_data["solver_data"]["t"]),
                               "iteration": int(restart_data["solver_data"]["iteration"]),
                               "differences": diffs,
                               "overridden": bool(diffs)}
        if not diffs:
            return
        listed = "; ".join(diffs)
        if not self.options.restart_override:
            raise io.RestartMismatchError(
                f"restart file {self.options.restart!r} does not match this run: {listed}. "
                "Restart with the scene and options the file was made with, or pass "
                "--restart-override to run on anyway (the particles come from the file).")
        if self.comm.rank == 0:
            logger.warning("psph: restarting from %s although it does not match this run "
                           "(--restart-override): %s; the particles, and what they were "
                           "made with, come from the file", self.options.restart, listed)

    def _parameters(self) -> dict[str, Any]:
        params: dict[str, Any] = {k: v for k, v in vars(self.options).items()
                                  if isinstance(v, (int, float, str, bool, list, type(None)))}
        s = self.solver
        assert s is not None
        params.update({"dim": s.dim, "kernel": repr(s.kernel), "integrator": repr(s.integrator),
                       "tf": s.tf, "dt": s.dt_user, "cfl": s.cfl,
                       "adaptive_timestep": s.adaptive_timestep, "pfreq": s.pfreq,
                       "nprocs": self.comm.size,
                       "argv": self.args, "application": self.__class__.__name__,
                       "scene": self._scene_record()})
        record = getattr(self, "restart_record", None)
        if record is not None:
            params["restart"] = record
        return params

    @_end_job_on_exit
    def solve(self) -> None:
        """Run the simulation that :meth:`setup` set up (PySPH's
        ``app.setup(argv); app.solve()``): :meth:`run` without set-up."""
        if self.solver is None or self.solver.integrator is None or \
                self.solver.integrator.acceleration_eval is None:
            raise RuntimeError(f"{type(self).__name__}.solve: the application is not set "
                               "up; call setup(argv) first, or run(argv)")
        self.run()

    @_end_job_on_exit
    def run(self, argv: Sequence[str] | None = None) -> None:
        """Set up (if not yet done) and run the simulation to the end."""
        if self.solver is None or self.solver.integrator is None or \
                self.solver.integrator.acceleration_eval is None:
            self.setup(argv)
        solver = self.solver
        assert solver is not None
        start = self._run_start = time.perf_counter()
        try:
            with _interrupt_between_steps(solver):
                solver.solve()
        except KeyboardInterrupt as exc:
            last = solver.last_output
            logger.error("psph: %s at iteration %d, t = %.6g; %s",
                         _how(exc), solver.iteration, solver.t,
                         f"the last complete output file is {last} (continue with "
                         f"--restart {last})" if last else "no output file was written")
            exc.psph_reported = True  # type: ignore[attr-defined]
            self._write_stopped_info(start, _how(exc))
            raise
        except BaseException as exc:
            self._write_stopped_info(start, f"{type(exc).__name__}: {exc}")
            if isinstance(exc, io.OutputWriteError):
                _report_output_failure(exc, self.comm, self._log_file)
            raise
        finally:
            if self.probes is not None:
                self.probes.close()
        wall = time.perf_counter() - start
        self._write_info(wall)
        removed = solver.removed_totals()  # collective
        if self.comm.rank == 0:
            steps = solver.timing["nsteps"]
            logger.info("psph: %d steps to t = %.6g in %.2f s (%.3f ms/step)%s", steps,
                        solver.t, wall, 1e3 * solver.timing["steps"] / max(steps, 1),
                        self._wall_in_all(wall))
            if removed:
                logger.warning("psph: particles that left the domain were removed from the "
                               "run (out_of_bounds='remove'): %s", ", ".join(
                                   f"{k} from {name!r}" for name, k in removed.items()))
            record = getattr(self, "restart_record", None)
            if record is not None:
                logger.info("psph: restarted from %s (t = %.6g, iteration %d)%s",
                            record["file"], record["t"], record["iteration"],
                            "; differences from the file (overridden): "
                            + "; ".join(record["differences"]) if record["overridden"]
                            else "")
        self._release_output_directory()

    def wall_total(self, wall: float) -> float | None:
        """The wall seconds of the whole run, all its parts, when this part
        took ``wall``: ``wall`` for a run that did not restart, that plus
        the earlier parts' after a restart (None if the restart file
        recorded none)."""
        return None if self.wall_before is None else self.wall_before + wall

    def _wall_in_all(self, wall: float) -> str:
        """What the run's summary adds to this part's wall time after a
        restart: the whole run's."""
        if not getattr(self, "restart_record", None):
            return ""
        total = self.wall_total(wall)
        return ("; the restarted part only (the file restarted from records no wall "
                "time)" if total is None else f"; the restarted part: {total:.2f} s in all, "
                "with the run before the restart")

    def _wall_state(self) -> dict[str, Any]:
        """The run's wall time so far, all its parts (an output file's
        ``wall_time``; nothing when the earlier parts' is unknown)."""
        part = 0.0 if self._run_start is None else time.perf_counter() - self._run_start
        total = self.wall_total(part)
        return {} if total is None else {"wall_time": total}

    def _write_info(self, wall: float, completed: bool | None = None) -> None:
        s = self.solver
        assert s is not None
        per_rank = None
        if self.parallel_manager is not None:
            st = self.parallel_manager.stats
            keys = ("imbalance", "n_local", "n_remote", "n_ghost", "n_halo_sent",
                    "comm_time", "n_rebalances", "n_updates")
            mine: dict[str, Any] = {k: st[k] for k in keys if k in st}
            mine["timers"] = dict(st.get("timers", {}))
            mine["steps_time"] = s.timing["steps"]
            per_rank = self.comm.allgather(mine)  # collective
        rss = self.comm.allgather(peak_rss_mib())  # collective
        removed = s.removed_totals()  # collective
        if self.comm.rank == 0:
            self._write_info_file(s, wall, completed, rss, per_rank, removed)
        # Every rank may read the file next (a PySPH post_process calls
        # read_info on all ranks): none goes on before it is complete.
        self.comm.barrier()

    def _write_stopped_info(self, start: float, why: str) -> None:
        """A run that stopped (Ctrl-C, SIGTERM, an error) left the info file
        that set-up wrote: no iteration, no output, as if nothing had run.
        Rank 0 records how far it got and why it stopped, with no collective
        (the other ranks may be anywhere); a failure to write (a full disk)
        leaves the run's own error to say what happened."""
        s = self.solver
        if s is None or self.comm.rank != 0:
            return
        try:
            self._write_info_file(s, time.perf_counter() - start, False, [peak_rss_mib()],
                                  None, None, stopped=why)
        except Exception:  # noqa: BLE001 - the run's own error goes on
            logger.debug("psph: could not record the stopped run in %s", self.info_filename,
                         exc_info=True)

    def _record_output(self, fname: str) -> None:
        """Rank 0 brings the info file up to date after each output (no
        collective; best effort, as :meth:`_write_stopped_info`): a run killed
        with no chance to record how far it got (SIGKILL) leaves an info file
        whose ``last_output`` is the file to restart from."""
        s = self.solver
        if s is None or self.comm.rank != 0:
            return
        part = 0.0 if self._run_start is None else time.perf_counter() - self._run_start
        try:
            self._write_info_file(s, part, False, [peak_rss_mib()], None, None)
        except Exception:  # noqa: BLE001 - a full disk: the next output says so
            logger.debug("psph: could not record the output %s in %s", fname,
                         self.info_filename, exc_info=True)

    def _write_info_file(self, s: Any, wall: float, completed: bool | None, rss: Any,
                         per_rank: Any, removed: dict[str, int] | None,
                         stopped: str | None = None) -> None:
        info = {"fname": self.fname, "output_dir": os.path.abspath(self.output_dir),
                "t": s.t, "tf": s.tf, "iterations": s.iteration, "wall_time": wall,
                # (after a restart "wall_time" is the restarted part)
                "wall_time_total": self.wall_total(wall),
                "timing": s.timing, "nprocs": self.comm.size,
                "args": self.args,
                "completed": bool(s._done()) if completed is None else completed,
                "cpu_time": wall,
                "last_output": s.last_output, "peak_rss_mib": rss}
        if s.out_of_bounds == "remove" and removed is not None:
            # the particles that left the domain (out_of_bounds="remove")
            info["removed"] = removed
        if stopped is not None:
            # (a run that stopped before its end: what stopped it)
            info["stopped"] = stopped
        record = getattr(self, "restart_record", None)
        if record is not None:
            info["restart"] = record
        if per_rank is not None:
            info["parallel"] = per_rank
        os.makedirs(self.output_dir, exist_ok=True)
        # Written whole, then renamed: a reader never sees half a file.
        tmp = self.info_filename + ".tmp"
        with open(tmp, "w") as fh:
            json.dump(info, fh, indent=2)
        os.replace(tmp, self.info_filename)

    @property
    def rank(self) -> int:
        return self.comm.rank
