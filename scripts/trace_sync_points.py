"""Who waits for whom at each of a step's collectives, and for how long.

Runs an example (default ``examples/dam_break.py``) in this process, as its
command line would, on every rank of ``mpiexec -n P``; after ``--warmup``
steps it records, for ``--steps`` steps, every communicator call of every
rank: its name, the wall clock (``time.perf_counter``, the host's monotonic
clock, which all processes of one machine share) and the process's CPU
seconds when the rank entered it and when it left it, and a mark at the
start of every step.

Rank 0 then sets the ranks' records side by side, call by call (every rank
makes the same collectives in the same order):

- the steps by the collectives they made (a plain step of the dam break on
  up to 8 ranks makes two: the time step's ``allreduce`` and the halo
  refresh's ``alltoallv_bytes``; a balancer's check or a rebalance adds
  more), with their wall time;
- for every collective of the steps of the most common kind (the *sync
  points*): each rank's wait (the last rank's entry less its own), how
  often each rank came last, and the call's own latency (its exit less the
  last entry); and the own work of each rank since the collective before
  (wall and CPU seconds): whether a rank waits because the other did more
  work between two sync points, or because its core was taken (CPU
  seconds short of the wall seconds).

Ranks on several machines do not share a clock: run it on one.

Usage::

    mpiexec -n 2 python scripts/trace_sync_points.py [--warmup 50] [--steps 300] \\
        [--example PATH] -- --dx 0.01 --wall dynamic [--overlap-halo]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from typing import Any

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: a record: (name, wall at entry, wall at exit, CPU at entry, CPU at exit);
#: a step's start is ("step", t, t, c, c)
Record = tuple


def record_calls(comm: Any, records: list[Record]) -> None:
    """Append a record to ``records`` for every timed communicator call of
    ``comm`` from now on (its ``_tic``/``_toc`` hooks)."""
    tic, toc = comm._tic, comm._toc
    clock, cpu = time.perf_counter, time.process_time
    open_calls: list[tuple[str, float, float]] = []

    def timed_tic() -> float:
        open_calls.append((sys._getframe(1).f_code.co_name, clock(), cpu()))
        return tic()

    def timed_toc(t0: float) -> None:
        toc(t0)
        name, w0, c0 = open_calls.pop()
        if not open_calls:  # (a call inside another is part of it)
            records.append((name, w0, clock(), c0, cpu()))

    comm._tic, comm._toc = timed_tic, timed_toc


def step_kinds(records: list[Record]) -> list[tuple[tuple[str, ...], int, int]]:
    """The steps of one rank's records: (the names of its calls, index of its
    mark, index of the next mark or the end)."""
    marks = [i for i, r in enumerate(records) if r[0] == "step"]
    ends = marks[1:] + [len(records)]
    return [(tuple(records[j][0] for j in range(a + 1, b)), a, b) for a, b in zip(marks, ends)]


def analyse(ranks: list[list[Record]]) -> dict[str, Any]:
    """The steps and sync points of every rank's records (see the module
    docstring). Seconds throughout; the ranks' records must hold the same
    calls in the same order."""
    names = [[r[0] for r in rec] for rec in ranks]
    if any(n != names[0] for n in names[1:]):
        raise ValueError("trace_sync_points: the ranks made different calls")
    rec0 = ranks[0]
    steps = step_kinds(rec0)
    kinds: dict[tuple[str, ...], list[float]] = {}
    for sig, a, b in steps:
        if b < len(rec0):  # (the last mark ends the last step)
            kinds.setdefault(sig, []).append(rec0[b][1] - rec0[a][1])
    out: dict[str, Any] = {"kinds": [
        {"calls": list(sig), "steps": len(w), "wall_mean": float(np.mean(w)),
         "wall_median": float(np.median(w))}
        for sig, w in sorted(kinds.items(), key=lambda kv: -len(kv[1]))]}
    if not steps:
        out["sync_points"] = []
        return out
    counts: dict[tuple[str, ...], int] = {}
    for sig, _, _ in steps:
        counts[sig] = counts.get(sig, 0) + 1
    common = max(counts, key=lambda s: counts[s])
    points = []
    for k, name in enumerate(common):
        waits, latency, seg_wall, seg_cpu, inside = [], [], [], [], []
        for sig, a, _ in steps:
            if sig != common:
                continue
            i = a + 1 + k
            prev = i - 1  # the collective before
            if k == 0:
                # the work since the last collective of the step before
                j = a - 1
                while j >= 0 and rec0[j][0] == "step":
                    j -= 1
                prev = j
            if prev < 0:
                continue
            entry = np.array([rec[i][1] for rec in ranks])
            exits = np.array([rec[i][2] for rec in ranks])
            waits.append(entry.max() - entry)
            latency.append(exits - entry.max())
            inside.append(exits - entry)
            seg_wall.append(np.array([rec[i][1] - rec[prev][2] for rec in ranks]))
            seg_cpu.append(np.array([rec[i][3] - rec[prev][4] for rec in ranks]))
        if not waits:
            continue
        w, lat = np.array(waits), np.array(latency)
        sw, sc = np.array(seg_wall), np.array(seg_cpu)
        last = np.argmin(w, axis=1)  # (the last to come waits nothing)
        points.append({
            "call": name, "index": k, "steps": len(w),
            "wait_mean": w.mean(axis=0).tolist(), "wait_median": np.median(w, axis=0).tolist(),
            "last_share": [float(np.mean(last == r)) for r in range(w.shape[1])],
            "latency_median": float(np.median(lat)),
            "inside_median": np.median(np.array(inside), axis=0).tolist(),
            "work_wall_median": np.median(sw, axis=0).tolist(),
            "work_cpu_median": np.median(sc, axis=0).tolist(),
            "work_cpu_mean": sc.mean(axis=0).tolist(),
        })
    out["sync_points"] = points
    return out


def summarise(result: dict[str, Any]) -> str:
    """The analysis as text, microseconds."""
    lines = ["steps by their collectives:"]
    for k in result["kinds"]:
        lines.append(f"  {k['steps']:5d} x [{', '.join(k['calls']) or 'none'}]: wall mean "
                     f"{1e3 * k['wall_mean']:.3f} ms, median {1e3 * k['wall_median']:.3f} ms")
    if result["sync_points"]:
        lines.append("sync points of the most common steps (us; one value per rank):")

    def us(v: list[float]) -> str:
        return " / ".join(f"{1e6 * x:.1f}" for x in v)

    for p in result["sync_points"]:
        lines.append(
            f"  {p['index'] + 1}. {p['call']} ({p['steps']} steps): wait mean "
            f"{us(p['wait_mean'])}, median {us(p['wait_median'])}; came last "
            f"{' / '.join(f'{100 * s:.0f} %' for s in p['last_share'])}; latency after the "
            f"last entry {1e6 * p['latency_median']:.1f}; time in the call, median "
            f"{us(p['inside_median'])}; own work before it, median wall "
            f"{us(p['work_wall_median'])}, CPU {us(p['work_cpu_median'])} (mean "
            f"{us(p['work_cpu_mean'])})")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--example", default=os.path.join(ROOT, "examples", "dam_break.py"))
    p.add_argument("--warmup", type=int, default=50)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("example_args", nargs=argparse.REMAINDER)
    args = p.parse_args()
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from profile_dam_break import load_scene

    app = load_scene(args.example)()
    out = os.path.join(tempfile.gettempdir(), f"psph-sync-{os.getppid()}")
    os.makedirs(out, exist_ok=True)
    app.setup(["--disable-output", "--no-plot", "-q", "-d", out, "--max-steps",
               str(args.warmup)] + [a for a in args.example_args if a != "--"])
    solver = app.solver
    solver.solve()  # the warm-up (and the initial evaluation)
    comm = solver.comm
    records: list[Record] = []

    def mark(_: Any) -> None:
        now, c = time.perf_counter(), time.process_time()
        records.append(("step", now, now, c, c))

    mark.psph_reads_only = True  # type: ignore[attr-defined]  # (only a clock)
    solver.add_pre_step_callback(mark)
    comm.barrier()
    record_calls(comm, records)
    solver.max_steps = solver.iteration + args.steps
    solver.solve()
    mark(solver)
    everyone = comm.gather(records)
    if comm.rank == 0:
        assert everyone is not None
        print(f"{comm.size} ranks, {args.steps} steps after {args.warmup}")
        print(summarise(analyse(everyone)))


if __name__ == "__main__":
    main()
