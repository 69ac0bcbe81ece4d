"""Simple geometries of particles (PySPH's ``pysph.tools.geometry``).

Each ``get_*`` function returns coordinate arrays (``x, y`` in 2D, ``x, y, z``
in 3D) of a lattice of spacing ``dx``, in the same order as PySPH's function
of the same name, so a ported scene gets the same particles with the same
ids. ``rotate``, ``translate`` and ``extrude`` transform coordinates;
``remove_overlap_particles`` removes the particles of one array that sit
within ``dx_solid`` of another's, ``remove_repeated_points`` the repeats of
a point cloud. The NACA generators fill 4- and 5-digit airfoils (and
rectangular wings) with particles. ``box_wall_normals`` (psph's own) gives
the wall normals of an open 2D tank.

>>> import numpy as np
>>> from psph.tools.geometry import box_wall_normals
>>> box_wall_normals(np.array([-0.5, 0.5]), np.array([0.5, -0.5]), width=1.0)[:, :2]
array([[1., 0.],
       [0., 1.]])

``get_packed_periodic_packed_particles`` packs particles in a periodic box
(:mod:`psph.tools.packer`). Not here (PySPH has them): the packing around
bodies (``get_packed_2d_particles_from_surface_*``,
``get_packed_3d_particles_from_surface_file``,
``create_fluid_around_packing``).
"""

from __future__ import annotations

import math
import os
from typing import Any, Sequence

import numpy as np

__all__ = [
    "distance", "distance_2d", "matrix_exp", "extrude", "translate", "rotate",
    "get_2d_wall", "get_2d_tank", "get_2d_circle", "get_2d_hollow_circle",
    "get_3d_hollow_cylinder", "get_2d_block", "get_3d_sphere", "get_3d_block",
    "find_overlap_particles", "remove_overlap_particles", "remove_repeated_points",
    "get_4digit_naca_airfoil", "get_5digit_naca_airfoil", "get_naca_wing",
    "box_wall_normals", "get_packed_periodic_packed_particles",
]

_ORIGIN2 = (0.0, 0.0)
_ORIGIN3 = (0.0, 0.0, 0.0)


def check_spacing(func: str, dx: Any) -> None:
    """An error naming ``func`` unless the spacing ``dx`` is a positive
    finite number: 0 divided by zero deep inside the lattice, a negative or
    NaN one failed in numpy with a message about sample counts, and neither
    said which argument was wrong. The value itself is used unchanged."""
    try:
        ok = math.isfinite(float(dx)) and float(dx) > 0.0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"{func}: the particle spacing dx must be a positive finite number, "
                         f"got {dx!r}")


#: the most points one helper makes unless told otherwise (a lattice of 10^8
#: points is 2.4 GB for its three coordinates, before the masks and copies)
MAX_POINTS = 10**8
#: the environment variable that overrides :data:`MAX_POINTS`
MAX_POINTS_VARIABLE = "PSPH_MAX_POINTS"


def max_points() -> int:
    """The most points a geometry helper makes: ``PSPH_MAX_POINTS`` when it
    is set, else :data:`MAX_POINTS` (which a script may raise)."""
    raw = os.environ.get(MAX_POINTS_VARIABLE, "").strip()
    if not raw:
        return int(MAX_POINTS)
    try:
        value = float(raw)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 1):
        raise ValueError(f"{MAX_POINTS_VARIABLE}={raw!r} must be a positive number of points")
    return int(value)


def check_point_count(func: str, dx: Any, count: float) -> None:
    """An error naming ``func``, ``dx`` and ``count`` when a lattice of
    ``count`` points (counted before anything is allocated; inf or NaN when a
    size is not finite) is more than :func:`max_points`: ``dx=1e-9`` in a
    unit tank asked for 10^18 points, which filled the memory or failed deep
    in numpy."""
    limit = max_points()
    if count <= limit:
        return
    what = (f"about {count:.3g} points ({8.0 * count / 2**30:.3g} GiB per coordinate)"
            if math.isfinite(count) else "no finite number of points (a size is not finite)")
    raise ValueError(f"{func}: the particle spacing dx={dx!r} would make {what}, more than "
                     f"the limit of {limit:.3g}; check dx and the sizes, or raise the limit "
                     f"({MAX_POINTS_VARIABLE}=N in the environment, or "
                     "psph.tools.geometry.MAX_POINTS = N)")


