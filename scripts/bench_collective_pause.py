"""What one collective costs after a pause in MPI calls, as a step's sync
points see it.

A step of the 2-rank dam break makes its two collectives (the time step's
``allreduce``, the domain update's ``alltoallv_bytes``) after 0.2-5 ms of
work without any MPI call. In a tight loop the same calls take a few
microseconds; at the step's sync points the trace
(``scripts/trace_sync_points.py``) shows them taking 25-85 us after the
last rank has entered. This script measures that cost as a function of the
pause, with psph's own communicator (its wrappers and the watchdog's marks
included), so that a change of the sync points can be priced:

for each ``--pause`` (us) and each call, ``--calls`` times: every rank works
for the pause (a NumPy pass over ``--touch`` MB, as an SPH pass streams
memory, repeated until the pause is over; 0 MB: a bare Python loop), then
makes the call. Every rank records its entry and exit; rank 0 prints, per
pause and call, the median over calls of **the latency after the last
entry** (each call's exits less the last rank's entry, so the waits for a
rank that came late are left out), and the median time in the call.

The calls: ``allreduce`` of 6 float64 (the time step's), and
``alltoallv_bytes`` of ``--bytes`` to each other rank (the refresh's: 32 kB
with the dam break's dynamic walls at dx 0.01).

Usage::

    mpiexec -n 2 python scripts/bench_collective_pause.py [--pause 0 250 2000] \\
        [--calls 200] [--rounds 3] [--bytes 32000] [--touch 3.2]
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any, Callable

import numpy as np

from psph.parallel.communicator import get_communicator


def work_for(seconds: float, junk: np.ndarray | None) -> None:
    """Busy for ``seconds``: passes over ``junk`` (or a bare loop)."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        if junk is not None:
            junk.sum()


def calls_of(comm: Any, nbytes: int) -> dict[str, Callable[[], Any]]:
    """The timed calls, by name."""
    x = np.zeros(6)
    size, rank = comm.size, comm.rank
    counts = [0 if q == rank else nbytes for q in range(size)]
    displs = np.concatenate([[0], np.cumsum(counts)[:-1]]).tolist()
    sendbuf = np.zeros(sum(counts), dtype=np.uint8)
    recvbuf = np.empty_like(sendbuf)
    layout = (counts, displs)
    return {
        "allreduce": lambda: comm.allreduce(x, "max"),
        "alltoallv_bytes": lambda: comm.alltoallv_bytes(sendbuf, layout, recvbuf, layout),
    }


def measure(comm: Any, pause_us: float, call: Callable[[], Any], calls: int,
            junk: np.ndarray | None) -> tuple[float, float] | None:
    """(median latency after the last entry, median time in the call), us,
    on rank 0 (None on the others)."""
    entries, exits = np.empty(calls), np.empty(calls)
    comm.barrier()
    for i in range(calls):
        work_for(pause_us * 1e-6, junk)
        entries[i] = time.perf_counter()
        call()
        exits[i] = time.perf_counter()
    every = comm.gather((entries, exits))
    if comm.rank != 0:
        return None
    assert every is not None
    last_entry = np.max([e for e, _ in every], axis=0)
    latency = np.concatenate([x - last_entry for _, x in every])
    inside = np.concatenate([x - e for e, x in every])
    return float(np.median(latency)) * 1e6, float(np.median(inside)) * 1e6


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--pause", type=float, nargs="+", default=[0.0, 250.0, 2000.0],
                   help="microseconds of work before each call")
    p.add_argument("--calls", type=int, default=200)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--bytes", type=int, default=32000, help="alltoallv_bytes to each rank")
    p.add_argument("--touch", type=float, default=3.2,
                   help="MB the work streams (0: a bare Python loop)")
    args = p.parse_args()
    if args.calls < 1 or args.rounds < 1 or args.bytes < 0 or min(args.pause) < 0:
        p.error("--calls and --rounds must be >= 1, --bytes and --pause >= 0")
    comm = get_communicator()
    if comm.size < 2:
        raise SystemExit("bench_collective_pause: run it under mpiexec -n 2 (or more)")
    junk = np.random.default_rng(comm.rank).random(int(args.touch * 1e6 / 8)) \
        if args.touch > 0 else None
    calls = calls_of(comm, args.bytes)
    rows: dict[tuple[float, str], list[tuple[float, float]]] = {}
    for _ in range(args.rounds):  # (rounds alternate the pauses and calls)
        for pause in args.pause:
            for name, call in calls.items():
                got = measure(comm, pause, call, args.calls, junk)
                if got is not None:
                    rows.setdefault((pause, name), []).append(got)
    if comm.rank == 0:
        print(f"{comm.size} ranks, {args.calls} calls x {args.rounds} rounds per row, work "
              f"streaming {args.touch:g} MB; us, medians over calls, then over rounds:")
        for (pause, name), vals in rows.items():
            lat = statistics.median(v[0] for v in vals)
            inside = statistics.median(v[1] for v in vals)
            print(f"  pause {pause:7.0f} us  {name:16s} latency after the last entry "
                  f"{lat:7.1f}  in the call {inside:7.1f}")


if __name__ == "__main__":
    main()
