"""3D dam break against a box obstacle: SPHERIC Test 2 (Kleefsman et al. 2005).

The MARIN experiment (Kleefsman, Fekken, Veldman, Iwanowski & Buchner 2005,
J. Comput. Phys. 206:363-393), the SPHERIC validation test 2 (Issa &
Violeau 2006): a tank 3.22 m long (x), 1.0 m wide (y) and 1.0 m high (z),
open at the top; a water column 1.228 m long against the far end wall (x
from 1.992 to 3.22 m), the full width, 0.55 m high, released at t = 0; a box
0.161 m long, 0.403 m wide and 0.161 m high on the floor, x from 0.6635 to
0.8245 m, centred across the width. The water runs along the floor, hits
the box, climbs the wall behind it (x = 0) and sloshes back.

Measurements, recorded every millisecond during the run with
:mod:`psph.solver.probes` (against ``examples/data/spheric_test2_kleefsman2005_exp.csv``):

* pressures P1-P4 on the box's face towards the water (x = 0.8245) at
  mid-width, at heights 0.021, 0.061, 0.101, 0.141 m; P5-P8 on its top
  (z = 0.161) at mid-width, 0.021, 0.061, 0.101, 0.141 m from that face.
  A probe is the Shepard interpolation of the fluid pressure at the point
  (the fluid is on one side of the face); it reads NaN, shown as 0, when its
  fluid fraction is below a tenth of what water could fill there
  (:func:`open_fraction`: half the support on the face, less in P1's corner
  with the floor, where a tenth of the whole support is more than the water
  around a submerged sensor gives); ``--sensor-diameter D`` averages each
  over a disc of diameter D on the box instead (the experiment's sensors,
  0.04 m apart, are at most that wide);
* water heights H1-H4 at x = 0.496, 0.992, 1.488, 2.638 m (H4 inside the
  initial column) at mid-width: where the fluid fraction on the vertical
  line crosses 1/2.

Model: weakly compressible SPH as the 2D dam break (``dam_break.py``):
Tait equation of state (c0 = 10 sqrt(2 g 0.55), gamma = 7) without tension
(a fluid particle's pressure is never negative, see
:class:`TaitEOSNoTension`; ``--tension`` for the plain equation, with which
particles clump in the spray behind the box and the run needs ever shorter
steps), continuity, Monaghan's artificial viscosity (``--alpha``, 0.25 as
PySPH's dam_break_3d; with 0.1 dynamic walls blew up at t = 1.56 s behind
the box; 0.1 brings P1's arrival 0.018 s and the returning waves 0.04-0.06 s
closer to the experiment's: docs/accuracy.md, "The causes of the gaps"),
no XSPH with Adami walls (``--xsph-eps``, 0; 0.5, PySPH's value and the
default until 2026-12-17 17:52 UTC, with dynamic walls: XSPH moves the
particles with a velocity smoothed half-way to their neighbours', a
numerical damping of their relative motion that is not in Adami et al.'s
scheme and that this scene's Adami walls, density diffusion and safety net
do not need; without it P1's first peak falls from 26.6 to 23.4 kPa and
the returning waves come 0.04-0.11 s sooner, docs/accuracy.md),
delta-SPH density diffusion (``--delta``, 0.1), Wendland
quintic kernel with h = 1.3 dx, the predictor-corrector integrator with an
adaptive step. (Monaghan's tensile correction, ``--tensile-correction``,
blew up at t = 1.2 s at the default resolution: a particle behind the box
expanded to a hundredth of the water's density.)
Walls and the box (``--wall``, default ``adami``) are the generalised walls
of Adami, Hu & Adams (2012) as in the 2D dam break
(:func:`dam_break.adami_wcsph_equations`): the wall pressure extrapolated
from the fluid with the hydrostatic term, the wall density from it, the
walls among the density diffusion's sources, walls that never pull
(``--no-clamp`` lets them), the artificial viscosity against them through
free-slip ghost velocities (``--slip``, default ``free``; the normals from
:func:`wall_normals`), so that it damps only the motion towards a wall,
and the walls' safety net (a fluid particle more than a quarter spacing
past a wall's face is pushed back). They are the default on the 6 s runs
of docs/accuracy.md: no particle through a wall or into the box at any
output, the water reaches the box sooner, its impact is no acoustic spike,
and the water heights are closer to the experiment's than with dynamic
walls. Without the viscosity against them (``--wall-alpha 0``) Adami
walls push by pressure only, and spray, whose pressure is zero (no
tension), meets a wall whose extrapolated pressure is zero too and goes
through it.
``--wall dynamic`` gives dynamic boundary particles with the Hughes &
Graham correction (walls never pull: a wall's density never falls below
rho0, also the density the time step integrates,
:class:`~psph.sph.integrator_step.WCSPHClampedBoundaryStep`; with
``--no-clamp`` only the pressure is clamped, the deficit left by water
moving off a wall accumulates, and fluid particles sink into the box),
pushing by pressure only: the artificial viscosity acts between fluid
particles and not against them (``--wall-alpha`` defaults to 0 with them).
Against dynamic walls it is a no-slip friction of kinematic viscosity
nu = alpha h c0 / 10 (0.043 m^2/s at the default, some 40,000 times
water's) that braked the water along the floor and damped the sloshing
waves out.
``--c0`` sets the speed of sound (the impact peak of dynamic walls scales
with it). The model leaves out the air (which cushions the impacts in the
experiment) and the gate.

The tank is open at the top, as the experiment's: spray thrown higher than
its 1 m walls may fall outside it, and a fluid particle that leaves the
domain (1 m around the tank) is taken out of the run with a warning that
names it, and counted in the summary (``left_domain``; the solver's
``out_of_bounds="remove"``), instead of stopping the run. The particles
beyond a wall are counted apart by where they crossed its plane, recorded
after every step from where the step started (the stepper's x0, y0, z0; a
stepper without them has the scene keep each particle's position at the
previous record instead): below the wall's top, a leak
(``outside_tank``, with the particles in the box or under the floor), above
it, spray falling beside the tank (``over_wall``). The record of the latter
is kept in each output file (the fluid's constant ``over_wall_gids``), so a restart and
``--post-process`` count them as the run did.

Resolution: ``--dx`` (default 0.04 m: 10,850 fluid and 34,376 wall
particles, about 13,100 steps to t = 6 s, 20-47 minutes on 2 ranks of a
busy 2-core machine; the agreement with the experiment is in docs/accuracy.md). The
box is only four particles thick at the default, so the pressures on it are
coarse; ``--dx 0.02`` (86,000 fluid particles)
is the first resolution that resolves P1-P4 separately.

Post-processing (rank 0): the probe series against the experiment for P1,
P3, P5 and H1-H4 (``probes.png``), and per sensor the arrival time, the
peak and the mean over 2-6 s beside the experiment's; the goals of issue 9
(P1 arrival vs 0.40 s, its first peak vs 11.2 kPa, H2 and H3 RMS over 0-6 s);
a summary line and ``--json``. ``--post-process DIR`` does the same for an
earlier run from its output directory (the probe series file and the last
output, which also keeps when the water's leading edge reached the gauges
and the box: the report is the run's, line for line), and
``--compare LABEL=PATH`` draws other runs' series in the plot. The output of
a run from before 2026-12-17 lacks the leading edge's arrivals: its
``sensors.txt`` (which has them) is kept, and the report goes to
``sensors_post.txt``; a restart from such an output reports a mark the
water had passed by the file's time as reached "before t = <that time>"
(and its own outputs keep it so), not as reached at the restart.

Each rank creates only its share of the particles
(``create_particles_share``): no rank ever holds the whole scene.

Run: ``mpiexec -n 2 python examples/dam_break_3d.py`` (or serially).
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np

from psph.base.kernels import WendlandQuintic
from psph.base.read_only import writes_only
from psph.base.utils import get_particle_array
from psph.codegen.kernel_values import kernel_values
from psph.solver.application import OptionError
from psph.solver.probes import PressureProbe, ProbeRecorder, WaterLevelGauge, read_probes
from psph.solver.scene import NOT_REACHED, Scene, figure
from psph.solver.share import Share
from psph.solver.solver import Solver
from psph.sph.basic_equations import ContinuityEquation, XSPHCorrection
from psph.sph.equation import Group
from psph.sph.integrator import PECIntegrator
from psph.sph.wc.basic import MomentumEquation, TaitEOS, TaitEOSHGCorrection
from psph.sph.wc.density_diffusion import DensityDiffusion, DensityDiffusionFourtakas
from psph.sph.wc.transport_velocity import SetWallVelocity, SolidWallArtificialViscosity

# The walls' properties and the column's density are those of dam_break.py.
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from dam_break import (  # noqa: E402
    adami_wcsph_equations,
    add_wall_options,
    add_wcsph_properties,
    hydrostatic_density,
    wall_steppers,
)

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, "data", "spheric_test2_kleefsman2005_exp.csv")

G = 9.81
RHO0 = 1000.0
GAMMA = 7.0
TANK = (3.22, 1.0, 1.0)                 # length (x), width (y), height (z)
COLUMN_X = (1.992, 3.22)
COLUMN_HEIGHT = 0.55
BOX_X = (0.6635, 0.8245)
BOX_WIDTH = 0.403
BOX_HEIGHT = 0.161
BOX_Y = (0.5 * (TANK[1] - BOX_WIDTH), 0.5 * (TANK[1] + BOX_WIDTH))
SENSOR_OFFSETS = (0.021, 0.061, 0.101, 0.141)
GAUGE_X = (0.496, 0.992, 1.488, 2.638)
PRESSURES = [f"P{i}" for i in range(1, 9)]
HEIGHTS = [f"H{i}" for i in range(1, 5)]
#: sensors drawn against the experiment
PLOTTED = ("P1", "P3", "P5", "H1", "H2", "H3", "H4")
#: a pressure sensor has "arrived" above this (Pa); a gauge above this (m)
ARRIVAL_PRESSURE = 1000.0
ARRIVAL_HEIGHT = 0.02
T_END = 6.0


class TaitEOSNoTension(TaitEOS):
    r"""The Tait equation of state without tension: the pressure of a fluid
    particle expanded below the reference density is zero.

    .. math::

        p_i = \max\left(0,\; B \left[\left(\frac{\rho_i}{\rho_0}\right)^{\gamma}
        - 1\right]\right), \qquad
        c_i = c_0 \left(\frac{\rho_i}{\rho_0}\right)^{(\gamma - 1)/2}

    Water next to air does not sustain tension (it lets air in, which the
    single-phase model has not got); without this, particles in the spray
    and the overturning wave behind the box attract each other and clump.
    The density itself is left alone (mass and continuity are untouched).
    """

    def loop(self, d_idx, d_rho, d_p, d_cs):
        ratio = d_rho[d_idx] * self.rho01
        p = self.B * (pow(ratio, self.gamma) - 1.0)
        if p < 0.0:
            p = 0.0
        d_p[d_idx] = p
        d_cs[d_idx] = self.c0 * pow(ratio, self.gamma1)


def sensor_points() -> dict[str, tuple[float, float, float]]:
    """P1-P4 on the box's face towards the water, P5-P8 on its top, at mid-width."""
    y = 0.5 * TANK[1]
    face = BOX_X[1]
    pts = {f"P{i + 1}": (face, y, z) for i, z in enumerate(SENSOR_OFFSETS)}
    pts.update({f"P{i + 5}": (face - d, y, BOX_HEIGHT) for i, d in enumerate(SENSOR_OFFSETS)})
    return pts


