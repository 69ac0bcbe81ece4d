"""Tests of psph.parallel.decomposition (recursive coordinate bisection).

The bisection's result depends only on sums over ranks, so one process
holding every particle with ``nparts=P`` gives the decomposition P ranks
would get: the serial tests use that to cover many part counts; the MPI tests
check that ranks agree and balance their own particles.
"""

import numpy as np
import pytest

from psph.parallel.communicator import SerialCommunicator, get_communicator
from psph.parallel.decomposition import recursive_coordinate_bisection
from psph.parallel.periodic import PeriodicBox
from psph.parallel.testing import assert_all_ranks


def uniform(rng, n, dim):
    return rng.random((n, dim))


def clustered(rng, n, dim):
    """Two tight Gaussian clusters and a thin uniform background."""
    k = n // 5
    a = rng.normal(0.2, 0.03, (2 * k, dim))
    b = rng.normal(0.75, 0.01, (2 * k, dim))
    c = rng.random((n - 4 * k, dim)) * 3.0 - 1.0
    return np.concatenate([a, b, c])


def tiling_problems(dec, pts):
    """Boxes tile the global box; every point has one owner, and it is inside its box."""
    problems = []
    P, dim = dec.nparts, dec.dim
    vol = np.prod(dec.hi - dec.lo, axis=1)
    total = np.prod(dec.global_hi - dec.global_lo)
    if np.any(dec.hi < dec.lo):
        problems.append("a box has hi < lo")
    if not np.isclose(vol.sum(), total, rtol=1e-12, atol=1e-300):
        problems.append(f"box volumes add to {vol.sum()}, global box {total}")
    if np.any(dec.lo < dec.global_lo - 1e-15) or np.any(dec.hi > dec.global_hi + 1e-15):
        problems.append("a box sticks out of the global box")
    for p in range(P):
        for q in range(p + 1, P):
            overlap = np.minimum(dec.hi[p], dec.hi[q]) - np.maximum(dec.lo[p], dec.lo[q])
            if np.all(overlap > 0):
                problems.append(f"boxes {p} and {q} overlap")
    owner = dec.owner_of(pts)
    if owner.min(initial=0) < 0 or owner.max(initial=0) >= P:
        problems.append("owner out of range")
    inside = np.ones((len(pts), P), dtype=bool)
    for d in range(dim):
        inside &= (pts[:, d:d + 1] >= dec.open_lo[:, d]) & (pts[:, d:d + 1] < dec.open_hi[:, d])
    n_in = inside.sum(axis=1)
    if np.any(n_in != 1):
        problems.append(f"{np.count_nonzero(n_in != 1)} points are not in exactly one open box")
    elif np.any(np.argmax(inside, axis=1) != owner):
        problems.append("owner_of disagrees with the boxes")
    return problems


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("nparts", [1, 2, 3, 4, 5, 7, 8])
@pytest.mark.parametrize("layout", [uniform, clustered])
def test_simulated_parts_tile_and_balance(dim, nparts, layout):
    rng = np.random.default_rng(10 * dim + nparts)
    pts = layout(rng, 6000, dim)
    dec = recursive_coordinate_bisection(SerialCommunicator(), pts, dim, nparts=nparts)
    assert tiling_problems(dec, pts) == []
    counts = np.bincount(dec.owner_of(pts), minlength=nparts)
    assert counts.sum() == len(pts)
    assert np.array_equal(counts, dec.part_weights)
    assert counts.max() / counts.mean() - 1 < 0.02, counts
    # Points outside the global box still get an owner in range.
    far = np.full((3, dim), 50.0) * np.array([-1, 0, 1])[:, None]
    assert np.all((dec.owner_of(far) >= 0) & (dec.owner_of(far) < nparts))


