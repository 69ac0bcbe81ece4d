"""2D dam break against the pressure sensors of Lobovský et al. (2014).

The H = 300 mm case of L. Lobovský, E. Botia-Vera, F. Castellana, J.
Mas-Soler & A. Souto-Iglesias, "Experimental investigation of dynamic
pressure loads during dam break", J. Fluids Struct. 48 (2014) 407-434: a
water column 600 mm long and H = 300 mm high against the left wall of a
tank 1610 mm long, dry bed, released at t = 0 (the gate is not modelled).
Four pressure sensors on the right wall (x = 1.61 m) at heights 3, 15, 30
and 80 mm (sensor 1 to 4; PySPH's 3D version of this case uses 3, 30 and
80 mm and leaves out the second, whose height is the least certain). The
experiment was repeated about 100 times: ``examples/data/`` holds the
median and the 2.5 % / 97.5 % percentiles of each sensor's pressure
(``lobovsky2014_H300_sensor{1..4}_stats.csv``) and the surge front of the
ETSIN runs (``lobovsky2014_fig12_front_etsin_H300.csv``), as published
with AQUAgpusph (headers say where from). ``--shift`` adds Fickian particle
shifting (:mod:`psph.sph.wc.shift`) to the Adami walls' equations.

Model: weakly compressible SPH as ``dam_break.py``: Tait equation of state
(c0 = 10 sqrt(2 g H), gamma = 7), continuity, Monaghan's artificial
viscosity (``--alpha`` 0.1), XSPH, delta-SPH density diffusion (``--delta``
0.1), Wendland quintic kernel with h = 1.3 dx, the predictor-corrector
integrator with an adaptive step, to T = t sqrt(g/H) = 7. Walls (``--wall``):
the generalised walls of Adami, Hu & Adams (2012, free-slip ghost velocities
for the viscosity, ``--slip``; walls that never pull, as in the other two
dam breaks, ``--no-clamp`` lets them pull) or dynamic boundary particles
with the Hughes-Graham correction (their pressure never negative; with
``--clamp`` the density their time step integrates never falls below rho0
either). The side
walls are 5 H high with an open top (the run-up jet of an inviscid 2D
model climbs higher than the 600 mm of the experiment's tank). What it
leaves out: the air (which cushions the impact in the experiment), the
gate, the third dimension, surface tension.

Measurements: pressure probes (:mod:`psph.solver.probes`) on the right wall
face at the four sensor heights, every 0.1 ms (the Shepard interpolation of
the fluid pressure; a probe with less than a tenth of its kernel in water
reads NaN, shown as 0), each averaged over the face of the sensor
(``--sensor-diameter``, 4.2 mm; 0 gives point probes); the surge front
after every step: the largest x where the fluid fraction half a spacing
above the bed crosses 1/2 (the water-level gauges' rule, so a lone particle
ahead of the tongue does not count), and for reference the leading
particle's x plus half a spacing.

Post-processing (rank 0): the four pressure histories p / (rho g H) against
T = t sqrt(g/H) beside the median and band (``pressures.png``), the front
X = (x - 0.6 m) / H beside ETSIN's (``front.png``), and the issue's goals:

* sensor 1's first peak (the largest pressure for 2 < T < 3) inside the
  band: between the largest 2.5 % and the largest 97.5 % percentile over
  that window (the band is pointwise in T; its extremes bracket the peaks
  of the repeats), and its time within 0.05 of the median's peak time;
* the mean pressure between the impacts (3.5 < T < 5.5) within 15 % of the
  median's mean, for each sensor (sensor 1 is the goal);
* the front within 0.1 H of ETSIN's until ETSIN's reaches the wall;
* sensor 1's first peak as the experiment's statistics see one run: the
  run averaged over the repeats' arrival scatter (a normal spread whose
  standard deviation comes from the band: its 97.5 % and 2.5 % curves rise
  3.92 standard deviations apart), since the median and band are pointwise
  over about 100 repeats that do not arrive together;
* the pressure noise: the RMS over 3.5 < T < 5.5 of p minus its running
  mean over 0.1 in T (to judge ``--shift``); and, for reference, the first
  peak of the probe's running mean over 0.02 in T (3.5 ms): the raw peak
  of a weakly compressible model is an acoustic spike.

It prints the table and ONE summary line (``--json FILE`` writes it), and
writes the front after every step to ``front.csv`` in the output directory
(T, the leading particle's X, the water's X).

Resolution: ``--dx`` (default H / 60 = 5 mm: 7,200 fluid and 4,800 wall
particles; a spacing that divides 10 mm fits both the column and the tank,
others leave the bed's last gap short of dx at the right wall).

Run: ``python examples/dam_break_lobovsky.py`` (``--wall dynamic``,
``--dx 0.0075``) or ``mpiexec -n 2 python examples/dam_break_lobovsky.py``.
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np

from psph.base.kernels import WendlandQuintic
from psph.base.read_only import reads_only
from psph.base.reduce_array import parallel_reduce_array
from psph.solver.application import OptionError
from psph.solver.probes import PressureProbe, ProbeRecorder, fluid_sums, surface_height
from psph.solver.scene import Scene, figure
from psph.solver.solver import Solver
from psph.sph.integrator import PECIntegrator

# The tank, the walls and the equations are those of dam_break.py.
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from dam_break import (  # noqa: E402
    GAMMA,
    RHO0,
    G,
    adami_wcsph_equations,
    add_wall_options,
    add_wcsph_properties,
    dynamic_wcsph_equations,
    hydrostatic_density,
    outside_tank,
    resolve_clamp,
    tank_particles,
    wall_steppers,
)

HERE = os.path.dirname(os.path.abspath(__file__))
DATA_DIR = os.path.join(HERE, "data")

H = 0.3               # initial water height
COLUMN_LENGTH = 0.6   # against the left wall
TANK_LENGTH = 1.61
WALL_HEIGHT = 5 * H   # open top
#: sensor heights on the right wall (sensor 2's is the least certain)
SENSOR_HEIGHTS = (0.003, 0.015, 0.030, 0.080)
SENSORS = tuple(f"P{k + 1}" for k in range(len(SENSOR_HEIGHTS)))
#: the sensors' face diameter (the value the issue gives; the data files' headers
#: do not state it): the probes average over it as the sensor does
SENSOR_DIAMETER = 4.2e-3
T_END = 7.0           # in T = t sqrt(g/H)
IMPACT = (2.0, 3.0)   # the first impact's window (in T)
PLATEAU = (3.5, 5.5)  # between the impacts
X_WALL = (TANK_LENGTH - COLUMN_LENGTH) / H
SMOOTH = 0.02         # the running mean of the reference peak (in T: 3.5 ms)


def time_scale() -> float:
    """sqrt(g / H): T = t sqrt(g/H)."""
    return math.sqrt(G / H)


def load_sensor(k: int) -> dict[str, np.ndarray]:
    """The experiment's statistics of sensor ``k`` (1-4): T, median, 2.5 % and
    97.5 % percentiles of p / (rho g H)."""
    path = os.path.join(DATA_DIR, f"lobovsky2014_H300_sensor{k}_stats.csv")
    lines = [line for line in open(path) if line.strip() and not line.startswith("#")]
    header = lines[0].strip().split(",")
    if header != ["T", "p_median", "p_2.5pct", "p_97.5pct"]:
        raise ValueError(f"{path}: unexpected header {header}")
    d = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    return {"T": d[:, 0], "median": d[:, 1], "lo": d[:, 2], "hi": d[:, 3]}


def load_front() -> tuple[np.ndarray, np.ndarray]:
    """ETSIN's front (H = 0.3 m): T and X = x / H from the gate."""
    path = os.path.join(DATA_DIR, "lobovsky2014_fig12_front_etsin_H300.csv")
    rows = [line.rsplit(",", 2) for line in open(path)
            if line.strip() and not line.startswith(("#", "series"))]
    d = np.array([(float(t), float(x)) for _, t, x in rows])
    return d[:, 0], d[:, 1]


