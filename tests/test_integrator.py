"""Integrators converge at their orders on a particle ODE with a known solution."""

import math

import numpy as np
import pytest
from equations_ode import Drain, PrescribedAcceleration, Spring, SpringDriftAlone

from psph.base.kernels import CubicSpline
from psph.base.nnps import LinkedListNNPS
from psph.base.utils import get_particle_array, get_particle_array_wcsph
from psph.sph.equation import Equation
from psph.sph.integrator import (
    EPECIntegrator,
    EulerIntegrator,
    Integrator,
    LeapFrogIntegrator,
    PECIntegrator,
    PEFRLIntegrator,
    TVDRK3Integrator,
)
from psph.sph.integrator_step import (
    PEFRL_CHI,
    PEFRL_LAMBDA,
    PEFRL_XI,
    EulerStep,
    IntegratorStep,
    LeapFrogStep,
    OneStageRigidBodyStep,
    PEFRLStep,
    TwoStageRigidBodyStep,
    VelocityVerletSymplecticWCSPHStep,
    VerletSymplecticWCSPHStep,
    WCSPHBoundaryStep,
    WCSPHClampedBoundaryStep,
    WCSPHStep,
    WCSPHTVDRK3BoundaryStep,
    WCSPHTVDRK3Step,
)
from psph.sph.scheme import WCSPHScheme
from psph.sph.wc.basic import TaitEOSHGCorrection

OMEGA = 2.0
T_END = 1.0


def make_particles():
    x = np.array([1.0, 0.5, -0.3])
    y = np.array([0.0, 0.2, 0.7])
    u = np.array([0.0, 1.0, -0.4])
    v = np.array([0.3, 0.0, 0.1])
    return get_particle_array_wcsph(name="fluid", x=x, y=y, u=u, v=v, h=0.1, m=1.0, rho=1.0)


def exact(pa0, t):
    w = OMEGA
    x = pa0["x"] * math.cos(w * t) + pa0["u"] / w * math.sin(w * t)
    y = pa0["y"] * math.cos(w * t) + pa0["v"] / w * math.sin(w * t)
    return x, y


def run(integrator_cls, stepper, dt):
    pa = make_particles()
    pa0 = {k: pa.get(k).copy() for k in ("x", "y", "u", "v")}
    kernel = CubicSpline(dim=2)
    nnps = LinkedListNNPS(2, [pa], radius_scale=kernel.radius_scale)
    integrator = integrator_cls(fluid=stepper)
    integrator.setup([pa], [Spring("fluid", omega=OMEGA)], kernel, 2, nnps)
    nsteps = round(T_END / dt)
    t = 0.0
    if getattr(integrator, "needs_initial_acceleration", False):
        integrator.initial_acceleration(t, dt)
    for _ in range(nsteps):
        integrator.step(t, dt)
        t += dt
    xe, ye = exact(pa0, t)
    return max(np.abs(pa.x - xe).max(), np.abs(pa.y - ye).max())


@pytest.mark.parametrize("integrator_cls, stepper_cls, order", [
    (EulerIntegrator, EulerStep, 1),
    (PECIntegrator, WCSPHStep, 2),
    (EPECIntegrator, WCSPHStep, 2),
    (TVDRK3Integrator, WCSPHTVDRK3Step, 3),
])
def test_convergence_order(integrator_cls, stepper_cls, order):
    dts = [0.02, 0.01, 0.005]
    errors = [run(integrator_cls, stepper_cls(), dt) for dt in dts]
    rates = [math.log2(errors[i] / errors[i + 1]) for i in range(len(errors) - 1)]
    assert errors[-1] < errors[0]
    for r in rates:
        assert abs(r - order) < 0.25, (errors, rates)


class _TimeSquaredRates(Equation):
    """du/dt = 3 t^2 and drho/dt = 3 t^2: u(t) = rho(t) - rho(0) = t^3."""

    def loop(self, d_idx, d_au, d_av, d_ax, d_ay, d_arho, t):
        d_au[d_idx] = 3.0 * t * t
        d_av[d_idx] = 0.0
        d_ax[d_idx] = 0.0
        d_ay[d_idx] = 0.0
        d_arho[d_idx] = 3.0 * t * t


