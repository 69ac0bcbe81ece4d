"""Fault injection and bad input: psph stops with a message that names the
problem, never hangs, never goes on silently.

Each case runs the small periodic scene of ``tests/fault_app.py`` as a user
would (a new process; MPI cases under ``mpiexec -n 2`` with a timeout, so
that a hang fails the test instead of hanging the suite) and asserts the
message or the recovery, not only the exit status. The slow cases (long
runs, a full disk, kills at random moments) are in
``scripts/fault_injection.py``.
"""

import math
import os
import re
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from psph.solver.solver import SimulationError, Solver, SolverSettingsError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
APP = os.path.join(ROOT, "tests", "fault_app.py")
MPIEXEC = os.path.join(os.path.dirname(sys.executable), "mpiexec")
NX = "12"  # 144 particles: fast to step


def _env():
    drop = ("PMI_", "PMIX_", "HYDRA_", "MPI", "OMPI_", "MPICH_", "I_MPI_", "SLURM_")
    env = {k: v for k, v in os.environ.items() if not k.upper().startswith(drop)}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (ROOT, env.get("PYTHONPATH")) if p)
    return env


def run_app(out_dir, *args, ranks=1, timeout=120):
    """Run the fault scene; returns (returncode, stdout + stderr, seconds)."""
    cmd = [sys.executable, APP, "-d", str(out_dir), "--nx", NX, "--no-progress", *args]
    if ranks > 1:
        cmd = [MPIEXEC, "-n", str(ranks)] + cmd
    start = time.monotonic()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                              cwd=ROOT, env=_env())
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(f"{' '.join(args)} hung for {timeout} s:\n"
                             f"{exc.stdout}\n{exc.stderr}") from None
    return proc.returncode, proc.stdout + proc.stderr, time.monotonic() - start


# -- bad settings: errors at start-up -------------------------------------------------------

@pytest.mark.parametrize("args, message", [
    (["--dt", "0", "--no-adaptive-timestep"],
     "argument --dt/--timestep: must be a positive finite number, got '0'"),
    (["--dt", "-0.001"],
     "argument --dt/--timestep: must be a positive finite number, got '-0.001'"),
    (["--dt", "nan"], "argument --dt/--timestep: must be a positive finite number, got 'nan'"),
    (["--tf", "nan"], "argument --tf: must be a finite number >= 0, got 'nan'"),
    (["--tf", "inf"], "argument --tf: must be a finite number >= 0, got 'inf'"),
    (["--pfreq", "-1"], "argument --pfreq: must be an integer >= 0, got '-1'"),
    (["--cfl", "0"], "argument --cfl: must be a positive finite number, got '0'"),
    (["--max-steps", "-5"], "argument --max-steps: must be an integer >= 0, got '-5'"),
])
def test_bad_command_line_values_are_errors(tmp_path, args, message):
    code, out, _ = run_app(tmp_path, *args)
    assert code == 2, out
    assert message in out, out


def test_bad_solver_settings_are_errors_at_start():
    cases = [({"dt": 0.0}, "the time step dt = 0.0 must be a positive finite number"),
             ({"dt": -1e-3}, "the time step dt = -0.001"),
             ({"tf": math.nan}, "the final time tf = nan must be a finite number"),
             ({"tf": math.inf}, "the final time tf = inf"),
             ({"cfl": 0.0, "adaptive_timestep": True}, "the CFL number cfl = 0.0"),
             ({"cfl": math.nan, "adaptive_timestep": True}, "the CFL number cfl = nan"),
             ({"pfreq": -1}, "the output frequency pfreq = -1 must be >= 0"),
             ({"max_steps": -1}, "max_steps = -1 must be >= 0"),
             ({"output_at_times": [0.1, math.nan]}, "output_at_times holds nan")]
    for kwargs, message in cases:
        with pytest.raises(SolverSettingsError, match=message.replace("(", r"\(")):
            Solver(dim=2, **kwargs).check_settings()
    Solver(dim=2, dt=1e-4, tf=1.0).check_settings()  # sane settings pass


def test_final_time_before_the_restart_time_is_an_error():
    s = Solver(dim=2, dt=1e-3, tf=0.1)
    s.load_restart_state({"t": 0.2, "dt": 1e-3, "iteration": 200, "count": 3})
    with pytest.raises(SolverSettingsError,
                       match=r"the final time tf = 0.1 is before the current time t = 0.2 "
                             r"\(the restart time\)"):
        s.check_settings()


def test_a_restart_time_that_is_not_finite_is_an_error():
    """A restart file whose solver data hold t = nan ran its steps to t = nan."""
    s = Solver(dim=2, dt=1e-3, tf=0.1)
    s.load_restart_state({"t": math.nan, "dt": 1e-3, "iteration": 20})
    with pytest.raises(SolverSettingsError,
                       match=r"the current time t = nan \(the restart time\) must be a "
                             r"finite number"):
        s.check_settings()


