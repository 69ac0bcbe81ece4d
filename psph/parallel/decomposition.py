r"""Recursive coordinate bisection (RCB), computed with collectives.

The global box is cut in two along the longest extent of its particles, at
the coordinate where the particle weight splits in proportion to the number
of ranks on each side (``floor(P/2)`` and ``ceil(P/2)``); each half is cut
again, until every part has one rank (Berger & Bokhari 1987, "A partitioning
strategy for nonuniform problems on multiprocessors").

Each particle may carry several weights, one per *phase* of the work
between two of a step's sync points (``(n, K)`` weights): every rank waits at
each sync point for the slowest rank of that phase, so what a cut should
minimise is the sum over the phases of each phase's slowest part, not the
slowest part's total. A cut then minimises the sum over the phases of
:math:`|W_k^{\mathrm{left}} - f\,W_k|` (the left part's weight of phase
:math:`k` against its share :math:`f` of the node's), which on two parts is
that sum of maxima exactly: the phases' imbalances no longer cancel over the
step. One cut cannot balance every phase when the phases' weights lie
differently in space; the sum is then least at a balance point of the
phases that carry the most weight near the cut (a weighted median), and it is
never larger than at the cut that balances the total (with one phase the
same cut as before).

The weighted median of each cut is found by narrowing a bracket with
histograms: every rank bins its own particles, one ``allreduce`` adds the
histograms, and the bin where the cumulative weight crosses the target
becomes the next bracket. All the nodes of one tree level are handled
together, so the whole decomposition costs a few small allreduces per level
and the particles never leave their ranks.

Every rank ends with the same :class:`Decomposition`: the cut tree, which
maps any point to a rank (:meth:`Decomposition.owner_of`), and the per-rank
boxes that tile the global box.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .communicator import Communicator
from .periodic import periodicity


@dataclass
class Decomposition:
    """The result of a bisection, the same on every rank.

    Attributes
    ----------
    dim, nparts
        Dimension and number of parts (ranks).
    lo, hi
        ``(nparts, dim)`` box of each part; together they tile the global box.
    open_lo, open_hi
        The same boxes with the faces on the global box's boundary moved to
        -inf/+inf in non-periodic directions: the region each part owns, since
        particles may later move outside the box they were decomposed in.
    global_lo, global_hi
        The global box: the particles' bounding box, or the domain's bounds in
        periodic directions.
    periodic
        ``(dim,)`` periodic directions.
    axis, cut, left, right, leaf
        The cut tree: node k cuts along ``axis[k]`` at ``cut[k]``; points with
        coordinate ``>= cut`` go to ``right[k]``, the others to ``left[k]``;
        ``leaf[k]`` is the rank of a leaf, -1 for an inner node. Node 0 is the
        root.
    depth
        Number of cut levels.
    part_weights
        ``(nparts,)`` total weight each part received, ``(nparts, K)`` with
        weights of ``K`` phases.
    """

    dim: int
    nparts: int
    lo: np.ndarray
    hi: np.ndarray
    open_lo: np.ndarray
    open_hi: np.ndarray
    global_lo: np.ndarray
    global_hi: np.ndarray
    periodic: np.ndarray
    axis: np.ndarray
    cut: np.ndarray
    left: np.ndarray
    right: np.ndarray
    leaf: np.ndarray
    depth: int
    part_weights: np.ndarray | None = None

    @property
    def imbalance(self) -> float:
        """``max/mean - 1`` of :attr:`part_weights` (0 when there is no
        weight); with phases' weights, the sum over the phases of each
        phase's largest part over the sum of their means, less 1 (see
        :func:`phase_imbalance`)."""
        w = self.part_weights
        if w is None:
            return 0.0
        return phase_imbalance(w)

    @property
    def total_imbalance(self) -> float:
        """``max/mean - 1`` of each part's total weight (its phases summed):
        the imbalance of the ranks' whole steps that the cut leaves."""
        w = self.part_weights
        if w is None:
            return 0.0
        w = np.asarray(w, dtype=float)
        return phase_imbalance(w.sum(axis=1) if w.ndim == 2 else w)

    def owner_of(self, positions: Any) -> np.ndarray:
        """The owning rank of each point.

        Parameters
        ----------
        positions
            ``(n, dim)`` coordinates (extra columns are ignored), or a 1-D
            array of x in 1D.

        Returns
        -------
        ``(n,)`` int32 ranks. Points outside the global box belong to the
        part whose open box holds them.
        """
        pos = _as_positions(positions, self.dim, "owner_of")
        n = pos.shape[0]
        if n <= HISTOGRAM_CHUNK:
            return self._owners(pos)
        out = np.empty(n, dtype=np.int32)  # in pieces: bounded temporaries
        for lo in range(0, n, HISTOGRAM_CHUNK):
            out[lo:lo + HISTOGRAM_CHUNK] = self._owners(pos[lo:lo + HISTOGRAM_CHUNK])
        return out

    def _owners(self, pos: np.ndarray) -> np.ndarray:
        node = np.zeros(pos.shape[0], dtype=np.int64)
        for _ in range(self.depth):
            inner = np.flatnonzero(self.leaf[node] < 0)
            if inner.size == 0:
                break
            nd = node[inner]
            go_right = _coordinates(pos, inner, self.axis[nd]) >= self.cut[nd]
            node[inner] = np.where(go_right, self.right[nd], self.left[nd])
        return self.leaf[node].astype(np.int32)

    def box(self, rank: int) -> tuple[np.ndarray, np.ndarray]:
        """The ``(lo, hi)`` box of ``rank``."""
        return self.lo[rank].copy(), self.hi[rank].copy()


