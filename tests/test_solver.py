"""Solver: time loop, output schedule, restart (bitwise), health checks."""

import contextlib
import logging

import numpy as np
import pytest
from equations_ode import FailAtTime, Spring, SpringWithTimeStep

from psph.base.kernels import CubicSpline
from psph.base.utils import get_particle_array_wcsph
from psph.solver import io
from psph.solver.solver import SimulationError, Solver
from psph.sph.equation import Equation, Group
from psph.sph.integrator import PECIntegrator
from psph.sph.integrator_step import WCSPHStep


@contextlib.contextmanager
def _warnings_of(name):
    """The warnings logged to the ``name`` logger inside the block."""
    messages: list[str] = []

    class Keep(logging.Handler):
        def emit(self, record):
            if record.levelno >= logging.WARNING:
                messages.append(record.getMessage())

    handler = Keep()
    logger = logging.getLogger(name)
    logger.addHandler(handler)
    try:
        yield messages
    finally:
        logger.removeHandler(handler)


def make_particles():
    rng = np.random.default_rng(3)
    n = 20
    return get_particle_array_wcsph(name="fluid", x=rng.uniform(-1, 1, n),
                                    y=rng.uniform(-1, 1, n), u=rng.uniform(-1, 1, n),
                                    h=0.1, m=1.0, rho=1.0)


def make_solver(tmp_path, equations=None, **kw):
    pa = make_particles()
    opts = dict(dim=2, integrator=PECIntegrator(fluid=WCSPHStep()),
                kernel=CubicSpline(dim=2), dt=1e-2, tf=0.5, pfreq=10)
    opts.update(kw)
    solver = Solver(**opts)
    solver.set_output_directory(str(tmp_path))
    solver.set_output_fname("spring")
    solver.show_progress = False
    solver.setup([pa], equations or [Spring("fluid", omega=2.0)])
    return solver, pa


def test_runs_to_tf_and_writes_outputs(tmp_path):
    solver, pa = make_solver(tmp_path, output_at_times=[0.123])
    solver.solve()
    assert solver.t == pytest.approx(0.5, abs=1e-12)
    files = io.get_files(str(tmp_path), "spring")
    times = [io.load(f)["solver_data"]["t"] for f in files]
    assert times[0] == 0.0
    assert times[-1] == pytest.approx(0.5, abs=1e-12)
    # The step was shortened to hit the requested time exactly.
    assert any(abs(t - 0.123) < 1e-12 for t in times)
    # Every output holds every property (restartable) and the solver state.
    data = io.load(files[-1])
    assert set(data["arrays"]["fluid"].properties) == set(pa.properties)
    assert data["solver_data"]["iteration"] == solver.iteration
    # PySPH's meaning: ``count`` is the number of steps; the outputs are counted apart.
    assert data["solver_data"]["count"] == solver.count == solver.iteration
    assert data["solver_data"]["output_count"] == len(files) - 1 == solver.output_count - 1


def test_n_damp_damps_the_first_steps_as_pysph(tmp_path):
    dts = []
    solver, _ = make_solver(tmp_path, n_damp=4, max_steps=6)
    solver.add_post_step_callback(lambda s: dts.append(s.dt))
    solver.solve()
    fac = [0.5 * (np.sin(np.pi * ((c + 1) / 4 - 0.5)) + 1) for c in range(4)] + [1.0, 1.0]
    np.testing.assert_allclose(dts, 1e-2 * np.array(fac), rtol=1e-14)
    assert solver.count == 6


def test_first_adaptive_step_comes_from_the_initial_accelerations(tmp_path):
    # SpringWithTimeStep records dt_cfl = 10 omega h, so the adaptive step is
    # cfl * h / (10 omega h) = cfl / (10 omega) from the very first step.
    dts = []
    solver, _ = make_solver(tmp_path, equations=[SpringWithTimeStep("fluid", omega=2.0)],
                            adaptive_timestep=True, cfl=0.3, max_steps=3, dt=1.0)
    solver.add_post_step_callback(lambda s: dts.append(s.dt))
    solver.solve()
    np.testing.assert_allclose(dts, [0.3 / 20.0] * 3, rtol=1e-14)


