"""A failure on one rank ends the whole MPI job (psph.parallel.guard).

These are serial tests that launch their own two-rank job with the mpiexec
beside the interpreter, with the environment of any enclosing MPI job
removed.
"""

import os
import subprocess
import sys
import textwrap

import pytest

from psph.parallel.communicator import SerialCommunicator
from psph.parallel.guard import abort_on_exception, failure_message, install_abort_on_exception
from psph.parallel.launcher import mpiexec_command

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

SCRIPTS = {
    # rank 1 raises inside the guard while rank 0 waits in a collective
    "context": """
        from psph.parallel import abort_on_exception, get_communicator
        comm = get_communicator()
        assert comm.size == 2
        with abort_on_exception(comm):
            if comm.rank == 1:
                raise RuntimeError("boom on purpose")
            comm.allreduce(1.0, "sum")
        print("not reached", flush=True)
    """,
    # the same with an uncaught exception and the excepthook
    "hook": """
        from psph.parallel import get_communicator, install_abort_on_exception
        comm = get_communicator()
        install_abort_on_exception(comm)
        if comm.rank == 1:
            raise RuntimeError("boom on purpose")
        comm.barrier()
        print("not reached", flush=True)
    """,
    # rank 1 raises after importing psph's application module, before any
    # set-up (so before it used MPI at all); rank 0 goes on to a collective
    "before_setup": """
        import os
        from psph.solver.application import Application  # noqa: F401
        rank = int(os.environ.get("PMI_RANK") or os.environ["OMPI_COMM_WORLD_RANK"])
        if rank == 1:
            raise RuntimeError("boom on purpose")
        from psph.parallel import get_communicator
        get_communicator().barrier()
        print("not reached", flush=True)
    """,
}

#: rank 1 leaves with sys.exit(0) before any set-up (before it used MPI)
EXIT_BEFORE_SETUP = """
    import os, sys
    from psph.solver.application import Application  # noqa: F401
    if int(os.environ.get("PMI_RANK") or os.environ["OMPI_COMM_WORLD_RANK"]) == 1:
        sys.exit(0)
    from psph.parallel import get_communicator
    get_communicator().barrier()
    print("not reached", flush=True)
"""


def clean_env(tmpdir=None):
    """The environment for a new MPI job of psph: none of this job's MPI or
    launcher variables, nor PSPH_NO_MPI; psph importable from this tree;
    ``tmpdir`` (if given) its temporary directory."""
    drop = ("PMI_", "PMIX_", "HYDRA_", "MPI", "OMPI_", "MPICH_", "I_MPI_", "SLURM_")
    env = {k: v for k, v in os.environ.items()
           if not k.upper().startswith(drop) and k != "PSPH_NO_MPI"}
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    if tmpdir is not None:
        env["TMPDIR"] = str(tmpdir)
    return env


def run_on_two_ranks(tmp_path, name, source, timeout):
    """Run the script ``source`` (dedented) as ``tmp_path/name`` on two MPI
    ranks, from ``tmp_path``: the finished process and its whole output."""
    script = tmp_path / name
    script.write_text(textwrap.dedent(source))
    out = subprocess.run([*mpiexec_command(2), sys.executable, str(script)], env=clean_env(),
                         capture_output=True, text=True, timeout=timeout, cwd=tmp_path)
    return out, out.stdout + out.stderr


@pytest.mark.parametrize("how", sorted(SCRIPTS))
def test_failure_on_one_rank_ends_the_job(tmp_path, how):
    out, text = run_on_two_ranks(tmp_path, "fail.py", SCRIPTS[how], timeout=30)
    assert out.returncode != 0, text
    assert "psph: rank 1 of 2 failed: RuntimeError: boom on purpose" in out.stderr, text
    assert "Traceback" in out.stderr, text
    assert "not reached" not in out.stdout, text


