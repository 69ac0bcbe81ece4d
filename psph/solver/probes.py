r"""Probes and gauges: measurements at points and along lines, during a run.

A :class:`PressureProbe` reads the fluid's pressure at a point with the
Shepard-normalised SPH interpolation

.. math::

    p(\mathbf{x}) = \frac{\sum_j p_j V_j W(|\mathbf{x} - \mathbf{x}_j|, h_j)}
                         {\sum_j V_j W(|\mathbf{x} - \mathbf{x}_j|, h_j)},
    \qquad V_j = m_j / \rho_j,

over the particles of the probe's arrays (the fluid; not the walls). The
denominator is the interpolated *fluid fraction* :math:`\phi(\mathbf{x})`:
about 1 inside the fluid, 1/2 on a free surface or a wall face, 0 in air.

A :class:`WaterLevelGauge` samples :math:`\phi` at evenly spaced points on a
vertical line (``y`` in 2D, ``z`` in 3D) and reads the height of the free
surface as the highest point where :math:`\phi` crosses 1/2 (linear
interpolation between the two samples around the crossing). Spray thinner
than about a smoothing length above the surface does not reach 1/2 and is
not counted; a separated sheet that does is (the highest crossing wins).

Dry rules (never a division by zero):

* a pressure probe whose fluid fraction is below its ``dry_fraction``
  (default 0.1: less than a tenth of the kernel support holds fluid) reads
  ``NaN``; its ``<name>_fraction`` column says how wet it was;
* a gauge along which :math:`\phi` never reaches 1/2 reads the bottom of its
  line (no water); one whose top sample is still wet reads its top.

Each probe point sums over its own neighbourhood only: the particles near
the probes are binned once per sample in a grid of cells one kernel reach
wide, and each point reads the cells around it, so the cost grows with the
particles near the probes, not with all particles times the points. The
kernel is the run's kernel class, compiled
(:func:`psph.codegen.kernel_values.kernel_values`): any kernel, a user's
too, gives the same :math:`W` as the particle loops.

Under MPI every rank sums the terms of its own (real) particles and one
allreduce adds the partial sums of all probes, so the result is the serial
one up to the order of the additions. Periodic axes of the run's
:class:`~psph.base.nnps.DomainManager` use minimum-image distances.

The series is recorded after every step that crosses a multiple of the
``interval`` (in simulated time; ``interval=0`` records every step) and is
written, one flushed row per sample, to ``<output_dir>/<fname>_probes.csv``
(``#`` comment lines describing the probes, then a header row
``iteration,t,...``). A restart from an output file keeps the rows up to
that file's iteration and continues from there: no duplicates, no gaps
(the output file records how many samples were taken, and a restart whose
series lacks some says so). :func:`read_probes` reads a series in one call.

From an application::

    from psph.solver.probes import PressureProbe, ProbeRecorder, WaterLevelGauge

    class MyScene(Application):
        def create_probes(self):
            return ProbeRecorder([PressureProbe("P1", (3.99, 0.05)),
                                  WaterLevelGauge("H1", 0.5, bottom=0.0, top=2.0)],
                                 interval=1e-3)
"""

from __future__ import annotations

import functools
import logging
import math
import os
import re
from typing import Any, Iterable, Sequence, cast

import numpy as np

from ..base.read_only import reads_only
from ..codegen.kernel_values import kernel_values

logger = logging.getLogger("psph")

#: the file name of a run's series: ``<fname>_probes.csv``
SUFFIX = "_probes.csv"

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-]*$")
_RESERVED = {"iteration", "t"}


def series_filename(output_dir: str, fname: str) -> str:
    """The path of the probe series of run ``fname`` in ``output_dir``."""
    return os.path.join(output_dir, f"{fname}{SUFFIX}")


# -- the sensors ----------------------------------------------------------------------


