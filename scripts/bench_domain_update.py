"""What a step's domain update costs on each rank, cut to what the plan says a
step can change against carrying everything.

Runs an example (default ``examples/dam_break.py``) in this process on every
rank of ``mpiexec -n P``, lets it run ``--warmup`` steps, then times the MPI
halos' per-step domain update in place, the particles left where they are,
in two ways that alternate round by round:

- **cut**: as a run does it (``ParallelManager.set_step_writes`` with the
  plan's ``stale_at_update`` and ``written``): the refresh carries only the
  halo properties a step can leave stale on the copies, the skin test scans
  only the arrays a step can move;
- **everything**: ``set_step_writes(None, None)``, as before: every halo
  property, every array.

Per way, per rank, the median over ``--rounds`` rounds of ``--calls`` calls,
in microseconds per call: the skin test (``_skin_flags``), the refresh's
pack and unpack without the exchange, and the whole update (``_keep_halos``:
the skin test, one ``Alltoallv`` with the flags and the values, the unpack;
with the wait for the other ranks, which call it in step); and the bytes one
update sends. Then, for scale, one ``allreduce`` of a number (the adaptive
time step's). Under ``MPI4PY_RC_THREAD_LEVEL=funneled`` (no watchdog) it
shows what MPI's ``MPI_THREAD_MULTIPLE`` costs each collective. Both ways
give the copies the same values (see ``tests/test_parallel_solver.py``).

Usage::

    mpiexec -n 2 python scripts/bench_domain_update.py [--warmup 30] [--rounds 7] \\
        [--calls 300] [--example PATH] -- --dx 0.01 --wall dynamic
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from typing import Any, Callable

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def per_call(fn: Callable[[], Any], calls: int) -> float:
    """Microseconds per call of ``fn`` over ``calls`` calls."""
    t0 = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - t0) / calls * 1e6


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--example", default=os.path.join(ROOT, "examples", "dam_break.py"))
    p.add_argument("--warmup", type=int, default=30)
    p.add_argument("--rounds", type=int, default=7)
    p.add_argument("--calls", type=int, default=300)
    p.add_argument("example_args", nargs=argparse.REMAINDER)
    args = p.parse_args()
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from profile_dam_break import measure_in_a_temporary_directory

    measure_in_a_temporary_directory(args.example, "psph-update",
                                     lambda app, out: measure(app, out, args))


def measure(app: Any, out: str, args: argparse.Namespace) -> None:
    """Run the warm-up steps in ``out``, then time the update both ways."""
    app.setup(["--disable-output", "--no-plot", "-q", "-d", out, "--max-steps",
               str(args.warmup)] + [a for a in args.example_args if a != "--"])
    solver = app.solver
    solver.solve()
    pm = solver.parallel_manager
    if pm is None:
        raise SystemExit("bench_domain_update: run it under mpiexec with 2 or more ranks")
    comm = solver.comm
    plan = solver.integrator.acceleration_eval.plan
    if not pm._keep_halos():
        pm._move_to_owners()
        pm._exchange_halos()
    ways = {"cut": (plan.stale_at_update, plan.written), "everything": (None, None)}
    times: dict[str, dict[str, list[float]]] = {w: {"skin": [], "pack": [], "update": []}
                                               for w in ways}
    sent: dict[str, int] = {}
    carried: list[tuple[str, list[str]]] = []
    for r in range(args.rounds):
        order = list(ways) if r % 2 == 0 else list(reversed(list(ways)))
        for way in order:
            pm.set_step_writes(*ways[way])
            if not pm._keep_halos():  # (the first after the call carries everything)
                raise SystemExit("bench_domain_update: the halos were not kept")
            items = pm._update_items()
            refresh = pm.halo._current_plan(items, 24)
            sent[way] = int(sum(refresh.send_layout[0])) - 24 * comm.size
            comm.barrier()
            times[way]["skin"].append(per_call(pm._skin_flags, args.calls))
            times[way]["pack"].append(per_call(
                lambda plan=refresh: (plan.pack(), plan.unpack()), args.calls))
            if way == "cut":
                carried = [(pa.name, list(props)) for pa, props in items]
            comm.barrier()
            times[way]["update"].append(per_call(pm._keep_halos, args.calls))
    # and one allreduce of a number (the adaptive time step's), for scale
    allreduce = []
    for _ in range(args.rounds):
        comm.barrier()
        allreduce.append(per_call(lambda: comm.allreduce(1.0, "max"), args.calls))
    mine = {w: {k: statistics.median(v) for k, v in t.items()} for w, t in times.items()}
    mine["allreduce"] = {"number": statistics.median(allreduce)}
    everyone = comm.gather((mine, sent, carried))
    if comm.rank == 0:
        assert everyone is not None
        print(f"{comm.size} ranks, {args.rounds} rounds of {args.calls} calls after "
              f"{args.warmup} steps; us per call, median of the rounds")
        print("cut: the update carries " + "; ".join(
            f"{name}: {', '.join(props)}" for name, props in everyone[0][2]))
        for way in ways:
            for part in ("skin", "pack", "update"):
                cells = "  ".join(f"{e[0][way][part]:8.1f}" for e in everyone)
                print(f"{way:10s} {part:7s} {cells}")
            print(f"{way:10s} bytes   " + "  ".join(f"{e[1][way]:8d}" for e in everyone))
        print("allreduce  number  " + "  ".join(f"{e[0]['allreduce']['number']:8.1f}"
                                                for e in everyone))


if __name__ == "__main__":
    main()
