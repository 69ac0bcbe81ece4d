"""Two-dimensional dam break over a dry bed, against Koshizuka & Oka (1996).

A water column 1 m wide and 2 m high, at rest in a 4 m x 4 m tank, collapses
under gravity. Weakly compressible SPH: Tait equation of state with
c0 = 10 sqrt(2 g H) and gamma = 7, continuity for the density, Monaghan's
artificial viscosity (alpha = 0.1), XSPH, and a delta-SPH density diffusion
(delta = 0.1, Molteni & Colagrossi 2009) that keeps the pressure field smooth
after the surge hits the far wall. The walls (``--wall``, default
``adami``) are the generalised wall of Adami, Hu & Adams (2012): the wall
pressure is extrapolated from the fluid with the hydrostatic term and the
wall density follows from it; no-slip ghost velocities (``--slip no``, the
default; ``--slip free`` mirrors only the normal velocity) for the
artificial viscosity against the walls; the walls never pull (negative
wall pressures set to zero, ``--no-clamp`` lets them pull), and they take
part in the density diffusion. ``--wall dynamic`` uses dynamic boundary
particles (Crespo et al. 2007) instead: several layers of solid particles
whose density follows the continuity equation and the equation of state,
whose pressure never goes negative (the Hughes & Graham 2010 correction),
with PySPH's ``WCSPHScheme`` time step, which ``dam_break_scheme.py`` and
``scripts/dam_break_reference.c`` match bit for bit (their density, which
the step integrates, still drifts below rho0 as water leaves a wall: to
780 kg/m^3 by t = 2.5 s); ``--wall dynamic --clamp`` clamps that density
too, as the 3D scene does, but stopped this dam break at t = 2.16 s (a
fluid particle's density collapsing at the foot of the right wall,
docs/accuracy.md).
Adami walls are the default by measurement (docs/accuracy.md, dx = 0.03 to
t = 2.5 s): surge front RMS from Koshizuka & Oka 0.160 against 0.276 with
dynamic walls, no particle through a wall with either, the same fall of the
water at the left wall; free-slip Adami walls let the run-up jet climb the
right wall and overtop the tank before t = 1.6 s.
The predictor-corrector integrator with an adaptive time step runs to
t = 2.5 s.

What it models: an inviscid, weakly compressible liquid (no surface tension,
no air). What it leaves out: the air phase and the gate of the experiment.
The scene is 2D because the experiment is (nearly) 2D; the Wendland quintic
kernel with h = 1.3 dx is the cheapest that stays free of pairing at this
resolution. Expected cost: dx = 0.03 (about 2,200 fluid and 900 wall
particles) takes about 13,000 steps, well under a minute on one core.

Post-processing plots the surge front x/L against T = t sqrt(2 g / L) beside
the experiment (``examples/data/dam_break_koshizuka_oka_1996.csv``) and prints
the deviation at each experimental time. ``--post-process DIR`` does the
same from an earlier run's output files (the front is computed from them
alone, so the report is the run's own again); ``--json FILE`` and
``--no-plot`` on that command line apply to it.

Run: ``python examples/dam_break.py`` or ``mpiexec -n 2 python examples/dam_break.py``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from typing import Callable

import numpy as np

from psph.base.kernels import WendlandQuintic
from psph.base.utils import get_particle_array
from psph.solver.application import OptionError
from psph.solver.scene import Scene
from psph.solver.share import Share
from psph.solver.solver import Solver
from psph.sph.basic_equations import ContinuityEquation, XSPHCorrection
from psph.sph.equation import Group
from psph.sph.integrator import PECIntegrator
from psph.sph.integrator_step import WCSPHBoundaryStep, WCSPHClampedBoundaryStep, WCSPHStep
from psph.sph.scheme import WCSPHScheme
from psph.sph.wc.basic import MomentumEquation, TaitEOS, TaitEOSHGCorrection
from psph.sph.wc.density_diffusion import DensityDiffusion
from psph.sph.wc.shift import FickianShiftVelocity
from psph.tools.geometry import box_wall_normals

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, "data", "dam_break_koshizuka_oka_1996.csv")

G = 9.81
RHO0 = 1000.0
GAMMA = 7.0
COLUMN_WIDTH = 1.0   # L
COLUMN_HEIGHT = 2.0  # H
TANK_WIDTH = 4.0
TANK_HEIGHT = 4.0
WALLS = ("adami", "dynamic")


def load_experiment(path: str = DATA) -> tuple[np.ndarray, np.ndarray]:
    """Koshizuka & Oka's surge front: T = t sqrt(2g/L) and Z = x/L."""
    rows = [line.split(",") for line in open(path) if line.strip()
            and not line.startswith("#") and not line.startswith("source")]
    exp = np.array([(float(t), float(z)) for s, t, z in rows if s == "experiment"])
    return exp[:, 0], exp[:, 1]