def _check_name(name: str) -> str:
    if not isinstance(name, str) or not _NAME.match(name) or name in _RESERVED:
        raise ValueError(f"probe name {name!r} is not allowed: use letters, digits, '_', "
                         "'.', '-' (not starting with a digit), and not 't' or 'iteration'")
    return name


class PressureProbe:
    r"""The fluid's pressure at a point (Shepard-normalised SPH interpolation),
    or averaged over a sensor's face.

    A real pressure sensor reads the mean pressure over its face. With
    ``diameter`` and ``normal`` the probe averages over a disc of that
    diameter centred on ``point`` and normal to ``normal`` (the wall's
    normal): :math:`\bar p = \sum_k a_k p_k / \sum_k a_k` over points
    :math:`k` of the face with area weights :math:`a_k`, where
    :math:`p_k` is the interpolated pressure at point :math:`k` and a point
    whose fluid fraction is below ``dry_fraction`` contributes 0 (the
    ambient pressure: a half-wet face reads half the load). In 2D the face
    is a segment across the disc and :math:`a_k` the disc's chord at
    :math:`k` (the flow is uniform along the third axis); in 3D points on
    rings of equal area. The fraction column is the face's mean fluid
    fraction, and the probe reads NaN only when the whole face is dry.

    Parameters
    ----------
    name
        Column name in the series (e.g. ``"P1"``).
    point
        The point, ``dim`` coordinates (a 2D probe ``(x, y)``, 3D ``(x, y, z)``).
    arrays
        The particle arrays interpolated (default ``("fluid",)``).
    dry_fraction
        The probe reads NaN when the interpolated fluid fraction is below this.
    diameter
        The sensor face's diameter (None: a point probe).
    normal
        The face's normal (``dim`` components, any length), needed with
        ``diameter``.
    samples
        Points across the face's diameter (2D), or rings (3D, 8 points each).
    """

    kind = "pressure"

    def __init__(self, name: str, point: Sequence[float], arrays: Sequence[str] = ("fluid",),
                 dry_fraction: float = 0.1, diameter: float | None = None,
                 normal: Sequence[float] | None = None, samples: int = 8) -> None:
        self.name = _check_name(name)
        self.point = tuple(float(c) for c in point)
        self.arrays = tuple(arrays)
        if not 0.0 < dry_fraction < 1.0:
            raise ValueError(f"pressure probe {name!r}: dry_fraction must be in (0, 1), "
                             f"got {dry_fraction!r}")
        self.dry_fraction = float(dry_fraction)
        self.diameter = None if diameter is None else float(diameter)
        self.normal: tuple[float, ...] | None = None
        if self.diameter is not None:
            if not self.diameter > 0.0:
                raise ValueError(f"pressure probe {name!r}: diameter must be > 0, got "
                                 f"{diameter!r}")
            n = np.asarray(normal if normal is not None else [], dtype=np.float64)
            if n.size != len(self.point) or not np.linalg.norm(n) > 0.0:
                raise ValueError(f"pressure probe {name!r}: a face of diameter {diameter!r} "
                                 f"needs a nonzero normal of {len(self.point)} components, "
                                 f"got {normal!r}")
            self.normal = tuple(float(c) for c in n / np.linalg.norm(n))
            if samples < 1:
                raise ValueError(f"pressure probe {name!r}: samples must be >= 1, got "
                                 f"{samples!r}")
        self.samples = int(samples)
        self._weights = np.ones(1)

    def columns(self) -> list[str]:
        return [self.name, f"{self.name}_fraction"]

    def points(self, dim: int) -> np.ndarray:
        if len(self.point) != dim:
            raise ValueError(f"pressure probe {self.name!r}: point {self.point} has "
                             f"{len(self.point)} coordinates, the run is {dim}D")
        if self.diameter is None or self.normal is None:
            out = np.zeros((1, 3))
            out[0, :dim] = self.point
            self._weights = np.ones(1)
            return out
        offsets, self._weights = face_points(self.normal, self.diameter, self.samples)
        out = np.zeros((len(offsets), 3))
        out[:, :dim] = np.asarray(self.point) + offsets
        return out

    def reading(self, phi: np.ndarray, p_sum: np.ndarray) -> list[float]:
        a = self._weights
        wet = phi >= self.dry_fraction
        f = float(np.dot(a, phi) / a.sum())
        if not wet.any():
            return [math.nan, f]
        p = np.where(wet, p_sum / np.where(wet, phi, 1.0), 0.0)
        return [float(np.dot(a, p) / a.sum()), f]

    def describe(self) -> str:
        face = "" if self.diameter is None else \
            f", averaged over a face of diameter {self.diameter:g} normal to {self.normal}"
        return (f"{self.name}: pressure [Pa] at {self.point}{face} from arrays "
                f"{','.join(self.arrays)} (NaN when fluid fraction < {self.dry_fraction:g})")