def test_an_exit_on_one_rank_before_set_up_ends_the_job(tmp_path):
    """MPI starts when psph's application module is imported, so the other
    ranks' watchdog sees a rank that left before it set anything up (it
    used to leave them waiting in MPI's start-up forever)."""
    out, text = run_on_two_ranks(tmp_path, "leave.py", EXIT_BEFORE_SETUP, timeout=30)
    assert out.returncode != 0, text
    assert "but rank 1 has exited" in out.stderr, text
    assert "not reached" not in out.stdout, text


#: --post-process on two ranks: rank 0 takes a while to write its report,
#: rank 1 has nothing to do
POST_PROCESS = """
    import os, time
    from psph.solver.application import Application

    class Report(Application):
        def post_process(self, info_fname_or_directory):
            if self.comm.rank != 0:
                return
            time.sleep(1.0)
            with open(os.path.join(info_fname_or_directory, "report.txt"), "w") as fh:
                fh.write("done")
            print("report written", flush=True)

    Report(fname="report").run(["--post-process", "."])
    print("not reached", flush=True)
"""


def test_post_process_on_ranks_ends_after_rank_0_has_written(tmp_path):
    """PySPH's --post-process stops every rank after post_process, as a
    collective exit: rank 1, done at once, used to end the whole job (MPI
    Abort) while rank 0 was still writing its report."""
    out, text = run_on_two_ranks(tmp_path, "report.py", POST_PROCESS, timeout=60)
    assert out.returncode == 0, text
    assert (tmp_path / "report.txt").read_text() == "done", text
    assert "report written" in out.stdout and "not reached" not in out.stdout, text
    assert "sys.exit" not in out.stderr and "Abort" not in out.stderr, text


def test_serial_guard_reraises():
    comm = SerialCommunicator()
    with pytest.raises(KeyError, match="x"):
        with abort_on_exception(comm):
            raise KeyError("x")
    hook = sys.excepthook
    install_abort_on_exception(comm)
    assert sys.excepthook is hook  # nothing installed in a serial run
    try:
        raise ValueError("bad value")
    except ValueError as exc:
        msg = failure_message(comm, type(exc), exc, exc.__traceback__)
    assert msg.startswith("psph: rank 0 of 1 failed: ValueError: bad value\n")
    assert "Traceback" in msg


@pytest.mark.parametrize("signal_name", ["SIGINT", "SIGTERM"])
def test_a_ctrl_c_or_sigterm_is_one_line_without_a_traceback(signal_name):
    from psph.solver.application import Terminated
    comm = SerialCommunicator()
    try:
        raise Terminated if signal_name == "SIGTERM" else KeyboardInterrupt
    except KeyboardInterrupt as exc:
        msg = failure_message(comm, type(exc), exc, exc.__traceback__)
    how = "terminated (SIGTERM)" if signal_name == "SIGTERM" else \
        "interrupted (Ctrl-C, SIGINT)"
    assert msg == f"psph: rank 0 of 1 was {how}; the whole job ends"


#: rank 1 gets SIGTERM at step 2 (as from kill, or mpiexec passing it on)
SIGTERM_ON_RANK_1 = """
    import os, signal, sys
    sys.path.insert(0, {tests!r})
    from periodic_app import PeriodicShear
    from psph.solver.tools import Tool

    class Kill(Tool):
        def __init__(self, rank):
            self.rank = rank

        def pre_step(self, solver):
            if solver.count == 2 and self.rank == 1:
                os.kill(os.getpid(), signal.SIGTERM)

    class App(PeriodicShear):
        def create_tools(self):
            return [Kill(self.comm.rank)]

    App(fname="periodic").run(["--nx", "8", "-q", "--no-progress", "--max-steps", "6",
                               "--pfreq", "1", "-d", "out"])
    print("not reached", flush=True)
"""


