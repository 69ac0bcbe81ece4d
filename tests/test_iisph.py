"""psph.sph.iisph: each equation against a brute-force NumPy sum, the
scheme's groups (PySPH's), and short runs of the scheme."""

import numpy as np
import pytest
from sph_reference import _pair_sum, assert_close, state

from psph.base.kernels import CubicSpline
from psph.base.utils import get_particle_array_iisph
from psph.sph.equation import Group
from psph.sph.iisph import (
    AdvectionAcceleration,
    ComputeAII,
    ComputeAIIBoundary,
    ComputeDII,
    ComputeDIIBoundary,
    ComputeDIJPJ,
    ComputeRhoAdvection,
    ComputeRhoBoundary,
    IISPHScheme,
    IISPHStep,
    NumberDensity,
    PressureForce,
    PressureForceBoundary,
    PressureSolve,
    PressureSolveBoundary,
    SummationDensityBoundary,
    ViscosityAcceleration,
    ViscosityAccelerationBoundary,
)
from psph.sph.integrator import EulerIntegrator
from psph.tools.sph_evaluator import SPHEvaluator

KERNEL = CubicSpline(dim=2)
RHO0 = 1000.0
DT = 1e-3


def scene(seed=0):
    """A jittered 8 x 6 block of fluid over 3 rows of boundary, random state."""
    rng = np.random.default_rng(seed)
    dx = 0.1
    xf, yf = (a.ravel() for a in np.meshgrid(np.arange(8) * dx, np.arange(6) * dx))
    xf = xf + 0.2 * dx * (rng.random(xf.size) - 0.5)
    yf = yf + 0.2 * dx * (rng.random(yf.size) - 0.5)
    xb, yb = (a.ravel() for a in np.meshgrid(np.arange(-2, 10) * dx, -np.arange(1, 4) * dx))
    nf, nb = xf.size, xb.size
    fluid = get_particle_array_iisph(
        name="fluid", x=xf, y=yf, h=1.3 * dx, m=RHO0 * dx * dx,
        rho=RHO0 * rng.uniform(0.98, 1.02, nf), u=rng.normal(size=nf),
        v=rng.normal(size=nf), p=rng.uniform(0, 100, nf))
    for prop in ("uadv", "vadv", "dii0", "dii1", "piter", "dijpj0", "dijpj1", "aii",
                 "rho_adv"):
        fluid.properties[prop][:] = rng.normal(size=nf)
    fluid.aii[:] = rng.uniform(-2e-3, -1e-3, nf)
    fluid.rho_adv[:] = RHO0 * rng.uniform(0.98, 1.02, nf)
    fluid.piter[:] = rng.uniform(0, 100, nf)
    solid = get_particle_array_iisph(name="solid", x=xb, y=yb, h=1.3 * dx, m=RHO0 * dx * dx,
                                     rho=RHO0, u=0.1 * rng.normal(size=nb))
    solid.V[:] = rng.uniform(0.9, 1.1, nb) / (dx * dx)
    return fluid, solid


def evaluate(arrays, equations, dt=DT):
    SPHEvaluator(arrays, [Group(equations)], dim=2, kernel=KERNEL).evaluate(0.0, dt)


def vec(d, prefix, i):
    return np.array([d[prefix + "0"][i], d[prefix + "1"][i], d[prefix + "2"][i]])


def test_dii_and_boundary():
    fluid, solid = scene(1)
    f, s = state(fluid), state(solid)
    evaluate([fluid, solid], [ComputeDII("fluid", ["fluid"]),
                              ComputeDIIBoundary("fluid", ["solid"], rho0=RHO0)])
    ref = _pair_sum(f, [f], KERNEL, 2, True,
                    lambda d, s_, p: -s_["m"][p.j] / d["rho"][p.i] ** 2 * p.DWIJ, 3)
    ref += _pair_sum(f, [s], KERNEL, 2, True,
                     lambda d, s_, p: -RHO0 / s_["V"][p.j] / d["rho"][p.i] ** 2 * p.DWIJ, 3)
    got = np.column_stack([fluid.dii0, fluid.dii1, fluid.dii2])
    assert_close(got, ref, "dii")


