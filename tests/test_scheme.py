"""Schemes: the equations WCSPHScheme builds, its properties, options and
solver, SchemeChooser, and applications that take everything from a scheme."""

import argparse

import numpy as np
import pytest

from psph.base.kernels import CubicSpline, QuinticSpline, WendlandQuintic
from psph.base.utils import get_particle_array, get_particle_array_wcsph
from psph.solver.application import Application
from psph.solver.solver import Solver
from psph.sph.basic_equations import ContinuityEquation, SummationDensity, XSPHCorrection
from psph.sph.equation import Group
from psph.sph.integrator import (
    EPECIntegrator,
    EulerIntegrator,
    PECIntegrator,
    TVDRK3Integrator,
)
from psph.sph.integrator_step import (
    EulerStep,
    WCSPHBoundaryStep,
    WCSPHStep,
    WCSPHTVDRK3BoundaryStep,
    WCSPHTVDRK3Step,
)
from psph.sph.scheme import Scheme, SchemeChooser, WCSPHScheme
from psph.sph.wc.basic import (
    ContinuityEquationDeltaSPH,
    ContinuityEquationDeltaSPHPreStep,
    MomentumEquation,
    MomentumEquationDeltaSPH,
    TaitEOS,
    TaitEOSHGCorrection,
    UpdateSmoothingLengthFerrari,
)
from psph.tools.sph_evaluator import SPHEvaluator

RHO0 = 1000.0
C0 = 20.0
DX = 0.1
HDX = 1.3
G = -9.81


def make_scheme(**kw):
    args = dict(fluids=["fluid"], solids=["boundary"], dim=2, rho0=RHO0, c0=C0,
                h0=HDX * DX, hdx=HDX, gy=G)
    args.update(kw)
    return WCSPHScheme(**args)


def describe(groups):
    """(real, [(class name, dest, sources)]) per group."""
    return [(g.real, [(type(e).__name__, e.dest, e.sources) for e in g.equations])
            for g in groups]


def tank_arrays(factory=get_particle_array):
    """A 1 x 1 column of water in a 2-wide tank with 3 wall layers."""
    n = round(1.0 / DX)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    xf, yf = (i.ravel() + 0.5) * DX, (j.ravel() + 0.5) * DX
    ii, jj = np.meshgrid(np.arange(-3, 2 * n + 3), np.arange(-3, 2 * n), indexing="ij")
    wall = ~((ii >= 0) & (ii < 2 * n) & (jj >= 0))
    xb, yb = (ii[wall] + 0.5) * DX, (jj[wall] + 0.5) * DX
    m = RHO0 * DX * DX
    fluid = factory(name="fluid", x=xf, y=yf, h=HDX * DX, m=m, rho=RHO0)
    boundary = factory(name="boundary", x=xb, y=yb, h=HDX * DX, m=m, rho=RHO0)
    return [fluid, boundary]


# -- the equations ------------------------------------------------------------------


def test_default_equations():
    groups = make_scheme().get_equations()
    assert describe(groups) == [
        (False, [("TaitEOS", "fluid", None), ("TaitEOS", "boundary", None)]),
        (True, [("ContinuityEquation", "boundary", ["fluid"]),
                ("ContinuityEquation", "fluid", ["fluid", "boundary"]),
                ("MomentumEquation", "fluid", ["fluid", "boundary"]),
                ("XSPHCorrection", "fluid", ["fluid"])]),
    ]
    eos = groups[0].equations[0]
    assert (eos.rho0, eos.c0, eos.gamma, eos.p0) == (RHO0, C0, 7.0, 0.0)
    me = groups[1].equations[2]
    assert (me.alpha, me.beta, me.gx, me.gy, me.gz, me.c0) == (0.1, 0.0, 0.0, G, 0.0, C0)
    assert me.tensile_correction is False
    assert groups[1].equations[3].eps == 0.5


def test_pysph_dam_break_equations():
    """PySPH's dam_break_2d set-up: HG correction on the walls, Ferrari's h."""
    s = make_scheme(hg_correction=True, update_h=True, alpha=0.25, beta=0.5, gamma=1.0)
    groups = s.get_equations()
    assert describe(groups) == [
        (False, [("TaitEOS", "fluid", None), ("TaitEOSHGCorrection", "boundary", None)]),
        (True, [("ContinuityEquation", "boundary", ["fluid"]),
                ("ContinuityEquation", "fluid", ["fluid", "boundary"]),
                ("MomentumEquation", "fluid", ["fluid", "boundary"]),
                ("XSPHCorrection", "fluid", ["fluid"])]),
        (False, [("UpdateSmoothingLengthFerrari", "fluid", None)]),
    ]
    hg = groups[0].equations[1]
    assert isinstance(hg, TaitEOSHGCorrection) and hg.gamma == 1.0
    me = groups[1].equations[2]
    assert (me.alpha, me.beta) == (0.25, 0.5)
    uh = groups[2].equations[0]
    assert isinstance(uh, UpdateSmoothingLengthFerrari)
    assert (uh.dim, uh.hdx) == (2, HDX)


def test_summation_density_and_tensile_correction():
    groups = make_scheme(summation_density=True, tensile_correction=True).get_equations()
    assert describe(groups) == [
        (False, [("SummationDensity", "fluid", ["fluid", "boundary"])]),
        (False, [("TaitEOS", "fluid", None), ("TaitEOS", "boundary", None)]),
        (True, [("ContinuityEquation", "boundary", ["fluid"]),
                ("MomentumEquation", "fluid", ["fluid", "boundary"]),
                ("XSPHCorrection", "fluid", ["fluid"])]),
    ]
    assert isinstance(groups[0].equations[0], SummationDensity)
    assert groups[2].equations[1].tensile_correction is True


