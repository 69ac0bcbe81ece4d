"""Tests of migration and rebalancing: every particle exactly once, values follow gids."""

import logging

import numpy as np
import pytest

from psph.base.utils import get_particle_array
from psph.parallel.communicator import SerialCommunicator, get_communicator
from psph.parallel.decomposition import recursive_coordinate_bisection
from psph.parallel.load_balance import LoadBalancer, imbalance
from psph.parallel.manager import ParallelManager
from psph.parallel.migration import migrate, positions
from psph.parallel.testing import assert_all_ranks


def make_array(comm, n, rng, name="fluid", gid_base=None, spread=1.0):
    pos = rng.random((n, 2)) * spread
    gid = np.arange(n) if gid_base is None else gid_base + np.arange(n)
    pa = get_particle_array(
        name=name, x=pos[:, 0], y=pos[:, 1], h=0.02, m=1.0, gid=gid,
        sigma={"data": np.repeat(gid, 4) * 1.0 + np.tile(np.arange(4), n), "stride": 4},
        flag={"data": (gid % 7).astype(np.int32), "type": "int"},
        big={"data": gid * 3, "type": "long"},
        f32={"data": gid * 0.5, "type": "float"})
    pa.properties["rho"][:] = 2.0 * gid + 1.0
    return pa


def values_problems(pa):
    """Every property of every local particle is the function of its gid it started as."""
    n = pa.num_real_particles
    g = pa.properties["gid"][:n]
    problems = []
    want = {
        "rho": 2.0 * g + 1.0,
        "sigma": (np.repeat(g, 4) * 1.0 + np.tile(np.arange(4), n)),
        "flag": (g % 7).astype(np.int32),
        "big": g * 3,
        "f32": (g * 0.5).astype(np.float32),
    }
    for p, w in want.items():
        got = pa.get(p)[:w.size]
        if got.dtype != pa.get(p).dtype or not np.array_equal(got, w):
            problems.append(f"{p} does not follow the gid")
    return problems


def census(comm, pa):
    """(count, sorted gids) of the real particles over all ranks."""
    gids = comm.allgather(pa.properties["gid"][:pa.num_real_particles].copy())
    allg = np.sort(np.concatenate(gids))
    return allg.size, allg


def migrated_problems(comm, pa, dec, before):
    """What is wrong after a migration: the set of particles (against
    ``before``, a :func:`census`), values, owners, pid and tag."""
    count1, gids1 = census(comm, pa)
    problems = values_problems(pa)
    if count1 != before[0] or not np.array_equal(gids1, before[1]):
        problems.append("the set of particles changed")
    owner = dec.owner_of(positions(pa, 2))
    if np.any(owner != comm.rank):
        problems.append(f"{np.count_nonzero(owner != comm.rank)} particles are not on "
                        "their owner")
    if np.any(pa.properties["pid"] != comm.rank) or np.any(pa.properties["tag"] != 0):
        problems.append("pid/tag not set")
    return problems


@pytest.mark.mpi
def test_migrate_moves_each_particle_to_its_owner_once():
    comm = get_communicator()
    r = comm.rank
    rng = np.random.default_rng(5 + r)
    pa = make_array(comm, 400 + 150 * r, rng, gid_base=10_000 * r)
    count0, gids0 = census(comm, pa)
    dec = recursive_coordinate_bisection(comm, positions(pa, 2), 2)
    moved = migrate(comm, [pa], dec)
    problems = migrated_problems(comm, pa, dec, (count0, gids0))
    sent = comm.allreduce(moved["fluid"][0], "sum")
    received = comm.allreduce(moved["fluid"][1], "sum")
    if sent != received or (comm.size > 1 and sent == 0):
        problems.append(f"sent {sent}, received {received}")
    assert_all_ranks(comm, problems, "migrate")


@pytest.mark.mpi
def test_distribute_makes_colliding_gids_unique():
    comm = get_communicator()
    r = comm.rank
    rng = np.random.default_rng(7 + r)
    pa = make_array(comm, 300, rng)  # every rank uses gids 0..299
    before = comm.allgather((pa.properties["x"].copy(), pa.properties["gid"].copy()))
    pm = ParallelManager([pa], dim=2, comm=comm)
    pm.distribute()
    count, gids = census(comm, pa)
    problems = []
    if count != 300 * comm.size or np.unique(gids).size != count:
        problems.append(f"{count} particles, {np.unique(gids).size} distinct gids")
    # The offset is each lower rank's span: rank q's particle i has gid 300 q + i.
    want = {float(x): 300 * q + int(g) for q, (xs, gs) in enumerate(before)
            for x, g in zip(xs, gs)}
    n = pa.num_real_particles
    if any(want[float(x)] != int(g) for x, g in zip(pa.x[:n], pa.gid[:n])):
        problems.append("gids were not offset by the lower ranks' spans")
    assert_all_ranks(comm, problems, "distribute gids")


