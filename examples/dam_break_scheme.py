"""Two-dimensional dam break written the PySPH way, with ``WCSPHScheme``.

The scene of ``examples/dam_break.py`` (a 1 m x 2 m water column collapsing in
a 4 m x 4 m tank, compared with Koshizuka & Oka 1996) and the same physics:
Tait equation of state (c0 = 10 sqrt(2 g H), gamma = 7), continuity,
Monaghan's artificial viscosity (alpha = 0.1), XSPH, a Molteni-Colagrossi
density diffusion (delta = 0.1), dynamic wall particles, the Wendland quintic
kernel with h = 1.3 dx and the predictor-corrector integrator with an adaptive
time step. Here a :class:`psph.sph.scheme.WCSPHScheme` builds the equations,
the properties and the solver, and the scene adds the density diffusion to
the scheme's equations (as PySPH's ``dam_break_2d.py`` adds kernel
corrections), with the scheme's ``delta`` as its coefficient (``--delta 0``
turns it off; ``--delta-sph`` uses the scheme's delta-SPH terms instead).
With the default options the run gives the same numbers as
``examples/dam_break.py --wall dynamic`` (the scheme's dynamic walls), bit
for bit.

How a PySPH application ports: change the import prefix ``pysph`` to
``psph``. The structure stays PySPH's: ``create_scheme()`` returns the scheme
(its options ``--alpha``, ``--beta``, ``--delta``, ``--gamma``,
``--[no-]hg-correction``, ``--[no-]update-h``, ``--[no-]tensile-correction``,
``--[no-]delta-sph``, ``--[no-]summation-density`` join the command line),
``configure_scheme()`` calls ``scheme.configure(...)`` and
``scheme.configure_solver(...)`` once the options are known,
``create_particles()`` calls ``scheme.setup_properties(...)``, and the
application takes ``scheme.get_equations()`` and ``scheme.get_solver()``
unless it overrides ``create_equations`` / ``create_solver``. Differences
from PySPH's WCSPHScheme are listed in its docstring (e.g. ``nu`` must be 0).

Run: ``python examples/dam_break_scheme.py`` (``--tf 0.1`` for a short run)
or ``mpiexec -n 2 python examples/dam_break_scheme.py``; ``--post-process DIR``
reports an earlier run's surge front again from its output files.
"""

from __future__ import annotations

import math
import os
import sys

from psph.base.kernels import WendlandQuintic
from psph.solver.application import Application, OptionError
from psph.sph.basic_equations import ContinuityEquation
from psph.sph.integrator import PECIntegrator
from psph.sph.scheme import WCSPHScheme
from psph.sph.wc.density_diffusion import DensityDiffusion

# The scene's constants and analysis helpers are those of dam_break.py.
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from dam_break import (  # noqa: E402
    COLUMN_HEIGHT,
    COLUMN_WIDTH,
    GAMMA,
    RHO0,
    TANK_HEIGHT,
    TANK_WIDTH,
    G,
    compare_with_experiment,
    front_run_files,
    front_series,
    hydrostatic_density,
    load_experiment,
    plot_front,
    tank_particles,
)


class DamBreak2DScheme(Application):
    """2D dam break (Koshizuka & Oka 1996) with PySPH's WCSPHScheme."""

    #: what post-processing writes (a new run sets an earlier run's aside)
    products = ("surge_front.txt", "surge_front.png")

    def initialize(self):
        self.c0 = 10.0 * math.sqrt(2.0 * G * COLUMN_HEIGHT)

    def add_user_options(self, group):
        group.add_argument("--dx", type=float, default=0.03, help="particle spacing")
        group.add_argument("--hdx", type=float, default=1.3, help="h / dx")
        group.add_argument("--no-plot", action="store_true", help="do not draw the plot")

    def consume_user_options(self):
        o = self.options
        if o.dx <= 0 or o.dx > 0.25:
            raise OptionError(f"--dx must be in (0, 0.25], got {o.dx}")
        if o.hdx <= 0:
            raise OptionError(f"--hdx must be positive, got {o.hdx}")
        # The spacing that fits the column exactly (1/33 for dx = 0.03).
        self.nx = max(2, round(COLUMN_WIDTH / o.dx))
        self.dx = COLUMN_WIDTH / self.nx
        self.ny = round(COLUMN_HEIGHT / self.dx)
        self.h = o.hdx * self.dx

    def create_scheme(self):
        # h0 and hdx depend on --dx/--hdx: configure_scheme sets them.
        return WCSPHScheme(["fluid"], ["boundary"], dim=2, rho0=RHO0, c0=self.c0,
                           h0=None, hdx=None, gamma=GAMMA, gy=-G, alpha=0.1, beta=0.0,
                           delta=0.1, hg_correction=True)

    def configure_scheme(self):
        self.scheme.configure(h0=self.h, hdx=self.options.hdx)
        t_exp, _ = load_experiment()
        times = (t_exp[1:] / math.sqrt(2.0 * G / COLUMN_WIDTH)).tolist()
        margin = 1.0
        self.scheme.configure_solver(
            kernel=WendlandQuintic(dim=2), integrator_cls=PECIntegrator,
            dt=0.125 * self.h / self.c0, tf=2.5, adaptive_timestep=True, cfl=0.3,
            pfreq=500, output_at_times=times,
            bounds=(-margin, TANK_WIDTH + margin, -margin, TANK_HEIGHT + 2 * margin),
            bounded_arrays=["fluid"])

    def create_equations(self):
        equations = self.scheme.get_equations()
        s = self.scheme
        if s.delta > 0 and not s.delta_sph and not s.summation_density:
            # Molteni-Colagrossi diffusion right after the fluid's continuity.
            for group in equations:
                for i, eq in enumerate(group.equations):
                    if isinstance(eq, ContinuityEquation) and eq.dest == "fluid":
                        group.equations.insert(i + 1, DensityDiffusion(
                            dest="fluid", sources=["fluid"], c0=self.c0, delta=s.delta))
                        return equations
        return equations

    def hydrostatic_density(self, y):
        """Density that balances gravity in the column at rest (Tait EOS)."""
        return hydrostatic_density(COLUMN_HEIGHT - y, RHO0 * self.c0 ** 2 / GAMMA)

    def create_particles_share(self, share):
        # The same particles as dam_break.py, each rank making its share.
        layers = math.ceil(2.0 * self.options.hdx) + 1
        fluid, boundary = tank_particles(self.dx, self.h, self.nx, self.ny, layers,
                                         self.hydrostatic_density, share=share)
        self.scheme.setup_properties([fluid, boundary])
        return [fluid, boundary]

    def post_process(self, info_fname):
        # after the run, or with --post-process DIR from an earlier run's files
        files, _ = front_run_files(self, info_fname, ("no_plot",))
        if not files:
            return
        series = front_series(files, self.comm, self.dx)  # on every rank: reductions
        if self.rank != 0:
            return
        ts, fronts, outside = series["T"], series["front"], series["outside"]
        t_exp, z_exp = load_experiment()
        lines, devs, rms = compare_with_experiment(ts, fronts)
        lines.append(f"fluid particles outside the tank (most at any output): {outside}")
        report = "\n".join(lines)
        print(report)
        with open(self.product_path("surge_front.txt"), "w") as fh:
            fh.write(report + "\n")
        if not self.options.no_plot:
            plot_front(self.product_path("surge_front.png"), ts, fronts,
                       f"psph WCSPHScheme (dx = {self.dx:.4g})")


if __name__ == "__main__":
    app = DamBreak2DScheme()
    app.run()
    app.post_process(app.info_filename)