def face_points(normal: Sequence[float], diameter: float, samples: int
                ) -> tuple[np.ndarray, np.ndarray]:
    """Points of a sensor's circular face (offsets from its centre) and their
    area weights: in 2D ``samples`` points evenly across the diameter,
    perpendicular to ``normal``, weighted by the disc's chord there; in 3D
    ``samples`` rings of equal area, 8 points each, equal weights."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    radius = 0.5 * diameter
    if n.size == 2:
        tangent = np.array([-n[1], n[0]])
        s = radius * ((2.0 * np.arange(samples) + 1.0) / samples - 1.0)
        return s[:, None] * tangent[None, :], np.sqrt(1.0 - (s / radius) ** 2)
    # two unit vectors across a 3D face
    t1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    r = radius * np.sqrt((np.arange(samples) + 0.5) / samples)
    angle = 2.0 * np.pi * np.arange(8) / 8.0
    rr, aa = np.meshgrid(r, angle, indexing="ij")
    offsets = (rr * np.cos(aa)).reshape(-1, 1) * t1 + (rr * np.sin(aa)).reshape(-1, 1) * t2
    return offsets, np.ones(len(offsets))


class WaterLevelGauge:
    """The height of the free surface above a point (along a vertical line).

    Parameters
    ----------
    name
        Column name in the series (e.g. ``"H1"``).
    position
        The line's horizontal position: ``x`` in 2D, ``(x, y)`` in 3D.
    bottom, top
        The line's ends on the vertical axis (``y`` in 2D, ``z`` in 3D).
    spacing
        Distance between samples on the line (default: a quarter of the
        smallest smoothing length of the arrays, set when the run starts).
    arrays
        The particle arrays that count as water (default ``("fluid",)``).
    """

    kind = "level"

    def __init__(self, name: str, position: float | Sequence[float], bottom: float,
                 top: float, spacing: float | None = None,
                 arrays: Sequence[str] = ("fluid",)) -> None:
        self.name = _check_name(name)
        pos = (cast(float, position),) if np.isscalar(position) else \
            tuple(cast(Sequence[float], position))
        self.position = tuple(float(c) for c in pos)
        self.bottom, self.top = float(bottom), float(top)
        if not self.top > self.bottom:
            raise ValueError(f"water-level gauge {name!r}: top {top!r} must be above "
                             f"bottom {bottom!r}")
        if spacing is not None and not spacing > 0:
            raise ValueError(f"water-level gauge {name!r}: spacing must be > 0, got "
                             f"{spacing!r}")
        self.spacing = None if spacing is None else float(spacing)
        self.arrays = tuple(arrays)
        self._z: np.ndarray | None = None

    def columns(self) -> list[str]:
        return [self.name]

    def heights(self) -> np.ndarray:
        if self._z is None:
            raise RuntimeError(f"water-level gauge {self.name!r}: spacing not set")
        return self._z

    def set_spacing(self, default: float) -> None:
        ds = self.spacing if self.spacing is not None else default
        n = max(2, int(math.ceil((self.top - self.bottom) / ds)) + 1)
        self._z = np.linspace(self.bottom, self.top, n)

    def points(self, dim: int) -> np.ndarray:
        if len(self.position) != dim - 1:
            raise ValueError(f"water-level gauge {self.name!r}: position {self.position} "
                             f"has {len(self.position)} coordinates, a {dim}D run needs "
                             f"{dim - 1} (the horizontal ones)")
        z = self.heights()
        out = np.zeros((len(z), 3))
        out[:, :dim - 1] = self.position
        out[:, dim - 1] = z
        return out

    def reading(self, phi: np.ndarray, p_sum: np.ndarray) -> list[float]:
        return [surface_height(self.heights(), phi)]

    def describe(self) -> str:
        z = self.heights()
        return (f"{self.name}: water level [m] along the vertical line at {self.position}"
                f" from {self.bottom:g} to {self.top:g} (every {z[1] - z[0]:.4g}),"
                f" arrays {','.join(self.arrays)}: highest crossing of fluid fraction 0.5;"
                f" {self.bottom:g} when dry")


def surface_height(z: np.ndarray, phi: np.ndarray, threshold: float = 0.5) -> float:
    """The highest height where ``phi`` (sampled at increasing ``z``) crosses
    ``threshold`` from above: linear interpolation between the last wet
    sample and the one above it; ``z[0]`` when no sample is wet, ``z[-1]``
    when the top one is."""
    wet = np.flatnonzero(phi >= threshold)
    if wet.size == 0:
        return float(z[0])
    k = int(wet[-1])
    if k == len(z) - 1:
        return float(z[-1])
    f0, f1 = float(phi[k]), float(phi[k + 1])
    s = (f0 - threshold) / (f0 - f1)  # f0 >= threshold > f1
    return float(z[k] + s * (z[k + 1] - z[k]))


# -- sums over particles --------------------------------------------------------------


def _images(coords: np.ndarray, periodic: Sequence[float | None], dim: int) -> np.ndarray:
    """The particles' coordinates with one image on each side along every
    periodic axis (so that a probe near a periodic boundary sees the
    particles across it); row ``r`` of the result is particle ``r % n``."""
    for a in range(dim):
        period = periodic[a] if a < len(periodic) else None
        if period:
            shifted = [coords.copy() for _ in range(3)]
            shifted[1][:, a] -= period
            shifted[2][:, a] += period
            coords = np.concatenate(shifted)
    return coords


@functools.lru_cache(maxsize=None)
def _cell_offsets(dim: int) -> np.ndarray:
    """The offsets of the 3^dim cells around a cell (and itself), one a row
    (made once: a sample runs every step)."""
    offsets = np.stack(np.meshgrid(*[np.arange(-1, 2)] * dim, indexing="ij"), -1)
    offsets = offsets.reshape(-1, dim)
    offsets.flags.writeable = False
    return offsets


def _pairs(points: np.ndarray, coords: np.ndarray, cell: float, dim: int
           ) -> tuple[np.ndarray, np.ndarray]:
    """Candidate (point, particle row) pairs: the particles in the cells of
    side ``cell`` around each point's cell (a cell grid over the points'
    neighbourhoods only: the cost is the particles near the probes, not all
    of them times the points)."""
    pc = np.floor(points[:, :dim] / cell).astype(np.int64)
    lo = pc.min(axis=0) - 1
    shape = pc.max(axis=0) + 2 - lo
    # a box around the points first: cheap, and most particles are far (axis
    # by axis: numpy's all() along a row of two or three is some 50 times
    # slower than these few passes over columns)
    low, high = lo * cell, (lo + shape) * cell
    inside = (coords[:, 0] >= low[0]) & (coords[:, 0] < high[0])
    for a in range(1, dim):
        inside &= (coords[:, a] >= low[a]) & (coords[:, a] < high[a])
    rows = np.flatnonzero(inside)
    if rows.size == 0:  # (a dry probe: no particle near any point)
        return rows, rows
    qc = np.minimum(np.maximum(np.floor(coords[rows] / cell).astype(np.int64) - lo, 0),
                    shape - 1)
    keys = np.ravel_multi_index(tuple(qc.T), tuple(shape))
    order = np.argsort(keys, kind="stable")
    rows, keys = rows[order], keys[order]
    # the 3^dim cells around each point, as keys
    offsets = _cell_offsets(dim)
    around = (pc - lo)[:, None, :] + offsets[None, :, :]
    near = np.ravel_multi_index(tuple(around.reshape(-1, dim).T), tuple(shape))
    start = np.searchsorted(keys, near, side="left")
    count = np.searchsorted(keys, near, side="right") - start
    total = int(count.sum())
    point = np.repeat(np.repeat(np.arange(len(points)), offsets.shape[0]), count)
    # rows start[c], ..., start[c] + count[c] - 1 of each cell c, concatenated
    first = np.repeat(start - np.cumsum(count) + count, count)
    return point, rows[first + np.arange(total)]


def fluid_sums(points: np.ndarray, arrays: Iterable[Any], kernel: Any, dim: int,
               periodic: Sequence[float | None] = (None, None, None),
               prop: str = "p") -> tuple[np.ndarray, np.ndarray]:
    r""":math:`\sum_j V_j W_j` and :math:`\sum_j V_j W_j q_j` at ``points``
    (``(k, 3)``) over the real particles of ``arrays``, ``q`` the property
    ``prop``, :math:`W_j = W(|\mathbf{x} - \mathbf{x}_j|, h_j)`.
    ``periodic[a]`` is the period of axis ``a`` (None if not periodic).
    Each point sums over its own neighbourhood (a cell grid of the kernel's
    reach), with the kernel class's ``kernel`` method."""
    k = len(points)
    phi = np.zeros(k)
    qsum = np.zeros(k)
    axes = ("x", "y", "z")[:dim]
    for pa in arrays:
        n = pa.num_real_particles
        if n == 0:
            continue
        props = pa.properties
        h = props["h"][:n]
        reach = kernel.radius_scale * float(h.max())
        coords = _images(np.stack([props[ax][:n] for ax in axes], axis=1), periodic, dim)
        point, row = _pairs(points, coords, reach, dim)
        if point.size == 0:
            continue
        d = points[point, :dim] - coords[row]
        r = np.sqrt(np.einsum("ij,ij->i", d, d))
        j = row % n
        within = r < kernel.radius_scale * h[j]
        point, j, r = point[within], j[within], r[within]
        vw = kernel_values(kernel, r, h[j]) * props["m"][:n][j] / props["rho"][:n][j]
        phi += np.bincount(point, weights=vw, minlength=k)
        qsum += np.bincount(point, weights=vw * props[prop][:n][j], minlength=k)
    return phi, qsum