def test_cut_follows_the_longest_extent():
    rng = np.random.default_rng(1)
    pts = rng.random((2000, 2)) * np.array([1.0, 10.0])
    dec = recursive_coordinate_bisection(SerialCommunicator(), pts, 2, nparts=2)
    assert dec.axis[0] == 1
    assert abs(dec.cut[0] - np.median(pts[:, 1])) < 0.05


def test_weights_are_balanced():
    rng = np.random.default_rng(2)
    pts = rng.random((8000, 2))
    cost = np.where(pts[:, 0] < 0.5, 4.0, 1.0)
    dec = recursive_coordinate_bisection(SerialCommunicator(), pts, 2, weights=cost, nparts=4)
    w = np.bincount(dec.owner_of(pts), weights=cost, minlength=4)
    assert w.max() / w.mean() - 1 < 0.02, w
    counts = np.bincount(dec.owner_of(pts), minlength=4)
    assert counts.max() / counts.min() > 2  # cheap particles are spread over more ranks


def test_lattice_balances_to_a_column():
    g = (np.arange(60) + 0.5) / 60
    X, Y = np.meshgrid(g, g, indexing="ij")
    pts = np.stack([X.ravel(), Y.ravel()], axis=1)
    for P in (2, 3, 5, 6):
        dec = recursive_coordinate_bisection(SerialCommunicator(), pts, 2, nparts=P)
        counts = np.bincount(dec.owner_of(pts), minlength=P)
        assert counts.max() - counts.min() <= 2 * 60, (P, counts)
        assert tiling_problems(dec, pts) == []


def test_periodic_global_box_is_the_domain():
    rng = np.random.default_rng(3)
    pts = rng.random((1000, 2)) * 0.5 + 0.25
    box = PeriodicBox(xmin=0.0, xmax=2.0, periodic_in_x=True)
    dec = recursive_coordinate_bisection(SerialCommunicator(), pts, 2, nparts=3, domain=box)
    assert dec.global_lo[0] == 0.0 and dec.global_hi[0] == 2.0
    assert np.all(np.isfinite(dec.open_lo[:, 0])) and np.all(np.isfinite(dec.open_hi[:, 0]))
    assert dec.global_lo[1] == pts[:, 1].min()
    assert tiling_problems(dec, pts) == []


def test_bad_input():
    c = SerialCommunicator()
    with pytest.raises(ValueError, match="weights must be finite and non-negative"):
        recursive_coordinate_bisection(c, np.zeros((3, 2)), 2, weights=[1, -1, 1])
    with pytest.raises(ValueError, match=r"positions must have shape \(n, 3\)"):
        recursive_coordinate_bisection(c, np.zeros((3, 2)), 3)
    with pytest.raises(ValueError, match="2 weights for 3 particles"):
        recursive_coordinate_bisection(c, np.zeros((3, 2)), 2, weights=[1, 1])


def test_no_particles_and_more_parts_than_particles():
    c = SerialCommunicator()
    dec = recursive_coordinate_bisection(c, np.empty((0, 2)), 2, nparts=3)
    assert dec.owner_of(np.zeros((1, 2))).tolist()[0] in (0, 1, 2)
    pts = np.array([[0.1, 0.1], [0.9, 0.9]])
    dec = recursive_coordinate_bisection(c, pts, 2, nparts=5)
    assert tiling_problems(dec, pts) == []


