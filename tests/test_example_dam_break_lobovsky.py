"""The Lobovský et al. (2014) dam break: a short run as a smoke test, the
experiment's figures where the issue puts them, and the post-processing's
measures on made-up series."""

import json
import math
import re

import numpy as np
import pytest
from example_helpers import load_example
from example_helpers import run_example as run_script

from psph.solver.probes import read_probes

lob = load_example("dam_break_lobovsky")


@pytest.mark.parametrize("wall", ["adami", "dynamic"])
def test_dam_break_lobovsky_smoke(tmp_path, wall):
    summary = tmp_path / "summary.json"
    proc = run_script("dam_break_lobovsky", tmp_path, "--dx", "0.02", "--max-steps", "30",
                      "--wall", wall, "--json", str(summary), "--no-plot")
    assert proc.returncode == 0, proc.stderr[-3000:]
    series = read_probes(str(tmp_path))
    assert series.names == ["P1", "P2", "P3", "P4"]
    assert len(series.t) >= 3 and np.all(np.diff(series.t) > 0)
    assert np.all(np.isnan(series["P1"]))  # the water has not reached the far wall
    info = json.load(open(summary))
    assert info["scene"] == "dam_break_lobovsky" and info["wall"] == wall
    assert info["steps"] == 30 and info["outside_tank"] == 0
    assert info["fluid"] == 30 * 15
    # the water's front (fluid fraction 1/2 at the bed) is at the column's
    # edge, within a spacing, and not ahead of the leading particle
    assert abs(info["front_last"]) < 0.02 / 0.3
    assert info["front_last"] <= info["lead_particle_last"] + 1e-9
    front = np.loadtxt(tmp_path / "front.csv", delimiter=",", skiprows=1)
    assert front.shape[1] == 3 and len(front) >= 30  # the start and every step
    assert front[-1, 2] == pytest.approx(info["front_last"])
    # the probes average over the sensors' faces
    assert info["sensor_diameter"] == lob.SENSOR_DIAMETER
    assert any("face of diameter 0.0042" in c for c in series.comments)
    assert "dam_break_lobovsky dx=0.02" in proc.stdout and "goals:" in proc.stdout
    # the sensors the water has not reached: "not reached", never nan (JSON null)
    assert "not reached" in proc.stdout and not re.search(r"\bnan\b", proc.stdout)
    assert info["sensors"]["P1"]["peak"] is None


def test_the_scene_matches_the_paper():
    assert lob.SENSOR_HEIGHTS == (0.003, 0.015, 0.030, 0.080)
    assert (lob.H, lob.COLUMN_LENGTH, lob.TANK_LENGTH) == (0.3, 0.6, 1.61)
    app = lob.DamBreakLobovsky(fname="x")
    app._parse(["--dx", "0.015"])
    fluid, wall = app.create_particles()
    assert fluid.x.min() > 0 and fluid.x.max() < 0.6 and fluid.y.max() < 0.3
    assert np.sum(fluid.m / fluid.rho) == pytest.approx(0.6 * 0.3, rel=1e-12)
    assert np.all((wall.x < 0) | (wall.x > 1.61) | (wall.y < 0))
    # the walls' normals point into the tank
    n = wall.normal.reshape(-1, 3)
    right = wall.x > 1.61 + 0.1 * app.dx
    assert np.allclose(n[right & (wall.y > 0), 0], -1.0)


def test_experiment_figures():
    e = lob.load_sensor(1)
    assert e["T"][-1] > 7.0
    d = lob.sensor_figures(e["T"], e["median"], 1)
    assert d["median_peak"] == pytest.approx(2.65, abs=0.01)
    assert d["median_peak_T"] == pytest.approx(2.46, abs=0.01)
    assert d["band"][0] < d["median_peak"] < d["band"][1]
    assert d["median_plateau"] == pytest.approx(0.70, abs=0.01)
    te, xe = lob.load_front()
    assert xe.max() == pytest.approx(lob.X_WALL, abs=0.01)


def test_sensor_measures_see_errors():
    e = lob.load_sensor(1)
    T, p = e["T"], e["median"]
    late = lob.sensor_figures(T + 0.1, 1.2 * p, 1)
    assert late["peak_dT"] == pytest.approx(0.1, abs=0.002)
    assert late["plateau_err"] == pytest.approx(0.2, abs=0.01)
    assert not lob.sensor_figures(T, 2.0 * p, 1)["peak_in_band"]
    te, xe = lob.load_front()
    dev, _ = lob.front_error(te, xe + 0.05)
    assert dev == pytest.approx(0.05)
    assert math.isnan(lob.front_error(np.array([]), np.array([]))[0])


def test_rejects_bad_dx(tmp_path):
    proc = run_script("dam_break_lobovsky", tmp_path, "--dx", "0.5", "--max-steps", "1")
    assert proc.returncode != 0 and "--dx" in proc.stderr