# -- the recorder ---------------------------------------------------------------------


class ProbeSeries(dict):
    """A read series: column name -> numpy array (``'iteration'``, ``'t'``,
    then the probes' columns), with :attr:`comments` (the file's ``#`` lines)
    and :attr:`names` (the probes, in order)."""

    comments: list[str]
    names: list[str]

    @property
    def t(self) -> np.ndarray:
        return self["t"]


def _parse(path: str) -> tuple[list[str], list[str], list[list[str]]]:
    """Comments, header and the complete rows of a series file (a last row
    cut short by a crash is dropped)."""
    comments, header, rows = [], None, []
    with open(path) as fh:
        text = fh.read()
    lines = text.split("\n")
    complete = lines[:-1] if not text.endswith("\n") else lines
    for line in complete:
        if not line:
            continue
        if line.startswith("#"):
            comments.append(line)
        elif header is None:
            header = line.split(",")
        else:
            cells = line.split(",")
            if len(cells) == len(header):
                rows.append(cells)
    if header is None:
        raise ValueError(f"probe series {path!r} has no header row")
    return comments, header, rows


def read_probes(path: str, fname: str | None = None) -> ProbeSeries:
    """Read a probe series: a ``*_probes.csv`` file, or the output directory
    of a run (its one series, or that of run ``fname``)."""
    if os.path.isdir(path):
        if fname is not None:
            path = series_filename(path, fname)
        else:
            found = sorted(f for f in os.listdir(path) if f.endswith(SUFFIX))
            if len(found) != 1:
                raise FileNotFoundError(f"{path!r} holds {len(found)} probe series "
                                        f"({found}); pass fname= or the file")
            path = os.path.join(path, found[0])
    comments, header, rows = _parse(path)
    data = np.array(rows, dtype=np.float64).reshape(len(rows), len(header))
    out = ProbeSeries()
    for j, col in enumerate(header):
        out[col] = data[:, j].astype(np.int64) if col == "iteration" else data[:, j]
    out.comments = comments
    out.names = [c for c in header[2:] if not c.endswith("_fraction")]
    return out


