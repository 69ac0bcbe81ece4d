"""The schemes (TVF, Adami-Hu-Adams, EDAC with and without a transport
velocity, IISPH, WCSPH with viscosity and delta-SPH, stepped by PEC and by
TVDRK3) give on the ranks of this job what they give serially
(tests/scheme_apps.py, 20 steps)."""

import os

import pytest
from test_parallel_solver import ROOT, compare_by_gid, on_root, run_serial, shared_dir

from psph.parallel.communicator import get_communicator
from psph.solver import io

SCHEMES = ["tvf", "aha", "edac", "edac_external", "iisph", "wcsph", "wcsph_rk3"]


@pytest.mark.mpi
@pytest.mark.parametrize("name", SCHEMES)
def test_scheme_serial_equals_parallel(name):
    import sys

    comm = get_communicator()
    base = shared_dir(comm)
    script = os.path.join(ROOT, "tests", "scheme_apps.py")
    args = ["--max-steps", "20", "--pfreq", "20"]
    on_root(comm, lambda: run_serial(script, [name, "-d", os.path.join(base, "serial"),
                                              *args]))
    sys.path.insert(0, os.path.join(ROOT, "tests"))
    from scheme_apps import make_app

    make_app(name, fname=name).run(["-q", "-d", os.path.join(base, "parallel"), *args])

    def check():
        a = io.get_files(os.path.join(base, "serial"), name)[-1]
        b = io.get_files(os.path.join(base, "parallel"), name)[-1]
        if not os.path.basename(a) == os.path.basename(b) == f"{name}_20.hdf5":
            return [f"last outputs {a} and {b}"]
        return compare_by_gid(a, b, props=("x", "y", "u", "v", "rho", "p"), rtol=1e-9)

    on_root(comm, check)
