"""Read SPHysics particle data into psph particle arrays, as PySPH's
``pysph.tools.sphysics``.

SPHysics (https://wiki.manchester.ac.uk/sphysics) describes a run by an
``INDAT`` file (the numerical parameters, one number a line) and particle
files (``IPART`` the initial state, ``PART_<n>`` later ones, one particle a
line); either may be gzipped. The boundary particles come first in the
particle files.

>>> from psph.tools.sphysics import sphysics2pysph
>>> fluid, boundary = sphysics2pysph('IPART.gz', 'INDAT.gz', dim=3, vtk=False)
"""

from __future__ import annotations

import logging
import os
from typing import Any

import numpy as np

from ..base.particle_array import ParticleArray
from ..base.utils import get_particle_array_wcsph

__all__ = ["sphysics2pysph", "sphysics2psph"]

logger = logging.getLogger(__name__)

#: lines (0-based) of INDAT holding dx, dy, dz, h, the number of particles,
#: of boundary particles and of fixed boundary particles (SPHysics user
#: guide, the INDAT layout)
_INDAT_LINES = {"dx": 21, "dy": 22, "dz": 23, "h": 24, "np": 25, "nb": 26, "nbf": 27}

#: the columns of a particle file: 3D x y z u v w rho p m; 2D x z u w rho p m
_COLUMNS = {3: ("x", "y", "z", "u", "v", "w", "rho", "p", "m"),
            2: ("x", "z", "u", "w", "rho", "p", "m")}


def _read_indat(indat: str) -> dict[str, float]:
    values = np.loadtxt(indat, ndmin=1)
    last = max(_INDAT_LINES.values())
    if values.size <= last:
        raise ValueError(f"sphysics2pysph: {indat!r} has {values.size} values; an SPHysics "
                         f"INDAT file has at least {last + 1}")
    return {k: float(values[i]) for k, i in _INDAT_LINES.items()}


def sphysics2pysph(partfile: str, indat: str = "INDAT", dim: int = 3,
                   vtk: bool = True) -> list[ParticleArray]:
    """The fluid and boundary arrays of an SPHysics particle file.

    Parameters
    ----------
    partfile
        The particle file (``IPART``, ``PART_00032``, gzipped or not).
    indat
        The run's ``INDAT`` file (for ``h`` and the number of boundary
        particles).
    dim
        2 or 3: the layout of the particle file. A 2D SPHysics run is in the
        x-z plane: its z and w become psph's y and v (PySPH 1.0b2's 2D branch
        fails on an undefined ``y``).
    vtk
        PySPH also writes VTK files of the arrays; psph has no VTK writer,
        so this is reported and ignored (``psph dump-xdmf`` makes files
        ParaView opens from psph's output).

    Returns
    -------
    list
        ``[fluid, boundary]``: WCSPH arrays (``get_particle_array_wcsph``)
        named ``'fluid'`` and ``'boundary'``, with ``x, y, z, u, v, w, rho, p,
        m`` from the file and ``h`` from ``INDAT``.

    Raises
    ------
    ValueError
        When ``dim`` is not 2 or 3, or the file's columns do not fit it, or
        the counts of ``INDAT`` do not fit the file.
    """
    if dim not in _COLUMNS:
        raise ValueError(f"sphysics2pysph: dim must be 2 or 3, got {dim!r}")
    data = np.loadtxt(partfile, ndmin=2)
    names = _COLUMNS[dim]
    if data.shape[1] != len(names):
        raise ValueError(f"sphysics2pysph: {partfile!r} has {data.shape[1]} columns; a "
                         f"{dim}D SPHysics particle file has {len(names)} ({' '.join(names)})"
                         " - is dim right?")
    params = _read_indat(indat)
    nb = int(params["nb"])
    if not 0 <= nb <= data.shape[0]:
        raise ValueError(f"sphysics2pysph: {indat!r} gives {nb} boundary particles, "
                         f"{partfile!r} has {data.shape[0]} particles")
    cols = {name: data[:, k] for k, name in enumerate(names)}
    if dim == 2:  # the x-z plane -> psph's x-y plane
        cols["y"], cols["v"] = cols.pop("z"), cols.pop("w")
    h = np.full(data.shape[0], params["h"])
    arrays = []
    for name, part in (("fluid", slice(nb, None)), ("boundary", slice(0, nb))):
        props: dict[str, Any] = {k: np.array(v[part]) for k, v in cols.items()}
        arrays.append(get_particle_array_wcsph(name=name, h=h[part], **props))
    if vtk:
        logger.warning("sphysics2pysph(%s): vtk=True: psph writes no VTK files (use "
                       "'psph dump-xdmf' on its output for ParaView)",
                       os.path.basename(partfile))
    return arrays


#: The same function under the name that ``sed s/pysph/psph/g`` (the prefix
#: changed everywhere in a script, not only in its imports) makes of it.
sphysics2psph = sphysics2pysph