def _count(*factors: float) -> float:
    """The product of point counts along axes, in floating point (no
    overflow; NaN or inf stay so)."""
    out = 1.0
    for f in factors:
        out *= f
    return out


def _steps(span: float, dx: float) -> float:
    """``len(np.arange(a, a + span, dx))`` without making it."""
    n = float(span) / float(dx)
    return float(math.ceil(n)) if math.isfinite(n) else n


def distance(point1: Any, point2: Any = _ORIGIN3) -> float:
    """Euclidean distance between two points."""
    d = np.asarray(point1, dtype=float) - np.asarray(point2, dtype=float)
    return float(np.sqrt(np.sum(d * d)))


def distance_2d(point1: Any, point2: Any = _ORIGIN2) -> float:
    """Euclidean distance between two points of the plane."""
    return distance(point1, point2)


def matrix_exp(matrix: Any) -> np.ndarray:
    r"""The exponential :math:`e^A = \sum_k A^k / k!` of a square matrix
    (summed until a term is below :math:`10^{-16}` of the sum)."""
    a = np.asarray(matrix, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"matrix_exp: a square matrix is needed, got shape {a.shape}")
    result = np.eye(a.shape[0])
    term = np.eye(a.shape[0])
    k = 1
    while True:
        term = term @ a / k
        result = result + term
        norm = math.sqrt(float(np.sum(result * result)))
        if norm == 0.0 or math.sqrt(float(np.sum(term * term))) <= 1e-16 * norm:
            return result
        k += 1


