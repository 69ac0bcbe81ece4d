"""XDMF 3 files that present a run's output files to ParaView as a time series."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from typing import Any, Sequence

import h5py
import numpy as np

from .atomic import _atomic_write
from .layout import OutputFileError
from .reader import file_info
from .series import get_files
from .slabs import buffer_stats, check_buffer_bytes, chunk_rows


def quoteattr(value: str) -> str:
    """``value`` as a double-quoted XML attribute value (what
    ``xml.sax.saxutils.quoteattr`` gives, without importing it: it pulls in
    ``urllib`` and ``http``, a noticeable part of a cached start-up)."""
    for char, entity in (("&", "&amp;"), ("<", "&lt;"), (">", "&gt;"), ('"', "&quot;"),
                         ("\n", "&#10;"), ("\r", "&#13;"), ("\t", "&#9;")):
        value = value.replace(char, entity)
    return f'"{value}"'


# XDMF number types of psph's C types; unsigned long has none in XDMF 3.
_XDMF_NUMBER = {"double": ("Float", 8), "float": ("Float", 4), "int": ("Int", 4),
                "long": ("Int", 8), "unsigned int": ("UInt", 4)}
_XDMF_ATTRIBUTE = {1: "Scalar", 3: "Vector", 6: "Tensor6", 9: "Tensor"}


#: whether :func:`_summary` takes a file's summary from its writer (a
#: benchmark's switch: ``scripts/bench_xdmf_update.py`` compares both ways)
REUSE_WRITTEN = True

#: the summaries of the output files this process wrote last, by absolute
#: path, with the file's stamp (modification time, size) as written
_WRITTEN: dict[str, tuple[tuple[int, int] | None, dict[str, Any]]] = {}
_WRITTEN_KEPT = 8


def note_written(path: str, summary: dict[str, Any]) -> None:
    """What :func:`~psph.solver.io.writer.dump` knows of the file it has
    just written (and renamed): each array's particle count and property
    layout, the time; :func:`_summary` uses it instead of reading the
    file's metadata back (some 40 % of an output's time:
    ``scripts/bench_xdmf_update.py``, docs/performance.md) while the file is
    as it was written. The last few files only (a run's XDMF update takes
    each one after its output)."""
    key = os.path.abspath(path)
    _WRITTEN.pop(key, None)
    _WRITTEN[key] = (_stamp(path), summary)
    while len(_WRITTEN) > _WRITTEN_KEPT:
        _WRITTEN.pop(next(iter(_WRITTEN)))


def _summary(path: str, layouts: dict | None = None) -> dict[str, Any]:
    """What the XDMF file needs of ``path``: its time, and each array's
    particle count and property layout (from :func:`note_written` for a
    file this process has just written and that has not changed since;
    else read from the file's metadata).

    ``layouts`` (kept by the caller between files) holds one shared copy of
    each array's property layout, the same in every file of a run, so that
    the summaries of many files do not each hold their own.
    """
    known = _WRITTEN.get(os.path.abspath(path)) if REUSE_WRITTEN else None
    if known is not None and known[0] is not None and known[0] == _stamp(path):
        info = known[1]
    else:
        info = file_info(path)
    layouts = {} if layouts is None else layouts
    arrays = {}
    for name, array in info["arrays"].items():
        props = array["properties"]
        shared = layouts.get(name)
        if shared != props:
            layouts[name] = shared = props
        arrays[name] = {"num_particles": array["num_particles"], "properties": shared}
    return {"arrays": arrays, "solver_data": {"t": info["solver_data"].get("t", 0.0)}}


def _data_item(parent: ET.Element, ref: str, size: int, ctype: str) -> ET.Element:
    number, precision = _XDMF_NUMBER[ctype]
    item = ET.SubElement(parent, "DataItem", Dimensions=str(size), NumberType=number,
                         Precision=str(precision), Format="HDF")
    item.text = ref
    return item


def _index_file_name(xdmf_path: str) -> str:
    stem = os.path.splitext(xdmf_path)[0]
    return stem + ".index.hdf"


def _ensure_index_file(path: str, needed: int, buffer_bytes: int | None = None) -> int:
    """Make ``path`` hold ``/index`` = 0, 1, ... of at least ``needed`` values.

    Polyvertex cells need a connectivity list (0..n-1) or ParaView's XDMF 3
    reader makes no cells. All grids share this one list through hyperslabs.
    Written in pieces of at most ``buffer_bytes``. Returns its length.
    """
    limit = check_buffer_bytes(buffer_bytes)
    try:
        with h5py.File(path, "r") as f:
            dset = f.get("index")
            if isinstance(dset, h5py.Dataset) and dset.size >= needed and \
                    dset.dtype == np.int64:
                return int(dset.size)
    except OSError:
        pass
    size = 1024
    while size < needed:
        size *= 2

    def write(tmp: str) -> None:
        with h5py.File(tmp, "w") as f:
            dset = f.create_dataset("index", shape=(size,), dtype=np.int64)
            for lo, hi in chunk_rows(size, 8, limit):
                piece = np.arange(lo, hi, dtype=np.int64)
                buffer_stats.record(piece.nbytes)
                dset[lo:hi] = piece

    _atomic_write(path, write, "XDMF index file", size=8 * size + 2**20)
    return size


def _relative(path: str, start: str) -> str:
    return os.path.relpath(os.path.abspath(path), start).replace(os.sep, "/")


def _coordinates(name: str, props: dict[str, Any], where: str) -> list[str]:
    """The coordinate properties of an array (x, y and z if it has z), or a
    :class:`OutputFileError` naming the array and the file."""
    if "x" not in props or "y" not in props:
        raise OutputFileError(f"write_xdmf: {where}, particle array {name!r} has no x and "
                              "y properties to place its particles")
    coords = ["x", "y", "z"] if "z" in props else ["x", "y"]
    bad = [c for c in coords if props[c][0] != 1 or props[c][1] not in _XDMF_NUMBER]
    if bad:
        raise OutputFileError(f"write_xdmf: {where}, particle array {name!r}: coordinates "
                              f"{bad} must be scalar numbers")
    return coords


def _uniform_grid(parent: ET.Element, name: str, array: dict[str, Any], href: str,
                  index_ref: str, index_size: int, where: str) -> None:
    n = array["num_particles"]
    props = array["properties"]
    coords = _coordinates(name, props, where)
    base = f"{href}:/particles/{name}/arrays/"
    grid = ET.SubElement(parent, "Grid", Name=name, GridType="Uniform")
    topo = ET.SubElement(grid, "Topology", TopologyType="Polyvertex",
                         NumberOfElements=str(n), NodesPerElement="1")
    slab = ET.SubElement(topo, "DataItem", ItemType="HyperSlab", Dimensions=str(n),
                         Type="HyperSlab")
    sel = ET.SubElement(slab, "DataItem", Dimensions="3 1", NumberType="Int", Format="XML")
    sel.text = f"0 1 {n}"
    _data_item(slab, index_ref, index_size, "long")
    geom = ET.SubElement(grid, "Geometry", GeometryType="X_Y_Z" if len(coords) == 3 else "X_Y")
    for c in coords:
        _data_item(geom, base + c, n, props[c][1])
    for pname, (stride, ctype) in props.items():
        if ctype not in _XDMF_NUMBER:
            continue
        attr = ET.SubElement(grid, "Attribute", Name=pname, Center="Node",
                             AttributeType=_XDMF_ATTRIBUTE.get(stride, "Matrix"))
        if stride == 1:
            _data_item(attr, base + pname, n, ctype)
            continue
        # The dataset is flat. The XDMF 3 reader needs items of the dataset's
        # own rank (it counts components as values per point), the XDMF 2
        # reader takes components from the last dimension: a whole-dataset
        # hyperslab shaped "n stride" satisfies both.
        slab = ET.SubElement(attr, "DataItem", ItemType="HyperSlab",
                             Dimensions=f"{n} {stride}", Type="HyperSlab")
        sel = ET.SubElement(slab, "DataItem", Dimensions="3 1", NumberType="Int",
                            Format="XML")
        sel.text = f"0 1 {n * stride}"
        _data_item(slab, base + pname, n * stride, ctype)


def _step_text(path: str, summary: dict[str, Any], wanted: set[str] | None,
               xdmf_dir: str, index_ref: str, index_size: int) -> str:
    """The XML of one output file's time step (a spatial collection of one
    grid per non-empty array), indented for its place in the series; empty
    when no wanted array has particles."""
    present = {name: a for name, a in summary["arrays"].items()
               if (wanted is None or name in wanted) and a["num_particles"] > 0}
    if not present:
        return ""
    step = ET.Element("Grid", Name=os.path.splitext(os.path.basename(path))[0],
                      GridType="Collection", CollectionType="Spatial")
    ET.SubElement(step, "Time", Value=repr(float(summary["solver_data"].get("t", 0.0))))
    href = _relative(path, xdmf_dir)
    for name, array in present.items():
        _uniform_grid(step, name, array, href, index_ref, index_size, repr(path))
    ET.indent(step, space="  ", level=_STEP_LEVEL)
    return _STEP_INDENT + ET.tostring(step, encoding="unicode") + "\n"


#: the series' time steps sit at this depth: Xdmf > Domain > Grid > step
_STEP_LEVEL = 3
_STEP_INDENT = "  " * _STEP_LEVEL


def _head_text(series_name: str) -> str:
    return ('<?xml version="1.0" ?>\n<Xdmf Version="3.0">\n  <Domain>\n'
            f'    <Grid Name={quoteattr(series_name)} GridType="Collection" '
            'CollectionType="Temporal">\n')


#: what closes the file after the last time step (appending rewrites only it)
_TAIL = "    </Grid>\n  </Domain>\n</Xdmf>\n"


def _largest(paths: Sequence[str], summaries: Sequence[dict[str, Any]],
             wanted: set[str] | None) -> int:
    """The most particles any wanted array has in any of the files (whose
    arrays are checked for coordinates on the way)."""
    largest = 0
    for path, summary in zip(paths, summaries):
        for name, a in summary["arrays"].items():
            if (wanted is None or name in wanted) and a["num_particles"] > 0:
                _coordinates(name, a["properties"], repr(path))
                largest = max(largest, a["num_particles"])
    return largest


def write_xdmf(files: Sequence[str | os.PathLike], xdmf_filename: str | os.PathLike,
               arrays: Sequence[str] | None = None, cache: dict | None = None,
               buffer_bytes: int | None = None) -> str:
    """Write an XDMF 3 file that presents output files as a time series.

    Parameters
    ----------
    files
        psph output files, in time order.
    xdmf_filename
        The XDMF file to (re)write, atomically. Beside it goes
        ``<stem>.index.hdf``, a shared 0..n-1 connectivity list.
    arrays
        Names of the particle arrays to include (default: all).
    cache
        A dict the caller keeps between calls of :func:`update_xdmf` (this
        call fills it with what a later append needs).
    buffer_bytes
        The largest piece of the index file written at once (only the
        files' metadata is read).

    Returns
    -------
    str
        ``xdmf_filename``.

    Notes
    -----
    The top grid is a temporal collection; each file is a spatial collection
    (with its ``Time``) of one Polyvertex grid per particle array, with
    geometry ``X_Y_Z`` from the x, y, z datasets and one node attribute per
    property (Scalar, Vector for stride 3, Tensor6, Tensor for stride 9,
    Matrix otherwise). Arrays with no particles in a file are left out of
    that time step; ``unsigned long`` properties are left out (XDMF has no
    such type). Paths are relative to the XDMF file's directory.

    The files are read twice (their sizes first, for the index, then each
    step as it is written), so that memory does not grow with their number.
    """
    xdmf_path = os.fspath(xdmf_filename)
    xdmf_dir = os.path.dirname(os.path.abspath(xdmf_path))
    paths = [os.fspath(f) for f in files]
    wanted = None if arrays is None else set(arrays)
    layouts: dict = {}
    largest = max((_largest([p], [_summary(p, layouts)], wanted) for p in paths),
                  default=0)
    index_path = _index_file_name(xdmf_path)
    index_size = _ensure_index_file(index_path, largest, buffer_bytes)
    index_ref = _relative(index_path, xdmf_dir) + ":/index"
    series_name = os.path.basename(os.path.splitext(xdmf_path)[0])

    def write(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(_head_text(series_name))
            for path in paths:
                fh.write(_step_text(path, _summary(path, layouts), wanted, xdmf_dir,
                                    index_ref, index_size))
            fh.write(_TAIL)

    _atomic_write(xdmf_path, write, "XDMF file")
    if cache is not None:
        cache.clear()
        cache[_STATE] = _AppendState(xdmf_path, wanted, paths, index_size, index_ref)
    return xdmf_path


#: the key under which :func:`update_xdmf`'s cache keeps its state
_STATE = "<xdmf append state>"


class _AppendState:
    """What :func:`update_xdmf` needs to append a time step to a series it
    wrote: never a per-file record, so a run's memory does not grow with its
    outputs. It trusts the XDMF file only while the file is as it left it
    (size and modification time) and the run's files extend the ones it
    wrote (the same count before them and the same last name)."""

    def __init__(self, xdmf_path: str, wanted: set[str] | None, paths: list[str],
                 index_size: int, index_ref: str) -> None:
        self.xdmf_path = xdmf_path
        self.wanted = wanted
        self.count = len(paths)
        self.last = os.path.abspath(paths[-1]) if paths else None
        self.last_stamp = _stamp(paths[-1]) if paths else None
        self.index_size = index_size
        self.index_ref = index_ref
        self.file_stamp = _stamp(xdmf_path)

    def new_files(self, paths: list[str], wanted: set[str] | None) -> list[str] | None:
        """The files to append, or None when the series must be rewritten."""
        if wanted != self.wanted or len(paths) < self.count or \
                _stamp(self.xdmf_path) != self.file_stamp:
            return None
        if self.count:
            last = paths[self.count - 1]
            if os.path.abspath(last) != self.last or _stamp(last) != self.last_stamp:
                return None
        return paths[self.count:]

    def append(self, paths: list[str], buffer_bytes: int | None) -> bool:
        """Append ``paths``' time steps in place of the closing tags; False
        (nothing written) when one needs a longer index list than the series
        refers to."""
        layouts: dict = {}
        summaries = [_summary(p, layouts) for p in paths]
        if _largest(paths, summaries, self.wanted) > self.index_size:
            return False
        xdmf_dir = os.path.dirname(os.path.abspath(self.xdmf_path))
        text = "".join(_step_text(p, s, self.wanted, xdmf_dir, self.index_ref,
                                  self.index_size) for p, s in zip(paths, summaries))
        tail = _TAIL.encode("utf-8")
        with open(self.xdmf_path, "r+b") as fh:
            end = fh.seek(0, os.SEEK_END)
            fh.seek(max(end - len(tail), 0))
            if fh.read() != tail:
                return False
            fh.seek(end - len(tail))
            fh.write(text.encode("utf-8") + tail)
            fh.truncate()
        self.count += len(paths)
        self.last = os.path.abspath(paths[-1])
        self.last_stamp = _stamp(paths[-1])
        self.file_stamp = _stamp(self.xdmf_path)
        return True


def _stamp(path: str) -> tuple[int, int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_mtime_ns, st.st_size)


def update_xdmf(dirname: str | os.PathLike, fname: str, arrays: Sequence[str] | None = None,
                cache: dict | None = None, buffer_bytes: int | None = None) -> str:
    """Bring ``<dirname>/<fname>.xdmf`` up to date with the run's output files.

    The solver calls this after each output, with the same ``cache`` dict
    every time: then only the new file is read, and its time step is
    appended in place of the file's closing tags (the cost and the memory of
    one call do not grow with the number of outputs). Without a cache, or
    when the series is not as the cache left it (a file rewritten, removed
    or inserted, the XDMF file changed by someone else, a larger array than
    the index list covers), the whole file is rewritten atomically.

    An append is not atomic: a process killed in the middle of one can leave
    the XDMF file cut short. The next run in the directory (and ``psph
    dump-xdmf``) rewrites it whole.
    """
    files = [os.fspath(f) for f in get_files(dirname, fname)]
    xdmf_path = os.path.join(os.fspath(dirname), f"{fname}.xdmf")
    wanted = None if arrays is None else set(arrays)
    state = cache.get(_STATE) if cache is not None else None
    if isinstance(state, _AppendState) and state.xdmf_path == xdmf_path:
        new = state.new_files(files, wanted)
        if new is not None and (not new or state.append(new, buffer_bytes)):
            return xdmf_path
    return write_xdmf(files, xdmf_path, arrays=arrays, cache=cache,
                      buffer_bytes=buffer_bytes)
