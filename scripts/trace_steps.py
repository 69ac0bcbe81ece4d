"""Every step of a run, on every rank: busy and waiting seconds, CPU, the core.

Runs an example (default ``examples/dam_break.py``) as its own command line
would, in this process (under ``mpiexec -n P`` on every rank), and records
at the start of every step, per rank:

- the wall clock and the seconds spent so far inside communicator calls
  (so a step's *wait* is the communicator seconds it added and its *busy*
  seconds the rest of its wall time: what the load balancer measures);
- the process's CPU seconds and its involuntary context switches (a step
  whose CPU seconds fall short of its busy wall seconds lost its core to
  another process for the difference);
- the core it last ran on (``/proc/self/stat``; Linux only, else -1);
- the rebalances so far;
- the seconds of the step's compiled passes (what the balancer is handed);
- the time of a fixed reference workload (the best of three sums of the
  same 32,768 doubles, about 10 us): a step whose passes are slow while
  the reference is not was slow by its particles (their number, their
  order in memory), one whose reference is slow too ran on a slowed core
  (on a VM, another tenant on the same physical core).

It also records every check of the load balancer (the step, the load it
measured, the imbalance) and, every ``--model-every`` steps, the cost
model's imbalance of the particles as they are (its time is taken out of
the step it falls in). Rank 0 writes everything as JSON to ``--out``;
:func:`summarise` (also ``python scripts/trace_steps.py --show FILE``)
prints it per window of steps. ``scripts/bench_parallel.py --trace`` runs
every parallel run through this script.

Usage::

    mpiexec -n 2 python scripts/trace_steps.py --out trace.json [--example PATH] \\
        -- --dx 0.01 --max-steps 300 --disable-output --no-plot -q
    python scripts/trace_steps.py --show trace.json [--window 50]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from typing import Any

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _core() -> int:
    """The core this process last ran on (-1 where /proc is not there)."""
    try:
        with open("/proc/self/stat") as fh:
            return int(fh.read().rsplit(")", 1)[1].split()[36])
    except (OSError, IndexError, ValueError):
        return -1


def trace(example: str, argv: list[str], model_every: int = 50,
          balancer_settings: dict[str, Any] | None = None) -> dict[str, Any] | None:
    """Run ``example`` with ``argv`` and record its steps (see the module
    docstring); ``balancer_settings`` go to
    :meth:`~psph.parallel.load_balance.LoadBalancer.configure` after the
    set-up. Collective; returns the record of every rank on rank 0, None on
    the others."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from profile_dam_break import load_scene

    # (named after the example, as its own command line would name it)
    app = load_scene(example)(fname=os.path.splitext(os.path.basename(example))[0])
    app.setup(argv)
    solver = app.solver
    comm = solver.comm
    balancer = solver.load_balancer
    if balancer_settings:
        balancer.configure(**balancer_settings)
    steps: list[tuple] = []
    checks: list[tuple] = []
    model: list[tuple] = []

    # The wall, communicator and CPU seconds of the cost model's own runs
    # so far: no part of any step (taken out of the clocks from then on).
    excluded = [0.0, 0.0, 0.0]

    def mark(s: Any) -> None:
        reference_seconds = probe()
        ru = resource.getrusage(resource.RUSAGE_SELF)
        now, comm_now, cpu_now = time.perf_counter(), comm.comm_time, ru.ru_utime + ru.ru_stime
        steps.append((now - excluded[0], comm_now - excluded[1], cpu_now - excluded[2],
                      ru.ru_nivcsw, _core(), balancer.n_rebalances, passes[0],
                      reference_seconds))
        if model_every > 0 and s.iteration % model_every == 0:
            costs = s._particle_costs()
            load = float(sum(float(v.sum()) for v in costs.values()))
            total = comm.allreduce(load, "sum")
            peak = comm.allreduce(load, "max")
            model.append((s.iteration, load, peak / (total / comm.size) - 1.0
                          if total > 0 else 0.0))
            ru = resource.getrusage(resource.RUSAGE_SELF)
            excluded[0] += time.perf_counter() - now
            excluded[1] += comm.comm_time - comm_now
            excluded[2] += ru.ru_utime + ru.ru_stime - cpu_now

    ae = solver.integrator.acceleration_eval
    take = ae.take_pass_seconds
    passes = [0.0]

    def recorded_take() -> dict:
        seconds = take()
        passes[0] += sum(seconds.values())
        return seconds

    ae.take_pass_seconds = recorded_take  # type: ignore[method-assign]
    reference = np.ones(32768)

    def probe() -> float:
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            reference.sum()
            best = min(best, time.perf_counter() - t0)
        return best

    check = balancer.check

    def recorded_check(load: float, threshold: float | None = None) -> bool:
        due = check(load, threshold)
        checks.append((solver.iteration, float(load), balancer.last_imbalance, bool(due)))
        return due

    balancer.check = recorded_check  # type: ignore[method-assign]
    check_measured = balancer.check_measured

    def recorded_check_measured(load: float, spread: float, window: int,
                                *args: Any) -> bool:
        # (the phases' loads and the core probe, when given, pass through)
        due = check_measured(load, spread, window, *args)
        checks.append((solver.iteration, float(load), balancer.last_imbalance, bool(due),
                       balancer.last_noise, balancer.last_queue_seconds))
        return due

    balancer.check_measured = recorded_check_measured  # type: ignore[method-assign]
    do_rebalance = balancer._do_rebalance
    rebalances: list[tuple] = []

    def recorded_do_rebalance(weights: Any, *args: Any) -> None:
        # (the check's measured imbalance, noise and reckoned gain: the
        # state it was taken in)
        before = (balancer.last_imbalance, balancer.last_noise, balancer.last_gain,
                  balancer.rebalance_seconds)
        t0 = time.perf_counter()
        do_rebalance(weights, *args)
        mine = time.perf_counter() - t0
        pm = solver.parallel_manager
        dec = getattr(pm, "decomposition", None)
        moved = sum(s for s, _ in getattr(pm, "last_migration", {}).values())
        rebalances.append((solver.iteration,) + before + (
            balancer.rebalance_seconds, mine,
            dec.imbalance if dec is not None else float("nan"), int(moved)))

    balancer._do_rebalance = recorded_do_rebalance  # type: ignore[method-assign]
    mark.psph_reads_only = True  # type: ignore[attr-defined]  # (only a clock)
    solver.add_pre_step_callback(mark)
    app.run(argv)
    mark(solver)
    mine = {"rank": comm.rank, "steps": steps, "checks": checks, "model": model,
            "rebalances": rebalances,
            "steps_time": solver.timing["steps"], "nsteps": solver.timing["nsteps"],
            "n_local": {pa.name: pa.num_real_particles for pa in solver.particles},
            "n_copies": {pa.name: pa.get_number_of_particles() - pa.num_real_particles
                         for pa in solver.particles},
            "comm_time_total": comm.comm_time, "model_seconds": excluded[0],
            "rebalance_seconds": balancer.rebalance_seconds}
    everyone = comm.gather(mine)
    if comm.rank != 0:
        return None
    return {"example": example, "args": argv, "size": comm.size, "ranks": everyone}


