"""A validation scene: an :class:`~psph.solver.application.Application` that
measures itself.

The accuracy suite's examples (dam break, hydrostatic tank, Taylor-Green,
elliptical drop) all do the same bookkeeping around their physics: they
record diagnostics at the start and after every step (in memory that does
not grow with the step count), time the run, print
one summary line, write it as JSON on request, and draw a figure unless
told not to. :class:`Scene` does that bookkeeping, so that an example only
says what it measures::

    class MyScene(Scene):
        @reads_only
        def record(self, solver):
            self.history.append((solver.t, max_speed(self.particles)))

        def post_process(self, info_fname):
            info = {"scene": "mine", "error": ...}   # collective work first
            if self.rank == 0:
                self.report(info, f"mine: error {info['error']:.3g}")
"""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any, Sequence

from .application import Application
from .history import History


def json_safe(obj: Any) -> Any:
    """``obj`` with every float that is NaN or infinite replaced by None, in
    nested dicts, lists and tuples (JSON has no NaN)."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


#: how a report prints a figure that does not exist yet (NaN: a sensor the
#: water has not reached, a window the run has not reached)
NOT_REACHED = "not reached"


def figure(value: Any, spec: str, scale: float = 1.0, unit: str = "") -> str:
    """``value * scale`` formatted with ``spec`` (e.g. ``"7.3f"``) and
    followed by ``unit``, or :data:`NOT_REACHED` (right-aligned to the
    spec's width, no unit) when it is None, NaN or infinite: a short run
    prints "not reached" for a sensor the water has not reached, never
    ``nan``. Its JSON is null (:func:`json_safe`)."""
    if value is None or not math.isfinite(float(value)):
        width = spec.lstrip("<>^=+- 0#").split(".")[0]
        return NOT_REACHED.rjust(int(width)) if width.isdigit() else NOT_REACHED
    return format(float(value) * scale, spec) + unit


def _restart_iteration(scene: Any, info: dict | None) -> int | None:
    """The iteration a run restarted from (None: it did not restart, or the
    record has none): from the run's info file ``info`` when given, else
    from ``scene`` (this process's run)."""
    record = info.get("restart") if info is not None else \
        getattr(scene, "restart_record", None)
    start = record.get("iteration") if isinstance(record, dict) else None
    return start if isinstance(start, int) else None


class Scene(Application):
    """An application with a history, a timed run, a summary and a figure.

    Adds the options ``--json FILE`` (write the summary there) and
    ``--no-plot``; subclasses that add options of their own call
    ``super().add_user_options(group)``.
    """

    #: diagnostics recorded by :meth:`record`, one row per call, in bounded
    #: memory (thinned evenly beyond ``history_rows`` rows; see
    #: :class:`~psph.solver.history.History`)
    history: History
    #: the most rows :attr:`history` holds
    history_rows: int = 65536
    #: seconds spent in :meth:`run` (set-up excluded when done before)
    run_wall: float = 0.0
    #: a restart may change these (they only choose what is reported)
    report_options = ("json", "no_plot")

    def add_user_options(self, group: argparse._ArgumentGroup) -> None:
        group.add_argument("--json", default=None, metavar="FILE",
                           help="also write the summary line as JSON to FILE")
        group.add_argument("--no-plot", action="store_true", help="do not draw the plot")

    def record(self, solver: Any) -> None:
        """Append this moment's diagnostics to :attr:`history` (at the start
        and after every step; collective reductions are allowed). Nothing by
        default. A record that only reads the particles should say so with
        :func:`~psph.base.read_only.reads_only` (enforced): under MPI the
        run then refreshes on the copies only what its steps leave stale."""

    def setup(self, argv: Sequence[str] | None = None) -> None:
        # A history from set-up on, so that a solver driven without
        # :meth:`run` (the profiling and benchmark scripts) can record.
        self.history = History(self.history_rows)
        super().setup(argv)

    def initial_history(self) -> History:
        """The history a run starts with: an empty one (the run then records
        its initial state). A scene whose output files keep its history
        returns, after a restart, the history the restart file kept, which
        the run continues (``examples/taylor_green.py``)."""
        return History(self.history_rows)

    def post_step(self, solver: Any) -> None:
        self.record(solver)

    def _add_callbacks(self, obj: Any, base: type) -> None:
        super()._add_callbacks(obj, base)
        cls = type(self)
        if obj is self and cls.post_step is Scene.post_step:
            assert self.solver is not None
            callbacks = self.solver.post_step_callbacks
            at = callbacks.index(self.post_step)
            if cls.record is Scene.record:
                # A scene that records nothing needs no post-step callback,
                # which would cost the solver a second health check every step.
                del callbacks[at]
            else:
                # The record itself, so that its declaration (@reads_only)
                # is what the solver sees.
                callbacks[at] = self.record

    def run(self, argv: Sequence[str] | None = None) -> None:
        """Set up if needed, record the initial state, run, and time it."""
        if self.solver is None:
            self.setup(argv)
        self.history = self.initial_history()
        if not self.history:
            self.record(self.solver)
        start = time.perf_counter()
        super().run(argv)
        self.run_wall = time.perf_counter() - start

    def wall_note(self, part: float | None = None, info: dict | None = None,
                  spec: str = ".2f") -> str:
        """What a summary line adds after its ``wall=...s`` in a restarted
        run, whose wall time is the restarted part's: ``" (the restarted
        part; 12.34s in all)"`` (the whole run's, from the restart file), or
        ``""`` for a run that did not restart. ``part`` defaults to
        :attr:`run_wall`; ``info`` is the run's info file (``--post-process``:
        its ``restart`` and ``wall_time_total``) instead of this run."""
        if info is not None:
            if not info.get("restart"):
                return ""
            total = info.get("wall_time_total")
        else:
            if not getattr(self, "restart_record", None):
                return ""
            total = self.wall_total(self.run_wall if part is None else part)
        if not isinstance(total, (int, float)) or not math.isfinite(total):
            return " (the restarted part)"
        return f" (the restarted part; {format(total, spec)}s in all)"

    def part_steps(self, steps: int, info: dict | None = None) -> int:
        """The steps of this part of a run whose last iteration is
        ``steps``: ``steps`` less the iteration restarted from (all of them
        for a run that did not restart); ``info`` as in :meth:`wall_note`."""
        start = _restart_iteration(self, info)
        return int(steps) - (start or 0)

    def steps_note(self, steps: int, info: dict | None = None) -> str:
        """``steps=N`` for a summary line: a run restarted from iteration 40
        that ended at 80 says ``steps=40 (the restarted part; 80 in all)``
        (it said ``steps=80`` for a 40-step part), as :meth:`wall_note`
        does for the wall time; ``info`` as there."""
        restarted = bool((info or {}).get("restart")) if info is not None else \
            bool(getattr(self, "restart_record", None))
        if not restarted:
            return f"steps={steps}"
        start = _restart_iteration(self, info)
        if start is None:
            return f"steps={steps} (in all, with the run before the restart)"
        return f"steps={int(steps) - start} (the restarted part; {steps} in all)"

    def report(self, info: dict, line: str) -> None:
        """Print the summary ``line``, and write ``info`` as JSON when ``--json``
        was given (NaN and infinite figures as ``null``: valid JSON). Call
        it on one rank (rank 0)."""
        print(line)
        path = getattr(self.options, "json", None)
        if path:
            with open(path, "w") as fh:
                json.dump(json_safe(info), fh, indent=1)

    def save_figure(self, fig: Any, filename: str) -> str:
        """Lay out, save (120 dpi, in the output directory) and close a
        matplotlib figure; returns its path. ``filename`` must be one of the
        scene's :attr:`products` (see :meth:`product_path`)."""
        import matplotlib.pyplot as plt

        path = self.product_path(filename)
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)
        return path