def test_delta_sph_equations():
    groups = make_scheme(delta_sph=True, delta=0.2, alpha=0.3).get_equations()
    assert describe(groups) == [
        (False, [("TaitEOS", "fluid", None), ("TaitEOS", "boundary", None)]),
        (False, [("GradientCorrectionPreStep", "fluid", ["fluid"])]),
        (True, [("GradientCorrection", "fluid", ["fluid"]),
                ("ContinuityEquationDeltaSPHPreStep", "fluid", ["fluid"])]),
        (True, [("ContinuityEquation", "boundary", ["fluid"]),
                ("ContinuityEquation", "fluid", ["fluid", "boundary"]),
                ("ContinuityEquationDeltaSPH", "fluid", ["fluid"]),
                ("MomentumEquation", "fluid", ["fluid", "boundary"]),
                ("MomentumEquationDeltaSPH", "fluid", ["fluid"]),
                ("XSPHCorrection", "fluid", ["fluid"])]),
    ]
    assert groups[1].equations[0].dim == 2
    rates = groups[3].equations
    assert isinstance(groups[2].equations[1], ContinuityEquationDeltaSPHPreStep)
    assert isinstance(rates[2], ContinuityEquationDeltaSPH)
    assert (rates[2].delta, rates[2].c0) == (0.2, C0)
    # delta-SPH's viscosity replaces Monaghan's: alpha moves to it.
    assert isinstance(rates[3], MomentumEquation) and rates[3].alpha == 0.0
    assert isinstance(rates[4], MomentumEquationDeltaSPH)
    assert (rates[4].alpha, rates[4].rho0, rates[4].c0) == (0.3, RHO0, C0)


@pytest.mark.parametrize("delta_sph", [False, True])
def test_laminar_viscosity_before_xsph(delta_sph):
    """PySPH inserts the laminar viscosity of each fluid just before its XSPH."""
    from psph.sph.wc.viscosity import LaminarViscosity, LaminarViscosityDeltaSPH

    rates = make_scheme(nu=1e-3, delta_sph=delta_sph).get_equations()[-1].equations
    visc = rates[-2]
    assert type(visc) is (LaminarViscosityDeltaSPH if delta_sph else LaminarViscosity)
    assert (visc.nu, visc.dest, visc.sources) == (1e-3, "fluid", ["fluid", "boundary"])
    if delta_sph:
        assert (visc.dim, visc.rho0) == (2, RHO0)
    assert isinstance(rates[-1], XSPHCorrection)


def test_delta_sph_with_summation_density_keeps_only_the_viscosity():
    groups = make_scheme(delta_sph=True, summation_density=True).get_equations()
    names = [[type(e).__name__ for e in g.equations] for g in groups]
    assert names == [["SummationDensity"], ["TaitEOS", "TaitEOS"],
                     ["ContinuityEquation", "MomentumEquation", "MomentumEquationDeltaSPH",
                      "XSPHCorrection"]]


def test_several_fluids_and_solids_and_no_solids():
    s = make_scheme(fluids=["water", "oil"], solids=["wall", "lid"])
    groups = s.get_equations()
    assert describe(groups)[0][1] == [("TaitEOS", "water", None), ("TaitEOS", "oil", None),
                                      ("TaitEOS", "wall", None), ("TaitEOS", "lid", None)]
    everything = ["water", "oil", "wall", "lid"]
    assert describe(groups)[1][1] == [
        ("ContinuityEquation", "wall", ["water", "oil"]),
        ("ContinuityEquation", "lid", ["water", "oil"]),
        ("ContinuityEquation", "water", everything),
        ("MomentumEquation", "water", everything),
        ("XSPHCorrection", "water", ["water"]),
        ("ContinuityEquation", "oil", everything),
        ("MomentumEquation", "oil", everything),
        ("XSPHCorrection", "oil", ["oil"]),
    ]
    alone = make_scheme(solids=[]).get_equations()
    assert describe(alone) == [
        (False, [("TaitEOS", "fluid", None)]),
        (True, [("ContinuityEquation", "fluid", ["fluid"]),
                ("MomentumEquation", "fluid", ["fluid"]),
                ("XSPHCorrection", "fluid", ["fluid"])]),
    ]


def test_configure_changes_the_equations():
    s = make_scheme()
    s.configure(alpha=0.5, hg_correction=True)
    groups = s.get_equations()
    assert isinstance(groups[0].equations[1], TaitEOSHGCorrection)
    assert groups[1].equations[2].alpha == 0.5


# -- properties ----------------------------------------------------------------------


def test_setup_properties_cleans_and_sets_outputs():
    fluid, boundary = tank_arrays()
    fluid.add_property("junk")
    s = make_scheme()
    s.setup_properties([fluid, boundary])
    wanted = set(get_particle_array_wcsph(name="x").properties)
    assert set(fluid.properties) == wanted
    assert set(boundary.properties) == wanted
    assert fluid.output_property_arrays == ["x", "y", "z", "u", "v", "w", "rho", "m", "h",
                                            "pid", "gid", "tag", "p"]
    # Data survives.
    assert np.all(fluid.rho == RHO0) and np.all(fluid.h == HDX * DX)


def test_setup_properties_without_clean_keeps_extras_and_delta_sph_adds_gradrho_m_mat():
    fluid, boundary = tank_arrays()
    fluid.add_property("junk")
    make_scheme(delta_sph=True).setup_properties([fluid, boundary], clean=False)
    assert "junk" in fluid.properties
    assert fluid.stride["gradrho"] == 3 and boundary.stride["gradrho"] == 3
    assert fluid.stride["m_mat"] == 9


def test_property_with_wrong_stride_is_an_error():
    fluid, boundary = tank_arrays()
    fluid.add_property("gradrho")
    with pytest.raises(ValueError, match="'fluid'.*'gradrho'.*stride 1.*stride 3"):
        make_scheme(delta_sph=True).setup_properties([fluid, boundary])


