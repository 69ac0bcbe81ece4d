"""Regular 2D particle lattices, with PySPH's names and point order
(``pysph.tools.uniform_distribution``).

Both lattices fill a box :math:`[x_{min}, x_{max}) \\times [y_{min}, y_{max})`
with points half a spacing in from its lower edges; the points come in
columns (all the points of one :math:`x` index, bottom to top, then the
next), as PySPH gives them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .geometry import check_point_count, check_spacing

__all__ = ["uniform_distribution_hcp2D", "uniform_distribution_cubic2D",
           "get_number_density_hcp"]

Lattice = tuple[np.ndarray, np.ndarray, float, float, float, float, float, float]


def _rows(span: float, d: float) -> float:
    """How many of ``0, d, 2d, ...`` lie below ``span`` (inf if it is not finite)."""
    n = span / d
    return float(max(0, math.ceil(n))) if math.isfinite(n) else math.inf


def _columns(x0: float, xmax: float, dx: float, y0: float, ymax: float,
             dy: float, func: str) -> tuple[np.ndarray, np.ndarray]:
    """The points ``x0 + i dx < xmax``, ``y0 + j dy < ymax`` as 2D arrays
    indexed ``[i, j]`` (numpy's ``mgrid`` with those steps)."""
    check_point_count(func, dx, _rows(xmax - x0, dx) * _rows(ymax - y0, dy))
    x, y = np.mgrid[x0:xmax:dx, y0:ymax:dy]
    return x, y


def _hcp(dx: float, dy: float, xmin: float, xmax: float, ymin: float,
         ymax: float, func: str) -> tuple[np.ndarray, np.ndarray]:
    """Hexagonal rows ``dy`` apart, every other row (the first, the third,
    ...) shifted right by half a spacing; indexed ``[i, j]``."""
    x, y = _columns(xmin + 0.25 * dx, xmax, dx, ymin + 0.5 * dy, ymax, dy, func)
    x[:, ::2] += 0.5 * dx
    return x, y


def uniform_distribution_hcp2D(dx: float, xmin: float, xmax: float, ymin: float,
                               ymax: float, adjust: bool = False) -> Lattice:
    """A hexagonal close-packed lattice of spacing ``dx``.

    With ``adjust``, ``ymax`` is moved to one and a half row spacings above
    the last row, so that the rows repeat across a periodic boundary at
    ``ymin``/``ymax``.

    Returns
    -------
    x, y, dx, dy, xmin, xmax, ymin, ymax
        The points (flat arrays), the spacings along x and between rows, and
        the box (with the adjusted ``ymax``).
    """
    func = "uniform_distribution_hcp2D"
    check_spacing(func, dx)
    dy = 0.5 * math.sqrt(3.0) * dx
    if adjust:
        check_point_count(func, dx, _rows(ymax - ymin - 0.5 * dy, dy))
        rows = np.arange(ymin + 0.5 * dy, ymax, dy)
        ymax = float(rows[-1] + 1.5 * dy)
    x, y = _hcp(dx, dy, xmin, xmax, ymin, ymax, func)
    return x.ravel(), y.ravel(), dx, dy, xmin, xmax, ymin, ymax


def uniform_distribution_cubic2D(dx: float, xmin: float, xmax: float, ymin: float,
                                 ymax: float, nrows: int | None = None) -> Lattice:
    """A square lattice of spacing ``dx``; with ``nrows``, ``ymax`` is
    ``nrows * dx`` (the number of rows when ``ymin`` is 0).

    Returns
    -------
    x, y, dx, dy, xmin, xmax, ymin, ymax
        As :func:`uniform_distribution_hcp2D` (``dy`` is ``dx``).
    """
    func = "uniform_distribution_cubic2D"
    check_spacing(func, dx)
    if nrows is not None:
        ymax = nrows * dx
    x, y = _columns(xmin + 0.5 * dx, xmax, dx, ymin + 0.5 * dx, ymax, dx, func)
    return x.ravel(), y.ravel(), dx, dx, xmin, xmax, ymin, ymax


def get_number_density_hcp(dx: float, dy: float, kernel: Any, h0: float) -> float:
    r"""The number density :math:`\sum_j W(\mathbf{x}_0 - \mathbf{x}_j, h_0)`
    of a hexagonal lattice (spacing ``dx``, rows ``dy`` apart) at its
    middle point, over the lattice of the unit square: the inverse of the
    particle volume of such a lattice.

    PySPH 1.0b2 takes the middle point with a float index, which fails under
    Python 3; here it is the point of index ``(n_x // 2, n_y // 2)``.
    """
    check_spacing("get_number_density_hcp", dx)
    x, y = _hcp(dx, dy, 0.0, 1.0, 0.0, 1.0, "get_number_density_hcp")
    ni, nj = x.shape
    x0, y0 = x[ni // 2, nj // 2], y[ni // 2, nj // 2]
    total = 0.0
    for xj, yj in zip(x.ravel(), y.ravel()):
        xij = [float(x0 - xj), float(y0 - yj), 0.0]
        total += kernel.kernel(xij, math.hypot(xij[0], xij[1]), h0)
    return total
