"""The PySPH-style dam break (WCSPHScheme) runs, matches examples/dam_break.py
bit for bit, takes the scheme's options, and runs the same on N ranks."""

import os
import subprocess
import sys

import numpy as np
import pytest

from psph.solver import io

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLES = os.path.join(ROOT, "examples")
EXAMPLE = os.path.join(EXAMPLES, "dam_break_scheme.py")
HAND_WRITTEN = os.path.join(EXAMPLES, "dam_break.py")


def run(script, out, *args, env=None):
    cmd = [sys.executable, script, "-d", str(out), "-q", "--no-plot", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT,
                          env=env)


def test_a_bad_scheme_option_value_is_said_as_argparse_says_it(tmp_path):
    """``--alpha -1`` (the scheme refuses it): one line, status 2, no
    traceback, as before OptionError was the only bad option value."""
    proc = run(EXAMPLE, tmp_path, "--alpha", "-1", "--max-steps", "1")
    text = proc.stdout + proc.stderr
    assert proc.returncode == 2, text
    assert "Traceback" not in text, text
    assert proc.stderr.strip().splitlines()[-1] == (
        "dam_break_scheme.py: error: WCSPHScheme: alpha must not be negative, got -1.0"), text


def test_dam_break_scheme_smoke(tmp_path):
    proc = run(EXAMPLE, tmp_path, "--max-steps", "30", "--pfreq", "10", "--dx", "0.05")
    assert proc.returncode == 0, proc.stderr
    files = io.get_files(str(tmp_path), "dam_break_scheme")
    assert len(files) == 4  # initial + every 10 steps
    first = io.load(files[0])["arrays"]
    last = io.load(files[-1])
    assert last["solver_data"]["iteration"] == 30
    fluid0, fluid = first["fluid"], last["arrays"]["fluid"]
    assert fluid.get_number_of_particles() == fluid0.get_number_of_particles()
    assert np.sum(fluid.m) == np.sum(fluid0.m)
    assert fluid.v.min() < 0  # the column starts to fall
    np.testing.assert_array_equal(last["arrays"]["boundary"].x, first["boundary"].x)
    assert "RMS deviation" in proc.stdout
    assert os.path.exists(tmp_path / "surge_front.txt")
    # --post-process DIR reports the same front again from the files
    report = (tmp_path / "surge_front.txt").read_text()
    os.remove(tmp_path / "surge_front.txt")
    proc = run(EXAMPLE, tmp_path / "elsewhere", "--post-process", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "surge_front.txt").read_text() == report


def test_same_numbers_as_the_hand_written_dam_break(tmp_path):
    args = ("--max-steps", "20", "--pfreq", "20", "--dx", "0.05")
    a = run(EXAMPLE, tmp_path / "scheme", *args)
    # the scheme's walls: dynamic, with PySPH's boundary step (--no-clamp)
    b = run(HAND_WRITTEN, tmp_path / "hand", *args, "--wall", "dynamic", "--no-clamp")
    assert a.returncode == 0, a.stderr
    assert b.returncode == 0, b.stderr
    da = io.load(io.get_files(str(tmp_path / "scheme"), "dam_break_scheme")[-1])
    db = io.load(io.get_files(str(tmp_path / "hand"), "dam_break")[-1])
    assert da["solver_data"]["iteration"] == db["solver_data"]["iteration"] == 20
    assert da["solver_data"]["t"] == db["solver_data"]["t"]
    for name in ("fluid", "boundary"):
        pa, pb = da["arrays"][name], db["arrays"][name]
        for prop in ("x", "y", "u", "v", "rho", "p", "h"):
            np.testing.assert_array_equal(pa.properties[prop], pb.properties[prop],
                                          err_msg=f"{name}.{prop}")


def test_scheme_options_reach_the_run(tmp_path):
    proc = run(EXAMPLE, tmp_path, "--max-steps", "5", "--dx", "0.05", "--update-h",
               "--hg-correction", "--alpha", "0.2")
    assert proc.returncode == 0, proc.stderr
    files = io.get_files(str(tmp_path), "dam_break_scheme")
    first, last = io.load(files[0]), io.load(files[-1])
    # --update-h: the fluid's h follows its density; the walls' stays.
    h = last["arrays"]["fluid"].h
    assert np.ptp(h) > 0
    np.testing.assert_array_equal(last["arrays"]["boundary"].h,
                                  first["arrays"]["boundary"].h)
    assert last["parameters"]["alpha"] == 0.2
    assert last["parameters"]["update_h"] is True


def test_bad_options_are_rejected(tmp_path):
    proc = run(EXAMPLE, tmp_path, "--dx", "-1", "--max-steps", "1")
    assert proc.returncode != 0 and "--dx" in proc.stderr
    proc = run(EXAMPLE, tmp_path, "--gamma", "-7", "--max-steps", "1")
    assert proc.returncode != 0 and "gamma must be positive" in proc.stderr


# -- MPI: run under mpiexec -n 2 (or 3) with --with-mpi ----------------------------------


def serial_env():
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("PMI_", "MPI", "HYDRA", "MPIR", "OMPI_", "PMIX"))}
    env["PSPH_NO_MPI"] = "1"
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    return env


@pytest.mark.mpi
def test_dam_break_scheme_serial_equals_parallel():
    from psph.parallel.communicator import get_communicator
    from psph.parallel.testing import assert_all_ranks, shared_tempdir

    comm = get_communicator()
    path = shared_tempdir(comm, "psph-mpi-scheme-")
    args = ["--max-steps", "20", "--pfreq", "20", "--dx", "0.05"]
    problems = []
    if comm.rank == 0:
        proc = run(EXAMPLE, os.path.join(path, "serial"), *args, env=serial_env())
        if proc.returncode != 0:
            problems.append(proc.stderr[-3000:])
    assert_all_ranks(comm, problems, "serial run")  # collective: no rank hangs
    sys.path.insert(0, EXAMPLES)
    from dam_break_scheme import DamBreak2DScheme

    app = DamBreak2DScheme(fname="dam_break_scheme")
    app.run(["-q", "--no-plot", "-d", os.path.join(path, "parallel"), *args])
    assert app.solver.iteration == 20
    assert app.rank == comm.rank and (comm.size == 1 or app.comm.size == comm.size)
    if comm.rank == 0:
        a = io.load(io.get_files(os.path.join(path, "serial"), "dam_break_scheme")[-1])
        b = io.load(io.get_files(os.path.join(path, "parallel"), "dam_break_scheme")[-1])
        for name in ("fluid", "boundary"):
            pa, pb = a["arrays"][name], b["arrays"][name]
            ia, ib = np.argsort(pa.gid), np.argsort(pb.gid)
            np.testing.assert_array_equal(pa.gid[ia], pb.gid[ib])
            for prop in ("x", "y", "u", "v", "rho"):
                np.testing.assert_allclose(pb.properties[prop][ib], pa.properties[prop][ia],
                                           rtol=1e-10, atol=1e-10, err_msg=f"{name}.{prop}")
    comm.barrier()
