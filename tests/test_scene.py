"""Tests of psph.solver.scene.Scene: the validation scenes' bookkeeping."""

import argparse
import json
import os

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from example_helpers import EXAMPLES, load_example  # noqa: E402

from psph.solver.application import UndeclaredProductWarning  # noqa: E402
from psph.solver.scene import Scene  # noqa: E402


def test_options_report_and_json(tmp_path, capsys):
    parser = argparse.ArgumentParser()
    scene = Scene()
    scene.add_user_options(parser.add_argument_group("scene"))
    opts = parser.parse_args(["--json", str(tmp_path / "s.json"), "--no-plot"])
    assert opts.no_plot and opts.json.endswith("s.json")
    scene.options = opts
    scene.report({"scene": "x", "error": 0.25}, "x: error 0.25")
    assert capsys.readouterr().out == "x: error 0.25\n"
    assert json.loads((tmp_path / "s.json").read_text()) == {"scene": "x", "error": 0.25}
    # NaN and infinite figures become null (JSON has no NaN), nested too.
    scene.report({"a": float("nan"), "b": {"c": [1.0, float("inf")]}}, "x")
    text = (tmp_path / "s.json").read_text()
    assert "NaN" not in text and json.loads(text) == {"a": None, "b": {"c": [1.0, None]}}
    capsys.readouterr()
    # Without --json only the line is printed.
    scene.options = parser.parse_args([])
    (tmp_path / "s.json").unlink()
    scene.report({"scene": "x"}, "x")
    assert capsys.readouterr().out == "x\n" and not (tmp_path / "s.json").exists()


class _Plotting(Scene):
    products = ("plot.png", "front_*.csv")


def test_save_figure_writes_into_the_output_directory(tmp_path):
    scene = _Plotting()
    scene.output_dir = str(tmp_path / "out")
    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    path = scene.save_figure(fig, "plot.png")
    assert path == str(tmp_path / "out" / "plot.png")
    assert (tmp_path / "out" / "plot.png").stat().st_size > 1000
    assert not plt.fignum_exists(fig.number)


def test_a_product_the_scene_does_not_declare_is_written_with_a_warning(tmp_path):
    """A product file should be declared (a new run sets aside only those), by
    name or pattern; an undeclared one is still written (a long run's figure
    is not lost), with a warning that names the file and says where to add
    it (the suite makes that warning an error, pyproject.toml)."""
    scene = _Plotting()
    scene.output_dir = str(tmp_path / "out")
    assert scene.product_path("front_2.csv") == str(tmp_path / "out" / "front_2.csv")
    fig, _ = plt.subplots()
    with pytest.warns(UndeclaredProductWarning,
                      match=r"'other.png' is not among the scene's products "
                            r"\['plot.png', 'front_\*.csv'\].*'products'"):
        path = scene.save_figure(fig, "other.png")
    assert path == str(tmp_path / "out" / "other.png")
    assert (tmp_path / "out" / "other.png").stat().st_size > 1000
    assert not plt.fignum_exists(fig.number)


class _Recording(Scene):
    def record(self, solver):
        self.history.append(solver.t)


class _Silent(Scene):
    pass


class _FakeSolver:
    def __init__(self):
        self.post_step_callbacks = []
        self.pre_step_callbacks = []

    def add_post_step_callback(self, cb):
        self.post_step_callbacks.append(cb)

    def add_pre_step_callback(self, cb):
        self.pre_step_callbacks.append(cb)


def test_post_step_callback_only_when_the_scene_records():
    """A scene that records nothing adds no post-step callback (which would
    cost the solver a second health check every step)."""
    from psph.solver.application import Application
    for cls, expected in ((_Silent, 0), (_Recording, 1)):
        scene = cls()
        scene.solver = _FakeSolver()
        scene._add_callbacks(scene, Application)
        assert len(scene.solver.post_step_callbacks) == expected, cls.__name__


def test_a_long_run_keeps_a_bounded_history(tmp_path):
    """A scene's history is thinned beyond ``history_rows`` rows, keeps the
    first and the latest row and its exact extremes (the tank's count of
    particles outside)."""
    from example_helpers import load_example

    tank = load_example("hydrostatic_tank")

    class ShortMemoryTank(tank.HydrostaticTank):
        history_rows = 8

    app = ShortMemoryTank()
    app.run(["--dx", "0.1", "--max-steps", "40", "--disable-output", "--no-plot", "-q",
             "-d", str(tmp_path)])
    hist = np.array(app.history)
    assert app.history.appended == 41              # the start and 40 steps
    assert len(hist) <= 9 and app.history.stride >= 8
    assert hist[0, 0] == 0.0 and hist[-1, 0] == app.solver.t
    app.post_process(app.info_filename)
    assert app.result["max_outside"] == int(app.history.maximum(5))
    assert app.result["steps"] == 40


