"""Water at rest in a tank under gravity: how long does it stay at rest?

A 2D tank 1 m wide holds water H = 0.9 m deep (g = 9.81 m/s^2), starting at
rest in hydrostatic equilibrium. The exact solution is that nothing
happens: the pressure stays hydrostatic, the velocity zero, the free surface
at H. Any departure is numerical: pressure noise (acoustic waves from the
first steps, which must decay), a spurious circulation, particles creeping
through the walls.

Weakly compressible SPH as in the dam break: Tait equation of state
(c0 = 10 sqrt(g H), gamma = 7), the continuity equation, the momentum
equation with Monaghan's artificial viscosity (alpha = 0.25, as PySPH's
hydrostatic_tank with dynamic walls), XSPH (eps = 0.5), the
predictor-corrector integrator with an adaptive step (cfl = 0.3). Walls are
dynamic boundary particles (Crespo et al. 2007): ``--layers`` rows of fixed
solid particles (default: one more than the kernel support, 5) whose
density follows the continuity equation; or, with ``--wall adami``, the
generalised wall of Adami, Hu & Adams (2012), whose pressure is extrapolated
from the fluid with the hydrostatic term (free-slip ghost velocities for the
artificial viscosity against the wall). Density diffusion (``--diffusion``,
coefficient ``--delta`` = 0.1), with the wall particles among the sources
unless ``--no-wall-diffusion``:

* ``fourtakas`` (default): Molteni & Colagrossi's term with the hydrostatic
  density difference taken out (Fourtakas et al. 2019), so that a still
  tank is not diffused;
* ``fourtakas-local``: the same referred to the local density (a psph
  extension);
* ``molteni``: the plain Molteni & Colagrossi (2009) term, which diffuses
  the hydrostatic density gradient itself;
* ``none``.

Choices (measured at dx = 0.02, see the issue's report): the quintic spline
with h = 1.2 dx (PySPH's choice for this tank) because on a square lattice
its kernel-gradient moment is within 0.06 % of one, where the Wendland
quintic at h = 1.3 dx is 2.6 % short, which steepens the pressure gradient
by as much (1.4 % pressure noise); at h = 1.0 dx a slow lattice instability
sets the bottom rows sliding after t = 1-2 s. The wall particles take part
in the density diffusion so that the rows next to the bed see a full
stencil: without them the bed pressure drifts upwards (noise 0.12 % instead
of 0.05 % at t = 2.5 s).

Initial state: the discrete equilibrium. Particles sit at the centres of a
square lattice of spacing dx (fluid inside [0, 1] x [0, H], walls outside)
with volumes m / rho = dx^2, and the density is that of the Tait fluid's
own hydrostatic pressure, dp/dy = -rho(p) g with p(H) = 0 (walls continue
it below the bed, rho0 above H). This pressure exceeds rho0 g (H - y) by
the weight of the compression, 0.49 % of rho0 g H at the bed for
c0 = 10 sqrt(g H).

What it models: a weakly compressible liquid at rest with a free surface.
What it leaves out: surface tension, air, physical viscosity.

Post-processing (at t = 2 and at the final time), p from the density by the
equation of state, all pressures in % of the bed pressure rho0 g H:

* the pressure along the vertical line x = 0.5 (40 points, interpolated by
  a linear moving-least-squares fit over the kernel support, which unlike a
  Shepard average is not biased next to the surface and the bed)
  against rho0 g (H - y): RMS and max deviation (``line_rms``,
  ``line_max``; the compressibility alone gives 0.49 % at the bed);
* the pressure noise: the standard deviation over the fluid particles of
  p - p_h, against the Tait hydrostatic state (``noise``, the scheme's
  error) and against rho0 g (H - y) (``noise_lin``; the compressibility
  alone gives 0.147 %);
* the spurious velocity max |v| / sqrt(g H);
* the free-surface level (median over columns of dx of the highest
  particle, plus dx/2) against H;
* the number of fluid particles outside the tank (must be 0);
* the wall pressure: the first layer of wall particles below the surface
  against rho0 g (H - y), RMS and max (``wall_p_rms``, ``wall_p_max``).

It prints ONE summary line (``--json FILE`` writes it as JSON), saves the
time history as ``history.npz`` and draws ``hydrostatic.png``.

Expected cost on one core (2 shared cores): the default dx = 0.02 (2,250
fluid and 800 wall particles) to tf = 3 s is 12,400 steps (10^4 steps at
t = 2.4 s), about 50 s.

Run: ``python examples/hydrostatic_tank.py`` (``--dx 0.01``, ``--tf 10``,
``--diffusion molteni``...).
"""