def test_pressure_noise_is_the_fast_part():
    T = np.linspace(0.0, 7.0, 20001)
    slow = 0.7 + 0.1 * np.sin(T)
    assert lob.pressure_noise(T, slow) < 1e-3
    fast = slow + 0.2 * np.sin(2 * np.pi * T / 0.01)
    assert lob.pressure_noise(T, fast) == pytest.approx(0.2 / np.sqrt(2), rel=0.02)


def test_arrival_scatter_and_ensemble_mean():
    """The experiment's arrival scatter comes from its own band (the 2.5 %
    and 97.5 % curves rise 3.92 sigma apart); a spike averaged over that
    scatter keeps its area and loses its height."""
    sigma = lob.arrival_scatter(lob.load_sensor(1))
    assert 0.005 < sigma < 0.03  # measured: 0.0139 in T (2.4 ms)
    T = np.arange(0.0, 7.0, 5e-4)
    spike = np.where(np.abs(T - 2.45) < 1e-3, 10.0, 0.0)
    grid, q = lob.ensemble_mean(T, spike, sigma)
    assert np.allclose(grid, T)
    assert q.sum() == pytest.approx(spike.sum(), rel=1e-9)
    assert q.max() < 0.2 * spike.max()
    assert abs(grid[np.argmax(q)] - 2.45) < 1e-3
    d = lob.sensor_figures(T, spike, 1)
    assert d["peak"] == 10.0 and not d["peak_in_band"]
    assert d["ensemble_peak"] == pytest.approx(q.max()) and d["arrival_sigma"] == sigma


def test_front_error_skips_an_undefined_front():
    te, xe = lob.load_front()
    X = xe.copy()
    X[::3] = np.nan  # no water at the bed at those times
    dev, _ = lob.front_error(te, X)
    assert math.isfinite(dev) and abs(dev) < 0.05  # interpolated across the gaps
    assert math.isnan(lob.front_error(te, np.full_like(xe, np.nan))[0])


@pytest.mark.mpi
@pytest.mark.parametrize("wall", ["adami", "dynamic"])
def test_the_record_makes_one_reduction_fewer_a_step_with_the_same_results(
        tmp_path_factory, wall):
    """The scene's record made three reductions a step (the leading
    particle's x, the count of particles outside the tank, the fluid
    fraction along the bed); the count now travels in the fraction's sum.
    On every rank count the same results, bit for bit, as the record with
    three: the history (front, leading particle), the count, the probes'
    series; and one allreduce fewer per record, counted on the communicator."""
    from psph.base.read_only import reads_only
    from psph.base.reduce_array import parallel_reduce_array
    from psph.parallel.communicator import get_communicator, install_parallel_reducer
    from psph.parallel.testing import assert_all_ranks

    comm = get_communicator()

    class ThreeReductions(lob.DamBreakLobovsky):
        @reads_only
        def record(self, solver):  # (the record as it was)
            fluid = self.particles[0]
            n = fluid.num_real_particles
            xmax = parallel_reduce_array(float(np.max(fluid.x[:n])) if n else -np.inf, "max")
            out = lob.outside_tank(fluid.x[:n], fluid.y[:n], self.dx, lob.TANK_LENGTH)
            self.outside = max(self.outside, int(parallel_reduce_array(out, "sum")))
            self.history.append((solver.t * lob.time_scale(),
                                 (float(xmax) + 0.5 * self.dx - lob.COLUMN_LENGTH) / lob.H,
                                 (self.wet_front(solver, float(xmax)) - lob.COLUMN_LENGTH)
                                 / lob.H))

    def run(cls):
        out = comm.bcast(str(tmp_path_factory.mktemp("lob")) if comm.rank == 0 else None)
        calls = []
        original = comm.allreduce

        def counted(*args, **kwargs):
            calls.append(1)
            return original(*args, **kwargs)

        comm.allreduce = counted
        try:
            app = cls(fname="lob")
            app.run(["--dx", "0.03", "--max-steps", "25", "--wall", wall, "-q", "--deterministic",
                     "--no-progress", "--no-plot", "--pfreq", "100", "-d", out])
        finally:
            del comm.allreduce  # (the instance's own attribute: the method again)
            install_parallel_reducer(comm)
        return app, len(calls), read_probes(out)

    merged, merged_calls, merged_probes = run(lob.DamBreakLobovsky)
    separate, separate_calls, separate_probes = run(ThreeReductions)
    problems = []
    a, b = np.array(merged.history), np.array(separate.history)
    if a.shape != b.shape or a.tobytes() != b.tobytes():
        problems.append("the histories differ")
    if merged.outside != separate.outside:
        problems.append(f"outside {merged.outside} against {separate.outside}")
    for name in ("t", "P1", "P2", "P3", "P4"):
        if np.asarray(merged_probes[name]).tobytes() != \
                np.asarray(separate_probes[name]).tobytes():
            problems.append(f"the probes' {name} differ")
    records = len(merged.history)
    if records != 26 or separate_calls - merged_calls != records:
        problems.append(f"{separate_calls} and {merged_calls} allreduces for {records} "
                        "records: not one fewer a record")
    assert_all_ranks(comm, problems)