def test_max_steps(tmp_path):
    solver, _ = make_solver(tmp_path, max_steps=7)
    solver.solve()
    assert solver.iteration == 7


def test_restart_is_bitwise(tmp_path):
    full_dir = tmp_path / "full"
    solver, pa = make_solver(full_dir, adaptive_timestep=True,
                             equations=[SpringWithTimeStep("fluid", omega=2.0)])
    solver.solve()
    final_full = {k: v.copy() for k, v in pa.properties.items()}
    files = io.get_files(str(full_dir), "spring")
    middle = files[len(files) // 2]

    data = io.load(middle)
    pa2 = data["arrays"]["fluid"]
    solver2 = Solver(dim=2, integrator=PECIntegrator(fluid=WCSPHStep()),
                     kernel=CubicSpline(dim=2), dt=1e-2, tf=0.5, pfreq=10,
                     adaptive_timestep=True)
    solver2.set_output_directory(str(tmp_path / "restart"))
    solver2.set_output_fname("spring")
    solver2.show_progress = False
    solver2.setup([pa2], [SpringWithTimeStep("fluid", omega=2.0)])
    solver2.load_restart_state(data["solver_data"])
    solver2.solve()
    assert solver2.iteration == solver.iteration
    for k, v in final_full.items():
        np.testing.assert_array_equal(pa2.get(k), v, err_msg=k)
    # Later outputs of the restarted run equal those of the full run.
    for f in io.get_files(str(tmp_path / "restart"), "spring"):
        name = f.rsplit("/", 1)[-1]
        ref = io.load(str(full_dir / name))["arrays"]["fluid"]
        new = io.load(f)["arrays"]["fluid"]
        for k in ("x", "y", "u", "v", "rho"):
            np.testing.assert_array_equal(new.get(k), ref.get(k))


def test_blow_up_stops_with_message_and_keeps_last_output(tmp_path):
    eqs = [Group([Spring("fluid", omega=2.0), FailAtTime("fluid", t_fail=0.25)])]
    solver, _ = make_solver(tmp_path, equations=eqs)
    with pytest.raises(SimulationError) as exc:
        solver.solve()
    msg = str(exc.value)
    assert "'u'" in msg and "fluid" in msg and "iteration" in msg
    assert solver.last_output is not None and solver.last_output in msg
    last = io.load(solver.last_output)
    assert np.all(np.isfinite(last["arrays"]["fluid"].u))


def test_density_band_and_bounds(tmp_path):
    solver, pa = make_solver(tmp_path, bounds=(-1.05, 1.05, -1.05, 1.05))
    pa.rho[3] = 50.0
    with pytest.raises(SimulationError, match="outside the sane band"):
        solver.check_health()
    pa.rho[3] = 1.0
    pa.x[4] = 3.0
    with pytest.raises(SimulationError, match="left the domain"):
        solver.check_health()


def test_particles_leaving_the_bounds_are_removed_when_asked(tmp_path):
    """``out_of_bounds="remove"``: a particle that a step takes out of the
    bounds leaves the run (named in a warning, counted in the solver data of
    every later output and kept across a restart); the others run on as if
    nothing had happened (independent springs: bitwise the unbounded run's)."""
    bounds = (-1.05, 1.05, -1.05, 1.05)
    free, pa_free = make_solver(tmp_path / "free", tf=0.4)
    pa_free.u[:] *= 3.0
    outside_at: dict[int, int] = {}

    def watch(s):
        n = pa_free.num_real_particles
        x, y = pa_free.x[:n], pa_free.y[:n]
        out = (x < bounds[0]) | (x > bounds[1]) | (y < bounds[2]) | (y > bounds[3])
        for gid in pa_free.gid[:n][out]:
            outside_at.setdefault(int(gid), s.iteration)

    free.add_post_step_callback(watch)
    free.solve()
    assert len(outside_at) >= 2 and len(set(outside_at.values())) >= 2  # at several steps

    solver, pa = make_solver(tmp_path / "remove", tf=0.4, bounds=bounds,
                             out_of_bounds="remove")
    pa.u[:] *= 3.0
    with _warnings_of("psph") as logged:
        solver.solve()
    gone = set(outside_at)
    assert set(pa.gid[:pa.num_real_particles]) == set(pa_free.gid) - gone
    assert solver.removed == {"fluid": len(gone)}
    messages = "\n".join(logged)
    for gid, iteration in outside_at.items():
        assert f"iteration {iteration}," in messages and f"gid {gid} " in messages
    keep = np.isin(pa_free.gid, pa.gid[:pa.num_real_particles])
    order = np.argsort(pa_free.gid[keep])
    mine = np.argsort(pa.gid[:pa.num_real_particles])
    for prop in ("x", "y", "u", "v"):
        np.testing.assert_array_equal(pa.get(prop)[mine], pa_free.get(prop)[keep][order])
    files = io.get_files(str(tmp_path / "remove"), "spring")
    counts = [io.load(f)["solver_data"].get("removed_fluid", 0) for f in files]
    assert counts[0] == 0 and counts[-1] == len(gone) and counts == sorted(counts)

    # A restart from a middle file counts on from the file's count.
    middle = next(f for f, c in zip(files, counts) if 0 < c < len(gone))
    data = io.load(middle)
    again = Solver(dim=2, integrator=PECIntegrator(fluid=WCSPHStep()),
                   kernel=CubicSpline(dim=2), dt=1e-2, tf=0.4, pfreq=10, bounds=bounds,
                   out_of_bounds="remove")
    again.set_output_directory(str(tmp_path / "restart"))
    again.set_output_fname("spring")
    again.show_progress = False
    again.setup([data["arrays"]["fluid"]], [Spring("fluid", omega=2.0)])
    again.load_restart_state(data["solver_data"])
    again.solve()
    assert again.removed_totals() == {"fluid": len(gone)}

    # Not finite, or out in the initial state: the run still stops.
    with pytest.raises(ValueError, match="out_of_bounds must be one of"):
        Solver(dim=2, out_of_bounds="drop")
    solver, pa = make_solver(tmp_path / "bad", bounds=bounds, out_of_bounds="remove")
    pa.x[2] = 3.0
    with pytest.raises(SimulationError, match="left the domain"):
        solver.check_health(all_props=True, when="in the initial state")
    pa.u[2] = np.inf
    with pytest.raises(SimulationError, match="'u' is inf"):
        solver.check_health(remove_leaving=True)


def test_collapsing_time_step(tmp_path):
    solver, pa = make_solver(tmp_path, adaptive_timestep=True,
                             equations=[SpringWithTimeStep("fluid", omega=2.0)])
    solver.iteration = 1
    pa.dt_cfl[:] = 1e12
    with pytest.raises(SimulationError, match="time step collapsed"):
        solver._step_size()


def test_reorder_keeps_results_by_gid(tmp_path):
    """Reordering particles in space-filling order changes memory order only."""
    from psph.sph.basic_equations import SummationDensity

    def run(reorder):
        eqs = [Group([Spring("fluid", omega=2.0)]),
               Group([SummationDensity("fluid", ["fluid"])])]
        solver, pa = make_solver(tmp_path / f"r{reorder}", equations=eqs,
                                 reorder_freq=reorder, max_steps=12)
        pa.h[:] = 0.4  # enough neighbours for the density to depend on order
        solver.solve()
        return pa

    plain, reordered = run(0), run(5)
    assert not np.array_equal(plain.gid, reordered.gid), "nothing was reordered"
    a, b = np.argsort(plain.gid), np.argsort(reordered.gid)
    for prop in ("x", "y", "u", "v", "rho"):
        np.testing.assert_allclose(reordered.get(prop)[b], plain.get(prop)[a], rtol=1e-12,
                                   atol=1e-14, err_msg=prop)


def test_health_check_looks_at_what_the_step_writes(tmp_path):
    solver, pa = make_solver(tmp_path, equations=[Spring("fluid", omega=2.0)])
    checked = solver._health_props["fluid"]
    # The stepper moves x, y and u, v, rho; nothing writes h or p here.
    assert {"x", "y", "u", "v", "rho"} <= set(checked)
    assert "h" not in checked and "p" not in checked
    written = solver.integrator.acceleration_eval.plan.written["fluid"]
    assert set(checked) <= written


def test_output_holds_real_particles_only(tmp_path, caplog):
    """output_only_real=True (PySPH's default) is what psph does: a serial
    run's periodic ghosts are not written; False says it changes nothing."""
    from psph.base.nnps import DomainManager

    pa = make_particles()
    solver = Solver(dim=2, integrator=PECIntegrator(fluid=WCSPHStep()),
                    kernel=CubicSpline(dim=2), dt=1e-2, tf=0.02, pfreq=10,
                    output_only_real=True)
    solver.set_output_directory(str(tmp_path))
    solver.show_progress = False
    domain = DomainManager(xmin=-1.0, xmax=1.0, ymin=-1.0, ymax=1.0, periodic_in_x=True,
                           periodic_in_y=True)
    solver.setup([pa], [Spring("fluid", omega=2.0)], domain=domain)
    solver.solve()
    assert np.count_nonzero(pa.properties["tag"] == 2) > 0  # (the test needs some ghosts)
    tag = io.load(io.get_files(str(tmp_path), "psph")[-1])["arrays"]["fluid"].tag
    assert len(tag) == 20 and np.all(tag == 0)
    with caplog.at_level(logging.INFO, logger="psph"):
        other = Solver(dim=2, integrator=PECIntegrator(fluid=WCSPHStep()), output_only_real=False)
    assert other.output_only_real  # as --output-dump-remote: said, and changes nothing
    assert "Solver(output_only_real=False) changes nothing: every psph output file is a " \
        "restart file" in caplog.text


def test_median_of_the_start_density_is_numpys():
    from psph.solver.solver import _median

    rng = np.random.default_rng(5)
    for n in (1, 2, 3, 8, 101):
        values = rng.random(n)
        assert _median(values) == float(np.median(values))
        values[n // 2] = np.nan
        assert np.isnan(_median(values))


def test_free_memory_is_returned_to_the_system_where_glibc_is():
    import platform

    from psph.solver.memory import release_free_memory

    # glibc has malloc_trim, and the call must find it; elsewhere it says no.
    assert release_free_memory() is (platform.libc_ver()[0] == "glibc")


@pytest.mark.parametrize("kernel, message", [
    (CubicSpline, r"kernel=CubicSpline is a class; pass an instance, for example "
                  r"CubicSpline\(dim=2\)"),
    (CubicSpline(dim=3), r"Solver\(dim=2\): the kernel CubicSpline\(dim=3\) is made for 3 "
                         r"dimensions"),
    (object(), r"is not an SPH kernel"),
])
def test_a_kernel_class_or_one_of_another_dimension_is_refused(tmp_path, kernel, message):
    """A 3D kernel in a 2D run would give wrong densities without any other
    sign; a kernel class for an instance gave an AttributeError."""
    with pytest.raises((TypeError, ValueError), match=message):
        make_solver(tmp_path, kernel=kernel)


def test_bad_mass_and_h_messages_show_plain_numbers(tmp_path):
    pa = make_particles()
    pa.m[2] = -1.0
    solver = Solver(dim=2, integrator=PECIntegrator(fluid=WCSPHStep()),
                    kernel=CubicSpline(dim=2), dt=1e-2, tf=0.5)
    solver.set_output_directory(str(tmp_path))
    with pytest.raises(ValueError, match=r"has mass m = -1\.0; a mass must be positive"):
        solver.setup([pa], [Spring("fluid", omega=2.0)])
    pa.m[2] = 1.0
    pa.h[4] = 0.0
    with pytest.raises(ValueError, match=r"smoothing length h = 0\.0; it must be positive"):
        solver.setup([pa], [Spring("fluid", omega=2.0)])


def test_the_cost_model_counts_with_the_steps_own_binning(tmp_path):
    """The load balancer's cost model counts neighbours with the binning of
    the step's last evaluation (no rebuild of its own) while the arrays are
    as they were binned; a removal (or any resize or reorder) since makes it
    bin anew, with the right particle count."""
    import os
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(
        os.path.abspath(__file__))), "examples"))
    from dam_break import DamBreak2D

    app = DamBreak2D(fname="dam_break")
    app.setup(["-q", "--no-plot", "-d", str(tmp_path), "--dx", "0.04", "--max-steps", "2",
               "--disable-output"])
    app.run()
    solver = app.solver
    ae = solver._ae
    update = ae.update_nnps
    calls = []
    ae.update_nnps = lambda: calls.append(1) or update()
    costs = solver._particle_costs()
    fluid = next(pa for pa in solver.particles if pa.name == "fluid")
    assert calls == [], "the cost model rebuilt the neighbour search of the step"
    assert costs["fluid"].shape == (fluid.num_real_particles,)
    assert costs["fluid"].min() > 0
    fluid.remove_particles([0])
    costs = solver._particle_costs()
    assert calls == [1], "a removal did not make the cost model bin anew"
    assert costs["fluid"].shape == (fluid.num_real_particles,)
    solver._particle_costs()
    assert calls == [1]


