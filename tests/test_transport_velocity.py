"""The transport-velocity equations against a NumPy brute-force evaluation.

Each equation runs alone through :class:`psph.tools.sph_evaluator.SPHEvaluator`
on random 2D particles (random h, masses, densities, pressures, velocities)
and is compared, to 1e-12 relative, with the same formula evaluated over all
pairs in NumPy (:mod:`tvf_reference`); one case is periodic in x and y. The
wall equations (Adami, Hu & Adams 2012) run on a random fluid above a random
wall block, some of whose particles are out of reach of any fluid particle.
"""

from __future__ import annotations

import numpy as np
import pytest
from tvf_reference import (
    make_pairs,
    ref_artificial_stress,
    ref_pressure_gradient,
    ref_state_equation,
    ref_summation_density,
    ref_tvf_artificial_viscosity,
    ref_tvf_continuity,
    ref_viscosity,
    ref_wall_artificial_viscosity,
    ref_wall_no_slip,
    ref_wall_pressure,
    ref_wall_repulsion,
    ref_wall_velocity,
    relative_error,
)

from psph.base.kernels import QuinticSpline
from psph.base.nnps import DomainManager
from psph.base.utils import get_particle_array
from psph.sph.equation import Group
from psph.sph.wc.transport_velocity import (
    ClampWallPressure,
    ContinuitySolid,
    MomentumEquationArtificialStress,
    MomentumEquationArtificialViscosity,
    MomentumEquationPressureGradient,
    MomentumEquationViscosity,
    SetFreeSlipWallVelocity,
    SetWallVelocity,
    SolidWallArtificialViscosity,
    SolidWallNoSlipBC,
    SolidWallPressureBC,
    SolidWallRepulsion,
    StateEquation,
    SummationDensity,
    VolumeFromMassDensity,
    VolumeSummation,
)
from psph.sph.wc.transport_velocity import ContinuityEquation as TVFContinuityEquation
from psph.tools.sph_evaluator import SPHEvaluator

TOL = 1e-12
PROPS = ["V", "uhat", "vhat", "what", "auhat", "avhat", "awhat"]


def random_fluid(n: int = 160, seed: int = 0, hmin: float = 0.08, hmax: float = 0.11):
    rng = np.random.default_rng(seed)
    x, y = rng.random(n), rng.random(n)
    u, v = rng.normal(size=n), rng.normal(size=n)
    pa = get_particle_array(
        name="fluid", x=x, y=y, u=u, v=v, h=rng.uniform(hmin, hmax, n),
        m=rng.uniform(0.8, 1.2, n) / n, rho=rng.uniform(0.9, 1.1, n),
        p=rng.normal(size=n), additional_props=PROPS)
    pa.uhat[:] = u + 0.1 * rng.normal(size=n)
    pa.vhat[:] = v + 0.1 * rng.normal(size=n)
    # A number density consistent with the masses (V ~ rho / m), but random.
    pa.V[:] = pa.rho / pa.m * rng.uniform(0.9, 1.1, n)
    return pa


def real_copy(pa) -> dict:
    n = pa.num_real_particles
    return {k: np.array(v[:n]) for k, v in pa.properties.items()}


def evaluate(pa, equations, periodic: bool):
    dm = DomainManager(xmin=0.0, xmax=1.0, ymin=0.0, ymax=1.0, periodic_in_x=True,
                       periodic_in_y=True) if periodic else None
    ev = SPHEvaluator([pa], [Group(equations)], dim=2, kernel=QuinticSpline(dim=2),
                      domain_manager=dm)
    ev.evaluate()
    return real_copy(pa)


CASES = [pytest.param(False, id="open"), pytest.param(True, id="periodic")]


@pytest.mark.parametrize("periodic", CASES)
def test_summation_density(periodic):
    pa = random_fluid(seed=1)
    before = real_copy(pa)
    out = evaluate(pa, [SummationDensity(dest="fluid", sources=["fluid"])], periodic)
    ref = ref_summation_density(before, make_pairs(before, box=1.0 if periodic else None))
    assert relative_error(out["V"], ref["V"]) < TOL
    assert relative_error(out["rho"], ref["rho"]) < TOL


def test_volume_summation():
    pa = random_fluid(seed=2)
    before = real_copy(pa)
    out = evaluate(pa, [VolumeSummation(dest="fluid", sources=["fluid"])], False)
    ref = ref_summation_density(before, make_pairs(before))
    assert relative_error(out["V"], ref["V"]) < TOL
    np.testing.assert_array_equal(out["rho"], before["rho"])