class _NaNStep:
    """An integrator whose adaptive step comes out NaN."""

    def compute_time_step(self, dt, cfl):
        return math.nan


def test_non_finite_computed_time_step_stops_at_the_step():
    s = Solver(dim=2, integrator=_NaNStep(), dt=1e-3, tf=1.0, adaptive_timestep=True)
    s.iteration, s.t = 7, 0.007
    with pytest.raises(SimulationError, match=r"the adaptive time step computed after "
                                              r"iteration 7, t = 0.007, is nan"):
        s._step_size()
    s.adaptive_timestep = False
    s.dt_user = 0.0  # a fixed step that became zero after start-up
    with pytest.raises(SimulationError, match="the time step for iteration 8"):
        s._step_size()


# -- bad particles ----------------------------------------------------------------------------

def test_negative_or_nan_mass_is_an_error(tmp_path):
    for bad in ("negative", "nan"):
        code, out, _ = run_app(tmp_path / bad, "--bad-mass", bad, "--max-steps", "2")
        assert code != 0, out
        assert "array 'fluid': particle gid 3 has mass m = " in out, out
        assert "a mass must be positive and finite (1 particles are wrong)" in out, out


def test_zero_mass_and_z_in_2d_are_warnings(tmp_path):
    code, out, _ = run_app(tmp_path, "--bad-mass", "zero", "--z-offset", "0.5",
                           "--max-steps", "2")
    assert code == 0, out
    assert "array 'fluid': 1 particles have zero mass (first gid 3)" in out, out
    assert "array 'fluid': 144 particles have z != 0 in a 2D run (first gid 0, z = 0.5); " \
           "a 2D run ignores z" in out, out


def test_a_restart_read_that_never_returns_ends_the_run_naming_the_file(tmp_path):
    """libhdf5 loops forever, holding the GIL, on some damaged metadata: a
    serial restart from such a file hung."""
    path = os.path.join(tmp_path, "fault_2.hdf5")
    open(path, "wb").close()  # (never read: the read of its metadata does not return)
    for ranks in (1, 2):
        code, out, _ = run_app(tmp_path / f"again{ranks}", "--restart", path, "--max-steps",
                               "4", "--hang-restart-read", ranks=ranks, timeout=60)
        assert code != 0, out
        assert f"psph: reading the metadata of the restart file {path!r} has not finished " \
               "in 1 s: the file is damaged" in out, out


def test_tf_below_the_restart_time_is_an_error(tmp_path):
    code, out, _ = run_app(tmp_path, "--max-steps", "4", "--pfreq", "2")
    assert code == 0, out
    last = os.path.join(tmp_path, "fault_4.hdf5")
    assert os.path.exists(last), os.listdir(tmp_path)
    code, out, _ = run_app(tmp_path, "--restart", last, "--tf", "1e-6")
    assert code != 0, out
    assert "the final time tf = 1e-06 is before the current time t = " in out, out
    assert "(the restart time)" in out, out


# -- health: the loaded state, the property that first went bad, by gid ----------------------

def test_nan_density_in_a_restart_file_is_found_before_the_first_step(tmp_path):
    code, out, _ = run_app(tmp_path, "--max-steps", "2", "--pfreq", "2")
    assert code == 0, out
    path = os.path.join(tmp_path, "fault_2.hdf5")
    with h5py.File(path, "r+") as f:
        gid = f["particles/fluid/arrays/gid"][:]
        rho = f["particles/fluid/arrays/rho"]
        row = int(np.flatnonzero(gid == 40)[0])
        rho[row] = np.nan
    code, out, _ = run_app(tmp_path / "again", "--restart", path, "--max-steps", "4")
    assert code != 0, out
    assert "run stopped at iteration 2" in out, out
    assert "(in the state loaded for the restart)" in out, out
    assert "array 'fluid', particle gid 40" in out, out
    assert "property 'rho' is nan (1 particles)" in out, out


def test_nan_position_from_a_callback_is_named_after_the_callbacks(tmp_path):
    code, out, _ = run_app(tmp_path, "--fault", "nan-x", "--fault-step", "2",
                           "--max-steps", "5")
    assert code != 0, out
    assert "run stopped at iteration 2" in out, out
    assert "(after the post-step callbacks)" in out, out
    assert "particle gid 0" in out and "property 'x' is nan" in out, out


