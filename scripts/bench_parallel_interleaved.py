"""The 2-rank speedup with the host's drifts taken out: serial and 2-rank
steps interleaved in one job.

On a shared virtual machine a core's speed drifts by up to 1.5x for seconds
to minutes, each core on its own. Whole-process runs one after the other
(``scripts/bench_parallel.py``) then compare a serial run on a fast core
with a 2-rank run on a slow one, and a speedup read from them is mostly the
drift. Here one ``mpiexec -n 2`` job holds, on every rank, the 2-rank dam
break (its half of it, on both ranks' communicator) and a whole serial copy
of the same scene (on a one-rank communicator), and steps them in cycles of
three blocks of ``--block`` steps:

1. the 2-rank run, both ranks stepping it;
2. rank 0's serial copy, while rank 1 sleeps;
3. rank 1's serial copy, while rank 0 sleeps.

All three advance by one block a cycle, so they stay at the same stage of
the flow. A block's steps are timed from one step's start to the next's
(the first of each block, after the switch, is not kept, nor is the first
cycle). The speedup of a cycle is the mean serial step of the two cores
over the 2-rank step of that cycle; rebalances and balancer checks are in
the 2-rank steps as in any run. The figure is the median over cycles, with
the spread of the cycles as its noise.

``--bound`` adds, every cycle, the bound of ``scripts/bench_machine_limit.py``
taken at the same moment: a serial copy at ``dx * sqrt(2)`` (a 2-rank run's
share of the work) on every rank, stepped one block with the two ranks
together (two allreduces a step, a psph step's sync points) and one block
each alone; ``2 x alone / together`` is the speedup a perfectly split,
overhead-free code could have on these cores then, and the speedup over
it is the share of that which psph gets.

``--ab-overlap`` runs, every cycle, the 2-rank run's block twice: with its
halo refreshes completed where they are posted (the default) and with them
overlapped as the example's ``--overlap-halo`` has it
(``AccelerationEval.overlap_refreshes``), the two in alternating order from
cycle to cycle; each cycle's ratio of the two mean steps is a paired A/B of
the overlap, its median over the cycles the figure.

Usage::

    mpiexec is started by the script itself:
    python scripts/bench_parallel_interleaved.py [--dx 0.01] [--cycles 15] [--block 20]
        [--bound] [--ab-overlap] [--json FILE] [-- EXAMPLE OPTIONS, e.g. --wall dynamic]

(internally, ``--worker`` is each rank's entry point.)
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(ROOT, "examples", "dam_break.py")
sys.path.insert(0, ROOT)


def split_example_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """The script's own arguments, and the example's (after ``--``)."""
    if "--" not in argv:
        return argv, []
    k = argv.index("--")
    return argv[:k], argv[k + 1:]


def load_dam_break():
    """examples/dam_break.py as a module (its scene class, not its run)."""
    spec = importlib.util.spec_from_file_location("dam_break_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.path.insert(0, os.path.dirname(EXAMPLE))
    spec.loader.exec_module(module)
    return module


def example_argv(dx: float, out: str, extra: list[str]) -> list[str]:
    return ["-d", out, "-q", "--no-plot", "--dx", repr(dx), "--disable-output", *extra]


class StepClock:
    """Step times of the block being stepped: intervals between consecutive
    steps' starts; :meth:`start_block` forgets the last start, so that a
    switch between runs is never timed, and the block's first step is
    dropped with it."""

    def __init__(self) -> None:
        self.block: list[float] | None = None
        self.last: float | None = None
        self.skip = False

    def start_block(self) -> list[float]:
        self.block, self.last, self.skip = [], None, True
        return self.block

    def pre_step(self) -> None:
        now = time.perf_counter()
        if self.last is not None and self.block is not None:
            if self.skip:
                self.skip = False
            else:
                self.block.append(now - self.last)
        self.last = now


def worker(dx: float, cycles: int, block: int, out: str, extra: list[str],
           bound: bool = False, ab_overlap: bool = False) -> None:
    from psph.parallel.communicator import get_communicator
    world = get_communicator()
    if world.size != 2:
        raise SystemExit(f"bench_parallel_interleaved --worker: needs 2 ranks, has {world.size}")
    other = 1 - world.rank
    solo = world.split(world.rank)
    module = load_dam_break()

    def timed(clock: StepClock, synced: dict | None = None):
        class Timed(module.DamBreak2D):
            def pre_step(self, solver) -> None:
                clock.pre_step()

            # only a clock: the domain update stays cut to what a step leaves
            # stale, as in a run without it (a callback of the user's would
            # make every update carry everything)
            pre_step.psph_reads_only = True  # type: ignore[attr-defined]

        class Synced(Timed):
            def post_step(self, solver) -> None:
                # the half-size pair stepping together: a psph step's two
                # sync points, and nothing else of a parallel step
                if synced["on"]:
                    world.allreduce(0.0, "max")
                    world.allreduce(0.0, "max")
        return Timed if synced is None else Synced

    serial_clock, parallel_clock = StepClock(), StepClock()
    # the serial copy first: a one-rank application takes the job's abort
    # hook away at its set-up, the 2-rank one puts it back
    serial = timed(serial_clock)(fname="dam_break", comm=solo)
    serial.setup(example_argv(dx, os.path.join(out, f"serial{world.rank}"), extra))
    half_clock, half_synced = StepClock(), {"on": False}
    half = None
    if bound:
        half = timed(half_clock, half_synced)(fname="dam_break", comm=solo)
        half.setup(example_argv(dx * math.sqrt(2.0), os.path.join(out, f"half{world.rank}"),
                                extra))
    parallel = timed(parallel_clock)(fname="dam_break", comm=world)
    # (with --ab-overlap the module has the split passes the overlap
    # completes its refreshes between, as --overlap-halo compiles them)
    parallel.setup(example_argv(dx, os.path.join(out, "parallel"),
                                [*extra, "--overlap-halo"] if ab_overlap else extra))
    if parallel.comm.size != 2 or serial.comm.size != 1:
        raise SystemExit("bench_parallel_interleaved: the runs did not get 2 and 1 ranks")

    def advance(app, clock: StepClock) -> list[float]:
        times = clock.start_block()
        solver = app.solver
        solver.set_max_steps(solver.iteration + block)
        solver.solve(show_progress=False)
        # later blocks go on from the state reached: no second initial
        # evaluation, nothing written
        solver.integrator.initial_acceleration = lambda t, dt: None
        return times

    def wait_for(tag: int) -> None:
        # sleep while the other rank steps its serial copy: a blocking
        # receive would spin and take the core that copy is timed on
        request = world.mpi_comm.irecv(source=other, tag=tag)
        while not request.test()[0]:
            time.sleep(0.0005)

    def each_alone(app, clock: StepClock) -> list[float]:
        """Rank 0 steps ``app`` while rank 1 sleeps, then the other way."""
        if world.rank == 0:
            times = advance(app, clock)
            world.mpi_comm.send(None, dest=1, tag=1)
            wait_for(2)
        else:
            wait_for(1)
            times = advance(app, clock)
            world.mpi_comm.send(None, dest=0, tag=2)
        return times

    record: dict = {"parallel": [], "serial": [], "half_together": [], "half_alone": [],
                    "rank": world.rank, "rebalances": None, "parallel_blocking": []}
    ae = parallel.solver.integrator.acceleration_eval
    for cycle in range(cycles):
        if ab_overlap:
            for overlap in ((True, False) if cycle % 2 else (False, True)):
                ae.overlap_refreshes = overlap
                times = advance(parallel, parallel_clock)
                record["parallel" if overlap else "parallel_blocking"].append(times)
        else:
            record["parallel"].append(advance(parallel, parallel_clock))
        record["serial"].append(each_alone(serial, serial_clock))
        if half is not None:
            half_synced["on"] = True
            record["half_together"].append(advance(half, half_clock))
            half_synced["on"] = False
            record["half_alone"].append(each_alone(half, half_clock))
    pm = parallel.parallel_manager
    record["rebalances"] = pm.balancer.n_rebalances if pm is not None else None
    # (whether the 2-rank run's domain updates were cut to the plan)
    record["update_cut"] = pm is not None and pm._stale is not None
    record["iterations"] = [parallel.solver.iteration, serial.solver.iteration]
    with open(os.path.join(out, f"record{world.rank}.json"), "w") as fh:
        json.dump(record, fh)
    world.barrier()


def analyse(records: list[dict]) -> dict:
    """Per cycle (the first dropped): the mean 2-rank step (rank 0's and
    rank 1's clocks averaged: the ranks are synced) and each core's mean
    serial step; the speedup of each cycle and their median."""
    mean = statistics.fmean
    cycles = []
    for c in range(1, len(records[0]["parallel"])):
        par = mean(mean(r["parallel"][c]) for r in records)
        ser = [mean(r["serial"][c]) for r in records]
        row = {"parallel": par, "serial": ser, "speedup": mean(ser) / par}
        if records[0].get("half_together"):
            together = mean(mean(r["half_together"][c]) for r in records)
            alone = mean(mean(r["half_alone"][c]) for r in records)
            row["bound"] = 2.0 * alone / together
            row["share_of_bound"] = row["speedup"] / row["bound"]
        if records[0].get("parallel_blocking"):
            row["blocking"] = mean(mean(r["parallel_blocking"][c]) for r in records)
            row["blocking_over_overlap"] = row["blocking"] / par
        cycles.append(row)
    speedups = sorted(c["speedup"] for c in cycles)
    n = len(speedups)
    res: dict = {}
    if "bound" in cycles[0]:
        res["bound"] = statistics.median(c["bound"] for c in cycles)
        res["share_of_bound"] = statistics.median(c["share_of_bound"] for c in cycles)
    if "blocking" in cycles[0]:
        ratios = sorted(c["blocking_over_overlap"] for c in cycles)
        res["blocking_over_overlap"] = statistics.median(ratios)
        res["blocking_over_overlap_quartiles"] = [ratios[n // 4], ratios[(3 * n) // 4]]
        res["blocking_ms"] = 1e3 * statistics.median(c["blocking"] for c in cycles)
    return {**res, "cycles": cycles, "speedup": statistics.median(speedups),
            "speedup_quartiles": [speedups[n // 4], speedups[(3 * n) // 4]],
            "speedup_range": [speedups[0], speedups[-1]],
            "parallel_ms": 1e3 * statistics.median(c["parallel"] for c in cycles),
            "serial_ms": [1e3 * statistics.median(c["serial"][r] for c in cycles)
                          for r in range(2)]}


def main() -> None:
    argv, extra = split_example_args(sys.argv[1:])
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dx", type=float, default=0.01)
    parser.add_argument("--cycles", type=int, default=15)
    parser.add_argument("--block", type=int, default=20, help="steps per block")
    parser.add_argument("--bound", action="store_true",
                        help="also a half-size serial pair (the machine's bound) each cycle")
    parser.add_argument("--ab-overlap", action="store_true",
                        help="also a block of the 2-rank run without the overlapped halo "
                             "refreshes each cycle (a paired A/B of the overlap)")
    parser.add_argument("--json", help="write the cycles here")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if not args.dx > 0 or args.cycles < 2 or args.block < 3:
        parser.error("--dx must be > 0, --cycles >= 2, --block >= 3")
    if args.worker:
        worker(args.dx, args.cycles, args.block, args.out, extra, args.bound, args.ab_overlap)
        return
    from psph.parallel.launcher import mpiexec_command
    out = tempfile.mkdtemp(prefix="psph-interleaved-")
    cmd = [*mpiexec_command(2), sys.executable, os.path.abspath(__file__), "--worker",
           "--dx", repr(args.dx), "--cycles", str(args.cycles), "--block", str(args.block),
           "--out", out, *(["--bound"] if args.bound else []),
           *(["--ab-overlap"] if args.ab_overlap else []), "--", *extra]
    try:
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        records = []
        for r in range(2):
            with open(os.path.join(out, f"record{r}.json")) as fh:
                records.append(json.load(fh))
    finally:  # (also when the job failed)
        shutil.rmtree(out, ignore_errors=True)
    res = analyse(records)
    for k, c in enumerate(res["cycles"]):
        print(f"cycle {k + 2}: 2 ranks {1e3 * c['parallel']:.3f} ms/step, serial "
              f"{1e3 * c['serial'][0]:.3f} (core of rank 0) / {1e3 * c['serial'][1]:.3f} "
              f"(rank 1): speedup {c['speedup']:.3f}"
              + (f", bound {c['bound']:.3f}" if "bound" in c else ""))
    q, rng = res["speedup_quartiles"], res["speedup_range"]
    print(f"dx {args.dx}, {args.cycles} cycles of 3 x {args.block} steps "
          f"({' '.join(extra) or 'default options'}); iterations {records[0]['iterations']}, "
          f"rebalances {records[0]['rebalances']}: 2 ranks {res['parallel_ms']:.3f} ms/step, "
          f"serial {res['serial_ms'][0]:.3f} / {res['serial_ms'][1]:.3f}: speedup "
          f"{res['speedup']:.3f} (median of {len(res['cycles'])} cycles; quartiles "
          f"{q[0]:.3f}-{q[1]:.3f}, range {rng[0]:.3f}-{rng[1]:.3f})")
    if "bound" in res:
        print(f"the machine's bound (a half-size serial pair, 2 x alone / together): "
              f"{res['bound']:.3f}; the speedup over the bound, per cycle: median "
              f"{res['share_of_bound']:.3f}")
    if "blocking_over_overlap" in res:
        q = res["blocking_over_overlap_quartiles"]
        print(f"the refreshes completed where posted (no overlap): "
              f"{res['blocking_ms']:.3f} ms/step; over the overlapped step, per cycle: "
              f"median {res['blocking_over_overlap']:.4f} (quartiles {q[0]:.4f}-{q[1]:.4f})")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"dx": args.dx, "block": args.block, "extra": extra, **res,
                       "iterations": records[0]["iterations"],
                       "update_cut": [r.get("update_cut") for r in records]}, fh, indent=1)


if __name__ == "__main__":
    main()