def phase_imbalance(loads: Any) -> float:
    """The time a step loses at its sync points to the imbalance of its
    phases, relative to a balanced step: ``sum_k max_r L[r, k] / sum_k
    mean_r L[r, k] - 1`` for the loads ``L`` of ``P`` parts (rows) in ``K``
    phases (columns; one phase: a 1-D ``L``, and this is ``max/mean - 1``).
    0 when there is no load."""
    L = np.asarray(loads, dtype=np.float64)
    if L.ndim == 1:
        L = L.reshape(-1, 1)
    if L.size == 0:
        return 0.0
    mean = float(L.mean(axis=0).sum())
    if mean <= 0:
        return 0.0
    return float(L.max(axis=0).sum()) / mean - 1.0


def _as_positions(positions: Any, dim: int, where: str) -> np.ndarray:
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim == 1 and dim == 1:
        pos = pos.reshape(-1, 1)
    if pos.ndim != 2 or pos.shape[1] < dim:
        raise ValueError(f"{where}: positions must have shape (n, {dim}), got {pos.shape}")
    return pos[:, :dim]


def recursive_coordinate_bisection(comm: Communicator, positions: Any, dim: int,
                                   weights: Any = None, nparts: int | None = None,
                                   domain: Any = None, bins: int = 64, max_iter: int = 8,
                                   tol: float = 1e-4) -> Decomposition:
    """Decompose space into ``nparts`` boxes of (nearly) equal particle weight.

    Collective: every rank calls it with its own particles.

    Parameters
    ----------
    comm
        The communicator (the histograms are summed over its ranks).
    positions
        ``(n, dim)`` coordinates of this rank's particles (wrapped into the
        domain in periodic directions).
    dim
        1, 2 or 3.
    weights
        ``(n,)`` non-negative cost of each particle, or ``(n, K)``: its cost
        in each of ``K`` phases (see the module docstring); 1 each when None.
    nparts
        Number of parts; ``comm.size`` when None.
    domain
        An object with ``xmin..zmax`` and ``periodic_in_x/y/z`` (or None). In
        periodic directions the global box is the domain's.
    bins, max_iter, tol
        Histogram bins per narrowing step, most steps per cut, and the
        relative weight error at which a cut is accepted.

    Returns
    -------
    The :class:`Decomposition`, identical on every rank.
    """
    per = periodicity(domain, dim)
    pos = _as_positions(positions, dim, "recursive_coordinate_bisection")
    n = pos.shape[0]
    if weights is None:
        w = np.broadcast_to(1.0, (n,))  # (one each: no memory)
        columns = [w]
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.ndim == 2 and w.shape[0] == n and w.shape[1] >= 1:
            # (each phase's column contiguous: the histograms bin by column)
            columns = [np.ascontiguousarray(w[:, k]) for k in range(w.shape[1])]
        else:
            w = w.ravel()
            if w.size != n:
                raise ValueError(f"recursive_coordinate_bisection: {w.size} weights for "
                                 f"{n} particles (expected ({n},) or ({n}, K))")
            columns = [w]
        if not np.all(np.isfinite(w) & (w >= 0)):
            raise ValueError("recursive_coordinate_bisection: weights must be finite "
                             "and non-negative")
    P = comm.size if nparts is None else int(nparts)
    if P < 1:
        raise ValueError(f"recursive_coordinate_bisection: nparts must be >= 1, got {P}")

    # Global bounding box in one min-allreduce (max as -min); column by
    # column (numpy reduces an (n, 3) array along its first axis some 7
    # times slower).
    local = np.full(2 * dim, np.inf)
    if n:
        for d in range(dim):
            local[d], local[dim + d] = pos[:, d].min(), -pos[:, d].max()
    ext = comm.allreduce(local, "min")
    glo, ghi = ext[:dim], -ext[dim:]
    empty = ~np.isfinite(glo)
    glo, ghi = np.where(empty, 0.0, glo), np.where(empty, 0.0, ghi)
    glo = np.where(per.periodic, per.lo, glo)
    ghi = np.where(per.periodic, per.hi, ghi)

    tree = _Tree(dim, P, glo, ghi)
    pnode = _scratch_nodes(n)
    level = [0]
    depth = 0
    while True:
        active = [k for k in level if tree.nranks[k] > 1]
        if not active:
            break
        depth += 1
        axis, cut = _cut_level(comm, tree, active, pos, columns, pnode, bins, max_iter, tol,
                               root_extent=ext if depth == 1 else None)
        children = tree.split(active, axis, cut)
        # Move each particle of a split node to its child.
        if depth == 1:
            # (the root holds every particle: no gather of nodes or rows)
            if n:
                pnode[:] = children[0, 0]
                pnode[pos[:, axis[0]] >= cut[0]] = children[0, 1]
        else:
            amap = np.full(len(tree.nranks), -1, dtype=np.int64)
            amap[active] = np.arange(len(active))
            ai = amap[pnode]
            moving = np.flatnonzero(ai >= 0)
            if moving.size:
                a = ai[moving]
                right = _coordinates(pos, moving, axis[a]) >= cut[a]
                pnode[moving] = np.where(right, children[a, 1], children[a, 0])
        level = children.ravel().tolist()
    dec = tree.result(per.periodic, depth)
    # (each particle's leaf is its owner: what owner_of(pos) would find again)
    owners = dec.leaf[pnode]
    parts = np.stack([np.bincount(owners, weights=c, minlength=P).astype(np.float64)
                      for c in columns], axis=1)
    parts = comm.allreduce(parts, "sum")
    dec.part_weights = parts[:, 0].copy() if len(columns) == 1 else parts
    return dec


