"""The dam break example runs as a smoke test (a few steps) and post-processes."""

import json
import os

import numpy as np
from example_helpers import run_example as run_script

from psph.solver import io


def run_example(tmp_path, *args):
    return run_script("dam_break", tmp_path, *args)


def test_dam_break_smoke(tmp_path):
    proc = run_example(tmp_path, "--max-steps", "30", "--pfreq", "10", "--dx", "0.05",
                       "--json", str(tmp_path / "summary.json"))
    assert proc.returncode == 0, proc.stderr
    files = io.get_files(str(tmp_path), "dam_break")
    assert len(files) >= 4  # initial + every 10 steps
    first = io.load(files[0])["arrays"]
    last = io.load(files[-1])["arrays"]
    fluid0, fluid = first["fluid"], last["fluid"]
    # Mass is conserved exactly and no particle is lost.
    assert fluid.get_number_of_particles() == fluid0.get_number_of_particles()
    assert np.sum(fluid.m) == np.sum(fluid0.m)
    # The column starts to collapse: particles move, walls do not.
    assert np.max(np.abs(fluid.v)) > 0
    np.testing.assert_array_equal(last["boundary"].x, first["boundary"].x)
    # The post-processing wrote the surge-front table and plot.
    assert os.path.exists(tmp_path / "surge_front.txt")
    assert os.path.exists(tmp_path / "surge_front.png")
    assert "RMS deviation" in proc.stdout
    assert "outside the tank (most at any output): 0" in proc.stdout
    summary = json.load(open(tmp_path / "summary.json"))
    assert summary["scene"] == "dam_break" and summary["steps"] == 30
    assert summary["outside_tank"] == 0
    info = json.load(open(tmp_path / "dam_break.info"))
    assert info["iterations"] == 30
    assert os.path.exists(tmp_path / "dam_break.xdmf")

    # --post-process DIR recomputes the front from the output files: the
    # same report and summary as the run's (its --json is this command's)
    report = (tmp_path / "surge_front.txt").read_text()
    os.remove(tmp_path / "surge_front.txt")
    proc = run_script("dam_break", tmp_path / "elsewhere", "--post-process", str(tmp_path),
                      "--json", str(tmp_path / "post.json"), "--no-plot")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "surge_front.txt").read_text() == report
    assert json.load(open(tmp_path / "post.json")) == summary
    assert not (tmp_path / "elsewhere").exists()
    # the kernel is the run's (--kernel, on the command line its info keeps),
    # not the scene's default
    info["args"] += ["--kernel", "CubicSpline"]
    with open(tmp_path / "dam_break.info", "w") as fh:
        json.dump(info, fh)
    proc = run_script("dam_break", tmp_path / "elsewhere", "--post-process", str(tmp_path),
                      "--json", str(tmp_path / "post.json"), "--no-plot")
    assert proc.returncode == 0, proc.stderr
    assert json.load(open(tmp_path / "post.json"))["kernel"] == "CubicSpline"


