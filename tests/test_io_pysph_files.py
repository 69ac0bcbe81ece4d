"""psph.solver.io.pysph_files: load() reads PySPH's HDF5 output files (the
layout PySPH 1.0b2 writes, made here with h5py), and a restart refuses them
with a message that says why."""

import h5py
import numpy as np
import pytest

from psph.solver.io import OutputFileError, load, load_share


def write_pysph_like(path, gid=None):
    """A file in PySPH 1.0b2's layout: 4 fluid particles, one stored strided
    property, properties not stored, a constant, solver data."""
    with h5py.File(path, "w") as f:
        arrays = f.create_group("particles/fluid/arrays")
        consts = f.create_group("particles/fluid/constants")

        def prop(name, data, ctype="double", stride=1, default=0, stored=True):
            d = arrays.create_dataset(name, data=data if stored else np.zeros(0))
            d.attrs.update({"name": name, "type": ctype, "stride": stride,
                            "default": default, "stored": stored, "data": "None"})

        prop("x", np.array([0.3, 0.1, 0.2, 0.4]))
        prop("y", np.zeros(4))
        prop("rho", np.array([1000.0, 1001.0, 1002.0, 1003.0]))
        prop("m_mat", np.arange(4 * 9, dtype=float), stride=9)
        prop("au", None, stored=False, default=0)
        prop("tag", np.zeros(4, dtype=np.int32), ctype="int")
        prop("pid", np.zeros(4, dtype=np.int32), ctype="int")
        prop("gid", (np.full(4, 2**32 - 1) if gid is None else np.asarray(gid)
                     ).astype(np.uint32), ctype="unsigned int", default=2**32 - 1)
        consts.create_dataset("c0", data=np.array([10.0]))
        f.create_group("solver_data").attrs.update({"t": 0.25, "dt": 1e-3, "count": 250})


def test_load_reads_a_pysph_file(tmp_path):
    path = tmp_path / "run_00250.hdf5"
    write_pysph_like(path)
    data = load(path)
    assert data["info"]["format"] == "pysph"
    assert data["solver_data"]["t"] == 0.25 and data["solver_data"]["count"] == 250
    assert data["solver_data"]["iteration"] == 250
    fluid = data["arrays"]["fluid"]
    assert fluid.get_number_of_particles() == 4
    # Unset gids are numbered by row: the file's order is kept.
    np.testing.assert_array_equal(fluid.gid, np.arange(4))
    np.testing.assert_array_equal(fluid.x, [0.3, 0.1, 0.2, 0.4])
    np.testing.assert_array_equal(fluid.m_mat.reshape(4, 9), np.arange(36.0).reshape(4, 9))
    np.testing.assert_array_equal(fluid.au, np.zeros(4))  # not stored: the default
    assert fluid.constants["c0"][0] == 10.0
    assert "au" not in fluid.output_property_arrays and "rho" in fluid.output_property_arrays
    # Only some properties.
    part = load(path, properties=["rho"])["arrays"]["fluid"]
    assert set(part.properties) == {"rho", "gid", "pid", "tag"}


def test_set_gids_order_the_particles(tmp_path):
    path = tmp_path / "par.hdf5"
    write_pysph_like(path, gid=[3, 1, 2, 0])
    fluid = load(path)["arrays"]["fluid"]
    np.testing.assert_array_equal(fluid.gid, [0, 1, 2, 3])
    np.testing.assert_array_equal(fluid.x, [0.4, 0.1, 0.2, 0.3])
    np.testing.assert_array_equal(fluid.rho, [1003.0, 1001.0, 1002.0, 1000.0])


def test_damaged_pysph_file_and_restart_are_refused_by_name(tmp_path):
    path = tmp_path / "bad.hdf5"
    write_pysph_like(path)
    with h5py.File(path, "a") as f:
        d = f["particles/fluid/arrays/rho"]
        del f["particles/fluid/arrays/rho"]
        f.create_dataset("particles/fluid/arrays/rho", data=np.zeros(3))
        f["particles/fluid/arrays/rho"].attrs.update({"type": "double", "stride": 1,
                                                      "stored": True})
        del d
    with pytest.raises(OutputFileError, match="'fluid', property 'rho': 3 values"):
        load(path)
    good = tmp_path / "good.hdf5"
    write_pysph_like(good)
    with pytest.raises(OutputFileError, match="is a PySPH output file.*restart"):
        load_share(good, 0, 1)
