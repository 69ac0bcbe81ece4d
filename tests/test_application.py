"""Application: PySPH's hooks, options, read_info and output_files."""

import json
import logging
import os
import re

import pytest
from periodic_app import PeriodicShear

from psph.solver.application import ACCEPTED_OPTIONS, Application
from psph.solver.io import get_files
from psph.solver.tools import Tool

BASE = ["--nx", "8", "--no-plot", "-q", "--no-progress", "--max-steps", "4", "--pfreq", "2"]


class Counter(Tool):
    def __init__(self):
        self.pre = self.post = self.stages = 0

    def pre_step(self, solver):
        self.pre += 1

    def post_step(self, solver):
        self.post += 1

    def post_stage(self, current_time, dt, stage):
        self.stages += 1


class Hooked(PeriodicShear):
    """Records the order of PySPH's calls."""

    def initialize(self):
        self.calls = ["initialize"]
        self.tool = Counter()

    def consume_user_options(self):
        self.calls.append("consume_user_options")

    def create_solver(self):
        self.calls.append("create_solver")
        return super().create_solver()

    def create_equations(self):
        self.calls.append("create_equations")
        return super().create_equations()

    def create_particles(self):
        self.calls.append("create_particles")
        return super().create_particles()

    def create_tools(self):
        self.calls.append("create_tools")
        return [self.tool]

    def customize_output(self):
        self.calls.append("customize_output")

    def pre_step(self, solver):
        self.calls.append(("pre_step", solver.count))

    def post_step(self, solver):
        self.calls.append(("post_step", solver.count))


def test_hooks_run_in_pysph_order(tmp_path):
    app = Hooked(fname="hooked")
    app.run(BASE + ["-d", str(tmp_path)])
    c = app.calls
    # PySPH's order: the solver and equations before the particles.
    assert c[:5] == ["initialize", "consume_user_options", "create_solver",
                     "create_equations", "create_particles"]
    assert c.index("create_tools") < c.index("customize_output") < c.index(("pre_step", 0))
    # pre_step sees the state before the step; post_step the state after it.
    steps = [x for x in c if isinstance(x, tuple)]
    assert steps == [("pre_step", 0), ("post_step", 1), ("pre_step", 1), ("post_step", 2),
                     ("pre_step", 2), ("post_step", 3), ("pre_step", 3), ("post_step", 4)]
    assert app.tool.pre == app.tool.post == 4
    assert app.tool.stages == 4 * 2  # PEC: two stages per step
    assert app.solver.count == 4


def test_output_files_and_read_info(tmp_path):
    app = PeriodicShear(fname="shear")
    app.run(BASE + ["-d", str(tmp_path / "run"), "--nx", "6"])
    files = app.output_files
    assert [os.path.basename(f) for f in files] == ["shear_0.hdf5", "shear_2.hdf5",
                                                   "shear_4.hdf5"]
    info_file = app.info_filename
    assert info_file == os.path.abspath(str(tmp_path / "run" / "shear.info"))
    with open(info_file) as fh:
        assert json.load(fh)["completed"] is True
    # A fresh application reads the run back, from the directory, even moved.
    os.rename(tmp_path / "run", tmp_path / "moved")
    other = PeriodicShear(fname="shear")
    info = other.read_info(str(tmp_path / "moved"))
    assert other.options.nx == 6 and info["args"][-2:] == ["--nx", "6"]
    assert os.path.realpath(other.output_dir) == os.path.realpath(tmp_path / "moved")
    assert len(other.output_files) == 3
    with pytest.raises(FileNotFoundError, match="no .info file"):
        other.read_info(str(tmp_path))


def test_read_info_of_a_directory_of_several_runs_takes_the_named_one(tmp_path):
    """A directory with the runs of two names: read_info (what --post-process
    DIR calls) takes the run of the application's name (--fname), not the
    first .info file in the directory, and with neither name's file there
    says which runs it holds instead of taking one."""
    PeriodicShear(fname="alpha").run(BASE + ["-d", str(tmp_path), "--max-steps", "2"])
    PeriodicShear(fname="beta").run(BASE + ["-d", str(tmp_path)])
    other = PeriodicShear(fname="beta")
    info = other.read_info(str(tmp_path))
    assert info["fname"] == "beta" and info["iterations"] == 4
    assert [os.path.basename(f) for f in other.output_files] == [
        "beta_0.hdf5", "beta_2.hdf5", "beta_4.hdf5"]
    first = PeriodicShear(fname="alpha")
    assert first.read_info(str(tmp_path))["iterations"] == 2
    with pytest.raises(FileNotFoundError, match=r"no gamma\.info in .*, which holds the runs "
                       r"alpha, beta: name one with --fname NAME"):
        PeriodicShear(fname="gamma").read_info(str(tmp_path))
    os.remove(tmp_path / "alpha.info")
    assert PeriodicShear(fname="gamma").read_info(str(tmp_path))["fname"] == "beta"


class _Logging(PeriodicShear):
    """Logs through psph's loggers of the parallel part and of a module, whose
    messages do not name psph, in its first step."""

    def post_step(self, solver):
        if solver.count == 1:
            logging.getLogger("psph.parallel").info("rebalanced: load imbalance 0.2 -> 0.01")
            logging.getLogger("psph.mine").debug("a message of a module")


def test_the_log_file_names_each_messages_logger_once(tmp_path):
    """Each line of the log file names the logger once: psph's messages,
    which say "psph: ..." themselves, as they are; the load balancer's
    (psph.parallel, docs/parallel.md) and any other logger's with its name,
    which the file dropped."""
    _Logging(fname="logged").run(BASE + ["-d", str(tmp_path)])
    log = (tmp_path / "logged.log").read_text()
    assert re.search(r" INFO psph\.parallel: rebalanced: load imbalance 0\.2 -> 0\.01\n", log)
    assert re.search(r" DEBUG psph\.mine: a message of a module\n", log)
    assert re.search(r" INFO psph: logged, 64 particles", log)
    assert "psph: psph:" not in log


def test_pysph_options(tmp_path, capsys):
    app = PeriodicShear(fname="opts")
    argv = BASE[:-4] + ["-d", str(tmp_path), "--timestep", "1e-3", "--n-damp", "3",
                        "--max-steps", "3", "--no-openmp", "--nnps", "sfc",
                        "--detailed-output", "--with-zoltan", "-v", "debug", "--disable-output"]
    app.setup(argv)
    s = app.solver
    assert s.dt_user == 1e-3 and s.n_damp == 3 and app.options.openmp is False
    assert app.options.loglevel == "debug"
    # The application's console handler writes to stdout and does not pass
    # records up to the root logger (where caplog listens).
    text = capsys.readouterr().out
    assert "--detailed-output has no effect" in text
    assert "--with-zoltan has no effect" in text
    assert "--nnps sfc" in text
    dts = []
    s.add_post_step_callback(lambda solver: dts.append(solver.dt))
    app.run()
    assert dts[0] == pytest.approx(1e-3 * 0.5 * (1 - 0.5), rel=1e-12)  # damped
    assert s.count == 3


def test_pysph_setup_then_solve_and_a_solver_post_stage_callback(tmp_path):
    app = PeriodicShear(fname="solve")
    with pytest.raises(RuntimeError, match="call setup"):
        app.solve()
    app.setup(BASE + ["-d", str(tmp_path)])
    stages = []
    app.solver.add_post_stage_callback(lambda t, dt, stage: stages.append(stage))
    app.solve()
    assert app.solver.count == 4
    assert stages == [1, 2] * 4  # PECIntegrator: two stages per step
    assert len(get_files(str(tmp_path), "solve")) == 3


