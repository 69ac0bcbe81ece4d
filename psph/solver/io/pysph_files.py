"""Reading PySPH's HDF5 output files, so that a ported application's
post-processing reads the results of its PySPH runs with :func:`load`.

PySPH (1.0b2) writes, per file: a group ``/particles/<array>`` per array
with ``arrays/<property>`` datasets (attributes ``stored``, ``stride``,
``type``, ``default``; properties not stored are empty) and ``constants/<name>``
datasets, and ``/solver_data`` with the attributes ``t``, ``dt`` and ``count``
(the step). There is no format attribute; the layout tells it apart from a
psph file. Its ``.npz`` files hold pickled Python objects, which psph does
not unpickle.
"""

from __future__ import annotations

from typing import Any, Sequence

import h5py
import numpy as np

from psph.base.particle_array import BOOKKEEPING, TYPE_TO_DTYPE

from .array_data import ArrayData
from .layout import OutputFileError, _from_attribute

__all__ = ["is_pysph_file", "read_pysph_file"]

#: PySPH's C type names that psph's differ from.
_TYPE_NAMES = {"unsigned long long": "unsigned long", "long long": "long"}
#: PySPH's gid of a particle it never numbered (serial runs leave all unset).
_UNSET_GID = 2 ** 32 - 1


def is_pysph_file(f: h5py.File) -> bool:
    """True when the open file has PySPH's layout (and no psph format mark)."""
    if "format" in f.attrs:
        return False
    particles, solver = f.get("particles"), f.get("solver_data")
    if not isinstance(particles, h5py.Group) or not isinstance(solver, h5py.Group):
        return False
    return all(isinstance(g, h5py.Group) and isinstance(g.get("arrays"), h5py.Group)
               for g in particles.values())


def _read_array(group: h5py.Group, path: str, only: Sequence[str] | None) -> ArrayData:
    name = group.name.rsplit("/", 1)[-1]
    where = f"{path!r} (PySPH file): particle array {name!r}"
    props: dict[str, dict[str, Any]] = {}
    for pname, dset in group["arrays"].items():
        ctype = _from_attribute(dset.attrs.get("type", "double"))
        ctype = _TYPE_NAMES.get(ctype, ctype)
        if pname in BOOKKEEPING:
            ctype = BOOKKEEPING[pname]
        if ctype not in TYPE_TO_DTYPE:
            raise OutputFileError(f"{where}, property {pname!r}: type {ctype!r} is not one "
                                  f"psph has ({sorted(TYPE_TO_DTYPE)})")
        stride = _from_attribute(dset.attrs.get("stride", 1))
        if not isinstance(stride, int) or stride < 1:
            raise OutputFileError(f"{where}, property {pname!r}: bad stride {stride!r}")
        props[pname] = {"stored": bool(dset.attrs.get("stored", dset.shape != (0,))),
                        "type": ctype, "stride": stride, "dset": dset,
                        "default": _from_attribute(dset.attrs.get("default", 0))}
    stored = [p for p, d in props.items() if d["stored"]]
    counts = {p: props[p]["dset"].shape[0] // props[p]["stride"] for p in stored}
    n = max(counts.values(), default=0)
    bad = [p for p in stored if props[p]["dset"].shape[0] != n * props[p]["stride"]]
    if bad:
        raise OutputFileError(f"{where}, property {bad[0]!r}: {props[bad[0]]['dset'].shape[0]} "
                              f"values, not {n} particles times stride "
                              f"{props[bad[0]]['stride']}")
    keep = list(props) if only is None else [p for p in props if p in only
                                             or p in BOOKKEEPING]
    data: dict[str, np.ndarray] = {}
    for pname in keep:
        d = props[pname]
        dtype = TYPE_TO_DTYPE[d["type"]]
        if d["stored"]:
            data[pname] = np.asarray(d["dset"][()], dtype=dtype).ravel()
        else:
            data[pname] = np.full(n * d["stride"], d["default"], dtype=dtype)
    for pname, ctype in BOOKKEEPING.items():  # PySPH may not store them
        if pname not in data:
            data[pname] = np.zeros(n, dtype=TYPE_TO_DTYPE[ctype])
    gid = data["gid"]
    if n and (np.any(gid == _UNSET_GID) or np.unique(gid).size != n):
        gid[:] = np.arange(n)  # unset or repeated: numbered by row, as PySPH's order
    constants: dict[str, np.ndarray] = {}
    cgroup = group.get("constants")
    if isinstance(cgroup, h5py.Group):
        for cname, dset in cgroup.items():
            constants[cname] = np.atleast_1d(np.asarray(dset[()]))
    out = ArrayData(name=name, num_particles=n, properties=data,
                    stride={p: props[p]["stride"] if p in props else 1 for p in data},
                    types={p: props[p]["type"] if p in props else BOOKKEEPING[p]
                           for p in data},
                    defaults={p: props[p]["default"] for p in data if p in props
                              and props[p]["stride"] == 1},
                    constants=constants,
                    output_property_arrays=[p for p in stored if p in data])
    try:
        out.validate()
    except (TypeError, ValueError) as exc:
        raise OutputFileError(f"{where}: {exc}") from exc
    return out


def read_pysph_file(f: h5py.File, path: str, only: Sequence[str] | None = None
                    ) -> dict[str, Any]:
    """What :func:`psph.solver.io.load` returns, from an open PySPH file,
    with each array as :class:`ArrayData` in the file's order.

    ``solver_data`` has PySPH's ``t``, ``dt`` and ``count`` (its step
    count), and ``iteration`` (psph's name for the step count) the same;
    ``info['format']`` is ``'pysph'``.
    """
    solver = {k: _from_attribute(v) for k, v in f["solver_data"].attrs.items()}
    step = int(solver.get("count", 0))
    solver.setdefault("t", 0.0)
    solver.setdefault("dt", 0.0)
    solver["iteration"] = step
    arrays = {name: _read_array(group, path, only) for name, group in f["particles"].items()}
    info = {"filename": path, "format": "pysph", "format_version": None,
            "psph_version": "", "detailed_output": False, "only_real": True}
    return {"arrays": arrays, "solver_data": solver, "parameters": {}, "info": info}
