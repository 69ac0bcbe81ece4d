"""The validation scenes give the same figures on N ranks as serially.

Each of the four scenes of the accuracy suite runs briefly without MPI (a
subprocess) and on the ranks of this job (in-process), and writes its
summary with ``--json``; every error figure must agree (the same physics,
only the order of some sums differs).
"""

import json
import os

import numpy as np
import pytest
from example_helpers import EXAMPLES, load_example
from test_parallel_solver import on_root, run_serial, shared_dir

from psph.parallel.communicator import get_communicator
from psph.parallel.testing import assert_all_ranks
from psph.solver import io

#: scene script, its Application class, short-run arguments, the figures to compare
SCENES = {
    "elliptical_drop": ("EllipticalDrop", ["--tf", "0.002"],
                        ["b_tip", "b_moment", "err_tip_pct", "p_rms_err_pct", "steps",
                         "particles"]),
    "taylor_green": ("TaylorGreen", ["--nx", "20", "--tf", "0.1"],
                     ["l1", "l1_vec_max", "linf_vmax", "decay_rate", "decay_rate_error_pct",
                      "steps", "particles"]),
    "hydrostatic_tank": ("HydrostaticTank", ["--tf", "0.1"],
                         ["final.p_noise_pct", "final.line_rms_pct", "final.vmax_rel",
                          "final.level", "final.outside", "max_outside", "steps"]),
    "dam_break": ("DamBreak2D", ["--dx", "0.05", "--tf", "0.2"],
                  ["front_rms", "front_max_dev", "outside_tank", "steps", "particles"]),
    # the walls of Adami et al.: the wall pressure is extrapolated from the fluid
    "hydrostatic_tank:adami": ("HydrostaticTank", ["--tf", "0.1", "--wall", "adami"],
                               ["final.p_noise_pct", "final.wall_p_rms_pct",
                                "final.wall_p_max_pct", "final.vmax_rel", "max_outside",
                                "steps"]),
}

def load_app(scene, cls):
    return getattr(load_example(scene), cls)


def figures(summary, keys):
    """The entries named by ``keys`` (nested ones as ``outer.inner``; None
    when missing)."""
    flat = {}
    for k, v in summary.items():
        if isinstance(v, dict):
            flat.update({f"{k}.{ki}": vi for ki, vi in v.items()})
        else:
            flat[k] = v
    return {k: flat.get(k) for k in keys}