def per_step(rank: dict[str, Any]) -> dict[str, np.ndarray]:
    """One rank's steps as arrays: wall, wait, busy, cpu (seconds), context
    switches, core, rebalances so far (one value per step)."""
    a = np.asarray(rank["steps"], dtype=float)
    wall, wait = np.diff(a[:, 0]), np.diff(a[:, 1])
    out = {"wall": wall, "wait": wait, "busy": wall - wait, "cpu": np.diff(a[:, 2]),
           "switches": np.diff(a[:, 3]), "core": a[1:, 4], "rebalances": a[1:, 5]}
    if a.shape[1] > 7:
        out["passes"], out["reference"] = np.diff(a[:, 6]), a[1:, 7]
    return out


def windows(record: dict[str, Any], window: int = 50) -> list[dict[str, Any]]:
    """Per window of ``window`` steps: per rank the median wall, busy and wait
    seconds per step, the CPU share of the wall time, the context switches
    per step and the cores, and the busy imbalance (``max/mean - 1`` of the
    ranks' busy sums)."""
    ranks = [per_step(r) for r in record["ranks"]]
    n = min(len(r["wall"]) for r in ranks)
    out = []
    for start in range(0, n, window):
        sl = slice(start, min(start + window, n))
        busy = np.array([float(r["busy"][sl].sum()) for r in ranks])
        row: dict[str, Any] = {
            "steps": (start + 1, sl.stop), "busy_imbalance":
            float(busy.max() / busy.mean() - 1.0) if busy.mean() > 0 else 0.0,
            "rebalances": int(ranks[0]["rebalances"][sl.stop - 1]), "ranks": []}
        for r in ranks:
            wall = float(r["wall"][sl].sum())
            row["ranks"].append({
                "wall_ms": 1e3 * float(np.median(r["wall"][sl])),
                "busy_ms": 1e3 * float(np.median(r["busy"][sl])),
                "wait_ms": 1e3 * float(np.median(r["wait"][sl])),
                "mean_wait_ms": 1e3 * float(np.mean(r["wait"][sl])),
                "cpu_share": float(r["cpu"][sl].sum()) / wall if wall > 0 else 0.0,
                "switches": float(np.mean(r["switches"][sl])),
                "passes_ms": 1e3 * float(np.median(r["passes"][sl])) if "passes" in r
                else float("nan"),
                "reference_us": 1e6 * float(np.median(r["reference"][sl]))
                if "reference" in r else float("nan"),
                "cores": sorted({int(c) for c in r["core"][sl]})})
        out.append(row)
    return out