# -- MPI -------------------------------------------------------------------------
@pytest.mark.mpi
@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("layout", ["uniform", "clustered", "rank0"])
def test_parallel_decomposition(dim, layout):
    comm = get_communicator()
    P, r = comm.size, comm.rank
    rng = np.random.default_rng(100 + r)
    if layout == "uniform":
        pts = uniform(rng, 1500 + 300 * r, dim)
    elif layout == "clustered":
        # Each rank's particles in its own cluster: far from balanced at first.
        pts = rng.normal(0.3 * r, 0.05 + 0.02 * r, (1000 + 700 * r, dim))
    else:
        pts = uniform(rng, 4000 if r == 0 else 0, dim)
    dec = recursive_coordinate_bisection(comm, pts, dim)
    problems = []
    # Every rank computed the same decomposition.
    mine = (dec.axis.tolist(), dec.cut.tolist(), dec.lo.tolist(), dec.hi.tolist())
    if any(other != mine for other in comm.allgather(mine)):
        problems.append("ranks disagree on the decomposition")
    problems += tiling_problems(dec, pts)
    counts = comm.allreduce(np.bincount(dec.owner_of(pts), minlength=P).astype(np.int64), "sum")
    total = comm.allreduce(len(pts), "sum")
    if counts.sum() != total:
        problems.append("owners do not account for every particle")
    if counts.max() / counts.mean() - 1 > 0.02:
        problems.append(f"unbalanced counts {counts.tolist()}")
    if not np.array_equal(counts, dec.part_weights):
        problems.append("part_weights differ from the counts")
    assert_all_ranks(comm, problems, f"decomposition {layout} {dim}D")


def test_bisection_in_pieces_cuts_where_in_one_piece(monkeypatch):
    from psph.parallel import decomposition
    rng = np.random.default_rng(3)
    pos, w = clustered(rng, 5000, 3), rng.random(5000)
    whole = recursive_coordinate_bisection(SerialCommunicator(), pos, 3, weights=w, nparts=5)
    monkeypatch.setattr(decomposition, "HISTOGRAM_CHUNK", 700)
    pieces = recursive_coordinate_bisection(SerialCommunicator(), pos, 3, weights=w, nparts=5)
    assert np.array_equal(pieces.axis, whole.axis)
    assert np.allclose(pieces.cut, whole.cut, rtol=1e-12, atol=0)
    assert np.array_equal(pieces.owner_of(pos), whole.owner_of(pos))


def test_bisection_holds_few_bytes_per_particle():
    # A rank bisects its whole share at every rebalance; its temporaries
    # (about 160 bytes per particle before they were binned in pieces) set
    # a 3-rank run's peak memory.
    import tracemalloc
    rng = np.random.default_rng(4)
    n = 200_000
    pos, w = uniform(rng, n, 3), rng.random(n)
    tracemalloc.start()
    try:
        recursive_coordinate_bisection(SerialCommunicator(), pos, 3, weights=w, nparts=3)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak / n < 80, f"{peak / n:.0f} bytes per particle"


def test_a_rebalance_reuses_the_node_buffer_and_allocates_little():
    """Each rebalance bisects about as many particles as the last: the
    particles' nodes live in one buffer kept between calls, unit weights and
    the root's node take no memory, so a second 2-part bisection allocates
    under 40 bytes per particle (65 when every call made its own; fresh
    pages cost this machine more than the work on them)."""
    import tracemalloc

    from psph.parallel import decomposition
    rng = np.random.default_rng(6)
    n = 200_000
    pos = uniform(rng, n, 3)
    first = recursive_coordinate_bisection(SerialCommunicator(), pos, 3, nparts=2)
    kept = decomposition._NODES
    tracemalloc.start()
    try:
        again = recursive_coordinate_bisection(SerialCommunicator(), pos[:n - 100], 3,
                                               nparts=2)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert decomposition._NODES is kept
    assert peak / n < 40, f"{peak / n:.0f} bytes per particle"
    assert np.array_equal(first.owner_of(pos[:n - 100]), again.owner_of(pos[:n - 100]))
    assert again.part_weights.sum() == n - 100


