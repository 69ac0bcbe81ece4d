"""psph.sph.boundary_equations (PySPH's repulsive boundary forces) against a
NumPy brute-force sum over the same pairs, and their guards."""

import numpy as np
import pytest
from tvf_reference import make_pairs

from psph.base.kernels import CubicSpline
from psph.base.utils import get_particle_array
from psph.sph.boundary_equations import (
    MonaghanBoundaryForce,
    MonaghanKajtarBoundaryForce,
    wendland_quintic,
)
from psph.sph.equation import Group
from psph.tools.sph_evaluator import SPHEvaluator

DX = 0.05
H = 1.3 * DX


def scene():
    """Fluid particles over a wall line at y = 0 (some on it and below it)."""
    rng = np.random.default_rng(7)
    xf = rng.uniform(-0.2, 0.2, 60)
    yf = rng.uniform(-0.02, 0.15, 60)
    yf[:3] = 0.0  # on the line: no force from Monaghan's, no division by zero
    fluid = get_particle_array(name="fluid", x=xf, y=yf, h=H, m=rng.uniform(1, 2, 60),
                               additional_props=["cs", "au", "av", "aw"])
    fluid.cs[:] = rng.uniform(5, 15, 60)
    fluid.au[:] = rng.normal(size=60)  # the forces add to what is there
    xw = np.arange(-0.4, 0.4 + 1e-9, DX)
    wall = get_particle_array(name="wall", x=xw, y=0 * xw, h=H, m=rng.uniform(1, 2, xw.size),
                              additional_props=["nx", "ny", "nz", "tx", "ty", "tz"])
    wall.ny[:] = 1.0
    wall.tx[:] = 1.0
    return fluid, wall


def as_dict(pa):
    return {k: np.array(v) for k, v in pa.properties.items()}


K, BETA, HK = 4.0, 1.5, 0.5 * H  # MK's force reaches 2 HK = H: within the search


def run_both():
    """Both forces in one compiled module (one copy of the fluid each):
    the fluid before, and after each force."""
    fluid, wall = scene()
    before = as_dict(fluid)
    fluid_mk = fluid.copy()
    fluid_mk.set_name("fluid_mk")
    eqs = [MonaghanBoundaryForce("fluid", ["wall"], deltap=DX),
           MonaghanKajtarBoundaryForce("fluid_mk", ["wall"], K=K, beta=BETA, h=HK)]
    SPHEvaluator([fluid, fluid_mk, wall], [Group(eqs)], dim=2,
                 kernel=CubicSpline(dim=2)).evaluate()
    return before, as_dict(wall), as_dict(fluid), as_dict(fluid_mk)


def test_monaghan_boundary_force_against_brute_force():
    f, w, out, _ = run_both()
    pr = make_pairs(f, radius_scale=2.0, source=w)
    along, y = pr.XIJ[:, 0], pr.XIJ[:, 1]  # tangent x, normal y
    q = y / f["h"][pr.i]
    gamma = np.select([(q > 0) & (q <= 2 / 3), (q > 2 / 3) & (q <= 1), (q > 1) & (q <= 2)],
                      [2 / 3 + 0 * q, 2 * q * (1 - 0.75 * q), 0.5 * (2 - q) ** 2], 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        force = np.where((gamma > 0) & (np.abs(along) <= DX),
                         w["m"][pr.j] / (f["m"][pr.i] + w["m"][pr.j]) * gamma
                         * (1 - np.abs(along) / DX) * 0.02 * f["cs"][pr.i] ** 2 / y, 0.0)
    av = f["av"] + np.bincount(pr.i, force, minlength=len(f["x"]))
    np.testing.assert_allclose(out["av"], av, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(out["au"], f["au"])  # along the normal only
    assert np.all(np.isfinite(out["av"]))
    above = (f["y"] > 0) & (f["y"] < 2 * H)
    assert np.all(out["av"][above] > 0)  # pushed away from the wall
    assert np.all(out["av"][f["y"] <= 0] == 0)


def test_monaghan_kajtar_boundary_force_against_brute_force():
    f, w, _, out = run_both()
    beta, h = BETA, HK
    pr = make_pairs(f, radius_scale=2.0, source=w)
    r = np.sqrt(pr.R2IJ)
    q = r / h
    kern = np.where(q < 2, (1 + 2.5 * q + 2 * q * q) * (2 - q) ** 5, 0.0)
    fac = K / beta * kern / pr.R2IJ * 2 * w["m"][pr.j] / (f["m"][pr.i] + w["m"][pr.j])
    n = len(f["x"])
    au = f["au"] + np.bincount(pr.i, fac * pr.XIJ[:, 0], minlength=n)
    av = f["av"] + np.bincount(pr.i, fac * pr.XIJ[:, 1], minlength=n)
    np.testing.assert_allclose(out["au"], au, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out["av"], av, rtol=1e-12, atol=1e-12)
    assert np.abs(av - f["av"]).max() > 1.0
    assert wendland_quintic(2.0, 1.0) == 0.0 and wendland_quintic(0.0, 1.0) == 32.0


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match="deltap"):
        MonaghanBoundaryForce("fluid", ["wall"], deltap=0.0)
    with pytest.raises(ValueError, match="beta"):
        MonaghanKajtarBoundaryForce("fluid", ["wall"], K=1.0, h=0.1)