class _Tree:
    """Growing cut tree (Python lists; a few nodes per rank)."""

    def __init__(self, dim: int, nparts: int, glo: np.ndarray, ghi: np.ndarray) -> None:
        self.dim = dim
        self.nparts = nparts
        self.glo, self.ghi = glo, ghi
        self.r0 = [0]
        self.nranks = [nparts]
        self.lo = [glo.copy()]
        self.hi = [ghi.copy()]
        self.olo = [np.ones(dim, dtype=bool)]  # face on the global boundary
        self.ohi = [np.ones(dim, dtype=bool)]
        self.axis = [0]
        self.cut = [0.0]
        self.left = [-1]
        self.right = [-1]

    def _new(self, r0: int, nr: int, lo: np.ndarray, hi: np.ndarray,
             olo: np.ndarray, ohi: np.ndarray) -> int:
        self.r0.append(r0)
        self.nranks.append(nr)
        self.lo.append(lo)
        self.hi.append(hi)
        self.olo.append(olo)
        self.ohi.append(ohi)
        self.axis.append(0)
        self.cut.append(0.0)
        self.left.append(-1)
        self.right.append(-1)
        return len(self.r0) - 1

    def split(self, nodes: list[int], axis: np.ndarray, cut: np.ndarray) -> np.ndarray:
        """Split each node; return ``(len(nodes), 2)`` child ids (left, right)."""
        out = np.empty((len(nodes), 2), dtype=np.int64)
        for i, k in enumerate(nodes):
            a = int(axis[i])
            c = float(np.clip(cut[i], self.lo[k][a], self.hi[k][a]))
            cut[i] = c
            nl = self.nranks[k] // 2
            lhi, rlo = self.hi[k].copy(), self.lo[k].copy()
            lhi[a], rlo[a] = c, c
            lohi, rolo = self.ohi[k].copy(), self.olo[k].copy()
            lohi[a], rolo[a] = False, False
            lft = self._new(self.r0[k], nl, self.lo[k].copy(), lhi, self.olo[k].copy(), lohi)
            rgt = self._new(self.r0[k] + nl, self.nranks[k] - nl, rlo, self.hi[k].copy(),
                            rolo, self.ohi[k].copy())
            self.axis[k], self.cut[k], self.left[k], self.right[k] = a, c, lft, rgt
            out[i] = lft, rgt
        return out

    def result(self, periodic: np.ndarray, depth: int) -> Decomposition:
        nn = len(self.r0)
        leaf = np.array([self.r0[k] if self.nranks[k] == 1 else -1 for k in range(nn)],
                        dtype=np.int64)
        P, dim = self.nparts, self.dim
        lo, hi = np.empty((P, dim)), np.empty((P, dim))
        olo, ohi = np.empty((P, dim)), np.empty((P, dim))
        for k in np.flatnonzero(leaf >= 0):
            r = leaf[k]
            lo[r], hi[r] = self.lo[k], self.hi[k]
            olo[r] = np.where(self.olo[k] & ~periodic, -np.inf, self.lo[k])
            ohi[r] = np.where(self.ohi[k] & ~periodic, np.inf, self.hi[k])
        return Decomposition(
            dim=dim, nparts=P, lo=lo, hi=hi, open_lo=olo, open_hi=ohi,
            global_lo=self.glo.copy(), global_hi=self.ghi.copy(), periodic=periodic.copy(),
            axis=np.array(self.axis, dtype=np.int64), cut=np.array(self.cut),
            left=np.array(self.left, dtype=np.int64), right=np.array(self.right, dtype=np.int64),
            leaf=leaf, depth=depth)


