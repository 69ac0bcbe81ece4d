"""Benchmark: one rank's recursive coordinate bisection, as at a rebalance.

Bisects a dam-break-like lattice (``--nx`` by ``--ny`` particles, jittered,
random weights) into ``--parts`` parts on one rank (the collectives of a
one-rank communicator cost nothing, so this is the work a rank does), and
prints the median wall time of ``--repeat`` calls. ``--share`` keeps the
particles of the lowest fraction of x (a rank's slab on 2 ranks: 0.5).
With ``--compare-with FILE`` (a ``psph/parallel/decomposition.py`` of
another commit, e.g. from ``git show COMMIT:psph/parallel/decomposition.py``)
the two are called alternately in this process and the cuts checked equal.

Usage::

    python scripts/bench_bisection.py [--parts 2 3] [--share 0.5] [--repeat 40] \\
        [--compare-with /tmp/decomposition_old.py]
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import time
from typing import Any

import numpy as np


def load_module(path: str) -> Any:
    spec = importlib.util.spec_from_file_location("psph.parallel._decomposition_other", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # (dataclasses look their module up)
    spec.loader.exec_module(module)
    return module


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--nx", type=int, default=400)
    p.add_argument("--ny", type=int, default=62)
    p.add_argument("--parts", type=int, nargs="+", default=[2, 3])
    p.add_argument("--share", type=float, nargs="+", default=[1.0, 0.5])
    p.add_argument("--repeat", type=int, default=40)
    p.add_argument("--compare-with", default=None, metavar="FILE")
    args = p.parse_args()
    from psph.parallel import decomposition
    from psph.parallel.communicator import SerialCommunicator
    codes = {"this": decomposition}
    if args.compare_with:
        codes["other"] = load_module(args.compare_with)
    rng = np.random.default_rng(1)
    x, y = np.meshgrid(np.arange(args.nx) * 0.01, np.arange(args.ny) * 0.01)
    pos = np.stack([x.ravel(), y.ravel()], axis=1) + rng.normal(0.0, 1e-4, (x.size, 2))
    weights = rng.uniform(0.5, 1.5, x.size)
    comm = SerialCommunicator()
    for share in args.share:
        keep = pos[:, 0] <= np.quantile(pos[:, 0], share)
        part, w = np.ascontiguousarray(pos[keep]), weights[keep]
        for parts in args.parts:
            times: dict[str, list[float]] = {name: [] for name in codes}
            for r in range(args.repeat):
                cuts = {}
                for name in (list(codes) if r % 2 == 0 else list(codes)[::-1]):
                    t0 = time.perf_counter()
                    dec = codes[name].recursive_coordinate_bisection(comm, part, 2, weights=w,
                                                                     nparts=parts)
                    times[name].append(time.perf_counter() - t0)
                    cuts[name] = (dec.cut.tobytes(), dec.part_weights.tobytes())
                if len(set(cuts.values())) != 1:
                    raise SystemExit("the two codes cut differently")
            line = ", ".join(f"{name} {1e3 * statistics.median(t):.3f} ms"
                             for name, t in times.items())
            print(f"{part.shape[0]} particles, {parts} parts: {line} (medians of "
                  f"{args.repeat})", flush=True)


if __name__ == "__main__":
    main()
