"""What two ranks can gain on this machine at best: a perfectly balanced pair.

A 2-rank run's step ends, at each of its sync points, when the slower of
the two cores gets there. Its speedup over serial is bounded by the
machine, whatever the code does: two processes share the memory system
and the host's scheduling of the virtual cores, and at every sync point
the pair pays the slower core's pace. This benchmark measures that bound
with the real SPH work and no parallel code at all.

Under ``mpiexec -n 2`` each rank runs the whole serial dam break at
``dx * sqrt(2)`` (about half the particles of the goal's ``dx``, so each
core has a 2-rank run's share of the work) on a one-rank communicator: no
halo, no decomposition, the same work on both cores. The steps go in
cycles of three blocks of ``--block`` steps: both ranks stepping together,
joined by ``--syncs`` allreduces after every step (a psph step has two sync
points; 0: the two run free), then rank 0 stepping alone while rank 1
sleeps, then rank 1 alone while rank 0 sleeps. The host's slow drifts in
the cores' speeds (minutes) then fall on the blocks alike, which separate
whole-process runs cannot give.

The efficiency ``e`` is the cores' mean step time alone over their mean
step time together; ``2 e`` bounds the speedup that a perfectly split,
overhead-free 2-rank code could show on these cores at that time. With
``--psph`` every round also runs psph's own serial and 2-rank dam break at
``dx`` (whole processes), so the measured speedup stands next to the bound
taken seconds apart. Medians over ``--repeat`` rounds.

Usage::

    python scripts/bench_machine_limit.py [--dx 0.01] [--steps 300] [--repeat 5]
        [--syncs 1] [--block 20] [--psph] [-- EXAMPLE OPTIONS, for example --wall dynamic]

(internally, ``--worker`` is the pair's per-rank entry point.)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(ROOT, "examples", "dam_break.py")
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from bench_parallel_interleaved import load_dam_break, split_example_args  # noqa: E402


def read_info(out: str) -> dict:
    with open(os.path.join(out, "dam_break.info")) as fh:
        return json.load(fh)


def step_seconds(out: str) -> float:
    """Seconds per step of the solver's stepping (start-up excluded)."""
    timing = read_info(out)["timing"]
    return timing["steps"] / timing["nsteps"]


def ranks_of(out: str) -> int:
    """The rank count the run in ``out`` had (1 for a serial run)."""
    return len(read_info(out).get("parallel") or [None])


def example_argv(dx: float, steps: int, out: str, extra: list[str]) -> list[str]:
    return ["-d", out, "-q", "--no-plot", "--dx", repr(dx), "--max-steps", str(steps),
            "--disable-output", *extra]


class Schedule:
    """The pair's steps in cycles of three blocks of ``block`` steps: both
    ranks stepping together (joined by ``syncs`` allreduces after each
    step), then rank 0 alone while rank 1 sleeps, then rank 1 alone while
    rank 0 sleeps. The intervals between consecutive steps' starts are the
    step times; an interval over a block's boundary (a wait) is not kept,
    nor are the first cycle's."""

    def __init__(self, world, block: int, syncs: int) -> None:
        import time
        self.clock = time.perf_counter
        self.sleep = time.sleep
        self.world, self.block, self.syncs = world, block, syncs
        self.rank, self.other = world.rank, 1 - world.rank
        self.n = 0                      # this rank's steps done
        self.last_start: float | None = None
        self.kind = "together"
        self.times: dict[str, list[float]] = {"together": [], "alone": []}

    def pre_step(self) -> None:
        now = self.clock()
        if self.last_start is not None and self.n >= 2 * self.block:
            self.times[self.kind].append(now - self.last_start)
        self.last_start = now

    def _wait_for(self, tag: int) -> None:
        # sleep while the other rank steps alone: a blocking receive would
        # spin (MPICH polls) and take the core the other rank is measured on
        request = self.world.mpi_comm.irecv(source=self.other, tag=tag)
        while not request.test()[0]:
            self.sleep(0.0005)

    def post_step(self) -> None:
        self.n += 1
        phase = self.n % (2 * self.block)
        if self.kind == "together":
            for _ in range(self.syncs):
                self.world.allreduce(0.0, "max")
        if phase == self.block:          # the block together ends
            if self.rank == 1:
                self._wait_for(1)        # rank 0 steps alone
            self.kind, self.last_start = "alone", None
        elif phase == 0:                 # this rank's block alone ends
            if self.rank == 0:
                self.world.mpi_comm.send(None, dest=1, tag=1)
                self._wait_for(2)        # rank 1 steps alone
            else:
                self.world.mpi_comm.send(None, dest=0, tag=2)
            self.kind, self.last_start = "together", None


