"""scripts/bench_parallel_interleaved.py: serial and 2-rank steps in
alternating blocks of one job (a short run here; the figures are in
docs/performance.md)."""

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "scripts"))

import bench_parallel_interleaved as bpi  # noqa: E402

SCRIPT = os.path.join(ROOT, "scripts", "bench_parallel_interleaved.py")


def test_the_three_runs_advance_together_and_every_cycle_has_its_speedup(tmp_path):
    out = tmp_path / "cycles.json"
    env = {k: v for k, v in os.environ.items() if k != "PSPH_NO_MPI"}
    proc = subprocess.run([sys.executable, SCRIPT, "--dx", "0.06", "--cycles", "3",
                           "--block", "4", "--bound", "--json", str(out)],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())
    # the 2-rank run and each serial copy took 3 blocks of 4 steps
    assert data["iterations"] == [12, 12]
    # the 2-rank run's step clock does not turn off the cut domain update
    assert data["update_cut"] == [True, True]
    assert len(data["cycles"]) == 2          # the first cycle is dropped
    for c in data["cycles"]:
        assert c["parallel"] > 0 and min(c["serial"]) > 0
        assert c["speedup"] == pytest.approx(sum(c["serial"]) / 2 / c["parallel"])
        assert c["bound"] > 0 and c["share_of_bound"] == pytest.approx(
            c["speedup"] / c["bound"])
    assert data["bound"] > 0
    assert "speedup" in proc.stdout and "median of 2 cycles" in proc.stdout
    assert "the machine's bound" in proc.stdout


def test_a_switch_between_runs_is_never_timed():
    clock = bpi.StepClock()
    block = clock.start_block()
    for _ in range(4):
        clock.pre_step()
    # 4 starts: 3 intervals, the first (after the switch) dropped
    assert len(block) == 2
    second = clock.start_block()
    clock.pre_step()
    assert second == [] and len(block) == 2


def test_the_speedup_of_a_cycle_is_the_cores_mean_serial_step_over_the_2_rank_step():
    rec = [{"parallel": [[9.0], [2.0, 2.0], [4.0]], "serial": [[1.0], [3.0], [6.0]]},
           {"parallel": [[9.0], [2.0, 2.0], [4.0]], "serial": [[1.0], [5.0], [10.0]]}]
    res = bpi.analyse(rec)
    assert [c["speedup"] for c in res["cycles"]] == [2.0, 2.0]
    assert "bound" not in res
    assert res["serial_ms"] == [pytest.approx(4500.0), pytest.approx(7500.0)]


def test_the_bound_is_twice_the_half_pair_alone_over_together():
    rec = [{"parallel": [[1.0], [2.0]], "serial": [[1.0], [3.0]],
            "half_together": [[1.0], [1.0]], "half_alone": [[1.0], [0.8]]},
           {"parallel": [[1.0], [2.0]], "serial": [[1.0], [3.0]],
            "half_together": [[1.0], [1.0]], "half_alone": [[1.0], [1.0]]}]
    res = bpi.analyse(rec)
    assert res["bound"] == pytest.approx(1.8)
    assert res["share_of_bound"] == pytest.approx(1.5 / 1.8)


def test_a_failed_job_leaves_no_temporary_directory(tmp_path):
    """The workers' directory is removed when the 2-rank job fails too (a bad
    example option here): one was left in /tmp for every failed run."""
    env = {k: v for k, v in os.environ.items() if k != "PSPH_NO_MPI"}
    env["TMPDIR"] = str(tmp_path)
    proc = subprocess.run([sys.executable, SCRIPT, "--dx", "0.1", "--cycles", "2",
                           "--block", "3", "--", "--no-such-option"],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode != 0 and "--no-such-option" in proc.stderr, proc.stderr
    assert os.listdir(tmp_path) == []