def test_the_last_of_adaptive_and_fixed_time_step_wins_as_in_pysph():
    parse = PeriodicShear(fname="x").arg_parse.parse_args
    assert parse(["--no-adaptive-timestep", "--adaptive-timestep"]).adaptive_timestep is True
    assert parse(["--adaptive-timestep", "--no-adaptive-timestep"]).adaptive_timestep is False
    assert parse([]).adaptive_timestep is None


def test_every_accepted_option_parses():
    app = PeriodicShear(fname="x")
    for flags, kw, _why in ACCEPTED_OPTIONS:
        args = [flags[-1]]
        if kw.get("action") is None:
            args.append(kw["choices"][0] if "choices" in kw else "1")
        app.arg_parse.parse_args(args)


def test_post_process_option_runs_post_process_only(tmp_path):
    seen = []

    class Post(PeriodicShear):
        def post_process(self, info_fname_or_directory):
            seen.append(info_fname_or_directory)

        def create_particles(self):  # pragma: no cover - must not be reached
            raise AssertionError("--post-process must not create particles")

    with pytest.raises(SystemExit) as exc:
        Post(fname="p").run(["--post-process", str(tmp_path)])
    assert exc.value.code == 0 and seen == [str(tmp_path)]


@pytest.mark.parametrize("example", ["dam_break_lobovsky", "elliptical_drop",
                                     "hydrostatic_tank", "taylor_green"])
def test_an_example_that_cannot_post_process_says_so(tmp_path, example):
    """``--post-process DIR`` on a scene whose report needs the run itself
    ends with a message naming the scene and why, not silently with status 0
    (post_process_unsupported); the directory is left as it was."""
    from example_helpers import run_example

    (tmp_path / "notes.txt").write_text("mine")
    proc = run_example(example, tmp_path, "--post-process", str(tmp_path), timeout=120)
    assert proc.returncode == 1, (proc.stdout, proc.stderr)
    assert f"{example}.py: --post-process is not supported by " in proc.stderr
    assert "its report is printed at the end of a run" in proc.stderr
    assert sorted(os.listdir(tmp_path)) == ["notes.txt"]


def test_post_process_unsupported_names_the_scene_and_the_reason():
    with pytest.raises(SystemExit, match=r"--post-process is not supported by PeriodicShear: "
                                         r"it needs a fish"):
        PeriodicShear().post_process_unsupported("it needs a fish")


def test_inlet_outlet_is_refused_with_a_clear_error(tmp_path):
    class WithInlet(PeriodicShear):
        def create_inlet_outlet(self, particle_arrays):
            return []

    with pytest.raises(NotImplementedError, match="create_inlet_outlet.*no inlets"):
        WithInlet(fname="io").setup(BASE + ["-d", str(tmp_path)])


def test_base_hooks_are_not_registered(tmp_path):
    app = PeriodicShear(fname="plain")
    app.setup(BASE + ["-d", str(tmp_path), "--disable-output"])
    assert app.solver.pre_step_callbacks == [] and app.solver.post_step_callbacks == []
    assert isinstance(app, Application)


def test_mayavi_config_is_written_once(tmp_path):
    app = PeriodicShear(fname="m")
    app.output_dir = str(tmp_path)
    app._mayavi_config("""
        viewer.scalar = 'p'
    """)
    path = tmp_path / "mayavi_config.py"
    assert path.read_text() == "\nviewer.scalar = 'p'\n"
    app._mayavi_config("other")
    assert path.read_text() == "\nviewer.scalar = 'p'\n"


def _final_state(app):
    fluid = app.particles[0]
    n = fluid.num_real_particles
    order = fluid.gid[:n].argsort()
    return {p: fluid.properties[p][:n][order].copy() for p in ("x", "y", "u", "v", "rho")}


def test_restart_does_not_create_the_scene(tmp_path):
    """A restart reads the particles from its file: a scene made whole
    (create_particles) is not made at all, and continues as the run that
    was not interrupted."""
    whole = Hooked(fname="hooked")
    whole.run(BASE + ["-d", str(tmp_path / "a")])
    again = Hooked(fname="hooked")
    again.run(BASE + ["-d", str(tmp_path / "b"), "--restart",
                      str(tmp_path / "a" / "hooked_2.hdf5")])
    assert "create_particles" not in again.calls
    assert again.solver.count == 4
    for prop, want in _final_state(whole).items():
        assert (_final_state(again)[prop] == want).all(), prop


def test_a_restart_past_max_steps_names_the_option(tmp_path):
    """A restart from iteration 2 with --max-steps 1 ran no step and said only
    "0 steps" (max_steps counts from the run's start, not from the restart):
    now a clear error, as a final time before the restart's is. At exactly
    max_steps the run says why it runs no step."""
    from psph.solver.solver import SolverSettingsError

    Hooked(fname="hooked").run(BASE + ["-d", str(tmp_path / "a")])
    start = str(tmp_path / "a" / "hooked_2.hdf5")
    argv = [a for a in BASE if a != "4"]
    at = argv.index("--max-steps")
    with pytest.raises(SolverSettingsError, match=re.escape(
            "max_steps = 1 is below the iteration 2 of the restart file: there is nothing "
            "to run; max_steps (--max-steps) counts the iterations from the run's start, "
            "not from the restart: give more than 2")):
        Hooked(fname="hooked").run(argv[:at + 1] + ["1"] + argv[at + 1:] + [
            "-d", str(tmp_path / "b"), "--restart", start])
    again = Hooked(fname="hooked")
    again.run(argv[:at + 1] + ["2"] + argv[at + 1:] + [
        "-d", str(tmp_path / "c"), "--restart", start])
    assert again.solver.iteration == 2
    log = (tmp_path / "c" / "hooked.log").read_text()
    assert re.search(r"WARNING psph: the restart file's state \(iteration 2, t = [0-9.e-]+\) "
                     r"is already at the end of the run, max_steps = 2 ", log), log


def test_a_restarted_run_reports_its_part_and_the_whole_wall_time(tmp_path, caplog,
                                                                   monkeypatch):
    """The wall time of a restarted run is the restarted part's: its summary
    says so and gives the whole run's too (the earlier part's, which every
    output file records, plus this one's); the info file has both."""
    from psph.solver.io import load
    from psph.solver.scene import Scene

    PeriodicShear(fname="shear").run(BASE + ["-d", str(tmp_path)])
    before = load(str(tmp_path / "shear_2.hdf5"))["solver_data"]["wall_time"]
    first = json.loads((tmp_path / "shear.info").read_text())
    assert 0.0 < before <= first["wall_time"] == first["wall_time_total"]
    # (a run's logger does not propagate: the capture listens to it directly)
    monkeypatch.setattr(logging.getLogger("psph"), "handlers",
                        [*logging.getLogger("psph").handlers, caplog.handler])
    again = PeriodicShear(fname="shear")
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="psph"):
        again.run(BASE + ["-d", str(tmp_path / "b"), "--restart",
                          str(tmp_path / "shear_2.hdf5")])
    info = json.loads((tmp_path / "b" / "shear.info").read_text())
    assert info["wall_time_total"] == pytest.approx(before + info["wall_time"], rel=1e-12)
    said = [m for m in caplog.messages if " steps to t = " in m][-1]
    assert said.endswith(f"; the restarted part: {before + info['wall_time']:.2f} s in all, "
                         "with the run before the restart"), said
    # a scene's summary line, from the run or from its info file
    again.run_wall = info["wall_time"]
    note = f" (the restarted part; {info['wall_time_total']:.2f}s in all)"
    assert Scene.wall_note(again) == note and Scene.wall_note(again, info=info) == note
    assert Scene.wall_note(again, info=first) == ""


