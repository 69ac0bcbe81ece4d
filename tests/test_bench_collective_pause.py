"""scripts/bench_collective_pause.py: a short 2-rank run (the figures are in
docs/performance.md)."""

import os
import re
import subprocess
import sys

from test_parallel_guard import clean_env

from psph.parallel.launcher import mpiexec_command

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "scripts", "bench_collective_pause.py")
ROW = re.compile(r"pause +(\d+) us  (\S+) +latency after the last entry +([\d.]+)  "
                 r"in the call +([\d.]+)")


def test_every_pause_and_call_has_a_row_and_the_latency_leaves_the_waits_out():
    proc = subprocess.run([*mpiexec_command(2), sys.executable, SCRIPT, "--pause", "0", "300",
                           "--calls", "5", "--rounds", "2", "--bytes", "1000",
                           "--touch", "0.1"],
                          capture_output=True, text=True, env=clean_env(), timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = [ROW.search(line) for line in proc.stdout.splitlines()]
    rows = [m.groups() for m in rows if m]
    assert sorted((p, c) for p, c, _, _ in rows) == [
        ("0", "allreduce"), ("0", "alltoallv_bytes"),
        ("300", "allreduce"), ("300", "alltoallv_bytes")], proc.stdout
    for _, _, latency, inside in rows:
        # each call's latency after the last entry is at most its time in the
        # call on every rank (the last entry is no earlier than a rank's own)
        assert 0 <= float(latency) <= float(inside), proc.stdout


def test_one_rank_is_refused_with_a_message():
    env = clean_env()
    env["PSPH_NO_MPI"] = "1"
    proc = subprocess.run([sys.executable, SCRIPT, "--calls", "1"], capture_output=True,
                          text=True, env=env, timeout=120)
    assert proc.returncode != 0
    assert "run it under mpiexec -n 2" in proc.stderr
