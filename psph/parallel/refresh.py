"""Halo refreshes: the same copies re-sent every step, with a fixed layout.

While a halo pattern holds, every refresh sends the same particles' values
of the same properties to the same ranks. :class:`RefreshPlan` works out the
byte layout of that exchange once: for each destination rank, a block per
array and property, holding that property's values of the particles sent
there, as raw bytes (so any dtype and stride travel alike). A refresh is
then a compiled gather into a reusable buffer, one ``Alltoallv`` with
precomputed counts, and compiled block copies into the copies' slots
(:mod:`psph.parallel._pack`): one exchange for all arrays, no record types
and no count exchange.

The bookkeeping properties (``tag``, ``pid``, ``gid``) are never re-sent:
a pattern is only used while its gids match, and the tags and owners of
the copies do not change while it holds.

A plan may give every rank's block a header of a few bytes, sent to every
rank (even one that gets no copies): the halo skin's test rides on it, so
that a step's domain update is one exchange instead of an allreduce and an
exchange (:meth:`psph.parallel.halo.HaloExchange.refresh_with_flags`).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from psph.base.particle_array import BOOKKEEPING, ParticleArray

from ._pack import header_max, pack_fields, put_header, unpack_fields
from .migration import AXES


class RefreshPlan:
    """The layout of one repeated halo refresh.

    Parameters
    ----------
    items
        ``(array, pattern, props)`` per array, ``pattern`` its
        :class:`~psph.parallel.halo.HaloPattern`.
    nranks, dim
        Communicator size and the number of coordinates.
    header_bytes
        Bytes at the start of the block for every rank (0: no header, and
        nothing at all is sent to a rank that gets no copies).
    """

    def __init__(self, items: Sequence[tuple[ParticleArray, Any, Sequence[str]]],
                 nranks: int, dim: int, header_bytes: int = 0) -> None:
        self.nranks = nranks
        self.header_bytes = int(header_bytes)
        #: the arrays' ``version`` when the layout was worked out
        self.versions = tuple(pa.version for pa, _, _ in items)
        #: per array: (array, pattern, [(prop, width in bytes, shift axis or -1)])
        self.items: list[tuple[ParticleArray, Any, list[tuple[str, int, int]]]] = []
        for pa, pat, props in items:
            fields = []
            for name in sorted(set(props) - set(BOOKKEEPING)):
                width = pa.stride[name] * pa.properties[name].dtype.itemsize
                axis = AXES.index(name) if name in AXES[:dim] else -1
                if axis >= 0 and pat.send_shift is not None and \
                        pa.properties[name].dtype != np.float64:
                    raise TypeError(f"halo refresh: coordinate {name!r} of ParticleArray "
                                    f"{pa.name!r} must be float64 to take periodic shifts, "
                                    f"not {pa.properties[name].dtype}")
                fields.append((name, width, axis))
            self.items.append((pa, pat, fields))
        send_bytes = np.full(nranks, self.header_bytes, dtype=np.int64)
        recv_bytes = np.full(nranks, self.header_bytes, dtype=np.int64)
        for _, pat, fields in self.items:
            w = sum(f[1] for f in fields)
            send_bytes += np.asarray(pat.send_counts, dtype=np.int64) * w
            recv_bytes += np.asarray(pat.recv_counts, dtype=np.int64) * w
        send_displ = np.concatenate([[0], np.cumsum(send_bytes)[:-1]])
        recv_displ = np.concatenate([[0], np.cumsum(recv_bytes)[:-1]])
        self.send_layout = (send_bytes.tolist(), send_displ.tolist())
        self.recv_layout = (recv_bytes.tolist(), recv_displ.tolist())
        self.sendbuf = np.empty(int(send_bytes.sum()), dtype=np.uint8)
        self.recvbuf = np.empty(int(recv_bytes.sum()), dtype=np.uint8)
        # Block offsets: rank q's region holds, array by array and field by
        # field, that field's values of the particles exchanged with q. One
        # table row per block (see psph.parallel._pack).
        send_rows: list[list[list[int]]] = [[] for _ in self.items]
        recv_rows: list[list[list[int]]] = [[] for _ in self.items]
        self.send_displ = np.ascontiguousarray(send_displ, dtype=np.int64)
        self.recv_displ = np.ascontiguousarray(recv_displ, dtype=np.int64)
        send_pos = send_displ + self.header_bytes
        recv_pos = recv_displ + self.header_bytes
        for q in range(nranks):
            for a, (_, pat, fields) in enumerate(self.items):
                s_start = int(np.sum(pat.send_counts[:q]))
                r_start = int(np.sum(pat.recv_counts[:q]))
                sc, rc = int(pat.send_counts[q]), int(pat.recv_counts[q])
                for k, (_, width, axis) in enumerate(fields):
                    if sc:
                        send_rows[a].append([k, int(send_pos[q]), s_start, sc, width, axis])
                        send_pos[q] += sc * width
                    if rc:
                        recv_rows[a].append([k, int(recv_pos[q]), r_start, rc, width])
                        recv_pos[q] += rc * width
        self.send_tables = [np.array(rows, dtype=np.int64).reshape(-1, 6) for rows in send_rows]
        self.recv_tables = [np.array(rows, dtype=np.int64).reshape(-1, 5) for rows in recv_rows]
        self.send_idx = [np.ascontiguousarray(pat.send_idx, dtype=np.int64)
                         for _, pat, _ in self.items]
        self.send_shift = [None if pat.send_shift is None else
                           np.ascontiguousarray(pat.send_shift, dtype=np.float64)
                           for _, pat, _ in self.items]

    @property
    def n_sent(self) -> int:
        """Particles sent (summed over arrays)."""
        return sum(int(pat.send_idx.size) for _, pat, _ in self.items)

    def pack(self) -> np.ndarray:
        """The current values into the send buffer (returned)."""
        for a, (pa, _, fields) in enumerate(self.items):
            if self.send_tables[a].shape[0]:
                pack_fields([pa.properties[f[0]] for f in fields], self.send_tables[a],
                            self.send_idx[a], self.send_shift[a], self.sendbuf)
        return self.sendbuf

    def write_header(self, values: np.ndarray) -> None:
        """``values`` (``header_bytes`` of them) into every rank's block."""
        raw = np.ascontiguousarray(values).view(np.uint8).reshape(-1)
        if raw.size != self.header_bytes:
            raise ValueError(f"RefreshPlan: a header of {raw.size} bytes for a layout of "
                             f"{self.header_bytes}")
        put_header(self.sendbuf, self.send_displ, raw)

    def read_headers(self, dtype: Any = np.float64) -> np.ndarray:
        """The header every rank sent this one, one row per rank."""
        hb = self.header_bytes
        rows = [self.recvbuf[start:start + hb] for start in self.recv_displ.tolist()]
        return np.frombuffer(b"".join(r.tobytes() for r in rows), dtype=dtype).reshape(
            self.nranks, -1)

    def header_max(self) -> np.ndarray:
        """The largest of the float64 headers every rank sent this one, value by
        value (``read_headers().max(axis=0)``, in one compiled call)."""
        if self.header_bytes % 8:
            raise ValueError(f"RefreshPlan: a header of {self.header_bytes} bytes is no "
                             "whole number of float64")
        out = np.empty(self.header_bytes // 8)
        header_max(self.recvbuf, self.recv_displ, out)
        return out

    def unpack(self) -> None:
        """The received values into the copies' slots."""
        for a, (pa, pat, fields) in enumerate(self.items):
            if self.recv_tables[a].shape[0]:
                unpack_fields([pa.properties[f[0]] for f in fields], self.recv_tables[a],
                              self.recvbuf, pat.n_local)