#: each rank runs its own one-rank application (a sweep); rank 1's fails in
#: set-up while rank 0 works on, outside any collective
ONE_RANK_APPS = """
    import sys, time
    sys.path.insert(0, {tests!r})
    from periodic_app import PeriodicShear
    from psph.parallel import get_communicator

    world = get_communicator()

    class Failing(PeriodicShear):
        def create_particles(self):
            if world.rank == 1:
                raise RuntimeError("boom in a one-rank run")
            return super().create_particles()

    app = Failing(fname="sweep", comm=world.split(world.rank))
    app.run(["--nx", "8", "--max-steps", "1", "-q", "--disable-output",
             "-d", "out%d" % world.rank])
    time.sleep(60)  # (rank 0: more work; the job must not wait for it)
    print("not reached", flush=True)
"""


def test_sigterm_on_one_rank_ends_the_job_saying_where_it_stopped(tmp_path):
    """SIGTERM ended a rank at once: the launcher said only "Terminated
    (signal 15)". Now the rank says where the run stopped and which output
    file is the last complete one, and ends the job."""
    tests = os.path.join(ROOT, "tests")
    out, text = run_on_two_ranks(tmp_path, "terminated.py",
                                 SIGTERM_ON_RANK_1.format(tests=tests), timeout=300)
    assert out.returncode != 0, text
    assert "psph: rank 1 of 2 was terminated (SIGTERM); the whole job ends" in text, text
    assert ("psph: terminated (SIGTERM) at iteration 2, t = " in text
            and "the last complete output file is out/periodic_2.hdf5" in text), text
    assert "Traceback" not in text and "not reached" not in text, text


def test_a_crash_in_a_one_rank_run_inside_a_larger_job_ends_the_job(tmp_path):
    """An application given a one-rank communicator inside an MPI job (one
    run of a sweep per rank) keeps the job's abort hook: its crash ends the
    whole job at once with its message. It used to take the hook away, so
    the crashed rank left and the others worked on (or waited for it)."""
    import time

    start = time.monotonic()
    tests = os.path.join(ROOT, "tests")
    out, text = run_on_two_ranks(tmp_path, "sweep.py", ONE_RANK_APPS.format(tests=tests),
                                 timeout=50)
    assert out.returncode != 0, text
    assert "psph: rank 1 of 2 failed: RuntimeError: boom in a one-rank run" in out.stderr, text
    assert "not reached" not in out.stdout, text
    assert time.monotonic() - start < 40, text


FAULT_APP = os.path.join(ROOT, "tests", "fault_app.py")


def run_fault_app(tmp_path, ranks, *args, timeout=120):
    """tests/fault_app.py on ``ranks`` ranks (1: serially, no mpiexec)."""
    launch = [] if ranks == 1 else mpiexec_command(ranks)
    out = subprocess.run([*launch, sys.executable, FAULT_APP, "-q", "--no-progress",
                          "--max-steps", "2", "-d", str(tmp_path / "out"), *args],
                         env=clean_env(), capture_output=True, text=True, timeout=timeout,
                         cwd=tmp_path)
    return out, out.stdout + out.stderr


@pytest.mark.parametrize("ranks", [1, 2, 3])
def test_a_bad_option_value_is_said_once_as_argparse_says_it(tmp_path, ranks):
    """A scene's own check of an option (an OptionError in
    consume_user_options) printed its traceback once per rank; now one line,
    ``PROG: error: MESSAGE``, and status 2 on every rank, as argparse's
    errors; the job ends at once."""
    out, text = run_fault_app(tmp_path, ranks, "--fault-step", "-1")
    assert out.returncode == 2, text
    assert out.stderr.strip() == "fault_app.py: error: --fault-step must be >= 0, got -1", text
    # argparse's own errors too: once
    out, text = run_fault_app(tmp_path, ranks, "--no-such-option")
    assert out.returncode == 2 and text.count("unrecognized arguments: --no-such-option") == 1


@pytest.mark.parametrize("ranks", [1, 2, 3])
def test_a_scenes_bug_in_its_option_checks_keeps_its_traceback(tmp_path, ranks):
    """Only an OptionError of consume_user_options is a bad option value
    (one line, status 2): any other exception there, a numpy broadcast
    error say (a ValueError too), is the scene's bug and is said with its
    traceback (once), status 1. It used to read as a bad option."""
    out, text = run_fault_app(tmp_path, ranks, "--fault", "options-bug")
    assert out.returncode == 1, text
    assert text.count("Traceback") == 1, text
    assert "self.offsets = np.zeros(3) + np.ones(2)" in text, text
    assert "ValueError: operands could not be broadcast together" in text, text
    assert "fault_app.py: error:" not in text, text