def window(T: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return (T > lo) & (T < hi)


def first_peak(T: np.ndarray, p: np.ndarray) -> tuple[float, float]:
    """The largest p in the impact window and its T (NaN if none)."""
    m = window(T, *IMPACT) & np.isfinite(p)
    if not m.any():
        return math.nan, math.nan
    i = int(np.argmax(np.where(m, p, -np.inf)))
    return float(p[i]), float(T[i])


def plateau_mean(T: np.ndarray, p: np.ndarray) -> float:
    """Mean p for 3.5 < T < 5.5 (a dry probe counts as 0)."""
    m = window(T, *PLATEAU)
    return float(np.mean(np.nan_to_num(p[m]))) if m.any() else math.nan


def running_mean(T: np.ndarray, p: np.ndarray, width: float) -> np.ndarray:
    """The mean of p over the samples within ``width``/2 of each T (a dry
    probe counts as 0)."""
    q = np.nan_to_num(p)
    c = np.concatenate([[0.0], np.cumsum(q)])
    lo = np.searchsorted(T, T - 0.5 * width)
    hi = np.searchsorted(T, T + 0.5 * width, side="right")
    return (c[hi] - c[lo]) / np.maximum(hi - lo, 1)


def pressure_noise(T: np.ndarray, p: np.ndarray, width: float = 0.1) -> float:
    """RMS over 3.5 < T < 5.5 of p minus its running mean over ``width`` in T
    (the part of the signal faster than the flow: acoustic and particle
    noise), in the units of p. A dry probe counts as 0."""
    m = window(T, *PLATEAU)
    if m.sum() < 3:
        return math.nan
    q = np.nan_to_num(p[m])
    return float(np.sqrt(np.mean((q - running_mean(T[m], q, width)) ** 2)))


def arrival_scatter(exp: dict[str, np.ndarray]) -> float:
    """The standard deviation (in T) of the first impact's arrival over the
    experiment's repeats, from its own band: the pointwise 97.5 % curve
    rises through half the median's first peak when the earliest 2.5 % of
    the repeats have arrived, the 2.5 % curve when all but the latest
    2.5 % have, so the two crossings are 3.92 standard deviations apart
    (for normally scattered arrivals)."""
    level = 0.5 * first_peak(exp["T"], exp["median"])[0]
    m = window(exp["T"], *IMPACT)
    hi, lo = np.flatnonzero(m & (exp["hi"] >= level)), np.flatnonzero(m & (exp["lo"] >= level))
    if not hi.size or not lo.size:
        return math.nan
    return float(exp["T"][lo[0]] - exp["T"][hi[0]]) / 3.92


def ensemble_mean(T: np.ndarray, p: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """``p`` averaged over arrival times scattered normally by ``sigma`` (in
    T): what the statistics of repeats that differ only in when the flow
    arrives make of one run. On a uniform grid of the series' median step;
    a dry probe counts as 0."""
    if T.size < 3 or not sigma > 0:
        return T, np.nan_to_num(p)
    dT = float(np.median(np.diff(T)))
    grid = np.arange(T[0], T[-1] + 0.5 * dT, dT)
    q = np.interp(grid, T, np.nan_to_num(p))
    n = int(math.ceil(4.0 * sigma / dT))
    w = np.exp(-0.5 * (dT * np.arange(-n, n + 1) / sigma) ** 2)
    return grid, np.convolve(q, w / w.sum(), mode="full")[n:n + grid.size]


def sensor_figures(T: np.ndarray, p: np.ndarray, k: int) -> dict:
    """psph's sensor ``k`` (series ``p`` in p / (rho g H) at ``T``) against the
    experiment: first peak and its time, band, plateau mean and error."""
    exp = load_sensor(k)
    peak, t_peak = first_peak(T, p)
    med_peak, med_t = first_peak(exp["T"], exp["median"])
    m = window(exp["T"], *IMPACT)
    band = (float(np.max(exp["lo"][m])), float(np.max(exp["hi"][m])))
    plat, med_plat = plateau_mean(T, p), plateau_mean(exp["T"], exp["median"])
    # the peak of the signal averaged over 0.02 in T (3.5 ms), for reference
    smooth_peak, smooth_T = first_peak(T, running_mean(T, p, SMOOTH)) if T.size > 1 \
        else (math.nan, math.nan)
    # the run seen as the experiment's repeats see it: averaged over their
    # arrival scatter (the median of ~100 repeats is not one repeat's peak)
    sigma = arrival_scatter(exp)
    ens_peak, ens_T = first_peak(*ensemble_mean(T, p, sigma)) if T.size > 2 \
        else (math.nan, math.nan)
    return {"peak": peak, "peak_T": t_peak, "median_peak": med_peak, "median_peak_T": med_t,
            "arrival_sigma": sigma, "ensemble_peak": ens_peak, "ensemble_peak_T": ens_T,
            "ensemble_peak_in_band": bool(band[0] <= ens_peak <= band[1]),
            "band": band, "peak_in_band": bool(band[0] <= peak <= band[1]),
            "peak_dT": t_peak - med_t, "plateau": plat, "median_plateau": med_plat,
            "plateau_err": plat / med_plat - 1.0, "noise": pressure_noise(T, p),
            "smooth_peak": smooth_peak, "smooth_peak_T": smooth_T,
            "median_noise": pressure_noise(exp["T"], exp["median"])}


def front_error(T: np.ndarray, X: np.ndarray) -> tuple[float, float]:
    """Largest |X - X_ETSIN| (in H) until ETSIN's front reaches the wall, and
    the T where it is."""
    te, xe = load_front()
    known = np.isfinite(X)
    T, X = T[known], X[known]
    reach = te[np.argmax(xe >= X_WALL - 0.02)] if np.any(xe >= X_WALL - 0.02) else te[-1]
    m = (te <= min(reach, T[-1])) if T.size else np.zeros(te.size, bool)
    if not m.any():
        return math.nan, math.nan
    dev = np.interp(te[m], T, X) - xe[m]
    i = int(np.argmax(np.abs(dev)))
    return float(dev[i]), float(te[m][i])


class DamBreakLobovsky(Scene):
    """The Lobovský et al. (2014) dam break, H = 300 mm, in 2D."""

    #: what post-processing writes (a new run sets an earlier run's aside)
    products = ("sensors.txt", "front.csv", "pressures.png", "front.png")

    def add_user_options(self, group):
        super().add_user_options(group)  # --json, --no-plot
        group.add_argument("--dx", type=float, default=H / 60, help="particle spacing")
        group.add_argument("--hdx", type=float, default=1.3, help="h / dx")
        group.add_argument("--alpha", type=float, default=0.1,
                           help="artificial viscosity coefficient")
        group.add_argument("--delta", type=float, default=0.1,
                           help="delta-SPH density diffusion coefficient (0 disables)")
        # Walls never pull by default, as in the other two dam breaks (this
        # scene's exception, from before the walls' safety net, when the
        # clamp let more particles out, is gone): see docs/accuracy.md.
        add_wall_options(group, wall="adami", slip="free", clamp=None)
        group.add_argument("--shift", action="store_true",
                           help="Adami walls: Fickian particle shifting (Lind et al. 2012)")
        group.add_argument("--sensor-diameter", type=float, default=SENSOR_DIAMETER,
                           help="average each probe over a sensor face of this diameter "
                                "[m] (0: point probes)")
        group.add_argument("--tend", type=float, default=T_END,
                           help="final time in T = t sqrt(g/H)")

    def consume_user_options(self):
        o = self.options
        resolve_clamp(o, adami=True, dynamic=False)
        if not 0 < o.dx <= H / 10:
            raise OptionError(f"--dx must be in (0, {H / 10:g}], got {o.dx}")
        if not o.sensor_diameter >= 0:
            raise OptionError(f"--sensor-diameter must be >= 0, got {o.sensor_diameter}")
        self.nx = round(COLUMN_LENGTH / o.dx)
        self.dx = COLUMN_LENGTH / self.nx
        self.ny = round(H / self.dx)
        self.h = o.hdx * self.dx
        self.c0 = 10.0 * math.sqrt(2.0 * G * H)
        self.B = RHO0 * self.c0 ** 2 / GAMMA
        self.outside = 0

    def hydrostatic_density(self, y: np.ndarray) -> np.ndarray:
        return hydrostatic_density(H - y, self.B)

    def create_particles_share(self, share):
        # Each rank makes only its share of the lattices (see docs/tutorial.md).
        layers = math.ceil(2.0 * self.options.hdx) + 1
        fluid, boundary = tank_particles(self.dx, self.h, self.nx, self.ny, layers,
                                         self.hydrostatic_density, tank_width=TANK_LENGTH,
                                         tank_height=WALL_HEIGHT, share=share)
        add_wcsph_properties(fluid, boundary, self.c0, self.options.wall, TANK_LENGTH)
        if self.options.shift:
            for prop in ("shift_c", "shift_u", "shift_v", "shift_w"):
                fluid.add_property(prop)
            fluid.add_property("shift_gradrho", stride=3)
        return [fluid, boundary]

    def create_solver(self):
        tf = self.options.tend / time_scale()
        return Solver(dim=2, integrator=PECIntegrator(**wall_steppers(self.options.wall,
                                                                       self.options.clamp)),
                      kernel=WendlandQuintic(dim=2), dt=0.125 * self.h / self.c0, tf=tf,
                      adaptive_timestep=True, cfl=0.3, pfreq=10 ** 9,
                      output_at_times=[x / time_scale() for x in (2.0, 2.5, 4.0, 6.0)],
                      bounds=(-0.5, TANK_LENGTH + 0.5, -0.5, WALL_HEIGHT + 1.0),
                      bounded_arrays=["fluid"])

    def create_equations(self):
        o = self.options
        if o.wall == "adami":
            return adami_wcsph_equations(self.c0, o.alpha, o.delta, slip=o.slip,
                                         shift_hdx=o.hdx if o.shift else 0.0, clamp=o.clamp)
        if o.shift:
            raise ValueError("--shift is for --wall adami")
        # the walls in the density diffusion: without them a fluid particle's
        # density collapses in the bottom right corner at T = 5.5-6.2
        return dynamic_wcsph_equations(self.c0, o.alpha, o.delta, hg_correction=True,
                                       wall_diffusion=True)

    def create_probes(self):
        d = self.options.sensor_diameter
        face = {"diameter": d, "normal": (-1.0, 0.0)} if d > 0 else {}
        return ProbeRecorder([PressureProbe(name, (TANK_LENGTH, z), **face)
                              for name, z in zip(SENSORS, SENSOR_HEIGHTS)], interval=1e-4)

    # -- measurements (collective) -----------------------------------------------------
    @reads_only
    def record(self, solver):
        """The leading particle, the water's front and the particles outside
        the tank now. Two reductions a step (collective): the leading
        particle's x (a max), then the fluid fraction along the bed near it
        with the count of particles outside appended (a sum; the count is an
        integer, exact in a double, and the fractions' sums are the ones a
        reduction of their own gives: tests/test_example_dam_break_lobovsky.py).
        It made three: the count had a reduction of its own."""
        fluid = self.particles[0]
        n = fluid.num_real_particles
        xmax = parallel_reduce_array(float(np.max(fluid.x[:n])) if n else -np.inf, "max")
        out = outside_tank(fluid.x[:n], fluid.y[:n], self.dx, TANK_LENGTH)
        front, outside = self._wet_front_and_sum(solver, float(xmax), out)
        self.outside = max(self.outside, int(outside))
        self.history.append((solver.t * time_scale(),
                             (float(xmax) + 0.5 * self.dx - COLUMN_LENGTH) / H,
                             (front - COLUMN_LENGTH) / H))

    def wet_front(self, solver, xmax: float) -> float:
        """The front of the water on the bed: the largest x where the fluid
        fraction half a spacing above the bed crosses 1/2 (the water-level
        gauges' rule; a lone particle ahead of the tongue reads about 1/3 and
        does not count, a layer one particle thick does). Searched from ten
        spacings behind the leading particle, then along the whole bed; NaN
        when no point there is wet (walls that hold the water off the bed).
        Collective."""
        return self._wet_front_and_sum(solver, xmax, 0)[0]

    def _wet_front_and_sum(self, solver, xmax: float, count: int) -> tuple[float, float]:
        """:meth:`wet_front`, and ``count`` summed over the ranks in its
        first reduction (one reduction for both)."""
        fluid = self.particles[0]
        total = None
        for lo in (xmax - 10.0 * self.dx, 0.0):
            xs = np.arange(max(lo, 0.0), min(xmax + self.dx, TANK_LENGTH), 0.25 * self.dx)
            pts = np.zeros((len(xs), 3))
            pts[:, 0], pts[:, 1] = xs, 0.5 * self.dx
            phi, _ = fluid_sums(pts, [fluid], solver.kernel, 2)
            if total is None:
                summed = np.asarray(parallel_reduce_array(
                    np.append(phi, np.float64(count)), "sum"))
                phi, total = summed[:-1], float(summed[-1])
            else:
                phi = np.asarray(parallel_reduce_array(phi, "sum"))
            if len(xs) and phi.max() >= 0.5:
                return surface_height(xs, phi), total
        # no water half a spacing above the bed (dynamic walls hold it off
        # by about a smoothing length): undefined, not the column's edge
        assert total is not None
        return math.nan, total

    def summary(self) -> dict:
        series = self.probes.series()
        scale = RHO0 * G * H
        T = np.asarray(series["t"]) * time_scale()
        sensors = {name: sensor_figures(T, np.asarray(series[name]) / scale, k + 1)
                   for k, name in enumerate(SENSORS)}
        hist = np.array(self.history)
        # the goal's front: the water's (fluid fraction 1/2 at the bed); the
        # leading particle's for reference
        dev, dev_T = front_error(hist[:, 0], hist[:, 2]) if hist.size else (math.nan,) * 2
        lead, lead_T = front_error(hist[:, 0], hist[:, 1]) if hist.size else (math.nan,) * 2
        fluid = self.particles[0]
        mass = float(parallel_reduce_array(float(np.sum(fluid.m[:fluid.num_real_particles])),
                                           "sum"))
        counts = [int(parallel_reduce_array(pa.num_real_particles, "sum"))
                  for pa in self.particles]
        s = self.solver
        p1 = sensors["P1"]
        goals = {
            "P1_peak_in_band": p1["peak_in_band"],
            "P1_ensemble_peak_in_band": p1["ensemble_peak_in_band"],
            "P1_peak_dT_ok": bool(abs(p1["peak_dT"]) <= 0.05),
            "P1_plateau_ok": bool(abs(p1["plateau_err"]) <= 0.15),
            "front_ok": bool(abs(dev) <= 0.1),
        }
        return {"scene": "dam_break_lobovsky", "dx": self.dx, "hdx": self.options.hdx,
                "wall": self.options.wall, "slip": self.options.slip,
                "shift": bool(self.options.shift), "clamp": bool(self.options.clamp),
                "alpha": self.options.alpha, "delta": self.options.delta,
                "particles": sum(counts), "fluid": counts[0], "t": float(s.t),
                "T": float(s.t) * time_scale(), "steps": int(s.iteration),
            "steps_part": self.part_steps(int(s.iteration)),
                "sensors": sensors, "front_max_dev": dev, "front_max_dev_T": dev_T,
                "lead_particle_max_dev": lead, "lead_particle_max_dev_T": lead_T,
                "front_last": float(hist[-1, 2]) if hist.size else math.nan,
                "lead_particle_last": float(hist[-1, 1]) if hist.size else math.nan,
                "sensor_diameter": self.options.sensor_diameter,
                # the accuracy chart's error figures (scripts/accuracy_chart.py)
                "P1_peak_err": abs(p1["peak"] / p1["median_peak"] - 1.0),
                "P1_ensemble_peak_err": abs(p1["ensemble_peak"] / p1["median_peak"] - 1.0),
                "P1_plateau_err": abs(p1["plateau_err"]),
                "goals": goals, "outside_tank": self.outside, "fluid_mass": mass,
                "wall_time": self.run_wall,
                "ms_per_step": 1e3 * s.timing["steps"] / max(s.timing["nsteps"], 1),
                "nprocs": 1 if self.comm is None else self.comm.size}

    def post_process(self, info_fname):
        if self.solver is None:
            self.post_process_unsupported("its report comes from the run's probes and "
                                          "history, kept in memory")
        if self.probes is None or not self.history:
            return
        info = self.summary()
        self.result = info
        if self.rank != 0:
            return
        lines = ["sensor  height  first peak (T)      median (T)        band          "
                 "plateau 3.5-5.5: psph  median  error"]
        for k, name in enumerate(SENSORS):
            d = info["sensors"][name]
            lines.append(
                f"{name}     {1e3 * SENSOR_HEIGHTS[k]:3.0f} mm  {figure(d['peak'], '5.2f')} "
                f"({figure(d['peak_T'], '.3f')})   {d['median_peak']:5.2f} "
                f"({d['median_peak_T']:.3f})   "
                f"[{d['band'][0]:.2f}, {d['band'][1]:.2f}]   {figure(d['plateau'], '6.3f')}  "
                f"{d['median_plateau']:6.3f}  {figure(d['plateau_err'], '+6.1f', 100)} %")
        lines.append("(p / rho g H; T = t sqrt(g/H); first peak: largest p for 2 < T < 3)")
        lines.append("pressure noise 3.5 < T < 5.5 (RMS of p minus its running mean over "
                     "0.1 in T): " + ", ".join(
                         f"{name} {figure(info['sensors'][name]['noise'], '.3f')}"
                         for name in SENSORS) +
                     f" (experiment's median at P1: "
                     f"{info['sensors']['P1']['median_noise']:.3f})")
        lines.append("first peak of the running mean over 0.02 in T (3.5 ms): " + ", ".join(
            f"{name} {figure(info['sensors'][name]['smooth_peak'], '.2f')} "
            f"({figure(info['sensors'][name]['smooth_peak_T'], '.3f')})" for name in SENSORS))
        lines.append("first peak averaged over the experiment's arrival scatter (sigma "
                     f"{info['sensors']['P1']['arrival_sigma']:.4f} in T, from its band): " +
                     ", ".join(f"{name} {figure(info['sensors'][name]['ensemble_peak'], '.2f')} "
                               f"({figure(info['sensors'][name]['ensemble_peak_T'], '.3f')})"
                               for name in SENSORS))
        p1, g = info["sensors"]["P1"], info["goals"]
        lines.append(
            f"goals: P1 peak in band {'yes' if g['P1_peak_in_band'] else 'NO'} (averaged over "
            f"the arrival scatter: {figure(p1['ensemble_peak'], '.2f')}, "
            f"{'yes' if g['P1_ensemble_peak_in_band'] else 'NO'}); P1 peak time "
            f"{figure(p1['peak_dT'], '+.3f')} from the median's "
            f"({'ok' if g['P1_peak_dT_ok'] else 'NO'}, "
            f"goal 0.05); P1 plateau {figure(p1['plateau_err'], '+.1f', 100)} % "
            f"({'ok' if g['P1_plateau_ok'] else 'NO'}, goal 15 %); front "
            f"{figure(info['front_max_dev'], '+.3f')} H from ETSIN at T = "
            f"{figure(info['front_max_dev_T'], '.2f')} "
            f"({'ok' if g['front_ok'] else 'NO'}, goal 0.1 H); the leading particle "
            f"{figure(info['lead_particle_max_dev'], '+.3f')} H at T = "
            f"{figure(info['lead_particle_max_dev_T'], '.2f')}")
        lines.append(f"fluid particles outside the tank (most at any step): {info['outside_tank']}")
        report = "\n".join(lines)
        print(report)
        with open(self.product_path("sensors.txt"), "w") as fh:
            fh.write(report + "\n")
        # the front after every step, for comparisons beyond the summary
        np.savetxt(self.product_path("front.csv"), np.array(self.history),
                   delimiter=",", header="T,X_leading_particle,X_water", comments="")
        line = (f"dam_break_lobovsky dx={self.dx:.4g} particles={info['particles']} "
                f"wall={info['wall']} T={info['T']:.3g}: P1 peak {figure(p1['peak'], '.2f')} "
                f"at T {figure(p1['peak_T'], '.3f')} (median {p1['median_peak']:.2f} at "
                f"{p1['median_peak_T']:.3f}, "
                f"band [{p1['band'][0]:.2f}, {p1['band'][1]:.2f}]), P1 plateau "
                f"{figure(p1['plateau_err'], '+.1f', 100)} %, front "
                f"{figure(info['front_max_dev'], '+.3f')} H, "
                f"outside {info['outside_tank']}, "
                f"wall={info['wall_time']:.1f}s{self.wall_note(spec='.1f')} "
                f"{self.steps_note(info['steps'])} ranks={info['nprocs']}")
        self.report(info, line)
        if not self.options.no_plot:
            self._plot()

    def _plot(self):
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        series = self.probes.series()
        T = np.asarray(series["t"]) * time_scale()
        fig, axes = plt.subplots(len(SENSORS), 1, figsize=(8, 2.2 * len(SENSORS)), sharex=True)
        for k, (ax, name) in enumerate(zip(axes, SENSORS)):
            exp = load_sensor(k + 1)
            ax.fill_between(exp["T"], exp["lo"], exp["hi"], color="0.8",
                            label="experiment 2.5-97.5 %")
            ax.plot(exp["T"], exp["median"], "k-", lw=0.8, label="experiment median")
            ax.plot(T, np.nan_to_num(np.asarray(series[name])) / (RHO0 * G * H), "-", lw=0.8,
                    label=f"psph ({self.options.wall} walls, dx = {1e3 * self.dx:.3g} mm)")
            ax.set_ylabel(f"{name}: $p/\\rho g H$")
            ax.set_ylim(-0.2, 4.0)
            ax.grid(alpha=0.3)
        axes[0].legend(loc="upper left", fontsize=7)
        axes[-1].set_xlabel(r"$T = t\sqrt{g/H}$")
        axes[-1].set_xlim(0, T_END)
        print(f"plot: {self.save_figure(fig, 'pressures.png')}")
        fig, ax = plt.subplots(figsize=(5, 4))
        te, xe = load_front()
        hist = np.array(self.history)
        ax.plot(te, xe, "k.", ms=3, label="ETSIN experiment (H = 300 mm)")
        ax.plot(hist[:, 0], np.minimum(hist[:, 2], X_WALL), "-",
                label="psph (fluid fraction 1/2 at the bed)")
        ax.plot(hist[:, 0], np.minimum(hist[:, 1], X_WALL), ":", label="psph (leading particle)")
        ax.set_xlabel(r"$T = t\sqrt{g/H}$")
        ax.set_ylabel(r"front $(x - 0.6\,\mathrm{m})/H$")
        ax.set_xlim(0, 3)
        ax.grid(alpha=0.3)
        ax.legend()
        print(f"plot: {self.save_figure(fig, 'front.png')}")


if __name__ == "__main__":
    app = DamBreakLobovsky()
    app.run()
    app.post_process(app.info_filename)