def test_periodic_restart_is_bitwise_with_kept_ghosts(tmp_path):
    """The periodic ghosts are kept between rebuilds (the halo skin); a
    restart makes them from the file's state, and so does the run that
    goes on after writing it: the restarted run is bitwise the same."""
    # Particles cross the periodic faces before the output at step 22 (and
    # stay unwrapped while the ghosts are kept).
    args = ["--nx", "16", "--no-plot", "-q", "--no-progress", "--max-steps", "30",
            "--pfreq", "22", "--halo-skin", "0.5"]
    whole = PeriodicShear(fname="shear")
    whole.run(args + ["-d", str(tmp_path / "a")])
    dm = whole.solver.nnps.domain
    # built at set-up and at each of the three outputs: kept in between
    assert dm.skin == 0.5 and dm.n_rebuilds == 4
    again = PeriodicShear(fname="shear")
    again.run(args + ["-d", str(tmp_path / "b"), "--restart",
                      str(tmp_path / "a" / "shear_22.hdf5")])
    for prop, want in _final_state(whole).items():
        assert (_final_state(again)[prop] == want).all(), prop


class SharedShear(PeriodicShear):
    """The shear scene made by shares; records the shares it is asked for."""

    def create_particles_share(self, share):
        self.shares = getattr(self, "shares", []) + [share]
        fluid = super().create_particles()[0]
        lo, hi = share.range(fluid.get_number_of_particles())
        return [fluid.extract_particles(list(range(lo, hi)))]

    create_particles = Application.create_particles


def test_restart_of_a_shared_scene_asks_for_no_particles(tmp_path):
    from psph.solver.share import Share

    first = SharedShear(fname="shared")
    first.run(BASE + ["-d", str(tmp_path / "a")])
    assert first.shares == [Share()]
    again = SharedShear(fname="shared")
    again.run(BASE + ["-d", str(tmp_path / "b"), "--restart",
                      str(tmp_path / "a" / "shared_2.hdf5")])
    # Only the arrays' layout, to check the file against: no particles.
    assert again.shares == [Share.nothing()] and Share.nothing().range(10) == (0, 0)
    for prop, want in _final_state(first).items():
        assert (_final_state(again)[prop] == want).all(), prop


class TracedShear(SharedShear):
    """Another scene: the shear with a property SharedShear's files lack."""

    def create_particles_share(self, share):
        (fluid,) = super().create_particles_share(share)
        fluid.add_property("tracer")
        return [fluid]


def test_restart_from_another_scenes_file_names_the_scene_first(tmp_path):
    """The file's arrays do not fit this scene: the error names the file,
    the scene that wrote it, and the property that is missing."""
    from psph.solver.io import RestartMismatchError

    SharedShear(fname="shared").run(BASE + ["-d", str(tmp_path / "a")])
    restart = str(tmp_path / "a" / "shared_2.hdf5")
    with pytest.raises(RestartMismatchError) as err:
        TracedShear(fname="traced").run(BASE + ["-d", str(tmp_path / "b"),
                                                "--restart", restart])
    assert str(err.value) == (
        f"restart file {restart!r} (it was written by the scene 'SharedShear', this run is "
        "'TracedShear'): array 'fluid' lacks property 'tracer'")
    assert not (tmp_path / "b" / "traced_2.hdf5").exists()


class OptionalTracerShear(SharedShear):
    """The shared shear whose option ``--tracer`` adds a property, as another
    wall model adds the wall's properties."""

    def add_user_options(self, group):
        super().add_user_options(group)
        group.add_argument("--tracer", action="store_true")

    def create_particles_share(self, share):
        (fluid,) = super().create_particles_share(share)
        if self.options.tracer:
            fluid.add_property("tracer")
        return [fluid]


def test_restart_with_another_option_that_changes_the_arrays_names_the_option(tmp_path):
    """The file was made by this scene with another option, which gave it
    other properties: the error names the option with its two values, not
    only the property it lacks."""
    from psph.solver.io import RestartMismatchError

    OptionalTracerShear(fname="shear").run(BASE + ["-d", str(tmp_path / "a")])
    restart = str(tmp_path / "a" / "shear_2.hdf5")
    with pytest.raises(RestartMismatchError) as err:
        OptionalTracerShear(fname="shear").run(BASE + ["--tracer", "-d", str(tmp_path / "b"),
                                                       "--restart", restart])
    assert str(err.value) == (
        f"restart file {restart!r} (it was made with other options: option 'tracer': False "
        "in the file, True now): array 'fluid' lacks property 'tracer'")
    assert not (tmp_path / "b" / "shear_2.hdf5").exists()


class ProbedShear(PeriodicShear):
    """The periodic shear with a pressure probe (a series file beside the
    outputs) and products of its own under fixed names."""

    products = ("report.txt", "front_*.csv")

    def create_probes(self):
        from psph.solver.probes import PressureProbe
        return [PressureProbe("P", (0.5, 0.5))]

    def write_products(self):
        for name in ("report.txt", "front_1.csv"):
            with open(self.product_path(name), "w") as fh:
                fh.write(f"{name} of the run to iteration {self.solver.iteration}\n")


class _UndeclaredProduct(PeriodicShear):
    products = ("report.txt",)

    def post_process(self, info_fname):
        with open(self.product_path("report.txt"), "w") as fh:
            fh.write("declared")
        with open(self.product_path("front.csv"), "w") as fh:  # not declared
            fh.write("not declared")


def test_a_product_the_scene_does_not_declare_is_refused_at_set_up(tmp_path):
    """A product written under a name the code spells out, but not among the
    scene's products, is an error at set-up, before any step (it was a
    warning after the whole run), naming the product, the file and line."""
    import inspect

    from psph.solver.application import UndeclaredProductError

    app = _UndeclaredProduct(fname="undeclared")
    line = next(i for i, text in enumerate(inspect.getsourcelines(_UndeclaredProduct)[0])
                if "front.csv" in text) + inspect.getsourcelines(_UndeclaredProduct)[1]
    with pytest.raises(UndeclaredProductError) as err:
        app.setup(BASE + ["-d", str(tmp_path)])
    assert str(err.value).startswith(
        f"_UndeclaredProduct writes the product file 'front.csv' ({__file__}, line {line}), "
        "which is not among its products ['report.txt']: add it to the class's 'products'")
    assert app.solver is None and not list(tmp_path.glob("*.hdf5"))  # no step was made