def run_scheme(scheme, particles, tmp_path, **solver_kw):
    """Give ``particles`` the scheme's properties, then run its solver
    (``solver_kw`` to ``configure_solver``) without output; the solver."""
    scheme.setup_properties(particles)
    scheme.configure_solver(**solver_kw)
    solver = scheme.get_solver()
    solver.set_output_directory(str(tmp_path))
    solver.set_disable_output(True)
    solver.show_progress = False
    solver.setup(particles, scheme.get_equations())
    solver.solve()
    return solver


@pytest.mark.parametrize("options", [
    dict(hg_correction=True, update_h=True),
    dict(delta_sph=True),
    dict(summation_density=True, tensile_correction=True),
    dict(wall="adami", nu=1e-3),
])
def test_solver_setup_succeeds_after_setup_properties(options, tmp_path):
    """The properties setup_properties gives are all the equations and the
    steppers need: Solver.setup compiles without add_properties, and a step
    runs."""
    particles = tank_arrays()
    s = make_scheme(**options)
    # (the adami case compiles the equations of the still tank below)
    kernel = QuinticSpline(dim=2) if options.get("wall") == "adami" else WendlandQuintic(dim=2)
    solver = run_scheme(s, particles, tmp_path, kernel=kernel, tf=1.0, max_steps=2)
    assert solver.iteration == 2
    fluid, boundary = particles
    assert np.all(np.isfinite(fluid.v)) and fluid.v.min() < 0  # falling
    assert np.max(np.abs(fluid.p)) > 0
    if options.get("wall") == "adami":
        # the bed's top layer takes its pressure from the water above it (with
        # the hydrostatic term): positive under the column; none is negative
        under = np.isclose(boundary.y, -0.5 * DX) & (boundary.x > 0.2) & (boundary.x < 0.8)
        assert boundary.p[under].min() > 0 and boundary.p.min() >= 0
        assert "WCSPHBoundaryStep" not in repr(solver.integrator.steppers)


def still_tank(c0=C0, dx=DX, width=2.0, depth=1.0, layers=3, above=2):
    """Water ``depth`` deep filling a tank ``width`` wide, at rest in its
    Tait hydrostatic state (sound speed ``c0``, volumes m / rho = dx^2), on
    ``layers`` wall rows, the side walls ``above`` rows above the water."""
    B = RHO0 * c0 ** 2 / 7.0
    nx, ny = round(width / dx), round(depth / dx)
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    xf, yf = (i.ravel() + 0.5) * dx, (j.ravel() + 0.5) * dx
    rho = RHO0 * (1.0 + RHO0 * -G * (depth - yf) / B) ** (1.0 / 7.0)
    # (the walls' volumes m / rho too: dx^2 at the density they take from the
    # hydrostatic pressure)
    fluid = get_particle_array(name="fluid", x=xf, y=yf, h=HDX * dx, m=rho * dx * dx,
                               rho=rho)
    ii, jj = np.meshgrid(np.arange(-layers, nx + layers), np.arange(-layers, ny + above),
                         indexing="ij")
    wall = ~((ii >= 0) & (ii < nx) & (jj >= 0))
    xb, yb = (ii[wall] + 0.5) * dx, (jj[wall] + 0.5) * dx
    rhob = RHO0 * (1.0 + RHO0 * -G * np.clip(depth - yb, 0.0, None) / B) ** (1.0 / 7.0)
    boundary = get_particle_array(name="boundary", x=xb, y=yb, h=HDX * dx,
                                  m=rhob * dx * dx, rho=rhob)
    return [fluid, boundary]


def test_adami_still_tank_keeps_its_wall_pressure(tmp_path):
    """A still tank 1 m deep under ``WCSPHScheme(wall='adami')``, whose
    density diffusion has the walls among its sources, keeps the bed's wall
    pressure at rho0 g (H - y) and every particle inside. Measured at
    t = 1 s (dx = 0.1, quintic spline): mean error of the bed's top row
    +0.76 % of rho0 g H; -4.2 % with ``wall_diffusion=False`` (-7.3 % at
    t = 2 s: the fluid-only sum pulls the bed particles' density down).
    The equations and arrays of the adami case above: no new compile."""
    c0 = 10.0 * np.sqrt(-G * 1.0)
    particles = still_tank(c0, width=1.0)
    s = make_scheme(wall="adami", nu=1e-3, c0=c0, alpha=0.25)
    solver = run_scheme(s, particles, tmp_path, kernel=QuinticSpline(dim=2), tf=1.0,
                        adaptive_timestep=True, cfl=0.3)
    fluid, boundary = particles
    assert solver.t == pytest.approx(1.0)
    bed = np.isclose(boundary.y, -0.5 * DX) & (boundary.x > 0) & (boundary.x < 1.0)
    error = (boundary.p[bed] - RHO0 * -G * (1.0 + 0.5 * DX)) / (RHO0 * -G * 1.0)
    assert bed.sum() == 10
    assert abs(error.mean()) < 0.015 and np.sqrt(np.mean(error ** 2)) < 0.015
    assert ((fluid.x > 0) & (fluid.x < 1.0) & (fluid.y > 0)).all()
    assert np.hypot(fluid.u, fluid.v).max() < 0.01 * c0