@pytest.mark.mpi
def test_distribute_keeps_gids_of_particles_made_on_rank_0():
    comm = get_communicator()
    rng = np.random.default_rng(11)
    n = 1000 if comm.rank == 0 else 0
    # gids with gaps, as a restart file may have after particles were removed.
    pa = make_array(comm, n, rng)
    if n:
        pa.properties["gid"][:] = 5 * np.arange(n) + 3
        pa.properties["rho"][:] = 2.0 * pa.properties["gid"] + 1.0
        pa.get("big")[:] = pa.properties["gid"] * 3
        pa.get("flag")[:] = pa.properties["gid"] % 7
        pa.get("f32")[:] = pa.properties["gid"] * 0.5
        gid = pa.properties["gid"]
        pa.properties["sigma"][:] = np.repeat(gid, 4) * 1.0 + np.tile(np.arange(4), n)
    pm = ParallelManager([pa], dim=2, comm=comm)
    pm.distribute()
    count, gids = census(comm, pa)
    problems = values_problems(pa)
    if count != 1000 or not np.array_equal(gids, 5 * np.arange(1000) + 3):
        problems.append("gids changed")
    if pm.stats["imbalance"] > 0.02:
        problems.append(f"imbalance {pm.stats['imbalance']}")
    assert_all_ranks(comm, problems, "distribute from rank 0")


@pytest.mark.mpi
def test_update_migrates_and_rebalances(caplog):
    comm = get_communicator()
    r = comm.rank
    rng = np.random.default_rng(13 + r)
    pa = make_array(comm, 600, rng, gid_base=10_000 * r)
    pm = ParallelManager([pa], dim=2, comm=comm, lb_threshold=0.1)
    pm.distribute()
    count0, gids0 = census(comm, pa)
    problems = []
    # A small move: migration only, balance stays.
    n = pa.num_real_particles
    pa.properties["x"][:n] += 0.01
    pm.update()
    if pm.stats["n_rebalances"] != 0:
        problems.append("rebalanced after a small move")
    # Squeeze everything towards one corner: far from balanced until rebalanced.
    n = pa.num_real_particles
    pa.properties["x"][:n] = 0.1 * pa.properties["x"][:n] ** 3
    pa.properties["y"][:n] = 0.1 * pa.properties["y"][:n] ** 3
    with caplog.at_level(logging.DEBUG, logger="psph.parallel"):
        pm.update()
    count1, gids1 = census(comm, pa)
    problems += values_problems(pa)
    if count1 != count0 or not np.array_equal(gids1, gids0):
        problems.append("the set of particles changed")
    if comm.size > 1:
        if pm.stats["n_rebalances"] != 1:
            problems.append(f"{pm.stats['n_rebalances']} rebalances, expected 1")
        after = imbalance(comm, pa.num_real_particles)
        if after > 0.05:
            problems.append(f"imbalance {after} after rebalancing")
        if r == 0 and not any(rec.levelno == logging.INFO and "rebalanced" in rec.message
                              for rec in caplog.records):
            problems.append("no info log of the rebalance")
    if r == 0 and not any(rec.levelno == logging.DEBUG and "load imbalance" in rec.message
                          for rec in caplog.records):
        problems.append("no debug log of the imbalance check")
    owner = pm.decomposition.owner_of(positions(pa, 2))
    if np.any(owner != r):
        problems.append("particles off their owner after update")
    assert_all_ranks(comm, problems, "update")


@pytest.mark.mpi
def test_imbalance_and_measured_cost():
    comm = get_communicator()
    P, r = comm.size, comm.rank
    value = imbalance(comm, r + 1)
    want = P / ((P + 1) / 2) - 1
    problems = [] if abs(value - want) < 1e-12 else [f"imbalance {value}, expected {want}"]
    lb = LoadBalancer(comm, threshold=0.1)
    due = lb.check(r + 1)
    if due != (want > 0.1):
        problems.append("check() decided wrongly")
    # A measured cost drives the rebalance: rank 0 claims to be slow.
    rng = np.random.default_rng(3 + r)
    pa = make_array(comm, 500, rng, gid_base=10_000 * r)
    pm = ParallelManager([pa], dim=2, comm=comm)
    pm.distribute()
    n_before = pa.num_real_particles
    cost = 3.0 * n_before if r == 0 else float(n_before)
    if pm.balancer.check(cost):
        pm.rebalance(cost=cost)
    n_after = comm.allgather(pa.num_real_particles)
    if P > 1 and not (n_after[0] < 0.6 * max(n_after[1:])):
        problems.append(f"slow rank 0 kept {n_after}")
    assert_all_ranks(comm, problems, "load balance")


def test_load_balancer_serial():
    lb = LoadBalancer(SerialCommunicator(), threshold=0.1)
    assert lb.check(123) is False and lb.last_imbalance == 0.0
    with pytest.raises(ValueError, match="threshold must be >= 0"):
        LoadBalancer(SerialCommunicator(), threshold=-1)