@pytest.mark.mpi
@pytest.mark.parametrize("scene", sorted(SCENES))
def test_scene_figures_equal_serial(scene, monkeypatch):
    comm = get_communicator()
    # Run and post-processing on the ranks read no whole file and no more
    # than a share of one (the serial run is a subprocess, unaffected).
    shares = []

    def whole_file(*a, **k):
        raise AssertionError("a whole output file was read on the ranks")

    for module in (io, io.reader, io.series):
        monkeypatch.setattr(module, "load", whole_file)
    share = io.load_share

    def recorded_share(*a, **k):
        data = share(*a, **k)
        shares.extend(data["info"]["rows"].values())
        return data

    monkeypatch.setattr(io, "load_share", recorded_share)
    cls, args, keys = SCENES[scene]
    script = scene.split(":")[0]
    base = shared_dir(comm)
    out_s, out_p = os.path.join(base, "serial"), os.path.join(base, "parallel")
    json_s, json_p = os.path.join(base, "serial.json"), os.path.join(base, "parallel.json")
    on_root(comm, lambda: run_serial(os.path.join(EXAMPLES, f"{script}.py"),
                                     ["--no-plot", "-d", out_s, "--json", json_s, *args]))
    app = load_app(script, cls)()
    app.run(["-q", "--no-plot", "-d", out_p, "--json", json_p, *args])
    app.post_process(app.info_filename)  # as the script does after run()

    too_many = [(lo, hi, n) for lo, hi, n in shares if hi - lo > -(-n // comm.size)]
    assert_all_ranks(comm, [f"a rank read rows {too_many[0]}"] if too_many else [],
                     "post-processing")

    def check():
        with open(json_s) as fh:
            serial = json.load(fh)
        with open(json_p) as fh:
            parallel = json.load(fh)
        problems = []
        if parallel.get("nprocs", comm.size) != comm.size:
            problems.append(f"the parallel summary says nprocs={parallel.get('nprocs')}")
        want, got = figures(serial, keys), figures(parallel, keys)
        for k, v in want.items():
            g = got[k]
            if v is None:
                problems.append(f"{scene}: the serial summary has no {k!r}")
            elif g is None or abs(g - v) > 1e-8 * max(abs(v), 1e-6):
                problems.append(f"{scene} {k}: serial {v!r}, {comm.size} ranks {g!r}")
        return problems

    on_root(comm, check)
    assert_all_ranks(comm, [], scene)


@pytest.mark.mpi
def test_taylor_green_pressure_differs_from_serial_by_the_state_equations_amplification():
    """The Taylor-Green vortex with the transport-velocity scheme (PySPH's
    taylor_green.py's default; psph's --scheme tvf, unperturbed), 5 steps:
    on 3 ranks p differed from serial by 4.8e-12 of its largest value (by
    gid), above the 1e-12 bar, while rho, u, v, x, y differed by 1e-15.
    Why: rho is a sum over neighbours, added in another order on the ranks
    (some particles' rho differs by a few ulps: 1.3e-15), and the state
    equation p = p0 (rho / rho0 - 1), p0 = rho0 c0^2 = 100, turns a rho
    difference d into exactly p0 d / rho0 in p, while p itself is small at
    this time (max |p| = 0.026, |rho - rho0| < 3e-4: p holds only the digits
    rho has beyond its leading ones). So p is compared as that: its
    difference equals (p0 / rho0) times rho's to round-off of p, and rho
    (and the rest) agree to 1e-14 of their scale; relative to max |p|, p's
    tolerance is (p0 / max |p|) times rho's (here about 3800 x 1e-14)."""
    comm = get_communicator()
    module = load_example("taylor_green")
    base = shared_dir(comm)
    out_s, out_p = os.path.join(base, "serial"), os.path.join(base, "parallel")
    args = ["--scheme", "tvf", "--perturb", "0", "--max-steps", "5", "--pfreq", "5",
            "--no-plot"]
    on_root(comm, lambda: run_serial(os.path.join(EXAMPLES, "taylor_green.py"),
                                     ["-d", out_s, *args]))
    app = module.TaylorGreen(fname="taylor_green")
    app.run(["-q", "-d", out_p, *args])
    p0_over_rho0 = app.p0 / module.RHO0

    def check():
        a, b = (io.load(os.path.join(d, "taylor_green_5.hdf5"))["arrays"]["fluid"]
                for d in (out_s, out_p))
        ia, ib = np.argsort(a.gid), np.argsort(b.gid)
        problems = []
        for prop in ("rho", "u", "v", "x", "y"):
            va, vb = a.get(prop)[ia], b.get(prop)[ib]
            d = np.abs(va - vb).max() / np.abs(va).max()
            if d > 1e-14:
                problems.append(f"{prop}: {d:.2e} of its largest value")
        pa, pb = a.get("p")[ia], b.get("p")[ib]
        drho = a.get("rho")[ia] - b.get("rho")[ib]
        # p's difference is rho's through the state equation, up to p's own
        # round-off (p0 d / rho0 is exact here: rho - rho0 is, near rho0)
        off = np.abs((pa - pb) - p0_over_rho0 * drho).max()
        if off > 4 * np.finfo(float).eps * np.abs(pa).max():
            problems.append(f"p: differs from serial by {off:.2e} beyond (p0/rho0) x rho's "
                            "difference")
        return problems

    on_root(comm, check)