def test_rho_advection_and_aii():
    fluid, solid = scene(2)
    f, s = state(fluid), state(solid)
    evaluate([fluid, solid], [ComputeRhoAdvection("fluid", ["fluid"]),
                              ComputeAII("fluid", ["fluid"]),
                              ComputeRhoBoundary("fluid", ["solid"], rho0=RHO0),
                              ComputeAIIBoundary("fluid", ["solid"], rho0=RHO0)])

    def adv(d, s_, p, ghost):
        us = (s_["u"][p.j], s_["v"][p.j], s_["w"][p.j]) if ghost else \
            (s_["uadv"][p.j], s_["vadv"][p.j], s_["wadv"][p.j])
        du = np.array([d["uadv"][p.i] - us[0], d["vadv"][p.i] - us[1],
                       d["wadv"][p.i] - us[2]])
        w = RHO0 / s_["V"][p.j] if ghost else s_["m"][p.j]
        return np.array([DT * w * du @ p.DWIJ])

    rho_adv = f["rho"] + _pair_sum(f, [f], KERNEL, 2, True,
                                   lambda d, s_, p: adv(d, s_, p, False), 1)[:, 0]
    rho_adv += _pair_sum(f, [s], KERNEL, 2, True, lambda d, s_, p: adv(d, s_, p, True), 1)[:, 0]
    assert_close(fluid.rho_adv, rho_adv, "rho_adv")
    np.testing.assert_array_equal(fluid.p0, f["p"])
    np.testing.assert_array_equal(fluid.piter, 0.5 * f["p"])

    def aii(d, s_, p, ghost):
        fac = d["m"][p.i] / d["rho"][p.i] ** 2
        w = RHO0 / s_["V"][p.j] if ghost else s_["m"][p.j]
        return np.array([w * (vec(d, "dii", p.i) - fac * p.DWIJ) @ p.DWIJ])

    ref = _pair_sum(f, [f], KERNEL, 2, True, lambda d, s_, p: aii(d, s_, p, False), 1)[:, 0]
    ref += _pair_sum(f, [s], KERNEL, 2, True, lambda d, s_, p: aii(d, s_, p, True), 1)[:, 0]
    assert_close(fluid.aii, ref, "aii")