def test_later_narrowing_steps_bin_only_the_candidates(monkeypatch):
    """A cut's first histogram bins every particle of the node; each later
    step bins only the particles of the bin the previous one chose (they
    binned every particle again, which set the decomposition's cost: 2.8 s
    at 4 x 10^6 particles). The cut still splits the weight as asked."""
    from psph.parallel import decomposition
    rng = np.random.default_rng(5)
    n = 20_000
    pos, w = clustered(rng, n, 3), rng.random(n)
    binned = []
    histogram = decomposition._histogram

    def counting(pos, w, sel, *args):
        binned.append(sel.size)
        return histogram(pos, w, sel, *args)

    monkeypatch.setattr(decomposition, "_histogram", counting)
    dec = recursive_coordinate_bisection(SerialCommunicator(), pos, 3, weights=w, nparts=2,
                                         tol=1e-9)
    assert len(binned) >= 3 and binned[0] == n, binned
    assert sum(binned[1:]) < 0.2 * n, binned
    left = w[dec.owner_of(pos) == 0].sum()
    assert abs(left - 0.5 * w.sum()) <= 1e-9 * w.sum() + w.max()


class _CountingComm(SerialCommunicator):
    """A one-rank communicator that counts its allreduces by operation."""

    def __init__(self):
        super().__init__()
        self.ops = []

    def allreduce(self, value, op="sum"):
        self.ops.append(op)
        return super().allreduce(value, op)


@pytest.mark.parametrize("nparts", [2, 3, 4])
def test_the_root_extent_is_reduced_once(nparts):
    """The global bounding box is the root node's extent: one "min"
    allreduce gives both (a second one, for the root, cost a collective per
    rebalance), and the deeper levels reduce their own; the parts still
    tile the box and balance."""
    rng = np.random.default_rng(5)
    pts = rng.random((3000, 2)) * [1.0, 2.0]
    comm = _CountingComm()
    dec = recursive_coordinate_bisection(comm, pts, 2, nparts=nparts)
    levels = int(np.ceil(np.log2(nparts)))
    assert comm.ops.count("min") == levels, comm.ops
    assert tiling_problems(dec, pts) == []
    assert dec.imbalance < 0.01


@pytest.mark.parametrize("nparts", [2, 3])
def test_a_lattice_column_is_not_narrowed_to_max_iter(nparts):
    """On a lattice the particles of a column share their coordinate along
    the cut: once the bracket holds one column no narrowing splits it, and
    the bisection stops (one extent reduction) instead of narrowing to
    ``max_iter``; the split is still the best the columns allow (each part
    within half a column's weight of its share)."""
    nx, ny = 201, 50
    x, y = np.meshgrid(np.arange(nx) * 0.02, np.arange(ny) * 0.01, indexing="ij")
    pts = np.c_[x.ravel(), y.ravel()]
    comm = _CountingComm()
    dec = recursive_coordinate_bisection(comm, pts, 2, nparts=nparts, max_iter=8)
    hist_reductions = comm.ops.count("sum") - 1  # (the last: the parts' weights)
    levels = int(np.ceil(np.log2(nparts)))
    assert hist_reductions <= 4 * levels, comm.ops
    assert tiling_problems(dec, pts) == []
    column = ny
    share = nx * ny / nparts
    assert np.all(np.abs(dec.part_weights - share) <= column / 2 + 1e-9), dec.part_weights


def test_one_brackets_bins_are_the_general_bins():
    """A node binned alone (the root; every cut on 2 ranks) is binned with
    its bracket as scalars (:func:`_bin_index_of_one`): the same bins as the
    per-value brackets, values on the edges, below and above included, so
    the same cuts."""
    from psph.parallel import decomposition
    rng = np.random.default_rng(8)
    for _ in range(100):
        a, width, n = rng.normal(), 10 ** rng.uniform(-9, 1), 3000
        x = a + width * rng.uniform(-5.0, 70.0, n)
        x[:300] = a + width * rng.integers(-2, 67, 300)  # on the edges
        x[300:310] = np.nextafter(x[300:310], -np.inf)
        general = decomposition._bin_index(x, np.full(n, a), np.full(n, width), 64)
        one = decomposition._bin_index_of_one(x, a, width, 64)
        assert one.dtype == general.dtype and np.array_equal(one, general)


