"""psph.tools.geometry: lattices in PySPH's order, transforms, overlap removal."""

import re

import numpy as np
import pytest

from psph.base.utils import get_particle_array
from psph.tools import geometry as G


def test_block_is_a_lattice_with_its_edges_in_x_major_order():
    x, y = G.get_2d_block(dx=0.1, length=1.0, height=0.5, center=[2.0, 3.0])
    assert len(x) == 11 * 6
    assert (x.min(), x.max(), y.min(), y.max()) == pytest.approx((1.5, 2.5, 2.75, 3.25))
    # PySPH's order: y runs fastest.
    assert np.all(x[:6] == x[0]) and np.all(np.diff(y[:6]) > 0)
    x3, y3, z3 = G.get_3d_block(0.125, 0.25, 0.375, 0.5)
    assert len(x3) == 3 * 4 * 5 and np.all(np.diff(z3[:5]) > 0)


def test_tank_particles_lie_outside_the_box_in_layers():
    dx, L, H = 0.05, 1.0, 0.6
    x, y = G.get_2d_tank(dx, base_center=[0.5, 0.0], length=L, height=H, num_layers=3)
    inside = (x > 1e-9) & (x < L - 1e-9) & (y > 1e-9)
    assert not inside.any()
    assert x.min() == pytest.approx(-2 * dx) and y.min() == pytest.approx(-2 * dx)
    # Three layers of base below y = 0, walls up to the top.
    assert np.isclose(y, -dx).sum() == round((L + 4 * dx) / dx) + 1
    xi, yi = G.get_2d_tank(dx, [0.5, 0.0], L, H, num_layers=2, outside=False)
    assert xi.min() == pytest.approx(0.0) and xi.max() == pytest.approx(L)
    xt, yt = G.get_2d_tank(dx, [0.5, 0.0], L, H, num_layers=1, top=True)
    assert len(xt) > len(G.get_2d_tank(dx, [0.5, 0.0], L, H, num_layers=1)[0])


def test_wall_layers_and_round_shapes():
    x, y = G.get_2d_wall(0.1, center=[0.0, 1.0], length=1.0, num_layers=2, up=False)
    assert len(x) == 22 and set(np.round(y, 12)) == {1.0, 0.9}
    cx, cy = G.get_2d_circle(0.05, 0.5, [1.0, 2.0])
    assert np.all((cx - 1) ** 2 + (cy - 2) ** 2 <= 0.25 + 1e-12)
    assert len(cx) == pytest.approx(np.pi * 0.25 / 0.05 ** 2, rel=0.05)
    sx, sy, sz = G.get_3d_sphere(0.0625, 0.5)  # 17 points across
    assert np.all(sx ** 2 + sy ** 2 + sz ** 2 <= 0.25 + 1e-12)
    assert len(sx) == pytest.approx(4 / 3 * np.pi * 0.5 ** 3 / 0.0625 ** 3, rel=0.1)
    hx, hy, hz = G.get_3d_hollow_cylinder(0.05, 0.3, 0.5)
    assert hz.min() == pytest.approx(-0.25)


def test_rotate_translate_extrude_matrix_exp():
    x, y, z = G.rotate([1.0, 0.0], [0.0, 1.0], [0.0, 0.0], axis=[0, 0, 2.0], angle=90.0)
    np.testing.assert_allclose(np.c_[x, y, z], [[0, 1, 0], [-1, 0, 0]], atol=1e-15)
    x, y, z = G.rotate([0.3], [-0.2], [0.7], axis=[1.0, 2.0, 0.5], angle=33.0)
    assert np.sqrt(x[0] ** 2 + y[0] ** 2 + z[0] ** 2) == pytest.approx(np.sqrt(0.62), rel=1e-14)
    with pytest.raises(ValueError, match="zero vector"):
        G.rotate([0.0], [0.0], [0.0], axis=[0, 0, 0])
    assert [v.tolist() for v in G.translate([0.0], [1.0], [2.0], 1, 1, 1)] == [[1], [2], [3]]
    ex, ey, ez = G.extrude([0.0, 1.0], [2.0, 3.0], dx=0.1, extrude_dist=0.2)
    np.testing.assert_allclose(ez, [-0.1, -0.1, 0.0, 0.0, 0.1, 0.1], atol=1e-15)
    a = np.array([[0.0, -1.0], [1.0, 0.0]])
    np.testing.assert_allclose(G.matrix_exp(a), [[np.cos(1), -np.sin(1)],
                                                 [np.sin(1), np.cos(1)]], atol=1e-15)