def test_dijpj_pressure_solve_and_force():
    fluid, solid = scene(3)
    f, s = state(fluid), state(solid)
    evaluate([fluid], [ComputeDIJPJ("fluid", ["fluid"])])
    dijpj = _pair_sum(f, [f], KERNEL, 2, True,
                      lambda d, s_, p: -s_["m"][p.j] * s_["piter"][p.j] /
                      s_["rho"][p.j] ** 2 * p.DWIJ, 3)
    assert_close(np.column_stack([fluid.dijpj0, fluid.dijpj1, fluid.dijpj2]), dijpj, "dijpj")
    f = state(fluid)
    solve = PressureSolve("fluid", ["fluid"], rho0=RHO0, omega=0.5)
    evaluate([fluid, solid], [solve, PressureSolveBoundary("fluid", ["solid"], rho0=RHO0)])

    def offdiag(d, s_, p):
        fac = d["m"][p.i] * d["piter"][p.i] / d["rho"][p.i] ** 2
        t = (vec(d, "dijpj", p.i) - vec(s_, "dii", p.j) * s_["piter"][p.j] -
             (vec(s_, "dijpj", p.j) - fac * p.DWIJ))
        return np.array([s_["m"][p.j] * t @ p.DWIJ])

    sigma = _pair_sum(f, [f], KERNEL, 2, True, offdiag, 1)[:, 0]
    sigma += _pair_sum(f, [s], KERNEL, 2, True, lambda d, s_, p: np.array(
        [RHO0 / s_["V"][p.j] * vec(d, "dijpj", p.i) @ p.DWIJ]), 1)[:, 0]
    rhs = RHO0 - f["rho_adv"] - sigma * DT * DT
    diag = f["aii"] * DT * DT
    p = np.maximum(0.5 * f["piter"] + 0.5 / diag * rhs, 0.0)
    assert (p > 0).any() and (p == 0).any()
    assert_close(fluid.p, p, "p")
    np.testing.assert_array_equal(fluid.piter, fluid.p)
    comp = np.where(p != 0, np.abs(p * diag - rhs) + RHO0, RHO0)
    assert_close(fluid.compression, comp, "compression")
    assert solve.compression == pytest.approx(abs(comp.mean() - RHO0) / RHO0, rel=1e-12)
    assert solve.converged() == (1.0 if solve.compression <= 1e-2 else -1.0)

    f = state(fluid)
    evaluate([fluid, solid], [PressureForce("fluid", ["fluid"]),
                              PressureForceBoundary("fluid", ["solid"], rho0=RHO0)])
    acc = _pair_sum(f, [f], KERNEL, 2, True, lambda d, s_, p: -s_["m"][p.j] * (
        d["p"][p.i] / d["rho"][p.i] ** 2 + s_["p"][p.j] / s_["rho"][p.j] ** 2) * p.DWIJ, 3)
    acc += _pair_sum(f, [s], KERNEL, 2, True, lambda d, s_, p: -d["p"][p.i] /
                     d["rho"][p.i] ** 2 * RHO0 / s_["V"][p.j] * p.DWIJ, 3)
    assert_close(np.column_stack([fluid.au, fluid.av, fluid.aw]), acc, "a")
    speed = np.hypot(f["uadv"], f["vadv"])
    assert_close(fluid.dt_cfl, 2.0 * speed, "dt_cfl")


def test_advection_with_viscosity():
    fluid, solid = scene(4)
    f, s = state(fluid), state(solid)
    nu = 0.01
    evaluate([fluid, solid], [AdvectionAcceleration("fluid", None, gy=-9.81),
                              ViscosityAcceleration("fluid", ["fluid"], nu=nu),
                              ViscosityAccelerationBoundary("fluid", ["solid"], rho0=RHO0,
                                                            nu=nu)])
    a = _pair_sum(f, [f], KERNEL, 2, True, lambda d, s_, p: 2 * nu * s_["m"][p.j] /
                  p.RHOIJ * (p.DWIJ @ p.XIJ) / (p.R2IJ + p.EPS) * p.VIJ, 3)
    a += _pair_sum(f, [s], KERNEL, 2, True, lambda d, s_, p: 2 * nu * RHO0 /
                   (s_["V"][p.j] * d["rho"][p.i]) * (p.DWIJ @ p.XIJ) / (p.R2IJ + p.EPS) *
                   p.VIJ, 3)
    a[:, 1] += -9.81
    assert_close(np.column_stack([fluid.au, fluid.av, fluid.aw]), a, "a")
    assert_close(fluid.uadv, f["u"] + DT * a[:, 0], "uadv")
    assert_close(fluid.vadv, f["v"] + DT * a[:, 1], "vadv")


def test_boundary_density_terms():
    fluid, solid = scene(5)
    f, s = state(fluid), state(solid)
    evaluate([solid], [NumberDensity("solid", ["solid"])])
    nd = _pair_sum(s, [s], KERNEL, 2, True, lambda d, s_, p: np.array([p.WIJ]), 1)[:, 0]
    assert_close(solid.V, nd, "V")
    s = state(solid)
    fluid.rho[:] = 0.0
    evaluate([fluid, solid], [SummationDensityBoundary("fluid", ["solid"], rho0=RHO0)])
    ref = _pair_sum(f, [s], KERNEL, 2, True,
                    lambda d, s_, p: np.array([RHO0 / s_["V"][p.j] * p.WIJ]), 1)[:, 0]
    assert_close(fluid.rho, ref, "rho")


