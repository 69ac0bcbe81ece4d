"""Evolution of a circular patch of fluid into an ellipse (Monaghan 1994).

A 2D drop of radius 1, free of any force, starts with the velocity field
u = -A0 x, v = A0 y (A0 = 100). The incompressible Euler equations keep the
flow linear, so the drop stays an ellipse whose semi-axes a (along x) and
b = 1/a (along y, area preserved) obey (Monaghan 1994, Sec. 5)

    da/dt = -a A,    dA/dt = A^2 (a^4 - 1) / (a^4 + 1),    a(0) = 1, A(0) = A0.

The reference is that ODE, integrated here with classic RK4 in NumPy on
20,000 steps (converged to 1e-13): b(tf = 0.0076) = 1.944517.

Weakly compressible SPH as in Monaghan's paper and PySPH's example: rho0 = 1,
Tait equation of state with c0 = 1400 and gamma = 7, the continuity equation,
the momentum equation with Monaghan's artificial viscosity, XSPH (eps = 0.5),
a density diffusion term (Molteni & Colagrossi 2009, ``--delta`` = 0.1), the
predictor-corrector (PEC) integrator with an adaptive step (cfl = 0.3).
Particles sit on a square lattice of spacing dx = 1/nx (those with r <= 1),
with m = rho0 dx^2 and h = hdx dx.

Choices (measured, nx = 25 unless said; see the issue's report):

* the Wendland quintic kernel with h = 2 dx. The flow stretches the lattice
  by 1.94 along y: with h = 1.3 dx the rows end 1.5 h apart, hardly coupled,
  and the error does not converge (+0.25 % at nx = 40, +0.44 % at nx = 60);
  with h = 2 dx it does (-0.59, -0.09, -0.01, +0.04 % at nx = 20, 40, 60,
  80 without diffusion), at about the neighbour count of PySPH's Gaussian
  with h = 1.3 dx and with 1.5 times larger steps;
* alpha = 0.02: the artificial viscosity nu = alpha h c0 / 8 slows the
  stretching; alpha = 0.1 gives -1.85 % (PySPH's example: -1.03 % with
  h = 1.3 dx);
* the pressure of the exact flow at t = 0, p = rho0 A0^2 (1 - r^2) / 2, put
  into the initial density through the equation of state
  (``--no-init-pressure`` starts at the rest density, as PySPH's example
  does: the drop then rings acoustically, with a pressure error of 120 % of
  the exact central pressure instead of 17 %);
* the density diffusion, which cuts the pressure error from 160 % to 17 %
  of the exact central pressure at 2 % of the cost;
* PEC with one evaluation per step (PySPH's EPEC, two evaluations, gives
  the same figures to 0.001 %).

Measuring the semi-axis: the primary figure is max |y| over the particles
(PySPH's figure is max y). The lattice puts particles on the circle at
(0, +-1), so at t = 0 this is exactly b(0) = 1 and no half-spacing offset is
needed; under the exact (affine) motion it stays exactly b(t). The second
figure is moment-based, b_m = sqrt(<y^2>(t) / <y^2>(0)) (mass-weighted mean
over particles), also exact under an affine motion but averaging over every
particle: it measures the bulk deformation, free of the tip particles' noise.
The pressure error is the RMS over particles of p - p_exact, in % of the
exact central pressure p_c (1,222 at tf), p from the density by the
equation of state.

What it models: an inviscid, weakly compressible liquid with a free surface.
What it leaves out: surface tension, viscosity, the third dimension; the
artificial compressibility (Mach number about 0.1) and viscosity are the
model's errors.

Expected cost on one core (2 shared cores): the default nx = 25 (1,961
particles) takes 451 steps, about 1 s, for -0.25 % (max |y|) and -0.17 %
(moments); nx = 40 (5,025 particles, 717 steps, about 4 s) gives -0.02 %
and -0.03 %. PySPH's example (nx = 40, Gaussian, EPEC, alpha = 0.1) takes
42 s for -1.03 %; the same settings take 13 s in psph for the same figure.

Post-processing prints ONE summary line (``--json FILE`` writes it as JSON),
saves the history of both estimates as ``semi_axis.npz`` and draws
``semi_axis.png`` (b and its error against t, and the final drop).

Run: ``python examples/elliptical_drop.py`` (``--nx 80``, ``--alpha 0.1``...).
"""