def test_remove_overlap_particles_matches_brute_force():
    fx, fy = G.get_2d_block(0.02, 1.0, 1.0)
    sx, sy = G.get_2d_tank(0.02, [0.0, -0.5], 1.0, 1.0, num_layers=3, outside=False)
    fluid = get_particle_array(name="fluid", x=fx, y=fy, h=0.026)
    solid = get_particle_array(name="solid", x=sx, y=sy, h=0.026)
    d = np.sqrt((fx[:, None] - sx[None, :]) ** 2 + (fy[:, None] - sy[None, :]) ** 2)
    expected = np.flatnonzero(d.min(axis=1) < 0.02 * (1 - 1e-7))
    found = G.find_overlap_particles(fluid, solid, 0.02, dim=2)
    assert found == expected.tolist() and len(found) > 0
    G.remove_overlap_particles(fluid, solid, 0.02, dim=2)
    assert fluid.get_number_of_particles() == len(fx) - len(expected)


def test_2d_tank_layers_are_complete_at_awkward_spacings():
    """The layer at x = 0 (y = 0) of the wall is kept: its coordinate is
    exactly 0, not np.arange's 3e-18 (which the inside test took for fluid
    space: a whole layer missing at dx = 0.005, as PySPH's sphysics/case2.py
    uses)."""
    import numpy as np

    from psph.tools.geometry import get_2d_tank

    x, y = get_2d_tank(0.005, length=4.0, height=0.7, num_layers=4)
    ny = round((0.7 + 0.02 + 0.015) / 0.005)
    cols = np.round(x + 2.0, 9)
    for c in (-0.015, -0.01, -0.005, 0.0):
        assert np.count_nonzero(cols == c) == ny, c
    rows = np.round(y, 9)
    nx = round((4.0 + 0.02 + 0.015) / 0.005)
    for r in (-0.015, -0.01, -0.005, 0.0):
        assert np.count_nonzero(rows == r) == nx, r


def test_remove_repeated_points_keeps_the_first_of_each_repeat():
    eps = np.finfo(float).eps
    rng = np.random.default_rng(4)
    base = rng.uniform(-1, 1, (50, 3))
    # Every point twice more, moved by at most eps (a triangulation's shared
    # vertices), shuffled.
    pts = np.vstack([base, base + eps * rng.uniform(-0.5, 0.5, base.shape), base])
    perm = rng.permutation(len(pts))
    pts = pts[perm]
    x, y, z = G.remove_repeated_points(pts[:, 0], pts[:, 1], pts[:, 2], 0.1)
    assert len(x) == 50
    first = np.sort([np.flatnonzero(perm % 50 == k).min() for k in range(50)])
    np.testing.assert_array_equal(x, pts[first, 0])
    np.testing.assert_array_equal(z, pts[first, 2])
    # Points 3 eps apart are distinct.
    x, _, _ = G.remove_repeated_points(np.array([0.0, 3 * eps]), np.zeros(2), np.zeros(2))
    assert len(x) == 2
    assert len(G.remove_repeated_points([], [], [])[0]) == 0


def _naca_surfaces(xn, t, yc, slope):
    yt = 5 * t * (0.2969 * np.sqrt(xn) - 0.1260 * xn - 0.3516 * xn ** 2 + 0.2843 * xn ** 3
                  - 0.1015 * xn ** 4)
    th = np.arctan(slope)
    return xn - yt * np.sin(th), yc + yt * np.cos(th), xn + yt * np.sin(th), yc - yt * np.cos(th)