def test_adami_walls_push_a_particle_that_got_inside_back_out(tmp_path):
    """Fluid particles one spacing inside a wall (past the left wall at
    mid-depth and below the bed, each in a hollow of the wall lattice,
    between its first and second layers) of the still tank above: the
    walls' pressure term alone does not push them back (without
    ``SolidWallRepulsion`` they sink deeper, to 1.9 and 2.4 spacings past
    the face by t = 0.3 s: the fluid behind them pushes, the wall around
    them is symmetric); the safety net returns them to the tank, and the
    other particles are not disturbed. The equations of the still tank
    above: no new compile."""
    c0 = 10.0 * np.sqrt(-G * 1.0)
    fluid, boundary = still_tank(c0, width=1.0)
    xs, ys = np.array([-DX, 0.5]), np.array([0.5, -DX])
    order = np.argsort(fluid.y)
    rho = np.interp(ys, fluid.y[order], fluid.rho[order])
    fluid.append_parray(get_particle_array(name="fluid", x=xs, y=ys, h=fluid.h[0],
                                           m=rho * DX * DX, rho=rho))
    s = make_scheme(wall="adami", nu=1e-3, c0=c0, alpha=0.25)
    run_scheme(s, [fluid, boundary], tmp_path, kernel=QuinticSpline(dim=2), tf=0.3,
               adaptive_timestep=True, cfl=0.3)
    x, y = fluid.x, fluid.y
    assert ((x > 0) & (x < 1.0) & (y > 0)).all()
    assert x[-2] > 0.5 * DX and y[-1] > 0.5 * DX
    assert np.hypot(fluid.u, fluid.v).max() < 0.01 * c0


def test_the_safety_net_holds_a_fast_particle_at_a_corner(tmp_path):
    """The fluid particle in the still tank's bottom corner, shot into the
    corner along the diagonal at 0.3 c0 (three times the fastest flow a
    weakly compressible scene is made for): with ``SolidWallRepulsion`` it
    gets at most a quarter spacing past the faces and is back in the tank
    by t = 0.05 s; without it, it got 0.31 spacings in and was still in
    the wall. (It gives way between 0.3 and 0.6 c0: the net's barrier, the
    potential k c0^2 (1 - phi0)^2 / 2, is finite.) The equations of the
    still tank above: no new compile."""
    c0 = 10.0 * np.sqrt(-G * 1.0)
    fluid, boundary = still_tank(c0, width=1.0)
    i = int(np.argmin(fluid.x + fluid.y))
    fluid.u[i] = fluid.v[i] = -0.3 * c0 / np.sqrt(2.0)
    s = make_scheme(wall="adami", nu=1e-3, c0=c0, alpha=0.25)
    s.setup_properties([fluid, boundary])
    s.configure_solver(kernel=QuinticSpline(dim=2), tf=0.05, adaptive_timestep=True, cfl=0.3)
    solver = s.get_solver()
    solver.set_output_directory(str(tmp_path))
    solver.set_disable_output(True)
    solver.show_progress = False
    solver.setup([fluid, boundary], s.get_equations())
    deepest = []
    solver.add_post_step_callback(lambda _: deepest.append(min(fluid.x.min(), fluid.y.min())))
    solver.solve()
    assert min(deepest) > -0.25 * DX
    assert ((fluid.x > 0) & (fluid.x < 1.0) & (fluid.y > 0)).all()


def test_sph_evaluator_runs_the_scheme_equations():
    particles = tank_arrays()
    s = make_scheme(hg_correction=True, update_h=True)
    s.setup_properties(particles)
    ev = SPHEvaluator(particles, s.get_equations(), dim=2, kernel=WendlandQuintic(dim=2))
    ev.evaluate()
    fluid = particles[0]
    assert np.all(fluid.dt_cfl >= C0)
    np.testing.assert_allclose(fluid.h, HDX * np.sqrt(fluid.m / fluid.rho))
    assert np.all(fluid.ax == fluid.u)  # XSPH of a fluid at rest


def test_check_particles_adds_missing_properties_and_rejects_unknown_arrays():
    fluid, boundary = tank_arrays()
    fluid.add_property("junk")
    fluid.set_output_arrays(["x", "junk"])
    s = make_scheme()
    s.check_particles([fluid, boundary])
    assert set(get_particle_array_wcsph(name="x").properties) <= set(fluid.properties)
    assert "junk" in fluid.properties and fluid.output_property_arrays == ["x", "junk"]
    with pytest.raises(ValueError, match="solid array 'boundary' is not among the "
                                         r"particle arrays \['fluid'\]"):
        s.check_particles([fluid])
    with pytest.raises(ValueError, match="fluid array 'water'"):
        make_scheme(fluids=["water"]).check_particles([fluid, boundary])


# -- solver ---------------------------------------------------------------------------


def test_configure_solver_defaults():
    s = make_scheme()
    assert s.get_solver() is None
    s.configure_solver(tf=0.5)
    solver = s.get_solver()
    assert isinstance(solver, Solver)
    assert isinstance(solver.kernel, CubicSpline) and solver.kernel.dim == 2
    assert solver.dt == pytest.approx(0.5 * HDX * DX / C0)
    assert solver.tf == 0.5
    integ = solver.integrator
    assert isinstance(integ, PECIntegrator)
    assert isinstance(integ.steppers["fluid"], WCSPHStep)
    assert isinstance(integ.steppers["boundary"], WCSPHBoundaryStep)


def test_configure_solver_options():
    s = make_scheme()
    extra = EulerStep()
    s.configure_solver(kernel=WendlandQuintic(dim=2), integrator_cls=EPECIntegrator,
                       extra_steppers={"tracer": extra}, dt=1e-4, adaptive_timestep=True,
                       cfl=0.2, output_at_times=[0.1], n_damp=50)
    solver = s.get_solver()
    assert isinstance(solver.kernel, WendlandQuintic)
    assert isinstance(solver.integrator, EPECIntegrator)
    assert solver.integrator.steppers["tracer"] is extra
    assert (solver.dt, solver.adaptive_timestep, solver.cfl) == (1e-4, True, 0.2)
    assert solver.output_at_times == [0.1]
    assert s.get_timestep(cfl=0.25) == pytest.approx(0.25 * HDX * DX / C0)


