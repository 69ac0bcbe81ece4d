"""What a scene's declared read-only callbacks save a parallel step: the
domain updates cut to what a step leaves stale, against the full refresh a
callback without the declaration forces.

Runs a validation scene (default ``examples/dam_break_lobovsky.py``, whose
history ``record`` and pressure probes run after every step) in this
process on every rank of ``mpiexec -n P``, lets it run ``--warmup`` steps,
then alternates blocks of ``--block`` steps between:

- **declared**: the scene as it is (its ``record`` and the probes declared
  ``@reads_only``, held to it: the particles are read-only during each call):
  the domain updates carry only what a step can leave stale;
- **undeclared**: the same callbacks, each wrapped in a function that
  declares nothing (as every such callback was before the declaration): every
  update carries every halo property and the skin test scans every array.

Per way, per rank: the median over the blocks of the mean step (wall clock,
from one pre-step call to the next; each block's first step left out),
in microseconds, of it the post-step callbacks' time (the check of the
declaration included; and of that the time outside the communicator's
calls, the waits for the other ranks left out), and the halo refresh's
bytes per update. Then, in place,
what the declaration's check costs per callback call: the scene's arrays
made read-only and writable again around a call that does nothing, against
the bare call (median of ``--rounds`` rounds of 2000 calls).

Usage::

    mpiexec -n 2 python scripts/bench_read_only_callbacks.py [--warmup 50] \\
        [--blocks 20] [--block 20] [--example PATH] -- [--dx 0.005 ...]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from typing import Any

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--example", default=os.path.join(ROOT, "examples",
                                                     "dam_break_lobovsky.py"))
    p.add_argument("--warmup", type=int, default=50)
    p.add_argument("--blocks", type=int, default=20)
    p.add_argument("--block", type=int, default=20)
    p.add_argument("--rounds", type=int, default=7)
    p.add_argument("example_args", nargs=argparse.REMAINDER)
    args = p.parse_args()
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from profile_dam_break import measure_in_a_temporary_directory

    measure_in_a_temporary_directory(args.example, "psph-read-only",
                                     lambda app, out: measure(app, out, args))


def timed(cb: Any, seconds: list[float], declare: bool, comm: Any) -> Any:
    """``cb`` behind a function that adds its seconds to ``seconds[0]`` (and
    those outside the communicator's calls to ``seconds[1]``) and declares
    what ``cb`` does (``declare``) or nothing."""
    from psph.base.read_only import declared_writes, writes_only

    def clocked(*a: Any) -> Any:
        t0, c0 = time.perf_counter(), comm.comm_time
        try:
            return cb(*a)
        finally:
            wall = time.perf_counter() - t0
            seconds[0] += wall
            seconds[1] += wall - (comm.comm_time - c0)
    return writes_only(declared_writes(cb))(clocked) if declare else clocked


def measure(app: Any, out: str, args: argparse.Namespace) -> None:
    from psph.base.read_only import call_declared, declared_writes, reads_only

    app.setup(["--disable-output", "--no-plot", "-q", "-d", out, "--max-steps",
               str(args.warmup)] + [a for a in args.example_args if a != "--"])
    if hasattr(app, "record"):
        app.history = type(app.history)(app.history_rows)
        app.record(app.solver)
    solver = app.solver
    solver.solve()
    pm = solver.parallel_manager
    if pm is None:
        raise SystemExit("bench_read_only_callbacks: run it under mpiexec with 2 or more ranks")
    comm = solver.comm
    own = list(solver.post_step_callbacks)
    names = [getattr(cb, "__qualname__", repr(cb)) for cb in own]
    if not own or any(declared_writes(cb) is None for cb in own):
        raise SystemExit(f"bench_read_only_callbacks: the scene's post-step callbacks "
                         f"{names} are not all declared")
    in_callbacks = [0.0, 0.0]
    ways = {"declared": [timed(cb, in_callbacks, True, comm) for cb in own],
            "undeclared": [timed(cb, in_callbacks, False, comm) for cb in own]}
    marks: list[float] = []

    @reads_only
    def mark(_: Any) -> None:
        marks.append(time.perf_counter())

    solver.pre_step_callbacks.append(mark)
    steps: dict[str, list[float]] = {w: [] for w in ways}
    calls: dict[str, list[float]] = {w: [] for w in ways}
    busy: dict[str, list[float]] = {w: [] for w in ways}
    sent: dict[str, list[int]] = {w: [] for w in ways}
    cut: dict[str, bool] = {}
    for b in range(args.blocks):
        order = list(ways) if b % 2 == 0 else list(reversed(list(ways)))
        for way in order:
            solver.post_step_callbacks[:] = ways[way]
            del marks[:]
            in_callbacks[:] = [0.0, 0.0]
            comm.barrier()
            solver.max_steps = solver.iteration + args.block + 1
            solver.solve()  # (agrees on the cut at its start, as a run does)
            cut[way] = pm._stale is not None
            items = pm._update_items()
            sent[way].append(int(sum(pm.halo._current_plan(items, 24).send_layout[0])))
            d = [t1 - t0 for t0, t1 in zip(marks[1:], marks[2:])]
            steps[way].append(statistics.mean(d) * 1e6)
            calls[way].append(in_callbacks[0] / (args.block + 1) * 1e6)
            busy[way].append(in_callbacks[1] / (args.block + 1) * 1e6)
    solver.post_step_callbacks[:] = own
    # the declaration's check alone, on these arrays
    particles = solver.particles

    def nothing(_: Any) -> None:
        return None

    bare, held = [], []
    for _ in range(args.rounds):
        t0 = time.perf_counter()
        for _ in range(2000):
            nothing(solver)
        t1 = time.perf_counter()
        for _ in range(2000):
            call_declared(nothing, particles, {}, solver)
        t2 = time.perf_counter()
        bare.append((t1 - t0) / 2000 * 1e6)
        held.append((t2 - t1) / 2000 * 1e6)
    nprops = sum(len(pa.properties) + len(pa.constants) for pa in particles)
    mine = ({w: statistics.median(v) for w, v in steps.items()},
            {w: int(statistics.median(v)) for w, v in sent.items()}, cut,
            statistics.median(held) - statistics.median(bare),
            {w: statistics.median(v) for w, v in calls.items()},
            {w: statistics.median(v) for w, v in busy.items()})
    everyone = comm.gather(mine)
    if comm.rank == 0:
        assert everyone is not None
        print(f"{comm.size} ranks, {args.blocks} blocks of {args.block} steps per way after "
              f"{args.warmup} steps; post-step callbacks: {', '.join(names)}")
        print("per rank: us per step (median of the blocks' means), of it in the "
              "post-step callbacks (and of that outside MPI calls), bytes a refresh "
              "sends, cut")
        for way in ways:
            cells = "  ".join(f"{e[0][way]:9.1f} {e[4][way]:8.1f} ({e[5][way]:8.1f}) "
                              f"{e[1][way]:7d} {str(e[2][way]):5s}" for e in everyone)
            print(f"{way:10s} {cells}")
        ratio = "  ".join(f"{e[0]['declared'] / e[0]['undeclared']:9.4f}" for e in everyone)
        print(f"declared / undeclared   {ratio}")
        print(f"the check per call ({nprops} arrays on rank 0), us: " +
              "  ".join(f"{e[3]:.2f}" for e in everyone))


if __name__ == "__main__":
    main()
