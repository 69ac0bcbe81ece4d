"""Where a dam-break step spends its time: per compiled pass, per phase, and the
Python left around them.

Runs ``examples/dam_break.py`` in this process (serial, no output), lets it
settle for ``--warmup`` steps, then times ``--steps`` steps with every compiled
pass and every phase of the step wrapped in a timer:

- each compiled pass (``pass_N``, labelled with its group/stage and array),
  and for the neighbour passes the candidates visited and the neighbours found
  per step (from the neighbour search at the end of the run);
- the phases around them: neighbour-search rebuild, binding arrays, copying
  parameters, the adaptive time step, the health checks, the load balancer's
  bookkeeping and the rest of the step loop (Python);
- an estimate of the memory traffic of the particle passes (bytes each pass
  streams, from the properties the plan says it touches) and the bandwidth it
  reached, which shows whether large runs are limited by memory.

The timers cost about a microsecond per call (reported as ``timer overhead``);
compare the untimed step (first line) with the sum.

Under ``mpiexec -n P`` every rank times its own step (use ``--clock wall``:
a rank that waits for another spends wall time, not CPU time), the phases
of the parallel manager are timed too (the halo skin test, the halo refresh,
a halo rebuild with migration, the load balancer), with the seconds each
rank spent inside communicator calls, and rank 0 prints one column per rank.
Set against the serial profile, this shows where a P-rank step loses time
against 1/P of the serial one.

``--python-only`` times the step with the compiled passes and the neighbour
rebuild replaced by no-ops (after the warm-up): what the step costs besides
them, which does not shrink with the particle count or the rank count.

Usage::

    python scripts/profile_dam_break.py [--dx 0.03] [--steps 2000] [--warmup 200]
        [--json FILE] [--scene examples/dam_break_3d.py]
    python scripts/profile_dam_break.py --scene examples/taylor_green.py --size-option=--nx --dx 63
    mpiexec -n 2 python scripts/profile_dam_break.py --clock wall --dx 0.01 ...
    python scripts/profile_dam_break.py --python-only [--steps 2000] ...
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import tempfile
import time
from collections import defaultdict
from typing import Any, Callable

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def load_scene(path: str) -> type:
    """The Scene/Application subclass defined in an example script."""
    spec = importlib.util.spec_from_file_location("psph_profiled_example", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.path.insert(0, os.path.dirname(path))
    spec.loader.exec_module(mod)
    from psph.solver.application import Application
    classes = [v for v in vars(mod).values() if isinstance(v, type)
               and issubclass(v, Application) and v.__module__ == mod.__name__]
    if not classes:
        raise SystemExit(f"{path}: no Application subclass")
    return classes[-1]


def measure_in_a_temporary_directory(example: str, prefix: str,
                                     measure: Callable[[Any, str], None]) -> None:
    """Make the example's scene and call ``measure(app, out)`` with a fresh
    output directory ``out`` under the temporary directory, removed
    afterwards (the run's log, .info and lock: nothing of it is kept)."""
    import shutil
    import tempfile

    app = load_scene(example)()
    out = os.path.join(tempfile.gettempdir(), f"{prefix}-{os.getppid()}")
    os.makedirs(out, exist_ok=True)
    try:
        measure(app, out)
    finally:
        shutil.rmtree(out, ignore_errors=True)


class Timers:
    """Accumulated seconds and calls per label."""

    def __init__(self, clock: Callable[[], float] = time.perf_counter) -> None:
        self.clock = clock
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)

    def wrap(self, label: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        seconds, calls, clock = self.seconds, self.calls, self.clock

        def timed(*args: Any, **kw: Any) -> Any:
            start = clock()
            try:
                return fn(*args, **kw)
            finally:
                seconds[label] += clock() - start
                calls[label] += 1
        return timed

    def reset(self) -> None:
        self.seconds.clear()
        self.calls.clear()


class TimedRunner:
    """Stands in for the compiled ``Runner``: every ``pass_N`` call is timed."""

    def __init__(self, runner: Any, labels: dict[str, str], timers: Timers) -> None:
        self._runner = runner
        self._timed = {name: timers.wrap(label, getattr(runner, name))
                       for name, label in labels.items()}
        self.set_params = timers.wrap("set parameters", runner.set_params)

    def __getattr__(self, name: str) -> Any:
        timed = self.__dict__.get("_timed", {}).get(name)
        return timed if timed is not None else getattr(self._runner, name)


def pass_labels(plan: Any) -> dict[str, str]:
    labels = {}
    for gi, g in enumerate(plan.groups):
        for p in g.passes:
            what = "neighbours" if p.kind == "neighbours" else "particles"
            srcs = "+".join(s.source for s in p.sources)
            labels[p.name] = (f"{p.name} group {gi} {p.dest}"
                              + (f" <- {srcs}" if srcs else "") + f" ({what})")
    for stage, passes in plan.stages.items():
        for p in passes:
            labels[p.name] = f"{p.name} stage {stage} {p.dest} (particles)"
    return labels


def pass_bytes(plan: Any, arrays: dict[str, Any]) -> dict[str, float]:
    """Bytes a particle pass streams: 8 per particle per property its calls
    name (read or written), over the particles it loops over."""
    out = {}
    for p in list(plan.passes) + [q for ps in plan.stages.values() for q in ps]:
        if p.kind != "particles":
            continue
        props = set()
        for call in p.calls:
            props |= {a[2:] for a in call.args if a.startswith("d_")}
        pa = arrays[p.dest]
        n = pa.num_real_particles if p.real else pa.get_number_of_particles()
        out[p.name] = 8.0 * len(props) * n
    return out


def neighbour_loops(ae: Any) -> list[dict]:
    """Each destination/source loop of the compiled neighbour passes: the
    candidates it visits and the neighbours it finds in one evaluation (over
    the real destination particles, from the search as binned last)."""
    nnps = ae.nnps
    names = [pa.name for pa in nnps.particles] if nnps is not None else []
    loops = []
    for p in ae.plan.passes:
        if p.kind != "neighbours":
            continue
        d = names.index(p.dest)
        n_dest = ae.arrays[p.dest].num_real_particles
        for sl in p.sources:
            s = names.index(sl.source)
            loops.append({"pass": p.name, "dest": p.dest, "source": sl.source,
                          "candidates": int(nnps.count_candidates(s, d)[:n_dest].sum()),
                          "neighbours": int(nnps.count_neighbors(s, d)[:n_dest].sum()),
                          "equations": [type(ae.plan.objects[c.obj_index]).__name__
                                        for c in sl.calls]})
    return loops


class _NoOps:
    """Stands in for the compiled runner and the neighbour search: every
    method does nothing."""

    def __getattr__(self, name: str) -> Callable[..., None]:
        return lambda *args, **kw: None


def python_only(solver: Any, steps: int, rounds: int = 5) -> None:
    """Time the step with the compiled passes and the neighbour rebuild made
    no-ops: the Python around them, the health check's and the time step's
    scans, and under MPI the halo refresh and the collectives (per rank,
    with the seconds inside communicator calls). Median of ``rounds``."""
    ae, comm = solver._ae, solver.comm
    ae.runner = _NoOps()
    ae.nnps = _NoOps()
    # (no pass time to balance: the balancer would act on noise)
    solver.load_balancer.interval = 10 ** 9
    solver.load_balancer.early_interval = 0  # (the early checks too)
    rows = []
    for _ in range(rounds):
        comm.barrier()
        c0, w0, k0 = time.process_time(), time.perf_counter(), comm.comm_time
        solver.max_steps = solver.iteration + steps
        solver.solve()
        rows.append((1e6 * (time.process_time() - c0) / steps,
                     1e6 * (time.perf_counter() - w0) / steps,
                     1e6 * (comm.comm_time - k0) / steps))
    med = [sorted(col)[len(col) // 2] for col in zip(*rows)]
    everyone = comm.gather(med)
    if comm.rank == 0:
        assert everyone is not None
        for r, (cpu, wall, in_comm) in enumerate(everyone):
            print(f"rank {r}: step without compiled passes and neighbour rebuild: "
                  f"{cpu:.1f} us CPU, {wall:.1f} us wall, of which {in_comm:.1f} us in "
                  f"communicator calls (median of {rounds} x {steps} steps)")


def print_ranks(comm: Any, rows: list[dict], totals: dict[str, float], title: str
                ) -> None:
    """Rank 0 prints each phase (and each total) with one column per rank."""
    mine = {r["phase"]: r["us_per_step"] for r in rows}
    everyone = comm.gather((totals, mine))
    if comm.rank != 0:
        return
    assert everyone is not None
    print(title)
    head = " ".join(f"{'rank ' + str(r):>10s}" for r in range(len(everyone)))
    print(f"{'':58s} {head}")
    for key in totals:
        vals = " ".join(f"{t[key]:10.1f}" for t, _ in everyone)
        print(f"{key[:58]:58s} {vals}")
    phases: list[str] = []
    for _, m in everyone:
        phases += [k for k in m if k not in phases]
    print(f"{'phase':58s} {head}")
    for k in phases:
        vals = " ".join(f"{m.get(k, 0.0):10.1f}" for _, m in everyone)
        print(f"{k[:58]:58s} {vals}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default=os.path.join(ROOT, "examples", "dam_break.py"))
    ap.add_argument("--dx", type=float, default=0.03)
    ap.add_argument("--size-option", default="--dx",
                    help="the scene's option that --dx sets (e.g. --size-option=--nx for "
                         "examples/taylor_green.py)")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--openmp", action="store_true")
    ap.add_argument("--clock", choices=("cpu", "wall"), default="cpu",
                    help="time the phases in process CPU time (the default: robust on a "
                         "shared machine) or wall time")
    ap.add_argument("--python-only", action="store_true",
                    help="time only what a step does besides the compiled passes and the "
                         "neighbour rebuild (both replaced by no-ops after the warm-up; "
                         "the particles then stand still)")
    ap.add_argument("--json", default=None)
    ap.add_argument("extra", nargs="*", help="more options for the example")
    args = ap.parse_args()

    cls = load_scene(args.scene)
    app = cls()
    # One directory for all ranks (their launcher is their common parent).
    out = os.path.join(tempfile.gettempdir(), f"psph-profile-{os.getppid()}")
    os.makedirs(out, exist_ok=True)
    argv = [args.size_option, f"{args.dx:g}", "--disable-output", "--no-plot", "-q", "-d", out,
            "--max-steps", str(args.warmup)] + (["--openmp"] if args.openmp else []) \
        + args.extra
    app.setup(argv)
    solver = app.solver
    ae = solver._ae
    integ = solver._integ
    solver.solve()  # warm up (and the initial evaluation)
    n_particles = sum(pa.get_number_of_particles() for pa in solver.particles)
    if args.python_only:
        python_only(solver, args.steps)
        return

    # The untimed step first.
    solver.max_steps = solver.iteration + args.steps
    c0, w0 = time.process_time(), time.perf_counter()
    solver.solve()
    plain_cpu = (time.process_time() - c0) / args.steps
    plain_wall = (time.perf_counter() - w0) / args.steps

    clock = time.process_time if args.clock == "cpu" else time.perf_counter
    timers = Timers(clock)
    labels = pass_labels(ae.plan)
    ae.runner = TimedRunner(ae.runner, labels, timers)
    # (the compiled search is not patchable; this includes taking its pointers)
    ae.update_nnps = timers.wrap("neighbour search rebuild",  # type: ignore
                                 ae.update_nnps)
    ae.bind = timers.wrap("bind arrays", ae.bind)  # type: ignore[method-assign]
    integ.compute_time_step = timers.wrap("adaptive time step",  # type: ignore
                                          integ.compute_time_step)
    solver.check_health = timers.wrap("health checks", solver.check_health)  # type: ignore
    lb = solver.load_balancer
    lb.after_step = timers.wrap("load balancer bookkeeping", lb.after_step)  # type: ignore
    pm = solver.parallel_manager
    comm = solver.comm
    if pm is not None and comm.size > 1:
        # The domain update's parts (each includes its own communication).
        pm._skin_flags = timers.wrap("halo skin test, this rank's part (motion pass)",
                                     pm._skin_flags)
        pm._keep_halos = timers.wrap("halo skin test and refresh (one exchange)",
                                     pm._keep_halos)
        pm._move_to_owners = timers.wrap("migration (halo rebuilt)", pm._move_to_owners)
        pm._exchange_halos = timers.wrap("halo exchange (halo rebuilt)",
                                         pm._exchange_halos)
    elif integ.domain_updater is not None:
        integ.domain_updater = timers.wrap("domain update", integ.domain_updater)
    # Every communicator call, on its own clock (waiting for the other ranks
    # included): the rest of the step is this rank's own work.
    in_comm = Timers(clock)
    if comm.size > 1:
        for name in ("allreduce", "alltoallv_bytes", "alltoallv_flat", "alltoallv",
                     "allgather", "gather", "bcast", "barrier", "exscan_sum"):
            setattr(comm, name, in_comm.wrap("comm", getattr(comm, name)))
    empty = timers.wrap("timer overhead", lambda: None)

    solver.max_steps = solver.iteration + args.steps
    c0, w0 = time.process_time(), time.perf_counter()
    solver.solve()
    timed_wall = ((clock() - (c0 if args.clock == "cpu" else w0))) / args.steps
    comm_seconds = in_comm.seconds["comm"]
    for _ in range(10000):
        empty()
    per_call_overhead = timers.seconds.pop("timer overhead") / timers.calls.pop(
        "timer overhead")

    steps = args.steps
    rows = []
    compiled = sum(v for k, v in timers.seconds.items() if k.startswith("pass_"))
    total_calls = sum(timers.calls.values())
    accounted = sum(timers.seconds.values())
    for label, sec in sorted(timers.seconds.items(), key=lambda kv: -kv[1]):
        rows.append({"phase": label, "us_per_step": 1e6 * sec / steps,
                     "calls_per_step": timers.calls[label] / steps,
                     "share": sec / steps / timed_wall})
    rest = timed_wall - accounted / steps - per_call_overhead * total_calls / steps
    rows.append({"phase": "rest of the step loop (Python)", "us_per_step": 1e6 * rest,
                 "calls_per_step": 0, "share": rest / timed_wall})

    if comm.size > 1:
        print_ranks(comm, rows, {
            "untimed step (wall)": 1e6 * plain_wall, "untimed step (CPU)": 1e6 * plain_cpu,
            "timed step": 1e6 * timed_wall,
            "compiled passes": 1e6 * compiled / steps,
            "in communicator calls (waits included)": 1e6 * comm_seconds / steps,
            "own work (timed step - communicator calls)": 1e6 * (timed_wall - comm_seconds
                                                                 / steps),
            "communicator calls per step": in_comm.calls["comm"] / steps,
            "local particles": sum(pa.num_real_particles for pa in solver.particles),
            "halo copies": sum(pa.get_number_of_particles() - pa.num_real_particles
                               for pa in solver.particles),
            "halo rebuilds": pm.n_rebuilds if pm is not None else 0,
        }, f"{cls.__name__} dx={args.dx} on {comm.size} ranks, {steps} steps after "
           f"{args.warmup}, {args.clock} clock, us per step")
        return

    # (serial only: on more ranks the last step may have rebuilt the halos
    # after the search was binned)
    nb = neighbour_loops(ae)
    nbytes = pass_bytes(ae.plan, ae.arrays)
    print(f"{cls.__name__} dx={args.dx}: {n_particles} particles, "
          f"{steps} steps after {args.warmup}")
    print(f"untimed step: {1e3 * plain_wall:.3f} ms wall, {1e3 * plain_cpu:.3f} ms CPU; "
          f"timed step {1e3 * timed_wall:.3f} ms {args.clock}; timer overhead "
          f"{1e6 * per_call_overhead:.2f} us x {total_calls / steps:.0f} calls per step "
          "(subtracted from the rest)")
    print(f"compiled passes: {1e6 * compiled / steps:.1f} us per step "
          f"({100 * compiled / steps / timed_wall:.0f} %)")
    print(f"{'phase':58s} {'us/step':>9s} {'calls':>6s} {'share':>6s} {'GB/s':>6s}")
    for r in rows:
        name = r["phase"].split(" ")[0]
        bw = ""
        if name in nbytes and r["us_per_step"] > 0:
            gbs = nbytes[name] * r["calls_per_step"] / (r["us_per_step"] * 1e-6) / 1e9
            r["GB_per_s"] = gbs
            bw = f"{gbs:6.1f}"
        print(f"{r['phase'][:58]:58s} {r['us_per_step']:9.1f} {r['calls_per_step']:6.1f} "
              f"{100 * r['share']:5.1f}% {bw:>6s}")
    for e in nb:
        print(f"{e['pass']} {e['dest']} <- {e['source']}: {e['candidates']} candidates, "
              f"{e['neighbours']} neighbours per evaluation "
              f"({e['neighbours'] / max(e['candidates'], 1):.2f} hit rate; "
              f"{', '.join(e['equations'])})")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"scene": cls.__name__, "dx": args.dx, "particles": n_particles,
                       "steps": steps, "untimed_ms_per_step": 1e3 * plain_wall,
                       "untimed_cpu_ms_per_step": 1e3 * plain_cpu,
                       "timed_ms_per_step": 1e3 * timed_wall, "phases": rows,
                       "neighbours": nb}, fh, indent=1)


if __name__ == "__main__":
    main()