def test_configure_solver_with_tvd_rk3_gives_its_steppers():
    """PySPH's WCSPHScheme steps with TVDRK3Integrator; psph refused it
    (no default steppers)."""
    s = make_scheme()
    s.configure_solver(integrator_cls=TVDRK3Integrator)
    integ = s.get_solver().integrator
    assert isinstance(integ, TVDRK3Integrator)
    assert isinstance(integ.steppers["fluid"], WCSPHTVDRK3Step)
    assert isinstance(integ.steppers["boundary"], WCSPHTVDRK3BoundaryStep)


def test_configure_solver_errors():
    s = make_scheme()
    with pytest.raises(ValueError, match="EulerIntegrator.*extra_steppers.*'fluid'"):
        s.configure_solver(integrator_cls=EulerIntegrator)
    # With steppers for every array any integrator goes.
    s.configure_solver(integrator_cls=EulerIntegrator,
                       extra_steppers={"fluid": EulerStep(), "boundary": EulerStep()})
    assert isinstance(s.get_solver().integrator, EulerIntegrator)
    with pytest.raises(TypeError, match="integrator_cls"):
        s.configure_solver(integrator_cls=PECIntegrator())
    no_h0 = make_scheme(h0=None)
    with pytest.raises(ValueError, match="h0 is not set"):
        no_h0.configure_solver()
    no_h0.configure_solver(dt=1e-3)  # an explicit dt needs no h0
    assert no_h0.get_solver().dt == 1e-3


# -- bad input --------------------------------------------------------------------------


@pytest.mark.parametrize("kw, match", [
    (dict(c0=-1.0), "c0 must be positive"),
    (dict(rho0=0.0), "rho0 must be positive"),
    (dict(gamma=0.0), "gamma must be positive"),
    (dict(h0=-0.1), "h0 must be positive"),
    (dict(hdx=0.0), "hdx must be positive"),
    (dict(alpha=-0.1), "alpha must not be negative"),
    (dict(delta=-1.0), "delta must not be negative"),
    (dict(dim=4), "dim must be 1, 2 or 3"),
    (dict(fluids=[]), "no fluid arrays"),
    (dict(solids=["fluid"]), "'fluid' is both a fluid and a solid"),
    (dict(c0=float("nan")), "c0 is NaN"),
    (dict(wall="ghost"), r"wall must be one of \('dynamic', 'adami'\), got 'ghost'"),
    (dict(wall="adami", delta_sph=True), "delta_sph is not available with wall='adami'"),
])
def test_bad_parameters(kw, match):
    with pytest.raises(ValueError, match=match):
        make_scheme(**kw)


def test_bad_types_and_configure_errors():
    with pytest.raises(TypeError, match="fluids must be particle array names"):
        make_scheme(fluids=[1])
    with pytest.raises(TypeError, match="c0 must be a number"):
        make_scheme(c0="fast")
    s = make_scheme()
    with pytest.raises(RuntimeError, match="Parameter speed not defined for WCSPHScheme"):
        s.configure(speed=1.0)
    with pytest.raises(ValueError, match="c0 must be positive"):
        s.configure(c0=-5.0)
    with pytest.raises(ValueError, match="nu must not be negative"):
        make_scheme(nu=-1e-6)
    with pytest.raises(ValueError, match="hdx is not set.*update_h"):
        make_scheme(hdx=None, update_h=True).get_equations()


def test_a_string_is_one_array_name():
    s = make_scheme(fluids="fluid", solids="boundary")
    assert (s.fluids, s.solids) == (["fluid"], ["boundary"])


# -- command-line options ------------------------------------------------------------


def parse(scheme, argv):
    parser = argparse.ArgumentParser()
    scheme.add_user_options(parser.add_argument_group("scheme", conflict_handler="resolve"))
    options = parser.parse_args(argv)
    scheme.consume_user_options(options)
    return options


def test_options_default_to_the_constructor_values():
    s = make_scheme(alpha=0.2, hg_correction=True, delta=0.05)
    options = parse(s, [])
    assert options.alpha is None and options.hg_correction is None
    assert (s.alpha, s.beta, s.gamma, s.delta) == (0.2, 0.0, 7.0, 0.05)
    assert (s.hg_correction, s.update_h, s.delta_sph) == (True, False, False)