@pytest.mark.parametrize("b", [1.0, 7.0])
def test_state_equation(b):
    pa = random_fluid(seed=3)
    before = real_copy(pa)
    out = evaluate(pa, [StateEquation(dest="fluid", sources=None, p0=100.0, rho0=1.0, b=b)],
                   False)
    ref = ref_state_equation(before, 100.0, 1.0, b)
    assert relative_error(out["p"], ref["p"]) < TOL


@pytest.mark.parametrize("periodic", CASES)
def test_pressure_gradient_and_background_pressure(periodic):
    pa = random_fluid(seed=4)
    before = real_copy(pa)
    g = (0.3, -9.81, 0.0)
    eq = MomentumEquationPressureGradient(dest="fluid", sources=["fluid"], pb=50.0,
                                          gx=g[0], gy=g[1])
    out = evaluate(pa, [eq], periodic)
    ref = ref_pressure_gradient(before, make_pairs(before, box=1.0 if periodic else None),
                                pb=50.0, g=g)
    for prop in ("au", "av", "auhat", "avhat"):
        assert relative_error(out[prop], ref[prop]) < TOL, prop
    assert np.all(out["aw"] == 0.0) and np.all(out["awhat"] == 0.0)


def test_pressure_gradient_body_force_ramp():
    pa = random_fluid(seed=5)
    before = real_copy(pa)
    eq = MomentumEquationPressureGradient(dest="fluid", sources=["fluid"], pb=0.0, gy=-2.0,
                                          tdamp=1.0)
    ev = SPHEvaluator([pa], [Group([eq])], dim=2, kernel=QuinticSpline(dim=2))
    ev.evaluate(t=0.25)
    ramp = 0.5 * (np.sin(np.pi * (0.25 - 0.5)) + 1.0)
    ref = ref_pressure_gradient(before, make_pairs(before), pb=0.0, g=(0.0, -2.0 * ramp, 0.0))
    assert relative_error(real_copy(pa)["av"], ref["av"]) < TOL


@pytest.mark.parametrize("periodic", CASES)
def test_viscosity(periodic):
    pa = random_fluid(seed=6)
    before = real_copy(pa)
    out = evaluate(pa, [MomentumEquationViscosity(dest="fluid", sources=["fluid"], nu=0.01)],
                   periodic)
    ref = ref_viscosity(before, make_pairs(before, box=1.0 if periodic else None), nu=0.01)
    assert relative_error(out["au"], ref[:, 0]) < TOL
    assert relative_error(out["av"], ref[:, 1]) < TOL


def test_viscosity_regularisation():
    pa = random_fluid(seed=8)
    before = real_copy(pa)
    eq = MomentumEquationViscosity(dest="fluid", sources=["fluid"], nu=0.02, eps=1e-6)
    out = evaluate(pa, [eq], False)
    pr = make_pairs(before)
    ref = ref_viscosity(before, pr, nu=0.02, eps=1e-6)
    assert relative_error(out["au"], ref[:, 0]) < TOL
    assert relative_error(out["av"], ref[:, 1]) < TOL
    # The default regularisation is a different operator (the test can see eps).
    assert relative_error(ref_viscosity(before, pr, nu=0.02)[:, 0], ref[:, 0]) > 1e-4


@pytest.mark.parametrize("periodic", CASES)
def test_artificial_stress(periodic):
    pa = random_fluid(seed=7)
    before = real_copy(pa)
    out = evaluate(pa, [MomentumEquationArtificialStress(dest="fluid", sources=["fluid"])],
                   periodic)
    ref = ref_artificial_stress(before, make_pairs(before, box=1.0 if periodic else None))
    assert relative_error(out["au"], ref[:, 0]) < TOL
    assert relative_error(out["av"], ref[:, 1]) < TOL


def test_uniform_lattice_has_no_background_force():
    """On a periodic uniform lattice the number density is uniform and the
    background pressure pushes nobody (a check independent of the reference)."""
    nx = 20
    dx = 1.0 / nx
    xs = (np.arange(nx) + 0.5) * dx
    x, y = (a.ravel() for a in np.meshgrid(xs, xs))
    pa = get_particle_array(name="fluid", x=x, y=y, h=dx, m=dx * dx, rho=1.0, p=1.0,
                            additional_props=PROPS)
    out = evaluate(pa, [SummationDensity(dest="fluid", sources=["fluid"])], True)
    assert np.ptp(out["V"]) < 1e-9 * out["V"][0]
    assert abs(out["rho"][0] - 1.0) < 1e-3
    out = evaluate(pa, [MomentumEquationPressureGradient(dest="fluid", sources=["fluid"],
                                                         pb=100.0)], True)
    assert np.max(np.abs(out["auhat"])) < 1e-9
    assert np.max(np.abs(out["au"])) < 1e-11