from __future__ import annotations

import math
import time

import numpy as np

from psph.base.kernels import QuinticSpline
from psph.base.read_only import reads_only
from psph.base.reduce_array import parallel_reduce_array
from psph.base.utils import get_particle_array_wcsph
from psph.solver.application import KERNELS, OptionError
from psph.solver.scene import Scene
from psph.solver.solver import Solver
from psph.sph.basic_equations import ContinuityEquation, XSPHCorrection
from psph.sph.equation import Group
from psph.sph.integrator import PECIntegrator
from psph.sph.integrator_step import WCSPHBoundaryStep, WCSPHStep
from psph.sph.scheme import ADAMI_REPULSION_PROPERTIES, ADAMI_WALL_PROPERTIES, WCSPHScheme
from psph.sph.wc.basic import MomentumEquation, TaitEOS
from psph.sph.wc.density_diffusion import DensityDiffusion, DensityDiffusionFourtakas
from psph.tools.geometry import box_wall_normals

START = time.perf_counter()

G = 9.81
RHO0 = 1000.0
GAMMA = 7.0
WIDTH = 1.0
DEPTH = 0.9    # H
HEIGHT = 1.0   # height of the side walls
T_CHECK = 2.0  # the time of the first check (PySPH's example runs to t = 2)
DIFFUSIONS = ("fourtakas", "fourtakas-local", "molteni", "none")
WALLS = ("dynamic", "adami")


def mls_sums(x: np.ndarray, y: np.ndarray, values: np.ndarray, xp: np.ndarray,
             yp: np.ndarray, h: float) -> np.ndarray:
    """The weighted sums of a linear moving-least-squares fit at probe points.

    Weights: the Wendland quintic shape (1 - q/2)^4 (2q + 1), q = r/h < 2.
    Returns an array (probes, 9) of sums of w, w dx, w dy, w dx^2, w dx dy,
    w dy^2, w v, w v dx, w v dy (dx, dy from the probe to the particle), to
    be added over MPI ranks and passed to :func:`mls_solve`.
    """
    dxp = x[None, :] - xp[:, None]
    dyp = y[None, :] - yp[:, None]
    q = np.sqrt(dxp * dxp + dyp * dyp) / h
    w = np.where(q < 2.0, (1.0 - 0.5 * q) ** 4 * (2.0 * q + 1.0), 0.0)
    wv = w * values[None, :]
    return np.stack([w.sum(1), (w * dxp).sum(1), (w * dyp).sum(1), (w * dxp * dxp).sum(1),
                     (w * dxp * dyp).sum(1), (w * dyp * dyp).sum(1), wv.sum(1),
                     (wv * dxp).sum(1), (wv * dyp).sum(1)], axis=1)


def mls_solve(sums: np.ndarray) -> np.ndarray:
    """The value at each probe of the weighted least-squares plane
    v ~ a + b . (x - x_probe) (exact for linear fields, also next to the
    free surface and the bed, where a Shepard average is biased)."""
    s0, sx, sy, sxx, sxy, syy, v0, vx, vy = sums.T
    mat = np.stack([np.stack([s0, sx, sy], -1), np.stack([sx, sxx, sxy], -1),
                    np.stack([sy, sxy, syy], -1)], -2)
    rhs = np.stack([v0, vx, vy], -1)
    ok = s0 > 0
    out = np.full(len(s0), np.nan)
    out[ok] = np.linalg.solve(mat[ok], rhs[ok][..., None])[:, 0, 0]
    return out


def wall_pressure_error(x: np.ndarray, y: np.ndarray, p: np.ndarray, width: float,
                        depth: float, dx: float) -> np.ndarray:
    """p - rho0 g (H - y) of the first layer of wall particles (within one
    spacing of the tank's faces) below the surface, in units of rho0 g H."""
    gap = np.maximum(np.maximum(-x, x - width), -y)
    first = (gap < dx) & (y < depth - dx)
    return (p[first] - RHO0 * G * (depth - y[first])) / (RHO0 * G * depth)