def test_tvd_rk3_evaluates_at_its_stages_times():
    """TVD-RK3's stages stand at t, t + dt and t + dt/2 (weights 1/6, 1/6,
    2/3: Simpson's rule), which integrates 3 t^2 exactly; at PySPH's stated
    times (t + dt/3, t + 2 dt/3) it would not. The post-stage callbacks are
    told the same times. The boundary step integrates the density alike."""
    fluid = make_particles()
    wall = get_particle_array_wcsph(name="wall", x=[3.0], y=[3.0], h=0.1, m=1.0, rho=1.0)
    kernel = CubicSpline(dim=2)
    nnps = LinkedListNNPS(2, [fluid, wall], radius_scale=kernel.radius_scale)
    integrator = TVDRK3Integrator(fluid=WCSPHTVDRK3Step(), wall=WCSPHTVDRK3BoundaryStep())
    integrator.setup([fluid, wall], [_TimeSquaredRates("fluid"), _TimeSquaredRates("wall")],
                     kernel, 2, nnps)
    seen = []
    integrator.set_post_stage_callback(lambda t, dt, stage: seen.append((stage, t)))
    u0 = fluid.u.copy()
    t, dt = 0.0, 0.25
    for _ in range(4):
        integrator.step(t, dt)
        t += dt
    np.testing.assert_allclose(fluid.u - u0, 1.0, rtol=0, atol=1e-14)
    np.testing.assert_allclose(fluid.rho, 2.0, rtol=0, atol=1e-14)
    assert wall.rho[0] == pytest.approx(2.0, abs=1e-14)
    assert seen[:3] == [(1, 0.25), (2, 0.125), (3, 0.25)]
    assert integrator.stage_names() == ["initialize", "stage1", "stage2", "stage3"]


def test_base_integrator_steps_as_pec():
    """PySPH scripts run Integrator(...) itself: its step is the PEC one."""
    assert run(Integrator, WCSPHStep(), 0.01) == run(PECIntegrator, WCSPHStep(), 0.01)


def test_stage_names_and_repr():
    integ = PECIntegrator(fluid=WCSPHStep())
    assert integ.stage_names() == ["initialize", "stage1", "stage2"]
    assert "WCSPHStep" in repr(integ)


def test_adaptive_time_step_formula():
    pa = make_particles()
    pa.h[:] = [0.1, 0.2, 0.05]
    pa.dt_cfl[:] = [10.0, 20.0, 5.0]
    pa.dt_force[:] = [4.0, 16.0, 1.0]
    integ = PECIntegrator(fluid=WCSPHStep())
    integ.particles = [pa]
    dt = integ.compute_time_step(1.0, 0.3)
    hmin = 0.05
    expected = 0.3 * min(hmin / 20.0, math.sqrt(hmin / math.sqrt(16.0)))
    assert dt == pytest.approx(expected, rel=1e-14)
    pa.remove_property("dt_cfl")
    pa.remove_property("dt_force")
    assert integ.compute_time_step(1.0, 0.3) is None


