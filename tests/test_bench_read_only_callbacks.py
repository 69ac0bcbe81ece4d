"""scripts/bench_read_only_callbacks.py: a short 2-rank run (the figures are
in docs/performance.md)."""

import os
import subprocess
import sys

from psph.parallel.launcher import mpiexec_command

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "scripts", "bench_read_only_callbacks.py")


def test_it_times_both_ways_with_the_cut_only_when_declared(tmp_path):
    """Both ways are timed on both ranks; the declared way keeps the cut
    refresh and the undeclared one does not, and sends more; no run
    directory is left behind."""
    from test_parallel_guard import clean_env

    env = clean_env(tmp_path)
    proc = subprocess.run([*mpiexec_command(2), sys.executable, SCRIPT, "--warmup", "2",
                           "--blocks", "2", "--block", "3", "--rounds", "1", "--",
                           "--dx", "0.03"],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "ProbeRecorder.after_step" in proc.stdout and "record" in proc.stdout

    def per_rank(way):
        """(bytes, cut) of each rank on the way's line: the number before
        each True/False."""
        line = next(x for x in proc.stdout.splitlines() if x.startswith(way + " "))
        words = line.replace("(", " ").replace(")", " ").split()
        return [(int(words[i - 1]), w) for i, w in enumerate(words) if w in ("True", "False")]

    declared, undeclared = per_rank("declared"), per_rank("undeclared")
    assert [cut for _, cut in declared] == ["True", "True"], proc.stdout
    assert [cut for _, cut in undeclared] == ["False", "False"], proc.stdout
    assert all(d < u for (d, _), (u, _) in zip(declared, undeclared)), proc.stdout
    assert "the check per call" in proc.stdout
    assert os.listdir(tmp_path) == []