def test_first_bad_property_is_named_upstream(tmp_path):
    # rho, u and x all bad at once: rho (what the others are computed from)
    # is named, the others listed.
    from psph.base.utils import get_particle_array_wcsph
    pa = get_particle_array_wcsph(name="fluid", x=np.arange(5.0), y=np.zeros(5), h=1.0,
                                  m=1.0, rho=1.0)
    pa.gid[:] = np.arange(100, 105)
    pa.x[2] = pa.u[2] = pa.u[3] = pa.rho[2] = np.nan
    s = Solver(dim=2)
    s.particles = [pa]
    with pytest.raises(SimulationError) as info:
        s.check_health(all_props=True, when="in a test")
    msg = str(info.value)
    assert "(in a test): array 'fluid', particle gid 102" in msg
    assert "property 'rho' is nan (1 particles); also not finite: u (2), x (1)" in msg


# -- MPI: one rank leaves or stalls ----------------------------------------------------------

def _mpi_available():
    return os.path.exists(MPIEXEC)


mpiexec_only = pytest.mark.skipif(not _mpi_available(), reason="no mpiexec beside python")


@mpiexec_only
@pytest.mark.parametrize("kind, status", [("exit0", 0), ("exit3", 3)])
def test_sys_exit_on_one_rank_ends_the_job(tmp_path, kind, status):
    code, out, seconds = run_app(tmp_path, "--fault", kind, "--fault-rank", "1",
                                 "--max-steps", "50", ranks=2, timeout=90)
    assert f"psph: rank 1 of 2 called sys.exit({status}) at " in out, out
    assert "in post_step" in out and "the whole job ends" in out, out
    assert code == status, out


@mpiexec_only
def test_sys_exit_outside_the_application_ends_the_job(tmp_path):
    # Rank 1 leaves before the scene exists; rank 0 waits in its first
    # collective and learns from the watchdog that rank 1 is gone.
    script = tmp_path / "early_exit.py"
    script.write_text(
        "import sys\n"
        f"sys.path.insert(0, {os.path.join(ROOT, 'tests')!r})\n"
        "from psph.parallel import get_communicator\n"
        "from fault_app import FaultyShear\n"
        "if get_communicator().rank == 1:\n"
        "    sys.exit(0)\n"
        f"FaultyShear(fname='early').run(['-d', {str(tmp_path)!r}, '--nx', '{NX}', "
        "'--max-steps', '5', '-q'])\n")
    start = time.monotonic()
    proc = subprocess.run([MPIEXEC, "-n", "2", sys.executable, str(script)],
                          capture_output=True, text=True, timeout=90, env=_env(), cwd=ROOT)
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0, out
    assert "psph: rank 0 of 2 waits in " in out, out
    assert "but rank 1 has exited" in out and "so it will never arrive" in out, out
    assert time.monotonic() - start < 60


@mpiexec_only
def test_stalled_rank_is_named_by_the_watchdog(tmp_path):
    code, out, seconds = run_app(tmp_path, "--fault", "stall", "--fault-rank", "1",
                                 "--max-steps", "50", "--collective-timeout", "3",
                                 ranks=2, timeout=120)
    assert code != 0, out
    assert re.search(r"psph: collective watchdog: rank 0 of 2 waited [34] s in \w+ "
                     r"\(collective #\d+\) at psph/", out), out
    assert "rank 1 did not arrive: it is at tests/fault_app.py:" in out, out
    assert "in post_step" in out, out


# -- output: one owner per directory, a full disk, dead writers, another scene's file ---------