def _busy_imbalance(ranks: list[dict[str, np.ndarray]], lo: int, hi: int) -> float:
    """``max/mean - 1`` of the ranks' busy seconds summed over steps
    ``[lo, hi)`` (step indices from 0; nan when empty)."""
    if hi <= lo:
        return float("nan")
    busy = np.array([float(r["busy"][lo:hi].sum()) for r in ranks])
    return float(busy.max() / busy.mean() - 1.0) if busy.mean() > 0 else 0.0


def rebalance_rows(record: dict[str, Any], before: int = 50, settle: int = 1
                   ) -> list[dict[str, Any]]:
    """Per rebalance: whether it paid.

    For the rebalance in step ``s`` (its time falls in that step): the
    imbalance its check measured and the noise of it; the busy imbalance
    (``max/mean - 1`` of the ranks' busy sums) over the up to ``before``
    steps before it (from the last rebalance on) and over the steps after
    it (``settle`` steps left out) to the next rebalance or the end; its
    cost (the slowest rank's wall of step ``s`` less the median wall of the
    5 steps either side, and the balancer's own clock of it); the steps
    until the next; and what it saved: the fall of the imbalance times the
    mean busy seconds per step after it times those steps (the busiest
    rank's excess over the mean is what the others wait for)."""
    ranks = [per_step(r) for r in record["ranks"]]
    n = min(len(r["wall"]) for r in ranks)
    wall = np.max([r["wall"][:n] for r in ranks], axis=0)
    mean_busy = np.mean([r["busy"][:n] for r in ranks], axis=0)
    events = record["ranks"][0].get("rebalances", [])
    steps = [int(e[0]) for e in events]
    rows = []
    for i, e in enumerate(events):
        s = steps[i] - 1  # the step's index
        prev = steps[i - 1] if i else 0  # (index of the step after the last one)
        nxt = steps[i + 1] - 1 if i + 1 < len(steps) else n
        lo_b = max(prev + settle, s - before)
        lo_a, hi_a = s + 1 + settle, nxt
        around = np.r_[wall[max(s - 5, 0):s], wall[s + 2:s + 7]]
        cost = float(wall[s] - np.median(around)) if around.size and s < n else float("nan")
        imb_b, imb_a = _busy_imbalance(ranks, lo_b, s), _busy_imbalance(ranks, lo_a, hi_a)
        per_step_busy = float(mean_busy[lo_a:hi_a].mean()) if hi_a > lo_a else float("nan")
        until = nxt - s
        saved = (imb_b - imb_a) * per_step_busy * until
        moved = sum(int(r["rebalances"][i][8]) for r in record["ranks"]
                    if len(r.get("rebalances", [])) > i)
        rows.append({"step": steps[i], "checked": e[1], "noise": e[2], "gain": e[3],
                     "seconds": e[5], "model_after": e[7], "moved": moved,
                     "busy_before": imb_b, "busy_after": imb_a, "cost": cost,
                     "until_next": until, "saved": saved,
                     "busy_ms": 1e3 * per_step_busy})
    return rows