@pytest.mark.mpi
def test_threshold_override_for_one_check():
    comm = get_communicator()
    P, r = comm.size, comm.rank
    lb = LoadBalancer(comm, threshold=0.5)
    load = 1.0 + 0.1 * (r == 0)  # imbalance 0.1 * (P - 1) / (P + 0.1)... small
    value = imbalance(comm, load)
    problems = []
    if P > 1 and not 0 < value < 0.5:
        problems.append(f"imbalance {value}")
    if lb.check(load):
        problems.append("due under the balancer's threshold")
    if P > 1 and not lb.check(load, threshold=0.01):
        problems.append("not due under a lower threshold for this check")
    if lb.threshold != 0.5:
        problems.append("the override changed the balancer")
    assert_all_ranks(comm, problems, "threshold override")


@pytest.mark.mpi
def test_update_with_particle_weights_balances_them():
    """Per-particle weights (10x on the left fifth) given to rebalance(): the
    bisection equalises their sums over ranks, not the counts."""
    comm = get_communicator()
    P, r = comm.size, comm.rank
    rng = np.random.default_rng(40 + r)
    pa = make_array(comm, 3000, rng, gid_base=100_000 * r)
    pa.properties["x"][:] *= 3.0  # long in x: the cuts are in x
    pm = ParallelManager([pa], dim=2, comm=comm)
    pm.distribute()

    def weights_now():
        n = pa.num_real_particles
        return np.where(pa.properties["x"][:n] < 0.6, 10.0, 1.0)

    problems = []
    with pytest.raises(ValueError, match="weights of ParticleArray 'fluid' have shape"):
        pm.rebalance(weights={"fluid": np.ones(pa.num_real_particles + 1)})
    with pytest.raises(ValueError, match="'fluid' must be finite and non-negative"):
        pm.rebalance(weights={"fluid": -np.ones(pa.num_real_particles)})
    pm.rebalance(weights={"fluid": weights_now()})
    loads = np.array(comm.allgather(float(weights_now().sum())))
    counts = np.array(comm.allgather(pa.num_real_particles))
    if loads.max() / loads.mean() - 1 > 0.05:
        problems.append(f"weighted loads {loads}")
    if P > 1 and counts.max() / counts.mean() - 1 < 0.2:
        problems.append(f"counts {counts} look balanced by count, not weight")
    gids = np.concatenate(comm.allgather(pa.properties["gid"][:pa.num_real_particles]))
    if gids.size != 3000 * P or np.unique(gids).size != gids.size:
        problems.append("particles lost or duplicated")
    problems += values_problems(pa)
    # Below the threshold the balancer asks for nothing.
    before = pa.properties["gid"][:pa.num_real_particles].copy()
    if pm.balancer.check(float(weights_now().sum())):
        problems.append("a balanced load was found due")
    # Once the balancer balances by cost, a plain update (halos rebuilt)
    # must not rebalance by count, undoing the balance by cost.
    pm.use_cost_model(lambda: {"fluid": weights_now()})
    pm.follow()  # (a no-op move, but a full rebuild)
    pm._built = None
    pm.update()
    if not np.array_equal(np.sort(before), np.sort(pa.properties["gid"][:pa.num_real_particles])):
        problems.append("a plain update rebalanced the cost-balanced ranks by count")
    assert_all_ranks(comm, problems, "particle weights")


@pytest.mark.mpi
def test_migration_moves_records_in_bounded_pieces():
    # A rebalance can move a large share of a rank's particles; the records
    # travel in rounds, so no rank packs or receives more than a piece.
    comm = get_communicator()
    r = comm.rank
    rng = np.random.default_rng(11 + r)
    pa = make_array(comm, 300 + 200 * r, rng, gid_base=10_000 * r)
    # Rank r's extra particles lie where the next rank's will be: some ranks
    # then receive ahead of sending (arrivals wait past the end for a round).
    extra = make_array(comm, 250, rng, gid_base=10_000 * r + 5_000)
    extra.properties["x"][:] = (r + 1) % comm.size / comm.size + 0.1 * rng.random(250)
    pa.append_parray(extra)
    count0, gids0 = census(comm, pa)
    dec = recursive_coordinate_bisection(comm, positions(pa, 2), 2)
    from psph.parallel.packing import record_dtype
    item = record_dtype(pa, pa.properties).itemsize
    piece = 7 * item * (comm.size - 1)
    largest = [0, 0, 0]  # bytes sent, received, calls
    plain = comm.alltoallv_flat

    def recording(buf, sendcounts, recvcounts=None):
        got, counts = plain(buf, sendcounts, recvcounts)
        if buf.dtype == np.uint8:
            largest[0] = max(largest[0], int(buf.size))
            largest[1] = max(largest[1], int(got.size))
            largest[2] += 1
        return got, counts
    comm.alltoallv_flat = recording
    try:
        moved = migrate(comm, [pa], dec, piece_bytes=piece)
    finally:
        del comm.alltoallv_flat
    problems = migrated_problems(comm, pa, dec, (count0, gids0))
    if largest[0] > piece or largest[1] > piece:
        problems.append(f"sent {largest[0]} and received {largest[1]} bytes at once; "
                        f"the piece is {piece}")
    if comm.size > 1 and (largest[2] < 3 or moved["fluid"] == (0, 0)):
        problems.append(f"{largest[2]} rounds for {moved['fluid']} sent and received")
    assert_all_ranks(comm, problems, "migrate in pieces")