def load_experiment(path: str = DATA) -> dict[str, np.ndarray]:
    """The MARIN measurements: ``t`` and P1-P8 (Pa), H1-H4 (m)."""
    with open(path) as fh:
        lines = [line for line in fh if line.strip() and not line.startswith("#")]
    header = lines[0].strip().split(",")
    data = np.array([[float(c) for c in line.split(",")] for line in lines[1:]])
    out = {}
    for j, col in enumerate(header):
        out[col.split("_")[0]] = data[:, j]
    return out


def solid(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Whether the points lie in a solid: the box, or outside the tank."""
    in_box = ((x > BOX_X[0]) & (x < BOX_X[1]) & (y > BOX_Y[0]) & (y < BOX_Y[1])
              & (z < BOX_HEIGHT))
    return in_box | (x < 0) | (x > TANK[0]) | (y < 0) | (y > TANK[1]) | (z < 0)


def wall_normals(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Unit normals (n, 3) into the water for wall particles: outside the
    tank, towards the nearest point of the tank (diagonal in its corners);
    inside the box, out of its nearest face (the sum of the nearest ones on
    an edge or a corner; half-way between two opposite faces, the one
    towards the water column, else the top). The free-slip ghost velocities
    read them."""
    tank = np.column_stack([np.clip(x, 0.0, TANK[0]) - x, np.clip(y, 0.0, TANK[1]) - y,
                            np.clip(z, 0.0, None) - z])
    # distances to the box's faces and their outward normals (not the floor)
    depth = np.column_stack([x - BOX_X[0], BOX_X[1] - x, y - BOX_Y[0], BOX_Y[1] - y,
                             BOX_HEIGHT - z])
    faces = np.array([[-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, 1]], float)
    nearest = depth <= depth.min(axis=1, keepdims=True) + 1e-9
    box = nearest.astype(float) @ faces
    # Half-way between two opposite faces (the box's middle plane at some
    # spacings) the sum vanishes: take one nearest face, the one towards the
    # water column first, then the top.
    flat = np.linalg.norm(box, axis=1) < 1e-12
    if np.any(flat):
        for k in (1, 4, 0, 3, 2):
            pick = flat & nearest[:, k]
            box[pick] = faces[k]
            flat &= ~pick
    in_box = ~np.any(tank != 0.0, axis=1)
    d = np.where(in_box[:, None], box, tank)
    return d / np.linalg.norm(d, axis=1)[:, None]


def open_fraction(point: tuple[float, float, float], kernel, h: float,
                  cells: int = 32) -> float:
    r"""The share of the kernel support around ``point`` that water can fill:
    :math:`\int W\,dV` over the part of the support outside the solids
    (:func:`solid`), by the midpoint rule on ``cells``\ :sup:`3` cells.
    A point on the box's face has 1/2; P1, 0.021 m above the floor, less
    (the floor cuts its support too)."""
    reach = kernel.radius_scale * h
    c = (np.arange(cells) + 0.5) / cells * 2.0 * reach - reach
    dx, dy, dz = np.meshgrid(c, c, c, indexing="ij")
    w = kernel_values(kernel, np.sqrt(dx * dx + dy * dy + dz * dz).ravel(), h)
    open_ = ~solid(point[0] + dx.ravel(), point[1] + dy.ravel(), point[2] + dz.ravel())
    return float(w[open_].sum() / w.sum())


def arrival_time(t: np.ndarray, values: np.ndarray, threshold: float) -> float:
    """The first time ``values`` exceeds ``threshold`` (NaN if never)."""
    above = np.flatnonzero(np.nan_to_num(values) > threshold)
    return float(t[above[0]]) if above.size else math.nan


def sensor_figures(t: np.ndarray, values: np.ndarray, name: str) -> dict[str, float]:
    """Arrival, peak (over the whole record), first peak and impact mean
    (the largest and the mean value within 0.1 s of the arrival) and mean
    over 2-6 s of one sensor; dry readings count as 0.

    The impact mean is the impulse of the first impact over 0.1 s. Unlike
    the peak it does not depend on the model's sound speed: a weakly
    compressible model's impact peak is about rho0 c0 u, over an acoustic
    time of the order of the jet's thickness over c0 (docs/accuracy.md)."""
    v = np.nan_to_num(values)
    threshold = ARRIVAL_PRESSURE if name.startswith("P") else ARRIVAL_HEIGHT
    inside_column = name == "H4"  # wet from the start: no arrival
    arrival = math.nan if inside_column else arrival_time(t, v, threshold)
    window = (t >= 2.0) & (t <= T_END)
    first = (t >= arrival) & (t <= arrival + 0.1) if math.isfinite(arrival) else None
    hit = first is not None and int(np.count_nonzero(first)) > 1
    return {"arrival": arrival, "peak": float(v[t <= T_END].max()) if v.size else math.nan,
            "first_peak": float(v[first].max()) if hit else math.nan,
            "impact_mean": float(np.trapezoid(v[first], t[first]) / 0.1) if hit
            else math.nan,
            "mean_2_6": float(v[window].mean()) if window.any() else math.nan}


#: windows (s) of the first peak's time-averaged reading (docs/accuracy.md)
PEAK_WINDOWS = (1e-3, 5e-3, 10e-3, 20e-3, 50e-3)


def windowed_first_peak(t: np.ndarray, values: np.ndarray, arrival: float,
                        window: float, resolution: float = 1e-4) -> float:
    """The largest mean of ``values`` over a centred window of ``window``
    seconds whose centre lies within 0.1 s after ``arrival`` (the series
    taken as linear between its samples, on a grid of ``resolution``; dry
    readings count as 0); NaN without an arrival. The first peak as a
    sensor or a record averaging over ``window`` would read it."""
    if not math.isfinite(arrival) or not window > 0:
        return math.nan
    grid = np.arange(arrival - window, arrival + 0.1 + window, resolution)
    v = np.interp(grid, t, np.nan_to_num(values))
    n = max(1, round(window / resolution))
    area = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * resolution)])
    means = (area[n:] - area[:-n]) / (n * resolution)
    centres = 0.5 * (grid[n:] + grid[:-n])
    inside = (centres >= arrival) & (centres <= arrival + 0.1)
    return float(means[inside].max()) if inside.any() else math.nan