def worker(dx: float, steps: int, out: str, syncs: int, block: int, extra: list[str]) -> None:
    """One rank of the pair: the whole serial scene on a one-rank
    communicator, stepping in the :class:`Schedule`'s blocks."""
    from psph.parallel.communicator import get_communicator
    world = get_communicator()
    if world.size != 2:
        raise SystemExit(f"bench_machine_limit --worker: needs 2 ranks, has {world.size}")
    solo = world.split(world.rank)
    module = load_dam_break()
    schedule = Schedule(world, block, syncs)

    class LockstepDamBreak(module.DamBreak2D):
        def pre_step(self, solver) -> None:
            schedule.pre_step()

        def post_step(self, solver) -> None:
            schedule.post_step()

    mine = os.path.join(out, f"rank{world.rank}")
    app = LockstepDamBreak(fname="dam_break", comm=solo)
    # whole cycles, so that neither rank waits for a block the other never steps
    cycle_steps = 2 * block
    total = max(3, -(-steps // cycle_steps)) * cycle_steps
    app.run(example_argv(dx, total, mine, extra))
    with open(os.path.join(mine, "pair_times.json"), "w") as fh:
        json.dump(schedule.times, fh)
    world.barrier()


def run_pair(dx: float, steps: int, syncs: int, block: int, extra: list[str]) -> dict:
    """Each rank's median step time alone and together (seconds)."""
    from psph.parallel.launcher import mpiexec_command
    out = tempfile.mkdtemp(prefix="psph-limit-")
    cmd = [*mpiexec_command(2), sys.executable, os.path.abspath(__file__), "--worker",
           "--dx", repr(dx), "--steps", str(steps), "--syncs", str(syncs), "--block",
           str(block), "--out", out, "--", *extra]
    try:
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        runs = [os.path.join(out, f"rank{r}") for r in range(2)]
        ranks = [ranks_of(d) for d in runs]
        times = []
        for d in runs:
            with open(os.path.join(d, "pair_times.json")) as fh:
                times.append(json.load(fh))
    finally:  # (also when the job failed)
        shutil.rmtree(out, ignore_errors=True)
    if ranks != [1, 1]:
        raise SystemExit(f"bench_machine_limit: the pair's copies ran on {ranks} ranks, "
                         "not one each: the bound would include a decomposition")
    med = statistics.median
    return {"alone": [med(t["alone"]) for t in times],
            "together": [med(t["together"]) for t in times],
            "steps_timed": [len(t["alone"]) + len(t["together"]) for t in times]}


def run_psph(dx: float, steps: int, nprocs: int | None, extra: list[str]) -> float:
    from psph.parallel.launcher import mpiexec_command
    out = tempfile.mkdtemp(prefix="psph-limit-")
    env = dict(os.environ)
    cmd = [sys.executable, EXAMPLE, *example_argv(dx, steps, out, extra)]
    if nprocs is None:
        env["PSPH_NO_MPI"] = "1"
    else:
        cmd = [*mpiexec_command(nprocs), *cmd]
    try:
        subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
        return step_seconds(out)
    finally:  # (also when the run failed)
        shutil.rmtree(out, ignore_errors=True)


def main() -> None:
    argv, extra = split_example_args(sys.argv[1:])
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dx", type=float, default=0.01,
                        help="the goal's resolution; the pair runs dx*sqrt(2) per rank")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--syncs", type=int, default=1,
                        help="allreduces joining the pair after every step (0: free)")
    parser.add_argument("--block", type=int, default=20,
                        help="steps per block (together, rank 0 alone, rank 1 alone)")
    parser.add_argument("--psph", action="store_true",
                        help="also psph's serial and 2-rank run at dx in every round")
    parser.add_argument("--json", help="write the rounds here")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if not args.dx > 0 or args.steps < 1 or args.repeat < 1 or args.syncs < 0 \
            or args.block < 2:
        parser.error("--dx must be > 0, --steps and --repeat >= 1, --syncs >= 0, --block >= 2")
    if args.worker:
        worker(args.dx, args.steps, args.out, args.syncs, args.block, extra)
        return
    half = args.dx * math.sqrt(2.0)
    rounds = []
    for r in range(args.repeat):
        row: dict = run_pair(half, args.steps, args.syncs, args.block, extra)
        if args.psph:
            row["serial"] = run_psph(args.dx, args.steps, None, extra)
            row["two_ranks"] = run_psph(args.dx, args.steps, 2, extra)
        # both cores stepping their half of the work, against each core alone
        row["efficiency"] = statistics.fmean(row["alone"]) / statistics.fmean(row["together"])
        row["bound"] = 2.0 * row["efficiency"]
        line = (f"round {r + 1}: ms/step alone {1e3 * row['alone'][0]:.3f} / "
                f"{1e3 * row['alone'][1]:.3f}, together {1e3 * row['together'][0]:.3f} / "
                f"{1e3 * row['together'][1]:.3f}: efficiency {row['efficiency']:.3f}, "
                f"bound {row['bound']:.2f}")
        if args.psph:
            row["speedup"] = row["serial"] / row["two_ranks"]
            line += (f"; psph serial {1e3 * row['serial']:.3f}, 2 ranks "
                     f"{1e3 * row['two_ranks']:.3f}: speedup {row['speedup']:.2f}")
        print(line, flush=True)
        rounds.append(row)
    med = statistics.median
    print(f"dx {args.dx} (the pair at {half:.5f}), {args.syncs} sync(s) a step together, "
          f"blocks of {args.block} steps, {args.repeat} rounds, medians: efficiency "
          f"{med(r['efficiency'] for r in rounds):.3f}, bound on the 2-rank speedup "
          f"{med(r['bound'] for r in rounds):.2f}")
    if args.psph:
        print(f"psph at dx {args.dx}: serial {1e3 * med(r['serial'] for r in rounds):.3f} ms/step,"
              f" 2 ranks {1e3 * med(r['two_ranks'] for r in rounds):.3f}, speedup "
              f"{med(r['speedup'] for r in rounds):.2f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"dx": args.dx, "steps": args.steps, "syncs": args.syncs, "block": args.block,
                       "extra": extra, "rounds": rounds}, fh, indent=1)


if __name__ == "__main__":
    main()