def test_prescribed_motion_steps():
    """PySPH's steps of boundaries with a prescribed motion, in a PEC run
    beside a fluid: with a constant acceleration both move exactly
    (x = x0 + u0 t + a t^2 / 2, u = u0 + a t); the two-stage step is at its
    exact half-step position when the accelerations are evaluated, the
    one-stage step still at the start of the step."""
    acc = (0.7, -1.3, 0.4)
    props = ["x0", "y0", "z0", "u0", "v0", "w0", "xseen"]
    x0, y0, z0 = np.array([0.0, 0.2]), np.array([1.0, 1.1]), np.array([0.3, -0.2])
    u0, v0, w0 = np.array([0.5, -0.1]), np.array([0.25, 0.0]), np.array([0.0, 0.3])
    boundaries = [get_particle_array(name=name, x=x0, y=y0, z=z0, u=u0, v=v0, w=w0, h=0.1,
                                     m=1.0, rho=1.0, additional_props=props)
                  for name in ("paddle", "tank")]
    pa = make_particles()
    particles = [pa, *boundaries]
    kernel = CubicSpline(dim=2)
    nnps = LinkedListNNPS(2, particles, radius_scale=kernel.radius_scale)
    integrator = PECIntegrator(fluid=WCSPHStep(), paddle=TwoStageRigidBodyStep(),
                               tank=OneStageRigidBodyStep())
    eqs = [Spring("fluid", omega=OMEGA)] + [
        PrescribedAcceleration(name, ax=acc[0], ay=acc[1], az=acc[2])
        for name in ("paddle", "tank")]
    integrator.setup(particles, eqs, kernel, 2, nnps)
    dt, nsteps = 0.05, 8
    integrator.initial_acceleration(0.0, dt)
    t = 0.0
    for _ in range(nsteps):
        start = {b.name: b.x.copy() for b in boundaries}
        u_start = boundaries[0].u.copy()
        integrator.step(t, dt)
        t += dt
        half = start["paddle"] + 0.5 * dt * u_start + acc[0] * dt * dt / 8
        np.testing.assert_allclose(boundaries[0].xseen, half, rtol=0, atol=1e-14)
        np.testing.assert_array_equal(boundaries[1].xseen, start["tank"])
    for b in boundaries:
        for c, v, p0, v_0, a in (("x", "u", x0, u0, acc[0]), ("y", "v", y0, v0, acc[1]),
                                 ("z", "w", z0, w0, acc[2])):
            np.testing.assert_allclose(b.get(c), p0 + v_0 * t + 0.5 * a * t * t, rtol=0,
                                       atol=1e-13, err_msg=f"{b.name}.{c}")
            np.testing.assert_allclose(b.get(v), v_0 + a * t, rtol=0, atol=1e-13,
                                       err_msg=f"{b.name}.{v}")
    assert integrator.stage_names() == ["initialize", "stage1", "stage2"]


@pytest.mark.parametrize("stepper, final", [
    (WCSPHBoundaryStep(), 1000.0 - 4 * 0.01 * 500.0),  # the Hughes-Graham EOS alone
    (WCSPHClampedBoundaryStep(1000.0), 1000.0),
])
def test_a_clamped_wall_density_never_falls_below_the_reference(stepper, final):
    """Water moving off a dynamic wall lowers the wall's density. The
    Hughes-Graham EOS resets only the density the evaluation sees, so the
    plain boundary step lets the deficit accumulate; the clamped one does not."""
    wall = get_particle_array_wcsph(name="boundary", x=[0.0], y=[0.0], h=0.1, m=1.0,
                                    rho=1000.0)
    kernel = CubicSpline(dim=2)
    nnps = LinkedListNNPS(2, [wall], radius_scale=kernel.radius_scale)
    integrator = PECIntegrator(boundary=stepper)
    eos = TaitEOSHGCorrection("boundary", None, rho0=1000.0, c0=10.0, gamma=7.0)
    integrator.setup([wall], [eos, Drain("boundary", rate=500.0)], kernel, 2, nnps)
    t = 0.0
    integrator.initial_acceleration(t, 0.01)
    for _ in range(4):
        integrator.step(t, 0.01)
        t += 0.01
    assert wall.rho[0] == pytest.approx(final)
    assert wall.p[0] == pytest.approx(0.0)  # the EOS never lets a wall pull
    with pytest.raises(ValueError, match="rho_ref"):
        WCSPHClampedBoundaryStep(0.0)


def test_a_stepper_class_for_an_instance_is_named():
    """``PECIntegrator(fluid=WCSPHStep)`` failed later with "parameters()
    missing 1 required positional argument: 'self'"."""
    with pytest.raises(TypeError, match=r"PECIntegrator: the stepper of array 'fluid' is the "
                                        r"class WCSPHStep; pass an instance, "
                                        r"fluid=WCSPHStep\(\)"):
        PECIntegrator(fluid=WCSPHStep)


# -- the symplectic integrators: leap-frog, PEFRL and the Verlet steps ----------------

def _spring_run(integrator, equation, dt, nsteps, energy=False):
    """Step the three springs of :func:`make_particles` (with ``e``, ``ae``)
    ``nsteps`` times; return the particles and, with ``energy``, each step's
    largest relative change of a particle's energy from its start."""
    pa = make_particles()
    for prop in ("e", "ae"):
        pa.add_property(prop)
    kernel = CubicSpline(dim=2)
    nnps = LinkedListNNPS(2, [pa], radius_scale=kernel.radius_scale)
    integrator.setup([pa], [equation], kernel, 2, nnps)

    def energies():
        return 0.5 * (pa.u ** 2 + pa.v ** 2) + 0.5 * OMEGA ** 2 * (pa.x ** 2 + pa.y ** 2)

    e0 = energies()
    t = 0.0
    # (the solver always evaluates once before the first step)
    integrator.initial_acceleration(t, dt)
    drift = []
    for _ in range(nsteps):
        integrator.step(t, dt)
        t += dt
        if energy:
            drift.append(float(np.max(np.abs(energies() - e0) / e0)))
    return pa, t, np.array(drift)


