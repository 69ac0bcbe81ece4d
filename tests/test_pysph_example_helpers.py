"""psph.examples: the helper modules PySPH's examples import
(``_db_geometry``, ``db_exp_data``, ``ghia_cavity_data``), and the user's
ported examples found through ``PSPH_EXAMPLES_PATH``."""

import os
import subprocess
import sys

import numpy as np
import pytest

from psph.examples import _db_geometry as G
from psph.examples import db_exp_data, ghia_cavity_data


def test_dam_break_3d_geometry_counts_and_regions():
    dx = 0.1
    geom = G.DamBreak3DGeometry(container_height=1.0, container_width=0.6,
                                container_length=2.0, fluid_column_height=0.5,
                                fluid_column_width=0.6, fluid_column_length=0.8,
                                obstacle_center_x=1.5, obstacle_length=0.25,
                                obstacle_width=0.25, obstacle_height=0.35,
                                nboundary_layers=2, dx=dx, hdx=1.3, rho0=1000.0)
    fluid, boundary, obstacle = geom.create_particles()
    # fluid: x in (0, 0.8], |y| < 0.3, z in (0, 0.5] on the lattice from -0.2
    assert fluid.get_number_of_particles() == 8 * 5 * 5
    # obstacle: x in [1.375, 1.625], |y| <= 0.125, z in (0, 0.35]
    assert obstacle.get_number_of_particles() == 3 * 3 * 3
    # the lattice: 25 x 11 x 15 points over the tank and 2 layers of walls;
    # the walls are everything with |y| >= 0.3, x <= 0, x >= 2 or z <= 0
    nx, ny, nz = 25, 11, 15
    inside = 19 * 5 * 12  # 0 < x < 2, |y| < 0.3, z > 0
    assert boundary.get_number_of_particles() == nx * ny * nz - inside
    for pa in (fluid, boundary, obstacle):
        np.testing.assert_allclose(pa.m, 1000.0 * dx ** 3)
        np.testing.assert_allclose(pa.h, 1.3 * dx)
        for c in (pa.x, pa.y, pa.z):  # on the lattice, exactly
            k = (c + 0.2) / dx
            np.testing.assert_allclose(k, np.round(k), atol=1e-9)
    assert "arho" in fluid.properties  # WCSPH arrays
    assert geom.get_max_speed(9.81) == pytest.approx(np.sqrt(2 * 9.81 * 0.5))


def test_2d_helpers():
    x, y = G.create_2D_filled_region(-1.0, 0.0, 0.0, 1.0, 0.25)
    assert x.size == 25 and x.min() == -1.0 and x.max() == 0.0 and y.max() == 1.0
    x, y = G.create_2D_tank(0.0, 0.0, 1.0, 2.0, 0.5)
    # walls of 5 points each and a bottom of 1 (x = 0.5)
    assert x.size == 11 and np.count_nonzero(x == 0.0) == 5 and np.count_nonzero(y == 0.0) == 3
    x, y = G.create_obstacle(0.5, 0.6, 0.3, 0.1)
    assert set(np.round(x, 12)) == {0.5, 0.45}


def test_reference_data():
    y, u = ghia_cavity_data.get_u_vs_y()
    x, v = ghia_cavity_data.get_v_vs_x()
    assert sorted(u) == ghia_cavity_data.RE == sorted(v)
    # the lid moves at 1, the walls are at rest
    assert y[0] == 1.0 and all(u[re][0] == 1.0 and u[re][-1] == 0.0 for re in u)
    assert x.size == v[100].size
    for fn, n in [(db_exp_data.get_kleefsman_data, 4), (db_exp_data.get_lobovsky_data, 6),
                  (db_exp_data.get_yeh_petroff_data, 4), (db_exp_data.get_buchner_data, 2),
                  (db_exp_data.get_koshizuka_oka_data, 2), (db_exp_data.get_martin_moyce_1, 2),
                  (db_exp_data.get_martin_moyce_2, 2),
                  (db_exp_data.get_koshizuka_oka_mps_data, 2)]:
        out = fn()
        assert len(out) == n and all(a.ndim == 1 and a.size > 5 for a in out)
    t, z = db_exp_data.get_koshizuka_oka_data()
    assert np.all(np.diff(t) >= 0) and z[0] >= 1.0  # the surge front moves out from L