# -- solid walls ----------------------------------------------------------------------
WALL_PROPS = ["V", "wij", "uf", "vf", "wf", "ug", "vg", "wg", "cs",
              {"name": "normal", "stride": 3}]


def fluid_and_wall(seed: int):
    """A random fluid in the unit square and a random wall block below it
    (y in [-0.3, 0]) moving and accelerating at random; its last 5 particles
    are far below, with no fluid neighbour."""
    rng = np.random.default_rng(seed)
    fluid = random_fluid(n=120, seed=seed)
    fluid.add_property("cs")
    fluid.cs[:] = rng.uniform(9.0, 11.0, fluid.get_number_of_particles())
    n = 60
    x = rng.random(n)
    y = -0.3 * rng.random(n)
    y[-5:] = -2.0 - rng.random(5)
    theta = rng.uniform(0.0, 2.0 * np.pi, n)
    wall = get_particle_array(
        name="wall", x=x, y=y, h=rng.uniform(0.08, 0.11, n), m=rng.uniform(0.8, 1.2, n) / n,
        rho=rng.uniform(0.9, 1.1, n), p=rng.normal(size=n), u=rng.normal(size=n),
        v=rng.normal(size=n), au=rng.normal(size=n), av=rng.normal(size=n),
        additional_props=WALL_PROPS)
    wall.normal[0::3] = np.cos(theta)
    wall.normal[1::3] = np.sin(theta)
    wall.V[:] = wall.rho / wall.m * rng.uniform(0.9, 1.1, n)
    wall.ug[:] = rng.normal(size=n)
    wall.vg[:] = rng.normal(size=n)
    wall.cs[:] = rng.uniform(9.0, 11.0, n)
    return fluid, wall


def evaluate_pair(fluid, wall, eq) -> tuple[dict, dict]:
    ev = SPHEvaluator([fluid, wall], [Group([eq])], dim=2, kernel=QuinticSpline(dim=2))
    ev.evaluate()
    return real_copy(fluid), real_copy(wall)


@pytest.mark.parametrize("b", [1.0, 7.0])
def test_solid_wall_pressure_bc(b):
    fluid, wall = fluid_and_wall(seed=11)
    f0, w0 = real_copy(fluid), real_copy(wall)
    g = (0.5, -9.81, 0.0)
    eq = SolidWallPressureBC(dest="wall", sources=["fluid"], rho0=1.0, p0=3.0, b=b,
                             gx=g[0], gy=g[1])
    _, out = evaluate_pair(fluid, wall, eq)
    ref = ref_wall_pressure(w0, f0, make_pairs(w0, source=f0), rho0=1.0, p0=3.0, b=b, g=g)
    for prop in ("p", "rho", "wij"):
        assert relative_error(out[prop], ref[prop]) < TOL, prop
    # The far particles see no fluid: zero pressure, the reference density.
    assert np.all(out["p"][-5:] == 0.0) and np.allclose(out["rho"][-5:], 1.0)
    assert np.count_nonzero(out["wij"][:-5] > 0.0) > 30  # most see fluid


def test_solid_wall_pressure_bc_keeps_density_positive():
    fluid, wall = fluid_and_wall(seed=12)
    fluid.p[:] = -10.0  # far below -p0
    _, out = evaluate_pair(fluid, wall, SolidWallPressureBC(dest="wall", sources=["fluid"],
                                                            rho0=1.0, p0=1.0, b=7.0))
    assert np.all(out["rho"] > 0.0) and np.all(np.isfinite(out["rho"]))


def test_solid_wall_pressure_bc_rejects_bad_reference():
    with pytest.raises(ValueError, match="SolidWallPressureBC.*p0 must be positive"):
        SolidWallPressureBC(dest="wall", sources=["fluid"], rho0=1.0, p0=0.0)


