"""Moving local particles to the rank that owns their position.

For each particle array, the local particles whose owner (by the
decomposition) is another rank are packed with all their properties, sent
with one all-to-all, stored on the owner and removed here. Global ids
travel with the particles, so every particle exists exactly once afterwards.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np

from psph.base.particle_array import ParticleArray

from .communicator import Communicator
from .decomposition import Decomposition
from .packing import as_bytes, from_bytes, pack, record_dtype
from .storage import move_particles, set_count, truncate, write_particles

AXES = ("x", "y", "z")


def require_coordinates(pa: ParticleArray, dim: int) -> None:
    """Raise a clear error if ``pa`` lacks one of the coordinates ``x, y, z`` used."""
    missing = [ax for ax in AXES[:dim] if ax not in pa.properties]
    if missing:
        raise KeyError(f"ParticleArray {pa.name!r} has no coordinate propert"
                       f"{'y' if len(missing) == 1 else 'ies'} {', '.join(missing)} "
                       f"needed in {dim}D")


def positions(pa: ParticleArray, dim: int, real: bool = True) -> np.ndarray:
    """``(n, dim)`` coordinates of the (real) particles of ``pa``."""
    require_coordinates(pa, dim)
    n = pa.num_real_particles if real else pa.get_number_of_particles()
    return np.stack([pa.properties[ax][:n] for ax in AXES[:dim]], axis=1)


def drop_non_local(pa: ParticleArray) -> int:
    """Remove the remote and ghost particles (the suffix after the locals)."""
    n, nreal = pa.get_number_of_particles(), pa.num_real_particles
    truncate(pa, nreal)
    return n - nreal


def leaving(pa: ParticleArray, decomposition: Decomposition, rank: int
            ) -> tuple[np.ndarray, np.ndarray]:
    """Local particles that ``rank`` does not own, and their owners.

    Particles inside the rank's own (open) box stay: the box is exactly the
    set of points the cut tree gives the rank, so only the others need the
    tree.
    """
    dim = decomposition.dim
    n = pa.num_real_particles
    olo, ohi = decomposition.open_lo[rank], decomposition.open_hi[rank]
    inside = np.ones(n, dtype=bool)
    for d, ax in enumerate(AXES[:dim]):
        c = pa.properties[ax][:n]
        inside &= (c >= olo[d]) & (c < ohi[d])
    cand = np.flatnonzero(~inside)
    pos = np.stack([pa.properties[ax][cand] for ax in AXES[:dim]], axis=1)
    owner = decomposition.owner_of(pos)
    away = owner != rank
    return cand[away], owner[away]


#: The most bytes of particle records one rank sends, and the most it
#: receives, in one round of a migration: a rebalance that moves a large
#: share of the particles moves them in rounds, so no rank ever holds more
#: than its particles plus two such pieces (the records of a whole share,
#: packed and received at once, had made a 3-rank run's receiving rank peak
#: 55 MB above the others at 1.2 x 10^6 particles).
MIGRATION_PIECE_BYTES = 8 * 2 ** 20


def migrate_array(comm: Communicator, pa: ParticleArray, decomposition: Decomposition,
                  piece_bytes: int = MIGRATION_PIECE_BYTES) -> tuple[int, int]:
    """Send the local particles of ``pa`` that another rank owns to that rank.

    Collective. Remote and ghost particles are dropped first. The records
    travel in rounds of at most ``piece_bytes`` sent and received per rank
    (at least one particle per pair of ranks). The particles that arrive
    take the slots of those already sent, then the new end of the array,
    and only the particles that stay beyond the new count move down at the
    end, so only the particles that move are copied. Returns the numbers
    of particles sent and received by this rank.
    """
    if decomposition.nparts != comm.size:
        raise ValueError(f"migrate: the decomposition has {decomposition.nparts} parts "
                         f"for {comm.size} ranks")
    require_coordinates(pa, decomposition.dim)
    drop_non_local(pa)
    me, size = comm.rank, comm.size
    n = pa.num_real_particles
    if size == 1:
        pa.properties["pid"][:n] = me
        return 0, 0
    out, owner = leaving(pa, decomposition, me)
    order = np.argsort(owner, kind="stable")
    out = out[order]
    counts = np.bincount(owner, minlength=size).astype(np.int64)
    recv_counts, _ = comm.alltoallv_flat(counts, np.ones(size, dtype=np.int64))
    recv_counts = recv_counts.astype(np.int64)
    dtype = record_dtype(pa, pa.properties)
    per_pair = max(1, int(piece_bytes) // (dtype.itemsize * (size - 1)))
    most = int(max(counts.max(), recv_counts.max()))
    rounds = int(comm.allreduce(-(-most // per_pair), "max"))
    n_in, n_out = int(recv_counts.sum()), int(out.size)
    n_new = n - n_out + n_in
    extent = max(n, n_new)
    if n_new > n:
        set_count(pa, n_new, keep=n)
    free = np.arange(n, n_new)  # slots the arrivals may take, in turn
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    for r in range(rounds):
        lo = r * per_pair
        send = np.clip(counts - lo, 0, per_pair)
        sent = out[np.concatenate([np.arange(a, a + k) for a, k in zip(first + lo, send)])]
        rec = pack(pa, sent, dtype)
        expect = np.clip(recv_counts - lo, 0, per_pair)
        recv, _ = comm.alltoallv_flat(as_bytes(rec), send * dtype.itemsize,
                                      expect * dtype.itemsize)
        del rec
        incoming = from_bytes(recv, dtype)
        free = np.concatenate([free, sent])
        short = len(incoming) - free.size
        if short > 0:  # arrivals ahead of departures: room past the end, for now
            set_count(pa, extent + short, keep=extent)
            free = np.concatenate([free, np.arange(extent, extent + short)])
            extent += short
        write_particles(pa, free[:len(incoming)], incoming)
        free = free[len(incoming):]
        del recv, incoming
    # What stays beyond the new end fills the slots still free below it.
    high = np.arange(n_new, extent)
    stay = high[~np.isin(high, free, assume_unique=True)]
    move_particles(pa, stay, free[free < n_new][:stay.size])
    set_count(pa, n_new, keep=n_new)
    pa.properties["pid"][:n_new] = me
    pa.align_particles()
    return n_out, n_in


def migrate(comm: Communicator, arrays: Iterable[ParticleArray],
            decomposition: Decomposition, piece_bytes: int = MIGRATION_PIECE_BYTES
            ) -> dict[str, tuple[int, int]]:
    """:func:`migrate_array` for each array; returns name -> (sent, received)."""
    return {pa.name: migrate_array(comm, pa, decomposition, piece_bytes)
            for pa in arrays}