def test_ported_examples_found_on_PSPH_EXAMPLES_PATH(tmp_path):
    """The user's ported examples are psph.examples modules when their folders
    are on PSPH_EXAMPLES_PATH (also in subfolders, after psph's own
    modules) or beside the running script; a name found nowhere is an error
    that says what to do."""
    first, second = tmp_path / "ported", tmp_path / "more"
    (first / "sphysics").mkdir(parents=True)
    second.mkdir()
    (first / "dam_break_2d.py").write_text("NAME = 'dam break'\n")
    (first / "sphysics" / "__init__.py").write_text("")
    (first / "sphysics" / "beach_geometry.py").write_text(
        "from psph.examples.dam_break_2d import NAME\n")
    (second / "elliptical_drop.py").write_text("NAME = 'drop'\n")
    # a ported copy of one of psph's own helpers does not replace psph's
    (first / "db_exp_data.py").write_text("raise SystemExit('the copy was imported')\n")
    code = (
        "import psph.examples.sphysics.beach_geometry as b, psph.examples.elliptical_drop as e\n"
        "import psph.examples.db_exp_data as d\n"
        "assert d.__file__.startswith(" + repr(os.path.dirname(G.__file__)) + ")\n"
        "print(b.NAME, e.NAME)\n"
        "try:\n"
        "    import psph.examples.taylor_green\n"
        "except ModuleNotFoundError as err:\n"
        "    print(err.name, '|', err)\n")
    env = dict(os.environ, PSPH_EXAMPLES_PATH=os.pathsep.join([str(first), str(second)]))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout.splitlines()
    assert out[0] == "dam break drop"
    name, message = out[1].split(" | ")
    assert name == "psph.examples.taylor_green"
    assert "no folder on PSPH_EXAMPLES_PATH holds it" in message
    assert "port the PySPH example" in message and str(first) in message
    # without the variable: the message says it is not set
    env.pop("PSPH_EXAMPLES_PATH")
    err = subprocess.run([sys.executable, "-c", "import psph.examples.dam_break_2d"], env=env,
                         capture_output=True, text=True)
    assert err.returncode != 0
    assert "no folder on PSPH_EXAMPLES_PATH holds it (it is not set)" in err.stderr
    # a script in the ported folder finds its neighbours without the variable,
    # as Python finds a script's own modules: in a subfolder, the module one
    # folder up (sphysics/case3.py -> sphysics/beach_geometry.py -> dam_break_2d.py)
    (first / "sphysics" / "case3.py").write_text(
        "import psph.examples.sphysics.beach_geometry as b\nprint(b.NAME)\n"
        "import psph.examples.taylor_green\n")
    err = subprocess.run([sys.executable, str(first / "sphysics" / "case3.py")], env=env,
                         capture_output=True, text=True)
    assert err.stdout.splitlines() == ["dam break"]
    # one found nowhere, not even beside the script, is still the error
    assert err.returncode != 0
    assert "No module named 'psph.examples.taylor_green'" in err.stderr
    assert "not beside the running script" in err.stderr


def test_sloshing_data_tables():
    from psph.examples import st_exp_data

    for fn, n, size in [(st_exp_data.get_faltinsen_data, 2, 171),
                        (st_exp_data.get_au_pitch_data, 4, 26),
                        (st_exp_data.get_bouscasse_data, 2, 87)]:
        out = fn()
        assert len(out) == n and all(a.ndim == 1 and a.size >= size for a in out)
        for t in out[::2]:
            # time increases along each table (digitised: a few points repeat)
            assert np.mean(np.diff(t) > 0) > 0.95
    t, h = st_exp_data.get_faltinsen_data()
    assert 0.0 < t[0] < t[-1] < 10.0 and np.abs(h).max() < 0.2  # metres, a 1 m tank


def test_too_many_points_is_an_error_naming_the_helper_before_allocating():
    for make, name in [(lambda: G.create_2D_tank(0.0, 0.0, 1.0, 1.0, 1e-9), "create_2D_tank"),
                       (lambda: G.create_2D_filled_region(0.0, 0.0, 1.0, 1.0, 1e-9),
                        "create_2D_filled_region"),
                       (lambda: G.create_obstacle(0.0, 1.0, 1.0, 1e-9), "create_obstacle"),
                       (lambda: G.DamBreak3DGeometry(dx=1e-4).create_particles(),
                        "DamBreak3DGeometry.create_particles")]:
        with pytest.raises(ValueError, match=rf"^{name}: the particle spacing dx=(1e-09|0.0001) "
                                             r"would make about [0-9.e+]+ points"):
            make()
    with pytest.raises(ValueError, match=r"^create_2D_tank: the particle spacing dx must be"):
        G.create_2D_tank(0.0, 0.0, 1.0, 1.0, 0.0)
