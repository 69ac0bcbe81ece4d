"""What the XDMF update costs of an output, with the file's summary read back
from the file just written against taken from the writer.

After each output the solver appends the file's time step to the run's XDMF
series (``io.update_xdmf``). That needs each array's particle count and
property layout and the time: read back from the new file's metadata
(``io.file_info``: an HDF5 attribute read per dataset attribute), or taken
from what ``io.dump`` knew when it wrote the file (``io.xdmf.note_written``).

The script makes the particles of a scene (default: the 2D dam break at
``--dx``, as its first output would hold them), then writes ``--outputs``
output files in a temporary directory as the solver does (``dump`` with
``for_restart=True``, then ``update_xdmf`` with the run's cache), the two
ways alternating output by output (``io.xdmf.REUSE_WRITTEN``), and prints
per way the median ``dump`` and ``update_xdmf`` times and the update's share
of the output time, and the median of the paired ratio (update read back /
update from the writer) over consecutive pairs. The two ways write the same
XDMF file (``tests/test_io.py``).

Usage::

    python scripts/bench_xdmf_update.py [--dx 0.02] [--outputs 60] [--file F.hdf5]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def scene_arrays(dx: float) -> tuple[list, dict]:
    """The dam break's arrays at ``dx`` (set up, not run) and its solver data."""
    sys.path.insert(0, os.path.join(ROOT, "examples"))
    from dam_break import DamBreak2D  # type: ignore[import-not-found]

    app = DamBreak2D(fname="bench")
    out = tempfile.mkdtemp(prefix="bench_xdmf_scene_")
    try:
        app.setup(["--dx", str(dx), "-q", "--no-progress", "--no-plot", "-d", out,
                   "--max-steps", "0"])
    finally:
        app._release_output_directory()
        shutil.rmtree(out, ignore_errors=True)
    return list(app.particles), dict(app.solver.solver_data())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dx", type=float, default=0.02, help="the dam break's spacing")
    ap.add_argument("--file", default=None,
                    help="take the particles from this psph output file instead")
    ap.add_argument("--outputs", type=int, default=60, help="output files to write")
    args = ap.parse_args()

    from psph.solver import io
    from psph.solver.io import xdmf

    if args.file:
        data = io.load(args.file)
        arrays, solver_data = list(data["arrays"].values()), dict(data["solver_data"])
        what = args.file
    else:
        arrays, solver_data = scene_arrays(args.dx)
        what = f"dam break dx = {args.dx}"
    n = sum(pa.get_number_of_particles() for pa in arrays)
    work = tempfile.mkdtemp(prefix="bench_xdmf_")
    times: dict[bool, tuple[list[float], list[float]]] = {True: ([], []), False: ([], [])}
    pairs: list[float] = []
    cache: dict = {}
    try:
        last: dict[bool, float] = {}
        for i in range(args.outputs):
            reuse = i % 2 == 1  # read back, writer, read back, ...
            xdmf.REUSE_WRITTEN = reuse
            solver_data.update(iteration=i, t=1e-3 * i)
            t0 = time.perf_counter()
            io.dump(os.path.join(work, f"bench_{i}.hdf5"), arrays, solver_data,
                    for_restart=True)
            t1 = time.perf_counter()
            io.update_xdmf(work, "bench", cache=cache)
            t2 = time.perf_counter()
            if i >= 2:  # (the first pair opens the series and the index file)
                times[reuse][0].append(t1 - t0)
                times[reuse][1].append(t2 - t1)
                last[reuse] = t2 - t1
                if reuse and False in last:
                    pairs.append(last[False] / last[True])
    finally:
        xdmf.REUSE_WRITTEN = True
        shutil.rmtree(work, ignore_errors=True)
    print(f"{what}: {n} particles, {len(arrays)} arrays, {args.outputs} outputs "
          "(alternating)")
    for reuse, label in ((False, "read back"), (True, "from the writer")):
        dumps, updates = times[reuse]
        d, u = statistics.median(dumps), statistics.median(updates)
        print(f"  summary {label:>15}: dump {1e3 * d:8.2f} ms, update_xdmf {1e3 * u:7.2f} ms "
              f"({100 * u / (d + u):4.1f} % of the output), median of {len(dumps)}")
    print(f"  update_xdmf read back / from the writer, median of {len(pairs)} pairs: "
          f"{statistics.median(pairs):.1f}x")


if __name__ == "__main__":
    main()
