"""MPI's start-up is watched: a rank that waits in MPI_Init for a rank that
failed before starting MPI ends the job (psph.parallel.start_watch).

Serial tests: the two-rank jobs are launched here with the mpiexec beside
the interpreter, with the environment of any enclosing MPI job removed.
"""

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from psph.parallel import start_watch
from psph.parallel.launcher import mpiexec_command

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: rank 1 fails before it imports psph; rank 0 starts MPI through psph and
#: used to wait for rank 1 in MPI_Init forever
FAIL_BEFORE_PSPH = {
    "import_error": """
        import os
        if (os.environ.get("PMI_RANK") or os.environ["OMPI_COMM_WORLD_RANK"]) == "1":
            import no_such_module_for_psph_tests  # noqa: F401
        from psph.solver.application import Application  # noqa: F401
        print("started MPI", flush=True)
    """,
    "syntax_error": """
        import os
        if (os.environ.get("PMI_RANK") or os.environ["OMPI_COMM_WORLD_RANK"]) == "1":
            import broken_helper  # noqa: F401
        from psph.parallel import get_communicator
        get_communicator().barrier()
        print("not reached", flush=True)
    """,
}

#: both ranks start MPI, rank 1 two seconds late (well within the timeout);
#: each then checks that its watcher has left and been reaped
HEALTHY_LATE_RANK = """
    import os, time
    if (os.environ.get("PMI_RANK") or os.environ["OMPI_COMM_WORLD_RANK"]) == "1":
        time.sleep(2.0)
    from psph.parallel import get_communicator
    from psph.parallel.start_watch import last_watcher_pid
    comm = get_communicator()
    pid = last_watcher_pid()
    assert pid is not None and pid != os.getpid()
    comm.barrier()
    time.sleep(0.5)
    try:
        os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:
        pass  # reaped
    else:
        raise AssertionError(f"rank {comm.rank}: watcher {pid} was not reaped")
    assert not os.path.exists(f"/proc/{pid}"), f"watcher {pid} is still there"
    print(f"rank {comm.rank} of {comm.size} ok", flush=True)
"""


def clean_env(**extra):
    drop = ("PMI_", "PMIX_", "HYDRA_", "MPI", "OMPI_", "MPICH_", "I_MPI_", "SLURM_",
            "PSPH_MPI_START")
    env = {k: v for k, v in os.environ.items() if not k.upper().startswith(drop)}
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    env.update(extra)
    return env


@pytest.mark.parametrize("how", sorted(FAIL_BEFORE_PSPH))
def test_a_rank_failing_before_importing_psph_ends_the_job(tmp_path, how):
    script = tmp_path / "fail.py"
    script.write_text(textwrap.dedent(FAIL_BEFORE_PSPH[how]))
    (tmp_path / "broken_helper.py").write_text("def f(:\n    pass\n")
    t0 = time.monotonic()
    out = subprocess.run([*mpiexec_command(2), sys.executable, str(script)],
                         env=clean_env(PSPH_MPI_START_TIMEOUT="3"), capture_output=True,
                         text=True, timeout=120, cwd=tmp_path)
    text = out.stdout + out.stderr
    assert out.returncode != 0, text
    assert "psph: rank 0 of 2: MPI did not start within 3 s: another rank probably failed " \
        "before starting MPI; see its error above" in out.stderr, text
    assert "PSPH_MPI_START_TIMEOUT" in out.stderr, text
    # the failing rank's own error is there too
    assert ("ModuleNotFoundError" if how == "import_error" else "SyntaxError") in out.stderr
    assert "not reached" not in out.stdout and "started MPI" not in out.stdout, text
    assert time.monotonic() - t0 > 3.0


def test_a_healthy_job_with_a_late_rank_is_not_ended_and_leaves_no_watcher(tmp_path):
    script = tmp_path / "late.py"
    script.write_text(textwrap.dedent(HEALTHY_LATE_RANK))
    out = subprocess.run([*mpiexec_command(2), sys.executable, str(script)],
                         env=clean_env(PSPH_MPI_START_TIMEOUT="15"), capture_output=True,
                         text=True, timeout=120, cwd=tmp_path)
    text = out.stdout + out.stderr
    assert out.returncode == 0, text
    assert "rank 0 of 2 ok" in out.stdout and "rank 1 of 2 ok" in out.stdout, text
    assert "did not start" not in text


def run_watched(inside, timeout, after="", env=None, wait=60):
    """A serial Python process that runs ``inside`` in a watcher of
    ``timeout`` seconds, then ``after``; it prints the watcher's pid first."""
    code = textwrap.dedent("""
        import os, signal, sys, time
        from psph.parallel import start_watch
        start_watch._TERM_GRACE = 1.0
        with start_watch.watch_mpi_start({timeout}) as watcher:
            print(watcher.pid, flush=True)
    """).format(timeout=timeout) + textwrap.indent(textwrap.dedent(inside), "    ") + \
        "\n" + textwrap.dedent(after)
    return subprocess.run([sys.executable, "-c", code], env=clean_env(**(env or {})),
                          capture_output=True, text=True, timeout=wait)


