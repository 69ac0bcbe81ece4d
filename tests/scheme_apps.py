"""Small applications built on the schemes, for serial/parallel tests.

``python tests/scheme_apps.py SCHEME -d DIR --max-steps N`` runs one (SCHEME
is ``tvf``, ``aha``, ``edac``, ``edac_external``, ``iisph``, ``wcsph`` or
``wcsph_rk3``);
:func:`make_app` gives the Application to run in-process.

The wall schemes run a channel periodic in x between two walls of 3 layers,
driven by a body force along x and started with a velocity perturbation;
IISPH runs a spinning drop; WCSPH (laminar viscosity, delta-SPH with the
gradient correction) a column of water in a tank, ``wcsph_rk3`` the same
stepped by PySPH's TVDRK3Integrator (three evaluations a step).
"""

from __future__ import annotations

import sys

import numpy as np

from psph.base.nnps import DomainManager
from psph.base.utils import get_particle_array
from psph.solver.application import Application

NX, NY, DX = 16, 8, 1.0 / 16
RHO0, C0 = 1.0, 10.0


def make_scheme(name: str):
    from psph.sph.iisph import IISPHScheme
    from psph.sph.scheme import AdamiHuAdamsScheme, TVFScheme, WCSPHScheme
    from psph.sph.wc.edac import EDACScheme

    p0 = RHO0 * C0 * C0
    walls = dict(fluids=["fluid"], solids=["wall"], dim=2)
    if name == "tvf":
        return TVFScheme(rho0=RHO0, c0=C0, nu=0.01, p0=p0, pb=p0, h0=DX, gx=1.0, **walls)
    if name == "aha":
        return AdamiHuAdamsScheme(rho0=RHO0, c0=C0, nu=0.01, h0=DX, gx=1.0, alpha=0.1,
                                  **walls)
    if name == "edac":
        return EDACScheme(c0=C0, nu=0.01, rho0=RHO0, pb=p0, h=DX, gx=1.0, **walls)
    if name == "edac_external":
        return EDACScheme(c0=C0, nu=0.01, rho0=RHO0, pb=0.0, h=DX, gx=1.0, clamp_p=True,
                          alpha=0.1, eps=0.5, **walls)
    if name == "iisph":
        return IISPHScheme(["fluid"], [], dim=2, rho0=1000.0)
    if name in ("wcsph", "wcsph_rk3"):
        return WCSPHScheme(["fluid"], ["wall"], dim=2, rho0=1000.0, c0=20.0, h0=1.3 * 0.05,
                           hdx=1.3, gy=-9.81, nu=1e-3, delta_sph=True)
    raise ValueError(f"unknown scheme {name!r}")


class SchemeApp(Application):
    """One of the scenes above, with the equations and solver of its scheme."""

    scheme_name = "tvf"

    def create_scheme(self):
        return make_scheme(self.scheme_name)

    def configure_scheme(self):
        from psph.sph.integrator import TVDRK3Integrator

        dt = {"iisph": 5e-4, "wcsph": 2e-4, "wcsph_rk3": 2e-4}.get(self.scheme_name, 1e-3)
        extra = {"integrator_cls": TVDRK3Integrator} if self.scheme_name == "wcsph_rk3" else {}
        self.scheme.configure_solver(dt=dt, tf=1.0, pfreq=1000000, **extra)

    def create_domain(self):
        if self.scheme_name in ("iisph", "wcsph", "wcsph_rk3"):
            return None
        return DomainManager(xmin=0.0, xmax=NX * DX, periodic_in_x=True)

    def create_particles(self):
        if self.scheme_name == "iisph":
            return self._drop()
        if self.scheme_name in ("wcsph", "wcsph_rk3"):
            return self._tank()
        xs = (np.arange(NX) + 0.5) * DX
        xf, yf = (a.ravel() for a in np.meshgrid(xs, (np.arange(NY) + 0.5) * DX))
        yw = np.concatenate([-(np.arange(3) + 0.5) * DX, NY * DX + (np.arange(3) + 0.5) * DX])
        xw, yw = (a.ravel() for a in np.meshgrid(xs, yw))
        u = 0.05 * np.sin(np.pi * yf / (NY * DX))
        v = 0.02 * np.sin(2 * np.pi * xf / (NX * DX)) * np.sin(np.pi * yf / (NY * DX))
        fluid = get_particle_array(name="fluid", x=xf, y=yf, u=u, v=v, h=DX, m=DX * DX,
                                   rho=RHO0)
        wall = get_particle_array(name="wall", x=xw, y=yw, h=DX, m=DX * DX, rho=RHO0)
        self.scheme.setup_properties([fluid, wall])
        fluid.V[:] = 1.0 / (DX * DX)
        wall.V[:] = 1.0 / (DX * DX)
        if "uhat" in fluid.properties:
            fluid.uhat[:] = u
            fluid.vhat[:] = v
        return [fluid, wall]

    def _drop(self):
        dx = 0.05
        xs = np.arange(-0.5, 0.5 + 1e-9, dx)
        x, y = (a.ravel() for a in np.meshgrid(xs, xs))
        keep = x * x + y * y <= 0.25
        fluid = get_particle_array(name="fluid", x=x[keep], y=y[keep], h=1.3 * dx,
                                   m=1000.0 * dx * dx * 1.01, rho=1000.0,
                                   u=-10.0 * x[keep], v=10.0 * y[keep])
        self.scheme.setup_properties([fluid])
        return [fluid]

    def _tank(self):
        from psph.tools.geometry import get_2d_block, get_2d_tank

        dx = 0.05
        xt, yt = get_2d_tank(dx, length=1.0, height=0.6, num_layers=3)
        xf, yf = get_2d_block(dx, 0.4, 0.4, center=np.array([-0.25 + dx, 0.2 + dx / 2]))
        fluid = get_particle_array(name="fluid", x=xf, y=yf, h=1.3 * dx,
                                   m=1000.0 * dx * dx, rho=1000.0)
        wall = get_particle_array(name="wall", x=xt, y=yt, h=1.3 * dx, m=1000.0 * dx * dx,
                                  rho=1000.0)
        self.scheme.setup_properties([fluid, wall])
        return [fluid, wall]


def make_app(name: str, **kw) -> SchemeApp:
    app = type(f"SchemeApp_{name}", (SchemeApp,), {"scheme_name": name})(**kw)
    return app


NAMES = ("tvf", "aha", "edac", "edac_external", "iisph", "wcsph", "wcsph_rk3")

if __name__ == "__main__":
    argv = sys.argv[1:]
    name = next(a for a in argv if a in NAMES)
    argv.remove(name)
    make_app(name, fname=name).run(argv)