def test_a_run_reduces_over_its_own_ranks_whatever_another_run_installed(tmp_path):
    # A serial copy beside a 2-rank run in one process (the last set-up
    # installs its allreduce process-wide): the serial run's steps must
    # combine over itself only, and leave the other's in place after.
    from psph.base import reduce_array
    seen = []
    solver, _ = make_solver(tmp_path, max_steps=3)
    solver.add_post_step_callback(
        lambda s: seen.append(reduce_array.parallel_reduce_array(1.0, "sum")))

    def other_runs_reducer(value, op):
        raise AssertionError("a serial run combined over another run's ranks")

    reduce_array.set_parallel_reducer(other_runs_reducer)
    try:
        solver.solve()
        assert seen == [1.0, 1.0, 1.0]
        assert reduce_array._parallel_reducer is other_runs_reducer
    finally:
        reduce_array.set_parallel_reducer(None)


def test_the_first_steps_pass_seconds_hold_no_earlier_evaluation(tmp_path):
    # The balancer is handed each step's compiled-pass seconds; the initial
    # evaluation's (and anything before solve) fell into step 1's.
    solver, _ = make_solver(tmp_path, max_steps=2)
    ae = solver._ae
    seen = []
    handed = solver.load_balancer.after_step

    def after_step(passes, busy):
        seen.append(sum(passes.values()))
        return handed(passes, busy)

    solver.load_balancer.after_step = after_step
    for name in ae.pass_seconds:
        ae.pass_seconds[name] = 100.0
    solver.solve()
    assert len(seen) == 2 and 0.0 < max(seen) < 100.0