def test_a_bisection_binning_one_node_cuts_where_the_general_binning_does(monkeypatch):
    """The histograms of one node (scalars, the root's column read as it
    lies) give the cuts, owners and part weights of the general binning."""
    from psph.parallel import decomposition
    rng = np.random.default_rng(9)
    nx, ny = 120, 80
    x, y = np.meshgrid(np.arange(nx) * 0.01, np.arange(ny) * 0.01, indexing="ij")
    pos = np.c_[x.ravel(), y.ravel()] + rng.normal(0, 1e-4, (nx * ny, 2))
    w = rng.uniform(0.5, 1.5, nx * ny)
    fast = [recursive_coordinate_bisection(SerialCommunicator(), pos, 2, weights=w,
                                           nparts=p) for p in (2, 3)]
    calls = []
    histogram = decomposition._histogram

    def general(pos, w, sel, nid, axis, a, width, bins, m):
        calls.append(m)
        # (two nodes' worth of brackets: the general path, the second node empty)
        hist, kinds = histogram(pos, w, sel, nid, np.r_[axis, axis], np.r_[a, a],
                                np.r_[width, width], bins, m + 1) if m == 1 else \
            histogram(pos, w, sel, nid, axis, a, width, bins, m)
        return (hist[:1], kinds) if m == 1 else (hist, kinds)

    monkeypatch.setattr(decomposition, "_histogram", general)
    for p, f in zip((2, 3), fast):
        slow = recursive_coordinate_bisection(SerialCommunicator(), pos, 2, weights=w,
                                              nparts=p)
        assert np.array_equal(f.axis, slow.axis) and np.array_equal(f.cut, slow.cut)
        assert np.array_equal(f.part_weights, slow.part_weights)
        assert np.array_equal(f.owner_of(pos), slow.owner_of(pos))
    assert 1 in calls


def _line(n):
    """``n`` particles evenly along x in [0, 1) (a 2D strip)."""
    x = (np.arange(n) + 0.5) / n
    return np.c_[x, np.zeros(n)]


def test_one_phase_column_cuts_as_one_weight():
    rng = np.random.default_rng(11)
    pos, w = clustered(rng, 5000, 2), rng.random(5000)
    for p in (2, 3, 5):
        a = recursive_coordinate_bisection(SerialCommunicator(), pos, 2, weights=w, nparts=p)
        b = recursive_coordinate_bisection(SerialCommunicator(), pos, 2, weights=w[:, None],
                                           nparts=p)
        assert np.array_equal(a.cut, b.cut) and np.array_equal(a.axis, b.axis)
        assert np.array_equal(a.part_weights, b.part_weights) and a.imbalance == b.imbalance


def test_phase_weights_cut_for_the_sum_of_the_phases_maxima():
    """Two phases between sync points: phase B (the pair work) is even
    along the strip, phase A (say the fluid's stages) weighs only the left
    30 %. The cut balancing the total lies at 0.47 and leaves both phases
    imbalanced (each sync point waits for its own slower part); the cut by
    the phases' weights balances B, the larger, at 0.5 (A cannot be balanced
    by a cut that keeps B near balance): its sum of the phases' maxima is
    the least, and its imbalance is the phases'."""
    n = 20_000
    pos = _line(n)
    b = np.ones(n)
    a = np.where(pos[:, 0] < 0.3, 0.2, 0.0)
    total = recursive_coordinate_bisection(SerialCommunicator(), pos, 2, weights=a + b,
                                           nparts=2)
    phased = recursive_coordinate_bisection(SerialCommunicator(), pos, 2,
                                            weights=np.c_[a, b], nparts=2)
    assert total.cut[0] == pytest.approx(0.47, abs=1e-3)
    assert phased.cut[0] == pytest.approx(0.5, abs=1e-3)
    assert phased.part_weights.shape == (2, 2)

    def sum_of_maxima(dec):
        owner = dec.owner_of(pos)
        return sum(max(col[owner == r].sum() for r in range(2)) for col in (a, b))

    assert sum_of_maxima(phased) < sum_of_maxima(total) - 0.02 * n
    np.testing.assert_allclose(phased.part_weights.sum(axis=0), [a.sum(), b.sum()])
    want = sum_of_maxima(phased) / (0.5 * (a.sum() + b.sum())) - 1.0
    assert phased.imbalance == pytest.approx(want, rel=1e-9)
    # the whole steps' imbalance the cut leaves: its parts' totals
    totals = phased.part_weights.sum(axis=1)
    assert phased.total_imbalance == pytest.approx(totals.max() / totals.mean() - 1.0)
    assert phased.total_imbalance < phased.imbalance
    assert total.total_imbalance == pytest.approx(total.imbalance)