SYMPLECTIC = [
    # (integrator, stepper, equation, order, time steps)
    (LeapFrogIntegrator, LeapFrogStep, SpringDriftAlone, 2, (0.02, 0.01, 0.005)),
    (PEFRLIntegrator, PEFRLStep, SpringDriftAlone, 4, (0.1, 0.05, 0.025)),
    (PECIntegrator, VerletSymplecticWCSPHStep, Spring, 2, (0.02, 0.01, 0.005)),
    (PECIntegrator, VelocityVerletSymplecticWCSPHStep, Spring, 2, (0.02, 0.01, 0.005)),
]


def _spring_error(integrator_cls, stepper_cls, equation_cls, dt, **kw):
    pa0 = {k: make_particles().get(k).copy() for k in ("x", "y", "u", "v")}
    pa, t, _ = _spring_run(integrator_cls(fluid=stepper_cls()),
                           equation_cls("fluid", omega=OMEGA, **kw), dt, round(T_END / dt))
    xe, ye = exact(pa0, t)
    return max(np.abs(pa.x - xe).max(), np.abs(pa.y - ye).max())


@pytest.mark.parametrize("integrator_cls, stepper_cls, equation_cls, order, dts", SYMPLECTIC)
def test_symplectic_convergence_order(integrator_cls, stepper_cls, equation_cls, order, dts):
    """The measured rate of the position error on the springs, halving dt
    twice, is the scheme's order (PySPH 1.0b2's Verlet stages are first
    order here: docs/porting.md)."""
    errors = [_spring_error(integrator_cls, stepper_cls, equation_cls, dt) for dt in dts]
    rates = [math.log2(errors[i] / errors[i + 1]) for i in range(len(errors) - 1)]
    for r in rates:
        assert abs(r - order) < 0.25, (errors, rates)


def _energy_bounded(drift, dt):
    """A symplectic scheme's energy error oscillates within a band set by
    (omega dt)^2 (leap-frog's reaches (omega dt)^2 / 4) and does not grow:
    the second half of a long run stays within the first half's band."""
    half = len(drift) // 2
    return drift.max() < 0.5 * (OMEGA * dt) ** 2 and drift[half:].max() <= 1.05 * drift[:half].max()


@pytest.mark.parametrize("integrator_cls, stepper_cls, equation_cls, order, dts", SYMPLECTIC)
def test_symplectic_energy_stays_bounded_over_long_runs(integrator_cls, stepper_cls,
                                                         equation_cls, order, dts):
    """64 periods at omega dt = 0.1: the energy error of each spring stays
    in its band; the predictor-corrector's (not symplectic) grows by 10 %,
    which the same check refuses."""
    dt = 0.05
    _, _, drift = _spring_run(integrator_cls(fluid=stepper_cls()),
                              equation_cls("fluid", omega=OMEGA), dt, 4000, energy=True)
    assert _energy_bounded(drift, dt), (drift.max(), drift[:2000].max(), drift[2000:].max())
    _, _, pec = _spring_run(PECIntegrator(fluid=WCSPHStep()), Spring("fluid", omega=OMEGA),
                            dt, 4000, energy=True)
    assert not _energy_bounded(pec, dt) and pec[-1] > 0.05


@pytest.mark.parametrize("integrator_cls, stepper_cls", [(LeapFrogIntegrator, LeapFrogStep),
                                                         (PEFRLIntegrator, PEFRLStep)])