def _write_atomic(path: str, text: str) -> None:
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)


class ProbeRecorder:
    """Record probes and gauges at a set interval during a run.

    Parameters
    ----------
    probes
        :class:`PressureProbe` and :class:`WaterLevelGauge` objects (unique names).
    interval
        Simulated time between samples: a sample is taken after each step
        that crosses a multiple of it (0: after every step).
    """

    def __init__(self, probes: Sequence[Any], interval: float = 0.0) -> None:
        self.probes = list(probes)
        if not self.probes:
            raise ValueError("ProbeRecorder: no probes given")
        seen: set[str] = set()
        for pr in self.probes:
            for col in pr.columns():
                if col in seen:
                    raise ValueError(f"probe name {col!r} is used twice")
                seen.add(col)
        if not interval >= 0:
            raise ValueError(f"ProbeRecorder: interval must be >= 0, got {interval!r}")
        self.interval = float(interval)
        self.columns = ["iteration", "t"] + [c for pr in self.probes for c in pr.columns()]
        self.path: str | None = None
        self.rows: list[list[float]] = []
        self.samples = 0
        self._fh: Any = None
        self._solver: Any = None
        self._last_t = 0.0
        self._periodic: tuple[float | None, ...] = (None, None, None)

    # -- set-up --------------------------------------------------------------------
    def attach(self, solver: Any, domain: Any = None, restart_file: str | None = None,
               restart_state: dict | None = None) -> None:
        """Check the probes against the run, prepare the series file and
        record after each step from now on (collective under MPI).

        ``domain`` is the run's periodic DomainManager if any;
        ``restart_file``/``restart_state`` the output file the run restarts
        from and its solver data.
        """
        self._solver = solver
        dim = solver.dim
        comm = solver.comm
        names = {pa.name: pa for pa in solver.particles}
        for pr in self.probes:
            for a in pr.arrays:
                if a not in names:
                    raise ValueError(f"probe {pr.name!r} reads particle array {a!r}, "
                                     f"which the run does not have ({sorted(names)})")
        if domain is None and solver.parallel_manager is not None:
            domain = getattr(solver.parallel_manager, "domain", None)
        if domain is not None and getattr(domain, "periodic", None) is not None:
            self._periodic = tuple(float(domain.lengths[a]) if domain.periodic[a] else None
                                   for a in range(3))
        lo, hi, hmin = self._extent(solver, comm)
        for pr in self.probes:
            if isinstance(pr, WaterLevelGauge):
                pr.set_spacing(0.25 * hmin)
        self._check_inside(lo, hi, dim)
        self._points = [pr.points(dim) for pr in self.probes]
        self._last_t = float(solver.t)
        self.samples = 0
        self.rows = []
        error = None
        if solver.disable_output:
            self.path = None
        else:
            self.path = series_filename(solver.output_directory, solver.fname)
            if solver.rank == 0:
                try:
                    self._prepare_file(solver, restart_file, restart_state)
                except (OSError, ValueError) as exc:
                    error = f"{type(exc).__name__}: {exc}"
        if comm is not None:
            error = comm.bcast(error, root=0)
            self.samples = comm.bcast(self.samples, root=0)
            self.rows = comm.bcast(self.rows, root=0)  # the kept rows of a restart
        if error is not None:
            raise ValueError(error)
        solver.add_post_step_callback(self.after_step)
        hooks = getattr(solver, "state_hooks", None)
        if hooks is not None:
            hooks.append(lambda: {"probe_samples": self.samples})

    def _extent(self, solver: Any, comm: Any) -> tuple[np.ndarray, np.ndarray, float]:
        """The box of all real particles of the run and the smallest h of the
        probes' arrays (global)."""
        dim = solver.dim
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        used = {a for pr in self.probes for a in pr.arrays}
        hmin, reach = np.inf, 0.0
        for pa in solver.particles:
            n = pa.num_real_particles
            if n == 0:
                continue
            for a, ax in enumerate(("x", "y", "z")[:dim]):
                c = pa.properties[ax][:n]
                lo[a] = min(lo[a], float(c.min()))
                hi[a] = max(hi[a], float(c.max()))
            h = pa.properties["h"][:n]
            reach = max(reach, solver.kernel.radius_scale * float(h.max()))
            if pa.name in used:
                hmin = min(hmin, float(h.min()))
        if comm is not None:
            lo = comm.allreduce(lo, "min")
            hi = comm.allreduce(hi, "max")
            hmin = float(comm.allreduce(np.float64(hmin), "min"))
            reach = float(comm.allreduce(np.float64(reach), "max"))
        # the particles' reach counts as inside (a probe on a wall's face, a
        # gauge from the bed)
        lo[:dim] -= reach
        hi[:dim] += reach
        if not math.isfinite(hmin):
            raise ValueError("probes: the arrays they read hold no particles "
                             f"({sorted(used)})")
        return lo, hi, hmin

    def _check_inside(self, lo: np.ndarray, hi: np.ndarray, dim: int) -> None:
        box = " x ".join(f"[{lo[a]:.6g}, {hi[a]:.6g}]" for a in range(dim))
        for pr in self.probes:
            if isinstance(pr, WaterLevelGauge):
                coords = list(pr.position) + [pr.bottom]
                what = (f"water-level gauge {pr.name!r} at {pr.position} (bottom "
                        f"{pr.bottom:g})")
            else:
                coords = list(pr.point)
                what = f"pressure probe {pr.name!r} at {pr.point}"
            if len(coords) != dim:
                pr.points(dim)  # raises the message about the coordinates
            outside = [a for a in range(dim) if self._periodic[a] is None
                       and not lo[a] <= coords[a] <= hi[a]]
            if outside:
                raise ValueError(f"{what} lies outside the domain {box} (the box of "
                                 "all particles, grown by the kernel's reach)")

    def _prepare_file(self, solver: Any, restart_file: str | None,
                      restart_state: dict | None) -> None:
        assert self.path is not None  # (output is on)
        os.makedirs(solver.output_directory, exist_ok=True)
        header = ",".join(self.columns)
        comments = ["# psph probe series: one row per sample, taken after each step "
                    f"crossing a multiple of interval = {self.interval:g} s",
                    f"# kernel {solver.kernel!r}, dim {solver.dim}"]
        comments += [f"# {pr.describe()}" for pr in self.probes]
        kept: list[str] = []
        if solver.restarted:
            source: str | None = self.path
            if not os.path.exists(self.path) and restart_file:
                # restarting into a new directory: continue the old series
                old = os.path.dirname(os.path.abspath(restart_file))
                cands = [os.path.join(old, f) for f in os.listdir(old) if f.endswith(SUFFIX)]
                source = series_filename(old, solver.fname) if series_filename(
                    old, solver.fname) in cands else (cands[0] if len(cands) == 1 else None)
            if source is not None and os.path.exists(source):
                _, old_header, rows = _parse(source)
                if old_header != self.columns:
                    raise ValueError(
                        f"probe series {source!r} has columns {old_header}, the run's "
                        f"probes give {self.columns}: restart into another directory or "
                        "keep the probes")
                kept = [",".join(r) for r in rows if int(r[0]) <= solver.iteration]
                self.rows = [[float(c) for c in r] for r in rows
                             if int(r[0]) <= solver.iteration]
            expected = None if restart_state is None else restart_state.get("probe_samples")
            if expected is not None and int(expected) != len(kept):
                found = (f"the series {source} has {len(kept)}" if source is not None
                         and os.path.exists(source) else "no probe series was found in "
                         "the output directory or beside the restart file, so this run's "
                         "has none")
                logger.warning("probe series: the restart file %s recorded %d samples but "
                               "%s up to iteration %d: the series has a gap", restart_file,
                               int(expected), found, solver.iteration)
        self.samples = len(kept)
        _write_atomic(self.path, "\n".join(comments + [header] + kept) + "\n")
        self._fh = open(self.path, "a")

    # -- sampling ------------------------------------------------------------------
    def _slot(self, t: float) -> int:
        return math.floor(t / self.interval + 1e-9)

    @reads_only
    def after_step(self, solver: Any) -> None:
        """Sample if this step crossed a multiple of the interval (collective).
        Only reads the particles (enforced): under MPI the domain updates stay
        cut to what a step leaves stale."""
        t = float(solver.t)
        due = self.interval == 0 or self._slot(t) > self._slot(self._last_t)
        self._last_t = t
        if due:
            self.sample(solver)

    def measure(self, solver: Any) -> list[float]:
        """The probes' readings now, in column order (collective under MPI)."""
        arrays = {pa.name: pa for pa in solver.particles}
        # one pass over the particles for all the probes that read the same arrays
        sums: list[Any] = [None] * len(self.probes)
        for names in dict.fromkeys(pr.arrays for pr in self.probes):
            which = [i for i, pr in enumerate(self.probes) if pr.arrays == names]
            pts = np.concatenate([self._points[i] for i in which])
            phi, ps = fluid_sums(pts, [arrays[a] for a in names], solver.kernel,
                                 solver.dim, self._periodic)
            start = 0
            for i in which:
                k = len(self._points[i])
                sums[i] = np.concatenate([phi[start:start + k], ps[start:start + k]])
                start += k
        flat = np.concatenate(sums)
        if solver.comm is not None and solver.comm.size > 1:
            flat = solver.comm.allreduce(flat, "sum")
        out: list[float] = []
        start = 0
        for pr, pts in zip(self.probes, self._points):
            k = len(pts)
            out += pr.reading(flat[start:start + k], flat[start + k:start + 2 * k])
            start += 2 * k
        return out

    def sample(self, solver: Any) -> None:
        """Take one sample now and append it to the series."""
        row = [float(solver.iteration), float(solver.t)] + self.measure(solver)
        self.rows.append(row)
        self.samples += 1
        if self._fh is not None:
            cells = [str(int(row[0]))] + [repr(v) for v in row[1:]]
            self._fh.write(",".join(cells) + "\n")
            self._fh.flush()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def series(self) -> ProbeSeries:
        """This run's series so far (every rank holds it)."""
        data = np.array(self.rows, dtype=np.float64).reshape(len(self.rows),
                                                             len(self.columns))
        out = ProbeSeries()
        for j, col in enumerate(self.columns):
            out[col] = data[:, j].astype(np.int64) if col == "iteration" else data[:, j]
        out.comments = []
        out.names = [pr.name for pr in self.probes]
        return out
