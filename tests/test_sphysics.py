"""psph.tools.sphysics: SPHysics INDAT/IPART files to particle arrays."""

import gzip
import logging

import numpy as np
import pytest

from psph.tools import sphysics
from psph.tools.sphysics import sphysics2pysph


def write_case(tmp_path, dim, n=5, nb=2, gz=True):
    """A particle file of ``n`` particles (``nb`` boundary first) and an INDAT."""
    rng = np.random.default_rng(dim)
    data = rng.normal(size=(n, 9 if dim == 3 else 7))
    indat = np.zeros(30)
    indat[21:28] = [0.1, 0.1, 0.1, 0.13, n, nb, nb]
    paths = []
    for name, values in (("IPART", data), ("INDAT", indat)):
        path = tmp_path / (name + (".gz" if gz else ""))
        text = "\n".join(" ".join(repr(float(v)) for v in np.atleast_1d(row))
                         for row in values)
        if gz:
            with gzip.open(path, "wt") as fh:
                fh.write(text)
        else:
            path.write_text(text)
        paths.append(str(path))
    return data, paths


@pytest.mark.parametrize("dim", [2, 3])
def test_columns_become_the_fluid_and_boundary_arrays(tmp_path, dim):
    data, (ipart, indat) = write_case(tmp_path, dim, gz=dim == 3)
    fluid, boundary = sphysics2pysph(ipart, indat, dim=dim, vtk=False)
    assert (fluid.name, boundary.name) == ("fluid", "boundary")
    assert (fluid.get_number_of_particles(), boundary.get_number_of_particles()) == (3, 2)
    names = ("x", "y", "z", "u", "v", "w", "rho", "p", "m") if dim == 3 else \
        ("x", "y", "u", "v", "rho", "p", "m")  # 2D: SPHysics' x-z plane is psph's x-y
    for k, name in enumerate(names):
        np.testing.assert_array_equal(boundary.properties[name], data[:2, k], err_msg=name)
        np.testing.assert_array_equal(fluid.properties[name], data[2:, k], err_msg=name)
    assert np.all(fluid.h == 0.13) and "arho" in fluid.properties


def test_bad_files_are_named(tmp_path, caplog):
    _, (ipart, indat) = write_case(tmp_path, 3)
    with pytest.raises(ValueError, match="has 9 columns; a 2D SPHysics particle file has 7"):
        sphysics2pysph(ipart, indat, dim=2)
    with pytest.raises(ValueError, match="dim must be 2 or 3"):
        sphysics2pysph(ipart, indat, dim=1)
    _, (ipart, indat) = write_case(tmp_path, 3, n=5, nb=7)
    with pytest.raises(ValueError, match="gives 7 boundary particles"):
        sphysics2pysph(ipart, indat)
    _, (ipart, indat) = write_case(tmp_path, 3)
    with caplog.at_level(logging.WARNING):
        sphysics2pysph(ipart, indat)  # vtk=True, PySPH's default: reported
    assert "psph writes no VTK files" in caplog.text


def test_the_name_a_script_gets_from_replacing_every_pysph_is_the_same_function():
    """PySPH's dambreak_sphysics.py with every 'pysph' made 'psph' (sed
    s/pysph/psph/g) imports sphysics2psph."""
    from psph.tools.sphysics import sphysics2psph
    assert sphysics2psph is sphysics2pysph and "sphysics2psph" in sphysics.__all__