def test_the_set_up_check_reads_only_the_methods_written_in_the_class_file(tmp_path,
                                                                          monkeypatch):
    """A method taken from another file (``create_particles =
    Application.create_particles``) spans that file's lines, not the
    class's: a product written at those lines of the class's own file, by
    code the class never runs, is no product of it (it was an
    UndeclaredProductError at set-up)."""
    from psph.solver.application import _named_products

    (tmp_path / "elsewhere.py").write_text(
        "def taken(self):\n" + "".join("    x = 1\n" for _ in range(30)) + "    return x\n")
    (tmp_path / "aliased_scene.py").write_text(
        "from elsewhere import taken\n\n\n"
        "class Aliased:\n"
        "    products = ()\n"
        "    method = taken\n\n\n"
        "def unrelated(self):\n"
        "    self.product_path('not_this_scenes.txt')  # line 10, in taken's span 1-32\n\n\n"
        "class Writes:\n"
        "    def write(self):\n"
        "        self.product_path('its_own.txt')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    import aliased_scene

    assert _named_products(aliased_scene.Aliased) == []
    assert _named_products(aliased_scene.Writes) == [
        ("its_own.txt", str(tmp_path / "aliased_scene.py"), 15)]


class _Figures(PeriodicShear):
    def draw(self, fig, n):
        self.save_figure(fig, "decay.png")
        self.save_figure(fig, f"decay_{n}.png")  # made at run time: checked when written


def test_the_set_up_check_finds_the_figures_too():
    from psph.solver.application import _named_products

    assert [(name, line) for name, _, line in _named_products(_Figures)] == [
        ("decay.png", _Figures.draw.__code__.co_firstlineno + 1)]


def test_a_run_sets_aside_the_outputs_of_an_earlier_run(tmp_path):
    """A restart from a middle file into its own directory, and a new run in a
    directory that holds a run, neither replace the earlier files nor mix
    them into their series: those files are moved, unchanged, into a
    folder of their own, with the run's probe series, .info and XDMF files
    (copies of the series and .info a restart continues, and an XDMF file
    of the folder's outputs)."""
    out = tmp_path / "a"
    app = ProbedShear(fname="shear")
    app.run(BASE + ["-d", str(out)])
    app.write_products()
    (out / "notes.txt").write_text("the user's own file")  # not a product: it stays
    names = ["shear_0.hdf5", "shear_2.hdf5", "shear_4.hdf5"]
    companions = ["shear.index.hdf", "shear.info", "shear.xdmf", "shear_probes.csv"]
    products = ["front_1.csv", "report.txt"]
    first = {n: (out / n).read_bytes() for n in names + companions + products}

    def series(where=out):
        xdmf = (where / "shear.xdmf").read_text()
        return ([os.path.basename(f) for f in get_files(str(where), "shear")],
                sorted(set(re.findall(r"shear_\d+\.hdf5", xdmf))))

    # The directory named through a link: still the restart file's own.
    (tmp_path / "link").symlink_to(out)
    app = ProbedShear(fname="shear")
    app.run([*BASE[:-4], "--max-steps", "3", "-d", str(tmp_path / "link"),
             "--restart", str(out / "shear_2.hdf5")])
    assert series() == (["shear_0.hdf5", "shear_2.hdf5", "shear_3.hdf5"],
                        ["shear_0.hdf5", "shear_2.hdf5", "shear_3.hdf5"])
    aside = out / "shear_superseded_1"
    assert sorted(os.listdir(aside)) == ["front_1.csv", "report.txt", "shear.index.hdf",
                                         "shear.info", "shear.xdmf", "shear_4.hdf5",
                                         "shear_probes.csv"]
    for name in ("shear_4.hdf5", "shear.info", "shear_probes.csv", *products):
        assert (aside / name).read_bytes() == first[name], name
    # the products went with the run they describe; the user's file stayed
    assert not any((out / name).exists() for name in products)
    assert (out / "notes.txt").read_text() == "the user's own file"
    assert series(aside) == (["shear_4.hdf5"], ["shear_4.hdf5"])
    assert all((out / n).read_bytes() == first[n] for n in names[:2])
    # the restart continued the series: the first run's rows up to step 2, then its own
    rows = [r for r in (out / "shear_probes.csv").read_text().splitlines()
            if r[:1].isdigit()]
    old = [r for r in first["shear_probes.csv"].decode().splitlines() if r[:1].isdigit()]
    assert [r.split(",")[0] for r in rows] == ["1", "2", "3"] and rows[:2] == old[:2]
    app.write_products()
    before = {n: (out / n).read_bytes() for n in ["shear_0.hdf5", "shear_2.hdf5",
                                                  "shear_3.hdf5"] + companions + products}

    ProbedShear(fname="shear").run([*BASE[:-4], "--max-steps", "1", "-d", str(out)])
    assert series() == (["shear_0.hdf5", "shear_1.hdf5"], ["shear_0.hdf5", "shear_1.hdf5"])
    aside = out / "shear_superseded_2"
    assert sorted(os.listdir(aside)) == sorted(before)
    assert all((aside / n).read_bytes() == before[n] for n in before)  # unchanged
    assert series(aside)[1] == ["shear_0.hdf5", "shear_2.hdf5", "shear_3.hdf5"]


class _NamedProducts(ProbedShear):
    def write_products(self):
        for name in ("report.txt", "front_1.csv"):
            with open(self.product_path(name), "w") as fh:
                fh.write(f"{name} of the run {self.fname}\n")


def test_runs_of_other_names_in_one_directory_keep_their_own_products(tmp_path):
    """Runs given other names (--fname) in the directory of a run: each
    writes its products under its name, and a new run sets aside its own
    run's files only, never another run's products or a file named like
    another run's (run 'front''s probe series matches the pattern
    'front_*.csv' of the scene's products)."""
    out = tmp_path / "a"

    def run(*args):
        app = _NamedProducts(fname="shear")
        app.run([*BASE[:-4], "--max-steps", "2", "-d", str(out), *args])
        app.write_products()

    run()
    run("--fname", "b")
    run("--fname", "front")
    mine = {"report.txt": "shear", "front_1.csv": "shear", "b_report.txt": "b",
            "b_front_1.csv": "b", "front_report.txt": "front", "front_front_1.csv": "front"}
    for name, owner in mine.items():
        assert (out / name).read_text().endswith(f" of the run {owner}\n"), name
    series = (out / "front_probes.csv").read_text()
    run("--fname", "b")  # sets aside run b's earlier files, only those
    assert sorted(os.listdir(out / "b_superseded_1")) == [
        "b.index.hdf", "b.info", "b.xdmf", "b_0.hdf5", "b_2.hdf5", "b_front_1.csv",
        "b_probes.csv", "b_report.txt"]
    run()  # the run under the scene's own name: its files, not run front's
    assert sorted(os.listdir(out / "shear_superseded_1")) == [
        "front_1.csv", "report.txt", "shear.index.hdf", "shear.info", "shear.xdmf",
        "shear_0.hdf5", "shear_2.hdf5", "shear_probes.csv"]
    assert (out / "front_probes.csv").read_text() == series
    for name, owner in mine.items():
        assert (out / name).read_text().endswith(f" of the run {owner}\n"), name


def test_overwrite_deletes_the_earlier_run_instead(tmp_path):
    """--overwrite: a restart from a middle file deletes the later outputs,
    a new run all of the earlier run's files; nothing is set aside."""
    out = tmp_path / "a"

    def listing():
        return sorted(n for n in os.listdir(out) if not n.startswith("."))

    app = ProbedShear(fname="shear")
    app.run(BASE + ["-d", str(out)])
    app.write_products()
    app = ProbedShear(fname="shear")
    app.run([*BASE[:-4], "--max-steps", "3", "--overwrite", "-d", str(out), "--restart",
             str(out / "shear_2.hdf5")])
    assert listing() == ["shear.index.hdf", "shear.info", "shear.log",
                                       "shear.xdmf", "shear_0.hdf5", "shear_2.hdf5",
                                       "shear_3.hdf5", "shear_probes.csv"]
    app.write_products()
    ProbedShear(fname="shear").run([*BASE[:-4], "--max-steps", "1", "--overwrite", "-d",
                                    str(out)])
    assert listing() == ["shear.index.hdf", "shear.info", "shear.log",
                                       "shear.xdmf", "shear_0.hdf5", "shear_1.hdf5",
                                       "shear_probes.csv"]
    rows = [r for r in (out / "shear_probes.csv").read_text().splitlines() if r[:1].isdigit()]
    assert [r.split(",")[0] for r in rows] == ["1"]


@pytest.mark.mpi
def test_setting_aside_and_overwrite_on_ranks():
    """Under MPI rank 0 moves (or deletes) the earlier run's files and the
    others wait for it: the outcome is the serial one."""
    from psph.parallel.communicator import get_communicator
    from psph.parallel.testing import assert_all_ranks, shared_tempdir

    comm = get_communicator()
    out = os.path.join(shared_tempdir(comm, "psph-aside-"), "a")
    app = ProbedShear(fname="shear")
    app.run(BASE + ["-d", out])
    if comm.rank == 0:
        app.write_products()
    first = open(os.path.join(out, "shear_probes.csv")).read() if comm.rank == 0 else None
    ProbedShear(fname="shear").run([*BASE[:-4], "--max-steps", "1", "-d", out])
    problems = []
    if comm.rank == 0:
        aside = os.path.join(out, "shear_superseded_1")
        got = sorted(os.listdir(aside))
        if got != ["front_1.csv", "report.txt", "shear.index.hdf", "shear.info",
                   "shear.xdmf", "shear_0.hdf5", "shear_2.hdf5", "shear_4.hdf5",
                   "shear_probes.csv"]:
            problems.append(f"set aside: {got}")
        elif open(os.path.join(aside, "shear_probes.csv")).read() != first:
            problems.append("the set-aside probe series changed")
    ProbedShear(fname="shear").run([*BASE[:-4], "--max-steps", "2", "--overwrite", "-d", out])
    if comm.rank == 0:
        got = sorted(n for n in os.listdir(out) if not n.startswith("."))
        if got != ["shear.index.hdf", "shear.info", "shear.log", "shear.xdmf", "shear_0.hdf5",
                   "shear_2.hdf5", "shear_probes.csv", "shear_superseded_1"]:
            problems.append(f"after --overwrite: {got}")
    assert_all_ranks(comm, problems, "rank 0")


def test_an_output_directory_that_cannot_be_written_is_named(tmp_path, monkeypatch):
    from psph.solver.io import OutputDirectoryError

    a_file = tmp_path / "results"
    a_file.write_text("not a directory")
    with pytest.raises(OutputDirectoryError, match=(
            f"cannot write into the output directory '{a_file}': it exists and is not a "
            "directory; choose another with -d")):
        PeriodicShear(fname="shear").run(BASE + ["-d", str(a_file)])

    def refuse(path, *args, **kwargs):
        raise PermissionError(13, "Permission denied", path)

    monkeypatch.setattr(os, "makedirs", refuse)
    with pytest.raises(OutputDirectoryError, match=f"'{tmp_path / 'ro'}': Permission denied"):
        PeriodicShear(fname="shear").run(BASE + ["-d", str(tmp_path / "ro")])


def test_a_float_option_must_be_finite(capsys):
    """nan and inf parse as floats but slip past range checks (``nan <= 0``
    is False): every plain float option, psph's or the user's, refuses them."""

    class WithSpeed(PeriodicShear):
        def add_user_options(self, group):
            group.add_argument("--speed", type=float, default=1.0)

    for bad in ("nan", "inf", "-inf", "NaN"):
        app = WithSpeed(fname="f")
        with pytest.raises(SystemExit) as exc:
            app.arg_parse.parse_args([f"--speed={bad}"])
        assert exc.value.code == 2
        assert f"argument --speed: must be a finite number, got {bad!r}" in \
            capsys.readouterr().err
    assert WithSpeed(fname="f").arg_parse.parse_args(["--speed", "2.5"]).speed == 2.5


class _SigintInWeakrefCallback(Tool):
    """Sends SIGINT while a weakref callback runs (as h5py's do), where
    Python prints the KeyboardInterrupt as "Exception ignored" and drops it."""

    def __init__(self, at_step):
        self.at_step, self.steps = at_step, 0

    def pre_step(self, solver):
        self.steps += 1
        if self.steps == self.at_step:
            import signal
            import weakref

            class Thing:
                pass

            thing = Thing()
            ref = weakref.ref(thing, lambda r: signal.raise_signal(signal.SIGINT))
            del thing
            assert ref() is None


class _Interrupted(PeriodicShear):
    def create_tools(self):
        self.sigint = _SigintInWeakrefCallback(at_step=2)
        return [self.sigint]


# the dropped KeyboardInterrupt is what the test makes happen
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_ctrl_c_stops_the_run_even_when_python_drops_the_keyboard_interrupt(tmp_path):
    """A Ctrl-C during a weakref callback ran the run on to its end."""
    import signal

    app = _Interrupted(fname="periodic")
    # Python's own SIGINT handler, as in a terminal: a process started in
    # the background by a shell (as scripts/test.sh runs its test groups)
    # inherits SIGINT ignored, and Python then installs no handler.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            app.run(BASE[:-4] + ["--max-steps", "20", "--pfreq", "1", "-d", str(tmp_path)])
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)
    assert app.solver.iteration in (1, 2)
    last = os.path.join(str(tmp_path), f"periodic_{app.solver.iteration}.hdf5")
    with open(tmp_path / "periodic.log") as fh:
        log = fh.read()
    assert f"interrupted (Ctrl-C) at iteration {app.solver.iteration}" in log
    assert f"the last complete output file is {last} (continue with --restart {last})" in log
    assert "psph: periodic, 64 particles (fluid: 64), " in log  # not "64 (fluid: 64) particles"
    # each line names psph once: "INFO psph: ...", never "INFO psph: psph: ..."
    assert " INFO psph: periodic, 64" in log and "psph: psph:" not in log