@pytest.mark.parametrize("ranks", [2, 3])
def test_a_start_up_error_on_every_rank_is_said_once(tmp_path, ranks):
    """A missing restart file, a bad mass: every rank raises the same error
    at start-up; it is printed once (one traceback, then the one line that
    names it and the ranks), and every rank ends with status 1."""
    missing = str(tmp_path / "nothere_10.hdf5")
    out, text = run_fault_app(tmp_path, ranks, "--restart", missing)
    assert out.returncode == 1, text
    assert text.count("Traceback") == 1 and text.count("FileNotFoundError: psph") == 2, text
    assert out.stderr.rstrip().splitlines()[-1] == (
        f"psph: the run could not start on all {ranks} ranks: FileNotFoundError: psph "
        f"output file {missing!r} does not exist; the whole job ends"), text
    assert "failed:" not in text  # (the per-rank abort line of the guard)
    out, text = run_fault_app(tmp_path, ranks, "--bad-mass", "negative")
    assert out.returncode == 1, text
    assert text.count("Traceback") == 1, text
    assert f"psph: the run could not start on all {ranks} ranks: ValueError: array " \
           "'fluid': particle gid 3 has mass m = -1.0" in text, text


@pytest.mark.parametrize("ranks", [2, 3])
def test_a_start_up_error_on_one_rank_names_it_and_ends_every_rank(tmp_path, ranks):
    out, text = run_fault_app(tmp_path, ranks, "--fault", "create", "--fault-rank", "1",
                              timeout=60)
    assert out.returncode == 1, text
    assert text.count("Traceback") == 1 and "rank 1's traceback:" in text, text
    assert out.stderr.rstrip().splitlines()[-1] == (
        f"psph: the run could not start on rank 1 of {ranks}: RuntimeError: injected fault "
        "in create_particles on rank 1; the whole job ends"), text


#: rank 0 gets SIGTERM in the time loop and its MPI Abort never returns
ABORT_HANGS = """
    import os, signal, sys, time
    sys.path.insert(0, {tests!r})
    from periodic_app import PeriodicShear
    from psph.parallel import communicator, get_communicator
    from psph.solver.tools import Tool

    communicator.ABORT_GRACE = 1.0
    comm = get_communicator()

    class Hanging:
        def __init__(self, inner):
            self.inner = inner
        def __getattr__(self, name):
            return getattr(self.inner, name)
        def Abort(self, code=1):
            time.sleep(600)

    class Kill(Tool):
        def pre_step(self, solver):
            if solver.count == 2 and comm.rank == 0:
                comm.mpi_comm = Hanging(comm.mpi_comm)
                os.kill(os.getpid(), signal.SIGTERM)

    class App(PeriodicShear):
        def create_tools(self):
            return [Kill()]

    App(fname="periodic").run(["--nx", "8", "--no-plot", "-q", "--no-progress",
                               "--max-steps", "20", "--pfreq", "100"])
    print("not reached", flush=True)
"""


def test_an_mpi_abort_that_does_not_return_is_bounded(tmp_path):
    """SIGTERM on one rank ends the job through MPI Abort; an Abort that did
    not return kept that rank, and the others waiting for it, for good. Past
    ABORT_GRACE the rank is ended from outside, and mpiexec ends the rest."""
    import time
    t0 = time.monotonic()
    out, text = run_on_two_ranks(tmp_path, "abort.py", ABORT_HANGS.format(
        tests=os.path.join(ROOT, "tests")), timeout=120)
    assert time.monotonic() - t0 < 60, text
    assert out.returncode != 0 and "not reached" not in text, text
    assert "psph: rank 0 of 2 was terminated (SIGTERM); the whole job ends" in text, text
    assert "psph: rank 0 of 2: MPI Abort has not ended the job within 1 s" in text, text


