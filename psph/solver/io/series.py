"""The output files of a run: their names, listing them in order, iterating."""

from __future__ import annotations

import fnmatch
import numbers
import os
import shutil
from typing import Iterable, Iterator, Sequence

from .layout import OUTPUT_EXTENSIONS, numbered_outputs
from .reader import load


def output_filename(dirname: str | os.PathLike, fname: str, iteration: int) -> str:
    """The name of the output file of iteration ``iteration``: ``<fname>_<iteration>.hdf5``."""
    if not isinstance(iteration, numbers.Integral) or iteration < 0:
        raise ValueError(f"output_filename: iteration must be a non-negative integer, "
                         f"got {iteration!r}")
    return os.path.join(os.fspath(dirname), f"{fname}_{int(iteration)}.hdf5")


def _guess_fname(path: str, prefixes: set[str]) -> str | None:
    infos = sorted(n[:-5] for n in os.listdir(path) if n.endswith(".info"))
    for stem in infos:
        if stem in prefixes:
            return stem
    base = os.path.basename(path)
    if base.endswith("_output") and base[:-7] in prefixes:
        return base[:-7]
    if len(prefixes) == 1:
        return next(iter(prefixes))
    if not prefixes:
        return None
    raise ValueError(f"get_files: {path!r} holds the output of several runs "
                     f"({sorted(prefixes)}); pass fname to choose one")


def get_files(dirname: str | os.PathLike | None = None, fname: str | None = None,
              endswith: str | Sequence[str] = OUTPUT_EXTENSIONS) -> list[str]:
    """The output files ``<fname>_<number>.<ext>`` of a run, in numeric order.

    Parameters
    ----------
    dirname
        The output directory (None gives an empty list, as in PySPH).
    fname
        The run's file name prefix. If None: the stem of a ``*.info`` file in
        the directory, else the directory name without ``_output``, else the
        only prefix present.
    endswith
        Accepted extension(s), with or without the dot.

    Returns
    -------
    list of str
        Absolute paths sorted by the number after the last underscore (the
        iteration), so ``run_10`` comes after ``run_9``.
    """
    if dirname is None:
        return []
    path = os.path.abspath(os.fspath(dirname))
    if not os.path.isdir(path):
        raise FileNotFoundError(f"get_files: output directory {path!r} does not exist")
    found = numbered_outputs(path, (endswith,) if isinstance(endswith, str) else tuple(endswith))
    if fname is None:
        fname = _guess_fname(path, {prefix for prefix, _, _ in found})
    chosen = sorted((number, name) for prefix, number, name in found if prefix == fname)
    return [os.path.join(path, name) for _, name in chosen]