def extrude(x: Any, y: Any, dx: float = 0.01, extrude_dist: float = 1.0,
            z_center: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Copies of the 2D points ``(x, y)`` on the planes
    ``z = z_center - extrude_dist/2, ... , z_center + extrude_dist/2`` (every
    ``dx``), one plane after the other."""
    check_spacing("extrude", dx)
    return _extrude(x, y, dx, extrude_dist, z_center, "extrude")


def _extrude(x: Any, y: Any, dx: float, extrude_dist: float, z_center: float, func: str
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    check_point_count(func, dx, _count(_steps(extrude_dist + dx / 2.0, dx), np.size(x)))
    z = np.arange(z_center - extrude_dist / 2.0, z_center + (extrude_dist + dx) / 2.0, dx)
    x, y = np.asarray(x), np.asarray(y)
    return np.tile(x, len(z)), np.tile(y, len(z)), np.repeat(z, len(x))


def translate(x: Any, y: Any, z: Any, x_translate: float = 0.0, y_translate: float = 0.0,
              z_translate: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The points moved by ``(x_translate, y_translate, z_translate)``."""
    return (np.asarray(x) + x_translate, np.asarray(y) + y_translate,
            np.asarray(z) + z_translate)


def rotate(x: Any, y: Any, z: Any, axis: Any = (0.0, 0.0, 1.0), angle: float = 90.0
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The points rotated by ``angle`` degrees about ``axis`` (through the
    origin), counter-clockwise looking down the axis."""
    axis = np.asarray(axis, dtype=float)
    n = float(np.linalg.norm(axis))
    if n == 0.0:
        raise ValueError("rotate: the axis is the zero vector")
    k = axis / n
    theta = math.radians(angle)
    # Rodrigues' formula: R = I + sin(t) K + (1 - cos(t)) K^2, K the cross matrix.
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    r = np.eye(3) + math.sin(theta) * kx + (1.0 - math.cos(theta)) * (kx @ kx)
    pts = np.vstack([np.asarray(x, dtype=float), np.asarray(y, dtype=float),
                     np.asarray(z, dtype=float)])
    out = r @ pts
    return out[0], out[1], out[2]


def get_2d_wall(dx: float = 0.01, center: Any = _ORIGIN2, length: float = 1.0,
                num_layers: int = 1, up: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """A wall along x centred at ``center``, ``num_layers`` rows of
    particles stacked up (``up``) or down from it."""
    check_spacing("get_2d_wall", dx)
    check_point_count("get_2d_wall", dx, _count(_steps(length + dx, dx), num_layers))
    x = np.arange(-length / 2.0, length / 2.0 + dx, dx) + center[0]
    sign = 1.0 if up else -1.0
    y = np.concatenate([np.full(len(x), center[1] + sign * i * dx) if i else
                        np.full(len(x), float(center[1])) for i in range(num_layers)])
    return np.tile(x, num_layers), y


def get_2d_tank(dx: float = 0.05, base_center: Any = _ORIGIN2, length: float = 1.0,
                height: float = 1.0, num_layers: int = 1, outside: bool = True,
                staggered: bool = False, top: bool = False
                ) -> tuple[np.ndarray, np.ndarray]:
    """An open tank (a base of ``length`` and two walls of ``height``) whose
    base is centred at ``base_center``: ``num_layers`` layers of particles,
    outside the ``length x height`` box (``outside``) or inside it;
    ``staggered`` shifts every other column by half a spacing; ``top``
    closes the tank."""
    check_spacing("get_2d_tank", dx)
    dy = dx
    layers_out = 1 if outside else 0
    if staggered:
        dx = dx / 2.0
    start = layers_out * (1 - num_layers) * dx
    end = layers_out * num_layers * dx + (1 - layers_out) * dx
    check_point_count("get_2d_tank", dy, _count(_steps(length + end - start, dx),
                                                _steps(height + end - start, dy)))
    # start + i * step (not np.arange's values, which accumulate the rounding
    # of its first step): the corner points at 0 must be exactly 0, as in
    # PySPH, for the "inside" test below.
    xs = start + dx * np.arange(len(np.arange(start, length + end, dx)))
    ys = start + dy * np.arange(len(np.arange(start, height + end, dy)))
    x = np.repeat(xs, len(ys)).reshape(len(xs), len(ys))
    y = np.tile(ys, len(xs)).reshape(len(xs), len(ys))
    lid = 0.0 if top else 10.0 * height
    if staggered:
        lid += dx
        y[1::2] += dx
    inset = 0.0 if outside else (num_layers - 1) * dx
    inside = (x > inset) & (x < length - inset) & (y > inset) & (y < height + lid - inset)
    keep = ~inside
    return x[keep] + base_center[0] - length / 2.0, y[keep] + base_center[1]


def _grid(r: float, n: int, dim: int) -> list[np.ndarray]:
    axis = np.linspace(-r, r, n)
    return [a.ravel() for a in np.meshgrid(*([axis] * dim), indexing="ij")]


def get_2d_circle(dx: float = 0.01, r: float = 0.5, center: Any = _ORIGIN2
                  ) -> tuple[np.ndarray, np.ndarray]:
    """A filled disc of radius ``r`` (the points of a square lattice within it)."""
    check_spacing("get_2d_circle", dx)
    return _circle(dx, r, center, "get_2d_circle")


def _circle(dx: float, r: float, center: Any, func: str) -> tuple[np.ndarray, np.ndarray]:
    check_point_count(func, dx, _count(*[2.0 * r / dx + 1.0] * 2))
    x, y = _grid(r, int(2.0 * r / dx) + 1, 2)
    keep = x * x + y * y <= r * r
    return x[keep] + center[0], y[keep] + center[1]


def get_2d_hollow_circle(dx: float = 0.01, r: float = 1.0, center: Any = _ORIGIN2,
                         num_layers: int = 2, inside: bool = True
                         ) -> tuple[np.ndarray, np.ndarray]:
    """A ring of ``num_layers`` layers inside (``inside``) or outside the
    circle of radius ``r``.

    As in PySPH, the ring is shifted by ``center[0]`` in *both* directions."""
    check_spacing("get_2d_hollow_circle", dx)
    return _hollow_circle(dx, r, center, num_layers, inside, "get_2d_hollow_circle")


def _hollow_circle(dx: float, r: float, center: Any, num_layers: int, inside: bool, func: str
                   ) -> tuple[np.ndarray, np.ndarray]:
    outer = r + dx * num_layers
    check_point_count(func, dx, _count(*[2.0 * outer / dx + 1.0] * 2))
    x, y = _grid(outer, int(2.0 * outer / dx) + 1, 2)
    r2 = x * x + y * y
    if inside:
        keep = (r2 <= r * r) & (r2 >= (r - num_layers * dx) ** 2)
    else:
        keep = (r2 >= r * r) & (r2 <= (r + num_layers * dx) ** 2)
    return x[keep] + center[0], y[keep] + center[0]


def get_3d_hollow_cylinder(dx: float = 0.01, r: float = 0.5, length: float = 1.0,
                           center: Any = _ORIGIN3, num_layers: int = 2, inside: bool = True
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A hollow cylinder along z (an extruded :func:`get_2d_hollow_circle`)
    with a closed base (a disc) at ``z = center[2] - length/2``."""
    func = "get_3d_hollow_cylinder"
    check_spacing(func, dx)
    xr, yr = _hollow_circle(dx, r, center[:2], num_layers, inside, func)
    xb, yb = _circle(dx, r, center[:2], func)
    check_point_count(func, dx, _count(_steps(length - dx / 2.0, dx), xr.size) + xb.size)
    x, y, z = _extrude(xr, yr, dx, length - dx, center[2] + dx / 2.0, func)
    zb = np.full(len(xb), center[2] - length / 2.0)
    return np.concatenate([x, xb]), np.concatenate([y, yb]), np.concatenate([z, zb])


def _block(dx: float, sizes: Sequence[float], center: Any, func: str) -> list[np.ndarray]:
    check_point_count(func, dx, _count(*[s / dx + 1.0 for s in sizes]))
    axes = [np.linspace(-s / 2.0, s / 2.0, int(s / dx) + 1) for s in sizes]
    grids = np.meshgrid(*axes, indexing="ij")
    return [g.ravel() + c for g, c in zip(grids, center)]


def get_2d_block(dx: float = 0.01, length: float = 1.0, height: float = 1.0,
                 center: Any = _ORIGIN2) -> tuple[np.ndarray, np.ndarray]:
    """A ``length x height`` rectangle of particles centred at ``center``,
    with particles on its edges (``int(length/dx) + 1`` along x)."""
    check_spacing("get_2d_block", dx)
    x, y = _block(dx, (length, height), center, "get_2d_block")
    return x, y


def get_3d_sphere(dx: float = 0.01, r: float = 0.5, center: Any = _ORIGIN3
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A filled ball of radius ``r`` (the points of a cubic lattice within it)."""
    check_spacing("get_3d_sphere", dx)
    check_point_count("get_3d_sphere", dx, _count(*[2.0 * r / dx + 1.0] * 3))
    x, y, z = _grid(r, int(2.0 * r / dx) + 1, 3)
    keep = x * x + y * y + z * z <= r * r
    return x[keep] + center[0], y[keep] + center[1], z[keep] + center[2]


def get_3d_block(dx: float = 0.01, length: float = 1.0, height: float = 1.0,
                 depth: float = 1.0, center: Any = _ORIGIN3
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A ``length x height x depth`` box of particles centred at ``center``."""
    check_spacing("get_3d_block", dx)
    x, y, z = _block(dx, (length, height, depth), center, "get_3d_block")
    return x, y, z


def _coords(pa: Any, dim: int) -> np.ndarray:
    n = pa.get_number_of_particles()
    cols = [np.asarray(pa.x)[:n], np.asarray(pa.y)[:n]]
    cols.append(np.zeros(n) if dim == 2 else np.asarray(pa.z)[:n])
    return np.column_stack(cols)


def find_overlap_particles(fluid_parray: Any, solid_parray: Any, dx_solid: float,
                           dim: int = 3) -> list[int]:
    """Indices of the particles of ``fluid_parray`` closer than ``dx_solid``
    to a particle of ``solid_parray``.

    As in PySPH, a pair counts only if it is also within the neighbour
    search's reach, :math:`2 \\max(h_i, h_j)`."""
    f, s = _coords(fluid_parray, dim), _coords(solid_parray, dim)
    if len(f) == 0 or len(s) == 0:
        return []
    hf = np.asarray(fluid_parray.h)[:len(f)]
    hs = np.asarray(solid_parray.h)[:len(s)]
    reach = max(float(dx_solid), 2.0 * float(max(hf.max(), hs.max())))
    cell = reach if reach > 0 else 1.0
    lo = np.minimum(f.min(axis=0), s.min(axis=0))
    fc = np.floor((f - lo) / cell).astype(np.int64)
    sc = np.floor((s - lo) / cell).astype(np.int64)
    span = np.maximum(fc.max(axis=0), sc.max(axis=0)) + 3
    def key(c: np.ndarray) -> np.ndarray:
        return ((c[:, 0] + 1) * span[1] + (c[:, 1] + 1)) * span[2] + (c[:, 2] + 1)
    order = np.argsort(key(sc), kind="stable")
    skeys = key(sc)[order]
    overlap = np.zeros(len(f), dtype=bool)
    limit = dx_solid * (1.0 - 1.0e-7)
    offsets = [(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1)
               for c in ((-1, 0, 1) if dim == 3 else (0,))]
    for off in offsets:
        k = key(fc + np.array(off))
        first = np.searchsorted(skeys, k, side="left")
        last = np.searchsorted(skeys, k, side="right")
        count = last - first
        for j in range(int(count.max()) if len(count) else 0):
            has = count > j
            i_f = np.flatnonzero(has)
            i_s = order[first[has] + j]
            r = np.sqrt(np.sum((f[i_f] - s[i_s]) ** 2, axis=1))
            near = (r < limit) & (r < 2.0 * np.maximum(hf[i_f], hs[i_s]))
            overlap[i_f[near]] = True
    return [int(i) for i in np.flatnonzero(overlap)]


def remove_overlap_particles(fluid_parray: Any, solid_parray: Any, dx_solid: float,
                             dim: int = 3) -> None:
    """Remove the particles of ``fluid_parray`` that
    :func:`find_overlap_particles` finds."""
    fluid_parray.remove_particles(find_overlap_particles(fluid_parray, solid_parray,
                                                         dx_solid, dim))
def remove_repeated_points(x: Any, y: Any, z: Any, dx_triangle: float = 0.0
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The points without their repeats (e.g. the shared corners of a
    triangulated surface's vertices).

    Each point is replaced by the first (lowest-index) point within
    :math:`2\\epsilon` of it, :math:`\\epsilon` the machine epsilon of
    float64 (an absolute distance, as PySPH's neighbour search with
    ``h = eps`` has it), and each point chosen is kept once, in index order.
    ``dx_triangle`` is accepted for PySPH's signature; PySPH 1.0b2 does not
    use it either.
    """
    pts = np.column_stack([np.asarray(a, dtype=float).ravel() for a in (x, y, z)])
    if pts.shape[0] == 0:
        return pts[:, 0].copy(), pts[:, 1].copy(), pts[:, 2].copy()
    tol = 2.0 * np.finfo(float).eps
    # Candidate pairs: within tol in x, found in x order; then the 3D test.
    order = np.argsort(pts[:, 0], kind="stable")
    xs = pts[order, 0]
    hi = np.searchsorted(xs, xs + tol, side="right")
    width = hi - np.arange(len(xs)) - 1
    first = order.copy()
    if width.max() > 0:
        a = np.repeat(np.arange(len(xs)), width)
        b = a + 1 + (np.arange(len(a)) - np.repeat(np.cumsum(width) - width, width))
        ia, ib = order[a], order[b]
        near = np.sqrt(np.sum((pts[ia] - pts[ib]) ** 2, axis=1)) <= tol
        ia, ib = ia[near], ib[near]
        # Each point's lowest-index neighbour (itself included); one level,
        # not transitive.
        first = np.arange(len(pts))
        np.minimum.at(first, ia, ib)
        np.minimum.at(first, ib, ia)
    keep = np.unique(first)
    return pts[keep, 0], pts[keep, 1], pts[keep, 2]


# -- NACA airfoils --------------------------------------------------------------------
# The NACA definitions (Abbott & von Doenhoff, "Theory of Wing Sections", 1959;
# summarised at https://en.wikipedia.org/wiki/NACA_airfoil).

#: 5-digit camber constants ``(r, k1)`` for the design lift coefficient 0.3
#: (first digit 2), by the second and third digits; the reflexed lines
#: (third digit 1) also have ``k2 / k1``.
_NACA5_CAMBER = {
    "10": (0.0580, 361.4), "20": (0.1260, 51.64), "30": (0.2025, 15.957),
    "40": (0.2900, 6.643), "50": (0.3910, 3.230),
    "21": (0.1300, 51.990), "31": (0.2170, 15.793), "41": (0.3180, 6.520),
    "51": (0.4410, 3.191),
}
_NACA5_REFLEX_K2_K1 = {"21": 0.000764, "31": 0.00677, "41": 0.0303, "51": 0.1355}


def _get_m_k(series: str) -> tuple[float, float]:
    """``(r, k1)`` of a 5-digit NACA camber line from its first three digits
    (e.g. ``'230'``): the tabulated constants, ``k1`` scaled linearly with
    the design lift coefficient (``0.15`` times the first digit)."""
    key = str(series)[1:3]
    if len(str(series)) != 3 or not str(series)[0].isdigit() or key not in _NACA5_CAMBER:
        raise ValueError(f"NACA 5-digit series {series!r}: the second digit must be 1-5 "
                         f"and the third 0 or 1 (reflexed from 2 on)")
    r, k1 = _NACA5_CAMBER[key]
    return r, k1 * int(str(series)[0]) / 2.0


def _naca_thickness_digits(name: str, start: int) -> float | None:
    """The thickness over chord from a NACA name's digits from ``start`` on
    (``'12'`` is 0.12; a decimal part, ``'12.5'``, is accepted, as PySPH
    does), None when they are not a positive number."""
    try:
        t = float(name[start:]) / 100.0
    except ValueError:
        return None
    return t if 0.0 < t < 1.0 and name[start:start + 1].isdigit() else None


def _naca_thickness(xn: np.ndarray, t: float) -> np.ndarray:
    """Half-thickness over chord of the NACA 4-digit thickness form,
    ``t`` the thickness over chord."""
    return 5.0 * t * (0.2969 * np.sqrt(xn) - 0.1260 * xn - 0.3516 * xn ** 2
                      + 0.2843 * xn ** 3 - 0.1015 * xn ** 4)


def _naca4_camber(xn: np.ndarray, m: float, p: float) -> tuple[np.ndarray, np.ndarray]:
    """Camber line over chord and its slope, 4-digit series."""
    if m == 0.0 or p == 0.0:
        return np.zeros_like(xn), np.zeros_like(xn)
    front = xn < p
    yc = np.where(front, m / p ** 2 * (2 * p * xn - xn ** 2),
                  m / (1 - p) ** 2 * (1 - 2 * p + 2 * p * xn - xn ** 2))
    slope = np.where(front, 2 * m / p ** 2 * (p - xn), 2 * m / (1 - p) ** 2 * (p - xn))
    return yc, slope


def _naca5_camber(xn: np.ndarray, series: str) -> tuple[np.ndarray, np.ndarray]:
    """Camber line over chord and its slope, 5-digit series."""
    r, k1 = _get_m_k(series)
    front = xn < r
    if series[2] == "0":
        yc = np.where(front, k1 / 6 * (xn ** 3 - 3 * r * xn ** 2 + r * r * (3 - r) * xn),
                      k1 * r ** 3 / 6 * (1 - xn))
        slope = np.where(front, k1 / 6 * (3 * xn ** 2 - 6 * r * xn + r * r * (3 - r)),
                         -k1 * r ** 3 / 6)
        return yc, slope
    q = _NACA5_REFLEX_K2_K1[series[1:3]]
    base = -q * (1 - r) ** 3 * xn - r ** 3 * xn + r ** 3
    yc = np.where(front, k1 / 6 * ((xn - r) ** 3 + base),
                  k1 / 6 * (q * (xn - r) ** 3 + base))
    dbase = -q * (1 - r) ** 3 - r ** 3
    slope = np.where(front, k1 / 6 * (3 * (xn - r) ** 2 + dbase),
                     k1 / 6 * (3 * q * (xn - r) ** 2 + dbase))
    return yc, slope


def _fill_airfoil(dx: float, c: float, t: float, camber: Any, name: str, func: str
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The lattice points (spacing ``dx``, rows through ``y = 0``, the first
    column at the leading edge ``x = 0``; column by column) inside the
    airfoil of chord ``c``, thickness ``t`` (over chord) and camber line
    ``camber(xn) -> (yc, slope)``."""
    if not (dx > 0 and c > 0):
        raise ValueError(f"NACA airfoil {name!r}: dx and the chord must be positive, got "
                         f"dx={dx!r}, c={c!r}")
    check_point_count(func, dx, _count(c / dx + 1.5, 2.0 * math.ceil(c / dx) + 1.0)
                      if math.isfinite(c / dx) else c / dx)
    # The surfaces, offset normal to the camber line, on a cosine-spaced chord.
    xn = 0.5 * (1.0 - np.cos(np.linspace(0.0, np.pi, 4001)))
    yt = _naca_thickness(xn, t)
    yc, slope = camber(xn)
    theta = np.arctan(slope)
    xu, yu = xn - yt * np.sin(theta), yc + yt * np.cos(theta)
    xl, yl = xn + yt * np.sin(theta), yc - yt * np.cos(theta)
    iu, il = np.argsort(xu, kind="stable"), np.argsort(xl, kind="stable")
    xs = np.arange(0.0, c * (1.0 + 1e-12) + 0.5 * dx, dx)
    xs = xs[xs <= c * (1.0 + 1e-12)]
    k = int(np.ceil(c / dx))
    ys = dx * np.arange(-k, k + 1)
    gx, gy = (a.ravel() for a in np.meshgrid(xs, ys, indexing="ij"))
    upper = c * np.interp(gx / c, xu[iu], yu[iu])
    lower = c * np.interp(gx / c, xl[il], yl[il])
    inside = (gy <= upper) & (gy >= lower)
    return gx[inside], gy[inside]


def get_4digit_naca_airfoil(dx: float = 0.01, airfoil: str = "0012", c: float = 1.0
                            ) -> tuple[np.ndarray, np.ndarray]:
    """A solid 2D NACA 4-digit airfoil ``'MPTT'`` of chord ``c``, filled with
    particles of spacing ``dx`` (leading edge at the origin, chord along x).

    ``M``: maximum camber in % of the chord, ``P``: its position in tenths of
    the chord, ``TT``: thickness in % of the chord (a decimal part, ``'2412.5'``,
    is accepted, as PySPH does). PySPH 1.0b2 leaves its
    camber line unscaled by the chord and moves each lattice point along x;
    psph scales the whole section by the chord and keeps the lattice.
    """
    return _naca4_airfoil(dx, airfoil, c, "get_4digit_naca_airfoil")


def _naca4_airfoil(dx: float, airfoil: str, c: float, func: str
                   ) -> tuple[np.ndarray, np.ndarray]:
    a = str(airfoil)
    t = _naca_thickness_digits(a, 2)
    if len(a) < 4 or not a[:2].isdigit() or t is None:
        raise ValueError(f"NACA 4-digit airfoil {airfoil!r}: give four digits, e.g. '2412'")
    m, p = int(a[0]) / 100.0, int(a[1]) / 10.0
    if (m == 0.0) != (p == 0.0):
        raise ValueError(f"NACA 4-digit airfoil {airfoil!r}: a cambered section needs both "
                         f"its camber and its position")
    return _fill_airfoil(dx, c, t, lambda xn: _naca4_camber(xn, m, p), a, func)


def get_5digit_naca_airfoil(dx: float = 0.01, airfoil: str = "23112", c: float = 1.0
                            ) -> tuple[np.ndarray, np.ndarray]:
    """A solid 2D NACA 5-digit airfoil ``'LPQTT'`` of chord ``c``, filled with
    particles of spacing ``dx``.

    ``L``: design lift coefficient in units of 0.15, ``P``: position of the
    maximum camber in units of 0.05 of the chord (1-5), ``Q``: 0 for a
    normal camber line, 1 for a reflexed one, ``TT``: thickness in % of the
    chord.
    """
    return _naca5_airfoil(dx, airfoil, c, "get_5digit_naca_airfoil")


def _naca5_airfoil(dx: float, airfoil: str, c: float, func: str
                   ) -> tuple[np.ndarray, np.ndarray]:
    a = str(airfoil)
    t = _naca_thickness_digits(a, 3)
    if len(a) < 5 or not a[:3].isdigit() or t is None:
        raise ValueError(f"NACA 5-digit airfoil {airfoil!r}: give five digits, e.g. '23012'")
    if a[1:3] not in _NACA5_CAMBER:
        raise ValueError(f"NACA 5-digit airfoil {airfoil!r}: the second digit must be 1-5 "
                         f"and the third 0 or 1 (reflexed from 2 on)")
    return _fill_airfoil(dx, c, t, lambda xn: _naca5_camber(xn, a[:3]), a, func)


def get_naca_wing(dx: float = 0.01, airfoil: str = "0012", span: float = 1.0,
                  chord: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A rectangular wing: the 4- or 5-digit NACA section ``airfoil``
    (:func:`get_4digit_naca_airfoil`, :func:`get_5digit_naca_airfoil`)
    extruded over ``span`` along z (centred on z = 0)."""
    a = str(airfoil)
    func = "get_naca_wing"
    check_spacing(func, dx)
    if len(a) == 4:
        x, y = _naca4_airfoil(dx, a, chord, func)
    elif len(a) == 5:
        x, y = _naca5_airfoil(dx, a, chord, func)
    else:
        raise ValueError(f"get_naca_wing: airfoil {airfoil!r} is neither a 4- nor a 5-digit "
                         f"NACA section")
    return _extrude(x, y, dx, span, 0.0, func)


def box_wall_normals(x: np.ndarray, y: np.ndarray, width: float) -> np.ndarray:
    """Unit wall normals (n, 3) for the wall particles of an open 2D tank.

    The tank's inside is ``[0, width] x [0, inf)``; each wall particle
    (outside it: left of it, right of it or below it) gets the unit vector
    from itself to the nearest point of the tank, which points into the
    fluid (along the diagonal in the corners). The free-slip wall velocity
    (:class:`psph.sph.wc.transport_velocity.SetFreeSlipWallVelocity`) reads
    it as the property ``normal`` (stride 3).

    Raises
    ------
    ValueError
        If a particle lies inside the tank (it has no wall normal).
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    d = np.column_stack([np.clip(x, 0.0, width) - x, np.clip(y, 0.0, None) - y,
                         np.zeros_like(x)])
    norm = np.linalg.norm(d, axis=1)
    inside = np.flatnonzero(norm == 0.0)
    if inside.size:
        i = int(inside[0])
        raise ValueError(f"box_wall_normals: wall particle {i} at ({x[i]:g}, {y[i]:g}) lies "
                         f"inside the tank [0, {width:g}] x [0, inf)")
    return d / norm[:, None]


def get_packed_periodic_packed_particles(add_opt_func: Any, folder: str, dx: float, L: float,
                                         B: float, H: float = 0.0, dim: int = 2,
                                         dfreq: int = -1, pb: float | None = None,
                                         nu: float | None = None, k: float | None = None,
                                         tol: float = 1e-2) -> tuple[np.ndarray, ...]:
    """Particles packed to a uniform number density in the periodic box
    ``[-L/2, L/2] x [-B/2, B/2]`` (``x [-H/2, H/2]`` with ``dim=3``), with
    PySPH's signature and result.

    The packing (:func:`psph.tools.packer.pack_periodic`, the method of Negi
    & Ramachandran 2021) is made once and kept in PySPH's file
    ``<parent of folder>/preprocess/<name of folder>_<dx>.npz``; a later call
    (by psph or PySPH) for the same folder and ``dx`` reads it back.

    Parameters
    ----------
    add_opt_func
        Accepted for PySPH compatibility and not used: PySPH packs with an
        application of its own that takes the calling application's options;
        psph's packing is a function and takes none.
    folder
        The calling application's output folder (``self.output_dir``).
    dx, L, B, H, dim, pb, nu, k, tol
        As :func:`psph.tools.packer.pack_periodic`.
    dfreq
        Accepted for PySPH compatibility and not used (PySPH's projection
        frequency onto a body's surface; there is no body here).

    Returns
    -------
    xs, ys, zs, xf, yf, zf
        The solid points (empty: there is no body) and the packed points.
    """
    from .packer import get_packing_folders, pack_periodic, readdata, save_packing
    _, _, res_file = get_packing_folders(folder, dx)
    if not os.path.exists(res_file):
        xf, yf, zf = pack_periodic(dx, L, B, H, dim=dim, pb=pb, nu=nu, k=k, tol=tol)
        empty: list[float] = []
        save_packing(res_file, empty, empty, empty, xf, yf, zf)
    return readdata(res_file)
