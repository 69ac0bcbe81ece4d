"""Halo exchange: copies of the particles near each rank's subdomain.

Rank p sends to rank q a copy of every local particle within the interaction
radius ``r`` of q's (open) box. In a periodic direction of period L it also
sends the images shifted by -L or +L that come within ``r`` of q's box, and q
may be p itself. Only particles within ``r`` of the sender's own box boundary
can qualify, so the work and the traffic scale with the subdomain surface.

The copies are appended after the receiver's local particles (locals stay
the prefix ``[0, num_real_particles)``), grouped by source rank:

* tag 1 (*remote*): an unshifted copy of another rank's particle;
* tag 2 (*ghost*): a periodic image (shifted), whichever rank owns the
  original, including images of the receiver's own particles.

``pid`` of a copy is its owner's rank, ``gid`` its original's. The sender
keeps the index list, tags and shifts (the :class:`HaloPattern`), so that
:meth:`HaloExchange.refresh` re-sends chosen properties' current values to
the same slots, shifting ``x, y, z`` again, without searching anew.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from psph.base.particle_array import BOOKKEEPING, Ghost, ParticleArray, Remote

from .communicator import Communicator
from .decomposition import Decomposition
from .migration import AXES, drop_non_local, require_coordinates
from .packing import as_bytes, from_bytes, pack, record_dtype
from .periodic import periodicity
from .refresh import RefreshPlan
from .storage import set_count, write_particles


@dataclass
class HaloPattern:
    """What one rank sends and receives for one array in a halo exchange.

    Attributes
    ----------
    send_idx
        Local indices sent, grouped by destination rank.
    send_counts, recv_counts
        Particles sent to / received from each rank.
    send_tag
        Tag each copy gets (1 remote, 2 ghost).
    send_shift
        ``(len(send_idx), dim)`` shift added to the coordinates, or None
        when nothing is periodic.
    send_gid, recv_gid
        Global ids sent and received, to detect a reordered array.
    n_local, n_total
        Particles before and after the copies were appended.
    version
        The array's ``version`` after the exchange.
    """

    send_idx: np.ndarray
    send_counts: np.ndarray
    recv_counts: np.ndarray
    send_tag: np.ndarray
    send_shift: np.ndarray | None
    send_gid: np.ndarray
    recv_gid: np.ndarray
    n_local: int
    n_total: int
    version: int

    @property
    def n_sent(self) -> int:
        return int(self.send_idx.size)


class HaloExchange:
    """Builds halos and refreshes them.

    Parameters
    ----------
    comm
        The communicator.
    dim
        1, 2 or 3.
    domain
        Object with ``xmin..zmax`` and ``periodic_in_x/y/z``, or None.
    halo_props
        Optional mapping array name -> property names the copies receive
        (coordinates, ``h`` and the bookkeeping properties are always sent;
        the others get their defaults). Arrays not named, or None, send all
        properties.
    """

    def __init__(self, comm: Communicator, dim: int, domain: Any = None,
                 halo_props: Mapping[str, Sequence[str]] | None = None) -> None:
        self.comm = comm
        self.dim = dim
        self.periodicity = periodicity(domain, dim)
        self.halo_props = dict(halo_props or {})
        self.patterns: dict[str, HaloPattern] = {}
        self.radius = 0.0
        #: refresh layouts of the current patterns, by arrays and properties
        self._plans: dict[tuple, RefreshPlan] = {}
        #: the plans of the refreshes since the last exchange, by the state of
        #: their arrays (see :meth:`_current_plan`)
        self._recent: dict[tuple, RefreshPlan] = {}

    # -- building -------------------------------------------------------------
    def props_for(self, pa: ParticleArray) -> list[str]:
        """The properties the copies of ``pa`` receive (sorted)."""
        wanted = self.halo_props.get(pa.name)
        if wanted is None:
            return sorted(pa.properties)
        unknown = [p for p in wanted if p not in pa.properties]
        if unknown:
            raise KeyError(f"halo_props for ParticleArray {pa.name!r} names propert"
                           f"{'y' if len(unknown) == 1 else 'ies'} it lacks: "
                           f"{', '.join(map(repr, unknown))}")
        always = set(BOOKKEEPING) | set(AXES[:self.dim]) | ({"h"} & set(pa.properties))
        return sorted(set(wanted) | always)

    def _check_radius(self, radius: float) -> None:
        if not np.isfinite(radius) or radius < 0:
            raise ValueError(f"halo: the interaction radius must be finite and >= 0, "
                             f"got {radius}")
        per = self.periodicity
        for d in np.flatnonzero(per.periodic):
            if radius >= per.length[d]:
                raise ValueError(f"halo: the interaction radius {radius} is not smaller "
                                 f"than the period {per.length[d]} in {AXES[d]}; the "
                                 f"domain is too small for this smoothing length")

    def exchange(self, arrays: Iterable[ParticleArray], decomposition: Decomposition,
                 radius: float) -> dict[str, HaloPattern]:
        """Append the halo copies to each array and keep their patterns.

        Collective. Any earlier remote and ghost particles are dropped first.
        The local particles must lie in this rank's region (migrate first).
        """
        self._check_radius(radius)
        if decomposition.nparts != self.comm.size:
            raise ValueError(f"halo: the decomposition has {decomposition.nparts} parts "
                             f"for {self.comm.size} ranks")
        self.radius = float(radius)
        self._plans = {}
        self._recent = {}
        self.patterns = {pa.name: self._exchange_array(pa, decomposition, radius)
                         for pa in arrays}
        return self.patterns

    def _send_lists(self, pa: ParticleArray, dec: Decomposition, r: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Indices, destination ranks, shift ids and shifts of the copies to send."""
        me, P = self.comm.rank, self.comm.size
        shifts = self.periodicity.shifts()
        olo, ohi = dec.open_lo[me], dec.open_hi[me]
        n = pa.num_real_particles
        coords = [pa.properties[ax][:n] for ax in AXES[:self.dim]]
        # Only particles within r of the own region's boundary can be near
        # another region or have an image near one (the margin errs on the
        # side of sending).
        margin = r * (1 + 1e-12) + 1e-300
        inner = np.ones(n, dtype=bool)
        for d, c in enumerate(coords):
            inner &= (c > olo[d] + margin) & (c < ohi[d] - margin)
        cand = np.flatnonzero(~inner)
        idx_parts, dest_parts, sid_parts = [], [], []
        if cand.size:
            cpos = np.stack([c[cand] for c in coords], axis=1)
            clo, chi = cpos.min(axis=0), cpos.max(axis=0)
            r2 = r * r
            for q in range(P):
                qlo, qhi = dec.open_lo[q], dec.open_hi[q]
                for si, s in enumerate(shifts):
                    if q == me and si == 0:
                        continue
                    # Cheap test of the candidates' bounding box first.
                    if np.any(clo + s - r > qhi) or np.any(chi + s + r < qlo):
                        continue
                    p = cpos + s
                    gap = np.maximum(np.maximum(qlo - p, p - qhi), 0.0)
                    hit = np.flatnonzero(np.einsum("ij,ij->i", gap, gap) <= r2)
                    if hit.size:
                        idx_parts.append(cand[hit])
                        dest_parts.append(np.full(hit.size, q, dtype=np.int64))
                        sid_parts.append(np.full(hit.size, si, dtype=np.int64))
        if not idx_parts:
            e = np.empty(0, dtype=np.int64)
            return e, e, e, shifts
        # Built rank by rank, so already grouped by destination.
        return (np.concatenate(idx_parts), np.concatenate(dest_parts),
                np.concatenate(sid_parts), shifts)

    def _exchange_array(self, pa: ParticleArray, dec: Decomposition, r: float
                        ) -> HaloPattern:
        comm = self.comm
        require_coordinates(pa, self.dim)
        drop_non_local(pa)
        idx, dest, sid, shifts = self._send_lists(pa, dec, r)
        counts = np.bincount(dest, minlength=comm.size).astype(np.int64)
        tag = np.where(sid == 0, Remote, Ghost).astype(np.int32)
        shift = shifts[sid] if self.periodicity.any else None

        dtype = record_dtype(pa, self.props_for(pa))
        rec = pack(pa, idx, dtype)
        rec["tag"] = tag
        rec["pid"] = comm.rank
        if shift is not None:
            for d, ax in enumerate(AXES[:self.dim]):
                rec[ax] += shift[:, d]
        recv, rcounts = comm.alltoallv_flat(as_bytes(rec), counts * dtype.itemsize)
        incoming = from_bytes(recv, dtype)
        n_local = pa.num_real_particles
        set_count(pa, n_local + len(incoming), keep=n_local)
        write_particles(pa, slice(n_local, None), incoming)
        pa.align_particles()
        return HaloPattern(
            send_idx=idx, send_counts=counts, recv_counts=rcounts // dtype.itemsize,
            send_tag=tag, send_shift=shift, send_gid=pa.properties["gid"][idx].copy(),
            recv_gid=np.array(incoming["gid"], dtype=np.int64), n_local=n_local,
            n_total=pa.get_number_of_particles(), version=pa.version)

    # -- refreshing -----------------------------------------------------------
    def pattern_is_current(self, pa: ParticleArray) -> bool:
        """True when the last exchange's pattern still fits ``pa`` (no
        particle added, removed or reordered since), so :meth:`refresh` may
        use it; False when there is none or it is out of date."""
        if pa.name not in self.patterns:
            return False
        try:
            self._check_pattern(pa)
        except RuntimeError:
            return False
        return True

    def _check_pattern(self, pa: ParticleArray) -> HaloPattern:
        pat = self.patterns.get(pa.name)
        if pat is None:
            raise KeyError(f"halo: no halo pattern for ParticleArray {pa.name!r}; "
                           "exchange the halos (ParallelManager.update()) first")
        stale = pa.num_real_particles != pat.n_local or \
            pa.get_number_of_particles() != pat.n_total
        if not stale and pa.version != pat.version:
            # A property added leaves the layout alone; a reorder does not.
            gid = pa.properties["gid"]
            stale = not (np.array_equal(gid[pat.send_idx], pat.send_gid)
                         and np.array_equal(gid[pat.n_local:pat.n_total], pat.recv_gid))
            if not stale:
                pat.version = pa.version
        if stale:
            raise RuntimeError(f"halo: the halo pattern of ParticleArray {pa.name!r} is out "
                               "of date (particles were added, removed or reordered since "
                               "the last halo exchange); call ParallelManager.update() first")
        return pat

    def refresh(self, pa: ParticleArray, props: Sequence[str]) -> int:
        """Send the current values of ``props`` to the same copies as last time.

        Collective. Coordinates get their periodic shift again; the
        bookkeeping properties (``tag``, ``pid``, ``gid``) are not re-sent,
        since they cannot change while the pattern holds. Returns the number
        of particles this rank sent.
        """
        return self.refresh_many([(pa, props)])

    def refresh_many(self, items: Sequence[tuple[ParticleArray, Sequence[str]]]) -> int:
        """:meth:`refresh` for several arrays in one exchange.

        Collective: every rank passes the same arrays and properties, in the
        same order. Returns the number of particles this rank sent.
        """
        plan = self._current_plan(items, 0)
        sendbuf = plan.pack()
        self.comm.alltoallv_bytes(sendbuf, plan.send_layout, plan.recvbuf, plan.recv_layout)
        plan.unpack()
        return plan.n_sent

    def post_refresh_many(self, items: Sequence[tuple[ParticleArray, Sequence[str]]]
                          ) -> "PostedRefresh":
        """:meth:`refresh_many` posted: the values are packed now and travel
        while this rank works on; the copies get them at the returned
        refresh's :meth:`PostedRefresh.wait`. Collective, as
        :meth:`refresh_many`; until the wait no exchange of this plan's may
        be made and the arrays may not be resized."""
        plan = self._current_plan(items, 0)
        sendbuf = plan.pack()
        request = self.comm.ialltoallv_bytes(sendbuf, plan.send_layout, plan.recvbuf,
                                             plan.recv_layout)
        return PostedRefresh(self.comm, plan, request)

    def refresh_with_flags(self, items: Sequence[tuple[ParticleArray, Sequence[str]]],
                           flags: np.ndarray, send: bool = True
                           ) -> tuple[np.ndarray, RefreshPlan]:
        """Exchange ``flags`` (float64) with every rank and, in the same
        exchange, the values :meth:`refresh_many` would send; do not unpack them.

        Collective: every rank passes the same arrays and properties and as
        many flags. A rank whose patterns are out of date passes ``send=False``:
        it sends its flags and the bytes the others expect, unfilled (they
        must then not unpack, but build the halos anew). Returns the largest
        of every rank's flags, value by value (the same on every rank), and
        the plan, whose ``unpack()`` writes the values received into the
        copies (and ``read_headers()`` gives every rank's flags).
        """
        flags = np.ascontiguousarray(flags, dtype=np.float64)
        if send:
            plan = self._current_plan(items, flags.nbytes)
        else:
            plan = self._plan([(pa, self.patterns[pa.name], tuple(sorted(set(props))))
                               for pa, props in items], flags.nbytes)
        if send:
            plan.pack()
        plan.write_header(flags)
        self.comm.alltoallv_bytes(plan.sendbuf, plan.send_layout, plan.recvbuf,
                                  plan.recv_layout)
        return plan.header_max(), plan

    def _current_plan(self, items: Sequence[tuple[ParticleArray, Sequence[str]]],
                      header_bytes: int) -> RefreshPlan:
        """The checked plan of a refresh of ``items``. Step after step the
        same arrays, unchanged (same versions, counts and patterns), refresh
        the same properties: the checks and the layout of the last such
        refresh still hold, and are not made again."""
        state = (header_bytes,) + tuple(
            (id(pa), pa.version, pa.num_real_particles, pa.get_number_of_particles(),
             id(self.patterns.get(pa.name)), tuple(props)) for pa, props in items)
        plan = self._recent.get(state)
        if plan is None:
            if len(self._recent) >= 16:
                # arrays replaced without a new exchange (their versions moved
                # on): the old layouts will not come back, and each holds a
                # receive buffer
                self._recent.clear()
            plan = self._recent[state] = self._plan(self._entries(items), header_bytes)
        return plan

    def _entries(self, items: Sequence[tuple[ParticleArray, Sequence[str]]]
                 ) -> list[tuple[ParticleArray, HaloPattern, tuple[str, ...]]]:
        """``(array, its checked pattern, properties)`` for a refresh."""
        entries = []
        for pa, props in items:
            if isinstance(props, str):
                props = [props]
            pa._check_props(list(props))
            entries.append((pa, self._check_pattern(pa), tuple(sorted(set(props)))))
        return entries

    def _plan(self, entries: Sequence[tuple[ParticleArray, HaloPattern, tuple[str, ...]]],
              header_bytes: int) -> RefreshPlan:
        """The refresh layout of ``entries`` (worked out once per pattern)."""
        key = (header_bytes,) + tuple((pa.name, id(pat), props) for pa, pat, props in entries)
        versions = tuple(pa.version for pa, _, _ in entries)
        plan = self._plans.get(key)
        # The layout depends on each property's bytes per particle: a
        # property dropped and added again with another type changes the
        # array's version, and the layout is worked out anew.
        if plan is None or plan.versions != versions:
            plan = RefreshPlan(entries, self.comm.size, self.dim, header_bytes)
            self._plans[key] = plan
        return plan


class PostedRefresh:
    """A halo refresh under way (:meth:`HaloExchange.post_refresh_many`)."""

    def __init__(self, comm: Communicator, plan: RefreshPlan, request: Any) -> None:
        self.comm, self.plan, self.request = comm, plan, request
        #: whether the exchange was seen complete before the wait (by :meth:`test`)
        self.arrived = False

    @property
    def n_sent(self) -> int:
        """Particles this rank sent (summed over arrays)."""
        return self.plan.n_sent

    def test(self) -> bool:
        """Whether the exchange is complete (and a chance for MPI to move it
        on); local."""
        if not self.arrived:
            self.arrived = self.comm.test_exchange(self.request)
        return self.arrived

    def wait(self, unpack: bool = True) -> None:
        """Complete the exchange (collective) and, with ``unpack``, write the
        values into the copies' slots (without: a refresh abandoned, whose
        copies are out of date anyway)."""
        self.comm.wait_exchange(self.request)
        if unpack:
            self.plan.unpack()