from __future__ import annotations

import math
import time

import numpy as np

from psph.base.kernels import WendlandQuintic
from psph.base.read_only import reads_only
from psph.base.reduce_array import parallel_reduce_array
from psph.base.utils import get_particle_array_wcsph
from psph.solver.application import OptionError
from psph.solver.history import History
from psph.solver.scene import Scene
from psph.solver.solver import Solver
from psph.sph.basic_equations import ContinuityEquation, XSPHCorrection
from psph.sph.equation import Group
from psph.sph.integrator import EPECIntegrator, PECIntegrator
from psph.sph.integrator_step import WCSPHStep
from psph.sph.wc.basic import MomentumEquation, TaitEOS
from psph.sph.wc.density_diffusion import DensityDiffusion

START = time.perf_counter()

RHO0 = 1.0
GAMMA = 7.0
A0 = 100.0
RADIUS = 1.0
TF = 0.0076
INTEGRATORS = {"pec": PECIntegrator, "epec": EPECIntegrator}


def exact_solution(t: np.ndarray | float, a0: float = 1.0, big_a0: float = A0,
                   nsteps: int = 20000) -> tuple[np.ndarray, np.ndarray]:
    """The exact drop's semi-axis a (along x; b = 1/a) and rate A at the times ``t``.

    The ODE da/dt = -a A, dA/dt = A^2 (a^4 - 1)/(a^4 + 1) is integrated with
    classic fourth-order Runge-Kutta on ``nsteps`` equal steps up to max(t);
    a and A are interpolated at ``t`` (cubic Hermite, with the exact
    derivatives).
    """
    times = np.atleast_1d(np.asarray(t, dtype=float))
    if np.any(times < 0):
        raise ValueError("exact_solution: times must be non-negative")
    tmax = float(times.max()) if times.size else 0.0

    def rhs(s: np.ndarray) -> np.ndarray:
        a, big_a = s[..., 0], s[..., 1]
        a4 = a ** 4
        return np.stack([-a * big_a, big_a * big_a * (a4 - 1.0) / (a4 + 1.0)], axis=-1)

    if tmax == 0:
        return np.full(times.shape, a0), np.full(times.shape, big_a0)
    n = max(1, int(nsteps))
    dt = tmax / n
    states = np.empty((n + 1, 2))
    states[0] = (a0, big_a0)
    s = states[0].copy()
    for k in range(n):
        k1 = rhs(s)
        k2 = rhs(s + 0.5 * dt * k1)
        k3 = rhs(s + 0.5 * dt * k2)
        k4 = rhs(s + dt * k3)
        s = s + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        states[k + 1] = s
    rates = rhs(states)
    k = np.clip(np.floor(times / dt).astype(int), 0, n - 1)
    tau = times / dt - k
    h00 = 2 * tau ** 3 - 3 * tau ** 2 + 1
    h10 = tau ** 3 - 2 * tau ** 2 + tau
    h01 = -2 * tau ** 3 + 3 * tau ** 2
    h11 = tau ** 3 - tau ** 2
    out = (h00[:, None] * states[k] + h10[:, None] * dt * rates[k]
           + h01[:, None] * states[k + 1] + h11[:, None] * dt * rates[k + 1])
    return out[:, 0], out[:, 1]


def exact_pressure(x: np.ndarray, y: np.ndarray, a: float, big_a: float) -> np.ndarray:
    """The exact pressure of the drop with semi-axes (a, 1/a) and rate A.

    With u = -A x, v = A y the Euler equations give -grad p / rho0 =
    ((A^2 - dA/dt) x, (A^2 + dA/dt) y), and p = 0 on the ellipse, so
    p = p_c (1 - x^2/a^2 - a^2 y^2) with p_c = rho0 (A^2 - dA/dt) a^2 / 2.
    """
    a4 = a ** 4
    dadt = big_a * big_a * (a4 - 1.0) / (a4 + 1.0)
    pc = 0.5 * RHO0 * (big_a * big_a - dadt) * a * a
    return pc * (1.0 - x * x / (a * a) - a * a * y * y)