def test_scheme_groups_are_pysphs():
    s = IISPHScheme(["fluid"], ["solid"], dim=2, rho0=RHO0, nu=0.01, gy=-9.81)
    names = []
    for g in s.get_equations():
        if g.has_subgroups:
            names.append(("iterate", g.max_iterations, g.min_iterations,
                          [[type(e).__name__ for e in sub.equations] for sub in g.equations]))
        else:
            names.append((g.real, [type(e).__name__ for e in g.equations]))
    assert names == [
        (True, ["NumberDensity"]),
        (False, ["SummationDensity"]),
        (False, ["SummationDensityBoundary"]),
        (False, ["AdvectionAcceleration", "ComputeDII", "ViscosityAcceleration",
                 "ViscosityAccelerationBoundary", "ComputeDIIBoundary"]),
        (True, ["ComputeRhoAdvection", "ComputeAII", "ComputeRhoBoundary",
                "ComputeAIIBoundary"]),
        ("iterate", 30, 2, [["ComputeDIJPJ"], ["PressureSolve", "PressureSolveBoundary"]]),
        (True, ["PressureForce", "PressureForceBoundary"]),
    ]
    s.configure_solver(dt=1e-4, tf=1e-3)
    integ = s.get_solver().integrator
    assert isinstance(integ, EulerIntegrator) and isinstance(integ.steppers["fluid"],
                                                             IISPHStep)


def test_scheme_runs_a_spinning_drop():
    """A drop with the divergence-free velocity u = -w x, v = w y (PySPH's
    elliptical drop): the pressure solve converges, the density stays at
    rho0, the pressure is non-negative. (That psph's IISPH equals PySPH's on
    this drop, to 1e-15, is shown by scripts/port_pysph.py --schemes.)"""
    from psph.sph.iisph import SummationDensity

    dx = 0.05
    xs = np.arange(-0.5, 0.5 + 1e-9, dx)
    x, y = (a.ravel() for a in np.meshgrid(xs, xs))
    inside = x * x + y * y <= 0.25
    x, y = x[inside], y[inside]
    fluid = get_particle_array_iisph(name="fluid", x=x, y=y, h=1.3 * dx, m=RHO0 * dx * dx,
                                     rho=RHO0, u=-10.0 * x, v=10.0 * y)
    # Masses for a density 0.2 % above rho0 in the middle of the lattice.
    SPHEvaluator([fluid], [Group([SummationDensity("fluid", ["fluid"])])], dim=2,
                 kernel=KERNEL).evaluate()
    fluid.m[:] *= 1.002 * RHO0 / fluid.rho.max()
    s = IISPHScheme(["fluid"], [], dim=2, rho0=RHO0, tolerance=1e-3)
    s.setup_properties([fluid])
    s.configure_solver(dt=5e-4, tf=5e-3, pfreq=1000)
    solver = s.get_solver()
    solver.setup([fluid], s.get_equations())
    solver.set_disable_output(True)
    ae = solver.integrator.acceleration_eval
    evaluated_at = []
    compute = ae.compute
    ae.compute = lambda t, dt: (evaluated_at.append(t), compute(t, dt))[1]
    solver.solve(show_progress=False)
    # As PySPH, the initial state is evaluated once before the first (Euler)
    # step even at a fixed step: the warm start of the first solve
    # (piter = p/2) starts from its pressure.
    assert len(evaluated_at) == solver.count + 1 == 11 and evaluated_at[:2] == [0.0, 0.0]
    solve = [e for g in s.get_equations() if g.has_subgroups for sub in g.equations
             for e in sub.equations if isinstance(e, PressureSolve)]
    assert len(solve) == 1
    n = fluid.num_real_particles
    r = np.hypot(fluid.x[:n], fluid.y[:n])
    p = fluid.p[:n]
    assert np.all(np.isfinite(p)) and np.all(p >= 0.0) and p.max() > 0.0
    # The last solve converged: the mean compression is within the tolerance.
    assert solve[0].converged() > 0 and solve[0].compression <= 1e-3
    rho = fluid.rho[:n][r < 0.35]
    assert abs(np.median(rho) / RHO0 - 1.0) < 1e-2 and np.abs(rho / RHO0 - 1.0).max() < 0.02
    # IISPH's velocity update: u = u_adv + dt a_p (no body force here).
    np.testing.assert_allclose(fluid.u[:n], fluid.uadv[:n] + 5e-4 * fluid.au[:n],
                               rtol=1e-12, atol=1e-12)


