"""scripts/bench_xdmf_update.py: a short run (the figures are in
docs/performance.md)."""

import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "scripts", "bench_xdmf_update.py")


def test_it_times_both_ways_and_leaves_nothing(tmp_path):
    from test_parallel_guard import clean_env

    env = clean_env(tmp_path)
    env["PSPH_NO_MPI"] = "1"
    proc = subprocess.run([sys.executable, SCRIPT, "--dx", "0.08", "--outputs", "8"],
                          capture_output=True, text=True, env=env, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("dam break dx = 0.08: ") and "8 outputs" in lines[0]
    assert "summary       read back: dump" in lines[1] and "median of 3" in lines[1]
    assert "summary from the writer: dump" in lines[2]
    assert "median of 3 pairs" in lines[3]
    assert os.listdir(tmp_path) == []