def _cut_level(comm: Communicator, tree: _Tree, active: list[int], pos: np.ndarray,
               columns: list[np.ndarray], pnode: np.ndarray, bins: int, max_iter: int,
               tol: float, root_extent: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """Axis and cut coordinate of every node in ``active``, found together
    (``root_extent``: at the root, the min and -max of each coordinate over
    all ranks, known already; ``columns``: the weights of each phase)."""
    dim = tree.dim
    m = len(active)
    if root_extent is not None:
        sel = np.arange(pos.shape[0])
        nid = np.broadcast_to(np.int64(0), sel.shape)  # (node 0 each: no memory)
    else:
        amap = np.full(len(tree.nranks), -1, dtype=np.int64)
        amap[active] = np.arange(m)
        ai = amap[pnode]
        sel = np.flatnonzero(ai >= 0)
        nid = ai[sel]
        del ai

    # Extent of each node's particles (min and -max in one allreduce).
    ext = np.full((m, 2 * dim), np.inf)
    if root_extent is not None:
        ext[0] = root_extent  # (reduced over the ranks already)
    elif sel.size:
        # Per-node minima over segments of the node-sorted particles
        # (reduceat: np.minimum.at is some 20 times slower), one axis at a
        # time (a sorted copy of all coordinates would cost 24 bytes each).
        # (numpy sorts 16-bit integers by radix: linear, some 4 times faster)
        order = np.argsort(nid.astype(np.int16) if m < 2**15 else nid, kind="stable")
        snid = nid[order]
        starts = np.flatnonzero(np.r_[True, snid[1:] != snid[:-1]])
        nodes = snid[starts]
        del snid
        ssel = sel[order]
        del order
        for d in range(dim):
            col = pos[ssel, d]
            ext[nodes, d] = np.minimum.reduceat(col, starts)
            ext[nodes, dim + d] = -np.maximum.reduceat(col, starts)
        del ssel, col
    if root_extent is None:
        ext = comm.allreduce(ext, "min")
    pmin, pmax = ext[:, :dim], -ext[:, dim:]
    has = np.isfinite(pmin[:, 0])

    geo_lo = np.array([tree.lo[k] for k in active]).reshape(m, dim)
    geo_hi = np.array([tree.hi[k] for k in active]).reshape(m, dim)
    rows = np.arange(m)
    axis = np.where(has, np.argmax(np.where(has[:, None], pmax - pmin, 0.0), axis=1),
                    np.argmax(geo_hi - geo_lo, axis=1))
    mid = 0.5 * (geo_lo[rows, axis] + geo_hi[rows, axis])
    a = np.where(has, pmin[rows, axis], mid)
    b = np.where(has, pmax[rows, axis], mid)
    frac = np.array([(tree.nranks[k] // 2) / tree.nranks[k] for k in active])

    nk = len(columns)
    best_err = np.full(m, np.inf)
    best_cut = a.copy()
    done = ~(b > a)
    target = np.zeros((m, nk))
    total = np.zeros(m)
    # Each step bins only the candidates, the particles that can lie in the
    # node's bracket [a, b): those of the bin the previous step chose; the
    # weight below the bracket is known from that step's sums.
    below = np.zeros((m, nk))
    cand, cnid = sel, nid
    for it in range(max_iter):
        width = (b - a) / bins
        hist, k = _phase_histograms(pos, columns, cand, cnid, axis, a, width, bins, m)
        hist = comm.allreduce(hist, "sum")
        # cum[:, p, j] = weight of phase p with coordinate < a + j * width,
        # j = 0..bins.
        cum = below[:, :, None] + np.cumsum(hist, axis=2)[:, :, :bins + 1]
        if it == 0:
            target = frac[:, None] * hist.sum(axis=2)
            total = hist.sum(axis=(1, 2))
            done |= total <= 0
        # The cut's error: the sum over the phases of each phase's miss of
        # its target (one phase: the miss of the total).
        err = np.abs(cum - target[:, :, None]).sum(axis=1)
        j = np.argmin(err, axis=1)
        e = err[rows, j]
        better = (e < best_err) & ~done
        best_err = np.where(better, e, best_err)
        best_cut = np.where(better, a + j * width, best_cut)
        span = 1
        if nk == 1:
            # The bin where the cumulative weight crosses the target.
            jj = np.sum(cum[:, 0] <= target[:, :1], axis=1) - 1
        else:
            # The phases' targets lie at different cuts: the least error is
            # between the best edge's neighbours (the two bins around it;
            # the edges' errors are kept, so the cut is never worse than
            # the best edge seen).
            jj = np.clip(j - 1, 0, bins - 2)
            span = 2
        done |= (best_err <= tol * total) | (jj >= bins) | (jj < 0)
        if done.all():
            break
        jj = np.clip(jj, 0, bins - 1)
        na, nb = a + jj * width, a + (jj + span) * width
        below = np.where(done[:, None], below, cum[rows, :, jj])
        a = np.where(done, a, na)
        b = np.where(done, b, nb)
        done |= ~(b > a)
        if done.all():
            break
        # A node whose bracket's weight all fell in the chosen bin may hold
        # particles of one coordinate only there (a lattice's column): no
        # narrowing splits them, and the bin's edges, weighed already, are
        # the best cuts (a bracket that never splits ran to max_iter).
        single = ~done & (np.count_nonzero(hist[:, :, 1:bins + 1].sum(axis=1), axis=1) == 1)
        cand, cnid = _in_chosen_bin(cand, cnid, k, np.where(done, -2, jj), span)
        if single.any():
            done |= single & _one_coordinate(comm, pos, cand, cnid, axis, m)
            if done.all():
                break
    # Empty nodes are cut through the middle of their box.
    cut = np.where(total > 0, best_cut, mid)
    return axis, cut


def _one_coordinate(comm: Communicator, pos: np.ndarray, cand: np.ndarray,
                    cnid: np.ndarray, axis: np.ndarray, m: int) -> np.ndarray:
    """Per node, whether its candidates ``cand`` (of nodes ``cnid``) have
    one coordinate along the node's axis on every rank (collective: one
    allreduce of the extents; a node without candidates counts as one)."""
    ext = np.full((m, 2), np.inf)
    if cand.size:
        x = _coordinates(pos, cand, axis[cnid])
        np.minimum.at(ext[:, 0], cnid, x)
        np.minimum.at(ext[:, 1], cnid, -x)
    ext = comm.allreduce(ext, "min")
    return ~(ext[:, 0] < -ext[:, 1])


#: particles binned at once by :func:`_histogram` (bounds its temporaries,
#: some 50 bytes per particle, to a few MB)
HISTOGRAM_CHUNK = 1 << 16


#: the node of each particle during a bisection, kept from one call to the
#: next (a rebalance bisects about as many particles as the last one did;
#: fresh pages cost more than the work on them)
_NODES = np.zeros(0, dtype=np.int64)


def _scratch_nodes(n: int) -> np.ndarray:
    """``n`` zeros (int64) in the kept scratch buffer, grown by a quarter
    beyond ``n`` when too small."""
    global _NODES
    if _NODES.size < n:
        _NODES = np.zeros(n + n // 4, dtype=np.int64)
    out = _NODES[:n]
    out[:] = 0
    return out


def _coordinates(pos: np.ndarray, rows: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """``pos[rows, axes]``, through the flat array when ``pos`` is contiguous
    (numpy's two-index gather is some twice slower)."""
    if pos.flags.c_contiguous:
        return pos.ravel()[rows * pos.shape[1] + axes]
    return pos[rows, axes]


def _phase_histograms(pos: np.ndarray, columns: list[np.ndarray], sel: np.ndarray,
                      nid: np.ndarray, axis: np.ndarray, a: np.ndarray, width: np.ndarray,
                      bins: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """``(m, K, bins + 2)`` histograms of the ``K`` phases' weights
    ``columns`` (:func:`_histogram` of each, the particles binned once), and
    the bin of each particle."""
    first, kinds = _histogram(pos, columns[0], sel, nid, axis, a, width, bins, m)
    out = np.empty((m, len(columns), bins + 2))
    out[:, 0] = first
    for c, w in enumerate(columns[1:], start=1):
        hist = np.zeros(m * (bins + 2))
        for lo in range(0, sel.size, HISTOGRAM_CHUNK):
            s, q = sel[lo:lo + HISTOGRAM_CHUNK], nid[lo:lo + HISTOGRAM_CHUNK]
            k = kinds[lo:lo + HISTOGRAM_CHUNK].astype(np.int64)
            hist += np.bincount(q * (bins + 2) + k + 1, weights=w[s],
                                minlength=m * (bins + 2))
        out[:, c] = hist.reshape(m, bins + 2)
    return out, kinds


def _histogram(pos: np.ndarray, w: np.ndarray, sel: np.ndarray, nid: np.ndarray,
               axis: np.ndarray, a: np.ndarray, width: np.ndarray, bins: int,
               m: int) -> tuple[np.ndarray, np.ndarray]:
    """``(m, bins + 2)`` weights of particles ``sel`` (of nodes ``nid``) in the
    bins of their node's axis (below and above the range at the ends), in
    pieces of :data:`HISTOGRAM_CHUNK` particles, and the bin of each
    particle (-1 below, ``bins`` above; one byte each for 126 bins or fewer)."""
    hist = np.zeros(m * (bins + 2))
    kinds = np.empty(sel.size, dtype=np.int8 if bins < 127 else np.int32)
    if m == 1:
        # One node (the root; every cut on 2 ranks): its axis, bracket and
        # width are scalars, no per-particle copies of them; every particle
        # of the root is binned, so its column is read as it lies. The same
        # arithmetic, so the same bins.
        ax, a0, w0 = int(axis[0]), a[:1], width[:1]
        whole = sel.size == pos.shape[0] and sel.size > 0 and sel[0] == 0 and \
            sel[-1] == sel.size - 1
        for lo in range(0, sel.size, HISTOGRAM_CHUNK):
            s = sel[lo:lo + HISTOGRAM_CHUNK]
            x = pos[lo:lo + HISTOGRAM_CHUNK, ax] if whole else pos[s, ax]
            k = _bin_index_of_one(x, float(a0[0]), float(w0[0]), bins) if w0[0] > 0 \
                else _bin_index(x, a0, w0, bins)
            kinds[lo:lo + HISTOGRAM_CHUNK] = k
            piece = np.bincount(k + 1, weights=w[lo:lo + HISTOGRAM_CHUNK] if whole else w[s],
                                minlength=bins + 2)
            if lo == 0:
                hist = piece.astype(np.float64)
            else:
                hist += piece
        return hist.reshape(1, bins + 2), kinds
    for lo in range(0, sel.size, HISTOGRAM_CHUNK):
        s, q = sel[lo:lo + HISTOGRAM_CHUNK], nid[lo:lo + HISTOGRAM_CHUNK]
        k = _bin_index(_coordinates(pos, s, axis[q]), a[q], width[q], bins)
        kinds[lo:lo + HISTOGRAM_CHUNK] = k
        # (bincount of nothing is int64 even with weights: keep every rank float)
        piece = np.bincount(q * (bins + 2) + k + 1, weights=w[s], minlength=m * (bins + 2))
        if lo == 0:
            hist = piece.astype(np.float64)
        else:
            hist += piece
    return hist.reshape(m, bins + 2), kinds


def _in_chosen_bin(sel: np.ndarray, nid: np.ndarray, kinds: np.ndarray,
                   chosen: np.ndarray, span: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The particles of ``sel`` (of nodes ``nid``, in bins ``kinds``) that lie
    in their node's ``chosen`` bin (-2: none) or the ``span - 1`` bins after
    it, in pieces."""
    keep = []
    for lo in range(0, sel.size, HISTOGRAM_CHUNK):
        q = nid[lo:lo + HISTOGRAM_CHUNK]
        kind = kinds[lo:lo + HISTOGRAM_CHUNK]
        if span == 1:
            keep.append(lo + np.flatnonzero(kind == chosen[q]))
        else:
            first = chosen[q]
            keep.append(lo + np.flatnonzero((kind >= first) & (kind < first + span)
                                            & (first >= 0)))
    idx = np.concatenate(keep) if keep else np.zeros(0, dtype=np.int64)
    return sel[idx], nid[idx]


def _bin_index_of_one(x: np.ndarray, a: float, width: float, bins: int) -> np.ndarray:
    """:func:`_bin_index` for one bracket of positive ``width``: the same
    bins by the same arithmetic, without the per-value brackets and the
    tests of a zero width."""
    k = np.floor((x - a) / width).astype(np.int64)
    np.clip(k, -1, bins, out=k)
    for _ in range(2):  # round-off moves a value by at most one bin
        # (a value moved down is below its old bin's lower edge, which is
        # its new bin's upper one: the second test leaves it, as in
        # _bin_index, whose upper edge is the old bin's)
        k -= (k >= 0) & (x < a + k * width)
        k += (k < bins) & (x >= a + (k + 1) * width)
    return k


def _bin_index(x: np.ndarray, a: np.ndarray, width: np.ndarray, bins: int) -> np.ndarray:
    """Bin of each value: -1 below ``a``, ``bins`` at or above ``a + bins*width``.

    Exactly consistent with the edges ``a + k * width``: value x is in bin k
    iff ``a + k*width <= x < a + (k+1)*width``, so the cumulative weights
    match the counts of ``x < edge`` that :meth:`Decomposition.owner_of` uses.
    """
    safe = np.where(width > 0, width, 1.0)
    k = np.floor((x - a) / safe)
    k = np.where(width > 0, k, np.where(x < a, -1, bins)).astype(np.int64)
    k = np.clip(k, -1, bins)
    for _ in range(2):  # round-off moves a value by at most one bin
        lo_edge = a + k * width
        hi_edge = a + (k + 1) * width
        k = np.where((k >= 0) & (x < lo_edge), k - 1, k)
        k = np.where((k < bins) & (x >= hi_edge), k + 1, k)
    return np.clip(k, -1, bins)
