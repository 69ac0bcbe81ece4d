"""Taylor-Green vortex in a periodic unit square at Re = 100.

A lattice of counter-rotating vortices decays by viscosity alone:

    u = -U e^{bt} cos(2 pi x) sin(2 pi y),  v = U e^{bt} sin(2 pi x) cos(2 pi y),
    p = -rho0 U^2 e^{2bt} (cos(4 pi x) + cos(4 pi y)) / 4,   b = -8 pi^2 / Re,

an exact solution of the incompressible Navier-Stokes equations, so the
maximum velocity must decay as exp(-8 pi^2 t / Re) and the whole field is
known at every time. L = U = rho0 = 1, nu = U L / Re.

What it models: a viscous, incompressible, periodic flow with negative
pressures (where plain weakly compressible SPH clumps particles, the tensile
instability). Schemes (``--scheme``):

* ``edac`` (default): entropically damped artificial compressibility with
  the transport velocity (Ramachandran & Puri 2019): the pressure evolves by
  dp/dt = -rho c^2 div u + nu_e lap p (nu_e = alpha h c / 8, alpha = 0.5),
  from the exact initial pressure, and is advanced inside the evaluation
  (``EDACTVFIntegrator``); the pressure gradient subtracts the neighbours'
  average pressure; background pressure p_b = rho0 c0^2.
* ``tvf``: the transport-velocity formulation (Adami, Hu & Adams 2013):
  summation density, p = p0 (rho / rho0 - 1), background pressure p_b = p0.

Both use the quintic spline with h = dx, the laminar viscosity of Adami et
al. (Morris et al. 1997 with the inter-particle averaged viscosity, here with
a regularisation eps = 1e-4 h^2 rather than 0.01 h^2, which alone slowed the
decay by about 0.7 %), c0 = 10 U, and the kick-drift-kick integrator with the
fixed step dt = min(0.25 h / (c0 + U), 0.125 h^2 / nu) (the values of PySPH's
example).

The start: particles on a cell-centred nx x nx lattice, displaced at random
by up to 0.1 dx (``--perturb 0.2``); the velocity is the exact one at the
displaced positions, less its (tiny) mean. The unperturbed lattice is a bad
start (``--perturb 0``): its rows line up with the stagnation lines, where the
particles pile up (also with PySPH's schemes) and the error is ten times
larger. The perturbation keeps the symmetry of the vortex array (a rotation
by 90 degrees and a shift by (1/2, 1/2)); a perturbation that breaks it
(``--asymmetric-perturb``) seeds flows that the vortices do not have (a
uniform drift, the other modes of their wavenumber, slower decaying shear
modes), which roughly double the final L1 error.

What it leaves out: the artificial compressibility makes the flow slightly
compressible (Mach 0.1); no walls, no free surface, 2D only.

Expected cost on one core: nx = 50 (2,500 particles) to tf = 2 is 4,400 steps
of about 6.6 ms (30 s) with ``edac``, plus about 10 s to compile the first
time (see the summary line it prints).

Post-processing: the decay of max |v| against exp(-8 pi^2 t / Re) (the
decay rate fitted by least squares to log max |v| over all steps, against
8 pi^2 / Re; each output file keeps the history, so that after a restart the
fit is the whole run's, as without it), and at the final time the L1 velocity error as PySPH's
taylor_green computes it (mean over particles of | |v| - |v_exact| |, over
the mean of |v_exact|), also the mean of |v - v_exact| (vector difference)
over max |v_exact|. It prints ONE summary line, writes it as JSON with
``--json FILE``, saves the history as ``decay.npz`` and draws ``decay.png``
in the output directory.

Run: ``python examples/taylor_green.py`` (``--nx 100``, ``--scheme tvf``,
``--perturb 0``...).
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

from psph.base.kernels import QuinticSpline
from psph.base.nnps import DomainManager
from psph.base.read_only import reads_only
from psph.base.reduce_array import parallel_reduce_array
from psph.base.utils import get_particle_array
from psph.solver.application import OptionError
from psph.solver.history import History
from psph.solver.post import exact_sum
from psph.solver.scene import Scene
from psph.solver.solver import Solver
from psph.sph.equation import Group
from psph.sph.integrator import PECTransportIntegrator
from psph.sph.integrator_step import TransportVelocityStep
from psph.sph.wc.edac import (
    ComputeAveragePressure,
    EDACEquationTVF,
    EDACPressureUpdate,
    EDACTVFIntegrator,
    edac_nu,
)
from psph.sph.wc.edac import MomentumEquationPressureGradient as EDACPressureGradient
from psph.sph.wc.transport_velocity import (
    MomentumEquationArtificialStress,
    MomentumEquationPressureGradient,
    MomentumEquationViscosity,
    StateEquation,
    SummationDensity,
)

START = time.perf_counter()


def process_seconds() -> float:
    """Wall time since this process started (Linux /proc; else since import)."""
    try:
        with open("/proc/self/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        with open("/proc/uptime") as fh:
            uptime = float(fh.read().split()[0])
        return uptime - int(fields[19]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return time.perf_counter() - START

L = 1.0
U = 1.0
RHO0 = 1.0
SCHEMES = ("edac", "tvf")


def exact_solution(x: np.ndarray, y: np.ndarray, t: float, re: float,
                   u0: float = U, rho0: float = RHO0) -> tuple[np.ndarray, ...]:
    """The exact (u, v, p) of the Taylor-Green vortex at time t."""
    b = -8.0 * math.pi ** 2 / re
    e = math.exp(b * t)
    u = -u0 * e * np.cos(2 * np.pi * x) * np.sin(2 * np.pi * y)
    v = u0 * e * np.sin(2 * np.pi * x) * np.cos(2 * np.pi * y)
    p = -0.25 * rho0 * u0 ** 2 * e * e * (np.cos(4 * np.pi * x) + np.cos(4 * np.pi * y))
    return u, v, p


def velocity_errors(x, y, u, v, t, re):
    """L1 velocity errors at time t: PySPH's (magnitudes, over the mean exact
    speed) and the vector one over the maximum exact speed; and the relative
    error of max |v|. Over all MPI ranks (each passes its local particles)."""
    ue, ve, _ = exact_solution(x, y, t, re)
    vmag = np.hypot(u, v)
    vmag_e = np.hypot(ue, ve)
    sums = parallel_reduce_array(np.array([np.sum(np.abs(vmag - vmag_e)), np.sum(vmag_e),
                                           np.sum(np.hypot(u - ue, v - ve)), vmag.size],
                                          dtype=float), "sum")
    maxes = parallel_reduce_array(np.array([np.max(vmag_e, initial=0.0),
                                            np.max(vmag, initial=0.0)]), "max")
    l1 = float(sums[0] / sums[1])
    l1_vec = float(sums[2] / sums[3] / maxes[0])
    vmax_e = U * math.exp(-8.0 * math.pi ** 2 * t / re)
    linf_vmax = float(abs(maxes[1] - vmax_e) / vmax_e)
    return l1, l1_vec, linf_vmax


def _draws_at(rng: np.random.Generator, total: int, wanted: np.ndarray,
              chunk: int = 1 << 20) -> np.ndarray:
    """Values ``wanted`` (sorted flat indices) of ``rng.random(total)``, drawn
    in pieces of ``chunk`` so that the whole sequence is never held: the
    same numbers on every rank, whichever of them it keeps."""
    out = np.empty(wanted.size)
    for lo in range(0, total, chunk):
        piece = rng.random(min(chunk, total - lo))
        a, b = np.searchsorted(wanted, [lo, lo + piece.size])
        out[a:b] = piece[wanted[a:b] - lo]
    return out


def lattice_perturbation(nx: int, amplitude: float, seed: int, symmetric: bool = True,
                         indices: np.ndarray | None = None
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Random displacements, uniform in [-amplitude/2, amplitude/2) in x and y,
    of the particles of an nx x nx cell-centred lattice (particle i * nx + j at
    ((i + 1/2) dx, (j + 1/2) dx)); only those of the flat ``indices`` (a
    rank's share; default all), the same as in the whole lattice's.

    The numbers are ``rng.random((nx, nx, 2))`` of ``default_rng(seed)``. The
    vortex array is invariant under a rotation R by 90 degrees about the
    origin (a stagnation point) and a shift S by (L/2, L/2). With
    ``symmetric`` (and nx even) the displacement of each orbit of the group
    they generate is drawn for its first particle (lowest index) and carried
    to the others, rotated with their particle (the particle R^k S^s of the
    first gets the first's displacement rotated k times), so the particle
    distribution keeps the flow's symmetry and cannot seed the modes that
    break it: the other modes of the vortices' wavenumber and the slower
    decaying ones of wavenumber 2 pi (1, 0), which would otherwise grow
    relative to the flow. Particles of orbits that the group maps onto
    themselves (fewer than eight particles) are not displaced.
    """
    k = (np.arange(nx * nx, dtype=np.int64) if indices is None
         else np.asarray(indices, dtype=np.int64))
    rng = np.random.default_rng(seed)
    if not (symmetric and nx % 2 == 0):
        want = np.unique(np.concatenate([2 * k, 2 * k + 1]))
        got = _draws_at(rng, 2 * nx * nx, want)
        d = (got[np.searchsorted(want, 2 * k + np.arange(2)[:, None])] - 0.5) * amplitude
        return d[0], d[1]
    half = nx // 2
    a0, b0 = np.divmod(k, nx)
    images = np.empty((8, k.size), dtype=np.int64)  # R^r S^s p for (r, s)
    for s in (0, 1):
        a, b = (a0 + s * half) % nx, (b0 + s * half) % nx
        for r in range(4):
            images[2 * r + s] = a * nx + b
            a, b = nx - 1 - b, a
    first = images.argmin(axis=0)
    rep = images[first, np.arange(k.size)]
    orbit = np.sort(images, axis=0)
    fixed = np.any(orbit[1:] == orbit[:-1], axis=0)
    # p = R^(-r) S^s rep when rep = R^r S^s p: p's turn is -r (mod 4).
    turns = (-(first // 2)) % 4
    want = np.unique(np.concatenate([2 * rep, 2 * rep + 1]))
    got = _draws_at(rng, 2 * nx * nx, want)
    dx = (got[np.searchsorted(want, 2 * rep)] - 0.5) * amplitude
    dy = (got[np.searchsorted(want, 2 * rep + 1)] - 0.5) * amplitude
    for _ in range(3):  # rotate by 90 degrees where a turn is left: (dx, dy) -> (-dy, dx)
        turn = turns > 0
        dx, dy = np.where(turn, -dy, dx), np.where(turn, dx, dy)
        turns = turns - turn
    dx[fixed] = 0.0
    dy[fixed] = 0.0
    return dx, dy


#: the fluid's constant in each output file that holds the history of max |v|
HISTORY_CONSTANT = "vmax_history"


def fit_decay_rate(t: np.ndarray, vmax: np.ndarray) -> float:
    """The rate beta of the least-squares fit vmax ~ A exp(-beta t)."""
    t = np.asarray(t, dtype=float)
    ok = np.asarray(vmax) > 0
    if np.count_nonzero(ok) < 2 or np.ptp(t[ok]) == 0:
        return float("nan")
    slope, _ = np.polyfit(t[ok], np.log(np.asarray(vmax)[ok]), 1)
    return float(-slope)


class TaylorGreen(Scene):
    """Taylor-Green vortex (periodic, Re = 100) with EDAC or TVF."""

    #: what post-processing writes (a new run sets an earlier run's aside)
    products = ("decay.npz", "decay.png")

    def add_user_options(self, group):
        super().add_user_options(group)  # --json, --no-plot
        group.add_argument("--nx", type=int, default=50, help="particles along a side")
        group.add_argument("--re", type=float, default=100.0, help="Reynolds number")
        group.add_argument("--scheme", choices=SCHEMES, default="edac", help="SPH scheme")
        group.add_argument("--hdx", type=float, default=1.0, help="h / dx")
        group.add_argument("--c0-factor", type=float, default=10.0,
                           help="artificial speed of sound over U")
        group.add_argument("--pb-factor", type=float, default=1.0,
                           help="background pressure over rho0 c0^2")
        group.add_argument("--alpha-edac", type=float, default=0.5,
                           help="EDAC damping: nu_e = alpha h c0 / 8")
        group.add_argument("--pavg", choices=("dest", "none"), default="dest",
                           help="EDAC: subtract the neighbours' average pressure in the "
                           "pressure gradient (dest, the paper's) or not (none)")
        group.add_argument("--visc-eps", type=float, default=1e-4,
                           help="regularisation eps h^2 of the viscous term (eps)")
        group.add_argument("--perturb", type=float, default=0.2,
                           help="random displacement of the lattice (the width of its "
                           "range, as a fraction of dx)")
        group.add_argument("--seed", type=int, default=1, help="seed of --perturb")
        group.add_argument("--asymmetric-perturb", action="store_true",
                           help="perturb every particle independently (by default the "
                           "perturbation keeps the symmetry of the vortex array)")

    def consume_user_options(self):
        o = self.options
        if o.nx < 4:
            raise OptionError(f"--nx must be at least 4, got {o.nx}")
        if o.re <= 0:
            raise OptionError(f"--re must be positive, got {o.re}")
        if not 0.5 <= o.hdx <= 2.0:
            raise OptionError(f"--hdx must be in [0.5, 2], got {o.hdx}")
        if o.perturb < 0 or o.perturb >= 0.5:
            raise OptionError(f"--perturb must be in [0, 0.5), got {o.perturb}")
        self.nu = U * L / o.re
        self.dx = L / o.nx
        self.h = o.hdx * self.dx
        self.c0 = o.c0_factor * U
        self.p0 = RHO0 * self.c0 ** 2
        self.pb = o.pb_factor * self.p0
        self.decay_rate = 8.0 * math.pi ** 2 / o.re
        self.history = History()

    def setup(self, argv=None):
        super().setup(argv)
        if self.solver is not None:
            # Every output file keeps the history of max |v|, so that the
            # decay rate of a restarted run is fitted to the whole run.
            self.solver.state_hooks.append(self._history_state)

    def _history_state(self) -> dict:
        # (a constant no equation reads: the compiled passes need not know;
        # the same on every rank, as max |v| is reduced over them)
        self.particles[0].constants[HISTORY_CONSTANT] = self.history.state()
        return {}

    def initial_history(self) -> History:
        """After a restart, the history of the run before it, from the
        restart file (none in a file written before the files kept it: the
        fit is then the restarted part's, and the summary says so)."""
        saved = self.particles[0].constants.get(HISTORY_CONSTANT) \
            if self.options.restart else None
        return super().initial_history() if saved is None else History.from_state(saved)

    def create_domain(self):
        return DomainManager(xmin=0.0, xmax=L, ymin=0.0, ymax=L, periodic_in_x=True,
                             periodic_in_y=True)

    def create_particles_share(self, share):
        # Each rank makes its share of the lattice (see docs/tutorial.md).
        o = self.options
        dx = self.dx
        i, j = share.grid(np.arange(o.nx), np.arange(o.nx))
        x, y = (i + 0.5) * dx, (j + 0.5) * dx
        if o.perturb > 0:
            ddx, ddy = lattice_perturbation(o.nx, o.perturb * dx, o.seed,
                                            symmetric=not o.asymmetric_perturb,
                                            indices=i * o.nx + j)
            x = np.mod(x + ddx, L)
            y = np.mod(y + ddy, L)
        u, v, p = exact_solution(x, y, 0.0, o.re)
        # The exact field carries no momentum, but its samples at perturbed
        # positions do (a mean flow of order perturbation / sqrt(N)) and SPH
        # conserves it: left in, it would advect the vortices (never decaying).
        # The mean over every rank's share, summed exactly: the same on any
        # number of ranks.
        comm = self.comm if share.size > 1 else None
        n = o.nx * o.nx
        u -= exact_sum(u, comm) / n
        v -= exact_sum(v, comm) / n
        extra = ["V", "uhat", "vhat", "what", "auhat", "avhat", "awhat", "vmag2"]
        if o.scheme == "edac":
            extra += ["ap", "pavg", "nnbr"]
        fluid = get_particle_array(name="fluid", x=x, y=y, u=u, v=v, p=p, rho=RHO0,
                                   m=RHO0 * dx * dx, h=self.h, additional_props=extra)
        fluid.uhat[:] = u
        fluid.vhat[:] = v
        fluid.add_output_arrays(["p", "V", "uhat", "vhat"])
        return [fluid]

    def create_solver(self):
        cls = EDACTVFIntegrator if self.options.scheme == "edac" else PECTransportIntegrator
        dt = min(0.25 * self.h / (self.c0 + U), 0.125 * self.h ** 2 / self.nu)
        return Solver(dim=2, integrator=cls(fluid=TransportVelocityStep()),
                      kernel=QuinticSpline(dim=2), dt=dt, tf=2.0, pfreq=500,
                      adaptive_timestep=False)

    def create_equations(self):
        o = self.options
        density = Group([SummationDensity(dest="fluid", sources=["fluid"])])
        viscous = [MomentumEquationViscosity(dest="fluid", sources=["fluid"], nu=self.nu,
                                             eps=o.visc_eps),
                   MomentumEquationArtificialStress(dest="fluid", sources=["fluid"])]
        if o.scheme == "tvf":
            return [
                density,
                Group([StateEquation(dest="fluid", sources=None, p0=self.p0, rho0=RHO0,
                                     b=1.0)]),
                Group([MomentumEquationPressureGradient(dest="fluid", sources=["fluid"],
                                                        pb=self.pb)] + viscous),
            ]
        nu_e = edac_nu(o.alpha_edac, self.h, self.c0)
        return [
            Group([SummationDensity(dest="fluid", sources=["fluid"]),
                   ComputeAveragePressure(dest="fluid", sources=["fluid"])]),
            Group([EDACEquationTVF(dest="fluid", sources=["fluid"], cs=self.c0, nu=nu_e,
                                rho0=RHO0)]),
            Group([EDACPressureUpdate(dest="fluid", sources=None),
                   EDACPressureGradient(dest="fluid", sources=["fluid"], pb=self.pb,
                                        pavg=o.pavg)] + viscous),
        ]

    # -- diagnostics -------------------------------------------------------------------
    @reads_only
    def record(self, solver):
        fluid = self.particles[0]
        n = fluid.num_real_particles
        vmax = np.sqrt(np.max(fluid.u[:n] ** 2 + fluid.v[:n] ** 2, initial=0.0))
        self.history.append((solver.t, float(parallel_reduce_array(vmax, "max"))))

    def summary(self) -> dict:
        """The run's figures (the summary line, as a dict)."""
        o = self.options
        s = self.solver
        fluid = self.particles[0]
        n = fluid.num_real_particles
        hist = np.array(self.history)
        l1, l1_vec, linf = velocity_errors(fluid.x[:n], fluid.y[:n], fluid.u[:n],
                                           fluid.v[:n], s.t, o.re)
        rate = fit_decay_rate(hist[:, 0], hist[:, 1])
        # (the whole run's history, restarts included, unless a restart
        # file kept none: then the restarted part's, as the line says)
        fitted = [float(hist[0, 0]), float(hist[-1, 0])]
        return {
            "scene": "taylor_green", "nx": o.nx,
            "particles": int(parallel_reduce_array(n, "sum")), "scheme": o.scheme,
            "re": o.re, "hdx": o.hdx, "c0": self.c0, "pb": self.pb,
            "perturb": o.perturb, "symmetric_perturb": not o.asymmetric_perturb,
            "seed": o.seed, "alpha_edac": o.alpha_edac if o.scheme == "edac" else None,
            "pavg": o.pavg if o.scheme == "edac" else None, "visc_eps": o.visc_eps,
            "kernel": type(s.kernel).__name__, "dt": s.dt_user,
            "t": s.t, "steps": int(s.iteration),
            "steps_part": self.part_steps(int(s.iteration)),
            "l1": l1, "l1_vec_max": l1_vec, "linf_vmax": linf,
            "decay_rate": rate, "decay_rate_exact": self.decay_rate,
            "decay_rate_error_pct": 100.0 * (rate - self.decay_rate) / self.decay_rate,
            "decay_rate_fitted_over": fitted,
            "wall_time": round(self.run_wall, 3),
            "total_time": round(process_seconds(), 3),
            "cpu_time": round(time.process_time(), 3),
            "ms_per_step": 1e3 * s.timing["steps"] / max(s.timing["nsteps"], 1),
            "compiled": bool(s.timing.get("compiled", 0.0)),
        }

    def post_process(self, info_fname):
        if self.solver is None:
            self.post_process_unsupported("its report comes from the run's history, "
                                          "kept in memory")
        info = self.summary()  # on every rank: it reduces over them
        self.result = info
        if self.rank != 0:
            return
        sym = "" if info["symmetric_perturb"] or not info["perturb"] else " asymmetric"
        line = (f"taylor_green nx={info['nx']} scheme={info['scheme']} Re={info['re']:g} "
                f"kernel={info['kernel']} hdx={info['hdx']:g} c0={info['c0']:g} "
                f"pb={info['pb']:g} perturb={info['perturb']:g}{sym} seed={info['seed']} "
                f"dt={info['dt']:.4g} t={info['t']:.4g}: L1={info['l1']:.3e} "
                f"L1vec/max={info['l1_vec_max']:.3e} decay_rate={info['decay_rate']:.5f} "
                f"(exact {info['decay_rate_exact']:.5f}, error "
                f"{info['decay_rate_error_pct']:+.3f}%{self._fit_note(info)}) "
                f"run={info['wall_time']:.2f}s{self.wall_note()} "
                f"total={info['total_time']:.2f}s cpu={info['cpu_time']:.2f}s "
                f"particles={info['particles']} {self.steps_note(info['steps'])}")
        self.report(info, line)
        hist = np.array(self.history)
        np.savez(self.product_path("decay.npz"), t=hist[:, 0], vmax=hist[:, 1],
                 vmax_exact=U * np.exp(-self.decay_rate * hist[:, 0]))
        if not self.options.no_plot:
            self._plot(hist)

    def _fit_note(self, info: dict) -> str:
        """What the summary line says of the decay rate's fit when it does
        not start at the run's start (a restart from a file that kept no
        history)."""
        t0, t1 = info["decay_rate_fitted_over"]
        if t0 == 0.0:
            return ""
        return (f", fitted over t = {t0:.4g}-{t1:.4g} only: the restarted part, as its "
                "restart file keeps no history of the run before it")

    def _plot(self, hist):
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        t, vmax = hist[:, 0], hist[:, 1]
        fig, ax = plt.subplots(figsize=(6, 4.5))
        ax.semilogy(t, U * np.exp(-self.decay_rate * t), "k-", label="exact")
        ax.semilogy(t, vmax, "--", label=f"psph {self.options.scheme} (nx = "
                    f"{self.options.nx})")
        ax.set_xlabel("t")
        ax.set_ylabel(r"max $|\mathbf{v}|$")
        ax.set_title(f"Taylor-Green vortex, Re = {self.options.re:g}")
        ax.legend()
        ax.grid(alpha=0.3, which="both")
        self.save_figure(fig, "decay.png")


if __name__ == "__main__":
    app = TaylorGreen()
    app.run()
    app.post_process(app.info_filename)