_INTERRUPTED_SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
from periodic_app import PeriodicShear
from psph.codegen import compiler
from psph.solver.tools import Tool

def interrupted(*args, **kwargs):
    raise KeyboardInterrupt

class CtrlC(Tool):
    def pre_step(self, solver):
        if solver.count == 2:
            raise KeyboardInterrupt

class App(PeriodicShear):
    def create_tools(self):
        return [CtrlC()] if {where!r} == "step" else []

    def post_process(self, info_fname):
        raise KeyboardInterrupt

if {where!r} == "compile":
    compiler._build = interrupted
app = App(fname="periodic")
app.run(sys.argv[1:])
app.post_process(app.info_filename)  # as a ported PySPH script does
"""


@pytest.mark.parametrize("where", ["compile", "step", "post_process"])
def test_ctrl_c_ends_a_serial_run_with_one_line_and_no_traceback(tmp_path, where):
    """Ctrl-C during the first compile printed a KeyboardInterrupt traceback
    (and one in the time loop printed one after psph's line, and one in the
    post_process a ported PySPH script calls after the run its traceback
    only); now one line says what was interrupted, and the exit status is
    SIGINT's."""
    import signal
    import subprocess
    import sys

    script = tmp_path / "interrupted.py"
    script.write_text(_INTERRUPTED_SCRIPT.format(tests=os.path.dirname(__file__), where=where))
    env = dict(os.environ)
    if where == "compile":
        env["PSPH_CACHE_DIR"] = str(tmp_path / "cache")  # nothing cached: it compiles
    run = subprocess.run([sys.executable, str(script), *BASE[:-4], "--max-steps", "5",
                          "--pfreq", "1", "-d", str(tmp_path / "out")],
                         capture_output=True, text=True, env=env, timeout=300)
    said = run.stdout + run.stderr
    assert run.returncode == -signal.SIGINT, said
    assert "Traceback" not in said
    if where == "compile":
        assert ("psph: interrupted (Ctrl-C) while compiling the equations; no half-built "
                "module is kept (the next run compiles them again); no output file was "
                "written") in said
    elif where == "post_process":
        assert said.strip().splitlines()[-1] == (
            "psph: interrupted (Ctrl-C) while post-processing; the output files it reads "
            "are unchanged"), said
    else:
        last = tmp_path / "out" / "periodic_2.hdf5"
        assert "psph: interrupted (Ctrl-C) at iteration 2, t = " in said
        assert f"the last complete output file is {last}" in said


