"""A watchdog for collective operations: a rank that never arrives ends the job.

Without it, a rank that stalls (an endless loop in a user callback, a stuck
file system) or that leaves early (``sys.exit`` on one rank, whatever the
code) leaves every other rank waiting forever in its next collective, with
nothing printed.

Every collective of :class:`psph.parallel.communicator.MPICommunicator` is
numbered and marked on entry and exit (a few attribute writes). A daemon
thread per rank, polling a private duplicate of the communicator four times
a second (it never busy-waits), then does two things:

- **exit notices**: a rank whose Python interpreter ends sends its last
  collective number to the others. A rank that waits in (or later enters) a
  collective that the departed rank never reached aborts the job with::

      psph: rank 0 of 2 waits in allreduce (collective #12) at solver.py:310 in
      _step_size, but rank 1 has exited (after collective #11) ...

  A normal end, where every rank has passed every collective, is untouched.
- **labelled collectives**: a block of collectives that every rank must
  call together, as user code is easily written to call on one rank only
  (``Interpolator.interpolate``, a PySPH script's ``if rank == 0:``), is
  :meth:`Watchdog.labelled`. A rank that has waited in one for
  :data:`LABELLED_CHECK` seconds asks the others where they are; another
  rank waiting in a collective *outside* the block means it skipped the
  call, and the job ends at once with the label's advice::

      psph: rank 0 of 2 waits in Interpolator.interpolate (called at
      post.py:12 in post_step), but rank 1 waits in another collective call
      (allreduce at solver.py:310 in _step_size): ...

  A rank that exits while another waits in the block says so with the
  same advice (exit notices, above).
- **timeout**: a rank that has waited more than :attr:`Watchdog.timeout`
  seconds in one collective asks every rank where it is, and aborts the job
  naming the ranks that did not arrive and the line each is running::

      psph: collective watchdog: rank 0 of 2 waited 30 s in barrier (collective
      #7) at ...; rank 1 did not arrive: it is at scene.py:42 in post_step ...

The timeout is generous by default (:data:`DEFAULT_TIMEOUT`); set
``PSPH_COLLECTIVE_TIMEOUT`` (seconds, 0 turns it off) or the application's
``--collective-timeout``.

The thread needs MPI's ``MPI_THREAD_MULTIPLE`` (mpi4py's default); with a
lower thread level the watchdog is not started.
"""

from __future__ import annotations

import atexit
import os
import sys
import threading
import time
import traceback
from contextlib import contextmanager
from typing import Any, Iterator

#: seconds a rank may wait in one collective before the watchdog ends the job
DEFAULT_TIMEOUT = 1800.0

#: seconds between two polls of the watchdog thread
POLL_INTERVAL = 0.25

#: seconds a rank that timed out waits for the others to say where they are
ANSWER_WAIT = 5.0

#: seconds a rank waits in a labelled collective (:meth:`Watchdog.labelled`)
#: before it asks the others where they are, and between two such asks
LABELLED_CHECK, LABELLED_RECHECK = 1.0, 5.0

_TAG_QUERY, _TAG_REPLY, _TAG_EXIT = 7301, 7302, 7303

#: frames of these files are left out of the "where" of a rank
_INTERNAL = (os.path.join("psph", "parallel", "communicator.py"),
             os.path.join("psph", "parallel", "watchdog.py"),
             os.path.join("psph", "base", "reduce_array.py"))


def seconds_from_environment(variable: str, default: float, what: str) -> float:
    """The seconds the environment variable ``variable`` sets (``default``
    when it is unset or empty; 0 turns ``what`` off); a value that is no
    number, negative or NaN is an error naming the variable."""
    raw = os.environ.get(variable, "").strip()
    if not raw:
        return default
    try:
        value = float(raw)
    except ValueError:
        raise ValueError(f"{variable}={raw!r} is not a number of seconds "
                         f"(0 turns {what} off)") from None
    if value != value or value < 0:
        raise ValueError(f"{variable}={raw!r} must be 0 (off) or a positive "
                         "number of seconds")
    return value


def timeout_from_environment() -> float:
    """The timeout set by ``PSPH_COLLECTIVE_TIMEOUT`` (or the default)."""
    return seconds_from_environment("PSPH_COLLECTIVE_TIMEOUT", DEFAULT_TIMEOUT, "the watchdog")


#: psph's own files (for where a user's code called a labelled collective)
_PSPH_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep


def describe_stack(frame: Any, depth: int = 3, users_only: bool = False) -> str:
    """Where a thread is: its innermost ``depth`` frames outside psph's MPI
    layer (``users_only``: outside psph, the user's own code that called it)."""
    if frame is None:
        return "an unknown place"
    stack = [f for f in traceback.extract_stack(frame)
             if not f.filename.endswith(_INTERNAL) and "threading.py" not in f.filename
             and not (users_only and os.path.abspath(f.filename).startswith(_PSPH_DIR))]
    if not stack:
        return "an unknown place"
    cwd = os.getcwd() + os.sep
    parts = [f"{f.filename[len(cwd):] if f.filename.startswith(cwd) else f.filename}"
             f":{f.lineno} in {f.name}" for f in stack[-depth:]]
    return " <- ".join(reversed(parts))