@pytest.mark.parametrize("airfoil", ["0012", "2412", "23012", "23112"])
def test_naca_airfoil_is_filled_within_its_surfaces(airfoil):
    """Every lattice point inside the section (between the surfaces of the
    NACA definition, computed here on their own) and none outside; the area
    matches the section's."""
    dx, c = 0.01, 1.5
    xn = 0.5 * (1 - np.cos(np.linspace(0, np.pi, 20001)))
    if len(airfoil) == 4:
        x, y = G.get_4digit_naca_airfoil(dx, airfoil, c)
        m, p, t = int(airfoil[0]) / 100, int(airfoil[1]) / 10, int(airfoil[2:]) / 100
        if m:
            yc = np.where(xn < p, m / p**2 * (2 * p * xn - xn**2),
                          m / (1 - p)**2 * (1 - 2 * p + 2 * p * xn - xn**2))
            slope = np.where(xn < p, 2 * m / p**2 * (p - xn), 2 * m / (1 - p)**2 * (p - xn))
        else:
            yc = slope = 0 * xn
    else:
        x, y = G.get_5digit_naca_airfoil(dx, airfoil, c)
        t = int(airfoil[3:]) / 100
        r, k1 = 0.2025, 15.957  # the tabulated 230 line
        if airfoil[2] == "1":
            r, k1, q = 0.2170, 15.793, 0.00677
            base = -q * (1 - r) ** 3 * xn - r ** 3 * xn + r ** 3
            yc = np.where(xn < r, k1 / 6 * ((xn - r) ** 3 + base),
                          k1 / 6 * (q * (xn - r) ** 3 + base))
            db = -q * (1 - r) ** 3 - r ** 3
            slope = np.where(xn < r, k1 / 6 * (3 * (xn - r) ** 2 + db),
                             k1 / 6 * (3 * q * (xn - r) ** 2 + db))
        else:
            yc = np.where(xn < r, k1 / 6 * (xn**3 - 3 * r * xn**2 + r * r * (3 - r) * xn),
                          k1 * r**3 / 6 * (1 - xn))
            slope = np.where(xn < r, k1 / 6 * (3 * xn**2 - 6 * r * xn + r * r * (3 - r)),
                             -k1 * r**3 / 6)
    xu, yu, xl, yl = (c * a for a in _naca_surfaces(xn, t, yc, slope))
    up = np.interp(x, xu[np.argsort(xu)], yu[np.argsort(xu)])
    lo = np.interp(x, xl[np.argsort(xl)], yl[np.argsort(xl)])
    assert np.all(y <= up + 1e-12) and np.all(y >= lo - 1e-12)
    # The lattice: columns every dx from the leading edge, rows through y = 0.
    np.testing.assert_allclose(np.round(x / dx) * dx, x, atol=1e-12)
    np.testing.assert_allclose(np.round(y / dx) * dx, y, atol=1e-12)
    # Area: the particle count times dx^2 against the integral of the thickness.
    xs = np.linspace(0, c, 4001)
    area = np.trapezoid(np.interp(xs, xu[np.argsort(xu)], yu[np.argsort(xu)])
                        - np.interp(xs, xl[np.argsort(xl)], yl[np.argsort(xl)]), xs)
    assert abs(len(x) * dx * dx / area - 1) < 0.03
    # Missing no inner point: every lattice point well inside is there.
    gx, gy = np.meshgrid(np.arange(0, c + dx / 2, dx), dx * np.arange(-150, 151))
    gx, gy = gx.ravel(), gy.ravel()
    gu = np.interp(gx, xu[np.argsort(xu)], yu[np.argsort(xu)])
    gl = np.interp(gx, xl[np.argsort(xl)], yl[np.argsort(xl)])
    well = (gy < gu - 1e-9) & (gy > gl + 1e-9)
    assert well.sum() <= len(x) <= ((gy <= gu + 1e-9) & (gy >= gl - 1e-9)).sum()


def test_naca_wing_and_bad_names():
    x, y = G.get_4digit_naca_airfoil(0.1, "0012", 1.0)
    wx, wy, wz = G.get_naca_wing(0.1, "0012", span=1.0, chord=1.0)
    assert len(wx) == 11 * len(x)
    np.testing.assert_allclose(np.unique(np.round(wz, 12)),
                               np.round(np.arange(-0.5, 0.51, 0.1), 12))
    for bad in ("012", "00a2", "2012"):
        with pytest.raises(ValueError, match=repr(bad)):
            G.get_4digit_naca_airfoil(0.1, bad)
    with pytest.raises(ValueError, match="'26012'"):
        G.get_5digit_naca_airfoil(0.1, "26012")
    with pytest.raises(ValueError, match="neither"):
        G.get_naca_wing(0.1, "123")
    with pytest.raises(ValueError, match="'260'"):
        G._get_m_k("260")