def test_leapfrog_kicks_take_start_of_step_velocities_first_order(integrator_cls,
                                                                  stepper_cls):
    """A force that depends on the velocity (a damped spring) is evaluated
    with the start-of-step velocity by the kick-drift splittings: first order
    (the steppers' docstrings say so)."""
    ref = _spring_error(PEFRLIntegrator, PEFRLStep, SpringDriftAlone, 0.01, gamma=0.0)
    assert ref < 1e-8  # (undamped, the springs' exact motion is known)
    finals = []
    for dt in (0.02, 0.01, 0.005, 0.0025):
        pa, _, _ = _spring_run(integrator_cls(fluid=stepper_cls()),
                               SpringDriftAlone("fluid", omega=OMEGA, gamma=0.5), dt,
                               round(T_END / dt))
        finals.append(np.concatenate([pa.x, pa.y]))
    # differences of successive runs halve with dt at first order
    diffs = [np.abs(finals[i] - finals[i + 1]).max() for i in range(3)]
    rates = [math.log2(diffs[i] / diffs[i + 1]) for i in range(2)]
    for r in rates:
        assert abs(r - 1.0) < 0.2, (diffs, rates)


class _CubicInTime(Equation):
    """du/dt = drho/dt = de/dt = 3 t^2 and no drift correction."""

    def loop(self, d_idx, d_au, d_av, d_ax, d_ay, d_arho, d_ae, t):
        d_au[d_idx] = 3.0 * t * t
        d_av[d_idx] = 0.0
        d_ax[d_idx] = 0.0
        d_ay[d_idx] = 0.0
        d_arho[d_idx] = 3.0 * t * t
        d_ae[d_idx] = 3.0 * t * t


class _LinearInTime(_CubicInTime):
    """du/dt = drho/dt = de/dt = 2 t."""

    def loop(self, d_idx, d_au, d_av, d_ax, d_ay, d_arho, d_ae, t):
        d_au[d_idx] = 2.0 * t
        d_av[d_idx] = 0.0
        d_ax[d_idx] = 0.0
        d_ay[d_idx] = 0.0
        d_arho[d_idx] = 2.0 * t
        d_ae[d_idx] = 2.0 * t


@pytest.mark.parametrize("integrator, equation, times", [
    (PEFRLIntegrator(fluid=PEFRLStep()), _CubicInTime("fluid"),
     [PEFRL_XI, PEFRL_XI + PEFRL_CHI, 1 - PEFRL_XI - PEFRL_CHI, 1 - PEFRL_XI, 1.0]),
    (LeapFrogIntegrator(fluid=LeapFrogStep()), _LinearInTime("fluid"), [0.5, 1.0]),
])
def test_symplectic_evaluations_stand_at_their_stages_times(integrator, equation, times):
    """PEFRL's evaluations stand at the times its drifts reach, where its kicks
    (weights (1 - 2 lambda)/2, lambda, lambda, (1 - 2 lambda)/2) integrate
    3 t^2 exactly; leap-frog's at the half step, exact for 2 t. The kicks
    carry the velocity, density and energy alike; the post-stage callbacks
    are told the same times."""
    pa = make_particles()
    for prop in ("e", "ae"):
        pa.add_property(prop)
    kernel = CubicSpline(dim=2)
    integrator.setup([pa], [equation], kernel, 2,
                     LinkedListNNPS(2, [pa], radius_scale=kernel.radius_scale))
    seen = []
    integrator.set_post_stage_callback(lambda t, dt, stage: seen.append((stage, t)))
    u0, rho0 = pa.u.copy(), pa.rho.copy()
    t, dt = 0.0, 0.25
    for _ in range(4):
        integrator.step(t, dt)
        t += dt
    for got in (pa.u - u0, pa.rho - rho0, pa.e):
        np.testing.assert_allclose(got, 1.0, rtol=0, atol=2e-14)
    assert [s for s, _ in seen[:len(times)]] == list(range(1, len(times) + 1))
    np.testing.assert_allclose([t for _, t in seen[:len(times)]], np.array(times) * dt,
                               rtol=0, atol=1e-15)
    assert integrator.stage_names() == [f"stage{k}" for k in range(1, len(times) + 1)]
    # (the PEFRL coefficients satisfy the paper's conditions: weights sum to 1)
    assert 2 * (0.5 * (1 - 2 * PEFRL_LAMBDA)) + 2 * PEFRL_LAMBDA == pytest.approx(1.0)


