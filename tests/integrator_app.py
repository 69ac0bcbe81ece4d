"""A PySPH-style application stepped by the symplectic integrators, for
serial/parallel tests and for comparing with PySPH (only the names PySPH 1.0b2
has; replacing ``psph`` by ``pysph`` gives the PySPH script).

A weakly compressible fluid in a doubly periodic unit square starts with a
shear wave. ``--integrator`` picks ``leapfrog`` (LeapFrogIntegrator and
LeapFrogStep, the continuity equation, XSPH's correction alone), ``pefrl``
(PEFRLIntegrator and PEFRLStep, the same equations), ``verlet`` or
``vverlet`` (PECIntegrator with VerletSymplecticWCSPHStep or
VelocityVerletSymplecticWCSPHStep, the summation density, XSPH);
``--grow-mass`` adds a Python stage (``py_stage1``) that scales the masses.

``python tests/integrator_app.py --integrator pefrl -d DIR --max-steps 20``
"""

import math

import numpy as np

from psph.base.kernels import CubicSpline
from psph.base.nnps import DomainManager
from psph.base.utils import get_particle_array_wcsph
from psph.solver.application import Application
from psph.solver.solver import Solver
from psph.sph.basic_equations import (
    ContinuityEquation,
    SummationDensity,
    XSPHCorrection,
    XSPHCorrectionForLeapFrog,
)
from psph.sph.equation import Group
from psph.sph.integrator import LeapFrogIntegrator, PECIntegrator, PEFRLIntegrator
from psph.sph.integrator_step import (
    LeapFrogStep,
    PEFRLStep,
    VelocityVerletSymplecticWCSPHStep,
    VerletSymplecticWCSPHStep,
)
from psph.sph.wc.basic import MomentumEquation, TaitEOS

RHO0 = 1.0
C0 = 10.0
INTEGRATORS = ("leapfrog", "pefrl", "verlet", "vverlet")


def _grow_mass(self, dest, t, dt):
    """A Python stage (PySPH's py_stage1): the masses, which no compiled pass
    writes and the neighbour sums read, grow by 0.1 % a step."""
    dest.m[:] *= 1.001


class SymplecticShear(Application):
    """The periodic shear wave stepped by a symplectic integrator."""

    def add_user_options(self, group):
        group.add_argument("--nx", type=int, default=16)
        group.add_argument("--integrator", choices=INTEGRATORS, default="pefrl")
        group.add_argument("--grow-mass", action="store_true",
                           help="a Python stage (py_stage1) scales every mass by 1.001")

    def create_domain(self):
        return DomainManager(xmin=0.0, xmax=1.0, ymin=0.0, ymax=1.0,
                             periodic_in_x=True, periodic_in_y=True)

    def create_particles(self):
        nx = self.options.nx
        dx = 1.0 / nx
        i, j = np.meshgrid(np.arange(nx), np.arange(nx), indexing="ij")
        x = (i.ravel() + 0.5) * dx
        y = (j.ravel() + 0.5) * dx
        u = np.sin(2 * math.pi * y)
        v = 0.5 * np.cos(2 * math.pi * x)
        fluid = get_particle_array_wcsph(name="fluid", x=x, y=y, u=u, v=v, h=1.2 * dx,
                                         m=RHO0 * dx * dx, rho=RHO0)
        # (the leap-frog steppers kick the thermal energy too)
        fluid.add_property("e")
        fluid.add_property("ae")
        return [fluid]

    def create_solver(self):
        name = self.options.integrator
        if name == "leapfrog":
            integrator = LeapFrogIntegrator(fluid=LeapFrogStep())
        elif name == "pefrl":
            integrator = PEFRLIntegrator(fluid=PEFRLStep())
        elif name == "verlet":
            integrator = PECIntegrator(fluid=VerletSymplecticWCSPHStep())
        else:
            integrator = PECIntegrator(fluid=VelocityVerletSymplecticWCSPHStep())
        if self.options.grow_mass:
            stepper = integrator.steppers["fluid"]
            grown = type("MassGrowing" + type(stepper).__name__, (type(stepper),),
                         {"py_stage1": _grow_mass})()
            integrator = type(integrator)(fluid=grown)
        dx = 1.0 / self.options.nx
        return Solver(dim=2, integrator=integrator, kernel=CubicSpline(dim=2),
                      dt=0.2 * 1.2 * dx / C0, tf=1.0, adaptive_timestep=False, pfreq=25)

    def create_equations(self):
        eos = TaitEOS("fluid", None, rho0=RHO0, c0=C0, gamma=7.0)
        momentum = MomentumEquation("fluid", ["fluid"], c0=C0, alpha=0.1, beta=0.0)
        if self.options.integrator in ("leapfrog", "pefrl"):
            return [
                Group([eos], real=False),
                Group([ContinuityEquation("fluid", ["fluid"]), momentum,
                       XSPHCorrectionForLeapFrog("fluid", ["fluid"], eps=0.5)]),
            ]
        return [
            Group([SummationDensity("fluid", ["fluid"])]),
            Group([eos]),
            Group([momentum, XSPHCorrection("fluid", ["fluid"], eps=0.5)]),
        ]


if __name__ == "__main__":
    app = SymplecticShear(fname="symplectic")
    app.run()
