"""The 3D dam break (SPHERIC Test 2) runs as a smoke test and post-processes;
its sensors and the experiment's figures are where the issue puts them."""

import contextlib
import json
import math
import os
import re
import subprocess
import sys

import h5py
import numpy as np
import pytest
from example_helpers import load_example
from example_helpers import run_example as run_script

from psph.solver import io
from psph.solver.probes import read_probes


@contextlib.contextmanager
def usage_error(capsys, match: str):
    """The command line is refused as argparse refuses it: status 2 and a
    message on stderr that matches ``match`` (a scene's OptionError in
    consume_user_options reads as a usage error, on every rank alike)."""
    with pytest.raises(SystemExit) as exc:
        yield
    assert exc.value.code == 2
    assert re.search(match, capsys.readouterr().err)

db3d = load_example("dam_break_3d")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_dam_break_3d_smoke(tmp_path):
    summary = tmp_path / "summary.json"
    proc = run_script("dam_break_3d", tmp_path, "--dx", "0.08", "--max-steps", "20",
                      "--pfreq", "10", "--json", str(summary))
    assert proc.returncode == 0, proc.stderr[-3000:]
    files = io.get_files(str(tmp_path), "dam_break_3d")
    assert len(files) == 3  # the start, step 10, step 20
    first, last = (io.load(f)["arrays"] for f in (files[0], files[-1]))
    assert np.sum(last["fluid"].m) == np.sum(first["fluid"].m)
    assert np.max(np.abs(last["fluid"].w)) > 0  # the column starts to fall
    np.testing.assert_array_equal(last["boundary"].z, first["boundary"].z)
    # the sensors were recorded during the run, every millisecond
    series = read_probes(str(tmp_path))
    assert series.names == [f"P{i}" for i in range(1, 9)] + [f"H{i}" for i in range(1, 5)]
    assert len(series.t) >= 3 and np.all(np.diff(series.t) > 0)
    assert np.all(np.abs(series["H4"] - 0.55) < 0.04)  # inside the column
    assert np.all(series["H1"] == 0.0) and np.all(np.isnan(series["P1"]))  # still dry
    out = proc.stdout
    assert "P1 arrival" in out and "fluid particles through a wall or into the box: 0" in out
    assert "beside the tank, thrown over a wall's top: 0" in out
    assert "leading edge: H1" in out  # recorded during the run
    # what has not happened yet reads "not reached", never nan (JSON null)
    assert "P1     not reached" in out and "H2 (0.992 m) not reached" in out
    assert not re.search(r"\bnan\b", out)
    assert os.path.exists(tmp_path / "probes.png")
    info = json.load(open(summary))
    assert info["scene"] == "dam_break_3d" and info["steps"] == 20 and info["nprocs"] == 1
    assert info["outside_tank"] == info["over_wall"] == info["left_domain"] == 0
    assert info["goals"]["P1_arrival"] is None and info["front_arrival"]["H2"] is None
    assert "that left the domain (removed from the run" in out
    assert all(math.isfinite(info["sensors"][h]["psph"]["rms"]) for h in ("H1", "H4"))
    assert "water heights' RMS error" in out and "P1's first peak averaged over" in out
    assert set(info["sensors"]["P1"]["psph"]["first_peak_windowed"]) == \
        {"1 ms", "5 ms", "10 ms", "20 ms", "50 ms"}
    assert info["sensors"]["P1"]["experiment"]["arrival"] == pytest.approx(0.394, abs=0.01)
    run_report = (tmp_path / "sensors.txt").read_text()
    # --post-process of the output gives the run's figures again (from the
    # probe series file and the last output, which keeps the leading edge's
    # arrivals), its report line for line, and --compare draws another run
    again = tmp_path / "again.json"
    proc = run_script("dam_break_3d", tmp_path, "--post-process", str(tmp_path), "--json",
                      str(again), "--compare", f"same run={tmp_path}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    redone = json.load(open(again))
    for key in ("steps", "t", "particles", "outside_tank", "nprocs", "dx", "wall"):
        assert redone[key] == info[key], key
    for name, figures in info["sensors"].items():
        for k, v in figures["psph"].items():
            w = redone["sensors"][name]["psph"][k]
            pairs = [(v[x], w[x]) for x in v] if isinstance(v, dict) else [(v, w)]
            for a, b in pairs:
                assert (a is None and b is None) or b == pytest.approx(a, rel=1e-9), (name, k)
    assert (tmp_path / "sensors.txt").read_text() == run_report
    assert not os.path.exists(tmp_path / "sensors_post.txt")
    # (20 steps reach no gauge: the last output keeps four NaN)
    assert redone["front_arrival"] == info["front_arrival"] == dict.fromkeys(
        ("H1", "H2", "H3", "box"))
    kept = io.load(files[-1])["arrays"]["fluid"].constants["front_arrival"]
    assert kept.shape == (4,) and np.all(np.isnan(kept))
    # A run made when --alpha's default was another value (its command line
    # silent about it) is reported with the viscosity its output recorded.
    info_file = tmp_path / "dam_break_3d.info"
    run_info = json.load(open(info_file))
    params = io.load(files[-1])["parameters"]
    assert params["alpha"] == info["alpha"] == 0.25
    with h5py.File(files[-1], "r+") as f:
        f.attrs["parameters"] = json.dumps({**params, "alpha": 0.1, "xsph_eps": 0.5})
        # (and spray that left the open tank, removed from the run: its count;
        # two particles beside the tank, one of which went over the wall's
        # top as the run recorded, the other through the wall)
        f["solver_data"].attrs["removed_fluid"] = 2
        fluid = f["particles/fluid/arrays"]
        gid, y = fluid["gid"][:2], fluid["y"][:2]
        fluid["y"][:2] = [-0.5, -0.5]
        constants = f["particles/fluid/constants"]
        assert constants["over_wall_gids"].size == 0  # (none in the run)
        del constants["over_wall_gids"]
        constants["over_wall_gids"] = np.array([gid[1]], dtype=np.int64)
        del constants["front_arrival"]  # (the water at H2 at 0.3 s)
        constants["front_arrival"] = np.array([np.nan, 0.3, np.nan, np.nan])
    proc = run_script("dam_break_3d", tmp_path, "--post-process", str(info_file), "--json",
                      str(again), "--no-plot")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "--dx" in run_info["args"] and "--alpha" not in run_info["args"]
    redone = json.load(open(again))
    assert redone["alpha"] == redone["wall_alpha"] == 0.1 and redone["xsph_eps"] == 0.5
    assert redone["left_domain"] == 2 and "open tank's walls): 2" in proc.stdout
    assert redone["over_wall"] == 1 and redone["outside_tank"] == 1, y
    assert redone["front_arrival"]["H2"] == 0.3 and "H2 (0.992 m) at 0.300 s" in proc.stdout
    # An output from before the arrivals were kept: the run's richer report
    # is kept, and this one goes beside it.
    report = (tmp_path / "sensors.txt").read_text()
    with h5py.File(files[-1], "r+") as f:
        del f["particles/fluid/constants/front_arrival"]
    proc = run_script("dam_break_3d", tmp_path, "--post-process", str(info_file), "--json",
                      str(again), "--no-plot")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert set(json.load(open(again))["front_arrival"].values()) == {None}
    assert (tmp_path / "sensors.txt").read_text() == report
    post_report = (tmp_path / "sensors_post.txt").read_text()
    assert "leading edge: not recorded" in post_report and "open tank's walls): 2" in post_report
    assert "kept the run's sensors.txt" in proc.stdout
    with h5py.File(files[-1], "r+") as f:  # (for the restart below)
        f["particles/fluid/constants"]["front_arrival"] = np.array([np.nan, 0.3, np.nan, np.nan])
    assert info["xsph_eps"] == 0.0
    # The Slurm batch script, submitted again after a time limit, restarts
    # from the newest output, with the launcher it finds on PATH (an srun
    # here that records its command and runs it on this one process).
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    srun = bin_dir / "srun"
    srun.write_text('#!/bin/sh\necho "$@" > "$SRUN_LOG"\nexec "$@"\n')
    srun.chmod(0o755)
    env = {k: v for k, v in os.environ.items() if not k.startswith("SLURM")}
    env.update(PATH=f"{bin_dir}{os.pathsep}{env['PATH']}", PSPH_RUN_DIR=str(tmp_path),
               PSPH_VENV=sys.prefix, SRUN_LOG=str(tmp_path / "srun.log"),
               PYTHONPATH=os.pathsep.join(p for p in (ROOT, env.get("PYTHONPATH")) if p))
    proc = subprocess.run(["bash", os.path.join(ROOT, "scripts", "slurm_dam_break_3d.sh"),
                           "--dx", "0.08", "--max-steps", "22", "-q"], env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"restarting from {files[-1]}" in proc.stdout
    launched = (tmp_path / "srun.log").read_text().split()
    assert launched[1:4] == [os.path.join("examples", "dam_break_3d.py"), "-d", str(tmp_path)]
    assert launched[launched.index("--restart") + 1] == files[-1]
    after = io.get_files(str(tmp_path), "dam_break_3d")[-1]
    assert io.load(after)["solver_data"]["iteration"] == 22
    # (the arrivals the restart's file kept)
    kept = io.load(after)["arrays"]["fluid"].constants["front_arrival"]
    np.testing.assert_array_equal(kept, [np.nan, 0.3, np.nan, np.nan])
    # A restart from an output from before the arrivals were kept, with the
    # water's leading edge already past H3 (a particle moved there): H3 was
    # reached before the file's time, not at the restart, and the new
    # output keeps it so
    t_file = io.load(after)["solver_data"]["t"]
    with h5py.File(after, "r+") as f:
        del f["particles/fluid/constants/front_arrival"]
        del f["particles/fluid/constants/front_arrival_before"]
        f["particles/fluid/arrays"]["x"][0] = 1.45
    old_file = tmp_path / "old.hdf5"
    os.replace(after, old_file)
    proc = run_script("dam_break_3d", tmp_path / "re", "--restart", str(old_file),
                      "--max-steps", "24", "--dx", "0.08", "--json", str(again), "--no-plot")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"H3 (1.488 m) before t = {t_file:.3f} s" in proc.stdout
    assert "H2 (0.992 m) not reached" in proc.stdout
    redone = json.load(open(again))
    assert redone["front_arrival"]["H3"] is None
    assert redone["front_arrival_before"] == {"H3": pytest.approx(t_file)}
    newest = io.load(io.get_files(str(tmp_path / "re"), "dam_break_3d")[-1])["arrays"]["fluid"]
    np.testing.assert_array_equal(newest.constants["front_arrival_before"],
                                  [np.nan, np.nan, t_file, np.nan])


def test_a_crossing_of_a_walls_plane_is_over_or_through_the_wall():
    """Where a particle crossed a wall's plane in a step tells spray thrown
    over the wall's top (falling beside the tank) from water through the
    wall; the count beyond the walls keeps them apart."""
    top = db3d.TANK[2]
    # over the side wall y = 0 (crossing at z = 1.1), through it (z = 0.5),
    # over the end wall x = 3.22 (crossing at z = top + 0.01 on a falling
    # path), inside all along, and outside all along
    x0 = np.array([0.5, 0.5, 3.20, 1.0, 0.5])
    y0 = np.array([0.01, 0.01, 0.5, 0.5, -0.3])
    z0 = np.array([1.12, 0.5, top + 0.03, 0.2, 0.5])
    x1 = np.array([0.5, 0.5, 3.24, 1.1, 0.5])
    y1 = np.array([-0.01, -0.01, 0.5, 0.6, -0.4])
    z1 = np.array([1.08, 0.5, top - 0.01, 0.2, 0.4])
    idx, over = db3d.crossings_over_the_walls((x0, y0, z0), (x1, y1, z1))
    assert idx.tolist() == [0, 1, 2] and over.tolist() == [True, False, True]
    # beyond the walls: spray (recorded over) against a leak
    x, y, z = np.array([0.5, 0.5, 1.0]), np.array([-0.3, -0.3, 0.5]), np.array([0.2, 0.2, 0.2])
    assert db3d.count_outside(x, y, z, 0.02, np.array([True, False, False])) == (1, 1)
    assert db3d.count_outside(x, y, z, 0.02) == (2, 0)


def test_the_scene_matches_the_issue():
    pts = db3d.sensor_points()
    assert pts["P1"] == (0.8245, 0.5, 0.021) and pts["P4"] == (0.8245, 0.5, 0.141)
    assert pts["P5"] == pytest.approx((0.8035, 0.5, 0.161))
    assert pts["P8"] == pytest.approx((0.6835, 0.5, 0.161))
    assert db3d.BOX_Y == pytest.approx((0.2985, 0.7015))
    app = db3d.DamBreak3D(fname="x")
    app._parse(["--dx", "0.05"])
    x, y, z, rho, vol = app.fluid_particles()
    assert x.min() > 1.992 and x.max() < 3.22 and z.max() < 0.55 and y.min() > 0
    # the column's volume and its hydrostatic density
    assert vol * x.size == pytest.approx(1.228 * 1.0 * 0.55)
    assert rho[np.argmin(z)] > rho[np.argmax(z)] > 1000.0
    xb, yb, zb, _, _ = app.wall_particles()
    in_box = ((xb > 0.6635) & (xb < 0.8245) & (yb > 0.2985) & (yb < 0.7015) & (zb > 0)
              & (zb < 0.161))
    assert in_box.sum() > 0
    inside_tank = (xb > 0) & (xb < 3.22) & (yb > 0) & (yb < 1) & (zb > 0)
    assert np.all(in_box == inside_tank)  # only the box stands inside the tank
    # The tank is open at the top: spray thrown over a wall leaves the run
    # when it leaves the domain around the tank (it does not stop the run).
    solver = app.create_solver()
    assert solver.out_of_bounds == "remove" and solver.bounded_arrays == ["fluid"]
    # the tank, and the water-height gauges H1-H4 at mid-width (H4 in the column)
    assert db3d.TANK == (3.22, 1.0, 1.0) and db3d.COLUMN_X == (1.992, 3.22)
    gauges = {p.name: p for p in app.create_probes().probes if p.name.startswith("H")}
    assert {n: g.position for n, g in gauges.items()} == {
        "H1": (0.496, 0.5), "H2": (0.992, 0.5), "H3": (1.488, 0.5), "H4": (2.638, 0.5)}
    assert all((g.bottom, g.top) == (0.0, 1.0) for g in gauges.values())
    assert db3d.PLOTTED == ("P1", "P3", "P5", "H1", "H2", "H3", "H4")


def test_only_the_walls_under_and_beside_the_column_start_under_pressure():
    """The floor in front of the column's face starts at rest density (a row
    0.04 m ahead of it started at the column's hydrostatic density)."""
    app = db3d.DamBreak3D(fname="x")
    app._parse([])  # the default dx = 0.04
    x, y, z, rho, _ = app.wall_particles()
    ahead = x < 1.992
    assert np.all(rho[ahead] == 1000.0)
    under = (x > 1.992) & (x < 3.22) & (z < 0)
    np.testing.assert_allclose(rho[under], app.hydrostatic_density(z[under]))
    assert rho[under].min() > 1000.0


def test_sensors_average_over_a_face_on_request(capsys):
    """--sensor-diameter: P1-P4 average over a disc on the box's face towards
    the water, P5-P8 over one on its top; a face that would reach below the
    floor is refused."""
    app = db3d.DamBreak3D(fname="x")
    app._parse(["--sensor-diameter", "0.04"])
    probes = {p.name: p for p in app.create_probes().probes}
    p1, p5 = probes["P1"].points(3), probes["P5"].points(3)
    assert len(p1) > 1 and np.all(p1[:, 0] == 0.8245)   # in the face's plane
    assert np.ptp(p1[:, 2]) == pytest.approx(0.04, rel=0.2) and p1[:, 2].min() > 0
    assert np.all(p5[:, 2] == 0.161) and np.ptp(p5[:, 0]) > 0.02
    point = db3d.DamBreak3D(fname="x")
    point._parse([])
    assert len({p.name: p for p in point.create_probes().probes}["P1"].points(3)) == 1
    with usage_error(capsys, "--sensor-diameter"):
        db3d.DamBreak3D(fname="x")._parse(["--sensor-diameter", "0.05"])


def test_shares_make_the_serial_scene_in_order():
    from psph.solver.share import Share

    app = db3d.DamBreak3D(fname="x")
    app._parse(["--dx", "0.08"])
    whole = app.create_particles_share(Share())
    for size in (2, 3):
        parts = [app.create_particles_share(Share(r, size)) for r in range(size)]
        for k, pa in enumerate(whole):
            for prop in ("x", "y", "z", "rho", "m"):
                joined = np.concatenate([p[k].get(prop) for p in parts])
                np.testing.assert_array_equal(joined, pa.get(prop), err_msg=f"{pa.name}.{prop}")
        # each rank holds about its part, not the whole scene
        sizes = [sum(pa.get_number_of_particles() for pa in p) for p in parts]
        total = sum(pa.get_number_of_particles() for pa in whole)
        assert sum(sizes) == total and max(sizes) < 0.75 * total


def test_a_sensor_is_dry_below_a_tenth_of_what_water_could_fill():
    from psph.base.kernels import WendlandQuintic

    kernel, h = WendlandQuintic(dim=3), 0.026
    assert db3d.open_fraction((1.5, 0.5, 0.5), kernel, h) == 1.0  # in the open tank
    # on a face (the support's midpoint cells lie on either side of it): half
    assert db3d.open_fraction((db3d.BOX_X[1], 0.5, 0.08), kernel, h) == pytest.approx(0.5)
    # P1, 0.021 m above the floor, has less: the floor cuts its support too
    p1 = db3d.open_fraction(db3d.sensor_points()["P1"], kernel, 0.052)
    assert 0.25 < p1 < 0.45


def test_adami_walls_are_the_2d_dam_breaks_in_3d(capsys):
    """``--wall adami`` gives dam_break.py's Adami walls with gravity along
    z, the walls among the density diffusion's sources, and the artificial
    viscosity against them through free-slip ghost velocities (it damps
    only the motion towards a wall) (the default); dynamic boundary
    particles push by pressure only."""
    def equations(*args):
        app = db3d.DamBreak3D(fname="x")
        app._parse(["--dx", "0.08", *args])
        return [(type(e).__name__, e.sources, getattr(e, "gz", None))
                for g in app.create_equations() for e in g.equations]

    adami = equations("--wall", "adami")
    assert ("SolidWallPressureBC", ["fluid"], -db3d.G) in adami
    assert ("DensityDiffusion", ["fluid", "boundary"], None) in adami
    assert ("MomentumEquation", ["fluid"], -db3d.G) in adami
    assert "ClampWallPressure" in str(adami) and "TaitEOSNoTension" in str(adami)
    assert "SolidWallArtificialViscosity" in str(adami)
    assert "SetFreeSlipWallVelocity" in str(adami)
    assert "SetWallVelocity'" in str(equations("--wall", "adami", "--slip", "no"))
    pressure_only = str(equations("--wall", "adami", "--wall-alpha", "0"))
    assert "SolidWallArtificialViscosity" not in pressure_only
    assert "WallVelocity" not in pressure_only
    dynamic = equations("--wall", "dynamic")
    assert str(equations()) == str(adami)  # Adami walls are the default
    assert "TaitEOSHGCorrection" in str(dynamic) and "SolidWallPressureBC" not in str(dynamic)
    assert [e for e in dynamic if e[0] == "MomentumEquation"] == [
        ("MomentumEquation", ["fluid"], -db3d.G), ("MomentumEquation", ["boundary"], 0.0)]
    with usage_error(capsys, "tensile-correction"):
        equations("--wall", "adami", "--tensile-correction")
    # --diffusion fourtakas: the hydrostatic correction, same sources, gravity along z
    fourtakas = equations("--diffusion", "fourtakas")
    assert ("DensityDiffusionFourtakas", ["fluid", "boundary"], -db3d.G) in fourtakas
    assert "'DensityDiffusion'" not in str(fourtakas)
    assert [("DensityDiffusion", e[1], None) if e[0] == "DensityDiffusionFourtakas" else e
            for e in fourtakas] == adami  # nothing else changes
    with usage_error(capsys, "--diffusion fourtakas"):
        equations("--wall", "dynamic", "--diffusion", "fourtakas")


def test_no_xsph_with_adami_walls(capsys):
    """XSPH is off with Adami walls and PySPH's 0.5 with dynamic walls
    (their physics, which bench_3d compares with PySPH); --xsph-eps wins."""
    def eps(*args):
        app = db3d.DamBreak3D(fname="x")
        app._parse(["--dx", "0.08", *args])
        return [e.eps for g in app.create_equations() for e in g.equations
                if type(e).__name__ == "XSPHCorrection"]

    assert eps() == [0.0]
    assert eps("--wall", "dynamic") == [0.5]
    assert eps("--xsph-eps", "0.5") == [0.5]
    with usage_error(capsys, "--xsph-eps"):
        eps("--xsph-eps", "2")


def test_the_artificial_viscosity_reaches_the_equations(capsys):
    """alpha (default 0.25) acts between fluid particles and, with Adami
    walls, against the walls through the ghost velocities; dynamic walls
    push by pressure only; a negative alpha is refused."""
    def alphas(*args):
        app = db3d.DamBreak3D(fname="x")
        app._parse(["--dx", "0.08", *args])
        return app.options.alpha, app.wall_alpha, {
            (type(e).__name__, tuple(e.sources)): e.alpha for g in app.create_equations()
            for e in g.equations
            if type(e).__name__ in ("MomentumEquation", "SolidWallArtificialViscosity")}

    # (with Adami walls the fluid's momentum equation against the walls has
    # their pressure only: the viscosity against them is the ghost velocities')
    assert alphas() == (0.25, 0.25, {("MomentumEquation", ("fluid",)): 0.25,
                                     ("MomentumEquation", ("boundary",)): 0.0,
                                     ("SolidWallArtificialViscosity", ("boundary",)): 0.25})
    assert alphas("--wall", "dynamic") == (0.25, 0.0, {("MomentumEquation", ("fluid",)): 0.25,
                                                       ("MomentumEquation", ("boundary",)): 0.0})
    assert alphas("--alpha", "0.1")[2][("SolidWallArtificialViscosity", ("boundary",))] == 0.1
    with usage_error(capsys, "--alpha"):
        alphas("--alpha", "-1")


def test_dynamic_walls_clamp_the_density_the_step_integrates():
    """Dynamic walls' density never falls below rho0 in the time step either
    (the deficit left by water moving off the box let the next water sink
    into it); ``--no-clamp`` gives the plain boundary step."""
    def boundary_stepper(*args):
        app = db3d.DamBreak3D(fname="x")
        app._parse(["--dx", "0.08", *args])
        return app.create_solver().integrator.steppers.get("boundary")

    assert repr(boundary_stepper("--wall", "dynamic")) == \
        "WCSPHClampedBoundaryStep(rho_ref=1000.0)"
    assert repr(boundary_stepper("--wall", "dynamic", "--no-clamp")) == "WCSPHBoundaryStep()"
    assert boundary_stepper() is None  # the default Adami walls do not move


def test_wall_normals_point_into_the_water():
    n = db3d.wall_normals(np.array([-0.02, 3.24, 0.8045, 0.7, 0.8045]),
                          np.array([0.5, 0.5, 0.5, 0.5, 0.3185]),
                          np.array([0.5, -0.02, 0.08, 0.141, 0.141]))
    s = 1 / np.sqrt(3)
    np.testing.assert_allclose(n, [[1, 0, 0], [-np.sqrt(0.5), 0, np.sqrt(0.5)],
                                   [1, 0, 0], [0, 0, 1], [s, -s, s]], atol=1e-12)
    # Half-way between the box's front and back faces (its middle plane, as
    # at some spacings), and at its centre: a unit normal still.
    mid_x = 0.5 * (db3d.BOX_X[0] + db3d.BOX_X[1])
    mid_y = 0.5 * (db3d.BOX_Y[0] + db3d.BOX_Y[1])
    n = db3d.wall_normals(np.array([mid_x, mid_x]), np.array([0.45, mid_y]),
                          np.array([0.05, 0.05]))
    np.testing.assert_allclose(n, [[1, 0, 0], [1, 0, 0]], atol=1e-12)
    # Every wall particle of the scene at a coarse spacing has one.
    app = db3d.DamBreak3D(fname="x")
    app._parse(["--dx", "0.06"])
    x, y, z, _, _ = app.wall_particles(None)
    assert np.allclose(np.linalg.norm(db3d.wall_normals(x, y, z), axis=1), 1.0)


def test_experiment_figures():
    exp = db3d.load_experiment()
    assert exp["t"][-1] > 6.0
    p1 = db3d.sensor_figures(exp["t"], exp["P1"], "P1")
    # the issue's 0.40 s and 11.2 kPa
    assert p1["arrival"] == pytest.approx(0.40, abs=0.01)
    assert p1["first_peak"] == pytest.approx(11.2e3, rel=0.01)
    # the mean over the 0.1 s after the arrival: the first impact's impulse
    w = (exp["t"] >= p1["arrival"]) & (exp["t"] <= p1["arrival"] + 0.1)
    assert p1["impact_mean"] == pytest.approx(np.mean(exp["P1"][w]), rel=0.02)
    assert 0.5 * p1["first_peak"] < p1["impact_mean"] < p1["first_peak"]
    h4 = db3d.sensor_figures(exp["t"], exp["H4"], "H4")
    assert math.isnan(h4["arrival"]) and h4["peak"] == pytest.approx(0.55, abs=0.01)
    # RMS against itself is zero; against a copy 1 cm higher it is 1 cm
    t, h = exp["t"], exp["H2"]
    assert db3d.rms_against(t, h, t, h, 6.0) == 0.0
    assert db3d.rms_against(t, h, t, h + 0.01, 6.0) == pytest.approx(0.01)


def test_the_first_peak_averaged_over_a_window():
    """A 10 ms pulse of 30 sampled every millisecond reads 30 over 1 ms and
    half of it over 20 ms; the experiment's P1 over 10 ms is about 10 kPa."""
    t = np.arange(0.0, 1.0, 1e-3)
    v = np.where((t >= 0.5) & (t < 0.51), 30.0, 0.0)
    assert db3d.windowed_first_peak(t, v, 0.5, 1e-3) == pytest.approx(30.0, rel=1e-6)
    assert db3d.windowed_first_peak(t, v, 0.5, 20e-3) == pytest.approx(15.0, rel=0.06)
    assert math.isnan(db3d.windowed_first_peak(t, v, math.nan, 1e-3))
    exp = db3d.load_experiment()
    arrival = db3d.sensor_figures(exp["t"], exp["P1"], "P1")["arrival"]
    assert db3d.windowed_first_peak(exp["t"], exp["P1"], arrival, 10e-3) == \
        pytest.approx(10.1e3, rel=0.01)


def test_dam_break_3d_rejects_bad_dx(tmp_path):
    proc = run_script("dam_break_3d", tmp_path, "--dx", "0.5", "--max-steps", "1")
    assert proc.returncode != 0 and "--dx" in proc.stderr


def _moving_fluid(path, gid=0, start_of_step=True):
    """A fluid of one particle (``gid``) and the scene's record of it along
    ``path`` (a step from each point to the next): the counts after it.
    ``start_of_step``: the stepper keeps x0, y0, z0 (else the scene keeps
    the position at its previous record)."""
    from types import SimpleNamespace

    from psph.base.utils import get_particle_array

    scene = db3d.DamBreak3D(fname="dam_break_3d")
    scene.dx, scene.history = 0.02, []
    start = path[0]
    fluid = get_particle_array(name="fluid", x=[start[0]], y=[start[1]], z=[start[2]],
                               additional_props=["x0", "y0", "z0"] if start_of_step else [])
    fluid.gid[:] = gid
    scene.particles = [fluid]
    if not start_of_step:
        assert db3d.crossing_start(fluid) == db3d.RECORDED_AT  # as setup() does
    for step, (a, b) in enumerate(zip(path[:-1], path[1:]), start=1):
        if start_of_step:
            fluid.x0[:], fluid.y0[:], fluid.z0[:] = a
        fluid.x[:], fluid.y[:], fluid.z[:] = b
        scene.record(SimpleNamespace(t=1e-3 * step, iteration=step))
    return scene, scene.fluid_outside()


@pytest.mark.parametrize("start_of_step", [True, False])
def test_spray_and_leaks_are_told_apart_with_or_without_the_steppers_start(start_of_step):
    """Over the side wall's top and down beside the tank: spray; through it
    low down: a leak; with a stepper that keeps no x0, y0, z0 the scene's
    own record of the previous position decides (it counted both as leaks)."""
    top = db3d.TANK[2]
    over = [(0.5, 0.05, top - 0.05), (0.5, 0.01, top + 0.03), (0.5, -0.02, top + 0.01),
            (0.5, -0.2, 0.3)]
    through = [(0.5, 0.05, 0.3), (0.5, 0.01, 0.3), (0.5, -0.02, 0.3), (0.5, -0.2, 0.3)]
    assert _moving_fluid(over, start_of_step=start_of_step)[1] == (0, 1)
    assert _moving_fluid(through, start_of_step=start_of_step)[1] == (1, 0)


def test_spray_that_hugged_the_wall_before_going_over_its_top_is_not_a_leak():
    """Water running up the end wall may lie a little (under dx/2) beyond
    the wall's plane before it goes over the top: that is not beyond the
    tank (the count allows dx/2) and must not be taken for a crossing below
    the top (it was counted a leak)."""
    dx, top, end = 0.02, db3d.TANK[2], db3d.TANK[0]
    hugging = [(end - 0.1 * dx, 0.5, 0.9), (end + 0.25 * dx, 0.5, 0.95),
               (end + 0.25 * dx, 0.5, top + 0.05), (end + 2 * dx, 0.5, top + 0.02),
               (end + 4 * dx, 0.5, 0.5)]
    assert _moving_fluid(hugging)[1] == (0, 1)
    # through the wall, along the same path low down: a leak
    low = [(x, y, z - 0.6) for x, y, z in hugging[:-1]] + [(end + 4 * dx, 0.5, 0.1)]
    assert _moving_fluid(low)[1] == (1, 0)