def test_adami_walls_groups_and_their_density_diffusion():
    """``wall='adami'``: ghost velocities instead of the walls' equation of
    state, the extrapolated wall pressure, the clamp, and the density
    diffusion with the walls among its sources (``wall_diffusion=False``
    leaves them out, ``delta=0`` drops it); examples/dam_break.py's Adami
    walls are these equations."""
    from example_helpers import load_example

    from psph.lang import numeric_parameters

    groups = make_scheme(wall="adami").get_equations()
    assert describe(groups) == [
        (False, [("TaitEOS", "fluid", None)]),
        (True, [("SetWallVelocity", "boundary", ["fluid"])]),
        (True, [("SolidWallPressureBC", "boundary", ["fluid"])]),
        (True, [("ClampWallPressure", "boundary", None)]),
        (True, [("ContinuityEquation", "fluid", ["fluid", "boundary"]),
                ("DensityDiffusion", "fluid", ["fluid", "boundary"]),
                ("MomentumEquation", "fluid", ["fluid"]),
                ("MomentumEquation", "fluid", ["boundary"]),
                ("SolidWallArtificialViscosity", "fluid", ["boundary"]),
                ("SolidWallRepulsion", "fluid", ["boundary"]),
                ("XSPHCorrection", "fluid", ["fluid"])]),
    ]
    bc, diffusion = groups[2].equations[0], groups[4].equations[1]
    assert groups[4].equations[5].c0 == C0
    assert "SolidWallRepulsion" not in str(describe(make_scheme(
        wall="adami", wall_repulsion=False).get_equations()))
    assert (bc.rho0, bc.p0, bc.b, bc.gy) == (RHO0, RHO0 * C0 ** 2 / 7.0, 7.0, G)
    assert (diffusion.delta, diffusion.c0) == (0.1, C0)
    fluid_only = make_scheme(wall="adami", wall_diffusion=False, clamp_wall_pressure=False,
                             wall_slip="free").get_equations()
    assert describe(fluid_only)[1][1][0][0] == "SetFreeSlipWallVelocity"
    assert ("DensityDiffusion", "fluid", ["fluid"]) in describe(fluid_only)[3][1]
    assert "DensityDiffusion" not in str(describe(make_scheme(wall="adami", delta=0.0)
                                                  .get_equations()))
    assert {"name": "normal", "stride": 3} in make_scheme(
        wall="adami", wall_slip="free").scheme_properties("boundary")
    with pytest.raises(ValueError, match="wall_slip must be one of"):
        make_scheme(wall="adami", wall_slip="partial")

    db = load_example("dam_break")
    scene = db.DamBreak2D()
    scene.options = argparse.Namespace(dx=0.05, hdx=1.3, alpha=0.1, delta=0.1,
                                       wall="adami", slip="no", clamp=True,
                                       wall_diffusion=True)
    scene.consume_user_options()
    scheme = WCSPHScheme(["fluid"], ["boundary"], dim=2, rho0=db.RHO0, c0=scene.c0,
                         h0=None, hdx=None, gamma=db.GAMMA, gy=-db.G, wall="adami")

    def full(groups):
        return [(g.real, [(type(e).__name__, e.dest, e.sources, numeric_parameters(e))
                          for e in g.equations]) for g in groups]

    assert full(scene.create_equations()) == full(scheme.get_equations())
    # the Lobovsky scene's --shift: Fickian shifting after the scheme's rates
    shifted = db.adami_wcsph_equations(scene.c0, 0.1, 0.1, shift_hdx=1.3)
    assert type(shifted[-1].equations[-1]).__name__ == "FickianShiftVelocity"
    assert describe(shifted)[:-1] == describe(make_scheme(wall="adami",
                                                          clamp_wall_pressure=False,
                                                          wall_slip="free").get_equations())[:-1]
    # the walls' properties, and no stepper for them
    props = {p if isinstance(p, str) else p["name"]
             for p in scheme.scheme_properties("boundary")}
    assert {"wij", "ug", "vg", "wg", "uf", "vf", "wf"} <= props
    fluid_props = scheme.scheme_properties("fluid")
    assert "ug" not in {p if isinstance(p, str) else p["name"] for p in fluid_props}
    assert "wall_phi" in fluid_props and {"name": "wall_gradphi", "stride": 3} in fluid_props
    assert "wall_phi" not in make_scheme(wall="adami", wall_repulsion=False
                                         ).scheme_properties("fluid")
    assert describe(make_scheme(wall="adami", solids=[]).get_equations()) == \
        describe(make_scheme(solids=[]).get_equations())


def test_wall_option():
    s = make_scheme()
    assert s.wall == "dynamic"
    parse(s, ["--wall", "adami", "--wall-slip", "free"])
    assert (s.wall, s.wall_slip) == ("adami", "free")
    assert "SolidWallPressureBC" in str(describe(s.get_equations()))


def test_options_override():
    s = make_scheme(hg_correction=True)
    parse(s, ["--alpha", "0.3", "--beta", "0.1", "--gamma", "1", "--delta", "0.2",
              "--no-hg-correction", "--update-h", "--tensile-correction", "--delta-sph",
              "--summation-density"])
    assert (s.alpha, s.beta, s.gamma, s.delta) == (0.3, 0.1, 1.0, 0.2)
    assert (s.hg_correction, s.update_h, s.tensile_correction, s.delta_sph,
            s.summation_density) == (False, True, True, True, True)
    s2 = make_scheme()
    parse(s2, ["--no-update-h", "--hg-correction", "--no-delta-sph"])
    assert (s2.update_h, s2.hg_correction, s2.delta_sph) == (False, True, False)


def test_bad_option_value_is_an_error():
    with pytest.raises(ValueError, match="alpha must not be negative"):
        parse(make_scheme(), ["--alpha", "-1"])


# -- SchemeChooser ---------------------------------------------------------------------


def make_chooser():
    return SchemeChooser(default="plain", plain=make_scheme(),
                         summed=make_scheme(summation_density=True, alpha=0.4))


def test_chooser_default_and_switch():
    c = make_chooser()
    parse(c, [])
    assert c.scheme is c.schemes["plain"]
    assert not any(isinstance(e, SummationDensity) for e in c.get_equations()[0].equations)
    options = parse(c, ["--scheme", "summed", "--beta", "0.2"])
    assert options.scheme == "summed"
    assert c.scheme is c.schemes["summed"]
    assert isinstance(c.get_equations()[0].equations[0], SummationDensity)
    assert (c.scheme.alpha, c.scheme.beta) == (0.4, 0.2)
    c.configure(alpha=0.6)
    assert c.schemes["summed"].alpha == 0.6 and c.schemes["plain"].alpha == 0.1
    c.configure_solver(dt=1e-3)
    assert c.get_solver() is c.schemes["summed"].solver
    assert c.schemes["plain"].solver is None
    fluid, boundary = tank_arrays()
    c.setup_properties([fluid, boundary])
    assert "cs" in fluid.properties


