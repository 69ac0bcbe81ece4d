"""Benchmark: where a serial step of the 3D dam break goes, at two sizes, with
the particles in creation (lattice) order and in the neighbour grid's
space-filling order.

::

    python scripts/bench_3d_profile.py --dx 0.0226 0.0105 --steps 6

For each spacing it sets the scene up in this process (no MPI), then runs
``--steps`` steps twice: with the particles as created (each array in its
lattice order: x slowest, z fastest) and after
:meth:`psph.solver.solver.Solver.reorder_particles` (each array sorted along
the grid's space-filling curve, so that particles near in space are near in
memory). It reports, per step: the whole step, the compiled passes of each
array, the neighbour binning (``AccelerationEval.update_nnps``) and the rest
(integrator stages, Python), the nanoseconds per particle of the step and of
the passes, and each array's passes per particle of that array (the fluid
sums four equations over fluid and walls, the walls one over the fluid, so
the mix of the two sets the cost per particle). An array's time per
particle would not depend on the size if memory access cost the same at
every size: a rise with the size at a fixed order is the memory hierarchy,
and what the space-filling order wins back is the part due to the order.

The machine is shared: run it when the machine is quiet, and say how busy
it was.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def profile(dx: float, steps: int, reorder: bool, workdir: str) -> dict:
    sys.path.insert(0, os.path.join(ROOT, "examples"))
    from dam_break_3d import DamBreak3D

    app = DamBreak3D()
    # Dynamic walls: the walls of the profile in docs/performance.md (and of
    # PySPH's scene); psph's default is Adami walls.
    app.setup(["-q", "--no-plot", "--no-progress", "--disable-output", "--dx", str(dx),
               "--max-steps", str(steps), "--wall", "dynamic", "-d", workdir])
    solver = app.solver
    ae = solver.integrator.acceleration_eval
    binning = [0.0]
    update = ae.update_nnps

    def timed_update(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return update(*args, **kwargs)
        finally:
            binning[0] += time.perf_counter() - t0

    ae.update_nnps = timed_update
    # The solver takes the pass times after every step (for the balancer):
    # keep them, the binning time so far and the time at the end of every
    # step; the first step (which holds the initial evaluation of the
    # accelerations) is left out.
    takes: list[dict[str, float]] = []
    binnings: list[float] = []
    ends: list[float] = []
    take = ae.take_pass_seconds

    def kept_take():
        taken = take()
        takes.append(taken)
        binnings.append(binning[0])
        return taken

    ae.take_pass_seconds = kept_take

    def step_end(s: object) -> None:
        ends.append(time.perf_counter())

    step_end.psph_reads_only = True  # type: ignore[attr-defined]  # (only a clock)
    solver.add_post_step_callback(step_end)
    if reorder:
        solver.reorder_particles()
    counts = {pa.name: pa.num_real_particles for pa in app.particles}
    t0 = time.perf_counter()
    app.run()
    wall = time.perf_counter() - t0
    n = sum(counts.values())
    nsteps = len(ends) - 1
    if nsteps < 1:
        raise SystemExit("bench_3d_profile: needs --steps 2 or more")
    step_s = (ends[-1] - ends[0]) / nsteps
    per_step = {k: 1e3 * sum(t[k] for t in takes[1:]) / nsteps for k in takes[0]}
    bin_ms = 1e3 * (binnings[-1] - binnings[0]) / nsteps
    return {"dx": dx, "order": "space-filling" if reorder else "lattice",
            "particles": n, "counts": counts, "steps": nsteps,
            "ms_step": 1e3 * step_s, "ms_passes": per_step, "ms_binning": bin_ms,
            "ns_per_particle_passes": 1e6 * sum(per_step.values()) / n,
            "ns_per_own_particle": {k: 1e6 * v / max(counts[k], 1)
                                    for k, v in per_step.items()},
            "ns_per_particle_step": 1e9 * step_s / n, "wall_s": wall}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--dx", type=float, nargs="+", default=[0.0226, 0.0105])
    p.add_argument("--steps", type=int, default=6)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    os.environ["PSPH_NO_MPI"] = "1"
    rows = []
    for dx in args.dx:
        for reorder in (False, True):
            with tempfile.TemporaryDirectory(prefix="psph-prof3d-") as work:
                r = profile(dx, args.steps, reorder, work)
            rows.append(r)
            passes = ", ".join(f"{k} {v:.0f}" for k, v in r["ms_passes"].items())
            print(f"dx={dx:g} N={r['particles']} {r['order']:>13}: {r['ms_step']:.0f} ms/step "
                  f"(passes: {passes}; binning {r['ms_binning']:.0f}; rest "
                  f"{r['ms_step'] - sum(r['ms_passes'].values()) - r['ms_binning']:.0f}); "
                  f"{r['ns_per_particle_step']:.0f} ns per particle-step, passes "
                  f"{r['ns_per_particle_passes']:.0f}; each array's passes per particle of "
                  f"that array: " + ", ".join(f"{k} {v:.0f} ns ({r['counts'][k]})" for k, v
                                               in r["ns_per_own_particle"].items()),
                  flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