class EllipticalDrop(Scene):
    """Elliptical drop (Monaghan 1994) with weakly compressible SPH."""

    #: what post-processing writes (a new run sets an earlier run's aside)
    products = ("semi_axis.npz", "semi_axis.png")

    def add_user_options(self, group):
        super().add_user_options(group)  # --json, --no-plot
        group.add_argument("--nx", type=int, default=25, help="particles per unit length "
                           "(dx = 1/nx)")
        group.add_argument("--hdx", type=float, default=2.0, help="h / dx")
        group.add_argument("--c0", type=float, default=1400.0, help="speed of sound")
        group.add_argument("--alpha", type=float, default=0.02,
                           help="artificial viscosity coefficient")
        group.add_argument("--eps", type=float, default=0.5, help="XSPH coefficient")
        group.add_argument("--delta", type=float, default=0.1,
                           help="density diffusion coefficient (0 disables)")
        group.add_argument("--integrator", choices=sorted(INTEGRATORS), default="pec",
                           help="time integrator")
        group.add_argument("--no-init-pressure", action="store_true",
                           help="start at the rest density (p = 0) instead of the exact "
                           "initial pressure")

    def consume_user_options(self):
        o = self.options
        if o.nx < 5:
            raise OptionError(f"--nx must be at least 5, got {o.nx}")
        if not 0.5 <= o.hdx <= 3.0:
            raise OptionError(f"--hdx must be in [0.5, 3], got {o.hdx}")
        if o.c0 <= 0:
            raise OptionError(f"--c0 must be positive, got {o.c0}")
        if o.alpha < 0 or o.eps < 0 or o.delta < 0:
            raise OptionError("--alpha, --eps and --delta must be non-negative, got "
                             f"{o.alpha}, {o.eps}, {o.delta}")
        self.dx = 1.0 / o.nx
        self.h = o.hdx * self.dx
        self.c0 = o.c0
        self.B = RHO0 * self.c0 ** 2 / GAMMA
        self.history = History()
        self.y2_ref = float("nan")
        self.run_wall = float("nan")

    def create_particles_share(self, share):
        dx = self.dx
        # A lattice through the origin, so that (0, +-1) and (+-1, 0) lie on the
        # circle: max |y| starts at exactly b(0) = 1. Each rank makes its share.
        k = np.arange(-self.options.nx - 1, self.options.nx + 2)
        x, y = (c * dx for c in share.grid(k, k))
        keep = x * x + y * y <= RADIUS ** 2 * (1.0 + 1e-12)
        x, y = x[keep], y[keep]
        rho = np.full(x.shape, RHO0)
        if not self.options.no_init_pressure:
            p0 = exact_pressure(x, y, 1.0, A0)
            rho = RHO0 * (1.0 + p0 / self.B) ** (1.0 / GAMMA)
        fluid = get_particle_array_wcsph(name="fluid", x=x, y=y, u=-A0 * x, v=A0 * y,
                                         rho=rho, m=RHO0 * dx * dx, h=self.h)
        fluid.cs[:] = self.c0
        fluid.add_output_arrays(["p"])
        return [fluid]

    def create_solver(self):
        o = self.options
        integrator = INTEGRATORS[o.integrator](fluid=WCSPHStep())
        # PySPH's first step: a quarter of h over the largest signal speed.
        dt = 0.25 * self.h / (self.c0 + A0 * math.sqrt(2.0))
        return Solver(dim=2, integrator=integrator, kernel=WendlandQuintic(dim=2), dt=dt,
                      tf=TF, adaptive_timestep=True, cfl=0.3, pfreq=1000,
                      output_at_times=[0.0008, 0.0038], bounds=(-3.0, 3.0, -3.0, 3.0))

    def create_equations(self):
        o = self.options
        rates = [
            ContinuityEquation(dest="fluid", sources=["fluid"]),
            MomentumEquation(dest="fluid", sources=["fluid"], alpha=o.alpha, beta=0.0,
                             c0=self.c0),
            XSPHCorrection(dest="fluid", sources=["fluid"], eps=o.eps),
        ]
        if o.delta > 0:
            rates.insert(1, DensityDiffusion(dest="fluid", sources=["fluid"],
                                             delta=o.delta, c0=self.c0))
        return [Group([TaitEOS(dest="fluid", sources=None, rho0=RHO0, c0=self.c0,
                               gamma=GAMMA)], real=False),
                Group(rates)]

    # -- diagnostics -------------------------------------------------------------------
    def _measure(self) -> tuple[float, float]:
        """max |y| and the mass-weighted <y^2> of the fluid (over all ranks)."""
        fluid = self.particles[0]
        n = fluid.num_real_particles
        y, m = fluid.y[:n], fluid.m[:n]
        ymax = float(np.max(np.abs(y))) if n else 0.0
        sums = parallel_reduce_array(np.array([np.sum(m * y * y), np.sum(m)]), "sum")
        return float(parallel_reduce_array(ymax, "max")), float(sums[0] / sums[1])

    @reads_only
    def record(self, solver):
        ymax, y2 = self._measure()
        if not self.history:
            self.y2_ref = y2
        self.history.append((solver.t, ymax, math.sqrt(y2 / self.y2_ref)))

    def summary(self) -> dict:
        """The run's figures (the summary line, as a dict)."""
        o = self.options
        s = self.solver
        hist = np.array(self.history)
        t, b_tip, b_mom = (float(v) for v in hist[-1])
        a, big_a = (float(v[0]) for v in exact_solution(t))
        b_exact = 1.0 / a
        # Pressure error against the exact field, from the final density
        # through the equation of state, in % of the exact central pressure.
        fluid = self.particles[0]
        n = fluid.num_real_particles
        p = self.B * ((fluid.rho[:n] / RHO0) ** GAMMA - 1.0)
        p_ex = exact_pressure(fluid.x[:n], fluid.y[:n], a, big_a)
        pc = float(exact_pressure(np.zeros(1), np.zeros(1), a, big_a)[0])
        sums = parallel_reduce_array(np.array([np.sum((p - p_ex) ** 2), float(n)]), "sum")
        n = int(sums[1])
        p_rms = 100.0 * math.sqrt(sums[0] / max(n, 1)) / pc
        return {
            "scene": "elliptical_drop", "nx": o.nx, "dx": self.dx, "particles": n,
            "hdx": o.hdx, "kernel": type(s.kernel).__name__, "integrator": o.integrator,
            "c0": self.c0, "alpha": o.alpha, "eps": o.eps, "delta": o.delta,
            "init_pressure": not o.no_init_pressure, "t": t, "steps": int(s.iteration),
            "steps_part": self.part_steps(int(s.iteration)),
            "b_exact": b_exact, "b_tip": b_tip, "b_moment": b_mom,
            "err_tip_pct": 100.0 * (b_tip - b_exact) / b_exact,
            "err_moment_pct": 100.0 * (b_mom - b_exact) / b_exact,
            "p_center_exact": pc, "p_rms_err_pct": p_rms,
            "wall_time": round(self.run_wall, 3),
            "total_time": round(time.perf_counter() - START, 3),
            "ms_per_step": 1e3 * s.timing["steps"] / max(s.timing["nsteps"], 1),
            "compiled": bool(s.timing.get("compiled", 0.0)),
            "nprocs": self.comm.size,
        }

    def post_process(self, info_fname):
        if self.solver is None:
            self.post_process_unsupported("its report comes from the run's history, "
                                          "kept in memory")
        if not self.history:
            return
        info = self.summary()  # collective (reductions): every rank calls it
        self.result = info
        final = self._gather_final() if not self.options.no_plot else None
        if self.rank != 0:
            return
        line = (f"elliptical_drop nx={info['nx']} particles={info['particles']} "
                f"{info['kernel']} hdx={info['hdx']:g} {info['integrator']} "
                f"c0={info['c0']:g} alpha={info['alpha']:g} eps={info['eps']:g} "
                f"delta={info['delta']:g} init_p={'on' if info['init_pressure'] else 'off'} "
                f"t={info['t']:.4g}: b_exact={info['b_exact']:.5f} "
                f"b_tip={info['b_tip']:.5f} ({info['err_tip_pct']:+.3f}%) "
                f"b_moment={info['b_moment']:.5f} ({info['err_moment_pct']:+.3f}%) "
                f"p_rms_err={info['p_rms_err_pct']:.1f}% of p_c "
                f"wall={info['wall_time']:.2f}s{self.wall_note()} total={info['total_time']:.2f}s "
                f"{self.steps_note(info['steps'])}")
        self.report(info, line)
        hist = np.array(self.history)
        b_exact = 1.0 / exact_solution(hist[:, 0])[0]
        np.savez(self.product_path("semi_axis.npz"), t=hist[:, 0],
                 b_tip=hist[:, 1], b_moment=hist[:, 2], b_exact=b_exact)
        if not self.options.no_plot:
            self._plot(hist, b_exact, final)

    def _gather_final(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """x, y and p of the fluid for the plot, on rank 0 (collective), None
        elsewhere: all particles up to 200,000, an even sample by gid of a
        larger drop (no rank gathers a whole large simulation)."""
        from psph.solver.post import sample_on_root

        fluid = self.particles[0]
        n = fluid.num_real_particles
        p = self.B * ((fluid.rho[:n] / RHO0) ** GAMMA - 1.0)
        got = sample_on_root(self.comm, {"x": fluid.x[:n], "y": fluid.y[:n], "p": p},
                             fluid.gid[:n], self.comm.allreduce(n, "sum"))
        return None if got is None else (got["x"], got["y"], got["p"])

    def _plot(self, hist, b_exact, final):
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        x, y, p = final
        fig, (ax, ax1, ax2) = plt.subplots(1, 3, figsize=(14, 4.5),
                                           gridspec_kw={"width_ratios": [3, 3, 2]})
        t = hist[:, 0]
        ax.plot(t, b_exact, "k-", label="exact (Monaghan 1994)")
        ax.plot(t, hist[:, 1], "--", label=r"psph max $|y|$")
        ax.plot(t, hist[:, 2], ":", label=r"psph $\sqrt{\langle y^2\rangle/"
                r"\langle y^2\rangle_0}$")
        ax.set_xlabel("t")
        ax.set_ylabel("semi-major axis b")
        ax.set_title(f"elliptical drop, nx = {self.options.nx}")
        ax.legend()
        ax.grid(alpha=0.3)
        ax1.plot(t, 100 * (hist[:, 1] - b_exact) / b_exact, "--", label=r"max $|y|$")
        ax1.plot(t, 100 * (hist[:, 2] - b_exact) / b_exact, ":", label="moments")
        ax1.axhspan(-0.5, 0.5, color="green", alpha=0.1, label="target 0.5 %")
        ax1.set_xlabel("t")
        ax1.set_ylabel("error of b (%)")
        ax1.legend()
        ax1.grid(alpha=0.3)
        a_end = 1.0 / b_exact[-1]
        th = np.linspace(0, 2 * np.pi, 400)
        ax2.plot(a_end * np.cos(th), b_exact[-1] * np.sin(th), "k-", lw=1, label="exact")
        sc = ax2.scatter(x, y, s=1.0, c=p, cmap="viridis")
        fig.colorbar(sc, ax=ax2, label="p")
        ax2.set_aspect("equal")
        ax2.set_title(f"t = {t[-1]:.4g}")
        ax2.legend(loc="upper right")
        self.save_figure(fig, "semi_axis.png")


if __name__ == "__main__":
    app = EllipticalDrop()
    app.run()
    app.post_process(app.info_filename)
