"""scripts/bench_domain_update.py: a short 2-rank run (the figures are in
docs/performance.md)."""

import os
import subprocess
import sys

from psph.parallel.launcher import mpiexec_command

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "scripts", "bench_domain_update.py")


def test_it_times_both_ways_and_leaves_no_run_directory(tmp_path):
    """Both ways are timed, and the run's directory (its log, .info and
    lock, under the temporary directory) is gone afterwards: one was left
    behind in /tmp by every run."""
    from test_parallel_guard import clean_env

    env = clean_env(tmp_path)
    proc = subprocess.run([*mpiexec_command(2), sys.executable, SCRIPT, "--warmup", "3",
                           "--rounds", "1", "--calls", "2", "--", "--dx", "0.1"],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "cut: the update carries fluid: rho, u, v, w, x, y" in proc.stdout, proc.stdout
    for way in ("cut", "everything"):
        assert any(line.startswith(f"{way:10s} update") for line in proc.stdout.splitlines())
    assert os.listdir(tmp_path) == []