def rebalance_table(record: dict[str, Any], before: int = 50) -> str:
    """:func:`rebalance_rows` as a Markdown table."""
    head = ("| step | imbalance at the check (noise) | busy imbalance before | after | "
            "particles moved | cost, ms (balancer's clock) | steps to the next | "
            "saved, ms |\n|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rebalance_rows(record, before):
        lines.append(
            f"| {r['step']} | {100 * r['checked']:.1f} % ({100 * r['noise']:.1f}) | "
            f"{100 * r['busy_before']:.1f} % | {100 * r['busy_after']:.1f} % | "
            f"{r['moved']} | {1e3 * r['cost']:.1f} ({1e3 * r['seconds']:.1f}) | "
            f"{r['until_next']} | {1e3 * r['saved']:.1f} |")
    return "\n".join(lines)


def summarise(record: dict[str, Any], window: int = 50) -> str:
    """The record as text: one line per window (see :func:`windows`), then
    the balancer's checks and the cost model's imbalance."""
    lines = []
    for w in windows(record, window):
        per = " | ".join(
            f"r{k}: busy {r['busy_ms']:.2f} passes {r['passes_ms']:.2f} wait "
            f"{r['wait_ms']:.2f} (mean {r['mean_wait_ms']:.2f}) ref {r['reference_us']:.1f} us "
            f"cpu {r['cpu_share']:.2f} sw {r['switches']:.1f} "
            f"core {','.join(map(str, r['cores']))}" for k, r in enumerate(w["ranks"]))
        lines.append(f"steps {w['steps'][0]:4d}-{w['steps'][1]:4d}: busy imbalance "
                     f"{w['busy_imbalance']:.3f}, {w['rebalances']} rebalances | {per}")
    r0 = record["ranks"][0]
    steps_wait = [float(per_step(r)["wait"].sum()) for r in record["ranks"]]
    lines.append("seconds in communicator calls per rank, whole run (set-up included) "
                 "against the steps': " + "; ".join(
                     f"{r['comm_time_total']:.3f} against {w:.3f}"
                     for r, w in zip(record["ranks"], steps_wait))
                 + f"; the last rebalance took {r0['rebalance_seconds']:.3f} s")
    lines.append("balancer checks (step, imbalance, due): " + ", ".join(
        f"({c[0]}, {c[2]:.3f}, {'yes' if c[3] else 'no'})" for c in r0["checks"]))
    if r0.get("rebalances"):
        lines.append("rebalances:\n" + rebalance_table(record))
    lines.append("cost model (step, imbalance): " + ", ".join(
        f"({m[0]}, {m[2]:.3f})" for m in r0["model"]))
    lines.append("local particles per rank: " + "; ".join(
        ", ".join(f"{k} {v}" for k, v in r["n_local"].items()) for r in record["ranks"])
        + "; copies: " + "; ".join(", ".join(f"{k} {v}" for k, v in r["n_copies"].items())
                                  for r in record["ranks"]))
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", help="write the record here (JSON)")
    p.add_argument("--example", default=os.path.join(ROOT, "examples", "dam_break.py"))
    p.add_argument("--model-every", type=int, default=50,
                   help="steps between the cost model's imbalance (0: never)")
    p.add_argument("--show", metavar="FILE", help="print a record written before")
    p.add_argument("--window", type=int, default=50)
    p.add_argument("--early-interval", type=int, default=None,
                   help="the balancer's early_interval (0: checks on the interval only)")
    p.add_argument("example_args", nargs=argparse.REMAINDER)
    args = p.parse_args()
    if args.show:
        with open(args.show) as fh:
            print(summarise(json.load(fh), args.window))
        return
    settings = {} if args.early_interval is None else {"early_interval": args.early_interval}
    record = trace(args.example, [a for a in args.example_args if a != "--"],
                   args.model_every, settings)
    if record is not None:
        if args.out:
            with open(args.out, "w") as fh:
                json.dump(record, fh)
        else:
            print(summarise(record, args.window))


if __name__ == "__main__":
    main()