class Watchdog:
    """Watch the collectives of one MPI communicator (see the module docstring).

    Parameters
    ----------
    comm
        The :class:`~psph.parallel.communicator.MPICommunicator` to watch.
    timeout
        Seconds one collective may last (0 or None: no timeout; exit
        notices are still handled).
    """

    def __init__(self, comm: Any, timeout: float | None = None) -> None:
        self.comm = comm
        self.rank, self.size = comm.rank, comm.size
        self.timeout = timeout_from_environment() if timeout is None else float(timeout)
        #: number of collectives entered so far, and the state of the current one
        self.seq = 0
        self.active = False
        self.op = ""
        self.entered = 0.0
        #: rank -> (last collective it passed, how it left)
        self.departed: dict[int, tuple[int, str]] = {}
        self.exit_note = ""
        #: the label and advice of the current :meth:`labelled` block, and
        #: the label of the collective this rank waits in
        self.label: str | None = None
        self.advice = ""
        self.op_label: str | None = None
        self._asked = 0.0
        self._main = threading.main_thread().ident
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._aborting = False
        self._relaxed = 0
        self._side = comm.mpi_comm.Dup()  # collective: every rank creates its watchdog
        self._thread = threading.Thread(target=self._run, name="psph-watchdog", daemon=True)
        self._thread.start()
        atexit.register(self.close)

    # -- called by the communicator around every collective (main thread) ---------
    def enter(self) -> None:
        self.seq += 1
        self.op = sys._getframe(2).f_code.co_name
        self.entered = time.monotonic()
        self.op_label = self.label
        self._asked = 0.0
        self.active = True
        if self.departed:
            self._check_departed()

    def leave(self) -> None:
        self.active = False

    @contextmanager
    def labelled(self, label: str, advice: str) -> Iterator[None]:
        """A block of collectives that every rank calls together (see the
        module docstring): a rank found waiting elsewhere while this one
        waits in the block ends the job, with ``advice`` on what to do."""
        outer = (self.label, self.advice)
        if self.label is None:  # (the outermost block names the call)
            self.label, self.advice = label, advice
        try:
            yield
        finally:
            self.label, self.advice = outer

    @contextmanager
    def no_timeout(self) -> Iterator[None]:
        """A block whose collectives may wait as long as they need (rank 0
        compiling while the others wait); exit notices still apply."""
        self._relaxed += 1
        try:
            yield
        finally:
            self._relaxed -= 1

    # -- the thread -----------------------------------------------------------------------
    def _run(self) -> None:
        MPI = self.comm.MPI
        status = MPI.Status()
        while not self._stop.wait(POLL_INTERVAL):
            try:
                while self._side.Iprobe(source=MPI.ANY_SOURCE, tag=MPI.ANY_TAG,
                                        status=status):
                    src, tag = status.Get_source(), status.Get_tag()
                    msg = self._side.recv(source=src, tag=tag)
                    if tag == _TAG_QUERY:
                        self._side.send(self._status(), dest=src, tag=_TAG_REPLY)
                    elif tag == _TAG_EXIT:
                        self.departed[src] = (int(msg["seq"]), str(msg["how"]))
                        self._check_departed()
                    # a late reply to an earlier query is dropped
                if self.active and self.timeout and not self._relaxed and \
                        time.monotonic() - self.entered > self.timeout:
                    self._timed_out()
                elif self.active and self.op_label is not None:
                    now = time.monotonic()
                    if now - self.entered > LABELLED_CHECK and \
                            now - self._asked > LABELLED_RECHECK:
                        self._asked = now
                        self._check_labelled()
            except Exception as exc:  # never let the watchdog itself hang or crash a run
                if self._stop.is_set():
                    return
                sys.stderr.write(f"psph: rank {self.rank}: the collective watchdog stopped: "
                                 f"{type(exc).__name__}: {exc}\n")
                return

    def _where(self, users_only: bool = False) -> str:
        main = self._main
        return describe_stack(None if main is None else sys._current_frames().get(main),
                              users_only=users_only)

    def _status(self) -> dict[str, Any]:
        return {"seq": self.seq, "active": self.active, "op": self.op,
                "waited": time.monotonic() - self.entered if self.active else 0.0,
                "where": self._where(), "label": self.op_label if self.active else None}

    def _ask_others(self) -> dict[int, dict[str, Any]]:
        """Every other rank's :meth:`_status`, as far as they answer within
        :data:`ANSWER_WAIT` (the watchdog thread; exit notices and queries
        that arrive meanwhile are handled)."""
        MPI = self.comm.MPI
        others = [r for r in range(self.size) if r != self.rank]
        for r in others:
            self._side.send(None, dest=r, tag=_TAG_QUERY)
        answers: dict[int, dict[str, Any]] = {}
        deadline = time.monotonic() + ANSWER_WAIT
        status = MPI.Status()
        while len(answers) < len(others) and time.monotonic() < deadline:
            if self._side.Iprobe(source=MPI.ANY_SOURCE, tag=MPI.ANY_TAG, status=status):
                src, tag = status.Get_source(), status.Get_tag()
                msg = self._side.recv(source=src, tag=tag)
                if tag == _TAG_REPLY:
                    answers[src] = msg
                elif tag == _TAG_QUERY:
                    self._side.send(self._status(), dest=src, tag=_TAG_REPLY)
                elif tag == _TAG_EXIT:
                    self.departed[src] = (int(msg["seq"]), str(msg["how"]))
            else:
                time.sleep(0.05)
        return answers

    def _check_labelled(self) -> None:
        """This rank waits in a labelled collective: end the job if another
        rank waits in a collective outside that block (it skipped the call)."""
        seq, label, advice = self.seq, self.op_label, self.advice
        answers = self._ask_others()
        if not self.active or self.seq != seq:
            return  # the collective completed meanwhile
        elsewhere = [(r, a) for r, a in sorted(answers.items())
                     if a["active"] and a.get("label") != label and a["waited"] > 0.5]
        if not elsewhere:
            return
        said = "; ".join(f"rank {r} waits in another collective call ({a['op']} at "
                         f"{a['where']})" for r, a in elsewhere)
        self._abort(f"psph: rank {self.rank} of {self.size} waits in {label} (called at "
                    f"{self._where(users_only=True)}), but {said}. {advice} Ending the job.")

    def _abort(self, message: str, code: int = 1) -> None:
        with self._lock:
            if self._aborting:
                return
            self._aborting = True
        self.comm.abort(message, code)

    def _check_departed(self) -> None:
        """Abort if this rank waits in a collective a departed rank never reached."""
        if not self.active:
            return
        for rank, (last, how) in sorted(self.departed.items()):
            if last < self.seq:
                inside = f" (in {self.op_label})" if self.op_label else ""
                advice = f" {self.advice}" if self.op_label else ""
                self._abort(
                    f"psph: rank {self.rank} of {self.size} waits in {self.op}{inside} "
                    f"(collective #{self.seq}) at {self._where()}, but rank {rank} has exited "
                    f"{how} (after collective #{last}), so it will never arrive.{advice} "
                    "Ending the job.")

    def _timed_out(self) -> None:
        seq, op, waited = self.seq, self.op, time.monotonic() - self.entered
        others = [r for r in range(self.size) if r != self.rank]
        answers = self._ask_others()
        if not self.active or self.seq != seq:
            return  # the collective completed meanwhile
        late = []
        for r in others:
            a = answers.get(r)
            if r in self.departed:
                late.append(f"rank {r} has exited {self.departed[r][1]}")
            elif a is None:
                late.append(f"rank {r} did not answer within {ANSWER_WAIT:g} s (stuck in "
                            "compiled code or a system call, or dead)")
            elif a["seq"] < seq:
                late.append(f"rank {r} did not arrive: it is at {a['where']} (its last "
                            f"collective was #{a['seq']})")
        if not late:
            late.append("every rank has arrived, but the collective does not complete")
        self._abort(
            f"psph: collective watchdog: rank {self.rank} of {self.size} waited "
            f"{waited:.0f} s in {op} (collective #{seq}) at {self._where()}; "
            + "; ".join(late) + f". Ending the job (timeout {self.timeout:g} s: set "
            "PSPH_COLLECTIVE_TIMEOUT or --collective-timeout, 0 turns it off).")

    # -- the end ---------------------------------------------------------------------------
    def note_exit(self, how: str) -> None:
        """Say how this rank leaves (``'with sys.exit(3) at x.py:7'``), for the
        notice the others receive."""
        self.exit_note = how

    def close(self) -> None:
        """Tell the other ranks this one leaves, and stop the thread (at exit)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=2 * POLL_INTERVAL + 1.0)
        how = self.exit_note or "(its Python interpreter ended)"
        try:
            reqs = [self._side.isend({"seq": self.seq, "how": how}, dest=r, tag=_TAG_EXIT)
                    for r in range(self.size) if r != self.rank]
            deadline = time.monotonic() + 2.0
            while reqs and time.monotonic() < deadline:
                reqs = [q for q in reqs if not q.Test()]
                if reqs:
                    time.sleep(0.01)
        except Exception:  # MPI already finalized: nothing more to tell
            pass
