"""The hydrostatic tank example: its reference state, and a short run as a smoke test."""

import json
import math
import os

import numpy as np
import pytest
from example_helpers import load_example as load_script
from example_helpers import run_example as run_script


def load_example():
    return load_script("hydrostatic_tank")


def run_example(tmp_path, *args):
    return run_script("hydrostatic_tank", tmp_path, *args)


def make_app(tmp_path, *args):
    ht = load_example()
    app = ht.HydrostaticTank(fname="hydrostatic_tank", output_dir=str(tmp_path))
    app._parse(["-d", str(tmp_path), *args])
    return ht, app


def test_tait_hydrostatic_state_solves_the_balance(tmp_path):
    _, app = make_app(tmp_path, "--dx", "0.05")
    # dp/dy = -rho(p) g, integrated downwards from the surface with RK4.
    n = 2000
    y = np.linspace(app.depth, 0.0, n + 1)
    step = y[1] - y[0]

    def rate(p):
        return -app.density_of(p) * 9.81

    p = 0.0
    for _ in range(n):
        k1 = rate(p)
        k2 = rate(p + 0.5 * step * k1)
        k3 = rate(p + 0.5 * step * k2)
        k4 = rate(p + step * k3)
        p += step / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert app.tait_hydrostatic_pressure(np.array([0.0]))[0] == pytest.approx(p, rel=1e-9)
    # It exceeds rho0 g (H - y) by about g H / (2 c0^2) of rho0 g H at the bed.
    excess = (p - app.p_bed) / app.p_bed
    assert excess == pytest.approx(0.5 * 9.81 * app.depth / app.c0 ** 2, rel=0.05)
    assert app.tait_hydrostatic_pressure(np.array([app.depth, 2.0])).tolist() == [0.0, 0.0]
    # Density and pressure are inverse functions (the Tait equation of state).
    pp = np.array([0.0, 1e3, 1e4])
    np.testing.assert_allclose(app.pressure_of(app.density_of(pp)), pp, atol=1e-8)


def test_mls_profile_is_exact_for_linear_fields_up_to_the_edges():
    ht = load_example()
    dx = 0.05
    k = (np.arange(20) + 0.5) * dx
    x, y = (c.ravel() for c in np.meshgrid(k, k[:18], indexing="ij"))
    values = 3.0 - 2.0 * x + 5.0 * y
    yp = np.array([0.01, 0.3, 0.89])  # next to the bed, inside, at the surface
    xp = np.full_like(yp, 0.5)
    sums = ht.mls_sums(x, y, values, xp, yp, 1.2 * dx)
    np.testing.assert_allclose(ht.mls_solve(sums), 3.0 - 1.0 + 5.0 * yp, rtol=1e-12)
    # Sums from two halves of the particles add up (as over MPI ranks).
    half = x < 0.5
    parts = ht.mls_sums(x[half], y[half], values[half], xp, yp, 1.2 * dx) + \
        ht.mls_sums(x[~half], y[~half], values[~half], xp, yp, 1.2 * dx)
    np.testing.assert_allclose(parts, sums, rtol=1e-12, atol=1e-12)
    # A probe with no particle in reach has no value.
    assert np.isnan(ht.mls_solve(ht.mls_sums(x, y, values, np.array([5.0]), np.array([5.0]),
                                             1.2 * dx)))[0]