def test_an_interrupt_while_the_xdmf_is_updated_names_the_file_just_written(tmp_path,
                                                                          monkeypatch):
    """A Ctrl-C or SIGTERM after an output file was complete (renamed), while
    the XDMF series was updated (it reads the file back), named the output
    before it as the last complete one."""
    from psph.solver import io

    real = io.update_xdmf

    def interrupted(directory, fname, **kwargs):
        if any(f.endswith("periodic_2.hdf5") for f in io.get_files(directory, fname)):
            raise KeyboardInterrupt
        return real(directory, fname, **kwargs)

    monkeypatch.setattr(io, "update_xdmf", interrupted)
    app = PeriodicShear(fname="periodic")
    with pytest.raises(KeyboardInterrupt):
        app.run(BASE + ["-d", str(tmp_path)])
    last = os.path.join(str(tmp_path), "periodic_2.hdf5")
    assert app.solver.iteration == 2 and app.solver.last_output == last
    log = (tmp_path / "periodic.log").read_text()
    assert (f"interrupted (Ctrl-C) at iteration 2, t = {app.solver.t:.6g}; the last complete "
            f"output file is {last} (continue with --restart {last})") in log, log
    assert io.load(last)["solver_data"]["iteration"] == 2
    # the info file says how far the run got (it kept set-up's: no step, no output)
    with open(app.info_filename) as fh:
        info = json.load(fh)
    assert (info["completed"], info["iterations"], info["last_output"], info["t"]) == (
        False, 2, last, app.solver.t)
    assert info["stopped"] == "interrupted (Ctrl-C)"


def test_a_run_stopped_by_an_error_records_how_far_it_got_in_its_info(tmp_path):
    """The info file of a run that failed mid-way said what set-up wrote."""
    app = _FailsAtStep3(fname="periodic")
    with pytest.raises(RuntimeError, match="boom at step 3"):
        app.run(BASE + ["-d", str(tmp_path)])
    with open(app.info_filename) as fh:
        info = json.load(fh)
    assert (info["completed"], info["iterations"]) == (False, 2)
    assert info["last_output"] == os.path.join(str(tmp_path), "periodic_2.hdf5")
    assert info["stopped"] == "RuntimeError: boom at step 3"


class _Boom(Tool):
    def pre_step(self, solver):
        if solver.count == 2:
            raise RuntimeError("boom at step 3")


class _FailsAtStep3(PeriodicShear):
    def create_tools(self):
        return [_Boom()]


#: a script's start and end: the periodic shear wave with the tool ``Kill``
_SCRIPT_HEAD = """
import multiprocessing, os, signal, sys, time
sys.path.insert(0, {tests!r})
from periodic_app import PeriodicShear
from psph.solver import application
from psph.solver.tools import Tool
"""
_SCRIPT_TAIL = """
class App(PeriodicShear):
    def create_tools(self):
        return [Kill()]

App(fname="periodic").run(sys.argv[1:])
print("not reached")
"""

def _run_script(tmp_path, name, source, *args):
    """Run ``source`` (a script of :data:`_SCRIPT_HEAD` ... :data:`_SCRIPT_TAIL`)
    with the scene's options ``args``: the finished process and its output."""
    import subprocess
    import sys

    script = tmp_path / name
    script.write_text(source.format(tests=os.path.dirname(__file__)))
    run = subprocess.run([sys.executable, str(script), *BASE[:-4], *args,
                          "-d", str(tmp_path / "out")],
                         capture_output=True, text=True, timeout=300)
    return run, run.stdout + run.stderr


_TERMINATED_SCRIPT = _SCRIPT_HEAD + """
class Kill(Tool):
    def pre_step(self, solver):
        if solver.count == 2:
            os.kill(os.getpid(), signal.SIGTERM)  # as kill, a batch system's time limit
""" + _SCRIPT_TAIL


def test_sigterm_ends_a_serial_run_saying_where_it_stopped(tmp_path):
    """SIGTERM (kill, a batch system's time limit) ended the process at once
    with nothing said: not where it was, nor which output file is complete.
    Now it ends the run as Ctrl-C does, with status 143 (128 + SIGTERM)."""
    run, said = _run_script(tmp_path, "terminated.py", _TERMINATED_SCRIPT,
                            "--max-steps", "5", "--pfreq", "1")
    assert run.returncode == 143, said
    assert "Traceback" not in said and "not reached" not in said
    last = tmp_path / "out" / "periodic_2.hdf5"
    assert ("psph: terminated (SIGTERM) at iteration 2, t = " in said
            and f"; the last complete output file is {last} (continue with --restart "
            f"{last})" in said), said
    assert get_files(str(tmp_path / "out"), "periodic")[-1] == str(last)
    with open(tmp_path / "out" / "periodic.info") as fh:
        info = json.load(fh)
    assert (info["completed"], info["iterations"], info["last_output"], info["stopped"]) == (
        False, 2, str(last), "terminated (SIGTERM)")


_KILLED_SCRIPT = _SCRIPT_HEAD + """
class Kill(Tool):
    def pre_step(self, solver):
        if solver.count == 3:
            os.kill(os.getpid(), signal.SIGKILL)  # kill -9, the OOM killer, a lost node
""" + _SCRIPT_TAIL


def test_a_run_killed_outright_leaves_an_info_file_naming_its_last_output(tmp_path):
    """A process killed with no chance to say anything (SIGKILL) left the info
    file of set-up: iterations 0, no output, though outputs 0 and 2 were
    complete. The info file is now brought up to date at each output."""
    from psph.solver import io

    run, said = _run_script(tmp_path, "killed.py", _KILLED_SCRIPT,
                            "--max-steps", "5", "--pfreq", "2")
    assert run.returncode == -9, said
    last = tmp_path / "out" / "periodic_2.hdf5"
    assert get_files(str(tmp_path / "out"), "periodic")[-1] == str(last)
    with open(tmp_path / "out" / "periodic.info") as fh:
        info = json.load(fh)
    assert (info["completed"], info["iterations"], info["last_output"]) == (
        False, 2, str(last))
    assert "stopped" not in info
    assert info["t"] == io.load(str(last))["solver_data"]["t"]


class _SigtermAtStep2(Tool):
    def pre_step(self, solver):
        if solver.count == 2:
            import signal
            signal.raise_signal(signal.SIGTERM)