def test_a_solver_driven_without_run_can_record(tmp_path):
    """A script that sets the scene up and drives the solver itself (the
    profiler and the benchmarks do) finds a history to record into."""
    from example_helpers import load_example

    tank = load_example("hydrostatic_tank")
    app = tank.HydrostaticTank()
    app.setup(["--dx", "0.1", "--max-steps", "3", "--disable-output", "--no-plot", "-q",
               "-d", str(tmp_path)])
    app.solver.solve()
    assert app.history.appended == 3               # the 3 steps (no start row: no run())


def test_a_figure_not_reached_is_said_so():
    """What has not happened yet (NaN, None, infinite) prints "not reached",
    right-aligned to the column's width and without the unit; JSON null."""
    from psph.solver.scene import NOT_REACHED, figure, json_safe

    assert figure(0.4551, "7.3f", unit=" s") == "  0.455 s"
    assert figure(23400.0, ".2f", 1e-3, " kPa") == "23.40 kPa"
    assert figure(float("nan"), "13.3f", unit=" s") == "  not reached"
    assert figure(None, ".2f") == figure(float("inf"), "+.1f") == NOT_REACHED
    assert json_safe({"arrival": float("nan")}) == {"arrival": None}


def test_the_examples_write_their_products_through_product_path():
    """Every file an example writes into its output directory under a fixed
    name goes through :meth:`product_path` (so it is declared, and a new run
    sets an earlier run's copy aside); a figure through ``save_figure``."""
    import glob
    import os
    import re

    root = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                        "examples")
    for path in sorted(glob.glob(os.path.join(root, "*.py"))):
        source = open(path).read()
        joined = re.findall(r"os\.path\.join\(self\.output_dir,\s*[\"'f]", source)
        assert not joined, f"{os.path.basename(path)} writes {joined} beside product_path"


#: each example's class and options that keep its scene small
SHARED_SCENES = {
    "dam_break": ("DamBreak2D", ["--dx", "0.05"]),
    "dam_break_3d": ("DamBreak3D", ["--dx", "0.1"]),
    "dam_break_lobovsky": ("DamBreakLobovsky", []),
    "dam_break_scheme": ("DamBreak2DScheme", []),
    "elliptical_drop": ("EllipticalDrop", []),
    "hydrostatic_tank": ("HydrostaticTank", []),
    "taylor_green": ("TaylorGreen", ["--nx", "20"]),
}


def test_every_example_is_listed_for_the_share_check():
    names = {os.path.splitext(f)[0] for f in os.listdir(EXAMPLES) if f.endswith(".py")}
    assert names == set(SHARED_SCENES)


@pytest.mark.parametrize("name", sorted(SHARED_SCENES))
def test_every_example_creates_only_its_share_and_the_shares_make_the_scene(name):
    """Start-up never holds the whole scene on a rank: every example makes
    its particles by shares (``create_particles_share``), each rank a part,
    and the shares of 2 and 3 ranks, one after the other, are the
    whole scene in its order (so ``gid`` numbers them as a serial run)."""
    from psph.solver.share import Share

    cls_name, args = SHARED_SCENES[name]
    app = getattr(load_example(name), cls_name)(fname=name)
    assert app._creates_shares(), f"{name} does not define create_particles_share"
    app._parse(args)
    whole = app.create_particles_share(Share())
    total = sum(pa.get_number_of_particles() for pa in whole)
    for size in (2, 3):
        parts = [app.create_particles_share(Share(r, size)) for r in range(size)]
        for k, pa in enumerate(whole):
            assert [p[k].name for p in parts] == [pa.name] * size
            for prop in ("x", "y", "z", "m", "rho"):
                joined = np.concatenate([p[k].get(prop) for p in parts])
                np.testing.assert_array_equal(joined, pa.get(prop),
                                              err_msg=f"{name}: {pa.name}.{prop}")
        sizes = [sum(pa.get_number_of_particles() for pa in p) for p in parts]
        # lattices cut before a mask (the drop's disc) leave the shares uneven,
        # but no rank holds nearly the whole scene
        assert max(sizes) < (0.75 if size == 2 else 0.5) * total, (name, size, sizes, total)


def test_the_steps_of_a_restarted_part_and_of_the_run():
    class Plain:  # stands in for a Scene's state: only restart_record matters
        pass

    run = Plain()
    assert Scene.steps_note(run, 80) == "steps=80"
    assert Scene.part_steps(run, 80) == 80
    run.restart_record = {"file": "a_40.hdf5", "t": 0.1, "iteration": 40}
    assert Scene.steps_note(run, 80) == "steps=40 (the restarted part; 80 in all)"
    assert Scene.part_steps(run, 80) == 40
    # --post-process: from the run's info file, whatever this process did
    info = {"iterations": 80, "restart": {"iteration": 30}}
    assert Scene.steps_note(Plain(), 80, info=info) == "steps=50 (the restarted part; 80 in all)"
    assert Scene.part_steps(Plain(), 80, info=info) == 50
    assert Scene.steps_note(run, 80, info={"iterations": 80}) == "steps=80"
    assert Scene.steps_note(Plain(), 80, info={"restart": {"file": "x"}}) == \
        "steps=80 (in all, with the run before the restart)"
