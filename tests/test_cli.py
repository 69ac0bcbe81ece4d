"""The ``psph`` command (:mod:`psph.tools.cli`): what a file holds, the XDMF
file of a run, the cache; a missing, damaged or foreign file is a one-line
error that names it, never a traceback."""

import os

import h5py
import numpy as np
import pytest

from psph.base.utils import get_particle_array
from psph.solver import io
from psph.tools.cli import main


@pytest.fixture
def run_dir(tmp_path):
    fluid = get_particle_array(name="fluid", x=np.arange(4.0), y=np.zeros(4), h=1.0, m=1.0)
    for i in (0, 10):
        io.dump(str(tmp_path / f"patch_{i}.hdf5"), [fluid], {"t": 0.1 * i, "dt": 0.1,
                                                           "iteration": i})
    return tmp_path


def test_view_and_dump_xdmf_of_a_run(run_dir, capsys):
    assert main(["view", str(run_dir / "patch_10.hdf5")]) == 0
    out = capsys.readouterr().out
    assert "iteration = 10" in out and "fluid: 4 particles" in out
    assert main(["dump-xdmf", str(run_dir)]) == 0
    assert os.path.exists(run_dir / "patch.xdmf")


@pytest.mark.parametrize("command", ["view", "plot"])
def test_a_missing_or_truncated_file_is_one_line(run_dir, tmp_path, capsys, command):
    assert main([command, str(tmp_path / "nothere.hdf5")]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"psph {command}: ") and "nothere.hdf5" in err
    assert "Traceback" not in err and err.count("\n") == 1
    cut = tmp_path / "cut.hdf5"
    cut.write_bytes((run_dir / "patch_10.hdf5").read_bytes()[:3000])
    assert main([command, str(cut)]) == 1
    err = capsys.readouterr().err
    assert "cut.hdf5" in err and "truncated or corrupted" in err and "Traceback" not in err
    assert "psph --traceback" in err
    # Asked for, the error itself comes out (its traceback), not the one line.
    with pytest.raises(OSError, match="nothere.hdf5"):
        main(["--traceback", command, str(tmp_path / "nothere.hdf5")])