class _OwnSigterm(PeriodicShear):
    def create_tools(self):
        return [_SigtermAtStep2()]


def test_a_sigterm_handler_of_the_users_own_is_kept(tmp_path):
    """psph handles SIGTERM only where nobody else does: a script's own
    handler gets the signal and the run goes on to its end."""
    import signal

    got = []
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: got.append(signum))
    try:
        app = _OwnSigterm(fname="periodic")
        app.run(BASE[:-4] + ["--max-steps", "4", "--pfreq", "2", "-d", str(tmp_path)])
        assert signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert got == [signal.SIGTERM] and app.solver.iteration == 4


_STUCK_SCRIPT = """
import os, signal, sys, threading, time
from psph.solver import application
with application._backstop_after_sigterm(0.5):
    pass  # no SIGTERM: the watcher leaves with the block
time.sleep(0.2)
assert not [t for t in threading.enumerate() if t.name == "psph-sigterm-backstop"]
assert signal.set_wakeup_fd(-1) == -1
# a handler that never acts, as a main thread blocked in an MPI call or in
# compiled code never runs Python's handler
signal.signal(signal.SIGTERM, lambda signum, frame: None)
with application._backstop_after_sigterm(0.5):
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(60)
print("not reached")
"""


_CAUGHT_SCRIPT = """
import os, signal, time
from psph.solver import application

def handler(signum, frame):
    raise application.Terminated

signal.signal(signal.SIGTERM, handler)  # as the run's own handler
try:
    with application._backstop_after_sigterm(0.5):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(60)
except KeyboardInterrupt:
    pass
time.sleep(2.0)  # the script goes on after the run it stopped
print("went on")
"""


def test_a_script_that_goes_on_after_a_terminated_run_keeps_its_process(tmp_path):
    """The watcher ended the process 30 s after a SIGTERM even when the run
    had acted on it (its block had ended) and the script went on."""
    import subprocess
    import sys

    script = tmp_path / "caught.py"
    script.write_text(_CAUGHT_SCRIPT)
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.strip() == "went on" and "got SIGTERM" not in run.stderr


def test_sigterm_ends_a_process_whose_main_thread_never_acts_on_it(tmp_path):
    """With psph's handler, SIGTERM acts only when the main thread runs
    Python code; one blocked for good would have kept a process that SIGTERM
    ended before. A watcher thread ends it after the grace time."""
    import subprocess
    import sys
    import time

    script = tmp_path / "stuck.py"
    script.write_text(_STUCK_SCRIPT)
    t0 = time.monotonic()
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 143, run.stdout + run.stderr
    assert time.monotonic() - t0 < 50
    assert "not reached" not in run.stdout
    assert " got SIGTERM and its run has not ended within 0.5 s" in run.stderr, run.stderr
    assert "the process ends now" in run.stderr


_POOL_SCRIPT = _SCRIPT_HEAD + """
application.SIGTERM_GRACE = 1.0

class Kill(Tool):
    def post_step(self, solver):
        if solver.count == 1:
            # (the end of the block terminates the workers: SIGTERM)
            with multiprocessing.get_context("fork").Pool(2) as pool:
                print("pool", pool.map(abs, [-1, -2]), flush=True)
        elif solver.count < 8:
            time.sleep(0.25)  # (longer than the grace, all told)
        else:
            os.kill(os.getpid(), signal.SIGTERM)
""" + _SCRIPT_TAIL


def test_a_pool_of_forked_workers_in_a_run_keeps_sigterm_its_own(tmp_path):
    """A tool that used a fork ``multiprocessing`` pool (``with Pool()``,
    which terminates its workers with SIGTERM at the block's end): each
    worker printed a Terminated traceback (it had psph's handler), and its
    SIGTERM woke the parent's watcher through the inherited wakeup pipe,
    which ended the parent, its run going well, after the grace time. The
    workers now end as before, the run goes on, and its own SIGTERM still
    ends it saying where."""
    run, said = _run_script(tmp_path, "pool.py", _POOL_SCRIPT, "--max-steps", "12",
                            "--pfreq", "100")
    assert "pool [1, 2]" in run.stdout, said
    assert "has not ended within" not in said and "Traceback" not in said, said
    assert "psph: terminated (SIGTERM) at iteration 8, t = " in said, said
    assert run.returncode == 143 and "not reached" not in said, said


class _PySPHConfigured(PeriodicShear):
    """Configures its solver with PySPH's setters, as a ported script does."""

    def configure_solver(self):
        s = self.solver
        self.commands, self.times = [], []
        s.set_reorder_freq(3)
        s.set_output_only_real(True)
        s.set_compress_output(True)
        s.set_parallel_output_mode("collected")
        s.set_output_printing_level(False)
        s.set_arrays_to_print(["fluid"])
        s.set_command_handler(lambda solver: self.commands.append(solver.count), 2)

    def post_step(self, solver):
        self.times.append((self.particles[0].get_time(), solver.t))


def test_pysph_solver_setters_and_set_args(tmp_path, caplog, monkeypatch):
    app = _PySPHConfigured(fname="setters")
    app.set_args(BASE + ["-d", str(tmp_path)])
    app.run()  # the arguments of set_args
    # The run's logging stops psph's records at its own handlers; caplog
    # listens at the root (without this the test passed only after another
    # test had left propagation on).
    monkeypatch.setattr(logging.getLogger("psph"), "propagate", True)
    s = app.solver
    assert s.count == 4 and s.reorder_freq == 3
    assert app.commands == [2, 4]
    assert app.times and all(a == b for a, b in app.times)  # the arrays' time is the solver's
    import h5py
    with h5py.File(app.output_files[-1], "r") as f:  # set_compress_output(True)
        filters = []
        f.visititems(lambda name, obj: filters.append(obj.compression)
                     if isinstance(obj, h5py.Dataset) and obj.size > 16 else None)
    assert filters and set(filters) == {"gzip"}
    from psph.solver.utils import load
    assert load(app.output_files[-1])["arrays"]["fluid"].get_number_of_particles() == 64
    with caplog.at_level(logging.INFO, logger="psph"):
        s.set_output_only_real(False)  # as --output-dump-remote: said, changes nothing
    assert "set_output_only_real(False) changes nothing" in caplog.text
    assert s.output_only_real
    with pytest.raises(ValueError, match="no particle array named 'solid'"):
        s.set_arrays_to_print(["fluid", "solid"])
    with pytest.raises(ValueError, match="'collected' or 'distributed'"):
        s.set_parallel_output_mode("gathered")
    with pytest.raises(NotImplementedError, match="--restart FILE"):
        s.load_output("?")
    with pytest.raises(NotImplementedError, match="append_particle_arrrays"):
        s.append_particle_arrrays([])


def test_a_pysph_setter_and_its_option_give_the_same_reason(caplog, monkeypatch):
    """A PySPH setter that changes nothing says why in the words of the
    command-line option that asks for the same (one text for both)."""
    from psph.solver.solver import Solver
    from psph.sph.integrator import PECIntegrator
    from psph.sph.integrator_step import WCSPHStep

    reasons = {flags[-1]: why for flags, _, why in ACCEPTED_OPTIONS}
    monkeypatch.setattr(logging.getLogger("psph"), "propagate", True)  # (a run turns it off)
    s = Solver(dim=2, integrator=PECIntegrator(fluid=WCSPHStep()))
    for call, option in ((lambda: s.set_output_only_real(False), "--output-dump-remote"),
                         (lambda: s.set_parallel_output_mode("distributed"),
                          "--parallel-output-mode"),
                         (lambda: s.set_output_printing_level(True), "--detailed-output")):
        caplog.clear()
        with caplog.at_level(logging.INFO, logger="psph"):
            call()
        said = [m for m in caplog.messages if "changes nothing" in m]
        assert said and said[0].endswith(f" changes nothing: {reasons[option]}"), (option, said)
    s.barrier()