@pytest.mark.parametrize("ranks", [1, 2, 3])
@pytest.mark.parametrize("fault", ["disk-full", "xdmf-full"])
def test_a_full_disk_ends_the_run_with_one_message(tmp_path, ranks, fault):
    """An output that cannot be written (a full disk: the particle file, or
    rank 0's XDMF update) printed every rank's chained traceback (112 lines
    on 3 ranks). Now one message, once, like Ctrl-C's: the file, why, the
    last good output and what to do; status 1 on every rank; the traceback
    only in the log file and, with -v, on the console."""
    out_dir = tmp_path / "out"
    args = ["--max-steps", "6", "--pfreq", "2", "--fault", fault, "--fault-step", "4"]
    out, text = run_fault_app(tmp_path, ranks, *args)
    assert out.returncode == 1, text
    assert "Traceback" not in text and "failed:" not in text, text
    lines = text.strip().splitlines()
    assert len(lines) == 3, text
    ranks_said = f" (on all {ranks} ranks)" if ranks > 1 else ""
    if fault == "disk-full":
        assert lines[0] == (f"psph: OutputWriteError{ranks_said}: could not write psph output "
                            f"file '{out_dir / 'fault_4.hdf5'}': " + ("rank 0: " if ranks > 1
                                                                     else "")
                            + "OSError: [Errno 28] No space left on device"), text
        last = out_dir / "fault_2.hdf5"
    else:
        assert lines[0] == (f"psph: OutputWriteError{ranks_said}: could not update the XDMF "
                            f"series '{out_dir / 'fault.xdmf'}': OSError: [Errno 28] No space "
                            "left on device"), text
        last = out_dir / "fault_4.hdf5"
    assert lines[1].startswith("psph: the run stopped at iteration 4, t = 0.004, because its "
                               f"output could not be written; the last good output is {last}")
    assert lines[2] == (f"psph: make room for the output (or write it elsewhere with -d DIR), "
                        f"then continue with --restart {last} (the traceback: in "
                        f"{out_dir / 'fault.log'}, and on the console with -v)"), text
    assert (out_dir / "fault.log").read_text().count("OSError: [Errno 28]") >= 2
    # -v: the traceback too, once
    out, text = run_fault_app(tmp_path, ranks, *args, "-v")
    assert out.returncode == 1, text
    assert text.count("psph: the traceback of the output that failed:") == 1, text
    assert text.count("raise error from exc") == 1, text


@pytest.mark.parametrize("ranks", [2, 3])
def test_wrong_smoothing_lengths_of_every_ranks_share_are_counted_once(tmp_path, ranks):
    """A scene that each rank creates its share of (the dam break) with
    ``--hdx 0``: each rank named its own first particle and its own count
    ("1089 particles are wrong" twice, in one line per rank). Now the run's
    first wrong particle and the run's count, once, the serial run's words."""
    from example_helpers import example_path

    def run(launch):
        out = subprocess.run([*launch, sys.executable, example_path("dam_break"), "-q",
                              "--dx", "0.03", "--hdx", "0", "--max-steps", "1",
                              "-d", str(tmp_path / "out")], env=clean_env(),
                             capture_output=True, text=True, timeout=300, cwd=tmp_path)
        return out, out.stdout + out.stderr

    out, text = run([])
    assert out.returncode == 1, text
    serial = text.strip().splitlines()[-1]
    assert serial.startswith("ValueError: array 'fluid': particle gid 0 has smoothing length "
                             "h = 0.0; it must be positive and finite ("), text
    out, text = run(mpiexec_command(ranks))
    assert out.returncode == 1, text
    assert out.stderr.rstrip().splitlines()[-1] == (
        f"psph: the run could not start on all {ranks} ranks: {serial}; the whole job "
        "ends"), text
    assert text.count("Traceback") == 1 and "rank 1:" not in text, text