def compare_with_experiment(ts: np.ndarray, fronts: np.ndarray
                            ) -> tuple[list[str], list[float], float]:
    """The front (interpolated in T) against Koshizuka & Oka at each of their
    times the files cover: a printable table, the deviations and their RMS.
    (A run restarted into a new directory has no files before its restart:
    the experiment's earlier times are left out, not compared with the
    first file's front.)"""
    t_exp, z_exp = load_experiment()
    lines = []
    devs = []
    for T, Z in zip(t_exp, z_exp):
        if T > ts[-1] + 1e-9 or T < ts[0] - 1e-9:
            continue
        z = float(np.interp(T, ts, fronts))
        devs.append(z - Z)
        lines.append(f"{T:6.3f}  {Z:7.3f}  {z:7.3f}  {z - Z:+8.3f}")
    rms = float(np.sqrt(np.mean(np.square(devs)))) if devs else float("nan")
    if devs:
        lines.insert(0, "   T      Z_exp    Z_psph   deviation")
        lines.append(f"surge front RMS deviation from Koshizuka & Oka: {rms:.3f} "
                     f"({len(devs)} experimental times)")
    else:
        lines.append(f"surge front: {no_experimental_time(ts)}")
    return lines, devs, rms


def no_experimental_time(ts: np.ndarray) -> str:
    """Why there is no deviation from the experiment to report: the outputs
    (times ``ts``) hold none of its times."""
    t_exp, _ = load_experiment()
    return (f"no deviation from Koshizuka & Oka: none of their times (T = {t_exp[0]:g} to "
            f"{t_exp[-1]:g}) lies within the outputs' T = {ts[0]:.3g} to {ts[-1]:.3g} (a run "
            "restarted into a new directory has only its own outputs; restart in the first "
            "part's directory to compare the whole run)")


