"""What two ranks can gain on this machine at best: a perfectly balanced pair.

A 2-rank run's step ends, at each of its sync points, when the slower of
the two cores gets there. Its speedup over serial is bounded by the
machine, whatever the code does: two processes share the memory system
and the host's scheduling of the virtual cores, and at every sync point
the pair pays the slower core's pace. This benchmark measures that bound
with the real SPH work and no parallel code at all:

- ``alone``: one serial dam break at ``dx * sqrt(2)`` (about half the
  particles of the goal's ``dx``), nothing else running;
- ``pair``: two identical copies of that serial run at once under
  ``mpiexec -n 2`` (each rank runs the whole scene on a one-rank
  communicator: no halo, no decomposition, the same work on both cores),
  joined by one allreduce after every step (``--syncs 1``, the default; a
  psph step has two sync points), or running free (``--syncs 0``).

``alone / pair`` is the pair's efficiency ``e`` (each copy's step time
alone over its step time in the pair), and ``2 e`` is the largest 2-rank
speedup a perfectly split, overhead-free code could show on this machine
at that moment: the work per rank is the same as in a 2-rank run of the
goal's ``dx``. With ``--psph`` the same rounds also run psph's own serial
and 2-rank dam break at ``dx``, so the measured speedup stands next to the
bound taken minutes apart on the same cores. Rounds alternate; medians.

Usage::

    python scripts/bench_machine_limit.py [--dx 0.01] [--steps 300] [--repeat 5]
        [--syncs 1] [--psph] [-- EXAMPLE OPTIONS, for example --wall dynamic]

(internally, ``--worker`` is the pair's per-rank entry point.)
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

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(ROOT, "examples", "dam_break.py")
sys.path.insert(0, ROOT)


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


def worker(dx: float, steps: int, out: str, syncs: int, extra: list[str]) -> None:
    """One rank of the pair: the whole serial scene, synced with the other rank."""
    from psph.parallel.communicator import get_communicator
    world = get_communicator()
    if world.size != 2:
        raise SystemExit(f"bench_machine_limit --worker: needs 2 ranks, has {world.size}")
    solo = world.split(world.rank)
    spec = importlib.util.spec_from_file_location("dam_break_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.path.insert(0, os.path.dirname(EXAMPLE))
    spec.loader.exec_module(module)

    class LockstepDamBreak(module.DamBreak2D):
        def post_step(self, solver) -> None:
            # The pair's sync point: both copies finish the step before either
            # goes on (what a 2-rank step's reduction of the time step does).
            for _ in range(syncs):
                world.allreduce(0.0, "max")

    mine = os.path.join(out, f"rank{world.rank}")
    app = LockstepDamBreak(fname="dam_break", comm=solo)
    app.run(example_argv(dx, steps, mine, extra))
    world.barrier()


def run_alone(dx: float, steps: int, extra: list[str]) -> float:
    out = tempfile.mkdtemp(prefix="psph-limit-")
    env = dict(os.environ, PSPH_NO_MPI="1")
    subprocess.run([sys.executable, EXAMPLE, *example_argv(dx, steps, out, extra)],
                   check=True, env=env, stdout=subprocess.DEVNULL)
    seconds = step_seconds(out)
    shutil.rmtree(out, ignore_errors=True)
    return seconds


def run_pair(dx: float, steps: int, syncs: int, extra: list[str]) -> list[float]:
    from psph.parallel.launcher import mpiexec_command
    out = tempfile.mkdtemp(prefix="psph-limit-")
    cmd = [*mpiexec_command(2), sys.executable, os.path.abspath(__file__), "--worker",
           "--dx", repr(dx), "--steps", str(steps), "--syncs", str(syncs), "--out", out,
           "--", *extra]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    runs = [os.path.join(out, f"rank{r}") for r in range(2)]
    seconds = [step_seconds(d) for d in runs]
    ranks = [ranks_of(d) for d in runs]
    shutil.rmtree(out, ignore_errors=True)
    if ranks != [1, 1]:
        raise SystemExit(f"bench_machine_limit: the pair's copies ran on {ranks} ranks, "
                         "not one each: the bound would include a decomposition")
    return seconds


def run_psph(dx: float, steps: int, nprocs: int | None, extra: list[str]) -> float:
    from psph.parallel.launcher import mpiexec_command
    out = tempfile.mkdtemp(prefix="psph-limit-")
    env = dict(os.environ)
    cmd = [sys.executable, EXAMPLE, *example_argv(dx, steps, out, extra)]
    if nprocs is None:
        env["PSPH_NO_MPI"] = "1"
    else:
        cmd = [*mpiexec_command(nprocs), *cmd]
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
    seconds = step_seconds(out)
    shutil.rmtree(out, ignore_errors=True)
    return seconds


def main() -> None:
    argv = sys.argv[1:]
    extra: list[str] = []
    if "--" in argv:
        k = argv.index("--")
        argv, extra = argv[:k], argv[k + 1:]
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dx", type=float, default=0.01,
                        help="the goal's resolution; the pair runs dx*sqrt(2) per rank")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--syncs", type=int, default=1,
                        help="allreduces joining the pair after every step (0: free)")
    parser.add_argument("--psph", action="store_true",
                        help="also psph's serial and 2-rank run at dx in every round")
    parser.add_argument("--json", help="write the rounds here")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if not args.dx > 0 or args.steps < 1 or args.repeat < 1 or args.syncs < 0:
        parser.error("--dx must be > 0, --steps and --repeat >= 1, --syncs >= 0")
    if args.worker:
        worker(args.dx, args.steps, args.out, args.syncs, extra)
        return
    half = args.dx * math.sqrt(2.0)
    rounds = []
    for r in range(args.repeat):
        row: dict = {"alone": run_alone(half, args.steps, extra)}
        row["pair"] = run_pair(half, args.steps, args.syncs, extra)
        if args.psph:
            row["serial"] = run_psph(args.dx, args.steps, None, extra)
            row["two_ranks"] = run_psph(args.dx, args.steps, 2, extra)
        # the pair's step is its slower rank's (they are synced, or ran at once)
        row["efficiency"] = row["alone"] / max(row["pair"])
        row["bound"] = 2.0 * row["efficiency"]
        line = (f"round {r + 1}: alone {1e3 * row['alone']:.3f} ms/step, pair "
                f"{1e3 * row['pair'][0]:.3f} / {1e3 * row['pair'][1]:.3f}: efficiency "
                f"{row['efficiency']:.3f}, bound {row['bound']:.2f}")
        if args.psph:
            row["speedup"] = row["serial"] / row["two_ranks"]
            line += (f"; psph serial {1e3 * row['serial']:.3f}, 2 ranks "
                     f"{1e3 * row['two_ranks']:.3f}: speedup {row['speedup']:.2f}")
        print(line, flush=True)
        rounds.append(row)
    med = statistics.median
    print(f"dx {args.dx} (pair at {half:.5f}), {args.steps} steps, {args.syncs} sync(s) a "
          f"step, {args.repeat} rounds, medians: alone {1e3 * med(r['alone'] for r in rounds):.3f}"
          f" ms/step, pair {1e3 * med(max(r['pair']) for r in rounds):.3f}, efficiency "
          f"{med(r['efficiency'] for r in rounds):.3f}, bound on the 2-rank speedup "
          f"{med(r['bound'] for r in rounds):.2f}")
    if args.psph:
        print(f"psph at dx {args.dx}: serial {1e3 * med(r['serial'] for r in rounds):.3f} ms/step,"
              f" 2 ranks {1e3 * med(r['two_ranks'] for r in rounds):.3f}, speedup "
              f"{med(r['speedup'] for r in rounds):.2f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"dx": args.dx, "steps": args.steps, "syncs": args.syncs,
                       "extra": extra, "rounds": rounds}, fh, indent=1)


if __name__ == "__main__":
    main()
