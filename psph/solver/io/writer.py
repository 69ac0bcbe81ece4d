"""Writing one output file: the one path by which particles leave the ranks.

Every rank of a run calls :func:`dump` with its own particles. No rank
gathers the others' particles. Instead:

1. the ranks agree that the call is valid and exchange their particle counts
   per array (a few integers each); every rank computes, in unbounded
   integers, the total of each array and the first row of its own
   particles (the sum of the counts of the ranks below it);
2. rank 0 creates the file under a temporary name with every dataset at its
   full size, the attributes and the constants, and writes its own rows;
3. the ranks then write their rows in turn (rank order), each opening the
   file, writing its hyperslab of every dataset and closing it, then passing
   a token to the next rank (the token carries the first error, if any, so
   that a failure ends the call on every rank instead of stalling it);
   compressed, a rank hands the values of its last, shared chunk of each
   dataset to the next rank after the token instead of writing them
   (:class:`ChunkHandoff`), so every compressed chunk is written once;
4. rank 0 flushes the file to disk and renames it to its real name.

Rows move from memory to the file in pieces of at most ``buffer_bytes``
(views of the arrays, no copies, when the real particles are the prefix, as
they normally are). A file holds each rank's particles in rank order; the
``gid`` property says which particle a row is, and :func:`~psph.solver.io.load`
returns the particles sorted by ``gid``, so a file written on any number of
ranks loads exactly as the serial one.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import h5py
import numpy as np

from psph import __version__
from psph.base.particle_array import ParticleArray

from . import atomic
from .array_data import ArrayData, array_data
from .layout import (
    CHUNK_BYTES,
    FORMAT_NAME,
    FORMAT_VERSION,
    OutputWriteError,
    _check_array_name,
    _from_attribute,
    _parameters_json,
    _solver_attributes,
    _with_extension,
)
from .ranks import agree, as_communicator
from .slabs import buffer_stats, check_buffer_bytes, chunk_rows, offsets, value_range

# Tags of the token messages between the writing ranks, and of the rows
# of shared compressed chunks that follow a token.
_TOKEN_TAG = 7301
_CARRY_TAG = 7302


def _collect(particles: Any, detailed_output: bool, only_real: bool,
             where: str) -> list[ArrayData]:
    if isinstance(particles, (ParticleArray, ArrayData)):
        particles = [particles]
    items = list(particles.values()) if isinstance(particles, Mapping) else list(particles)
    out = []
    for item in items:
        if not isinstance(item, (ParticleArray, ArrayData)):
            raise TypeError(f"{where}: particles must be ParticleArray or ArrayData "
                            f"objects, got {type(item).__name__}")
        try:
            _check_array_name(item.name)
            data = item if isinstance(item, ArrayData) else \
                array_data(item, detailed_output, only_real)
            data.validate()
        except (TypeError, ValueError) as exc:
            raise type(exc)(f"{where}: {exc}") from None
        out.append(data)
    names = [d.name for d in out]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ValueError(f"{where}: several particle arrays are named {dupes}")
    return out


@dataclass
class ArrayPlan:
    """Where one particle array goes in a file: its total count and the first
    row of this rank's particles (unbounded integers)."""

    name: str
    total: int
    first: int


def _layout(data: ArrayData) -> tuple:
    return (data.name, tuple((p, data.stride[p], data.types[p]) for p in data.properties))


def _plan(arrays: list[ArrayData], comm: Any, where: str) -> list[ArrayPlan]:
    """Agree on the arrays' layouts and compute totals and offsets (collective)."""
    mine = ([_layout(d) for d in arrays], [int(d.num_particles) for d in arrays])
    everyone = comm.allgather(mine)
    ref = everyone[0][0]
    for rank, (layout, _) in enumerate(everyone):
        if layout != ref:
            names, ref_names = [entry[0] for entry in layout], [entry[0] for entry in ref]
            if names != ref_names:
                detail = f"rank 0 has arrays {ref_names}, rank {rank} has {names}"
            else:
                bad = next(a for a, b in zip(layout, ref) if a != b)
                detail = (f"particle array {bad[0]!r} has different properties on rank 0 "
                          f"and rank {rank}")
            raise ValueError(f"{where}: the ranks do not write the same particle arrays "
                             f"({detail})")
    plans = []
    for k, data in enumerate(arrays):
        firsts, total = offsets([counts[k] for _, counts in everyone])
        plans.append(ArrayPlan(data.name, total, firsts[comm.rank]))
    return plans


