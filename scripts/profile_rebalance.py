"""Where a rebalance's time goes: the cost model, bisection, migration, halos,
and what the step after it pays.

Runs an example (default ``examples/dam_break.py``) in this process under
``mpiexec -n P``, lets it settle for ``--warmup`` steps, then forces
``--rebalances`` rebalances by cost, ``--gap`` steps apart. Each forced
rebalance takes the cost model's weights with one rank's weights scaled by
``1 + --shift`` (alternately up and down), so the cut moves as after a
measured imbalance of that size and particles do migrate. Every part of a
rebalance is timed on every rank (wall seconds):

- ``neighbours for the model``: the neighbour search the cost model counts
  with, ``model``: the model's per-particle costs, ``calibrate``;
- ``decompose`` (the bisection), ``migrate``, ``halo build``;
- ``balancer (the rest)``: the balancer's own Python and its collectives;
- ``next step extra``: the step after a rebalance less the median of the
  steps between rebalances (re-binding, the refresh's new layout, the
  neighbour search over moved memory);
- the first check's rebalance (the cost model's, from the split by count),
  for comparison.

Rank 0 prints the medians over the rebalances, one column per rank.

Usage::

    mpiexec -n 2 python scripts/profile_rebalance.py [--rebalances 8] [--gap 20] \\
        [--shift 0.05] -- --dx 0.01 --disable-output --no-plot -q --wall dynamic
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections import defaultdict
from typing import Any, Callable

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


#: whether the timers record (only inside a forced rebalance)
_ACTIVE = [False]
#: the clock of the timers (``--clock``)
CLOCK: list[Callable[[], float]] = [time.perf_counter]


def _timed(store: dict[str, list[float]], label: str, fn: Callable[..., Any]
           ) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        if not _ACTIVE[0]:
            return fn(*args, **kwargs)
        t0 = CLOCK[0]()
        try:
            return fn(*args, **kwargs)
        finally:
            store[label][-1] += CLOCK[0]() - t0
    return wrapper


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--example", default=os.path.join(ROOT, "examples", "dam_break.py"))
    parser.add_argument("--warmup", type=int, default=30)
    parser.add_argument("--rebalances", type=int, default=8)
    parser.add_argument("--gap", type=int, default=20)
    parser.add_argument("--shift", type=float, default=0.05)
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                        help="wall seconds, or the main thread's CPU seconds (the "
                             "waits in collectives left out)")
    parser.add_argument("--cprofile", metavar="N", type=int, default=0,
                        help="print rank 0's N costliest functions (cProfile) inside "
                             "the rebalances")
    parser.add_argument("argv", nargs="*")
    args = parser.parse_args()
    CLOCK[0] = time.perf_counter if args.clock == "wall" else time.thread_time
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from profile_dam_break import load_scene

    import psph.parallel.load_balance as lb
    from psph.base.read_only import reads_only

    app = load_scene(args.example)(fname="profile_rebalance")
    app.setup(args.argv + ["--max-steps", "1000000"])
    solver = app.solver
    pm = solver.parallel_manager
    if pm is None:
        raise SystemExit("profile_rebalance: run under mpiexec -n 2 or more")
    balancer = solver.load_balancer
    balancer.configure(interval=10 ** 9, early_interval=0)  # no checks of its own
    comm = solver.comm
    parts: dict[str, list[float]] = defaultdict(list)
    labels = ["neighbours for the model", "model", "calibrate", "decompose", "migrate",
              "halo build"]
    ae = solver._ae
    ae.update_nnps = _timed(parts, labels[0], ae.update_nnps)
    ae.particle_costs = _timed(parts, labels[1], ae.particle_costs)
    lb.calibrate = _timed(parts, labels[2], lb.calibrate)
    pm._decompose = _timed(parts, labels[3], pm._decompose)
    pm._migrate = _timed(parts, labels[4], pm._migrate)
    pm._exchange_halos = _timed(parts, labels[5], pm._exchange_halos)

    marks: list[float] = []
    after_at: list[int] = []
    total: list[float] = []
    moved: list[int] = []
    due = {args.warmup + k * (args.gap + 1): k for k in range(args.rebalances)}

    profiler = None
    if args.cprofile and comm.rank == 0:
        import cProfile
        profiler = cProfile.Profile(time.thread_time if args.clock == "cpu"
                                    else time.perf_counter)

    def pre_step(_: Any) -> None:
        marks.append(CLOCK[0]())

    def force_rebalance() -> None:
        k = due.get(solver.iteration)
        if k is None:
            return
        for label in labels:
            parts[label].append(0.0)
        sign = 1.0 if k % 2 == 0 else -1.0
        scale = 1.0 + sign * args.shift if comm.rank == 0 else 1.0
        _ACTIVE[0] = True
        if profiler is not None:
            profiler.enable()
        t0 = CLOCK[0]()
        costs = solver._particle_costs()
        weights = lb.calibrate(costs, {n: float(c.sum()) for n, c in costs.items()}, comm)
        weights = {n: w * scale for n, w in weights.items()}
        balancer._do_rebalance(weights, time.perf_counter())
        total.append(CLOCK[0]() - t0)
        if profiler is not None:
            profiler.disable()
        _ACTIVE[0] = False
        moved.append(sum(s for s, _ in pm.last_migration.values()))
        after_at.append(solver.iteration)

    # (every rebalance's wall seconds, the first check's included)
    every: list[float] = []
    inner = balancer._rebalance

    def timed_rebalance(weights: Any) -> None:
        t0 = CLOCK[0]()
        inner(weights)
        every.append(CLOCK[0]() - t0)

    balancer._rebalance = timed_rebalance
    # The forced rebalance runs right after the balancer's own check, where a
    # rebalance of a run falls (a post-step callback moving particles could
    # not be declared read-only); the clock only reads, so the domain
    # update stays cut to what the plan says.
    checked = balancer.after_step

    def after_step(*a: Any, **k: Any) -> Any:
        result = checked(*a, **k)
        force_rebalance()
        return result

    balancer.after_step = after_step  # type: ignore[method-assign]
    solver.add_pre_step_callback(reads_only(pre_step))
    solver.max_steps = args.warmup + args.rebalances * (args.gap + 1) + 2
    solver.solve(show_progress=False)
    # step i (1-based) runs from marks[i-1] to marks[i]; a rebalance after
    # step i falls in the interval that ends at marks[i]
    durations = np.diff(np.array(marks))
    step_of = np.arange(1, len(marks))
    reb = dict(zip(after_at, total))
    clean = [d for i, d in zip(step_of, durations) if i not in reb and i - 1 not in reb
             and i > args.warmup // 2]
    step_times = clean
    after = [durations[i] for i in range(len(durations)) if step_of[i] - 1 in reb]
    normal = float(np.median(step_times))
    rows = {label: float(np.median(v)) for label, v in parts.items() if v}
    rows["rebalance total"] = float(np.median(total))
    rows["balancer (the rest)"] = rows["rebalance total"] - sum(
        rows[lb_] for lb_ in labels if lb_ in rows)
    rows["next step extra"] = float(np.median(after)) - normal
    rows["step (median)"] = normal
    rows["first check's rebalance"] = every[0] if len(every) > len(total) else 0.0
    rows["particles sent"] = float(np.median(moved))
    gathered = comm.allgather(rows)
    if comm.rank == 0:
        print(f"{'ms (median of %d rebalances)' % args.rebalances:34s}"
              + "".join(f"{'rank %d' % r:>10s}" for r in range(comm.size)))
        for label in list(rows):
            vals = [g[label] for g in gathered]
            if label == "particles sent":
                print(f"{label:34s}" + "".join(f"{v:10.0f}" for v in vals))
            else:
                print(f"{label:34s}" + "".join(f"{1e3 * v:10.3f}" for v in vals))
        if profiler is not None:
            import pstats
            order = os.environ.get("PSPH_PROFILE_SORT", "tottime")
            pstats.Stats(profiler).sort_stats(order).print_stats(args.cprofile)


if __name__ == "__main__":
    main()