def test_the_watcher_ends_a_process_that_overruns_it():
    out = run_watched("time.sleep(30)", 1.0, env={"PMI_RANK": "1", "PMI_SIZE": "3"})
    assert out.returncode == -signal.SIGTERM, out.stderr
    assert out.stderr.startswith("psph: rank 1 of 3: MPI did not start within 1 s"), out.stderr


def test_the_watcher_kills_a_process_that_ignores_sigterm():
    out = run_watched("signal.signal(signal.SIGTERM, signal.SIG_IGN)\ntime.sleep(30)", 1.0)
    assert out.returncode == -signal.SIGKILL, out.stderr
    assert "MPI did not start within 1 s" in out.stderr, out.stderr


def test_a_block_that_ends_in_time_stops_and_reaps_the_watcher():
    out = run_watched("time.sleep(0.2)", 1.0, after="""
        assert watcher.pid is None  # stopped
        time.sleep(1.5)  # past the watcher's timeout: it must not act
        print("alive", flush=True)
    """)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[1] == "alive"
    assert out.stderr == ""
    assert not os.path.exists(f"/proc/{int(out.stdout.split()[0])}")


def test_time_the_watcher_is_stopped_does_not_count():
    """A job stopped (Ctrl-Z, frozen) and resumed is not ended for the stop."""
    out = run_watched("""
        os.kill(watcher.pid, signal.SIGSTOP)
        time.sleep(3.0)  # twice the timeout, the watcher stopped
        os.kill(watcher.pid, signal.SIGCONT)
        time.sleep(0.3)
    """, 1.5, after='print("alive", flush=True)')
    assert out.returncode == 0, out.stderr
    assert "alive" in out.stdout and out.stderr == ""


def test_the_watcher_leaves_when_its_process_dies():
    out = run_watched("os.kill(os.getpid(), signal.SIGKILL)", 60.0)
    assert out.returncode == -signal.SIGKILL
    pid = int(out.stdout.split()[0])
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            with open(f"/proc/{pid}/stat") as f:
                state = f.read().rsplit(")", 1)[1].split()[0]
        except FileNotFoundError:
            break
        if state == "Z":  # exited; whoever adopted it has not reaped it yet
            break
        time.sleep(0.05)
    else:
        pytest.fail(f"the watcher {pid} of a killed process is still running")


def test_no_watcher_when_turned_off(monkeypatch):
    monkeypatch.setenv("PSPH_MPI_START_TIMEOUT", "0")
    with start_watch.watch_mpi_start() as watcher:
        assert watcher is None


@pytest.mark.parametrize("raw", ["soon", "-1", "nan"])
def test_a_bad_timeout_names_the_variable(monkeypatch, raw):
    monkeypatch.setenv("PSPH_MPI_START_TIMEOUT", raw)
    with pytest.raises(ValueError, match=f"PSPH_MPI_START_TIMEOUT={raw!r}"):
        start_watch.start_timeout()


def test_the_default_timeout(monkeypatch):
    monkeypatch.delenv("PSPH_MPI_START_TIMEOUT", raising=False)
    assert start_watch.start_timeout() == start_watch.DEFAULT_TIMEOUT == 60.0
    monkeypatch.setenv("PSPH_MPI_START_TIMEOUT", "2.5")
    assert start_watch.start_timeout() == 2.5


def test_a_serial_run_forks_no_watcher():
    """Without a launcher psph starts no MPI, so nothing is watched (the
    serial start stays as it was)."""
    code = ("from psph.solver.application import Application\n"
            "from psph.parallel import get_communicator\n"
            "from psph.parallel.start_watch import last_watcher_pid\n"
            "assert get_communicator().size == 1\n"
            "print(last_watcher_pid())\n")
    out = subprocess.run([sys.executable, "-c", code], env=clean_env(), capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "None"


def test_the_timeout_is_read_as_the_collective_watchdogs(monkeypatch):
    """One reading of a timeout variable for both watchers (they were two
    copies of the same code): the same errors, the same values."""
    from psph.parallel import watchdog

    for raw, want in (("2.5", 2.5), ("0", 0.0), ("", start_watch.DEFAULT_TIMEOUT)):
        monkeypatch.setenv("PSPH_MPI_START_TIMEOUT", raw)
        assert start_watch.start_timeout() == want == watchdog.seconds_from_environment(
            "PSPH_MPI_START_TIMEOUT", start_watch.DEFAULT_TIMEOUT, "the MPI start-up watcher")
    monkeypatch.setenv("PSPH_MPI_START_TIMEOUT", "soon")
    with pytest.raises(ValueError, match=r"\(0 turns the MPI start-up watcher off\)"):
        start_watch.start_timeout()
    monkeypatch.setenv("PSPH_COLLECTIVE_TIMEOUT", "soon")
    with pytest.raises(ValueError, match=r"PSPH_COLLECTIVE_TIMEOUT='soon' .*\(0 turns the "
                                         r"watchdog off\)"):
        watchdog.timeout_from_environment()
