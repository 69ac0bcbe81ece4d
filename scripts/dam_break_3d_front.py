"""The 3D dam break's front and P1's reading, measured (docs/accuracy.md,
"Why P1 is late").

Run the scene of ``examples/dam_break_3d.py`` (its options, serially) with,
every 2.5 ms, the water's front along the floor at mid-width written to
``<output_dir>/front3d.csv``: the leading fluid particle, the smallest x
where the fluid fraction crosses 1/2 on lines at 0.01, 0.021, 0.04 and
0.06 m above the floor, the lowest fluid particle within 0.2 m of the
leading one and their mean x velocity; and extra probes: ``P1raw`` (P1
without the dry rule) and ``U0``-``U2`` (P1's height, 0.05, 0.1 and 0.2 m
upstream of the box's face). ``--uniform`` starts the water and the walls
at rest density instead of the hydrostatic state::

    python scripts/dam_break_3d_front.py --tf 0.6 --no-plot -d front_default [--alpha 0.1]

Then the table of the runs beside the dam-break similarity solution and the
experiments of Lobovsky et al. (2014, Fig. 12), in X = (1.992 m - x)/H and
T = t sqrt(g/H) (H = 0.55 m; a 2D ``dam_break_lobovsky.py`` run's
``front.csv`` is read as its T, X)::

    python scripts/dam_break_3d_front.py --compare default=front_default/front3d.csv ...
"""

from __future__ import annotations

import csv
import math
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "examples"))
import dam_break_3d as d3  # noqa: E402

from psph.solver.probes import PressureProbe, ProbeRecorder, fluid_sums  # noqa: E402

LINE_HEIGHTS = (0.01, 0.021, 0.04, 0.06)
FRONTS = "/work/shared/data/lobovsky2014_fig12_front_positions.csv"
SHOWN = ("ETSIN", "Dressler 1954 H=0.220", "Martin&Moyce 1952 H=0.057")


class DamBreak3DFront(d3.DamBreak3D):
    """The scene with the front's diagnostics (serial runs)."""

    def add_user_options(self, group):
        super().add_user_options(group)
        group.add_argument("--uniform", action="store_true",
                           help="start at rest density everywhere (no hydrostatic state)")

    def hydrostatic_density(self, z):
        if self.options.uniform:
            return np.full(np.shape(z), d3.RHO0)
        return super().hydrostatic_density(z)

    def create_probes(self):
        rec = super().create_probes()
        y, face = 0.5 * d3.TANK[1], d3.BOX_X[1]
        extra = [PressureProbe("P1raw", (face, y, 0.021), dry_fraction=1e-9)]
        extra += [PressureProbe(f"U{k}", (face + off, y, 0.021), dry_fraction=1e-9)
                  for k, off in enumerate((0.05, 0.1, 0.2))]
        return ProbeRecorder(rec.probes + extra, interval=rec.interval)

    def record(self, solver):
        super().record(solver)
        if not hasattr(self, "rows"):
            self.rows, self._next = [], 0.0
        if solver.t < self._next:
            return
        self._next += 0.0025
        fluid = self.particles[0]
        n = fluid.num_real_particles
        x, y, z = fluid.x[:n], fluid.y[:n], fluid.z[:n]
        xs = np.arange(0.0, d3.TANK[0], 0.005)
        row = [solver.t, float(x.min())]
        for height in LINE_HEIGHTS:
            pts = np.zeros((len(xs), 3))
            pts[:, 0], pts[:, 1], pts[:, 2] = xs, 0.5 * d3.TANK[1], height
            phi, _ = fluid_sums(pts, [fluid], solver.kernel, 3)
            wet = np.flatnonzero(phi >= 0.5)
            if wet.size == 0 or wet[0] == 0:
                row.append(math.nan if wet.size == 0 else 0.0)
                continue
            k = int(wet[0])  # phi[k] >= 1/2 > phi[k - 1]
            row.append(float(xs[k] - (phi[k] - 0.5) / (phi[k] - phi[k - 1]) * 0.005))
        near = (x < row[1] + 0.2) & (np.abs(y - 0.5 * d3.TANK[1]) < 0.2)
        row += [float(z[near].min()), float(fluid.u[:n][near].mean())]
        self.rows.append(row)

    def post_process(self, info_fname):
        super().post_process(info_fname)
        if getattr(self, "rows", None):
            np.savetxt(os.path.join(self.output_dir, "front3d.csv"), np.array(self.rows),
                       delimiter=",", header="t,lead_x,"
                       + ",".join(f"wet_x_z{h}" for h in LINE_HEIGHTS)
                       + ",lowest_z_near_lead,mean_u_near_lead")


def compare(specs: list[str]) -> None:
    """Print X at T = 0.5, 1, 1.5, 2, the speed over 1 < T < 2 and the time
    the front reaches H3, H2 and the box's face."""
    H = d3.COLUMN_HEIGHT
    scale = math.sqrt(d3.G / H)
    Ts = (0.5, 1.0, 1.5, 2.0)
    marks = [(d3.COLUMN_X[0] - x) / H for x in (d3.GAUGE_X[2], d3.GAUGE_X[1], d3.BOX_X[1])]

    def row(name, T, X):
        at = [float(T[np.flatnonzero(X >= m)[0]]) / scale if np.any(X >= m) else math.nan
              for m in marks]
        sel = (T >= 1.0) & (T <= 2.0) & np.isfinite(X)
        speed = np.polyfit(T[sel], X[sel], 1)[0] if sel.sum() > 2 else math.nan
        print(f"| {name} | " + " | ".join(f"{v:.2f}" for v in np.interp(Ts, T, X))
              + f" | {speed:.2f} | " + " / ".join(f"{v:.3f}" for v in at) + " |")

    print("| front | X at T = " + " | ".join(f"{t:g}" for t in Ts)
          + " | dX/dT, 1 < T < 2 | t at H3 / H2 / the box's face [s] |")
    print("|---|" + "---|" * (len(Ts) + 2))
    ritter = np.linspace(0.0, 3.0, 301)  # the dry-bed front of Ritter (1892): X = 2T
    row("Ritter (inviscid shallow water)", ritter, 2.0 * ritter)
    series: dict[str, list] = {}
    if os.path.exists(FRONTS):
        with open(FRONTS) as fh:
            for r in csv.reader(line for line in fh if not line.startswith("#")):
                if r[0] != "series" and r[0].startswith(SHOWN):
                    series.setdefault(r[0], []).append((float(r[1]), float(r[2])))
    for name, points in series.items():
        a = np.array(sorted(points))
        row(name, a[:, 0], a[:, 1])
    for spec in specs:
        name, path = spec.split("=", 1)
        a = np.loadtxt(path, delimiter=",", skiprows=1)
        if path.endswith("front3d.csv"):  # t, leading particle x, ...
            row(name, a[:, 0] * scale, (d3.COLUMN_X[0] - a[:, 1]) / H)
        else:  # dam_break_lobovsky.py's front.csv: T, X of the leading particle, ...
            row(name, a[:, 0], a[:, 1])


if __name__ == "__main__":
    if sys.argv[1:2] == ["--compare"]:
        compare(sys.argv[2:])
    else:
        app = DamBreak3DFront()
        app.run()
        app.post_process(app.info_filename)
