"""Reading output files: whole files, one rank's share, or only what a file holds.

:func:`load` reads a whole file on one process, with each array's particles
sorted by ``gid`` (a file written on several ranks holds them in rank order).
:func:`load_share` reads only rows ``[lo, hi)`` of each array, the share of
one rank of several (see :func:`~psph.solver.io.slabs.share`), in pieces of
at most ``buffer_bytes`` read straight into the new arrays: a restart on M
ranks reads every row once, and no rank more than its share.
"""

from __future__ import annotations

import errno
import json
import os
from typing import Any, Callable, Sequence

import h5py
import numpy as np

from psph import __version__
from psph.base.particle_array import BOOKKEEPING, TYPE_TO_DTYPE, ParticleArray

from .array_data import ArrayData
from .layout import (
    FORMAT_NAME,
    FORMAT_VERSION,
    OutputFileError,
    _from_attribute,
    numbered_outputs,
)
from .pysph_files import is_pysph_file, read_pysph_file
from .slabs import buffer_stats, check_buffer_bytes, chunk_rows, share


def _open_output(path: str, allow_pysph: bool = False) -> h5py.File:
    """Open a psph output file (or, with ``allow_pysph``, a PySPH one) for
    reading, with errors that name it."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"psph output file {path!r} does not exist")
    if os.path.isdir(path):
        raise OutputFileError(f"{path!r} is a directory, not a psph output file"
                              + _newest_output_hint(path))
    if not os.access(path, os.R_OK):
        # (libhdf5 would call it "not HDF5" or "truncated or corrupted")
        raise PermissionError(errno.EACCES, "psph output file cannot be read: permission "
                              "denied", path)
    if not h5py.is_hdf5(path):
        raise OutputFileError(f"{path!r} is not an HDF5 file, so not a psph output file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise OutputFileError(f"{path!r} cannot be opened as HDF5 (truncated or corrupted?): "
                              f"{exc}") from exc
    try:
        if not (allow_pysph and is_pysph_file(f)):
            _check_format(f, path)
    except BaseException:
        f.close()
        raise
    return f


def _newest_output_hint(directory: str) -> str:
    """Which output file of ``directory`` has the highest iteration, as a
    hint for a user who gave the directory (or that it has none)."""
    numbered = [(number, name) for _, number, name in numbered_outputs(directory)]
    if not numbered:
        return " (and it holds no output files)"
    return f"; its newest output file is {os.path.join(directory, max(numbered)[1])!r}"


def _check_format(f: h5py.File, path: str) -> None:
    fmt = _from_attribute(f.attrs.get("format"))
    if fmt is None and is_pysph_file(f):
        raise OutputFileError(f"{path!r} is a PySPH output file: psph's load() reads it "
                              f"(for post-processing), but this needs a psph output file "
                              f"(a restart cannot start from a PySPH file)")
    if fmt != FORMAT_NAME:
        raise OutputFileError(f"{path!r} is an HDF5 file but not a psph output file: its root "
                              f"attribute 'format' is {fmt!r}, not {FORMAT_NAME!r}")
    version = _from_attribute(f.attrs.get("format_version"))
    if not isinstance(version, int):
        raise OutputFileError(f"{path!r}: root attribute 'format_version' is missing")
    if version > FORMAT_VERSION:
        raise OutputFileError(f"{path!r} has format version {version}, newer than this psph "
                              f"({__version__}) reads (up to {FORMAT_VERSION})")
    for group in ("solver_data", "particles"):
        if not isinstance(f.get(group), h5py.Group):
            raise OutputFileError(f"{path!r}: not a complete psph output file, the group "
                                  f"'/{group}' is missing")


def _read_array(group: h5py.Group, path: str, read_data: bool = True,
                read_constants: bool | None = None,
                only: Sequence[str] | None = None) -> ArrayData:
    """One particle array of an open file (datasets left out if not
    ``read_data``, constants if not ``read_constants``, which defaults to
    ``read_data``; with ``only``, just those properties and the bookkeeping
    ones)."""
    name = group.name.rsplit("/", 1)[-1]
    where = f"{path!r}: particle array {name!r}"
    n = _from_attribute(group.attrs.get("num_particles"))
    if not isinstance(n, int) or n < 0:
        raise OutputFileError(f"{where} has no valid 'num_particles' attribute")
    agroup, cgroup = group.get("arrays"), group.get("constants")
    if not isinstance(agroup, h5py.Group) or not isinstance(cgroup, h5py.Group):
        raise OutputFileError(f"{where}: the group 'arrays' or 'constants' is missing")
    props, strides, types, defaults = {}, {}, {}, {}
    wanted = None if only is None else set(only) | set(BOOKKEEPING)
    for pname, dset in agroup.items():
        if wanted is not None and pname not in wanted:
            continue
        pwhere = f"{where}, property {pname!r}"
        if not isinstance(dset, h5py.Dataset):
            raise OutputFileError(f"{pwhere} is not a dataset")
        stride = _from_attribute(dset.attrs.get("stride"))
        ctype = _from_attribute(dset.attrs.get("type"))
        if not isinstance(stride, int) or stride < 1 or ctype not in TYPE_TO_DTYPE:
            raise OutputFileError(f"{pwhere}: invalid 'stride' ({stride!r}) or 'type' "
                                  f"({ctype!r}) attribute")
        if dset.ndim != 1 or dset.dtype != TYPE_TO_DTYPE[ctype]:
            raise OutputFileError(f"{pwhere}: dataset of shape {dset.shape} and dtype "
                                  f"{dset.dtype} does not match type {ctype!r}")
        if dset.size != n * stride:
            raise OutputFileError(f"{pwhere} has {dset.size} values, but {n} particles with "
                                  f"stride {stride} need {n * stride} (truncated or corrupted)")
        if read_data:
            try:
                props[pname] = dset[()] if dset.size else np.zeros(0, dset.dtype)
            except (OSError, RuntimeError) as exc:
                raise _unreadable(pwhere, dset, exc) from exc
        else:
            props[pname] = np.zeros(0, dset.dtype)
        strides[pname], types[pname] = stride, ctype
        if "default" in dset.attrs:
            defaults[pname] = _from_attribute(dset.attrs["default"])
    constants = {}
    if read_data if read_constants is None else read_constants:
        for cname, dset in cgroup.items():
            try:
                constants[cname] = np.atleast_1d(dset[()])
            except (OSError, RuntimeError, AttributeError) as exc:
                raise OutputFileError(f"{where}, constant {cname!r} cannot be read: "
                                      f"{exc}") from exc
    outputs = _from_attribute(group.attrs.get("output_property_arrays", np.zeros(0, "O")))
    outputs = list(outputs) if isinstance(outputs, (list, np.ndarray)) else []
    if wanted is not None:
        outputs = [p for p in outputs if p in props]
    missing = [p for p in outputs if p not in props]
    if missing:
        raise OutputFileError(f"{where}: output_property_arrays names properties that are "
                              f"not in the file: {missing}")
    return ArrayData(name=name, num_particles=n, properties=props, stride=strides,
                     types=types, defaults=defaults, constants=constants,
                     output_property_arrays=outputs)


def _read_header(f: h5py.File, path: str) -> dict[str, Any]:
    solver = {k: _from_attribute(v) for k, v in f["solver_data"].attrs.items()}
    try:
        parameters = json.loads(_from_attribute(f.attrs.get("parameters", "{}")))
    except (TypeError, ValueError) as exc:
        raise OutputFileError(f"{path!r}: the 'parameters' attribute is not valid JSON "
                              f"({exc})") from exc
    info = {"filename": path, "format": FORMAT_NAME,
            "format_version": _from_attribute(f.attrs["format_version"]),
            "psph_version": _from_attribute(f.attrs.get("psph_version", "")),
            "detailed_output": bool(f.attrs.get("detailed_output", False)),
            "only_real": bool(f.attrs.get("only_real", True))}
    return {"solver_data": solver, "parameters": parameters or {}, "info": info}


def load(filename: str | os.PathLike, properties: Sequence[str] | None = None
         ) -> dict[str, Any]:
    """Read a psph output file, each array's particles sorted by ``gid``.

    PySPH's HDF5 output files are read too (see
    :mod:`psph.solver.io.pysph_files`): their properties, constants and
    ``t``, ``dt``, ``count``; ``info['format']`` is then ``'pysph'``.

    ``properties`` limits what is read to those properties (of every array
    that has them) and the bookkeeping ones (``tag``, ``pid``, ``gid``):
    post-processing a large run then needs only the memory of what it uses.

    Returns
    -------
    dict
        ``'arrays'``: name -> :class:`ParticleArray` (stored types, strides,
        constants, defaults and output arrays); ``'solver_data'``: ``t``,
        ``dt``, ``iteration``, ``count`` and any extras; ``'parameters'``:
        the run's parameters; ``'info'``: the file's name, format and psph
        versions and its ``detailed_output`` / ``only_real`` flags.

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    OutputFileError
        The file is not HDF5, not a psph output file, or is damaged; the
        message names the file (and the array and property).
    """
    return _read_file(filename, lambda group, path: _sorted_by_gid(
        _read_array(group, path, only=properties)).to_particle_array(),
        pysph_properties=properties, allow_pysph=True)


def _read_file(filename: str | os.PathLike,
               read: Callable[[h5py.Group, str], Any],
               pysph_properties: Sequence[str] | None = None,
               allow_pysph: bool = False) -> dict[str, Any]:
    """A file's header (as :func:`load` returns it) and, in ``'arrays'``,
    name -> ``read(group, path)`` for each of its particle arrays; with
    ``allow_pysph``, a PySPH file's arrays (``pysph_properties`` of them)
    sorted by gid instead."""
    path = os.fspath(filename)
    try:
        with _open_output(path, allow_pysph=allow_pysph) as f:
            if allow_pysph and is_pysph_file(f):
                out = read_pysph_file(f, path, only=pysph_properties)
                out["arrays"] = {name: _sorted_by_gid(data).to_particle_array()
                                 for name, data in out["arrays"].items()}
                return out
            out = _read_header(f, path)
            out["arrays"] = {name: read(_array_group(group, name, path), path)
                             for name, group in f["particles"].items()}
    except (OutputFileError, FileNotFoundError, PermissionError):
        raise
    except (OSError, RuntimeError, KeyError) as exc:
        # HDF5's own errors on a damaged file (a header or attribute that does
        # not decode) name neither the file nor what was being read.
        raise OutputFileError(f"{path!r} cannot be read (truncated or corrupted?): "
                              f"{type(exc).__name__}: {exc}") from exc
    return out


def _array_group(group: Any, name: str, path: str) -> h5py.Group:
    """``/particles/<name>`` of an open file, checked to be a readable group."""
    if not isinstance(group, h5py.Group) or group.name is None:
        raise OutputFileError(f"{path!r}: '/particles/{name}' is not a readable particle "
                              "array group (truncated or corrupted?)")
    return group


def _sorted_by_gid(data: ArrayData) -> ArrayData:
    """``data`` with its particles in increasing ``gid`` (stable; as it is if
    it has no gid or is sorted already)."""
    gid = data.properties.get("gid")
    if gid is None or gid.size < 2 or bool(np.all(gid[1:] >= gid[:-1])):
        return data
    order = np.argsort(gid, kind="stable")
    for pname, arr in data.properties.items():
        stride = data.stride[pname]
        data.properties[pname] = arr.reshape(-1, stride)[order].ravel()
    return data


def _read_rows(dset: h5py.Dataset, dest: np.ndarray, lo: int, rows: int, stride: int,
               buffer_bytes: int, where: str) -> None:
    """Rows ``lo .. lo + rows`` of ``dset`` into ``dest``, piece by piece."""
    for a, b in chunk_rows(rows, stride * dest.itemsize, buffer_bytes):
        buffer_stats.record((b - a) * stride * dest.itemsize)
        try:
            dset.read_direct(dest, np.s_[(lo + a) * stride:(lo + b) * stride],
                             np.s_[a * stride:b * stride])
        except (OSError, RuntimeError) as exc:
            raise _unreadable(where, dset, exc, ((lo + a) * stride, (lo + b) * stride)) \
                from exc


def _unreadable(where: str, dset: h5py.Dataset, exc: BaseException,
                values: tuple[int, int] | None = None) -> OutputFileError:
    """The error for a dataset HDF5 could not read: with the checksum
    (Fletcher32) on, a failing filter means the data on disk are damaged."""
    span = f" (values {values[0]} to {values[1] - 1})" if values else ""
    if dset.fletcher32 and "filter" in str(exc).lower():
        return OutputFileError(f"{where}: the data{span} do not match their checksum "
                               f"(Fletcher32): the file is damaged ({exc})")
    return OutputFileError(f"{where} cannot be read{span} (corrupted?): {exc}")


def load_share(filename: str | os.PathLike, rank: int = 0, size: int = 1,
               buffer_bytes: int | None = None,
               properties: Sequence[str] | None = None) -> dict[str, Any]:
    """Read rank ``rank``'s share (of ``size``) of every array of a file
    (with ``properties``, only those and the bookkeeping ones, as :func:`load`).

    Not collective: each rank reads its own rows, ``share(n, rank, size)``
    of an array of ``n`` particles, so that ``size`` ranks together read
    every particle once. The particles are then usually on the wrong rank:
    :meth:`psph.parallel.manager.ParallelManager.distribute` moves them to
    their owners.

    Returns
    -------
    dict
        As :func:`load` (``'arrays'`` holds this rank's particles, in file
        order), with ``'info'['rows']``: name -> ``(lo, hi, n)``.
    """
    limit = check_buffer_bytes(buffer_bytes,
                               f"load_share({os.fspath(filename)!r}): buffer_bytes")

    def read(group: h5py.Group, path: str) -> tuple[ParticleArray, tuple[int, int, int]]:
        meta = _read_array(group, path, read_data=False, read_constants=True,
                           only=properties)
        lo, hi = share(meta.num_particles, rank, size)
        pa = meta.to_particle_array()
        if hi > lo:
            # Exactly the share's size; every property is read below.
            pa._set_count(hi - lo, keep=0, spare=False)
            for pname in BOOKKEEPING:  # a file without them: local, numbered by row
                if pname not in meta.properties:
                    pa.properties[pname][:] = np.arange(lo, hi) if pname == "gid" else 0
            for pname in meta.properties:
                _read_rows(group["arrays"][pname], pa.properties[pname], lo, hi - lo,
                           meta.stride[pname], limit,
                           f"{path!r}: particle array {meta.name!r}, property {pname!r}")
            pa.align_particles()
        return pa, (lo, hi, meta.num_particles)

    out = _read_file(filename, read)
    out["info"]["rows"] = {name: rows for name, (_, rows) in out["arrays"].items()}
    out["arrays"] = {name: pa for name, (pa, _) in out["arrays"].items()}
    return out


def file_info(filename: str | os.PathLike) -> dict[str, Any]:
    """What a file holds, without reading the particle data.

    Returns
    -------
    dict
        ``'solver_data'``, ``'parameters'``, ``'info'`` as :func:`load`, and
        ``'arrays'``: name -> ``{'num_particles': n, 'properties':
        {prop: (stride, type)}}``.
    """
    def read(group: h5py.Group, path: str) -> dict[str, Any]:
        data = _read_array(group, path, read_data=False)
        return {"num_particles": data.num_particles,
                "properties": {p: (data.stride[p], data.types[p]) for p in data.properties}}

    return _read_file(filename, read)