def test_a_bad_value_of_a_schemes_option_is_an_option_error():
    """``--alpha -1`` is refused by the scheme's own check: an OptionError
    (the run says it as argparse says a bad option, status 2), for each
    scheme that takes its parameters from the command line; the same value
    given to the constructor stays a plain ValueError."""
    from psph.base.errors import OptionError
    from psph.sph.iisph import IISPHScheme
    from psph.sph.scheme import AdamiHuAdamsScheme, TVFScheme
    from psph.sph.wc.edac import EDACScheme

    both = dict(fluids=["fluid"], solids=["wall"], dim=2)
    cases = [
        (make_scheme(), ["--alpha", "-1"], "WCSPHScheme: alpha must not be negative"),
        (TVFScheme(**both, rho0=1.0, c0=10.0, nu=0.0, p0=1.0, pb=1.0, h0=0.1),
         ["--alpha", "-1"], "TVFScheme: alpha must not be negative"),
        (AdamiHuAdamsScheme(**both, rho0=1.0, c0=10.0, nu=0.0, h0=0.1, gamma=7.0),
         ["--alpha", "-1"], "AdamiHuAdamsScheme: alpha must not be negative"),
        (EDACScheme(**both, c0=10.0, nu=0.0, rho0=1.0), ["--alpha", "-1"],
         "EDACScheme: alpha must not be negative"),
        (IISPHScheme(**both, rho0=1.0, nu=0.0), ["--omega", "-1"],
         "IISPHScheme: omega must be positive"),
    ]
    for scheme, argv, message in cases:
        with pytest.raises(OptionError, match=message) as info:
            parse(scheme, argv)
        assert isinstance(info.value.__cause__, ValueError)
    with pytest.raises(ValueError, match="alpha must not be negative") as info:
        make_scheme(alpha=-1.0)
    assert not isinstance(info.value, OptionError)


def test_chooser_errors():
    with pytest.raises(ValueError, match="default scheme 'x' is not one of"):
        SchemeChooser(default="x", a=make_scheme())
    with pytest.raises(TypeError, match="scheme 'a' is not a Scheme"):
        SchemeChooser(default="a", a=object())
    with pytest.raises(ValueError, match="at least one scheme"):
        SchemeChooser(default="a")
    with pytest.raises(SystemExit):
        parse(make_chooser(), ["--scheme", "nope"])
    with pytest.raises(ValueError, match="unknown scheme 'nope'"):
        make_chooser().consume_user_options(argparse.Namespace(scheme="nope"))


def test_base_scheme_is_abstract():
    s = Scheme(["fluid"], [], dim=2)
    assert s.get_solver() is None and s.scheme_properties("fluid") == []
    for call in (s.get_equations, lambda: s.configure_solver(),
                 lambda: s.setup_properties([])):
        with pytest.raises(NotImplementedError):
            call()


# -- applications ----------------------------------------------------------------------

SOLVER_ARGS = dict(dt=0.125 * HDX * DX / C0, tf=1.0, adaptive_timestep=True, cfl=0.3,
                   pfreq=5)


class SchemeTank(Application):
    """The tank, PySPH style: equations, solver and options from the scheme."""

    def initialize(self):
        self.calls = ["initialize"]
        self.c0 = C0  # create_scheme runs after initialize

    def create_scheme(self):
        self.calls.append("create_scheme")
        return WCSPHScheme(["fluid"], ["boundary"], dim=2, rho0=RHO0, c0=self.c0,
                           h0=HDX * DX, hdx=HDX, gy=G, hg_correction=True, update_h=True)

    def add_user_options(self, group):
        self.calls.append("add_user_options")
        group.add_argument("--plain", action="store_true")

    def consume_user_options(self):
        self.calls.append("consume_user_options")
        # The scheme has already read its options.
        self.alpha_seen = self.scheme.alpha

    def configure_scheme(self):
        self.calls.append("configure_scheme")
        self.scheme.configure_solver(kernel=WendlandQuintic(dim=2),
                                     integrator_cls=PECIntegrator, **SOLVER_ARGS)

    def create_particles(self):
        particles = tank_arrays()
        self.scheme.setup_properties(particles)
        return particles


class HandTank(Application):
    """The same tank with the equations and solver written by hand."""

    def create_particles(self):
        return tank_arrays(get_particle_array_wcsph)

    def create_solver(self):
        integ = PECIntegrator(fluid=WCSPHStep(), boundary=WCSPHBoundaryStep())
        return Solver(dim=2, integrator=integ, kernel=WendlandQuintic(dim=2), **SOLVER_ARGS)

    def create_equations(self):
        eos = dict(rho0=RHO0, c0=C0, gamma=7.0)
        return [
            Group([TaitEOS("fluid", None, **eos), TaitEOSHGCorrection("boundary", None, **eos)],
                  real=False),
            Group([ContinuityEquation("boundary", ["fluid"]),
                   ContinuityEquation("fluid", ["fluid", "boundary"]),
                   MomentumEquation("fluid", ["fluid", "boundary"], c0=C0, alpha=0.1,
                                    beta=0.0, gy=G),
                   XSPHCorrection("fluid", ["fluid"])]),
            Group([UpdateSmoothingLengthFerrari("fluid", None, dim=2, hdx=HDX)], real=False),
        ]


def run_app(cls, tmp_path, *argv):
    app = cls(fname="tank")
    app.run(["-q", "-d", str(tmp_path), "--max-steps", "15", *argv])
    return app


def test_scheme_app_equals_hand_written_app_bitwise(tmp_path):
    a = run_app(SchemeTank, tmp_path / "scheme")
    b = run_app(HandTank, tmp_path / "hand")
    assert a.solver.iteration == b.solver.iteration == 15
    assert a.solver.t == b.solver.t
    for pa, pb in zip(a.particles, b.particles):
        assert pa.name == pb.name
        for prop in ("x", "y", "u", "v", "rho", "p", "h", "cs", "arho", "au", "av"):
            np.testing.assert_array_equal(pa.properties[prop], pb.properties[prop],
                                          err_msg=f"{pa.name}.{prop}")
    fluid = a.particles[0]
    assert fluid.v.min() < 0 and np.ptp(fluid.h) > 0  # it moved, h was updated