def _periodic_vortex_run(offset):
    """Taylor-Green vortex on a periodic unit square, every particle moved by
    ``offset`` (wrapped): 6 IISPH steps; returns the final state, unshifted and
    in the lattice's order."""
    from psph.base.nnps import DomainManager

    n = 16
    dx = 1.0 / n
    xs = (np.arange(n) + 0.5) * dx
    x0, y0 = (a.ravel() for a in np.meshgrid(xs, xs))
    rng = np.random.default_rng(3)
    x0 = x0 + 0.1 * dx * rng.uniform(-1, 1, x0.size)
    y0 = y0 + 0.1 * dx * rng.uniform(-1, 1, y0.size)
    u = -np.cos(2 * np.pi * x0) * np.sin(2 * np.pi * y0)
    v = np.sin(2 * np.pi * x0) * np.cos(2 * np.pi * y0)
    fluid = get_particle_array_iisph(name="fluid", x=(x0 + offset[0]) % 1.0,
                                     y=(y0 + offset[1]) % 1.0, h=1.3 * dx,
                                     m=RHO0 * dx * dx, rho=RHO0, u=u, v=v)
    fluid.gid[:] = np.arange(x0.size)
    s = IISPHScheme(["fluid"], [], dim=2, rho0=RHO0, tolerance=1e-3, has_ghosts=True)
    s.setup_properties([fluid])
    s.configure_solver(dt=2e-3, tf=1.2e-2, pfreq=1000)
    solver = s.get_solver()
    solver.setup([fluid], s.get_equations(),
                 domain=DomainManager(xmin=0.0, xmax=1.0, ymin=0.0, ymax=1.0,
                                      periodic_in_x=True, periodic_in_y=True))
    solver.set_disable_output(True)
    solver.solve(show_progress=False)
    k = fluid.num_real_particles
    order = np.argsort(fluid.gid[:k])
    out = {p: fluid.properties[p][:k][order].copy() for p in ("x", "y", "u", "v", "p")}
    out["x"] = (out["x"] - offset[0]) % 1.0
    out["y"] = (out["y"] - offset[1]) % 1.0
    return out, solver.count


def test_periodic_solve_is_translation_invariant():
    """A periodic flow moved by a fraction of its box gives the same solution:
    the ghost copies carry every iterate of the pressure solve (psph refreshes
    them after each pass that writes what they are read for). PySPH 1.0b2
    fails this check by 3.6 % in p on its taylor_green.py (see
    docs/porting.md)."""
    a, steps = _periodic_vortex_run((0.0, 0.0))
    b, _ = _periodic_vortex_run((0.37, 0.185))
    assert steps == 6 and np.abs(a["p"]).max() > 0
    d = (a["x"] - b["x"] + 0.5) % 1.0 - 0.5
    assert np.abs(d).max() < 1e-12
    for prop in ("u", "v", "p"):
        scale = np.abs(a[prop]).max()
        assert np.abs(a[prop] - b[prop]).max() < 1e-10 * scale, prop
