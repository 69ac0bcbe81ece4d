"""scripts/bench_machine_limit.py: the pair of identical serial copies that
bounds the 2-rank speedup on this machine (a short run; the figures are in
docs/performance.md)."""

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "scripts", "bench_machine_limit.py")


def test_the_pair_runs_two_serial_copies_in_lockstep_and_bounds_the_speedup(tmp_path):
    out = tmp_path / "rounds.json"
    env = {k: v for k, v in os.environ.items() if k != "PSPH_NO_MPI"}
    proc = subprocess.run(
        [sys.executable, SCRIPT, "--dx", "0.06", "--steps", "6", "--repeat", "1",
         "--syncs", "2", "--block", "3", "--psph", "--json", str(out)],
        capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())
    assert data["syncs"] == 2 and len(data["rounds"]) == 1
    for row in data["rounds"]:
        assert min(row["alone"]) > 0 and min(row["together"]) > 0 and len(row["alone"]) == 2
        assert row["efficiency"] == pytest.approx(sum(row["alone"]) / sum(row["together"]))
        assert row["bound"] == 2 * row["efficiency"]
        assert row["speedup"] == row["serial"] / row["two_ranks"]
    assert "bound on the 2-rank speedup" in proc.stdout
    assert "psph at dx 0.06" in proc.stdout


def test_bad_options_are_named():
    proc = subprocess.run([sys.executable, SCRIPT, "--dx", "0", "--repeat", "1"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0 and "--dx must be > 0" in proc.stderr


def test_a_failed_job_leaves_no_temporary_directory(tmp_path):
    """The pair's directory is removed when its job fails too (a bad example
    option here): one was left in /tmp for every failed run."""
    env = {k: v for k, v in os.environ.items() if k != "PSPH_NO_MPI"}
    env["TMPDIR"] = str(tmp_path)
    proc = subprocess.run([sys.executable, SCRIPT, "--dx", "0.1", "--steps", "4",
                           "--repeat", "1", "--block", "2", "--", "--no-such-option"],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode != 0 and "--no-such-option" in proc.stderr, proc.stderr
    assert os.listdir(tmp_path) == []