def test_second_run_in_the_same_directory_is_refused(tmp_path):
    from psph.solver.io import DirectoryInUseError, DirectoryLock
    first = subprocess.Popen([sys.executable, APP, "-d", str(tmp_path), "--nx", NX,
                              "--no-progress", "-q", "--fault", "stall", "--fault-rank", "0",
                              "--max-steps", "50"], cwd=ROOT, env=_env(),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lock_file = tmp_path / ".psph.lock"
        deadline = time.monotonic() + 60
        while not (lock_file.exists() and lock_file.stat().st_size > 0):
            assert first.poll() is None, first.communicate()
            assert time.monotonic() < deadline, "the first run did not start"
            time.sleep(0.1)
        code, out, _ = run_app(tmp_path, "--max-steps", "2")
        assert code != 0, out
        assert f"the output directory {tmp_path} is in use by another psph run (process " \
               f"{first.pid} of user " in out, out
        assert "fault_app.py" in out and "choose another directory with -d" in out, out
        with pytest.raises(DirectoryInUseError):
            DirectoryLock(str(tmp_path)).acquire()
    finally:
        first.kill()
        first.wait()
    # the lock dies with its owner: the directory is free again
    code, out, _ = run_app(tmp_path, "--max-steps", "2")
    assert code == 0, out


def test_temporary_files_of_dead_writers_are_removed(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    stale = tmp_path / f".fault_40.hdf5.tmp-{dead}"
    alive = tmp_path / f".fault_41.hdf5.tmp-{os.getpid()}"  # a live writer's
    other = tmp_path / ".notes.txt"
    for p in (stale, alive, other):
        p.write_bytes(b"partial")
    code, out, _ = run_app(tmp_path, "--max-steps", "2")
    assert code == 0, out
    assert not stale.exists() and alive.exists() and other.exists()
    assert "removed 1 temporary files left in" in (tmp_path / "fault.log").read_text()


def test_restart_from_another_scene_or_other_parameters(tmp_path):
    code, out, _ = run_app(tmp_path / "a", "--max-steps", "2", "--pfreq", "2")
    assert code == 0, out
    restart = str(tmp_path / "a" / "fault_2.hdf5")
    with h5py.File(restart, "r") as f:
        import json
        scene = json.loads(f.attrs["parameters"])["scene"]
    assert scene["application"] == "FaultyShear" and scene["options"]["nx"] == int(NX)
    # the same scene restarts silently
    code, out, _ = run_app(tmp_path / "b", "--restart", restart, "--max-steps", "3")
    assert code == 0 and "does not match" not in out, out
    # another spacing is an error that says what differs
    code, out, _ = run_app(tmp_path / "c", "--restart", restart, "--max-steps", "3",
                           "--nx", "16")
    assert code != 0, out
    assert "RestartMismatchError" in out and "option 'nx': 12 in the file, 16 now" in out, out
    assert "--restart-override" in out, out
    # ... unless overridden, and then the summary and the info file say what ran
    code, out, _ = run_app(tmp_path / "d", "--restart", restart, "--max-steps", "3",
                           "--nx", "16", "--restart-override")
    assert code == 0, out
    assert "differences from the file (overridden): option 'nx': 12 in the file, 16 now" \
        in out, out
    import json
    info = json.loads((tmp_path / "d" / "fault.info").read_text())
    assert info["restart"]["file"] == restart and info["restart"]["overridden"]
    # another scene's file
    script = tmp_path / "other_scene.py"
    script.write_text(f"import sys\nsys.path.insert(0, {os.path.join(ROOT, 'tests')!r})\n"
                      "from fault_app import FaultyShear\n"
                      "class OtherScene(FaultyShear):\n    pass\n"
                      "OtherScene(fname='other').run()\n")
    proc = subprocess.run([sys.executable, str(script), "-d", str(tmp_path / "e"), "--nx", NX,
                           "--restart", restart, "--max-steps", "3", "-q"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT, env=_env())
    assert proc.returncode != 0
    assert "the file was written by the scene 'FaultyShear', this run is 'OtherScene'" \
        in proc.stderr, proc.stderr


def test_write_error_stops_cleanly_naming_the_last_good_output(tmp_path, monkeypatch):
    # A full disk, simulated: the third file's write fails with ENOSPC. (A
    # real full file system is in scripts/fault_injection.py.)
    import errno

    from psph.solver.io import OutputWriteError, atomic
    real = atomic.reserve_space
    calls = []

    def failing(path, nbytes):
        if os.path.basename(path).startswith(".fault_4.hdf5"):
            calls.append(path)
            with open(path, "wb") as fh:
                fh.write(b"\0" * 100)  # part of it, as a full disk leaves it
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(path, nbytes)

    monkeypatch.setattr(atomic, "reserve_space", failing)
    sys.path.insert(0, os.path.join(ROOT, "tests"))
    try:
        from fault_app import FaultyShear
    finally:
        sys.path.pop(0)
    app = FaultyShear(fname="fault")
    with pytest.raises(OutputWriteError) as info:
        app.run(["-d", str(tmp_path), "--nx", NX, "--max-steps", "6", "--pfreq", "2", "-q"])
    msg = str(info.value)
    assert "No space left on device" in msg
    assert "the run stopped at iteration 4" in msg
    assert f"the last good output is {tmp_path / 'fault_2.hdf5'}" in msg
    assert calls and not [n for n in os.listdir(tmp_path) if ".tmp-" in n]
    assert not (tmp_path / "fault_4.hdf5").exists()
    app._release_output_directory()


def test_bad_smoothing_length_is_an_error_naming_the_particle():
    from psph.base.utils import get_particle_array

    for bad in (0.0, -0.1, math.nan, math.inf):
        fluid = get_particle_array(name="fluid", x=[0.0, 0.1, 0.2], y=[0.0, 0.0, 0.0],
                                   m=[1.0, 1.0, 1.0], h=[0.1, 0.1, 0.1], gid=[7, 8, 9])
        fluid.h[1] = bad
        s = Solver(dim=2, dt=1e-3, tf=1.0)
        s.particles = [fluid]
        with pytest.raises(ValueError, match=r"array 'fluid': particle gid 8 has smoothing "
                                             r"length h = .*; it must be positive and "
                                             r"finite \(1 particles are wrong\)"):
            s.check_inputs()
    fluid.h[1] = 0.1
    s.check_inputs()  # all good again: no error