@pytest.mark.parametrize("dim,nparts", [(2, 2), (2, 3), (3, 2), (3, 4)])
def test_phase_weights_never_lose_more_than_the_total_cut_on_two_parts(dim, nparts):
    """On random loads of three phases that lie differently in space, the
    cut by phases loses no more at its sync points (the sum of the phases'
    maxima over the parts) than the cut by the total, on two parts (where
    the objective is that sum exactly) and, as a heuristic, on more; the
    parts still tile the box."""
    rng = np.random.default_rng(dim * 10 + nparts)
    pos = clustered(rng, 6000, dim)
    cols = np.c_[rng.random(6000), (pos[:, 0] > 0.5) * rng.random(6000),
                 (pos[:, -1] < 0.3) * 3.0]
    total = recursive_coordinate_bisection(SerialCommunicator(), pos, dim,
                                           weights=cols.sum(axis=1), nparts=nparts)
    phased = recursive_coordinate_bisection(SerialCommunicator(), pos, dim, weights=cols,
                                            nparts=nparts)
    assert not tiling_problems(phased, pos)

    def lost(dec):
        owner = dec.owner_of(pos)
        return sum(max(c[owner == r].sum() for r in range(nparts)) for c in cols.T)

    slack = 1.0 if nparts == 2 else 1.05
    assert lost(phased) <= slack * lost(total) + 1e-9, (lost(phased), lost(total))


def test_phase_weights_are_checked():
    pos = _line(10)
    with pytest.raises(ValueError, match="weights"):
        recursive_coordinate_bisection(SerialCommunicator(), pos, 2, weights=np.ones((10, 2)) * -1)
    with pytest.raises(ValueError, match=r"expected \(10,\) or \(10, K\)"):
        recursive_coordinate_bisection(SerialCommunicator(), pos, 2, weights=np.ones((9, 2)))


@pytest.mark.mpi(min_size=2)
def test_parallel_phase_weights_cut_as_one_process_holding_them_all():
    """The ranks' histograms of each phase add up: P ranks with their own
    particles get the cut one process holding all of them gets."""
    comm = get_communicator()
    rng = np.random.default_rng(3)
    n = 4000
    pos = clustered(rng, n, 2)
    cols = np.c_[rng.random(n), (pos[:, 0] > 0.4) * 2.0]
    mine = np.arange(n) % comm.size == comm.rank
    par = recursive_coordinate_bisection(comm, pos[mine], 2, weights=cols[mine])
    one = recursive_coordinate_bisection(SerialCommunicator(), pos, 2, weights=cols,
                                         nparts=comm.size)
    problems = []
    if not (np.allclose(par.cut, one.cut, rtol=0, atol=1e-12)
            and np.array_equal(par.axis, one.axis)):
        problems.append(f"cuts {par.cut} against {one.cut}")
    if not np.allclose(par.part_weights, one.part_weights, rtol=1e-12):
        problems.append(f"part weights {par.part_weights} against {one.part_weights}")
    assert_all_ranks(comm, problems, "phase weights on ranks")