def set_aside_outputs(dirname: str | os.PathLike, fname: str, after: int | None = None,
                      companions: Sequence[str] = (), remove: bool = False,
                      products: Sequence[str] = (), keep: Sequence[str] = ()
                      ) -> tuple[str | None, list[str]]:
    """Move the output files of an earlier run out of the way of a new one.

    The files ``<fname>_<iteration>.<ext>`` in ``dirname`` with an iteration
    above ``after`` (all of them when ``after`` is None) go, unchanged, into
    a new folder ``<dirname>/<fname>_superseded_<n>`` (the first free ``n``),
    so that the new run neither replaces them nor leaves them in its series
    (its XDMF file, :func:`get_files`, a restart "from the last file").

    ``companions`` are the names of the run's other files in ``dirname``
    (its probe series, ``.info`` file, XDMF file and the XDMF's index):
    with ``after`` None they are moved too, unchanged; with ``after`` (the
    new run continues the earlier one from iteration ``after``, and rewrites
    them) they are copied, unchanged, and the folder gets an XDMF file of
    its own output files. ``products`` are names or glob patterns of the
    files the scene writes under fixed names (its figures, tables,
    histories: they describe the earlier run as a whole, and the new run
    writes its own): the files of ``dirname`` that match are always moved,
    but for the numbered files of other runs and the names in ``keep``
    (the other runs' files, which a pattern of this run's may match).
    ``remove`` deletes the numbered files instead (and the products, and
    with ``after`` None the companions): PySPH's overwriting, for
    ``--overwrite``. Nothing is done when no numbered file qualifies.

    Returns the folder (None when nothing was moved) and the names of the
    numbered files moved or deleted.
    """
    path = os.fspath(dirname)
    if not os.path.isdir(path):
        return None, []
    later = [os.path.join(path, name) for prefix, number, name in sorted(
        numbered_outputs(path), key=lambda entry: entry[1])
        if prefix == fname and (after is None or number > after)]
    if not later:
        return None, []
    others = [os.path.join(path, name) for name in companions
              if os.path.isfile(os.path.join(path, name))]
    made = _matching_files(path, products, exclude=set(later) | set(others), run=fname,
                           keep=keep)
    if remove:
        for file in later + made + (others if after is None else []):
            os.remove(file)
        return None, [os.path.basename(f) for f in later]
    n = 1
    while os.path.lexists(os.path.join(path, f"{fname}_superseded_{n}")):
        n += 1
    folder = os.path.join(path, f"{fname}_superseded_{n}")
    os.makedirs(folder)
    for file in later + made:
        os.replace(file, os.path.join(folder, os.path.basename(file)))
    for file in others:
        target = os.path.join(folder, os.path.basename(file))
        if after is None:
            os.replace(file, target)
        elif not file.endswith((".xdmf", ".index.hdf")):
            shutil.copy2(file, target)
    if after is not None:
        from .xdmf import update_xdmf  # (xdmf imports this module)
        update_xdmf(folder, fname)
    return folder, [os.path.basename(f) for f in later]


def _matching_files(path: str, patterns: Sequence[str], exclude: set[str],
                    run: str | None = None, keep: Sequence[str] = ()) -> list[str]:
    """The files (not folders) directly in ``path`` whose names match one of
    ``patterns`` (:mod:`fnmatch`), without those in ``exclude``, the names
    in ``keep`` and, with ``run``, the numbered output files of other runs."""
    if not patterns:
        return []
    others = set(keep)
    if run is not None:
        others |= {name for prefix, _, name in numbered_outputs(path) if prefix != run}
    found = []
    for name in sorted(os.listdir(path)):
        file = os.path.join(path, name)
        if file not in exclude and name not in others and os.path.isfile(file) and \
                any(fnmatch.fnmatchcase(name, pattern) for pattern in patterns):
            found.append(file)
    return found


def run_names(dirname: str | os.PathLike) -> set[str]:
    """The names (``fname``) of the runs with files in ``dirname``: the
    prefixes of its numbered output files and the stems of its ``.info``
    files."""
    path = os.fspath(dirname)
    return ({prefix for prefix, _, _ in numbered_outputs(path)}
            | {n[:-5] for n in os.listdir(path) if n.endswith(".info") and len(n) > 5})


def iter_output(files: str | os.PathLike | Iterable[str | os.PathLike],
                *arrays: str, properties: Sequence[str] | None = None
                ) -> Iterator[tuple]:
    """Load files one at a time.

    Yields ``(solver_data, arrays_dict)`` when no array names are given, else
    ``(solver_data, array1, array2, ...)`` for the named arrays (as PySPH).
    ``properties`` limits what is read, as in :func:`load`.
    """
    if isinstance(files, (str, os.PathLike)):
        files = [files]
    for filename in files:
        data = load(filename, properties=properties)
        if not arrays:
            yield data["solver_data"], data["arrays"]
            continue
        missing = [a for a in arrays if a not in data["arrays"]]
        if missing:
            raise KeyError(f"iter_output: {os.fspath(filename)!r} has no particle array "
                           f"{', '.join(map(repr, missing))} (it has "
                           f"{sorted(data['arrays'])})")
        yield (data["solver_data"], *(data["arrays"][a] for a in arrays))