def test_leapfrog_runs_a_pec_stepper_as_pec():
    """LeapFrogIntegrator is PySPH's PEC subclass: WCSPHScheme gives it the
    WCSPH steppers, and psph calls their ``initialize``, so it steps them as
    PECIntegrator does, bit for bit. PEFRLIntegrator has no WCSPH steppers."""
    runs = [_spring_run(cls(fluid=WCSPHStep()), Spring("fluid", omega=OMEGA), 0.01, 50)[0]
            for cls in (LeapFrogIntegrator, PECIntegrator)]
    for prop in ("x", "y", "u", "v", "rho"):
        np.testing.assert_array_equal(runs[0].get(prop), runs[1].get(prop))
    scheme = WCSPHScheme(["fluid"], ["wall"], dim=2, rho0=1000.0, c0=10.0, h0=0.1, hdx=1.3)
    scheme.configure_solver(dt=1e-4, tf=1e-3, integrator_cls=LeapFrogIntegrator)
    integ = scheme.solver.integrator
    assert isinstance(integ, LeapFrogIntegrator)
    assert [type(s).__name__ for s in integ.steppers.values()] == ["WCSPHStep",
                                                                    "WCSPHBoundaryStep"]
    with pytest.raises(ValueError, match="PEFRLIntegrator"):
        scheme.configure_solver(dt=1e-4, tf=1e-3, integrator_cls=PEFRLIntegrator)


def test_leapfrog_on_an_array_without_the_energy_names_what_is_missing():
    """PySPH's leap-frog steppers kick the thermal energy too: an array made
    by get_particle_array_wcsph lacks ``e`` and ``ae``, and the error names
    both (as PySPH's refuses such an array)."""
    pa = make_particles()
    kernel = CubicSpline(dim=2)
    nnps = LinkedListNNPS(2, [pa], radius_scale=kernel.radius_scale)
    integrator = LeapFrogIntegrator(fluid=LeapFrogStep())
    with pytest.raises(Exception, match=r"'fluid' has no property 'e'.*'fluid': e, ae"):
        integrator.setup([pa], [Spring("fluid", omega=OMEGA)], kernel, 2, nnps)


@pytest.mark.mpi
@pytest.mark.parametrize("name, extra", [("leapfrog", []), ("pefrl", []), ("verlet", []),
                                         ("vverlet", []), ("pefrl", ["--grow-mass"])])
def test_symplectic_integrators_on_ranks_equal_serial(name, extra):
    """The PySPH-style periodic shear wave of tests/integrator_app.py, 20
    steps of each symplectic integrator (PEFRL: four evaluations and five
    domain updates a step), on this job's ranks equals its serial run by gid
    to round-off (the pressure to its state equation's amplification,
    c0^2 / max |p| ~ 10^3, of the density's). With ``--grow-mass`` a Python
    stage writes the masses, which no compiled pass writes: the domain
    updates must then refresh everything on the copies (narrowed to what the
    plan writes, the copies kept the old masses: 1e-3 off in v)."""
    import os
    import sys

    from test_parallel_solver import ROOT, compare_by_gid, on_root, run_serial, shared_dir

    from psph.parallel.communicator import get_communicator
    from psph.solver import io

    comm = get_communicator()
    base = shared_dir(comm)
    script = os.path.join(ROOT, "tests", "integrator_app.py")
    args = ["--integrator", name, *extra, "--max-steps", "20", "--pfreq", "20"]
    on_root(comm, lambda: run_serial(script, ["-d", os.path.join(base, "serial"), *args]))
    sys.path.insert(0, os.path.join(ROOT, "tests"))
    from integrator_app import SymplecticShear

    SymplecticShear(fname="symplectic").run(["-q", "-d", os.path.join(base, "parallel"),
                                              *args])

    def check():
        a = io.get_files(os.path.join(base, "serial"), "symplectic")[-1]
        b = io.get_files(os.path.join(base, "parallel"), "symplectic")[-1]
        if not os.path.basename(a) == os.path.basename(b) == "symplectic_20.hdf5":
            return [f"last outputs {a} and {b}"]
        return (compare_by_gid(a, b, props=("x", "y", "u", "v", "rho", "m"), rtol=1e-12)
                + compare_by_gid(a, b, props=("p",), rtol=1e-10))

    on_root(comm, check)


class _SpringForceAlone(Equation):
    """a = -omega^2 x, and nothing written into ax, ay, az."""

    def loop(self, d_idx, d_x, d_y, d_au, d_av):
        d_au[d_idx] = -4.0 * d_x[d_idx]
        d_av[d_idx] = -4.0 * d_y[d_idx]