def rms_against(t_exp: np.ndarray, v_exp: np.ndarray, t: np.ndarray, v: np.ndarray,
                t_max: float) -> float:
    """RMS of the simulation (interpolated to the experiment's times) minus
    the experiment, over the experiment's times up to ``t_max`` and the run."""
    use = (t_exp <= min(t_max, t[-1])) & (t_exp >= t[0])
    if not use.any():
        return math.nan
    sim = np.interp(t_exp[use], t, np.nan_to_num(v))
    return float(np.sqrt(np.mean((sim - v_exp[use]) ** 2)))


def beyond_tank(x: np.ndarray, y: np.ndarray, z: np.ndarray, dx: float) -> np.ndarray:
    """Which points are more than dx/2 beyond a wall's plane or the floor."""
    tol = 0.5 * dx
    return (x < -tol) | (x > TANK[0] + tol) | (y < -tol) | (y > TANK[1] + tol) | (z < -tol)


def count_outside(x: np.ndarray, y: np.ndarray, z: np.ndarray, dx: float,
                  over: np.ndarray | None = None) -> tuple[int, int]:
    """Fluid particles more than dx/2 beyond a wall's plane or the floor, or
    inside the box, as two counts: those that went through a wall or the
    floor or into the box (a leak), and those beyond a wall that crossed
    its plane above the wall's top (``over``: spray thrown over the open
    tank's wall, falling beside it)."""
    tol = 0.5 * dx
    inside_box = ((x > BOX_X[0] + tol) & (x < BOX_X[1] - tol) & (y > BOX_Y[0] + tol)
                  & (y < BOX_Y[1] - tol) & (z < BOX_HEIGHT - tol))
    beyond = beyond_tank(x, y, z, dx)
    spray = beyond & over if over is not None else np.zeros_like(beyond)
    return int(np.count_nonzero((beyond | inside_box) & ~spray)), int(np.count_nonzero(spray))


#: where the leading edge's arrivals are kept in an output file: the
#: fluid's constant of this name, the times in FRONT_MARKS' order (NaN: not
#: reached)
FRONT_CONSTANT = "front_arrival"
#: and the marks known only to have been passed before a time (a restart from
#: a file that kept no arrivals): that time, in the same order (NaN: none)
FRONT_BEFORE_CONSTANT = "front_arrival_before"


def front_marks() -> tuple[tuple[str, float], ...]:
    """The x the leading edge's arrivals are timed at: H1-H3 and the box's
    face (``box``)."""
    return (*zip(HEIGHTS[:3], GAUGE_X[:3]), ("box", BOX_X[1]))


def saved_front_arrivals(fluid, constant: str = FRONT_CONSTANT) -> dict[str, float] | None:
    """The leading edge's arrivals an output file kept (the fluid's constant
    FRONT_CONSTANT, or with ``constant`` FRONT_BEFORE_CONSTANT the marks
    passed before a time); None in files from before it."""
    saved = fluid.constants.get(constant)
    if saved is None or np.size(saved) != len(front_marks()):
        return None
    return {name: float(t) for (name, _), t in zip(front_marks(), np.asarray(saved))}


def saved_crossings(fluid) -> dict[int, tuple[int, bool]]:
    """The gids an output file recorded as gone over a wall's top (the
    fluid's constant ``over_wall_gids``; none in files from before it), as
    crossing records older than any step that follows."""
    gids = np.asarray(fluid.constants.get("over_wall_gids", np.zeros(0))).astype(np.int64)
    return {g: (-1, True) for g in gids.tolist()}