@pytest.mark.parametrize("free_slip", [False, True], ids=["no-slip", "free-slip"])
def test_set_wall_velocity(free_slip):
    fluid, wall = fluid_and_wall(seed=13)
    f0, w0 = real_copy(fluid), real_copy(wall)
    w0["normal"] = np.array(wall.normal)  # stride 3 (all particles are real)
    eq = (SetFreeSlipWallVelocity if free_slip else SetWallVelocity)(dest="wall",
                                                                     sources=["fluid"])
    _, out = evaluate_pair(fluid, wall, eq)
    ref = ref_wall_velocity(w0, f0, make_pairs(w0, source=f0), free_slip=free_slip)
    for prop in ("uf", "vf", "ug", "vg", "wij"):
        assert relative_error(out[prop], ref[prop]) < TOL, prop
    assert np.all(out["wg"] == 0.0)
    # Relative to the wall, the ghost velocity is the mirror image of the fluid's:
    # all of it (no-slip) or only its normal part (free slip).
    rel_f = np.column_stack([out["uf"] - w0["u"], out["vf"] - w0["v"]])
    rel_g = np.column_stack([out["ug"] - w0["u"], out["vg"] - w0["v"]])
    nrm = w0["normal"].reshape(-1, 3)[:, :2]
    if free_slip:
        np.testing.assert_allclose(np.einsum("ka,ka->k", rel_g, nrm),
                                   -np.einsum("ka,ka->k", rel_f, nrm), atol=1e-12)
        tang = np.column_stack([-nrm[:, 1], nrm[:, 0]])
        np.testing.assert_allclose(np.einsum("ka,ka->k", rel_g, tang),
                                   np.einsum("ka,ka->k", rel_f, tang), atol=1e-12)
    else:
        np.testing.assert_allclose(rel_g, -rel_f, atol=1e-12)
    # No fluid near: the wall's own velocity.
    np.testing.assert_allclose(out["ug"][-5:], w0["u"][-5:], atol=1e-14)


def test_solid_wall_no_slip_bc():
    fluid, wall = fluid_and_wall(seed=14)
    f0, w0 = real_copy(fluid), real_copy(wall)
    fluid.au[:] = 0.0
    fluid.av[:] = 0.0
    _, _ = evaluate_pair(fluid, wall, SolidWallNoSlipBC(dest="fluid", sources=["wall"],
                                                        nu=0.05))
    out = real_copy(fluid)
    ref = ref_wall_no_slip(f0, w0, make_pairs(f0, source=w0), nu=0.05)
    assert np.abs(ref[:, 0]).max() > 0
    assert relative_error(out["au"], ref[:, 0]) < TOL
    assert relative_error(out["av"], ref[:, 1]) < TOL


def test_solid_wall_artificial_viscosity():
    fluid, wall = fluid_and_wall(seed=15)
    fluid.au[:] = 0.0
    fluid.av[:] = 0.0
    f0, w0 = real_copy(fluid), real_copy(wall)
    evaluate_pair(fluid, wall, SolidWallArtificialViscosity(dest="fluid", sources=["wall"],
                                                            alpha=0.3))
    out = real_copy(fluid)
    ref = ref_wall_artificial_viscosity(f0, w0, make_pairs(f0, source=w0), alpha=0.3)
    assert np.abs(ref[:, 1]).max() > 0
    assert relative_error(out["au"], ref[:, 0]) < TOL
    assert relative_error(out["av"], ref[:, 1]) < TOL


@pytest.mark.parametrize("rho0", [None, 1.0])
def test_clamp_wall_pressure(rho0):
    fluid, wall = fluid_and_wall(seed=16)
    w0 = real_copy(wall)
    _, out = evaluate_pair(fluid, wall, ClampWallPressure(dest="wall", sources=None, rho0=rho0))
    neg = w0["p"] < 0
    assert neg.any() and (~neg).any()
    np.testing.assert_array_equal(out["p"], np.where(neg, 0.0, w0["p"]))
    expect = np.where(neg, rho0, w0["rho"]) if rho0 is not None else w0["rho"]
    np.testing.assert_array_equal(out["rho"], expect)