def test_initial_state_is_the_discrete_equilibrium(tmp_path):
    _, app = make_app(tmp_path, "--dx", "0.05")
    fluid, boundary = app.create_particles()
    assert fluid.get_number_of_particles() == 20 * 18
    # Volumes equal the lattice cell; nothing moves; walls are outside the tank.
    np.testing.assert_allclose(fluid.m / fluid.rho, app.dx ** 2, rtol=1e-14)
    assert not np.any(fluid.u) and not np.any(fluid.v)
    inside = (boundary.x > 0) & (boundary.x < 1) & (boundary.y > 0)
    assert not inside.any()
    assert app.layers == math.ceil(3.0 * 1.2) + 1
    assert np.count_nonzero(boundary.y < 0) == app.layers * (20 + 2 * app.layers)
    # The pressure is the Tait hydrostatic one, within 0.5 % of rho0 g (H - y).
    p = app.pressure_of(fluid.rho)
    np.testing.assert_allclose(p, app.tait_hydrostatic_pressure(fluid.y), rtol=1e-12)
    assert np.max(np.abs(p - app.hydrostatic_pressure(fluid.y))) / app.p_bed < 0.005


def test_hydrostatic_tank_smoke(tmp_path):
    summary_file = tmp_path / "summary.json"
    proc = run_example(tmp_path, "--dx", "0.05", "--max-steps", "60", "--pfreq", "20",
                       "--json", str(summary_file))
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("hydrostatic_tank ")]
    assert len(lines) == 1, proc.stdout
    assert "noise=" in lines[0] and "outside=" in lines[0] and "wall=" in lines[0]
    info = json.load(open(summary_file))
    assert info["steps"] == 60
    assert info["fluid"] == 360 and info["particles"] == info["fluid"] + info["boundary"]
    final = info["final"]
    for key in ("p_noise_pct", "p_noise_lin_pct", "p_offset_pct", "line_rms_pct",
                "line_max_pct", "vmax_rel", "level", "level_err_pct"):
        assert math.isfinite(final[key]), key
    # 60 steps into a still tank: still still, nothing through the walls.
    assert final["outside"] == 0 and info["max_outside"] == 0
    assert final["p_noise_pct"] < 0.5
    assert final["vmax_rel"] < 0.01
    assert abs(final["level_err_pct"]) < 0.5
    assert info["t2"] == {}  # the run stopped before t = 2
    assert os.path.exists(tmp_path / "hydrostatic.png")
    hist = np.load(tmp_path / "history.npz")
    assert len(hist["t"]) == 61 and hist["p_noise_pct"][0] < 1e-9
    assert np.all(np.isfinite(hist["vmax_rel"]))


def test_hydrostatic_tank_rejects_bad_options(tmp_path):
    proc = run_example(tmp_path, "--dx", "0", "--max-steps", "1")
    assert proc.returncode != 0
    assert "--dx" in proc.stderr
    proc = run_example(tmp_path, "--layers", "0", "--max-steps", "1")
    assert proc.returncode != 0
    assert "--layers" in proc.stderr


def test_adami_walls_are_the_schemes_with_the_tanks_diffusion(tmp_path):
    """``--wall adami`` takes the walls' equations from
    ``WCSPHScheme(wall="adami")`` (free slip, walls that may pull, the
    safety net); only the density diffusion (``--diffusion``) and the XSPH
    coefficient are the tank's."""
    from psph.sph.scheme import WCSPHScheme

    ht, app = make_app(tmp_path, "--wall", "adami", "--diffusion", "molteni")
    scheme = WCSPHScheme(["fluid"], ["boundary"], dim=2, rho0=ht.RHO0, c0=app.c0, h0=None,
                         hdx=None, gamma=ht.GAMMA, gy=-ht.G, alpha=0.25, delta=0.1,
                         wall="adami", wall_slip="free", clamp_wall_pressure=False)

    def describe(groups):
        return [(g.real, [(type(e).__name__, e.dest, e.sources, vars(e).get("delta"))
                          for e in g.equations]) for g in groups]

    assert describe(app.create_equations()) == describe(scheme.get_equations())
    _, app = make_app(tmp_path, "--wall", "adami")  # Fourtakas's diffusion in its place
    names = [type(e).__name__ for g in app.create_equations() for e in g.equations]
    assert "DensityDiffusionFourtakas" in names and "DensityDiffusion" not in names
    assert "SolidWallRepulsion" in names
