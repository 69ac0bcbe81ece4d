"""Time per particle-step of a dam break against its size (serial).

For each ``--dx`` the scene (``examples/dam_break.py`` by default, or
``--scene examples/dam_break_3d.py``) is set up in this process, run
``--warmup`` steps, then ``--particle-steps`` worth of steps (at least
``--min-steps``) are timed in process CPU time; the figure is CPU seconds
per step divided by the particle count. ``--repeat`` alternates the sizes
and prints medians. A flat column means the step costs the same per
particle at every size (no cache or memory-bandwidth cliff, no per-step
overhead dominating small runs).

Usage::

    python scripts/bench_scaling.py [--dx 0.03 0.015 0.0075 0.005 0.0033]
        [--scene examples/dam_break_3d.py --dx ...] [--reorder-freq N] [--json FILE]
    python scripts/bench_scaling.py --scene examples/taylor_green.py \
        --size-option=--nx --dx 63 200 632

A scene whose size is set by another option (the periodic Taylor-Green
vortex's ``--nx``: all fluid, the same neighbours per particle at every
size, so the column shows the code alone) takes ``--size-option``; the
values are still given with ``--dx``.

``--same-flow-time`` compares the sizes in the same state of the flow: every
size is run (untimed) to the simulated time at which the first size's timed
steps began, and timed over the same stretch of simulated time as the
first (so a finer size takes more steps). By default the sizes take the
same particle-steps, so a small run is timed further into its flow, and a
flow that disorders the particles (the Taylor-Green vortex shears its
lattice) costs more per particle-step later: at nx = 126 the neighbour
passes cost 1.27x per particle at step 500 what they cost at step 50
(docs/performance.md, "Small sizes").
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from profile_dam_break import ROOT, load_scene, neighbour_loops  # noqa: E402


def measure(cls: type, dx: float, particle_steps: float, min_steps: int, warmup: int,
            extra: list[str], size_option: str = "--dx",
            flow: tuple[float, float] | None = None
            ) -> tuple[int, int, float, int, tuple[float, float]]:
    """(particles, steps, CPU seconds per step, neighbour pairs per
    evaluation, (simulated time at the start of the timed steps, the
    simulated time they covered)) for one size.

    With ``flow = (t0, span)`` the size is run (untimed) to time ``t0`` and
    the timed steps cover ``span`` of simulated time instead of
    ``particle_steps``."""
    app = cls()
    out = tempfile.mkdtemp(prefix="psph-scaling-")
    app.setup([size_option, f"{dx:g}", "--disable-output", "--no-plot", "-q", "-d", out,
               "--max-steps", str(warmup)] + extra)
    solver = app.solver
    solver.solve()
    # Real particles only: periodic ghost copies are not particles of the scene.
    n = sum(pa.num_real_particles for pa in solver.particles)
    if flow is None:
        steps = max(min_steps, int(particle_steps / n))
    else:
        while solver.t < flow[0] * (1.0 - 1e-12):
            solver.max_steps = solver.iteration + 1
            solver.solve()
        steps = max(min_steps, int(round(flow[1] / solver.dt)))
    t0 = solver.t
    solver.max_steps = solver.iteration + steps
    start = time.process_time()
    solver.solve()
    per_step = (time.process_time() - start) / steps
    evaluations = getattr(solver.integrator, "evaluations_per_step", 1)
    pairs = sum(loop["neighbours"] for loop in neighbour_loops(solver._ae))
    return n, steps, per_step, evaluations * pairs, (t0, solver.t - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default=os.path.join(ROOT, "examples", "dam_break.py"))
    ap.add_argument("--dx", type=float, nargs="+",
                    default=[0.03, 0.015, 0.0075, 0.005, 0.0033, 0.0023],
                    help="the sizes (values of --size-option)")
    ap.add_argument("--size-option", default="--dx",
                    help="the scene's option that sets its size, e.g. --size-option=--nx "
                         "(default --dx)")
    ap.add_argument("--particle-steps", type=float, default=4e6,
                    help="particle-steps timed at each size")
    ap.add_argument("--min-steps", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--same-flow-time", action="store_true",
                    help="time every size over the same stretch of simulated time as the "
                         "first (after running it to the time the first size's timed "
                         "steps started), rather than the same particle-steps: sizes are "
                         "then compared in the same state of the flow (a flow that "
                         "disorders the particles makes later steps dearer per particle)")
    ap.add_argument("--json", default=None)
    ap.add_argument("extra", nargs="*", help="more options for the example (after --)")
    args = ap.parse_args()
    cls = load_scene(args.scene)
    runs: dict[float, list[float]] = {dx: [] for dx in args.dx}
    pair_runs: dict[float, list[float]] = {dx: [] for dx in args.dx}
    sizes: dict[float, tuple[int, int, int]] = {}
    for _ in range(args.repeat):
        flow = None
        for dx in args.dx:
            n, steps, per_step, pairs, window = measure(
                cls, dx, args.particle_steps, args.min_steps, args.warmup, args.extra,
                args.size_option, flow)
            if args.same_flow_time and flow is None:
                flow = window
            runs[dx].append(per_step / n)
            pair_runs[dx].append(per_step / pairs)
            sizes[dx] = (n, steps, pairs)
    rows = []
    base = pbase = None
    print(f"{cls.__name__}: CPU time per particle-step, median of {args.repeat}"
          + (" (every size over the first's stretch of simulated time)"
             if args.same_flow_time else ""))
    for dx in args.dx:
        med = statistics.median(runs[dx])
        pmed = statistics.median(pair_runs[dx])
        base = med if base is None else base
        pbase = pmed if pbase is None else pbase
        n, steps, pairs = sizes[dx]
        rows.append({"dx": dx, "particles": n, "steps": steps, "pairs": pairs,
                     "ns_per_particle_step": 1e9 * med,
                     "all_ns": [round(1e9 * v, 1) for v in runs[dx]],
                     "vs_smallest": med / base, "ns_per_pair": 1e9 * pmed,
                     "pair_vs_smallest": pmed / pbase})
        print(f"{args.size_option.lstrip('-')} = {dx:<8g} {n:8d} particles {steps:5d} steps: "
              f"{1e9 * med:7.1f} ns per "
              f"particle-step ({med / base:.2f}x the smallest; runs "
              f"{[round(1e9 * v, 1) for v in runs[dx]]}); {pairs / n:5.1f} pairs per "
              f"particle, {1e9 * pmed:5.1f} ns per pair ({pmed / pbase:.2f}x)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"scene": cls.__name__, "rows": rows}, fh, indent=1)


if __name__ == "__main__":
    main()