def test_verlet_without_an_equation_writing_the_transport_velocity_is_refused():
    """VerletSymplecticWCSPHStep drifts its second half with ax, ay, az: with
    no equation writing them the step would silently drift half as far
    (PySPH's does too). The set-up names the stepper, the array and the fix;
    with Python among the groups (which may write them) it is not refused."""
    pa = make_particles()
    kernel = CubicSpline(dim=2)
    nnps = LinkedListNNPS(2, [pa], radius_scale=kernel.radius_scale)
    with pytest.raises(ValueError, match=r"VerletSymplecticWCSPHStep of array 'fluid' steps "
                                         r"with ax, ay, az, which no equation writes.*"
                                         r"XSPHCorrection\('fluid', \['fluid'\]\)"):
        PECIntegrator(fluid=VerletSymplecticWCSPHStep()).setup(
            [pa], [_SpringForceAlone("fluid")], kernel, 2, nnps)
    from psph.sph.equation import Group

    def set_transport_velocity():
        pa.ax[:] = pa.u
        pa.ay[:] = pa.v

    integ = PECIntegrator(fluid=VerletSymplecticWCSPHStep())
    integ.setup([pa], [Group([_SpringForceAlone("fluid")], post=set_transport_velocity)],
                kernel, 2, nnps)
    # the equations that write ax (Spring) pass: the order tests above run them
    assert VerletSymplecticWCSPHStep.rates_written == ("ax", "ay", "az")


class _PyStage1Step(IntegratorStep):
    """PySPH's Python stage before the compiled one (its test's S1Step)."""

    def py_stage1(self, dest, t, dt):
        self.called_with1 = (t, dt)
        dest.u[:] = 1.0

    def stage1(self, d_idx, d_u, d_au, dt):
        d_u[d_idx] += d_au[d_idx] * dt * 0.5

    def stage2(self, d_idx, d_x, d_u, d_au, dt):
        d_u[d_idx] += 0.5 * dt * d_au[d_idx]
        d_x[d_idx] += dt * d_u[d_idx]


class _PyStages12Step(_PyStage1Step):
    def py_stage2(self, dest, t, dt):
        self.called_with2 = (t, dt)
        dest.u[:] += 0.5


class _OnlyPythonStep(IntegratorStep):
    def py_stage1(self, dest, t, dt):
        self.called_with1 = (t, dt)
        dest.x[:] = 0.0
        dest.u[:] = 1.0

    def py_stage2(self, dest, t, dt):
        self.called_with2 = (t, dt)
        dest.u[:] += 0.5
        dest.x[:] += 0.5


class _MinusX(Equation):
    """a = -x (PySPH's SHM)."""

    def initialize(self, d_idx, d_x, d_au):
        d_au[d_idx] = -d_x[d_idx]


@pytest.mark.parametrize("stepper, x, u, calls", [
    (_PyStage1Step(), 1.5, 0.5, {"called_with1": (0.0, 1.0)}),
    (_PyStages12Step(), 2.0, 1.0, {"called_with1": (0.0, 1.0), "called_with2": (0.5, 1.0)}),
    (_OnlyPythonStep(), 0.5, 1.5, {"called_with1": (0.0, 1.0), "called_with2": (0.5, 1.0)}),
])
def test_python_stages_run_before_the_compiled_ones_at_the_stages_time(stepper, x, u, calls):
    """PySPH's ``py_stage<N>(dest, t, dt)`` of a stepper runs on its array
    before the compiled stage of that name (or alone), told the time the
    stages have reached; psph ignored them. One leap-frog step of dt = 1 on
    x'' = -x from x = 1: the figures of PySPH 1.0b2's own tests."""
    pa = get_particle_array(name="fluid", x=[1.0], u=[0.0], h=[1.0], m=[1.0])
    kernel = CubicSpline(dim=1)
    integrator = LeapFrogIntegrator(fluid=stepper)
    integrator.setup([pa], [_MinusX("fluid")], kernel, 1,
                     LinkedListNNPS(1, [pa], radius_scale=kernel.radius_scale))
    integrator.step(0.0, 1.0)
    assert (pa.x[0], pa.u[0]) == pytest.approx((x, u), abs=1e-14)
    for name, value in calls.items():
        assert getattr(stepper, name) == value
    assert integrator.stage_names() == ["stage1", "stage2"]