_CRASHING_SCRIPT = """
import ctypes, sys
sys.path.insert(0, {tests!r})
from periodic_app import PeriodicShear

class App(PeriodicShear):
    def post_step(self, solver):
        if solver.count == 2:
            ctypes.string_at(0)  # a segmentation fault, as compiled code may make

App(fname="periodic").run(sys.argv[1:])
"""


def test_a_segmentation_fault_says_where_python_was(tmp_path):
    """A crash in compiled code ended the run with the signal alone; now the
    crashing process prints Python's stack first (on an MPI rank too, before
    the launcher ends the job)."""
    import signal
    import subprocess
    import sys

    script = tmp_path / "crashing.py"
    script.write_text(_CRASHING_SCRIPT.format(tests=os.path.dirname(__file__)))
    run = subprocess.run([sys.executable, str(script), *BASE, "-d", str(tmp_path / "out")],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == -signal.SIGSEGV, run.stderr
    assert "Fatal Python error: Segmentation fault" in run.stderr
    assert f'File "{script}", line 9 in post_step' in run.stderr


class _WithOwnNNPS(PeriodicShear):
    def create_nnps(self):
        return object()  # a PySPH script's own neighbour search


def test_pysph_logfile_reorder_freq_nnps_hook_dump_code_and_restart_options(tmp_path):
    """The rest of PySPH's options and helpers porting.md lists: --logfile,
    -o, --reorder-freq, create_nnps, num_procs, dump_code, then
    --restart-file with --rescale-dt."""
    import io as text_io

    log = tmp_path / "my.log"
    app = _WithOwnNNPS(fname="x")
    app.run(BASE + ["-d", str(tmp_path / "run"), "-o", "own", "--logfile", str(log),
                    "--reorder-freq", "2", "-z"])
    assert app.solver.reorder_freq == 2 and app.num_procs == 1 and app.solver.compress_output
    assert [os.path.basename(f) for f in app.output_files] == ["own_0.hdf5", "own_2.hdf5",
                                                               "own_4.hdf5"]
    text = log.read_text()
    assert "create_nnps returned object; psph uses its own neighbour search" in text
    assert "psph: own, 64 particles" in text
    source = text_io.StringIO()
    app.dump_code(source)
    assert "MomentumEquation" in source.getvalue()
    last = app.output_files[-1]
    from psph.solver.utils import load
    from psph.tools.pprocess import get_ke_history
    times, ke = get_ke_history(app.output_files, "fluid")
    fluid = load(last)["arrays"]["fluid"]
    assert times.size == 3 and times[-1] == app.solver.t
    assert ke[-1] == pytest.approx(0.5 * (fluid.m * (fluid.u**2 + fluid.v**2)).sum(), rel=1e-12)
    dt = app.solver.dt
    again = _WithOwnNNPS(fname="own")
    again.setup(BASE[:-4] + ["--max-steps", "6", "-d", str(tmp_path / "run2"),
                             "--restart-file", last, "--rescale-dt", "0.5"])
    assert again.solver.count == 4 and again.solver.dt == pytest.approx(0.5 * dt, rel=1e-14)


def test_set_up_does_not_fail_where_stderr_has_no_file_descriptor(tmp_path, monkeypatch):
    """faulthandler writes to a file descriptor: a notebook's stderr or a
    StringIO (``contextlib.redirect_stderr``) has none, and set-up failed
    there (io.UnsupportedOperation: fileno). It uses the process's own
    standard error then, or goes without when that has none either."""
    import faulthandler
    import io as text_io
    import sys

    from psph.solver import application

    monkeypatch.setattr(faulthandler, "is_enabled", lambda: False)  # (pytest turns it on)
    monkeypatch.setattr(sys, "stderr", text_io.StringIO())
    app = PeriodicShear(fname="nofd")
    app.setup(BASE + ["-d", str(tmp_path)])
    assert app.solver is not None
    monkeypatch.setattr(sys, "__stderr__", text_io.StringIO())
    assert application._enable_faulthandler() is False


@pytest.mark.parametrize("where, said", [
    ("setup", "during set-up, before the first step; no output file was written"),
    ("post_process", "while post-processing; the output files it reads are unchanged"),
    ("_write_info", "after the last step, while finishing the run; its output files are "
                    "complete"),
])
def test_ctrl_c_outside_the_time_loop_says_where_it_was(where, said, caplog, monkeypatch):
    """``--post-process DIR`` runs from setup, and the run's end (the info
    file) after the time loop: neither is "set-up, before the first step"
    (which a post-processing interrupted by Ctrl-C said)."""
    import sys

    from psph.solver.application import _report_interrupt

    monkeypatch.setattr(sys, "excepthook", sys.excepthook)  # (serially it is replaced)
    # (an earlier test's run turns propagation off; caplog listens at the root)
    monkeypatch.setattr(logging.getLogger("psph"), "propagate", True)
    namespace = {}
    exec(f"def {where}():\n    raise KeyboardInterrupt\n", namespace)

    def setup():
        namespace[where]()

    with pytest.raises(KeyboardInterrupt) as exc:
        (setup if where == "post_process" else namespace[where])()
    with caplog.at_level("ERROR", logger="psph"):
        _report_interrupt(exc.value)
    # (pytest 9 listens at the "psph" logger itself too, pytest 8 at the root only)
    assert set(caplog.messages) == {f"psph: interrupted (Ctrl-C) {said}"}


_HANG_AFTER_SIGTERM_SCRIPT = _SCRIPT_HEAD + """
import atexit
application.SIGTERM_GRACE = 1.0
# an exit handler that never returns (as an MPI_Finalize waiting for a rank)
atexit.register(time.sleep, 600)

class Kill(Tool):
    def pre_step(self, solver):
        if solver.count == 2:
            os.kill(os.getpid(), signal.SIGTERM)
""" + _SCRIPT_TAIL


def test_a_hang_after_a_sigterm_stopped_run_is_bounded(tmp_path):
    """The SIGTERM watcher stood down when the time loop ended: a process
    that then hung on its way out (in MPI Abort, an exit handler) was kept
    for good. It now has SIGTERM_GRACE seconds to be gone, then it is ended
    from outside with a message."""
    import subprocess
    import sys
    import time

    script = tmp_path / "hang.py"
    script.write_text(_HANG_AFTER_SIGTERM_SCRIPT.format(tests=os.path.dirname(__file__)))
    t0 = time.monotonic()
    run = subprocess.run([sys.executable, str(script), *BASE[:-4], "--max-steps", "8",
                          "--pfreq", "100", "-d", str(tmp_path / "out")],
                         capture_output=True, text=True, timeout=120)
    said = run.stdout + run.stderr
    assert time.monotonic() - t0 < 60, said
    assert run.returncode in (-15, 143), said
    assert "psph: terminated (SIGTERM) at iteration 2" in said, said
    assert "got SIGTERM and its run stopped, but the process has not ended within 1 s" \
        in said, said
    assert "not reached" not in said