class HydrostaticTank(Scene):
    """A still tank of water (WCSPH, dynamic walls): pressure noise and leaks."""

    #: what post-processing writes (a new run sets an earlier run's aside)
    products = ("history.npz", "hydrostatic.png")

    def add_user_options(self, group):
        super().add_user_options(group)  # --json, --no-plot
        group.add_argument("--dx", type=float, default=0.02, help="particle spacing")
        group.add_argument("--hdx", type=float, default=1.2, help="h / dx")
        group.add_argument("--alpha", type=float, default=0.25,
                           help="artificial viscosity coefficient")
        group.add_argument("--eps", type=float, default=0.5, help="XSPH coefficient")
        group.add_argument("--diffusion", choices=DIFFUSIONS, default="fourtakas",
                           help="density diffusion term")
        group.add_argument("--delta", type=float, default=0.1,
                           help="density diffusion coefficient")
        group.add_argument("--no-wall-diffusion", action="store_true",
                           help="leave the wall particles out of the density diffusion")
        group.add_argument("--layers", type=int, default=None,
                           help="rows of wall particles (default ceil(2 hdx) + 1)")
        group.add_argument("--wall", choices=WALLS, default="dynamic",
                           help="wall boundary: dynamic particles (Crespo et al. 2007) or "
                                "the generalised wall of Adami, Hu & Adams (2012)")

    def consume_user_options(self):
        o = self.options
        if not 0 < o.dx <= 0.1:
            raise OptionError(f"--dx must be in (0, 0.1], got {o.dx}")
        if not 0.8 <= o.hdx <= 3.0:
            raise OptionError(f"--hdx must be in [0.8, 3], got {o.hdx}")
        if o.alpha < 0 or o.eps < 0 or o.delta < 0:
            raise OptionError("--alpha, --eps and --delta must be non-negative, got "
                             f"{o.alpha}, {o.eps}, {o.delta}")
        self.kernel = (KERNELS[o.kernel] if o.kernel else QuinticSpline)(dim=2)
        support = self.kernel.radius_scale * o.hdx  # in units of dx
        self.layers = math.ceil(support) + 1 if o.layers is None else o.layers
        if self.layers < 1:
            raise OptionError(f"--layers must be at least 1, got {o.layers}")
        # A spacing that fits the tank width exactly.
        self.nx = max(4, round(WIDTH / o.dx))
        self.dx = WIDTH / self.nx
        self.ny = round(DEPTH / self.dx)
        self.depth = self.ny * self.dx  # H (0.9 for the usual spacings)
        self.h = o.hdx * self.dx
        self.c0 = 10.0 * math.sqrt(G * self.depth)
        self.B = RHO0 * self.c0 ** 2 / GAMMA
        self.p_bed = RHO0 * G * self.depth
        self.checks: dict[str, dict] = {}
        self.run_wall = float("nan")

    # -- the scene ---------------------------------------------------------------------
    def hydrostatic_pressure(self, y: np.ndarray) -> np.ndarray:
        """rho0 g (H - y), the incompressible hydrostatic pressure (zero above H)."""
        return RHO0 * G * np.clip(self.depth - y, 0.0, None)

    def tait_hydrostatic_pressure(self, y: np.ndarray) -> np.ndarray:
        """The hydrostatic pressure of the Tait fluid, dp/dy = -rho(p) g with
        p(H) = 0 (zero above H):

            p = B [(1 + (gamma - 1)/gamma rho0 g (H - y) / B)^(gamma/(gamma - 1)) - 1].

        It exceeds rho0 g (H - y) by the weight of the compression, about
        g H / (2 c0^2) = 0.49 % of rho0 g H at the bed for c0 = 10 sqrt(gH).
        """
        k = (GAMMA - 1.0) / GAMMA
        return self.B * ((1.0 + k * self.hydrostatic_pressure(y) / self.B) ** (1.0 / k) - 1.0)

    def density_of(self, p: np.ndarray) -> np.ndarray:
        """The Tait density of pressure p."""
        return RHO0 * (1.0 + p / self.B) ** (1.0 / GAMMA)

    def pressure_of(self, rho: np.ndarray) -> np.ndarray:
        """The Tait pressure of density rho."""
        return self.B * ((rho / RHO0) ** GAMMA - 1.0)

    def create_particles_share(self, share):
        # Each rank makes only its share of the lattices (see docs/tutorial.md).
        dx = self.dx
        i, j = share.grid(np.arange(self.nx), np.arange(self.ny))
        xf = (i + 0.5) * dx
        yf = (j + 0.5) * dx
        # The discrete equilibrium: the Tait hydrostatic state with volumes
        # m / rho = dx^2 equal to the lattice's.
        rhof = self.density_of(self.tait_hydrostatic_pressure(yf))
        fluid = get_particle_array_wcsph(name="fluid", x=xf, y=yf, h=self.h, m=rhof * dx * dx,
                                         rho=rhof)

        nwy = round(HEIGHT / dx)
        nl = self.layers
        ii, jj = share.grid(np.arange(-nl, self.nx + nl), np.arange(-nl, nwy))
        solid = (ii < 0) | (ii >= self.nx) | (jj < 0)
        xb = (ii[solid] + 0.5) * dx
        yb = (jj[solid] + 0.5) * dx
        rhob = self.density_of(self.tait_hydrostatic_pressure(yb))
        boundary = get_particle_array_wcsph(name="boundary", x=xb, y=yb, h=self.h,
                                            m=rhob * dx * dx, rho=rhob)
        for pa in (fluid, boundary):
            pa.cs[:] = self.c0
            pa.p[:] = self.pressure_of(pa.rho)
            pa.add_output_arrays(["p"])
        if self.options.wall == "adami":
            # the scheme's wall (and the fluid's safety-net) properties
            for prop in ADAMI_WALL_PROPERTIES:
                boundary.add_property(prop)
            boundary.add_property("normal", stride=3)
            boundary.normal[:] = box_wall_normals(xb, yb, WIDTH).ravel()
            for spec in ADAMI_REPULSION_PROPERTIES:
                if isinstance(spec, str):
                    fluid.add_property(spec)
                else:
                    fluid.add_property(spec["name"], stride=spec["stride"])
            for prop in ("arho", "rho0"):  # nothing integrates the walls
                boundary.remove_property(prop)
        return [fluid, boundary]

    def create_solver(self):
        # Adami walls need no stepper: their pressure and density are set from
        # the fluid at every evaluation.
        steppers = {"fluid": WCSPHStep()}
        if self.options.wall == "dynamic":
            steppers["boundary"] = WCSPHBoundaryStep()
        integrator = PECIntegrator(**steppers)
        dt = 0.125 * self.h / self.c0
        margin = 1.0
        return Solver(dim=2, integrator=integrator, kernel=self.kernel, dt=dt,
                      tf=3.0, adaptive_timestep=True, cfl=0.3, pfreq=2000,
                      output_at_times=[0.5, 1.0, T_CHECK],
                      bounds=(-margin, WIDTH + margin, -margin, HEIGHT + margin),
                      bounded_arrays=["fluid"])

    def create_equations(self):
        o = self.options
        if o.wall == "adami":
            return self.adami_equations()
        groups = [Group(equations=[TaitEOS(dest=name, sources=None, rho0=RHO0, c0=self.c0,
                                           gamma=GAMMA) for name in ("fluid", "boundary")],
                        real=False)]
        rates = [ContinuityEquation(dest="fluid", sources=["fluid", "boundary"])]
        diffusion = self.diffusion_equation()
        if diffusion is not None:
            rates.append(diffusion)
        rates += [
            ContinuityEquation(dest="boundary", sources=["fluid"]),
            MomentumEquation(dest="fluid", sources=["fluid", "boundary"], alpha=o.alpha,
                             beta=0.0, gy=-G, c0=self.c0),
            XSPHCorrection(dest="fluid", sources=["fluid"], eps=o.eps),
        ]
        return groups + [Group(equations=rates)]

    def diffusion_equation(self):
        """The fluid's density diffusion of ``--diffusion`` (None for none or
        ``--delta 0``), the walls among its sources unless
        ``--no-wall-diffusion``."""
        o = self.options
        sources = ["fluid"] if o.no_wall_diffusion else ["fluid", "boundary"]
        if o.delta <= 0 or o.diffusion == "none":
            return None
        if o.diffusion == "molteni":
            return DensityDiffusion(dest="fluid", sources=sources, c0=self.c0, delta=o.delta)
        return DensityDiffusionFourtakas(
            dest="fluid", sources=sources, c0=self.c0, rho0=RHO0, delta=o.delta, gamma=GAMMA,
            gy=-G, local_reference=o.diffusion == "fourtakas-local")

    def adami_equations(self):
        """The generalised walls of ``WCSPHScheme(wall="adami")`` (free-slip
        ghost velocities, walls that may pull, the scheme's safety net), with
        this tank's density diffusion in place of the scheme's (Molteni's)
        and its XSPH coefficient."""
        o = self.options
        scheme = WCSPHScheme(["fluid"], ["boundary"], dim=2, rho0=RHO0, c0=self.c0, h0=None,
                             hdx=None, gamma=GAMMA, gy=-G, alpha=o.alpha, beta=0.0, delta=o.delta,
                             wall="adami", wall_slip="free", clamp_wall_pressure=False)
        groups = scheme.get_equations()
        rates = []
        for eq in groups[-1].equations:
            if isinstance(eq, DensityDiffusion):
                eq = self.diffusion_equation()
            elif isinstance(eq, XSPHCorrection):
                eq = XSPHCorrection(dest="fluid", sources=["fluid"], eps=o.eps)
            if eq is not None:
                rates.append(eq)
        groups[-1].equations = rates
        return groups

    # -- diagnostics (collective: every rank calls them) ---------------------------------
    def _fluid(self) -> tuple[np.ndarray, ...]:
        fluid = self.particles[0]
        n = fluid.num_real_particles
        return (fluid.x[:n], fluid.y[:n], fluid.u[:n], fluid.v[:n],
                self.pressure_of(fluid.rho[:n]))

    def _wall_pressure(self) -> tuple[float, float]:
        """RMS and max of the first wall layer's p - rho0 g (H - y), in % of
        rho0 g H (the wall's p: from its density for dynamic walls, the
        extrapolated one for Adami walls)."""
        wall = self.particles[1]
        n = wall.num_real_particles
        p = self.pressure_of(wall.rho[:n]) if self.options.wall == "dynamic" else wall.p[:n]
        err = wall_pressure_error(wall.x[:n], wall.y[:n], p, WIDTH, self.depth, self.dx)
        s = parallel_reduce_array(np.array([float(err.size), float(np.sum(err * err))]), "sum")
        emax = parallel_reduce_array(float(np.max(np.abs(err))) if err.size else 0.0, "max")
        return 100.0 * math.sqrt(float(s[1]) / max(float(s[0]), 1.0)), 100.0 * float(emax)

    def _quick_figures(self) -> tuple[float, float, float, float, float]:
        """Pressure noise (std of p - p_h over the fluid particles) against the
        Tait hydrostatic state and against rho0 g (H - y), the mean of the
        latter (all in % of rho0 g H), max |v| / sqrt(g H) and the number of
        fluid particles outside the tank."""
        x, y, u, v, p = self._fluid()
        dev = p - self.tait_hydrostatic_pressure(y)
        dev_lin = p - self.hydrostatic_pressure(y)
        outside = np.count_nonzero((x < 0.0) | (x > WIDTH) | (y < 0.0))
        sums = parallel_reduce_array(np.array([
            float(x.size), np.sum(dev), np.sum(dev * dev), np.sum(dev_lin),
            np.sum(dev_lin * dev_lin), float(outside)]), "sum")
        n, s1, s2, l1, l2, out = (float(s) for s in sums)
        vmax = parallel_reduce_array(float(np.sqrt(np.max(u * u + v * v))) if x.size else 0.0,
                                     "max")
        n = max(n, 1.0)

        def std(a1: float, a2: float) -> float:
            return 100.0 * math.sqrt(max(a2 / n - (a1 / n) ** 2, 0.0)) / self.p_bed

        return (std(s1, s2), std(l1, l2), 100.0 * l1 / n / self.p_bed,
                float(vmax) / math.sqrt(G * self.depth), out)

    def _figures(self) -> dict:
        """All the figures of the current state."""
        noise, noise_lin, offset, vrel, outside = self._quick_figures()
        x, y, u, v, p = self._fluid()
        # Pressure along the vertical centre line (linear MLS interpolation).
        yp = (np.arange(40) + 0.5) * self.depth / 40
        xp = np.full_like(yp, 0.5 * WIDTH)
        sums = parallel_reduce_array(mls_sums(x, y, p, xp, yp, self.h), "sum")
        p_line = mls_solve(np.asarray(sums))
        line_dev = (p_line - self.hydrostatic_pressure(yp)) / self.p_bed
        line_dev_tait = (p_line - self.tait_hydrostatic_pressure(yp)) / self.p_bed
        # Free-surface level: the median over columns of the highest particle.
        col = np.clip(np.floor(x / self.dx).astype(int), 0, self.nx - 1)
        top = np.full(self.nx, -np.inf)
        np.maximum.at(top, col, y)
        top = parallel_reduce_array(top, "max")
        level = float(np.median(top[np.isfinite(top)])) + 0.5 * self.dx
        wall_rms, wall_max = self._wall_pressure()
        return {
            "wall_p_rms_pct": wall_rms, "wall_p_max_pct": wall_max,
            "t": float(self.solver.t), "iteration": int(self.solver.iteration),
            "p_noise_pct": noise, "p_noise_lin_pct": noise_lin, "p_offset_pct": offset,
            "line_rms_pct": float(100.0 * np.sqrt(np.nanmean(line_dev ** 2))),
            "line_max_pct": float(100.0 * np.nanmax(np.abs(line_dev))),
            "line_rms_tait_pct": float(100.0 * np.sqrt(np.nanmean(line_dev_tait ** 2))),
            "line_max_tait_pct": float(100.0 * np.nanmax(np.abs(line_dev_tait))),
            "vmax_rel": vrel, "level": level,
            "level_err_pct": 100.0 * (level - self.depth) / self.depth,
            "outside": int(outside),
            "profile": {"y": yp.tolist(), "p": p_line.tolist()},
        }

    @reads_only
    def record(self, solver):
        noise, noise_lin, offset, vrel, outside = self._quick_figures()
        self.history.append((solver.t, noise, noise_lin, offset, vrel, outside))
        if abs(solver.t - T_CHECK) < 1e-9 * T_CHECK and "t2" not in self.checks:
            self.checks["t2"] = self._figures()

    def run(self, argv=None):
        self.checks = {}
        super().run(argv)

    def summary(self) -> dict:
        """The run's figures (the summary line, as a dict). Collective."""
        o = self.options
        s = self.solver
        final = self._figures()
        counts = {pa.name: int(parallel_reduce_array(pa.num_real_particles, "sum"))
                  for pa in self.particles}
        return {
            "scene": "hydrostatic_tank", "dx": self.dx, "hdx": o.hdx, "H": self.depth,
            "c0": self.c0, "alpha": o.alpha, "eps": o.eps, "diffusion": o.diffusion,
            "delta": o.delta, "layers": self.layers, "wall": o.wall,
            "kernel": type(s.kernel).__name__,
            "particles": sum(counts.values()), "fluid": counts["fluid"],
            "boundary": counts["boundary"], "t": float(s.t), "steps": int(s.iteration),
            "steps_part": self.part_steps(int(s.iteration)),
            "t2": {k: v for k, v in self.checks.get("t2", {}).items() if k != "profile"},
            "final": {k: v for k, v in final.items() if k != "profile"},
            "max_outside": int(self.history.maximum(5)) if self.history else 0,
            "wall_time": round(self.run_wall, 3),
            "total_time": round(time.perf_counter() - START, 3),
            "ms_per_step": 1e3 * s.timing["steps"] / max(s.timing["nsteps"], 1),
            "compiled": bool(s.timing.get("compiled", 0.0)),
            "nprocs": self.comm.size,
            "_profiles": {"t2": self.checks.get("t2", {}).get("profile"),
                          "final": final["profile"]},
        }

    def post_process(self, info_fname):
        if self.solver is None:
            self.post_process_unsupported("its report comes from the run's history, "
                                          "kept in memory")
        if not self.history:
            return
        info = self.summary()
        profiles = info.pop("_profiles")
        self.result = info
        if self.rank != 0:
            return
        f, c = info["final"], info["t2"]
        at2 = (f"t=2: noise={c['p_noise_pct']:.3f}% noise_lin={c['p_noise_lin_pct']:.3f}% "
               f"line_rms={c['line_rms_pct']:.3f}% vmax={c['vmax_rel']:.2e} | " if c else "")
        line = (f"hydrostatic_tank dx={info['dx']:g} particles={info['particles']} "
                f"(fluid {info['fluid']}) {info['kernel']} hdx={info['hdx']:g} "
                f"alpha={info['alpha']:g} diffusion={info['diffusion']}({info['delta']:g}) "
                f"layers={info['layers']} wall={info['wall']}: {at2}t={f['t']:.4g}: "
                f"noise={f['p_noise_pct']:.3f}% noise_lin={f['p_noise_lin_pct']:.3f}% "
                f"offset={f['p_offset_pct']:+.3f}% "
                f"line_rms={f['line_rms_pct']:.3f}% line_max={f['line_max_pct']:.3f}% "
                f"wall_p_rms={f['wall_p_rms_pct']:.3f}% wall_p_max={f['wall_p_max_pct']:.3f}% "
                f"(of rho0 g H) vmax={f['vmax_rel']:.2e} sqrt(gH) "
                f"level={f['level']:.4f} ({f['level_err_pct']:+.2f}%) "
                f"outside={info['max_outside']} wall={info['wall_time']:.2f}s{self.wall_note()} "
                f"total={info['total_time']:.2f}s {self.steps_note(info['steps'])}")
        self.report(info, line)
        hist = np.array(self.history)
        np.savez(self.product_path("history.npz"), t=hist[:, 0],
                 p_noise_pct=hist[:, 1], p_noise_lin_pct=hist[:, 2], p_offset_pct=hist[:, 3],
                 vmax_rel=hist[:, 4], outside=hist[:, 5])
        if not self.options.no_plot:
            self._plot(hist, profiles)

    def _plot(self, hist, profiles):
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
        # Deviations from rho0 g (H - y): the Tait hydrostatic state, psph's line.
        yy = np.linspace(0, self.depth, 100)
        ax.plot(100 * (self.tait_hydrostatic_pressure(yy) - self.hydrostatic_pressure(yy))
                / self.p_bed, yy / self.depth, "k-", label="Tait hydrostatic state")
        for key, style in (("t2", "o"), ("final", "x")):
            prof = profiles.get(key)
            if prof:
                yp = np.array(prof["y"])
                dev = (np.array(prof["p"]) - self.hydrostatic_pressure(yp)) / self.p_bed
                label = f"psph, x = 0.5, t = {T_CHECK:g}" if key == "t2" else \
                    f"psph, x = 0.5, t = {self.solver.t:.3g}"
                ax.plot(100 * dev, yp / self.depth, style, ms=4, label=label)
        ax.axvline(0.0, color="grey", lw=0.8)
        ax.set_xlabel(r"$(p - \rho_0 g (H - y)) / \rho_0 g H$ (%)")
        ax.set_ylabel("y / H")
        ax.legend()
        ax.grid(alpha=0.3)
        ax2.semilogy(hist[:, 0], np.maximum(hist[:, 1], 1e-6), label="pressure noise against "
                     "the Tait hydrostatic state")
        ax2.semilogy(hist[:, 0], np.maximum(hist[:, 2], 1e-6), label="pressure noise against "
                     r"$\rho_0 g (H - y)$")
        ax2.semilogy(hist[:, 0], np.maximum(100 * hist[:, 4], 1e-6),
                     label=r"100 max $|v| / \sqrt{gH}$")
        ax2.axhline(0.2, color="k", ls=":", lw=1, label="target 0.2 %")
        ax2.set_xlabel("t (s)")
        ax2.set_ylabel(r"% of $\rho_0 g H$")
        ax2.set_ylim(1e-3, None)
        ax2.set_title(f"dx = {self.dx:g}, {self.options.diffusion} diffusion")
        ax2.legend()
        ax2.grid(alpha=0.3, which="both")
        self.save_figure(fig, "hydrostatic.png")


if __name__ == "__main__":
    app = HydrostaticTank()
    app.run()
    app.post_process(app.info_filename)
