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