def test_the_ranks_wrong_inputs_merge_into_the_runs():
    from psph.solver.solver import merge_input_errors

    per_rank = [[("fluid", "h", "gid 3", 0.0, 2)],
                [("fluid", "m", "gid 10", -1.0, 1), ("fluid", "h", "gid 12", -0.5, 4)],
                [],
                [("wall", "h", "gid 40", 0.0, 1), ("fluid", "m", "gid 30", -2.0, 5)]]
    assert merge_input_errors(per_rank, ["fluid", "wall"]) == [
        ("fluid", "m", "gid 10", -1.0, 6), ("fluid", "h", "gid 3", 0.0, 6),
        ("wall", "h", "gid 40", 0.0, 1)]


#: SIGINT while a weakref callback runs (as h5py's do) before step {step}, on
#: every rank: Python drops the KeyboardInterrupt there ("Exception ignored")
SIGINT_IN_WEAKREF_CALLBACK = """
    import signal, sys, weakref
    sys.path.insert(0, {tests!r})
    from periodic_app import PeriodicShear
    from psph.solver.tools import Tool

    signal.signal(signal.SIGINT, signal.default_int_handler)  # (as in a terminal)

    class Thing:
        pass

    class CtrlC(Tool):
        def pre_step(self, solver):
            if solver.count == {step} - 1:
                thing = Thing()
                ref = weakref.ref(thing, lambda r: signal.raise_signal(signal.SIGINT))
                del thing
                assert ref() is None

    class App(PeriodicShear):
        def create_tools(self):
            return [CtrlC()]

    App(fname="periodic").run(["--nx", "8", "-q", "--no-progress", "--max-steps", "6",
                               "--pfreq", "1", "-d", "out"])
    print("not reached", flush=True)
"""


@pytest.mark.parametrize("ranks", [1, 2, 3])
@pytest.mark.parametrize("step", [3, 6])
def test_a_ctrl_c_dropped_in_a_weakref_callback_is_not_printed_and_stops_the_run(
        tmp_path, ranks, step):
    """Ctrl-C under MPI printed ``Exception ignored in ... KeyboardInterrupt``
    and its traceback on some ranks (h5py's weakref callbacks): the
    interrupt, noted by psph's handler, stops the run before its next step,
    so that traceback is left out. One dropped in the last step (6 of 6)
    stops the run too as the loop ends (it ran on to a normal end)."""
    script = tmp_path / "ctrl_c.py"
    script.write_text(textwrap.dedent(SIGINT_IN_WEAKREF_CALLBACK.format(
        tests=os.path.join(ROOT, "tests"), step=step)))
    launch = mpiexec_command(ranks) if ranks > 1 else []
    out = subprocess.run([*launch, sys.executable, str(script)], env=clean_env(),
                         capture_output=True, text=True, timeout=300, cwd=tmp_path)
    text = out.stdout + out.stderr
    assert out.returncode != 0, text
    assert "Exception ignored" not in text and "Traceback" not in text, text
    # (the step it came in is made; the next one is not)
    assert f"psph: interrupted (Ctrl-C) at iteration {step}, t = " in text, text
    assert "not reached" not in text, text


@pytest.mark.parametrize("ranks", [2, 3])
def test_an_error_in_planning_the_equations_is_said_once(tmp_path, ranks):
    """An error after the agreed start-up blocks, in the solver's set-up (an
    equation's property the particles lack: every rank plans alike) was
    printed by every rank, traceback and all. Now the ranks agree on it
    before the compile: one traceback, one line naming it, status 1."""
    out, text = run_fault_app(tmp_path, ranks, "--fault", "no-property")
    assert out.returncode == 1, text
    assert text.count("Traceback") == 1 and "failed:" not in text, text
    assert out.stderr.rstrip().splitlines()[-1] == (
        f"psph: the run could not start on all {ranks} ranks: CodeGenerationError: "
        f"ContinuityEquation.initialize ({ROOT}/psph/sph/basic_equations.py, line 67): "
        "particle array 'fluid' has no property 'arho' (did you mean 'rho'? or add it with "
        "fluid.add_property('arho')); the whole job ends"), text