def test_dam_break_post_process_of_a_directory_without_a_run_says_so(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    proc = run_script("dam_break", tmp_path / "out", "--post-process", str(tmp_path))
    assert proc.returncode != 0
    assert f"no .info file in {str(tmp_path)!r}" in proc.stderr
    assert sorted(os.listdir(tmp_path)) == ["notes.txt"]


def test_dam_break_rejects_bad_dx(tmp_path):
    proc = run_example(tmp_path, "--dx", "-1", "--max-steps", "1")
    assert proc.returncode != 0
    assert "--dx" in proc.stderr


def test_print_source_plans_without_compiling(tmp_path, monkeypatch):
    """--print-source prints the module (with --openmp, the OpenMP one)
    and compiles nothing: the compile cache stays empty."""
    cache = tmp_path / "cache"
    cache.mkdir()
    monkeypatch.setenv("PSPH_CACHE_DIR", str(cache))
    proc = run_script("dam_break", tmp_path / "out", "--print-source", "--openmp",
                      "--no-plot")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "cdef class Runner" in proc.stdout and "prange(" in proc.stdout
    assert not any(cache.rglob("*")), sorted(cache.rglob("*"))


def test_the_scenes_share_their_wall_options_with_their_own_defaults():
    """``add_wall_options`` gives the three dam breaks ``--wall``,
    ``--slip`` and ``--clamp/--no-clamp``, each with the scene's defaults."""
    from example_helpers import load_example

    def options(module, cls, *args):
        app = getattr(load_example(module), cls)(fname="x")
        app._parse(list(args))
        app.consume_user_options()  # the K&O scene's --clamp depends on --wall
        o = app.options
        return o.wall, o.slip, o.clamp, getattr(o, "wall_diffusion", None)

    assert options("dam_break", "DamBreak2D") == ("adami", "no", True, True)
    assert options("dam_break", "DamBreak2D", "--no-clamp", "--no-wall-diffusion") == \
        ("adami", "no", False, False)
    assert options("dam_break_lobovsky", "DamBreakLobovsky") == ("adami", "free", True, None)
    assert options("dam_break_lobovsky", "DamBreakLobovsky", "--no-clamp")[2] is False
    assert options("dam_break_lobovsky", "DamBreakLobovsky", "--wall", "dynamic")[2] is False
    assert options("dam_break", "DamBreak2D", "--wall", "dynamic")[2] is False
    assert options("dam_break_3d", "DamBreak3D") == ("adami", "free", True, None)
    assert options("dam_break_3d", "DamBreak3D", "--wall", "adami", "--slip", "no")[:2] == \
        ("adami", "no")


def test_2d_dynamic_walls_clamp_the_density_the_step_integrates():
    """With ``--clamp`` and the Hughes-Graham correction the 2D scenes'
    dynamic walls integrate a density that never falls below rho0, as the
    3D scene's do; by default (or with walls that may pull) they keep
    PySPH's plain boundary step, which the scheme example and the C
    reference match bit for bit."""
    from example_helpers import load_example

    def boundary_stepper(module, cls, *args):
        app = getattr(load_example(module), cls)(fname="x")
        app._parse(list(args))
        app.consume_user_options()
        return repr(app.create_solver().integrator.steppers.get("boundary"))

    clamped, plain = "WCSPHClampedBoundaryStep(rho_ref=1000.0)", "WCSPHBoundaryStep()"
    assert boundary_stepper("dam_break", "DamBreak2D", "--wall", "dynamic") == plain
    assert boundary_stepper("dam_break", "DamBreak2D", "--wall", "dynamic",
                            "--clamp") == clamped
    assert boundary_stepper("dam_break", "DamBreak2D", "--wall", "dynamic", "--clamp",
                            "--no-hg-correction") == plain
    assert boundary_stepper("dam_break", "DamBreak2D") == "None"  # Adami walls do not move
    assert boundary_stepper("dam_break_lobovsky", "DamBreakLobovsky", "--wall",
                            "dynamic") == plain
    assert boundary_stepper("dam_break_lobovsky", "DamBreakLobovsky", "--wall", "dynamic",
                            "--clamp") == clamped


def test_the_front_is_compared_only_where_the_files_reach():
    """A run restarted into a new directory has files from its restart on:
    the experiment's earlier times are left out of the table and the RMS
    (they were compared with the first file's front, which np.interp holds
    constant before it)."""
    from example_helpers import load_example

    db = load_example("dam_break")
    t_exp, z_exp = db.load_experiment()
    ts = np.array([t_exp[2], t_exp[-1]])
    fronts = np.interp(ts, t_exp, z_exp) + 0.05
    lines, devs, rms = db.compare_with_experiment(ts, fronts)
    assert len(devs) == len(t_exp) - 2 and rms > 0
    assert not any(line.startswith(f"{t_exp[0]:6.3f} ") for line in lines[1:-1])
    # from the start: every time
    _, devs, _ = db.compare_with_experiment(np.array([0.0, t_exp[-1]]),
                                            np.array([1.0, 2.0]))
    assert len(devs) == len(t_exp)


def test_a_restarted_part_says_its_steps_and_the_runs_and_why_no_front_rms(tmp_path):
    """A 40-step part restarted from iteration 40 into a new directory said
    steps=80 and front RMS nan: its outputs hold no experimental time."""
    first, second = tmp_path / "first", tmp_path / "second"
    proc = run_example(first, "--max-steps", "40", "--dx", "0.05", "--no-plot")
    assert proc.returncode == 0, proc.stderr
    assert "steps=40 ranks=1" in proc.stdout  # no restart: no note
    restart = io.get_files(str(first), "dam_break")[-1]
    proc = run_example(second, "--max-steps", "80", "--dx", "0.05", "--no-plot",
                       "--restart", restart, "--json", str(tmp_path / "part.json"))
    assert proc.returncode == 0, proc.stderr
    summary_line = [ln for ln in proc.stdout.splitlines() if ln.startswith("dam_break dx=")]
    (line,) = summary_line
    assert " steps=40 (the restarted part; 80 in all) " in line, line
    assert "nan" not in proc.stdout, proc.stdout
    assert "front RMS from K&O: none (no experimental time within the outputs, T = " in line
    assert "surge front: no deviation from Koshizuka & Oka: none of their times" in proc.stdout
    summary = json.load(open(tmp_path / "part.json"))
    assert summary["steps"] == 80 and summary["steps_part"] == 40
    assert summary["front_rms"] is None and summary["front_compared"] == 0
    # --post-process of the part's directory: the same line, from its info file
    proc = run_script("dam_break", tmp_path / "elsewhere", "--post-process", str(second),
                      "--no-plot")
    assert proc.returncode == 0, proc.stderr
    assert line in proc.stdout.splitlines(), proc.stdout


def test_the_split_passes_are_compiled_only_for_overlap_halo(tmp_path):
    """With Adami walls, the fluid's pass that the walls' refresh completes
    inside has its two parts (``pass_<i>_pairs``, ``pass_<i>_rest``) in the
    module only with --overlap-halo, which alone uses them: without it
    they were compiled too (+6 % source, a slower first start)."""
    import re

    sources = {}
    for overlap in (False, True):
        proc = run_script("dam_break", tmp_path / f"out{overlap}", "--print-source",
                          "--no-plot", "--dx", "0.05",
                          *(["--overlap-halo"] if overlap else []))
        assert proc.returncode == 0, proc.stderr[-2000:]
        sources[overlap] = proc.stdout
    split = re.compile(r"def (pass_\d+)_(pairs|rest)\(")
    assert not split.findall(sources[False])
    found = split.findall(sources[True])
    assert sorted(part for _, part in found) == ["pairs", "rest"], found
    assert f"def {found[0][0]}(" in sources[False]  # the whole pass, in both