class AddsToNeighbours(Equation):
    """A loop that adds to its neighbours' ``arho`` (a scatter)."""

    def loop(self, d_idx, s_idx, s_arho, d_m, WIJ):
        s_arho[s_idx] += d_m[d_idx] * WIJ


@pytest.mark.parametrize("periodic,openmp,error", [
    (False, False, None), (True, False, "in a periodic domain"),
    (False, True, "with OpenMP threads")])
def test_a_loop_that_writes_its_neighbours_runs_only_in_one_thread_without_copies(
        tmp_path, periodic, openmp, error):
    """A loop's write to a neighbour is right serially, in one thread,
    without periodic ghosts (a warning says where it is and what it
    needs); with periodic ghosts (the write to a ghost is lost) or OpenMP
    threads (they race on it) it is an error at set-up naming the equation,
    the file and the line (on several ranks too: test_parallel_solver)."""
    from periodic_app import PeriodicShear

    from psph.codegen.plan import NeighbourWriteWarning
    from psph.codegen.translator import CodeGenerationError

    class Scattering(PeriodicShear):
        def create_domain(self):
            return super().create_domain() if periodic else None

        def create_equations(self):
            return [*super().create_equations(),
                    Group([AddsToNeighbours("fluid", ["fluid"])])]

    line = AddsToNeighbours.loop.__code__.co_firstlineno + 1
    args = ["--nx", "8", "--max-steps", "1", "-q", "--disable-output", "-d", str(tmp_path)]
    app = Scattering(fname="scatter")
    with pytest.warns(NeighbourWriteWarning, match=f"line {line}"):
        if error is None:
            app.run(args)
        else:
            with pytest.raises(CodeGenerationError) as err:
                app.run(args + (["--openmp"] if openmp else []))
            assert str(err.value).startswith(
                f"{error}: AddsToNeighbours.loop ({__file__}, line {line}): writes "
                "s_arho[s_idx], a property of the neighbour"), str(err.value)
    if error is None:
        assert app.solver.count == 1