def test_solid_wall_repulsion():
    """The safety net against NumPy: the wall fraction, its gradient, and the
    push -k c0^2 max(0, phi - phi0) grad phi added to the acceleration (and
    the time-step record) of the particles beyond the onset only."""
    fluid, wall = fluid_and_wall(seed=17)
    rng = np.random.default_rng(17)
    fluid.add_property("wall_phi")
    fluid.add_property("wall_gradphi", stride=3)
    fluid.add_property("dt_force")
    n = fluid.get_number_of_particles()
    fluid.au[:], fluid.av[:] = rng.normal(size=n), rng.normal(size=n)
    fluid.dt_force[:] = -1.0
    f0, w0 = real_copy(fluid), real_copy(wall)
    pairs = make_pairs(f0, source=w0)
    phi, grad, _ = ref_wall_repulsion(f0, w0, pairs, 1.0, 0.0)
    phi0 = float(np.median(phi[phi > 0]))  # half the particles that see the wall
    eq = SolidWallRepulsion(dest="fluid", sources=["wall"], c0=3.0, k=0.5, phi0=phi0)
    evaluate_pair(fluid, wall, eq)
    out = real_copy(fluid)
    _, _, acc = ref_wall_repulsion(f0, w0, pairs, 0.5 * 3.0 ** 2, phi0)
    assert relative_error(out["wall_phi"], phi) < TOL
    np.testing.assert_allclose(np.array(fluid.wall_gradphi).reshape(-1, 3), grad, rtol=1e-12,
                               atol=1e-12 * np.abs(grad).max())
    pushed = phi > phi0
    assert 10 < pushed.sum() < n - 10
    assert relative_error(out["au"], f0["au"] + acc[:, 0]) < TOL
    assert relative_error(out["av"], f0["av"] + acc[:, 1]) < TOL
    np.testing.assert_allclose(out["dt_force"][pushed],
                               out["au"][pushed] ** 2 + out["av"][pushed] ** 2, rtol=1e-12)
    assert np.all(out["dt_force"][~pushed] == -1.0)
    # it pushes out of the wall (below the fluid): upwards
    assert np.all(acc[pushed, 1] > 0)
    with pytest.raises(ValueError, match="SolidWallRepulsion.*phi0 must lie in"):
        SolidWallRepulsion(dest="fluid", sources=["wall"], c0=1.0, phi0=1.0)
    with pytest.raises(ValueError, match="SolidWallRepulsion.*c0 must be positive"):
        SolidWallRepulsion(dest="fluid", sources=["wall"], c0=0.0)


# -- the equations of the Adami-Hu-Adams and TVF schemes ------------------------------
def test_volume_from_mass_density():
    pa = random_fluid(seed=21)
    before = real_copy(pa)
    out = evaluate(pa, [VolumeFromMassDensity(dest="fluid", sources=None)], False)
    np.testing.assert_allclose(out["V"], before["rho"] / before["m"], rtol=1e-15)


@pytest.mark.parametrize("periodic", CASES)
def test_tvf_continuity_equation(periodic):
    pa = random_fluid(seed=22)
    pa.add_property("arho")
    before = real_copy(pa)
    out = evaluate(pa, [TVFContinuityEquation(dest="fluid", sources=["fluid"])], periodic)
    ref = ref_tvf_continuity(before, make_pairs(before, box=1.0 if periodic else None))
    assert np.abs(ref).max() > 0
    assert relative_error(out["arho"], ref) < TOL


def test_continuity_solid_uses_ghost_velocity():
    fluid, wall = fluid_and_wall(seed=23)
    fluid.add_property("arho")
    fluid.arho[:] = 0.0
    f0, w0 = real_copy(fluid), real_copy(wall)
    evaluate_pair(fluid, wall, ContinuitySolid(dest="fluid", sources=["wall"]))
    ref = ref_tvf_continuity(f0, make_pairs(f0, source=w0), s=w0, ghost=True)
    assert np.abs(ref).max() > 0
    assert relative_error(real_copy(fluid)["arho"], ref) < TOL
    # With the wall's own velocity it would be another number.
    assert relative_error(ref_tvf_continuity(f0, make_pairs(f0, source=w0), s=w0), ref) > 1e-3


@pytest.mark.parametrize("periodic", CASES)
def test_tvf_artificial_viscosity(periodic):
    pa = random_fluid(seed=24)
    pa.au[:] = 0.0
    pa.av[:] = 0.0
    before = real_copy(pa)
    eq = MomentumEquationArtificialViscosity(dest="fluid", sources=["fluid"], c0=10.0,
                                             alpha=0.2)
    out = evaluate(pa, [eq], periodic)
    ref = ref_tvf_artificial_viscosity(before, make_pairs(before, box=1.0 if periodic
                                                          else None), c0=10.0, alpha=0.2)
    assert np.abs(ref).max() > 0
    assert relative_error(out["au"], ref[:, 0]) < TOL
    assert relative_error(out["av"], ref[:, 1]) < TOL
