"""psph.tools.uniform_distribution: PySPH's 2D lattices (spacing, box, point
order) and the number density of the hexagonal one."""

import math

import numpy as np
import pytest

from psph.base.kernels import QuinticSpline
from psph.tools.uniform_distribution import (
    get_number_density_hcp,
    uniform_distribution_cubic2D,
    uniform_distribution_hcp2D,
)


def nearest_distances(x, y):
    d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
    np.fill_diagonal(d, np.inf)
    return d.min(axis=1)


def test_hcp_lattice():
    dx = 0.1
    x, y, dx_out, dy, xmin, xmax, ymin, ymax = uniform_distribution_hcp2D(
        dx, -0.2, 1.0, 0.0, 0.8)
    assert (dx_out, xmin, xmax, ymin, ymax) == (dx, -0.2, 1.0, 0.0, 0.8)
    assert dy == pytest.approx(0.5 * math.sqrt(3.0) * dx, rel=1e-15)
    np.testing.assert_allclose(nearest_distances(x, y), dx, rtol=1e-12)
    rows = np.unique(np.round(y, 12))
    np.testing.assert_allclose(rows, 0.5 * dy + dy * np.arange(rows.size), rtol=1e-10)
    assert rows[-1] < 0.8 <= rows[-1] + dy
    # the first row starts at xmin + 3 dx / 4, the second at xmin + dx / 4
    assert x[y == y.min()].min() == pytest.approx(-0.2 + 0.75 * dx)
    assert x[np.isclose(y, rows[1])].min() == pytest.approx(-0.2 + 0.25 * dx)
    assert x.max() < 1.0
    # columns: the points of one x index bottom to top, then the next column
    assert np.all(np.diff(y[:rows.size]) > 0) and y[rows.size] == y[0]
    # adjust: ymax is 1.5 row spacings above the last row
    *_, ymax_adj = uniform_distribution_hcp2D(dx, -0.2, 1.0, 0.0, 0.8, adjust=True)
    assert ymax_adj == pytest.approx(rows[-1] + 1.5 * dy, rel=1e-14)


def test_cubic_lattice():
    x, y, dx, dy, *box = uniform_distribution_cubic2D(0.25, 0.0, 1.0, -0.5, 0.5)
    assert dx == dy == 0.25 and box == [0.0, 1.0, -0.5, 0.5]
    np.testing.assert_allclose(x, np.repeat([0.125, 0.375, 0.625, 0.875], 4))
    np.testing.assert_allclose(y, np.tile([-0.375, -0.125, 0.125, 0.375], 4))
    x, y, *_, ymax = uniform_distribution_cubic2D(0.25, 0.0, 1.0, 0.0, 9.0, nrows=3)
    assert ymax == 0.75 and x.size == 12


def test_number_density_of_the_hexagonal_lattice():
    """The kernel sum at a lattice point is the inverse of the area per
    point (dx dy) up to the kernel's discretisation error."""
    dx = 0.05
    dy = 0.5 * math.sqrt(3.0) * dx
    n = get_number_density_hcp(dx, dy, QuinticSpline(dim=2), 1.0 * dx)
    assert n == pytest.approx(1.0 / (dx * dy), rel=1e-3)
    assert n != pytest.approx(1.0 / (dx * dy), rel=1e-6)  # a sum, not the formula


def test_too_many_points_or_a_bad_spacing_is_an_error_naming_the_function():
    with pytest.raises(ValueError, match=r"^uniform_distribution_hcp2D: the particle spacing "
                                         r"dx=1e-09 would make about 1\.\d+e\+18 points"):
        uniform_distribution_hcp2D(1e-9, 0.0, 1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match=r"^uniform_distribution_hcp2D: .* would make"):
        uniform_distribution_hcp2D(1e-9, 0.0, 1.0, 0.0, 1.0, adjust=True)
    with pytest.raises(ValueError, match=r"^uniform_distribution_cubic2D: the particle spacing "
                                         r"dx=1e-09 would make about 1e\+18 points"):
        uniform_distribution_cubic2D(1e-9, 0.0, 1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match=r"^uniform_distribution_cubic2D: the particle spacing "
                                         r"dx must be a positive finite number, got 0"):
        uniform_distribution_cubic2D(0, 0.0, 1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match=r"^get_number_density_hcp: .* would make"):
        get_number_density_hcp(1e-9, 1e-9, QuinticSpline(dim=2), 1.0)