def _storage(size: int, itemsize: int, compress: bool, checksum: bool) -> dict[str, Any]:
    """How HDF5 stores a particle dataset of ``size`` values: in chunks of at
    most :data:`CHUNK_BYTES` with the Fletcher32 checksum (``checksum``)
    and gzip (``compress``); contiguous when neither, or when empty."""
    if not size or not (compress or checksum):
        return {}
    # Chunks of equal length: the last one, stored whole, wastes little room.
    pieces = -(-size // max(1, CHUNK_BYTES // itemsize))
    extra: dict[str, Any] = {"chunks": (-(-size // pieces),)}
    if checksum:
        extra["fletcher32"] = True
    if compress:
        extra.update(compression="gzip", compression_opts=4, shuffle=True)
    return extra


def _write_header(f: h5py.File, arrays: list[ArrayData], plans: list[ArrayPlan],
                  solver: dict[str, Any], params: str, detailed_output: bool,
                  only_real: bool, compress: bool, checksum: bool = True) -> None:
    """Attributes, groups, constants and empty datasets of their full sizes."""
    f.attrs["format"] = FORMAT_NAME
    f.attrs["format_version"] = np.int64(FORMAT_VERSION)
    f.attrs["psph_version"] = __version__
    f.attrs["detailed_output"] = np.bool_(detailed_output)
    f.attrs["only_real"] = np.bool_(only_real)
    f.attrs["parameters"] = params
    sgroup = f.create_group("solver_data", track_order=True)
    for key, value in solver.items():
        sgroup.attrs[key] = value
    pgroup = f.create_group("particles", track_order=True)
    for data, plan in zip(arrays, plans):
        group = pgroup.create_group(data.name, track_order=True)
        group.attrs["name"] = data.name
        group.attrs["num_particles"] = np.int64(plan.total)
        group.attrs["output_property_arrays"] = np.array(
            data.output_property_arrays, dtype=h5py.string_dtype())
        agroup = group.create_group("arrays", track_order=True)
        for pname, arr in data.properties.items():
            size = plan.total * data.stride[pname]
            dset = agroup.create_dataset(pname, shape=(size,), dtype=arr.dtype,
                                         **_storage(size, arr.itemsize, compress, checksum))
            dset.attrs["stride"] = np.int64(data.stride[pname])
            dset.attrs["type"] = data.types[pname]
            if pname in data.defaults:
                dset.attrs["default"] = data.defaults[pname]
        cgroup = group.create_group("constants", track_order=True)
        for cname, value in data.constants.items():
            cgroup.create_dataset(cname, data=np.atleast_1d(np.asarray(value)))


class ChunkHandoff:
    """Under MPI with compression: the values of a rank's last chunk of each
    dataset that the next rank's rows complete go to that rank (after the
    token) instead of into the file, so that every compressed chunk is
    written once, whole. (Written by both, the chunk was compressed twice,
    the second time larger, and HDF5 stored it again elsewhere: the first
    copy's space stayed in the file, dead.) Each carry is under one chunk
    (:data:`~psph.solver.io.layout.CHUNK_BYTES`)."""

    def __init__(self, comm: Any, datasets: int) -> None:
        self.comm, self.datasets = comm, datasets
        self.outgoing: list[tuple[int, np.ndarray]] = []
        self.received = 0

    def take(self, chunk: int | None, start: int, stop: int, values: np.ndarray
             ) -> tuple[int, np.ndarray, np.ndarray]:
        """This rank's values ``[start, stop)`` of a dataset in chunks of
        ``chunk`` values (None: not chunked), with what the ranks below
        left of their last chunk in front. Returns ``(at, head, rest)``: to
        write now, ``head`` at ``at`` (what was carried with this rank's
        values up to the end of that chunk: at most one chunk, a copy) and
        ``rest`` (a view of ``values``) right after it; the part of the
        dataset's last chunk that the next ranks complete is kept for
        :meth:`send`. (No copy of the rank's rows: memory stays bounded.)"""
        rank, size = self.comm.rank, self.comm.size
        at, carry = start, values[:0]
        if rank > 0:
            at, carry = self.comm.recv(rank - 1, _CARRY_TAG)
            self.received += 1
        if not carry.size:
            at = start
        last = rank == size - 1
        end = stop if last or chunk is None else max(at, stop // chunk * chunk)
        nothing = values[:0]
        if end == at:
            # no chunk completed here (all within the one the next ranks
            # complete): everything goes on, under one chunk
            if not last:
                self.outgoing.append((at, np.concatenate([carry, values])))
            return at, nothing, nothing
        # (from here end >= start: the carry is under one chunk from a
        # chunk's start, so a chunk's end beyond it is beyond start)
        k = 0
        if carry.size:
            k = min(end, at + chunk) - start if chunk is not None else end - start
        head = np.concatenate([carry, values[:k]]) if carry.size else nothing
        if not last:
            self.outgoing.append((end, values[end - start:]))
        return at, head, values[k:end - start]

    def drain(self) -> None:
        """After a failure: receive the carries still on their way, so that
        the rank below does not wait for ever and no stale carry is left
        for the next file."""
        while self.comm.rank > 0 and self.received < self.datasets:
            self.comm.recv(self.comm.rank - 1, _CARRY_TAG)
            self.received += 1

    def send(self) -> None:
        """The kept carries, to the next rank (after the token)."""
        for item in self.outgoing:
            self.comm.send(item, self.comm.rank + 1, _CARRY_TAG)
        self.outgoing = []


def _write_rows(f: h5py.File, arrays: list[ArrayData], plans: list[ArrayPlan],
                buffer_bytes: int, handoff: ChunkHandoff | None = None) -> None:
    """This rank's rows of every dataset, in pieces of at most ``buffer_bytes``
    (with ``handoff``, by values: the rows of shared chunks move on)."""
    for data, plan in zip(arrays, plans):
        agroup = f["particles"][data.name]["arrays"]
        for pname, arr in data.properties.items():
            stride, dset = data.stride[pname], agroup[pname]
            start, stop = value_range(plan.first, data.num_particles, stride)
            if handoff is None:
                for lo, hi in chunk_rows(data.num_particles, stride * arr.itemsize,
                                         buffer_bytes):
                    piece = arr[lo * stride:hi * stride]
                    buffer_stats.record(piece.nbytes)
                    dset[start + lo * stride:start + hi * stride] = piece
                continue
            chunk = dset.chunks[0] if dset.chunks else None
            at, head, rest = handoff.take(chunk, start, stop, arr[:stop - start])
            if head.size:
                buffer_stats.record(head.nbytes)
                dset[at:at + head.size] = head
                at += head.size
            for lo, hi in chunk_rows(rest.size, arr.itemsize, buffer_bytes):
                buffer_stats.record((hi - lo) * arr.itemsize)
                dset[at + lo:at + hi] = rest[lo:hi]


def _write_hdf5(tmp: str, arrays: list[ArrayData], plans: list[ArrayPlan],
                solver: dict[str, Any], params: str, detailed_output: bool,
                only_real: bool, compress: bool, buffer_bytes: int,
                checksum: bool = True, handoff: ChunkHandoff | None = None) -> None:
    """Rank 0's part: create the file and write its own rows."""
    with h5py.File(tmp, "w", track_order=True) as f:
        _write_header(f, arrays, plans, solver, params, detailed_output, only_real,
                      compress, checksum)
        _write_rows(f, arrays, plans, buffer_bytes, handoff)


def _append_hdf5(tmp: str, arrays: list[ArrayData], plans: list[ArrayPlan],
                 buffer_bytes: int, handoff: ChunkHandoff | None = None) -> None:
    """The other ranks' part: write their rows into the file rank 0 created."""
    with h5py.File(tmp, "r+") as f:
        _write_rows(f, arrays, plans, buffer_bytes, handoff)


def _describe(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


def _file_size(arrays: list[ArrayData], plans: list[ArrayPlan]) -> int:
    """An upper bound of the file's size: the data, plus room for HDF5's
    metadata (generous: what a full disk must not interrupt)."""
    size = 2**20
    for data, plan in zip(arrays, plans):
        for pname, arr in data.properties.items():
            nbytes = plan.total * data.stride[pname] * arr.itemsize
            # (and the chunk index: some tens of bytes a chunk)
            size += nbytes + 16384 + 64 * (nbytes // CHUNK_BYTES + 1)
        for value in data.constants.values():
            size += np.asarray(value).nbytes + 16384
    return size


def _write_in_turn(path: str, comm: Any, nbytes: int, first: Callable[[str], None],
                   append: Callable[[str], None],
                   handoff: ChunkHandoff | None = None) -> None:
    """Rank 0 reserves ``nbytes`` bytes and runs ``first(tmp)``, then every
    other rank ``append(tmp)`` in rank order; rank 0 renames the file once
    all succeeded. Collective. A rank that wrote its part sends the
    ``handoff``'s carries to the next after the token."""
    rank, size = comm.rank, comm.size
    failure: str | None = None
    cause: BaseException | None = None
    tmp = ""
    try:
        if rank == 0:
            tmp = atomic.begin(path, "psph output file")
            atomic.hold(tmp)
            try:
                atomic.reserve_space(tmp, nbytes)
                first(tmp)
            except Exception as exc:
                failure, cause = f"rank 0: {_describe(exc)}", exc
        else:
            failure, tmp = comm.recv(rank - 1, _TOKEN_TAG)
            # (held here too: this rank, interrupted, ends the job with MPI
            # Abort, which kills rank 0 before it can remove the file)
            atomic.hold(tmp)
            if failure is None:
                try:
                    append(tmp)
                except Exception as exc:
                    failure, cause = f"rank {rank}: {_describe(exc)}", exc
                finally:
                    if handoff is not None and failure is not None:
                        handoff.drain()
        if size > 1:
            # The token goes 0 -> 1 -> ... -> size-1 -> 0.
            comm.send((failure, tmp), (rank + 1) % size, _TOKEN_TAG)
            if handoff is not None and failure is None and rank < size - 1:
                handoff.send()
            if rank == 0:
                failure, _ = comm.recv(size - 1, _TOKEN_TAG)
        if rank == 0:
            if failure is None:
                try:
                    atomic.commit(tmp, path)
                except Exception as exc:
                    failure, cause = f"rank 0: {_describe(exc)}", exc
            if failure is not None:
                atomic.discard(tmp)
    except BaseException:
        # Ctrl-C or SIGTERM (an exception here) while the file is being
        # written: the file is incomplete; rank 0 created it, and removes it
        # (waiting for the others' parts, too).
        if rank == 0 and tmp:
            atomic.discard(tmp)
        raise
    finally:
        if rank == 0 and tmp:
            atomic.release(tmp)
    failure = comm.bcast(failure, 0) if size > 1 else failure
    if rank > 0:
        atomic.release(tmp)  # (renamed or removed by rank 0 by now)
    if failure is not None:
        if size == 1:
            failure = failure.split(": ", 1)[1]
        raise OutputWriteError(f"could not write psph output file {path!r}: "
                               f"{failure}") from cause


def dump(filename: str | os.PathLike, particles: Any, solver_data: Mapping[str, Any] | None,
         detailed_output: bool = False, only_real: bool = True, mpi_comm: Any = None,
         compress: bool = False, *, parameters: Mapping[str, Any] | None = None,
         for_restart: bool = False, buffer_bytes: int | None = None,
         checksum: bool = True) -> str:
    """Write particle arrays, solver state and parameters to one HDF5 file.

    Collective over ``mpi_comm``: every rank passes its own particles, and
    the file holds them all (see the module's description). No rank holds
    more than its own particles and pieces of ``buffer_bytes``.

    Parameters
    ----------
    filename
        The file to write; ``.hdf5`` is appended unless it ends in ``.hdf5``
        or ``.h5``. An existing file is replaced only once the new one is
        complete.
    particles
        A sequence (or dict) of :class:`ParticleArray`, or of
        :class:`ArrayData` already selected by the caller (for those,
        ``detailed_output`` and ``only_real`` are only recorded). Every rank
        passes the same arrays (by name, properties, strides and types).
    solver_data
        ``t``, ``dt`` (floats), ``iteration``, ``count`` (the output count;
        ints), each 0 when missing, and any other numbers, strings or small
        numeric arrays (rank 0's are written).
    detailed_output
        True writes every property; False only each array's
        ``output_property_arrays``.
    only_real
        True writes only the local particles (tag 0).
    mpi_comm
        None for one process; else a psph communicator
        (:mod:`psph.parallel.communicator`) or an mpi4py one, and every rank
        of it must call ``dump``.
    compress
        gzip-compress the particle data.
    parameters
        The run's parameters (e.g. command-line options), JSON-serialisable.
    for_restart
        Write everything a restart needs: the same as ``detailed_output=True``
        (requires ``only_real=True``). Use this for restart files.
    buffer_bytes
        The largest piece of particle data moved to the file at once
        (default :data:`~psph.solver.io.slabs.DEFAULT_BUFFER_BYTES`).
    checksum
        Store each particle dataset with HDF5's Fletcher32 checksum (in
        chunks of at most :data:`~psph.solver.io.layout.CHUNK_BYTES`), so
        that reading damaged data is an error naming the file and the
        dataset instead of a wrong value. On by default; False writes the
        contiguous layout of files before the checksum.

    Returns
    -------
    str
        The name of the file written.

    Raises
    ------
    OutputWriteError
        Writing failed on some rank (the message names it); nothing was left
        under the file's name and an older file of that name is untouched.
    """
    path = _with_extension(os.fspath(filename))
    comm = as_communicator(mpi_comm)
    limit = check_buffer_bytes(buffer_bytes, f"dump({path!r}): buffer_bytes")
    if for_restart:
        if not only_real:
            raise ValueError(f"dump({path!r}): a restart file holds only real particles; "
                             "for_restart=True needs only_real=True")
        detailed_output = True
    where = f"output file {path!r}"

    def prepare() -> tuple:
        arrays = _collect(particles, detailed_output, only_real, where)
        return arrays, _solver_attributes(solver_data, where), \
            _parameters_json(parameters, where)

    arrays, solver, params = agree(comm, prepare)
    plans = _plan(arrays, comm, where)
    if comm.rank == 0:
        directory_error = None
        try:
            atomic.begin(path, "psph output file")
        except FileNotFoundError as exc:
            directory_error = str(exc)
    else:
        directory_error = None
    directory_error = comm.bcast(directory_error, 0) if comm.size > 1 else directory_error
    if directory_error is not None:
        raise FileNotFoundError(directory_error)
    # (uncompressed chunks keep their size when a second rank completes
    # them, and their place: only compressed ones are handed on)
    handoff = ChunkHandoff(comm, sum(len(data.properties) for data in arrays)) \
        if compress and comm.size > 1 else None
    _write_in_turn(
        path, comm, _file_size(arrays, plans),
        lambda tmp: _write_hdf5(tmp, arrays, plans, solver, params, detailed_output,
                                only_real, compress, limit, checksum, handoff),
        lambda tmp: _append_hdf5(tmp, arrays, plans, limit, handoff), handoff)
    if comm.rank == 0:
        # (what the XDMF update would read back from the file: it is known)
        from .xdmf import note_written
        note_written(path, {
            "arrays": {data.name: {"num_particles": plan.total,
                                   "properties": {p: (data.stride[p], data.types[p])
                                                  for p in data.properties}}
                       for data, plan in zip(arrays, plans)},
            "solver_data": {"t": _from_attribute(solver.get("t", 0.0))}})
    return path
