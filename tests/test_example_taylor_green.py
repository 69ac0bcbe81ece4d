"""The Taylor-Green example runs as a smoke test (a few steps at a small nx),
writes its output and its summary; and its initial perturbation keeps the
vortices' symmetry."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from example_helpers import run_example as run_script

from psph.solver import io

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(ROOT, "examples", "taylor_green.py")
sys.path.insert(0, os.path.join(ROOT, "examples"))

from taylor_green import (  # noqa: E402
    exact_solution,
    fit_decay_rate,
    lattice_perturbation,
    velocity_errors,
)


def run_example(tmp_path, *args):
    return run_script("taylor_green", tmp_path, "--no-plot", *args, timeout=300)


@pytest.mark.parametrize("scheme", ["edac", "tvf"])
def test_taylor_green_smoke(tmp_path, scheme):
    summary_file = tmp_path / "summary.json"
    proc = run_example(tmp_path, "--nx", "20", "--max-steps", "5", "--scheme", scheme,
                       "--json", str(summary_file))
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("taylor_green ")]
    assert len(lines) == 1, proc.stdout
    assert f"scheme={scheme}" in lines[0] and "particles=400 steps=5" in lines[0]
    summary = json.load(open(summary_file))
    assert summary["scene"] == "taylor_green" and summary["steps"] == 5
    assert summary["particles"] == 400 and summary["nx"] == 20
    # After 5 steps the flow is still close to the exact one (TVF starts with
    # the pressure of the perturbed particles' density, hence a larger error).
    assert 0.0 < summary["l1"] < (0.05 if scheme == "edac" else 0.3)
    assert math.isfinite(summary["decay_rate"]) and summary["wall_time"] > 0
    files = io.get_files(str(tmp_path), "taylor_green")
    assert len(files) == 2  # the start and the end
    last = io.load(files[-1])
    fluid = last["arrays"]["fluid"]
    assert last["solver_data"]["iteration"] == 5
    assert fluid.get_number_of_particles() == 400
    assert np.all((fluid.x >= 0) & (fluid.x < 1) & (fluid.y >= 0) & (fluid.y < 1))
    hist = np.load(tmp_path / "decay.npz")
    assert hist["t"].size == 6 and hist["vmax"][0] > 0.95


def test_taylor_green_rejects_bad_nx(tmp_path):
    proc = run_example(tmp_path, "--nx", "2", "--max-steps", "1")
    assert proc.returncode != 0
    assert "--nx" in proc.stderr


def _positions(nx, symmetric, seed=3):
    dx = 1.0 / nx
    xs = (np.arange(nx) + 0.5) * dx
    x, y = (a.ravel() for a in np.meshgrid(xs, xs, indexing="ij"))
    ddx, ddy = lattice_perturbation(nx, 0.2 * dx, seed, symmetric=symmetric)
    return np.mod(x + ddx, 1.0), np.mod(y + ddy, 1.0), ddx, ddy, dx


def _point_set(x, y):
    return {(round(a % 1.0, 9) % 1.0, round(b % 1.0, 9) % 1.0) for a, b in zip(x, y)}


@pytest.mark.parametrize("nx", [6, 20])
def test_symmetric_perturbation(nx):
    x, y, ddx, ddy, dx = _positions(nx, symmetric=True)
    assert np.max(np.abs(ddx)) <= 0.1 * dx and np.max(np.abs(ddy)) <= 0.1 * dx
    # Only the particles that a rotation maps onto themselves stay in place.
    assert np.count_nonzero(np.hypot(ddx, ddy)) >= nx * nx - 4
    pts = _point_set(x, y)
    assert pts == _point_set(-y, x)  # rotation by 90 degrees about the origin
    assert pts == _point_set(x + 0.5, y + 0.5)
    # The exact field sampled on it carries no momentum.
    u, v, _ = exact_solution(x, y, 0.0, 100.0)
    assert abs(u.sum()) < 1e-12 and abs(v.sum()) < 1e-12


def test_asymmetric_perturbation_breaks_the_symmetry():
    x, y, *_ = _positions(20, symmetric=False)
    assert _point_set(x, y) != _point_set(-y, x)


def test_diagnostics():
    t = np.linspace(0.0, 2.0, 50)
    assert fit_decay_rate(t, 0.9 * np.exp(-0.7 * t)) == pytest.approx(0.7, rel=1e-12)
    x, y, *_ = _positions(20, symmetric=True)
    u, v, _ = exact_solution(x, y, 0.5, 100.0)
    l1, l1_vec, linf = velocity_errors(x, y, u, v, 0.5, 100.0)
    assert l1 < 1e-15 and l1_vec < 1e-15
    l1, l1_vec, _ = velocity_errors(x, y, 1.01 * u, 1.01 * v, 0.5, 100.0)
    assert l1 == pytest.approx(0.01, rel=1e-9)
    ue = np.hypot(u, v)
    assert l1_vec == pytest.approx(0.01 * ue.mean() / ue.max(), rel=1e-9)


@pytest.mark.parametrize("symmetric", [True, False])
def test_perturbation_of_shares_is_that_of_the_whole_lattice(symmetric):
    from psph.solver.share import Share

    whole = lattice_perturbation(20, 0.01, 5, symmetric=symmetric)
    parts = [lattice_perturbation(20, 0.01, 5, symmetric=symmetric,
                                  indices=Share(r, 3).indices(400)) for r in range(3)]
    for c in (0, 1):
        assert np.array_equal(np.concatenate([p[c] for p in parts]), whole[c])


@pytest.mark.parametrize("ranks", [1, 2])
def test_a_restarted_run_fits_the_decay_rate_to_the_whole_run(tmp_path, ranks):
    """After a restart the decay rate was fitted to the restarted part only
    and reported as the run's (+149 % against +23 % uninterrupted). Each
    output file now keeps the history of max |v|: the restarted run's fit,
    its history and decay.npz are the uninterrupted run's. A restart file
    without the history (from before) fits the restarted part and says so."""
    from example_helpers import example_path
    from test_parallel_guard import clean_env

    from psph.parallel.launcher import mpiexec_command

    def run(out, *args):
        launch = mpiexec_command(ranks) if ranks > 1 else []
        proc = subprocess.run([*launch, sys.executable, example_path("taylor_green"),
                               "--no-plot", "-q", "--nx", "12", "--pfreq", "6", "-d",
                               str(out), "--json", str(out / "s.json"), *args],
                              capture_output=True, text=True, timeout=300, cwd=tmp_path,
                              env=clean_env())
        assert proc.returncode == 0, proc.stdout + proc.stderr
        line = [ln for ln in proc.stdout.splitlines() if ln.startswith("taylor_green ")]
        return json.load(open(out / "s.json")), line[0], np.load(out / "decay.npz")

    whole, _, whole_npz = run(tmp_path / "whole", "--max-steps", "18")
    assert whole["decay_rate_fitted_over"][0] == 0.0 and whole_npz["t"].size == 19
    run(tmp_path / "part", "--max-steps", "6")
    restart = tmp_path / "part" / "taylor_green_6.hdf5"
    again, line, npz = run(tmp_path / "again", "--max-steps", "18", "--restart",
                           str(restart))
    assert again["decay_rate"] == whole["decay_rate"], (again, whole)
    assert again["decay_rate_fitted_over"] == whole["decay_rate_fitted_over"]
    assert np.array_equal(npz["t"], whole_npz["t"])
    assert np.array_equal(npz["vmax"], whole_npz["vmax"])
    assert "fitted over" not in line
    # a restart file that keeps no history: the fit is the restarted part's, said so
    import h5py
    bare = tmp_path / "bare_6.hdf5"
    import shutil
    shutil.copy(restart, bare)
    with h5py.File(bare, "r+") as f:
        del f["particles/fluid/constants/vmax_history"]
    part, line, npz = run(tmp_path / "bare", "--max-steps", "18", "--restart", str(bare))
    t6 = float(whole_npz["t"][6])
    assert part["decay_rate_fitted_over"] == [t6, whole["decay_rate_fitted_over"][1]]
    assert npz["t"].size == 13 and part["decay_rate"] != whole["decay_rate"]
    assert f"fitted over t = {t6:.4g}-" in line and "the restarted part, as its restart " \
        "file keeps no history of the run before it" in line, line