def test_dump_xdmf_of_pysph_output_says_so(tmp_path, capsys):
    with h5py.File(tmp_path / "old_00000.hdf5", "w") as f:  # PySPH's layout
        f.create_group("particles/fluid/arrays")
        f.create_group("solver_data")
    assert main(["dump-xdmf", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "is a PySPH output file: psph writes XDMF for its own output files only" in err
    assert main(["dump-xdmf", str(tmp_path / "none")]) == 1
    assert "does not exist" in capsys.readouterr().err


def test_run_names_the_missing_script(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "patch.py").write_text("")
    assert main(["run", "patch"]) == 2
    assert "did you mean 'patch.py'?" in capsys.readouterr().err
    assert main(["run", "elliptical_drop"]) == 2
    assert "takes a script's path" in capsys.readouterr().err


def test_cache_dir(capsys):
    assert main(["cache", "dir"]) == 0
    assert capsys.readouterr().out.strip()


def test_plot_colours_by_a_property_and_names_a_missing_one(run_dir, tmp_path, capsys):
    out = tmp_path / "rho.png"
    assert main(["plot", str(run_dir / "patch_10.hdf5"), "--prop", "rho", "-o", str(out)]) == 0
    assert out.stat().st_size > 0
    assert main(["plot", str(run_dir / "patch_10.hdf5"), "--prop", "rhoo"]) == 1
    err = capsys.readouterr().err
    assert "has the property 'rhoo' (they have: " in err and "rho," in err


def test_an_unreadable_file_is_said_so_and_a_bug_keeps_its_traceback(run_dir, capsys,
                                                                      monkeypatch):
    """A file the user may not read is a permission error naming it (it was
    "truncated or corrupted?"); an error that is not about a file is the
    command's own bug and keeps its traceback (a KeyError was one line
    naming no file)."""
    from psph.solver.io import reader

    path = str(run_dir / "patch_10.hdf5")
    monkeypatch.setattr(reader.os, "access", lambda p, mode: p != path)  # (tests run as root)
    assert main(["view", path]) == 1
    err = capsys.readouterr().err
    assert err.startswith("psph view: ") and path in err and "permission denied" in err
    assert "corrupted" not in err and "not an HDF5" not in err
    monkeypatch.undo()

    def broken(*args, **kwargs):
        raise KeyError("solver_data")

    monkeypatch.setattr(io, "load", broken)
    with pytest.raises(KeyError, match="solver_data"):
        main(["view", path])


def test_plot_by_a_vector_property_says_so(tmp_path, capsys):
    fluid = get_particle_array(name="fluid", x=np.arange(4.0), y=np.zeros(4), h=1.0, m=1.0)
    fluid.add_property("moment", stride=4)
    io.dump(str(tmp_path / "v_0.hdf5"), [fluid], {"t": 0.0, "dt": 0.1, "iteration": 0},
            detailed_output=True)
    assert main(["plot", str(tmp_path / "v_0.hdf5"), "--prop", "moment",
                 "-o", str(tmp_path / "v.png")]) == 1
    err = capsys.readouterr().err
    assert "'moment'" in err and "v_0.hdf5" in err and "several values per particle" in err


def test_view_into_a_closed_pipe_is_quiet(run_dir):
    """``psph view FILE | head``: the reader leaves early. psph said
    "psph view: 'FILE': [Errno 32] Broken pipe", as if the file were bad."""
    import subprocess
    import sys

    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before psph writes a byte
    try:
        run = subprocess.run([sys.executable, "-m", "psph.tools.cli", "view",
                              str(run_dir / "patch_10.hdf5")], stdout=write_end,
                             stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write_end)
    assert run.returncode == 141, run.stderr
    assert run.stderr == ""


def _tank_3d(tmp_path, dim_parameter=True):
    """A 3D tank (floor and four side walls, two layers) holding a block of
    still water: seen whole from above or from the side, walls cover it."""
    dx = 0.1
    g = np.arange(-2, 12) * dx + dx / 2
    x, y, z = (a.ravel() for a in np.meshgrid(g, g, np.arange(-2, 8) * dx + dx / 2,
                                              indexing="ij"))
    wall = (x < 0) | (x > 1) | (y < 0) | (y > 1) | (z < 0)
    water = ~wall & (z < 0.5)
    boundary = get_particle_array(name="boundary", x=x[wall], y=y[wall], z=z[wall],
                                  h=1.3 * dx, m=1.0)
    fluid = get_particle_array(name="fluid", x=x[water], y=y[water], z=z[water],
                               h=1.3 * dx, m=1.0, p=z[water])
    path = str(tmp_path / "tank_0.hdf5")
    io.dump(path, [fluid, boundary], {"t": 0.0, "dt": 0.1, "iteration": 0},
            parameters={"dim": 3} if dim_parameter else None)
    return path, dx


def _drawn(monkeypatch, argv):
    """Run ``psph plot`` and return the figure's axes as it is saved."""
    import matplotlib.figure
    seen = {}

    def keep(fig, *args, **kwargs):
        seen["ax"] = fig.axes[0]

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", keep)
    assert main(argv) == 0
    return seen["ax"]


@pytest.mark.parametrize("dim_parameter", [True, False])
def test_plot_of_a_3d_file_shows_the_fluid_not_the_walls(tmp_path, monkeypatch,
                                                        dim_parameter):
    """A 3D tank's plot is a section (x, z) through the middle: every fluid
    particle drawn is seen, none lies under a wall particle drawn over it
    (the x-y scatter of every particle drew the floor over all the water)."""
    path, dx = _tank_3d(tmp_path, dim_parameter)
    ax = _drawn(monkeypatch, ["plot", path, "--prop", "p", "-o", str(tmp_path / "t.png")])
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x", "z")
    assert "section y = " in ax.get_title()
    layers = {c.get_label(): c for c in ax.collections}
    fluid, boundary = layers["fluid"], layers["boundary"]
    pts = fluid.get_offsets()
    assert len(pts) > 0 and fluid.get_zorder() > boundary.get_zorder()
    # The water is 10 x 10 x 5 particles: the section holds one or two layers.
    assert len(pts) in (50, 100)
    walls = boundary.get_offsets()
    assert len(walls) > 0  # the tank's outline in the section
    gap = np.min(np.hypot(pts[:, None, 0] - walls[None, :, 0],
                          pts[:, None, 1] - walls[None, :, 1]))
    assert gap > 0.5 * dx
    # Colour by p: the section's values, not the array's first ones.
    assert np.allclose(np.sort(fluid.get_array()), np.sort(pts[:, 1]))


def test_plot_of_a_3d_file_other_views(tmp_path, monkeypatch, capsys):
    path, dx = _tank_3d(tmp_path)
    out = str(tmp_path / "t.png")
    ax = _drawn(monkeypatch, ["plot", path, "--axes", "xy", "--section", "0.25", "-o", out])
    assert "section z = 0.25" in ax.get_title()
    assert len({c.get_label(): c for c in ax.collections}["fluid"].get_offsets()) in (100, 200)
    # A projection: every particle, the walls faint and under the fluid.
    ax = _drawn(monkeypatch, ["plot", path, "--thickness", "inf", "-o", out])
    layers = {c.get_label(): c for c in ax.collections}
    assert "projected along y" in ax.get_title()
    assert len(layers["fluid"].get_offsets()) == 500
    assert layers["boundary"].get_alpha() < 0.5
    assert layers["fluid"].get_zorder() > layers["boundary"].get_zorder()
    # A section outside the particles, bad axes: one line naming them.
    assert main(["plot", path, "--section", "5", "-o", out]) == 1
    err = capsys.readouterr().err
    assert "section y = 5" in err and "holds no particle" in err and "tank_0.hdf5" in err
    assert main(["plot", path, "--axes", "xx", "-o", out]) == 1
    assert "--axes 'xx'" in capsys.readouterr().err
    # A section with a projection: an error, not the place silently dropped.
    assert main(["plot", path, "--section", "0.25", "--thickness", "inf", "-o", out]) == 1
    err = capsys.readouterr().err
    assert "--section 0.25 with --thickness inf" in err and "tank_0.hdf5" in err, err


def test_plot_of_a_2d_file_is_unchanged_by_the_section_options(run_dir, monkeypatch, capsys):
    out = str(run_dir / "p.png")
    ax = _drawn(monkeypatch, ["plot", str(run_dir / "patch_10.hdf5"), "-o", out])
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x", "y")
    assert len(ax.collections[0].get_offsets()) == 4 and ax.get_title() == "t = 1"
    assert main(["plot", str(run_dir / "patch_10.hdf5"), "--section", "0", "-o", out]) == 1
    assert "cut a 3D file" in capsys.readouterr().err


def test_plot_colours_every_array_on_the_colour_bar_s_scale(tmp_path, monkeypatch):
    """With --prop, every array is coloured on one scale, the colour bar's:
    each scatter scaled its own values, so a wall at p 10-20 and a fluid at
    p 0-1 showed the same colours, and the bar told the fluid's only."""
    fluid = get_particle_array(name="fluid", x=[0.0, 0.1], y=[0.0, 0.0], h=0.1, m=1.0,
                               p=[0.0, 1.0], u=[1.0, 1.0])
    wall = get_particle_array(name="wall", x=[0.0, 0.1], y=[-0.1, -0.1], h=0.1, m=1.0,
                              p=[10.0, 20.0])
    path = str(tmp_path / "two_0.hdf5")
    io.dump(path, [fluid, wall], {"t": 0.0, "dt": 0.1, "iteration": 0})
    ax = _drawn(monkeypatch, ["plot", path, "--prop", "p", "-o", str(tmp_path / "t.png")])
    scales = {c.get_label(): (c.norm.vmin, c.norm.vmax) for c in ax.collections}
    assert scales == {"fluid": (0.0, 20.0), "wall": (0.0, 20.0)}