@pytest.mark.parametrize("func", ["extrude", "get_2d_wall", "get_2d_tank", "get_2d_circle",
                                  "get_2d_hollow_circle", "get_3d_hollow_cylinder",
                                  "get_2d_block", "get_3d_sphere", "get_3d_block"])
@pytest.mark.parametrize("dx", [0, -0.1, float("nan"), None])
def test_a_bad_spacing_is_an_error_naming_the_function_and_dx(func, dx):
    """0 divided by zero, a negative or NaN spacing failed inside numpy
    (about sample counts, or NaN to integer), and nothing named dx."""
    args = ([0.0], [0.0]) if func == "extrude" else ()
    with pytest.raises(ValueError, match=rf"^{func}: the particle spacing dx must be a "
                                         rf"positive finite number, got {re.escape(repr(dx))}$"):
        getattr(G, func)(*args, dx=dx)


#: every lattice helper, with the arguments besides dx
LATTICES = {
    "extrude": ([0.0, 1.0], [0.0, 0.0]), "get_2d_wall": (), "get_2d_tank": (),
    "get_2d_circle": (), "get_2d_hollow_circle": (), "get_3d_hollow_cylinder": (),
    "get_2d_block": (), "get_3d_sphere": (), "get_3d_block": (),
    "get_4digit_naca_airfoil": (), "get_5digit_naca_airfoil": (), "get_naca_wing": (),
}


@pytest.mark.parametrize("func", sorted(LATTICES))
def test_a_spacing_that_makes_too_many_points_is_an_error_before_allocating(func):
    """get_2d_tank(dx=1e-9) tried to build ~1e18 points (it filled the
    memory or failed deep in numpy)."""
    with pytest.raises(ValueError, match=rf"^{func}: the particle spacing dx=1e-09 would make "
                                         r"about [0-9.e+]+ points .* more than the limit of "
                                         r"1e\+08; .*PSPH_MAX_POINTS"):
        getattr(G, func)(*LATTICES[func], dx=1e-9)


def test_the_count_is_named_and_the_limit_can_be_raised(monkeypatch):
    monkeypatch.delenv("PSPH_MAX_POINTS", raising=False)
    with pytest.raises(ValueError, match=r"get_2d_tank: .*dx=1e-09 would make about 1e\+18 "
                                         r"points \(7.45e\+09 GiB per coordinate\)"):
        G.get_2d_tank(dx=1e-9)
    assert G.get_3d_block(dx=0.1)[0].size == 1331  # 11**3 points
    monkeypatch.setattr(G, "MAX_POINTS", 1330)
    with pytest.raises(ValueError, match="about 1.33e[+]03 points"):
        G.get_3d_block(dx=0.1)
    monkeypatch.setenv("PSPH_MAX_POINTS", "1331")  # the variable wins over the attribute
    assert G.get_3d_block(dx=0.1)[0].size == 1331
    monkeypatch.setenv("PSPH_MAX_POINTS", "many")
    with pytest.raises(ValueError, match="PSPH_MAX_POINTS='many' must be a positive number"):
        G.get_2d_block(dx=0.1)


@pytest.mark.parametrize("func", sorted(LATTICES))
def test_the_count_checked_is_at_least_what_is_made(monkeypatch, func):
    """The count is of the lattice the helper allocates, so a limit of the
    points it returns never refuses less."""
    made = getattr(G, func)(*LATTICES[func], dx=0.05)[0].size
    monkeypatch.setattr(G, "MAX_POINTS", made - 1)
    with pytest.raises(ValueError, match=f"^{func}: "):
        getattr(G, func)(*LATTICES[func], dx=0.05)


def test_an_infinite_size_is_no_finite_count():
    with pytest.raises(ValueError, match="get_2d_block: .* no finite number of points"):
        G.get_2d_block(dx=0.1, length=float("inf"))