def plot_front(path: str, ts: np.ndarray, fronts: np.ndarray, label: str,
               heights: np.ndarray | None = None) -> None:
    """Draw the surge front beside Koshizuka & Oka's (and, if given, the water
    height at the left wall) into ``path``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t_exp, z_exp = load_experiment()
    ncols = 1 if heights is None else 2
    fig, axes = plt.subplots(1, ncols, figsize=(5 * ncols, 4.5), squeeze=False)
    ax = axes[0][0]
    ax.plot(ts, fronts, "-", label=label)
    ax.plot(t_exp, z_exp, "o", label="Koshizuka & Oka (1996)")
    ax.set_xlabel(r"$T = t\sqrt{2g/L}$")
    ax.set_ylabel(r"surge front $x/L$")
    ax.set_xlim(0, 3.5)
    ax.set_ylim(0.8, 4.2)
    ax.legend()
    ax.grid(alpha=0.3)
    if heights is not None:
        ax2 = axes[0][1]
        ax2.plot(ts, heights, "-")
        ax2.set_xlabel(r"$T = t\sqrt{2g/L}$")
        ax2.set_ylabel(r"water height at the left wall $h/L$")
        ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    print(f"plot: {path}")


def outside_tank(fluid_x: np.ndarray, fluid_y: np.ndarray, dx: float,
                 width: float = TANK_WIDTH) -> int:
    """Fluid particles that went through a wall or the bed (the top is open).

    The walls are the wall particles: the first layer's centres lie half a
    spacing outside the tank's faces. A fluid particle beyond them has leaked;
    one between a face and the first layer is still in contact with the wall.
    """
    lo, hi = -0.5 * dx, width + 0.5 * dx
    return int(np.count_nonzero((fluid_x < lo) | (fluid_x > hi) | (fluid_y < lo)))


def front_series(files: list[str], comm, dx: float) -> dict:
    """The surge front and the water at the left wall in each output file,
    computed on all ranks of ``comm`` (collective), each reading only its
    share of each file (no rank holds the whole fluid).

    The front is the largest fluid x plus half a spacing (the edge of the
    last particle's volume, so that it starts at L); the height at the left
    wall is that of the highest fluid particle within two spacings of the
    wall, plus half a spacing (0 if there is none). Both are divided by L,
    and the time is ``T = t sqrt(2 g / L)``; all are sorted by time.
    Returns ``T``, ``front``, ``height``, ``outside`` (the most fluid
    particles outside the tank at any output, see :func:`outside_tank`),
    ``mass`` (the fluid mass of each file, summed exactly, so the same on
    any number of ranks), and ``t`` and ``iteration``, the last output's
    time and step.
    """
    from psph.solver.post import exact_sum, iter_output_shares

    ts, local, masses, steps = [], [], [], []
    for solver_data, fluid in iter_output_shares(files, "fluid", comm,
                                                 properties=["x", "y", "m"]):
        x, y = fluid.x, fluid.y
        steps.append((float(solver_data["t"]), int(solver_data["iteration"])))
        ts.append(solver_data["t"] * math.sqrt(2.0 * G / COLUMN_WIDTH))
        local.append((np.max(x, initial=-np.inf),
                      np.max(y[x < 2.0 * dx], initial=-np.inf),
                      outside_tank(x, y, dx)))
        masses.append(exact_sum(fluid.m, comm))
    highest = comm.allreduce(np.array([v[:2] for v in local], dtype=np.float64), "max")
    outside = comm.allreduce(np.array([v[2] for v in local], dtype=np.int64), "sum")
    order = np.argsort(ts)
    front = (highest[:, 0] + 0.5 * dx) / COLUMN_WIDTH
    height = np.where(np.isfinite(highest[:, 1]), highest[:, 1] + 0.5 * dx, 0.0) / COLUMN_WIDTH
    t_last, iteration = max(steps)
    return {"T": np.array(ts)[order], "front": front[order], "height": height[order],
            "outside": int(outside.max(initial=0)), "mass": np.array(masses)[order],
            "t": t_last, "iteration": iteration}


def front_run_files(app, info_fname: str, keep: tuple[str, ...]) -> tuple[list[str], dict]:
    """The output files whose surge front ``app`` (a 2D dam break) reports
    after a run, or with ``--post-process DIR`` an earlier run's, with that
    run's info (its command line parsed again, this command's ``keep``
    options winning: see ``Application.read_info``). The front is computed
    from the files alone, so the earlier run's report comes out the same.
    An empty list: nothing to report (a run without output)."""
    from psph.solver.utils import get_files

    info: dict = {}
    if app.solver is None:
        info = app.read_info(info_fname, keep=keep)
    elif app.solver.disable_output:
        return [], info
    elif os.path.isfile(info_fname):
        with open(info_fname) as fh:
            info = json.load(fh)
    files = app.comm.bcast(get_files(app.output_dir, app.fname) if app.rank == 0 else None,
                           root=0)
    if not files and app.solver is None:
        raise FileNotFoundError(f"{type(app).__name__} --post-process: no output files of "
                                f"{app.fname!r} in {app.output_dir!r}")
    return files, info


def tank_particles(dx: float, h: float, nx: int, ny: int, layers: int,
                   density: Callable[[np.ndarray], np.ndarray],
                   tank_width: float = TANK_WIDTH, tank_height: float = TANK_HEIGHT,
                   share: Share | None = None):
    """The scene's particles: the water column (``nx`` by ``ny`` on a lattice of
    spacing ``dx``, against the left wall) and ``layers`` rows of wall
    particles outside the tank ``[0, tank_width] x [0, tank_height]`` (left,
    right, bottom and the corners) up to its top. ``density(y)`` gives the
    column's density at rest; the walls beside the column take it too.
    Only ``share``'s part of each array is made (all of it by default).
    Returns ``(fluid, boundary)`` with x, y, h, rho and m set."""
    share = Share() if share is None else share
    i, j = share.grid(np.arange(nx), np.arange(ny))
    xf = (i + 0.5) * dx
    yf = (j + 0.5) * dx
    rhof = density(yf)
    fluid = get_particle_array(name="fluid", x=xf, y=yf, h=h, rho=rhof, m=rhof * dx * dx)
    # The left wall and the bed on the column's lattice; the right wall's
    # layers start half a spacing beyond x = tank_width even when dx does not
    # divide it (the bed's last gap is then shorter than dx). This rank's
    # share of the two lattices, taken one after the other.
    nbed = math.ceil(tank_width / dx - 0.5 - 1e-9)
    nwy = round(tank_height / dx)
    (ii, jj), (kk, jr) = share.grids((np.arange(-layers, nbed), np.arange(-layers, nwy)),
                                     (np.arange(layers), np.arange(-layers, nwy)))
    solid = (ii < 0) | (jj < 0)
    xb = np.concatenate([(ii[solid] + 0.5) * dx, tank_width + (kk + 0.5) * dx])
    yb = np.concatenate([(jj[solid] + 0.5) * dx, (jr + 0.5) * dx])
    rhob = np.where(xb < nx * dx + dx, density(yb), RHO0)
    boundary = get_particle_array(name="boundary", x=xb, y=yb, h=h, rho=rhob,
                                  m=rhob * dx * dx)
    return fluid, boundary


def hydrostatic_density(depth: np.ndarray, B: float) -> np.ndarray:
    """The density of water at rest ``depth`` below its surface by the Tait
    equation (rho0, gamma; B = rho0 c0^2 / gamma): that of the pressure
    rho0 g depth (rho0 above the surface)."""
    p = RHO0 * G * np.clip(depth, 0.0, None)
    return RHO0 * (1.0 + p / B) ** (1.0 / GAMMA)


def add_wcsph_properties(fluid, boundary, c0: float, wall: str = "dynamic",
                         tank_width: float | None = TANK_WIDTH) -> None:
    """Only the properties the WCSPH equations and steppers use (psph reports
    the rest): the sound speed (c0), the density rate and reference of both
    arrays, the fluid's integrator state and time-step terms; walls of
    Adami et al. (``wall="adami"``, tank ``[0, tank_width]``, or no wall
    normals with ``tank_width=None``) get theirs
    (:func:`add_adami_wall_properties`), dynamic walls lose the accelerations
    (they do not move). The pressure is an output of both."""
    for pa in (fluid, boundary):
        for prop in ("cs", "arho", "rho0"):
            pa.add_property(prop)
        pa.cs[:] = c0
    for prop in ("ax", "ay", "az", "x0", "y0", "z0", "u0", "v0", "w0", "dt_cfl",
                 "dt_force"):
        fluid.add_property(prop)
    if wall == "adami":
        add_adami_wall_properties(boundary, tank_width)
        # the walls' safety net (SolidWallRepulsion): the fluid's wall fraction
        fluid.add_property("wall_phi")
        fluid.add_property("wall_gradphi", stride=3)
    else:
        for prop in ("au", "av", "aw"):
            boundary.remove_property(prop)
    fluid.add_output_arrays(["p"])
    boundary.add_output_arrays(["p"])


def add_adami_wall_properties(boundary, width: float | None) -> None:
    """What the walls of Adami et al. (2012) need: an acceleration (zero),
    the Shepard sum, the fluid's and ghost velocities, and the wall normal
    of a tank ``[0, width] x [0, inf)`` (none with ``width=None``: no-slip
    walls do without); nothing integrates them."""
    for prop in ("wij", "uf", "vf", "wf", "ug", "vg", "wg"):
        boundary.add_property(prop)
    if width is not None:
        boundary.add_property("normal", stride=3)
        boundary.normal[:] = box_wall_normals(boundary.x, boundary.y, width).ravel()
    for prop in ("arho", "rho0"):
        boundary.remove_property(prop)


def wall_steppers(wall: str, clamp: bool = False) -> dict:
    """The steppers: the walls of Adami et al. have none (their state is set
    from the fluid at every evaluation). Dynamic walls integrate their
    density by continuity; with ``clamp`` (walls that never pull) it never
    falls below rho0 (:class:`~psph.sph.integrator_step.WCSPHClampedBoundaryStep`:
    the Hughes-Graham correction alone resets only the density the
    evaluation sees, and the deficit left by water moving off a wall
    accumulates); without it PySPH's ``WCSPHScheme`` step, which the
    scheme example and the C reference match bit for bit."""
    if wall == "adami":
        return {"fluid": WCSPHStep()}
    return {"fluid": WCSPHStep(),
            "boundary": WCSPHClampedBoundaryStep(RHO0) if clamp else WCSPHBoundaryStep()}


def dynamic_wcsph_equations(c0: float, alpha: float, delta: float, hg_correction: bool,
                            fluid: str = "fluid", wall: str = "boundary",
                            wall_diffusion: bool = False) -> list[Group]:
    """WCSPH with dynamic boundary particles (Crespo et al. 2007): the walls'
    density follows the continuity equation, their pressure the Tait
    equation (never negative with the Hughes-Graham correction); the
    momentum equation treats them as fluid that does not move. With
    ``wall_diffusion`` the walls are among the density diffusion's sources
    (off here, where the C reference and the scheme example match this dam
    break bit for bit; the Lobovsky scene needs it, docs/accuracy.md)."""
    eos = [TaitEOS(dest=fluid, sources=None, rho0=RHO0, c0=c0, gamma=GAMMA)]
    if hg_correction:
        # Walls never pull: a wall density below rho0 is reset to rho0
        # (Hughes & Graham 2010), so no fluid film sticks to the walls.
        eos.append(TaitEOSHGCorrection(dest=wall, sources=None, rho0=RHO0, c0=c0,
                                       gamma=GAMMA))
    else:
        eos.append(TaitEOS(dest=wall, sources=None, rho0=RHO0, c0=c0, gamma=GAMMA))
    rates = [
        ContinuityEquation(dest=fluid, sources=[fluid, wall]),
        ContinuityEquation(dest=wall, sources=[fluid]),
        MomentumEquation(dest=fluid, sources=[fluid, wall], alpha=alpha, beta=0.0, gy=-G,
                         c0=c0),
        XSPHCorrection(dest=fluid, sources=[fluid], eps=0.5),
    ]
    if delta > 0:
        rates.insert(1, DensityDiffusion(dest=fluid, sources=[fluid, wall] if wall_diffusion
                                         else [fluid], delta=delta, c0=c0))
    return [Group(equations=eos, real=False), Group(equations=rates)]


def adami_wcsph_equations(c0: float, alpha: float, delta: float,
                          fluid: str = "fluid", wall: str = "boundary",
                          slip: str = "free", shift_hdx: float = 0.0,
                          clamp: bool = False, wall_diffusion: bool = True,
                          gravity: tuple[float, float, float] = (0.0, -G, 0.0),
                          dim: int = 2, repulsion: bool = True) -> list[Group]:
    """WCSPH with the generalised walls of Adami, Hu & Adams (2012): the
    equations of ``WCSPHScheme(wall="adami")`` (:mod:`psph.sph.scheme`).

    The fluid's Tait pressure, then the walls' free-slip (``slip="free"``)
    or no-slip (``"no"``) ghost velocities; the wall pressure extrapolated
    from the fluid with the hydrostatic term, and the wall density from it
    by the Tait equation; with ``clamp`` the walls never pull (negative wall
    pressures set to zero); then the fluid's rates: continuity (walls
    included), density diffusion (walls included, with the density they
    take from the extrapolated pressure; ``wall_diffusion=False`` leaves
    them out, to show the leaks that causes), the momentum equation
    (viscosity and gravity among the fluid; the walls' pressure force),
    Monaghan's viscosity against the walls' ghost velocities, the safety
    net that pushes back a fluid particle past a wall's face
    (``SolidWallRepulsion``; ``repulsion=False`` leaves it out), XSPH; with
    ``shift_hdx`` > 0 (the scene's h/dx) Fickian particle shifting on top
    of XSPH (:class:`psph.sph.wc.shift.FickianShiftVelocity`, walls among
    the sources). ``gravity`` and ``dim``: the body force and the dimension
    (the 2D scenes' by default; the 3D dam break has gravity along z).
    """
    gx, gy, gz = gravity
    scheme = WCSPHScheme([fluid], [wall], dim=dim, rho0=RHO0, c0=c0, h0=None, hdx=None,
                         gamma=GAMMA, gx=gx, gy=gy, gz=gz, alpha=alpha, beta=0.0, delta=delta,
                         wall="adami", wall_slip=slip, clamp_wall_pressure=clamp,
                         wall_diffusion=wall_diffusion, wall_repulsion=repulsion)
    groups = scheme.get_equations()
    if shift_hdx > 0:
        groups[-1].equations.append(FickianShiftVelocity(dest=fluid, sources=[fluid, wall],
                                                         hdx=shift_hdx))
    return groups


def add_wall_options(group, wall: str = "adami", slip: str = "no", clamp: bool | None = True,
                     wall_diffusion: bool = False, slip_help: str | None = None,
                     clamp_help: str | None = None) -> None:
    """The wall options the dam-break scenes share, with each scene's defaults:
    ``--wall adami|dynamic``, ``--slip free|no`` (the Adami walls' ghost
    velocities), ``--clamp/--no-clamp`` (walls never pull: Adami walls'
    negative pressure set to zero; dynamic walls' integrated density never
    below rho0, :func:`wall_steppers`; ``clamp=None``: a default for each
    wall type, which the scene resolves with :func:`resolve_clamp`) and, with
    ``wall_diffusion``, ``--no-wall-diffusion`` (the walls left out of the
    density diffusion, to show the leak that causes). ``slip_help`` and
    ``clamp_help`` replace the help of ``--slip`` and ``--clamp``."""
    group.add_argument("--wall", choices=WALLS, default=wall,
                       help="wall boundary: the generalised wall of Adami, Hu & Adams (2012) "
                            "or dynamic boundary particles (Crespo et al. 2007)")
    group.add_argument("--slip", choices=("free", "no"), default=slip,
                       help=slip_help or "Adami walls: free-slip or no-slip ghost velocities "
                                         "for the artificial viscosity against the walls")
    default = ("on for Adami walls, off for dynamic walls" if clamp is None
               else "on" if clamp else "off")
    group.add_argument("--clamp", action=argparse.BooleanOptionalAction, default=clamp,
                       help=(clamp_help or "walls never pull: Adami walls' negative "
                             "pressure set to zero; dynamic walls' density never below "
                             "rho0, also the density the time step integrates (with "
                             "--no-clamp only the pressure, as PySPH's scheme)")
                       + f"; {default} by default")
    if wall_diffusion:
        group.add_argument("--no-wall-diffusion", dest="wall_diffusion",
                           action="store_false",
                           help="Adami walls: leave the walls out of the density diffusion "
                                "(fluid particles then creep through the bed)")


def resolve_clamp(options, adami: bool, dynamic: bool) -> None:
    """``--clamp`` left at ``None`` (:func:`add_wall_options` with
    ``clamp=None``): ``adami`` for Adami walls, ``dynamic`` for dynamic
    walls."""
    if options.clamp is None:
        options.clamp = adami if options.wall == "adami" else dynamic


class DamBreak2D(Scene):
    """2D dam break (Koshizuka & Oka 1996) with weakly compressible SPH."""

    #: what post-processing writes (a new run sets an earlier run's aside)
    products = ("surge_front.txt", "surge_front.npz", "surge_front.png")

    def add_user_options(self, group):
        super().add_user_options(group)  # --json, --no-plot
        group.add_argument("--dx", type=float, default=0.03, help="particle spacing")
        group.add_argument("--hdx", type=float, default=1.3, help="h / dx")
        group.add_argument("--alpha", type=float, default=0.1,
                           help="artificial viscosity coefficient")
        group.add_argument("--delta", type=float, default=0.1,
                           help="delta-SPH density diffusion coefficient (0 disables)")
        # walls never pull: Adami walls by default; dynamic walls only on
        # request (their clamped step stopped this dam break at t = 2.16 s,
        # docs/accuracy.md), so by default they keep PySPH's step
        add_wall_options(group, wall="adami", slip="no", clamp=None, wall_diffusion=True)
        group.add_argument("--no-hg-correction", dest="hg_correction", action="store_false",
                           help="dynamic walls: let wall particles have negative pressure "
                                "(they then hold a film of fluid on the walls)")

    def consume_user_options(self):
        o = self.options
        resolve_clamp(o, adami=True, dynamic=False)
        if o.dx <= 0 or o.dx > 0.25:
            raise OptionError(f"--dx must be in (0, 0.25], got {o.dx}")
        # The spacing that fits the column exactly (1/33 for dx = 0.03).
        self.nx = max(2, round(COLUMN_WIDTH / o.dx))
        self.dx = COLUMN_WIDTH / self.nx
        self.ny = round(COLUMN_HEIGHT / self.dx)
        self.h = o.hdx * self.dx
        self.c0 = 10.0 * math.sqrt(2.0 * G * COLUMN_HEIGHT)
        self.B = RHO0 * self.c0 ** 2 / GAMMA

    def hydrostatic_density(self, y: np.ndarray) -> np.ndarray:
        """Density that balances gravity in the column at rest (Tait EOS)."""
        return hydrostatic_density(COLUMN_HEIGHT - y, self.B)

    def create_particles_share(self, share):
        # Each rank makes only its share of the lattices (see docs/tutorial.md).
        layers = math.ceil(2.0 * self.options.hdx) + 1
        fluid, boundary = tank_particles(self.dx, self.h, self.nx, self.ny, layers,
                                         self.hydrostatic_density, share=share)
        add_wcsph_properties(fluid, boundary, self.c0, self.options.wall)
        fluid.add_output_arrays(["cs"])
        return [fluid, boundary]

    def create_solver(self):
        kernel = WendlandQuintic(dim=2)
        o = self.options
        # dynamic walls never pull with the Hughes-Graham correction and --clamp
        integrator = PECIntegrator(**wall_steppers(o.wall, o.clamp and o.hg_correction))
        dt = 0.125 * self.h / self.c0
        tf = 2.5
        # Outputs at the experiment's times, for an exact comparison.
        t_exp, _ = load_experiment()
        times = (t_exp[1:] / math.sqrt(2.0 * G / COLUMN_WIDTH)).tolist()
        margin = 1.0
        return Solver(dim=2, integrator=integrator, kernel=kernel, dt=dt, tf=tf,
                      adaptive_timestep=True, cfl=0.3, pfreq=500, output_at_times=times,
                      bounds=(-margin, TANK_WIDTH + margin, -margin, TANK_HEIGHT + 2 * margin),
                      bounded_arrays=["fluid"])

    def create_equations(self):
        o = self.options
        if o.wall == "adami":
            return adami_wcsph_equations(self.c0, o.alpha, o.delta, slip=o.slip,
                                         clamp=o.clamp, wall_diffusion=o.wall_diffusion)
        return dynamic_wcsph_equations(self.c0, o.alpha, o.delta, o.hg_correction)

    def post_process(self, info_fname):
        from psph.solver.post import total_particles

        # after the run, or with --post-process DIR from an earlier run's files
        files, info = front_run_files(self, info_fname, self.report_options)
        if not files:
            return
        comm = self.comm
        series = front_series(files, comm, self.dx)  # collective
        mass = series["mass"]
        if np.any(mass != mass[0]):
            raise RuntimeError(f"fluid mass changed from {mass[0]!r} to "
                               f"{mass[mass != mass[0]][0]!r}")
        if self.rank != 0:
            return
        ts, fronts, heights = series["T"], series["front"], series["height"]
        outside = series["outside"]
        t_exp, z_exp = load_experiment()
        lines, devs, rms = compare_with_experiment(ts, fronts)
        lines.append(f"fluid particles outside the tank (most at any output): {outside}; "
                     "fluid mass conserved exactly")
        report = "\n".join(lines)
        print(report)
        with open(self.product_path("surge_front.txt"), "w") as fh:
            fh.write(report + "\n")
        np.savez(self.product_path("surge_front.npz"), T=ts, Z=fronts, H=heights)
        self.front_rms = rms
        s = self.solver
        summary = {
            "scene": "dam_break", "dx": self.dx, "hdx": self.options.hdx,
            # (--post-process: the kernel the run's command line chose)
            "kernel": (type(s.kernel).__name__ if s is not None
                       else self.options.kernel or WendlandQuintic.__name__),
            "alpha": self.options.alpha,
            "wall": self.options.wall, "slip": self.options.slip,
            "clamp": self.options.clamp,
            "delta": self.options.delta, "particles": total_particles(files[0]),
            "t": float(s.t) if s is not None else series["t"],
            "steps": int(s.iteration) if s is not None else series["iteration"],
            "front_rms": rms, "front_compared": len(devs),
            "front_max_dev": float(np.max(np.abs(devs))) if devs else float("nan"),
            "outside_tank": int(outside), "wall_time": info.get("wall_time"),
            "nprocs": info.get("nprocs", 1),
        }
        # after a restart: this part's steps (and the run's), and the files of
        # the part (a new directory holds no earlier ones)
        of_run = info if s is None else None
        summary["steps_part"] = self.part_steps(summary["steps"], of_run)
        front = (f"front RMS from K&O {rms:.3f} (max {summary['front_max_dev']:.3f})" if devs
                 else "front RMS from K&O: none (no experimental time within the outputs, "
                 f"T = {ts[0]:.3g} to {ts[-1]:.3g})")
        line = (f"dam_break dx={summary['dx']:.4g} particles={summary['particles']} "
                f"{summary['kernel']} hdx={summary['hdx']:g} alpha={summary['alpha']:g} "
                f"delta={summary['delta']:g} wall={summary['wall']} t={summary['t']:.4g}: "
                f"{front}, outside tank {outside}, "
                f"wall={summary['wall_time'] or 0:.1f}s{self.wall_note(info=info, spec='.1f')} "
                f"{self.steps_note(summary['steps'], of_run)} "
                f"ranks={summary['nprocs']}")
        self.report(summary, line)
        if not self.options.no_plot:
            self._plot(ts, fronts, t_exp, z_exp, heights)

    def _plot(self, ts, fronts, t_exp, z_exp, heights):
        plot_front(self.product_path("surge_front.png"), ts, fronts,
                   f"psph (dx = {self.dx:.4g})", heights)


if __name__ == "__main__":
    app = DamBreak2D()
    app.run()
    app.post_process(app.info_filename)
