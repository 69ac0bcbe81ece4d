"""scripts/bench_mpi_call_cost.py: a short 2-rank run (the figures are in
docs/performance.md)."""

import os
import re
import subprocess
import sys

from test_parallel_guard import clean_env

from psph.parallel.launcher import mpiexec_command

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "scripts", "bench_mpi_call_cost.py")
ROW = re.compile(r"^  (\S+) +(\S+) +wait (\S+) +work +(\d+) late +(\d+): own +([\d.]+) "
                 r"\(([\d.]+)-([\d.]+)\)  after +(\S+)  again +([\d.]+)$")


def test_every_combination_has_a_row_and_the_late_rank_waits_for_nobody():
    proc = subprocess.run([*mpiexec_command(2), sys.executable, SCRIPT,
                           "--calls-of", "Allreduce", "psph-alltoallv", "shm", "numpy",
                           "--kind", "numpy", "spin", "--work", "0", "300", "--late", "8000",
                           "--calls", "5", "--rounds", "2", "--touch", "0.1", "--bytes", "1000"],
                          capture_output=True, text=True, env=clean_env(), timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = [m.groups() for m in (ROW.search(line) for line in proc.stdout.splitlines()) if m]
    assert sorted((r[0], r[1], r[3]) for r in rows) == sorted(
        (call, kind, work) for call in ("Allreduce", "psph-alltoallv", "shm", "numpy")
        for kind in ("numpy", "spin") for work in ("0", "300")), proc.stdout
    for call, _, _, _, _, own, low, high, after, again in rows:
        # the late rank entered 8 ms after the other: had it waited for it,
        # its time in the call would be about 8000 us
        assert 0 < float(low) <= float(own) <= float(high) < 4000, proc.stdout
        assert float(again) > 0, proc.stdout
        # an early rank left the call after the late rank's entry (the
        # shared clock), and a call with no peer has no such figure
        assert (after == "-") == (call == "numpy"), proc.stdout
        if after != "-":
            assert float(after) > -50, proc.stdout
    assert "thread level multiple" in proc.stdout


def test_one_rank_is_refused_with_a_message():
    env = clean_env()
    env["PSPH_MPI"] = "1"
    proc = subprocess.run([sys.executable, SCRIPT, "--calls", "1"], capture_output=True,
                          text=True, env=env, timeout=120)
    assert proc.returncode != 0
    assert "run it under mpiexec -n 2" in proc.stderr