def test_application_call_order_and_scheme_options(tmp_path):
    app = run_app(SchemeTank, tmp_path, "--alpha", "0.05", "--no-update-h",
                  "--max-steps", "2")
    assert app.calls == ["initialize", "create_scheme", "add_user_options",
                         "consume_user_options", "configure_scheme"]
    assert app.alpha_seen == 0.05
    assert isinstance(app.scheme, WCSPHScheme)
    assert app.solver is app.scheme.get_solver()
    assert len(app.equations) == 2  # no UpdateSmoothingLengthFerrari group
    assert app.equations[1].equations[2].alpha == 0.05
    # Solver options of the command line still apply to the scheme's solver.
    assert app.solver.iteration == 2


def test_application_adds_properties_an_app_forgot(tmp_path):
    class Forgetful(SchemeTank):
        def create_particles(self):
            return tank_arrays()  # no setup_properties

    app = run_app(Forgetful, tmp_path, "--max-steps", "2")
    assert app.solver.iteration == 2
    assert "rho0" in app.particles[1].properties


def test_application_with_a_scheme_chooser(tmp_path):
    class Chooser(SchemeTank):
        def create_scheme(self):
            self.calls = ["create_scheme"]
            return SchemeChooser(
                default="wcsph", wcsph=WCSPHScheme(["fluid"], ["boundary"], dim=2,
                                                   rho0=RHO0, c0=C0, h0=HDX * DX,
                                                   hdx=HDX, gy=G),
                summed=WCSPHScheme(["fluid"], ["boundary"], dim=2, rho0=RHO0, c0=C0,
                                   h0=HDX * DX, hdx=HDX, gy=G, summation_density=True))

        def consume_user_options(self):
            pass

    app = run_app(Chooser, tmp_path, "--scheme", "summed", "--max-steps", "2")
    assert app.scheme.scheme is app.scheme.schemes["summed"]
    assert isinstance(app.equations[0].equations[0], SummationDensity)
    assert app.solver is app.scheme.schemes["summed"].solver
    assert app.solver.iteration == 2


def test_application_scheme_errors(tmp_path):
    class Unconfigured(SchemeTank):
        def configure_scheme(self):
            pass

    with pytest.raises(RuntimeError, match="configure_solver.*configure_scheme"):
        run_app(Unconfigured, tmp_path)

    class WrongName(SchemeTank):
        def create_scheme(self):
            return WCSPHScheme(["water"], ["boundary"], dim=2, rho0=RHO0, c0=C0,
                               h0=HDX * DX, hdx=HDX)

    with pytest.raises(ValueError, match="fluid array 'water' is not among"):
        run_app(WrongName, tmp_path)

    class NoScheme(Application):
        def create_particles(self):
            return tank_arrays()

    with pytest.raises(NotImplementedError, match="create_solver"):
        run_app(NoScheme, tmp_path)


def test_schemes_psph_does_not_have_take_pysphs_arguments_and_say_so_when_chosen():
    """GTVF, PCISPH, CRKSPH, SISPH and ISPH: constructed as PySPH's examples do
    (offered in a SchemeChooser), configured, and a clear error when set up."""
    from psph.sph.isph.isph import ISPHScheme
    from psph.sph.isph.sisph import SISPHScheme
    from psph.sph.wc.crksph import CRKSPHScheme
    from psph.sph.wc.gtvf import GTVFScheme
    from psph.sph.wc.pcisph import PCISPHScheme

    others = dict(
        gtvf=GTVFScheme(fluids=["fluid"], solids=["boundary"], dim=2, nu=0.0, rho0=RHO0,
                        gy=-9.81, h0=None, c0=C0, pref=None),
        pcisph=PCISPHScheme(fluids=["fluid"], dim=2, rho0=RHO0, nu=None),
        crksph=CRKSPHScheme(fluids=["fluid"], dim=2, nu=None, rho0=RHO0, h0=None, c0=C0,
                            p0=0.0),
        sisph=SISPHScheme(fluids=["fluid"], solids=["boundary"], dim=2, nu=None, rho0=RHO0,
                          c0=C0, alpha=0.05, gy=-9.81, pref=RHO0 * C0 ** 2, gtvf=True),
        isph=ISPHScheme(fluids=["fluid"], solids=[], dim=2, nu=None, rho0=RHO0, c0=C0,
                        alpha=0.0))
    chooser = SchemeChooser(default="wcsph", wcsph=WCSPHScheme(
        ["fluid"], ["boundary"], dim=2, rho0=RHO0, c0=C0, h0=HDX * DX, hdx=HDX, nu=None),
        **others)
    assert chooser.get_equations()  # the default still works (nu=None: no viscosity)
    modules = {"gtvf": "pysph.sph.wc.gtvf", "pcisph": "pysph.sph.wc.pcisph",
               "crksph": "pysph.sph.wc.crksph", "sisph": "pysph.sph.isph.sisph",
               "isph": "pysph.sph.isph.isph"}
    for name, scheme in others.items():
        scheme.configure(rho0=2.0 * RHO0)
        assert scheme.rho0 == 2.0 * RHO0 and scheme.fluids == ["fluid"]
        with pytest.raises(RuntimeError, match="Parameter wobble not defined"):
            scheme.configure(wobble=1.0)
        chooser.consume_user_options(argparse.Namespace(scheme=name))
        cls = type(scheme).__name__
        for call in (chooser.get_equations, chooser.configure_solver,
                     lambda: chooser.setup_properties([])):
            with pytest.raises(NotImplementedError,
                               match=rf"{cls} \({modules[name]} in PySPH\) is not in psph"):
                call()