def crossings_over_the_walls(start: tuple[np.ndarray, ...], end: tuple[np.ndarray, ...],
                             tol: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The points that moved, in a straight line from ``start`` to ``end``
    (x, y, z each), from within the four walls' planes moved out by ``tol``
    to beyond one, and for each whether it crossed that plane above the
    wall's top (over the wall) rather than below it (through it). Returns
    their indices and that flag. The scene takes ``tol`` = dx/2, the
    allowance of :func:`beyond_tank`: water running up a wall may lie a
    little beyond its plane before it goes over the top."""
    (x0, y0, z0), (x, y, z) = start, end
    lo, hi = -tol, (TANK[0] + tol, TANK[1] + tol)
    within = (x0 >= lo) & (x0 <= hi[0]) & (y0 >= lo) & (y0 <= hi[1])
    beyond = (x < lo) | (x > hi[0]) | (y < lo) | (y > hi[1])
    idx = np.flatnonzero(within & beyond)
    # the fraction of the move at which the first plane is crossed
    first = np.ones(idx.size)
    for c0, c, top in ((x0[idx], x[idx], hi[0]), (y0[idx], y[idx], hi[1])):
        move = c - c0
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(c < lo, (lo - c0) / move, np.where(c > top, (top - c0) / move, 1.0))
        first = np.minimum(first, np.clip(np.nan_to_num(s, nan=1.0), 0.0, 1.0))
    zc = z0[idx] + first * (z[idx] - z0[idx])
    return idx, zc > TANK[2]


#: the fluid's position at the scene's previous record, kept (and moved with
#: the particles between ranks, as any property) when the stepper keeps no
#: start of step (x0, y0, z0) to tell where a particle crossed a wall
RECORDED_AT = ("x_rec", "y_rec", "z_rec")


def crossing_start(fluid) -> tuple[str, str, str]:
    """The fluid's properties that hold where the last step started: the
    stepper's x0, y0, z0 when it has them, else :data:`RECORDED_AT`, added
    (at the current positions) if missing."""
    if all(k in fluid.properties for k in ("x0", "y0", "z0")):
        return ("x0", "y0", "z0")
    for k, c in zip(RECORDED_AT, ("x", "y", "z")):
        if k not in fluid.properties:
            fluid.add_property(k)
            fluid.properties[k][:] = fluid.properties[c]
    return RECORDED_AT


def latest_crossings(records: list) -> dict[int, tuple[int, bool]]:
    """Each rank's records of crossings, ``(gid, step, over)`` lists, merged
    into ``gid -> (step, over)``: the latest crossing of each particle wins,
    on whichever rank it was seen (a particle migrates; another rank may
    still hold an older record of it)."""
    merged: dict[int, tuple[int, bool]] = {}
    for part in records:
        for gid, step, over in part:
            if gid not in merged or step > merged[gid][0]:
                merged[gid] = (int(step), bool(over))
    return merged


def lattice(lo: float, hi: float, spacing: float) -> tuple[np.ndarray, float]:
    """Cell centres filling [lo, hi] with the spacing nearest ``spacing``
    that fits exactly; returns the centres and that spacing."""
    n = max(1, round((hi - lo) / spacing))
    s = (hi - lo) / n
    return lo + (np.arange(n) + 0.5) * s, s


class DamBreak3D(Scene):
    """3D dam break against a box (SPHERIC Test 2, Kleefsman et al. 2005)."""

    #: only change what is reported (a restart or --post-process may differ)
    report_options = Scene.report_options + ("compare",)
    #: what post-processing writes (a new run sets an earlier run's aside)
    products = ("sensors.txt", "sensors_post.txt", "probes.png")
    #: fluid particles that left the domain and were removed from the run
    left_domain = 0
    #: fluid particles beside the tank that went over a wall's top
    over_wall = 0

    def initialize(self):
        super().initialize()
        #: gid -> (step, over) of the last crossing of a wall's plane by a
        #: fluid particle, over its top or not (this rank's records; merged
        #: in _agreed_over_wall, where the latest on any rank wins)
        self.crossings: dict[int, tuple[int, bool]] = {}
        #: the leading edge's arrivals a restart's or --post-process's file
        #: kept (None: none kept; a new run)
        self.saved_fronts: dict[str, float] | None = None
        #: the marks the file kept as passed only before a time (see
        #: front_before)
        self.saved_before: dict[str, float] = {}
        #: a restart from a file that kept no arrivals: its time, before
        #: which the marks the water had passed then were reached
        self.unrecorded_before: float | None = None

    def add_user_options(self, group):
        super().add_user_options(group)  # --json, --no-plot
        group.add_argument("--compare", action="append", default=None,
                           metavar="LABEL=PATH",
                           help="also draw this run's probe series in the plot (a "
                                "*_probes.csv file or an output directory; repeatable)")
        group.add_argument("--sensor-diameter", type=float, default=None, metavar="D",
                           help="average each pressure sensor over a face of diameter D "
                                "(m) on the box (default: a point; the experiment's "
                                "sensors are at most 0.04 m across, their spacing)")
        group.add_argument("--dx", type=float, default=0.04, help="particle spacing (m)")
        group.add_argument("--hdx", type=float, default=1.3, help="h / dx")
        group.add_argument("--c0", type=float, default=None,
                           help="the speed of sound (m/s; default 10 sqrt(2 g 0.55), ten "
                                "times the fastest free fall of the column)")
        group.add_argument("--alpha", type=float, default=0.25,
                           help="artificial viscosity coefficient (PySPH's dam_break_3d "
                                "value)")
        group.add_argument("--wall-alpha", type=float, default=None,
                           help="artificial viscosity against the walls and the box "
                                "(default: --alpha with Adami walls, whose free-slip ghost "
                                "velocities make it damp only the motion towards a wall; 0 "
                                "with dynamic walls, where it is a wall friction far above "
                                "water's; 0: the walls push by pressure only)")
        group.add_argument("--xsph-eps", type=float, default=None,
                           help="XSPH coefficient (0: particles move with their own "
                                "velocity, the default with Adami walls; 0.5, PySPH's "
                                "value, the default with dynamic walls)")
        group.add_argument("--delta", type=float, default=0.1,
                           help="delta-SPH density diffusion coefficient (0 disables)")
        group.add_argument("--diffusion", choices=("molteni", "fourtakas"), default="molteni",
                           help="Adami walls: the density diffusion of Molteni & Colagrossi "
                                "(2009), the default, or with the hydrostatic correction of "
                                "Fourtakas et al. (2019)")
        group.add_argument("--tension", action="store_true",
                           help="let the fluid's pressure go negative (the plain Tait "
                                "equation; particles then clump in the spray behind the "
                                "box)")
        group.add_argument("--tensile-correction", action="store_true",
                           help="add Monaghan's (2000) tensile correction (dynamic walls)")
        add_wall_options(group, wall="adami", slip="free", clamp=True,
                         slip_help="Adami walls with --wall-alpha > 0: free-slip (the "
                                   "viscosity damps only the motion towards a wall) or "
                                   "no-slip ghost velocities (a wall friction)",
                         clamp_help="walls never pull: Adami walls' negative pressure set "
                                    "to zero; dynamic walls' density never below rho0, "
                                    "also the density the time step integrates (without "
                                    "it, only the pressure is clamped, the density deficit "
                                    "accumulates and water sinks into the box)")

    def consume_user_options(self):
        o = self.options
        if not 0.004 <= o.dx <= 0.1:
            raise OptionError(f"--dx must be in [0.004, 0.1] m, got {o.dx}")
        if not 1.0 <= o.hdx <= 2.0:
            raise OptionError(f"--hdx must be in [1, 2], got {o.hdx}")
        d = o.sensor_diameter
        if d is not None and not 0.0 < d <= 2 * SENSOR_OFFSETS[0]:
            raise OptionError(f"--sensor-diameter must be in (0, {2 * SENSOR_OFFSETS[0]:g}] m "
                             f"(a face on the box that stays above the floor), got {d}")
        if o.wall == "adami" and o.tensile_correction:
            raise OptionError("--tensile-correction is only available with --wall dynamic")
        if o.wall == "dynamic" and o.diffusion != "molteni":
            raise OptionError("--diffusion fourtakas is only available with --wall adami")
        if o.xsph_eps is None:
            o.xsph_eps = 0.0 if o.wall == "adami" else 0.5
        if not 0 <= o.xsph_eps <= 1:
            raise OptionError(f"--xsph-eps must be in [0, 1], got {o.xsph_eps}")
        if not o.alpha >= 0:
            raise OptionError(f"--alpha must be >= 0, got {o.alpha}")
        self.wall_alpha = (o.alpha if o.wall == "adami" else 0.0) if o.wall_alpha is None \
            else o.wall_alpha
        self.dx = o.dx
        self.h = o.hdx * o.dx
        self.layers = math.ceil(2.0 * o.hdx) + 1  # the kernel's support, and one
        self.c0 = 10.0 * math.sqrt(2.0 * G * COLUMN_HEIGHT) if o.c0 is None else o.c0
        if not self.c0 > 0:
            raise OptionError(f"--c0 must be > 0, got {o.c0}")
        self.B = RHO0 * self.c0 ** 2 / GAMMA

    def hydrostatic_density(self, z: np.ndarray) -> np.ndarray:
        """The Tait density of rho0 g (H - z) (rho0 above the column)."""
        return hydrostatic_density(COLUMN_HEIGHT - z, self.B)

    # -- the scene ------------------------------------------------------------------
    def fluid_particles(self, share: Share | None = None):
        """``share``'s part (default: all) of the water column's lattice:
        ``x, y, z``, the density and the volume of a particle."""
        share = Share() if share is None else share
        xs, sx = lattice(*COLUMN_X, self.dx)
        ys, sy = lattice(0.0, TANK[1], self.dx)
        zs, sz = lattice(0.0, COLUMN_HEIGHT, self.dx)
        x, y, z = share.grid(xs, ys, zs)
        rho = self.hydrostatic_density(z)
        return x, y, z, rho, sx * sy * sz

    def wall_particles(self, share: Share | None = None):
        """``layers`` of particles outside the tank's floor and four walls (up
        to the tank's top), and the box filled with particles (``share``'s
        part of them, default all)."""
        share = Share() if share is None else share
        nl = self.layers
        xs, sx = lattice(0.0, TANK[0], self.dx)
        ys, sy = lattice(0.0, TANK[1], self.dx)
        zs, sz = lattice(0.0, TANK[2], self.dx)
        ext = [np.concatenate([c[0] - s * np.arange(nl, 0, -1), c,
                               c[-1] + s * np.arange(1, nl + 1)])
               for c, s in ((xs, sx), (ys, sy))]
        zext = np.concatenate([zs[0] - sz * np.arange(nl, 0, -1), zs])
        bx, bsx = lattice(*BOX_X, self.dx)
        by, bsy = lattice(*BOX_Y, self.dx)
        bz, bsz = lattice(0.0, BOX_HEIGHT, self.dx)
        # The walls' lattice (the tank's inside is left out), then the box's:
        # each rank makes its consecutive piece of the two, in that order.
        (x, y, z), (ox, oy, oz) = share.grids((ext[0], ext[1], zext), (bx, by, bz))
        outside = (x < 0) | (x > TANK[0]) | (y < 0) | (y > TANK[1]) | (z < 0)
        x, y, z = x[outside], y[outside], z[outside]
        vol = np.full(x.size, sx * sy * sz)
        x, y, z = np.concatenate([x, ox]), np.concatenate([y, oy]), np.concatenate([z, oz])
        vol = np.concatenate([vol, np.full(ox.size, bsx * bsy * bsz)])
        # The walls under and beside the column start at its hydrostatic
        # density; those in front of its face (x < 1.992) at rest density.
        rho = np.where(x > COLUMN_X[0], self.hydrostatic_density(z), RHO0)
        return x, y, z, rho, vol

    def create_particles_share(self, share):
        """This rank's share of the water and the walls (each rank creates
        only its part; a serial run the whole scene)."""
        x, y, z, rho, vol = self.fluid_particles(share)
        fluid = get_particle_array(name="fluid", x=x, y=y, z=z, h=self.h, rho=rho,
                                   m=rho * vol)
        x, y, z, rhob, volb = self.wall_particles(share)
        boundary = get_particle_array(name="boundary", x=x, y=y, z=z, h=self.h, rho=rhob,
                                      m=rhob * volb)
        add_wcsph_properties(fluid, boundary, self.c0, self.options.wall, tank_width=None)
        if self.options.wall == "adami" and self.options.slip == "free" and self.wall_alpha > 0:
            boundary.add_property("normal", stride=3)
            boundary.normal[:] = wall_normals(x, y, z).ravel()
        for pa in (fluid, boundary):
            pa.p[:] = self.B * ((pa.rho / RHO0) ** GAMMA - 1.0)
        return [fluid, boundary]

    def create_solver(self):
        kernel = WendlandQuintic(dim=3)
        # dynamic walls with --clamp: the Hughes-Graham correction on the
        # walls' integrated density too (otherwise the deficit left by water
        # moving off a wall accumulates and the next water sinks into it)
        integrator = PECIntegrator(**wall_steppers(self.options.wall, self.options.clamp))
        dt = 0.125 * self.h / self.c0
        # The tank is open at the top: spray thrown over a wall falls beside
        # the tank and leaves the domain (1 m around it), which takes it out
        # of the run, named in a warning and counted (``left_domain``).
        m = 1.0
        return Solver(dim=3, integrator=integrator, kernel=kernel, dt=dt, tf=T_END,
                      adaptive_timestep=True, cfl=0.3, pfreq=100000,
                      output_at_times=[0.5 * k for k in range(1, 13)],
                      bounds=(-m, TANK[0] + m, -m, TANK[1] + m, -m, TANK[2] + 3 * m),
                      bounded_arrays=["fluid"], out_of_bounds="remove")

    def create_equations(self):
        o = self.options
        fluid_eos = TaitEOS if o.tension else TaitEOSNoTension
        if o.wall == "adami":
            # (no-slip ghost velocities when --wall-alpha > 0; the walls in
            # the density diffusion, which keeps particles off them)
            return self.adami_equations(fluid_eos)
        eos = [fluid_eos(dest="fluid", sources=None, rho0=RHO0, c0=self.c0, gamma=GAMMA),
               TaitEOSHGCorrection(dest="boundary", sources=None, rho0=RHO0, c0=self.c0,
                                   gamma=GAMMA)]
        rates = [
            ContinuityEquation(dest="fluid", sources=["fluid", "boundary"]),
            ContinuityEquation(dest="boundary", sources=["fluid"]),
        ]
        wall_alpha = self.wall_alpha
        if wall_alpha == o.alpha:
            rates.append(MomentumEquation(dest="fluid", sources=["fluid", "boundary"],
                                          alpha=o.alpha, beta=0.0, gz=-G, c0=self.c0,
                                          tensile_correction=o.tensile_correction))
        else:
            rates += [MomentumEquation(dest="fluid", sources=["fluid"], alpha=o.alpha,
                                       beta=0.0, gz=-G, c0=self.c0,
                                       tensile_correction=o.tensile_correction),
                      MomentumEquation(dest="fluid", sources=["boundary"], alpha=wall_alpha,
                                       beta=0.0, c0=self.c0,
                                       tensile_correction=o.tensile_correction)]
        # (the transport velocity: the particles' own with --xsph-eps 0)
        rates.append(XSPHCorrection(dest="fluid", sources=["fluid"], eps=o.xsph_eps))
        if o.delta > 0:
            rates.insert(1, DensityDiffusion(dest="fluid", sources=["fluid"], delta=o.delta,
                                             c0=self.c0))
        return [Group(equations=eos, real=False), Group(equations=rates)]

    def adami_equations(self, fluid_eos: type) -> list[Group]:
        """The 2D dam break's Adami walls (:func:`dam_break.adami_wcsph_equations`,
        those of ``WCSPHScheme(wall="adami")``) with gravity along z, and
        this scene's choices: the fluid's equation of state ``fluid_eos``,
        the viscosity against the walls ``--wall-alpha`` (0: no ghost
        velocities and no viscosity against the walls), ``--xsph-eps`` and
        ``--diffusion`` (``fourtakas``: :class:`DensityDiffusionFourtakas`,
        the same sources, in place of the scheme's Molteni term)."""
        o = self.options
        groups = adami_wcsph_equations(self.c0, o.alpha, o.delta, slip=o.slip, clamp=o.clamp,
                                       gravity=(0.0, 0.0, -G), dim=3)
        for group in groups:
            equations = []
            for eq in group.equations:
                if isinstance(eq, TaitEOS) and eq.dest == "fluid":
                    eq = fluid_eos(dest="fluid", sources=None, rho0=RHO0, c0=self.c0,
                                   gamma=GAMMA)
                elif isinstance(eq, (SetWallVelocity, SolidWallArtificialViscosity)):
                    if self.wall_alpha == 0:
                        continue
                    if isinstance(eq, SolidWallArtificialViscosity):
                        eq = SolidWallArtificialViscosity(dest="fluid", sources=["boundary"],
                                                          alpha=self.wall_alpha)
                elif isinstance(eq, XSPHCorrection):
                    eq = XSPHCorrection(dest="fluid", sources=["fluid"], eps=o.xsph_eps)
                elif isinstance(eq, DensityDiffusion) and o.diffusion == "fourtakas":
                    eq = DensityDiffusionFourtakas(dest=eq.dest, sources=eq.sources,
                                                   c0=self.c0, rho0=RHO0, delta=o.delta,
                                                   gamma=GAMMA, gz=-G)
                equations.append(eq)
            group.equations = equations
        # (without ghost velocities their group is left empty)
        return [group for group in groups if group.equations]

    def create_probes(self):
        # A sensor is dry below a tenth of what water could fill around it:
        # on the box's face half the support is solid, and P1 sits in the
        # corner with the floor, where a plain tenth of the whole support is
        # more than the water there ever gives (it read dry while submerged).
        kernel = WendlandQuintic(dim=3)
        d = self.options.sensor_diameter
        # P1-P4 face the water (along x), P5-P8 look up from the top
        probes = [PressureProbe(name, pt,
                                dry_fraction=0.1 * open_fraction(pt, kernel, self.h),
                                diameter=d,
                                normal=(1.0, 0.0, 0.0) if name in PRESSURES[:4] else
                                (0.0, 0.0, 1.0))
                  for name, pt in sensor_points().items()]
        probes += [WaterLevelGauge(name, (x, 0.5 * TANK[1]), bottom=0.0, top=TANK[2])
                   for name, x in zip(HEIGHTS, GAUGE_X)]
        return ProbeRecorder(probes, interval=1e-3)

    # -- measurements ---------------------------------------------------------------
    def fluid_outside(self) -> tuple[int, int]:
        """Fluid particles through a wall or the floor or into the box, and
        beside the tank after going over a wall's top (collective)."""
        fluid = self.particles[0]
        n = fluid.num_real_particles
        return self._outside_counts(fluid.x[:n], fluid.y[:n], fluid.z[:n], fluid.gid[:n])

    def _outside_counts(self, x, y, z, gid) -> tuple[int, int]:
        """:func:`count_outside` of this rank's particles, with the gids that
        crossed over a wall's top on any rank, summed over the ranks
        (collective)."""
        over = self._agreed_over_wall(gid[beyond_tank(x, y, z, self.dx)])
        leaks, spray = count_outside(x, y, z, self.dx, np.isin(gid, over))
        return (int(self.comm.allreduce(leaks, "sum")),
                int(self.comm.allreduce(spray, "sum")))

    def _agreed_over_wall(self, beyond_gids) -> np.ndarray:
        """The gids of the particles now beyond the walls (``beyond_gids``,
        this rank's) whose last crossing of a wall's plane, recorded on any
        rank, was above its top; kept as every rank's record (collective:
        the records are small). A later crossing below the top, on another
        rank, outweighs an older record of going over."""
        mine = [(g, s, o) for g, (s, o) in self.crossings.items()]
        merged = latest_crossings(self.comm.allgather(mine))
        beyond = set().union(*self.comm.allgather(np.asarray(beyond_gids).tolist()))
        over = sorted(g for g, (_, o) in merged.items() if o and g in beyond)
        self.crossings = {g: merged[g] for g in over}
        return np.array(over, dtype=np.int64)

    def _note_crossings(self, fluid, n, step) -> None:
        """Record which fluid particles crossed a wall's plane (moved out by
        dx/2, as the count) in the last step (``step``), above its top
        (spray, over the wall) or below it (through it), from where the step
        started: the stepper's x0, y0, z0, or, with a stepper that keeps
        none, the position at the previous record (:data:`RECORDED_AT`,
        which the scene keeps itself)."""
        start = crossing_start(fluid)
        p = fluid.properties
        idx, over = crossings_over_the_walls(tuple(p[k][:n] for k in start),
                                             (fluid.x[:n], fluid.y[:n], fluid.z[:n]),
                                             0.5 * self.dx)
        for g, o in zip(fluid.gid[idx].tolist(), over.tolist()):
            self.crossings[g] = (int(step), bool(o))
        if start == RECORDED_AT:
            for k, c in zip(RECORDED_AT, ("x", "y", "z")):
                p[k][:n] = p[c][:n]

    def _crossing_state(self) -> dict:
        """Before each output (a solver state hook): what the file keeps of
        the crossings, for a restart and --post-process, the gids beyond the
        walls that went over a top, as the fluid's constant
        ``over_wall_gids`` (a dataset: solver data, HDF5 attributes, hold
        only some thousand)."""
        fluid = self.particles[0]
        n = fluid.num_real_particles
        beyond = beyond_tank(fluid.x[:n], fluid.y[:n], fluid.z[:n], self.dx)
        # (set directly: no equation reads it, the compiled passes need not know)
        fluid.constants["over_wall_gids"] = self._agreed_over_wall(fluid.gid[:n][beyond])
        # and the leading edge's arrivals so far (the history is in memory)
        fluid.constants[FRONT_CONSTANT] = np.array(list(self.front_arrivals().values()))
        before = self.front_before()
        fluid.constants[FRONT_BEFORE_CONSTANT] = np.array(
            [before.get(name, math.nan) for name, _ in front_marks()])
        return {}

    def setup(self, argv=None):
        super().setup(argv)
        if self.solver is None:
            return
        self.solver.state_hooks.append(self._crossing_state)
        crossing_start(self.particles[0])  # (before the first step)
        # a restart continues the records its file kept
        self.crossings = saved_crossings(self.particles[0])
        self._read_saved_fronts(self.particles[0])
        if self.options.restart and self.saved_fronts is None:
            # a file from before the arrivals were kept: what the water had
            # passed by its time, it passed at some time before
            self.unrecorded_before = float(self.solver.t)

    def _read_saved_fronts(self, fluid) -> None:
        """The leading edge's arrivals (and the marks passed before a time)
        an output file kept."""
        self.saved_fronts = saved_front_arrivals(fluid)
        before = saved_front_arrivals(fluid, FRONT_BEFORE_CONSTANT) or {}
        self.saved_before = {k: t for k, t in before.items() if math.isfinite(t)}

    # (only the stepper-less start of the crossings, RECORDED_AT, is written)
    @writes_only(fluid=RECORDED_AT)
    def record(self, solver):
        """The leading edge of the water (the smallest fluid x, over the
        ranks), after every step: when the water itself reaches a gauge or
        the box, whatever the gauges' resolution; and which particles
        crossed a wall's plane, above or below its top."""
        fluid = self.particles[0]
        n = fluid.num_real_particles
        if solver.iteration > 0:
            self._note_crossings(fluid, n, solver.iteration)
        lead = float(np.min(fluid.x[:n], initial=np.inf))
        self.history.append((solver.t, float(self.comm.allreduce(lead, "min"))))

    def front_arrivals(self) -> dict[str, float]:
        """When the leading edge first reached each gauge's x (H1-H3) and the
        box's face (``box``); NaN if it did not, or if it is known only to
        have been before a time (:meth:`front_before`). An arrival the
        restart's (or --post-process's) file kept comes first: this run's
        history starts at that file's time."""
        hist = np.array(self.history).reshape(-1, 2)
        saved = self.saved_fronts or {}
        before = self.front_before()
        out = {}
        for name, x in front_marks():
            reached = np.flatnonzero(hist[:, 1] <= x)
            out[name] = float(hist[reached[0], 0]) if reached.size else math.nan
            if math.isfinite(saved.get(name, math.nan)):
                out[name] = saved[name]
            elif name in before:
                out[name] = math.nan
        return out

    def front_before(self) -> dict[str, float]:
        """The marks the leading edge is known only to have passed before a
        time: those it had passed at the start of a restart from a file that
        kept no arrivals (that file's time; its history starts there), and
        those such a file of a restart kept so."""
        before = dict(self.saved_before)
        hist = np.array(self.history).reshape(-1, 2)
        if self.unrecorded_before is not None and hist.size:
            for name, x in front_marks():
                if hist[0, 1] <= x:
                    before.setdefault(name, self.unrecorded_before)
        return before

    def summary(self, series=None) -> dict:
        """The figures against the experiment (every rank can call it), of
        the run's probe series or of ``series`` (a read one)."""
        series = self.probes.series() if series is None else series
        exp = load_experiment()
        t = series["t"]
        sensors = {}
        for name in PRESSURES + HEIGHTS:
            sim = sensor_figures(t, series[name], name) if t.size else {}
            ref = sensor_figures(exp["t"], exp[name], name)
            sensors[name] = {"psph": sim, "experiment": ref}
        p1 = sensors["P1"]
        for key, (tt, vv) in (("psph", (t, series["P1"] if t.size else t)),
                              ("experiment", (exp["t"], exp["P1"]))):
            p1[key]["first_peak_windowed"] = {
                f"{w * 1e3:g} ms": windowed_first_peak(tt, vv, p1[key].get("arrival", math.nan),
                                                       w) if tt.size else math.nan
                for w in PEAK_WINDOWS}
        goals = {
            "P1_arrival": p1["psph"].get("arrival", math.nan),
            "P1_arrival_exp": p1["experiment"]["arrival"],
            "P1_first_peak": p1["psph"].get("first_peak", math.nan),
            "P1_first_peak_exp": p1["experiment"]["first_peak"],
            "P1_impact_mean": p1["psph"].get("impact_mean", math.nan),
            "P1_impact_mean_exp": p1["experiment"]["impact_mean"],
        }
        for name in HEIGHTS:
            rms = rms_against(exp["t"], exp[name], t, series[name], T_END) if t.size \
                else math.nan
            sensors[name]["psph"]["rms"] = rms
            if name in ("H2", "H3"):
                goals[f"{name}_rms"] = rms
        t_end, steps, nprocs = self.run_end()
        return {"scene": "dam_break_3d", "dx": self.dx, "hdx": self.options.hdx,
                "wall": self.options.wall, "c0": self.c0,
                "alpha": self.options.alpha, "wall_alpha": self.wall_alpha,
                "xsph_eps": self.options.xsph_eps,
                "slip": self.options.slip, "sensor_diameter": self.options.sensor_diameter,
                "delta": self.options.delta,
                "particles": self.n_particles, "t": t_end, "steps": steps,
                "steps_part": self.part_steps(steps),
                "goals": goals, "sensors": sensors, "outside_tank": self.outside,
                "over_wall": self.over_wall, "left_domain": self.left_domain,
                "front_arrival": self.front_arrivals(),
                "front_arrival_before": self.front_before(),
                "wall_time": self.run_wall,
                "nprocs": nprocs}

    def run_end(self) -> tuple[float, int, int]:
        """The simulated time and step the run reached, and its ranks."""
        if self.solver is not None:
            return float(self.solver.t), int(self.solver.iteration), \
                1 if self.comm is None else self.comm.size
        return self._finished

    def post_process(self, info_fname):
        if self.solver is None:
            # --post-process DIR: the figures of an earlier run from its output
            self._report(*self._read_run(info_fname))
            return
        if self.probes is None:
            return
        self.outside, self.over_wall = self.fluid_outside()  # collective
        self.left_domain = self.solver.removed_totals().get("fluid", 0)  # collective
        counts = [pa.num_real_particles for pa in self.particles]
        if self.comm is not None:
            counts = [int(self.comm.allreduce(c, "sum")) for c in counts]
        self.n_particles = int(sum(counts))
        info = self.summary()
        if self.rank != 0:
            return
        self._report(info, self.probes.series())

    def _read_run(self, info_fname):
        """An earlier run's summary and probe series, from its output
        directory or info file: the series from ``<fname>_probes.csv``, the
        particles out of the tank from its last output file (read in its
        shares, no rank more than its own), and the leading edge's arrivals
        from it too (NaN in a file from before they were kept)."""
        from psph.solver import io
        from psph.solver.post import total_particles

        # the run's command line, with this command's report options
        run = self.read_info(info_fname, keep=self.report_options)
        files = self.output_files
        if not files:
            raise FileNotFoundError(f"dam_break_3d --post-process: no output files of "
                                    f"{self.fname!r} in {self.output_dir!r}")
        last = files[-1]
        data = io.load_share(last, self.comm.rank, self.comm.size, properties=["x", "y", "z"])
        self.crossings = saved_crossings(data["arrays"]["fluid"])
        self._read_saved_fronts(data["arrays"]["fluid"])
        solver_data, fluid = data["solver_data"], data["arrays"]["fluid"]
        # The viscosity and XSPH the run had, which its command line may
        # leave to defaults that have changed (alpha 0.1 for a while, XSPH
        # 0.5 with Adami walls until 2026-12-17).
        ran = data.get("parameters") or {}
        if isinstance(ran.get("xsph_eps"), (int, float)):
            self.options.xsph_eps = float(ran["xsph_eps"])
        if isinstance(ran.get("alpha"), (int, float)):
            self.options.alpha = float(ran["alpha"])
            self.wall_alpha = float(ran["wall_alpha"]) if isinstance(
                ran.get("wall_alpha"), (int, float)) else (
                self.options.alpha if self.options.wall == "adami" else 0.0)
        n = fluid.num_real_particles
        self.outside, self.over_wall = self._outside_counts(fluid.x[:n], fluid.y[:n],
                                                            fluid.z[:n], fluid.gid[:n])
        self.n_particles = total_particles(last)
        self.left_domain = int(solver_data.get("removed_fluid", 0))
        self._finished = (float(solver_data["t"]), int(solver_data["iteration"]),
                          int(run.get("nprocs", 1)))
        self.run_wall = float(run.get("wall_time", math.nan))
        self.history = []
        series = read_probes(self.output_dir, self.fname)
        return self.summary(series), series

    def _report(self, info, series):
        """Print the per-sensor table and the goals, write ``sensors.txt``,
        the summary line and ``--json``, and draw the plot (rank 0)."""
        if self.rank != 0:
            return
        lines = ["sensor      arrival [s]                 peak                   mean 2-6 s",
                 "         psph          exp          psph        exp          psph        exp"]
        for name, d in info["sensors"].items():
            a, b = d["psph"], d["experiment"]
            unit = 1e-3 if name.startswith("P") else 1.0  # kPa, m
            lines.append(f"{name:6s} {figure(a.get('arrival'), '11.3f')}  "
                         f"{figure(b['arrival'], '11.3f')}  "
                         f"{figure(a.get('peak'), '11.3f', unit)} "
                         f"{figure(b['peak'], '10.3f', unit)}  "
                         f"{figure(a.get('mean_2_6'), '11.3f', unit)} "
                         f"{figure(b['mean_2_6'], '10.3f', unit)}")
        lines.append("(pressures in kPa, heights in m; arrival: P > 1 kPa, H > 0.02 m)")
        lines.append("water heights' RMS error against the experiment over 0-6 s: "
                     + ", ".join(f"{name} "
                                 f"{figure(info['sensors'][name]['psph']['rms'], '.4f', unit=' m')}"
                                 for name in HEIGHTS))
        fronts = info["front_arrival"]
        # --post-process of an output from before the arrivals were kept
        unrecorded = self.solver is None and self.saved_fronts is None
        if unrecorded:
            lines.append("the water's leading edge: not recorded (an output from before "
                         "2026-12-17; the run's own sensors.txt has it)")
        else:
            before = info["front_arrival_before"]

            def when(k: str) -> str:
                if fronts[k] is not None and math.isfinite(fronts[k]):
                    return f"at {fronts[k]:.3f} s"
                if k in before:  # (a restart from a file that kept no arrivals)
                    return f"before t = {before[k]:.3f} s"
                return NOT_REACHED
            lines.append("the water's leading edge: " + ", ".join(
                f"{k} ({x:.3f} m) {when(k)}" for k, x in front_marks()))
        g = info["goals"]
        lines.append(f"goals: P1 arrival {figure(g['P1_arrival'], '.3f', unit=' s')} (experiment "
                     f"{g['P1_arrival_exp']:.3f}, goal within 0.02 of 0.40); P1 first peak "
                     f"{figure(g['P1_first_peak'], '.2f', 1e-3, ' kPa')} (experiment "
                     f"{g['P1_first_peak_exp'] / 1e3:.2f}, goal within 25 % of 11.2), its "
                     f"mean over the 0.1 s after arrival "
                     f"{figure(g['P1_impact_mean'], '.2f', 1e-3, ' kPa')} "
                     f"(experiment {g['P1_impact_mean_exp'] / 1e3:.2f}); "
                     f"H2 RMS {figure(g['H2_rms'], '.4f', unit=' m')}, H3 RMS "
                     f"{figure(g['H3_rms'], '.4f', unit=' m')} (goal < 0.03)")
        pw, ew = (info["sensors"]["P1"][k]["first_peak_windowed"] for k in ("psph",
                                                                             "experiment"))
        lines.append("P1's first peak averaged over " + ", ".join(
            f"{w}: {figure(pw[w], '.2f', 1e-3, ' kPa')} (experiment {ew[w] / 1e3:.2f})"
            for w in pw))
        lines.append(f"fluid particles through a wall or into the box: {info['outside_tank']}; "
                     f"beside the tank, thrown over a wall's top: {info['over_wall']}; "
                     f"that left the domain (removed from the run, e.g. spray thrown over the "
                     f"open tank's walls): {info['left_domain']}")
        report = "\n".join(lines)
        print(report)
        writes = self.solver is None or not self.solver.disable_output
        if writes:
            name = "sensors.txt"
            if unrecorded and os.path.exists(os.path.join(self.output_dir, name)):
                # never replace the run's report by a poorer one
                name = "sensors_post.txt"
                print("kept the run's sensors.txt (it has the leading edge's arrivals, "
                      f"which this output lacks); this report: {name}")
            with open(self.product_path(name), "w") as fh:
                fh.write(report + "\n")
        line = (f"dam_break_3d dx={self.dx:g} particles={info['particles']} "
                f"t={info['t']:.4g}: P1 arrival {figure(g['P1_arrival'], '.3f', unit=' s')} (exp "
                f"{g['P1_arrival_exp']:.3f}), P1 first peak "
                f"{figure(g['P1_first_peak'], '.2f', 1e-3, ' kPa')} "
                f"(exp {g['P1_first_peak_exp'] / 1e3:.2f}), "
                f"H2 RMS {figure(g['H2_rms'], '.4f', unit=' m')}, "
                f"H3 RMS {figure(g['H3_rms'], '.4f', unit=' m')}, outside {info['outside_tank']}, "
                f"over {info['over_wall']}, left {info['left_domain']}, "
                f"wall={info['wall_time']:.1f}s{self.wall_note(spec='.1f')} "
                f"{self.steps_note(info['steps'])} ranks={info['nprocs']}")
        self.report(info, line)
        if not self.options.no_plot and writes:
            self._plot(series)

    def _plot(self, series):
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        exp = load_experiment()
        others = []
        for item in self.options.compare or []:
            label, sep, path = item.rpartition("=")  # a label may hold "="
            if not sep or not label or not path:
                raise ValueError(f"--compare {item!r}: give LABEL=PATH (a probe series "
                                 "file or a run's output directory)")
            others.append((label, read_probes(path)))
        fig, axes = plt.subplots(len(PLOTTED), 1, figsize=(8, 2.0 * len(PLOTTED)), sharex=True)
        runs = [*others, (f"psph dx = {self.dx:g}, {self.options.wall} walls", series)]
        for ax, name in zip(axes, PLOTTED):
            scale, unit = (1e-3, "kPa") if name.startswith("P") else (1.0, "m")
            ax.plot(exp["t"], exp[name] * scale, "k-", lw=0.7, label="experiment (MARIN)")
            off_scale = []
            # A pressure axis ends at 2.5 times the experiment's peak: a
            # spike above it is named, not allowed to flatten the rest.
            top = 2.5 * float(np.max(exp[name][exp["t"] <= T_END])) * scale \
                if name.startswith("P") else math.inf
            for k, (label, run) in enumerate(runs):
                v = np.nan_to_num(run[name]) * scale
                ax.plot(run["t"], v, "-", lw=0.9 if k == len(runs) - 1 else 0.7, label=label)
                if v.size and v.max() > top:
                    off_scale.append(f"{label}: peak {v.max():.3g} {unit} at "
                                     f"t = {run['t'][np.argmax(v)]:.3f} s")
            if off_scale:
                ax.set_ylim(-0.05 * top, top)
                ax.text(0.99, 0.5, "off scale: " + "; ".join(off_scale), ha="right",
                        va="center", transform=ax.transAxes, fontsize=7)
            ax.set_ylabel(f"{name} [{unit}]")
            ax.grid(alpha=0.3)
        axes[0].legend(loc="upper right", fontsize=8)
        axes[-1].set_xlabel("t [s]")
        axes[-1].set_xlim(0, T_END)
        print(f"plot: {self.save_figure(fig, 'probes.png')}")


if __name__ == "__main__":
    app = DamBreak3D()
    app.run()
    app.post_process(app.info_filename)
