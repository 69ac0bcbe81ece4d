"""Tests of the halo exchange (psph.parallel.halo through ParallelManager).

Completeness is checked by brute force against the gathered particle set:
every particle within the interaction radius of a local particle, by
minimum-image distance in periodic directions, must be on the rank at its
shifted position, with the right tag and no duplicate.
"""

import numpy as np
import pytest

from psph.base.particle_array import Ghost, Remote
from psph.base.utils import get_particle_array
from psph.parallel import manager as manager_module
from psph.parallel.communicator import SerialCommunicator, get_communicator
from psph.parallel.manager import ParallelManager
from psph.parallel.periodic import PeriodicBox, periodicity
from psph.parallel.testing import assert_all_ranks, halo_problems

AXES = "xyz"

CASES = [
    # dim, periodic axes, variable h
    (2, "", False),
    (2, "x", False),
    (2, "xy", True),
    (3, "", True),
    (3, "x", False),
    (3, "xy", True),
    (3, "xyz", False),
    (1, "x", True),
]
IDS = [f"{d}d-per{p or 'none'}-{'varh' if v else 'h'}" for d, p, v in CASES]


def value_of(gid, k=0.0):
    return 0.5 * gid + 1.0 + k


def make_fluid(comm, dim, var_h, n_total, seed=0):
    """This rank's share of ``n_total`` random particles in the unit box, with gids
    unique across ranks and property values that are functions of the gid."""
    r, P = comm.rank, comm.size
    rng = np.random.default_rng(seed + 17 * r)
    n = n_total // P + (1 if r < n_total % P else 0)
    pos = rng.random((n, 3))
    if dim < 3:
        pos[:, dim:] = 0.0
    spacing = (1.0 / n_total) ** (1.0 / dim)
    h = np.full(n, 1.3 * spacing)
    if var_h:
        h *= 0.7 + 0.6 * rng.random(n)
    gid = r * 1_000_000 + np.arange(n)
    pa = get_particle_array(name="fluid", x=pos[:, 0], y=pos[:, 1], z=pos[:, 2], h=h,
                            m=1.0, gid=gid,
                            sigma={"data": np.repeat(gid, 3) * 1.0, "stride": 3})
    pa.properties["rho"][:] = value_of(gid)
    pa.properties["u"][:] = gid
    rng_v = np.random.default_rng(99 + r)
    pa.properties["v"][:] = rng_v.normal(0.0, 1.0, n)  # used as a displacement field below
    return pa


def domain_for(periodic):
    return PeriodicBox(0.0, 1.0, 0.0, 1.0, 0.0, 1.0, "x" in periodic, "y" in periodic,
                       "z" in periodic)


def check(comm, pm, dim, props=("rho", "sigma", "u"), shrink=0.0):
    pa = pm.arrays["fluid"]
    per = periodicity(pm.domain, dim)
    problems = halo_problems(comm, pa, dim, pm.interaction_radius - shrink, per, props)
    assert_all_ranks(comm, problems, "halo")


def move(pm, dim, amount):
    """Displace every local particle by ``amount`` times a random unit-ish vector."""
    pa = pm.arrays["fluid"]
    n = pa.num_real_particles
    rng = np.random.default_rng(int(pa.properties["gid"][:n].sum()) % 1000)
    for ax in AXES[:dim]:
        pa.get(ax)[:n] += amount * rng.normal(0.0, 1.0, n)


@pytest.mark.mpi
@pytest.mark.parametrize("dim,periodic,var_h", CASES, ids=IDS)
def test_halo_complete_after_distribute_and_update(dim, periodic, var_h):
    comm = get_communicator()
    n_total = {1: 300, 2: 1200, 3: 1500}[dim]
    pa = make_fluid(comm, dim, var_h, n_total)
    pm = ParallelManager([pa], dim=dim, comm=comm, domain=domain_for(periodic))
    pm.distribute()
    check(comm, pm, dim)
    # Move far enough that particles cross subdomain and periodic boundaries.
    for _ in range(2):
        move(pm, dim, 0.05)
        pm.update()
        check(comm, pm, dim)
    stats = pm.stats
    n_ghost = comm.allreduce(stats["n_ghost"]["fluid"], "sum")
    n_remote = comm.allreduce(stats["n_remote"]["fluid"], "sum")
    assert_all_ranks(comm, [] if (n_ghost > 0) == bool(periodic) else
                     [f"{n_ghost} ghosts with periodic={periodic!r}"])
    assert_all_ranks(comm, [] if (n_remote > 0) == (comm.size > 1) else
                     [f"{n_remote} remote copies on {comm.size} ranks"])


@pytest.mark.mpi
@pytest.mark.parametrize("dim,periodic,var_h", [CASES[2], CASES[5]], ids=[IDS[2], IDS[5]])
def test_refresh_updates_copies_in_place(dim, periodic, var_h):
    comm = get_communicator()
    pa = make_fluid(comm, dim, var_h, 1200)
    pm = ParallelManager([pa], dim=dim, comm=comm, domain=domain_for(periodic))
    pm.distribute()
    n_before, version = pa.get_number_of_particles(), pa.version
    rho_arr, x_arr = pa.properties["rho"], pa.properties["x"]
    n = pa.num_real_particles
    pa.properties["rho"][:n] = value_of(pa.properties["gid"][:n], 7.0)
    pa.properties["sigma"].reshape(-1, 3)[:n] += 1.0
    step = 1e-7
    pa.properties["x"][:n] += step
    pm.refresh("fluid", ["rho", "x"])
    pm.refresh("fluid", ["sigma"])
    problems = []
    if pa.get_number_of_particles() != n_before or pa.version != version:
        problems.append("refresh resized or replaced the arrays")
    if pa.properties["rho"] is not rho_arr or pa.properties["x"] is not x_arr:
        problems.append("refresh replaced property arrays")
    assert_all_ranks(comm, problems, "refresh")
    # Values of the copies equal the owners' new ones; x moved with the shift.
    check(comm, pm, dim, props=("rho", "sigma"), shrink=2 * step)
    # u was not refreshed: copies keep the values they had.
    u_ok = np.array_equal(pa.properties["u"], pa.properties["gid"].astype(float))
    assert_all_ranks(comm, [] if u_ok else ["u of the copies changed"], "refresh")


@pytest.mark.mpi
def test_halo_props_limit_what_copies_get():
    comm = get_communicator()
    pa = make_fluid(comm, 2, False, 1000)
    pm = ParallelManager([pa], dim=2, comm=comm, domain=domain_for("x"),
                         halo_props={"fluid": ["rho"]})
    pm.distribute()
    check(comm, pm, 2, props=("rho", "h"))
    copies = slice(pa.num_real_particles, None)
    problems = []
    u, sigma = pa.properties["u"], pa.properties["sigma"].reshape(-1, 3)
    if np.any(u[copies] != 0.0) or np.any(sigma[copies] != 0.0):
        problems.append("copies got properties not in halo_props")
    if np.any(pa.u != pa.gid):  # the real particles
        problems.append("locals lost their values")
    assert_all_ranks(comm, problems, "halo_props")


@pytest.mark.mpi
def test_only_particles_near_other_boxes_are_sent():
    """Traffic scales with the surface: each copy sent is within r of its
    destination's box (after its periodic shift), and far fewer than the locals."""
    comm = get_communicator()
    pa = make_fluid(comm, 2, True, 4000)
    pm = ParallelManager([pa], dim=2, comm=comm, domain=domain_for("x"))
    pm.distribute()
    pat = pm.halo.patterns["fluid"]
    dec = pm.decomposition
    r = pm.interaction_radius
    pos = np.stack([pa.x, pa.y], axis=1)  # the real particles
    dest = np.repeat(np.arange(comm.size), pat.send_counts)
    p = pos[pat.send_idx] + pat.send_shift
    gap = np.maximum(np.maximum(dec.open_lo[dest] - p, p - dec.open_hi[dest]), 0.0)
    far = np.sqrt((gap ** 2).sum(axis=1)) > r * (1 + 1e-12)
    problems = []
    if far.any():
        problems.append(f"{far.sum()} copies sent to ranks more than r away")
    if not np.array_equal(pat.send_tag == Ghost, np.any(pat.send_shift != 0, axis=1)):
        problems.append("tags do not follow the shifts")
    if pat.n_sent > 0.5 * pa.num_real_particles:
        problems.append(f"sent {pat.n_sent} of {pa.num_real_particles} particles")
    assert_all_ranks(comm, problems, "halo volume")


@pytest.mark.mpi
def test_refresh_after_reorder_is_an_error():
    comm = get_communicator()
    pa = make_fluid(comm, 2, False, 600)
    pm = ParallelManager([pa], dim=2, comm=comm, domain=domain_for("xy"))
    pm.distribute()
    pa.add_property("extra")  # a new property keeps the halo valid
    pm.refresh("fluid", ["rho", "extra"])
    assert pm.halo.pattern_is_current(pa)
    n, ntot = pa.num_real_particles, pa.get_number_of_particles()
    order = np.concatenate([np.arange(n)[::-1], np.arange(n, ntot)])
    pa.reorder(order)
    # (n > 1 on every rank: a reversed order differs from the pattern's)
    assert not pm.halo.pattern_is_current(pa)
    with pytest.raises(RuntimeError, match="halo pattern of ParticleArray 'fluid' is out of date"):
        pm.refresh("fluid", ["rho"])
    with pytest.raises(KeyError, match="no particle array named 'water'"):
        pm.refresh("water", ["rho"])
    pm.update()  # rebuilding makes refresh usable again
    pm.refresh("fluid", ["rho"])
    check(comm, pm, 2)


@pytest.mark.mpi
def test_radius_larger_than_period_is_an_error():
    comm = get_communicator()
    pa = make_fluid(comm, 2, False, 200)
    pa.properties["h"][:] = 0.6
    pm = ParallelManager([pa], dim=2, comm=comm, domain=domain_for("y"))
    # (the manager refuses a period below two radii, as the serial DomainManager)
    with pytest.raises(ValueError, match=r"the periodic length in y \(1.0\) is shorter than "
                                         "twice the interaction radius"):
        pm.distribute()


# -- serial: one rank still makes periodic ghosts ----------------------------------
@pytest.mark.parametrize("dim,periodic", [(2, "x"), (2, "xy"), (3, "xyz")])
def test_serial_manager_makes_ghosts_and_refreshes(dim, periodic):
    comm = SerialCommunicator()
    pa = make_fluid(comm, dim, True, 800)
    pm = ParallelManager([pa], dim=dim, comm=comm, domain=domain_for(periodic))
    pm.distribute()
    assert pm.stats["n_remote"]["fluid"] == 0
    assert pm.stats["n_ghost"]["fluid"] > 0
    check(comm, pm, dim)
    move(pm, dim, 0.1)
    pm.update()
    check(comm, pm, dim)
    n = pa.num_real_particles
    pa.properties["rho"][:n] = value_of(pa.properties["gid"][:n], 3.0)
    pm.refresh("fluid", ["rho"])
    ghosts = pa.properties["tag"] == Ghost
    assert np.array_equal(pa.properties["rho"][ghosts], value_of(pa.properties["gid"][ghosts], 3.0))
    assert not np.any(pa.properties["tag"] == Remote)
    lo, hi = pm.local_box
    k = len(periodic)  # the periodic axes come first here
    assert np.all(lo[:k] == 0.0) and np.all(hi[:k] == 1.0)
    assert np.all(lo[k:] > 0.0) and np.all(hi[k:] < 1.0)  # the particles' extent


@pytest.fixture(params=["flags with the refresh", "allreduce then refresh"])
def skin_test_path(request, monkeypatch):
    """Both ways of the halo skin's test: its flags in the refresh's own
    exchange (up to FLAGS_WITH_REFRESH_MAX_RANKS ranks) or an allreduce first."""
    if request.param == "allreduce then refresh":
        monkeypatch.setattr(manager_module, "FLAGS_WITH_REFRESH_MAX_RANKS", 1)
    return request.param


@pytest.mark.mpi
@pytest.mark.parametrize("dim,periodic,var_h", [(2, "xy", True), (3, "x", False)],
                         ids=["2d-perxy-varh", "3d-perx-h"])
def test_halo_with_skin_is_kept_while_valid_and_complete(dim, periodic, var_h,
                                                         skin_test_path):
    """With a skin, small moves only refresh the kept halo, large moves (or a
    crossed periodic boundary) rebuild it; after either every neighbour is there
    with current values."""
    comm = get_communicator()
    n_total = {2: 1200, 3: 1500}[dim]
    pa = make_fluid(comm, dim, var_h, n_total)
    pm = ParallelManager([pa], dim=dim, comm=comm, domain=domain_for(periodic), skin=0.3)
    pm.distribute()
    check(comm, pm, dim)
    built = pm.n_rebuilds
    tiny = 0.02 * pm.interaction_radius  # far below half the skin
    pa.x[:] = np.clip(pa.x, 0.05, 0.95)  # the real particles
    pm.follow()  # rebuild after the clip (a big move for some)
    built = pm.n_rebuilds
    for k in range(3):
        n = pa.num_real_particles
        pa.get("x")[:n] += tiny / 2 ** 0.5 * (1 if k % 2 == 0 else -1)
        pa.properties["rho"][:n] += 1.0  # a value change the refresh must carry
        pm.update()
        check(comm, pm, dim, props=("rho", "u"))
    assert pm.n_rebuilds == built, "small moves should reuse the halo"
    move(pm, dim, 0.05)  # far more than the skin allows
    pm.update()
    check(comm, pm, dim, props=("rho", "u"))
    assert pm.n_rebuilds == built + 1


@pytest.mark.mpi
def test_skin_verdict_is_every_ranks_when_only_one_rank_needs_new_halos(skin_test_path):
    """One rank alone moves a particle past half the skin, or alone removes a
    particle (its patterns no longer fit): every rank builds the halos anew,
    nobody waits, and the halos are complete; while nobody needs it, the
    refresh carries the new values."""
    comm = get_communicator()
    pa = make_fluid(comm, 2, False, 1200)
    pm = ParallelManager([pa], dim=2, comm=comm, domain=domain_for("x"), skin=0.3)
    pm.distribute()
    built = pm.n_rebuilds
    last = comm.size - 1
    n = pa.num_real_particles
    pa.properties["rho"][:n] += 2.0
    pm.follow()
    check(comm, pm, 2, props=("rho", "u"))
    assert pm.n_rebuilds == built
    if comm.rank == last and n:
        pa.get("y")[0] += 0.4 * pm.interaction_radius  # past half the skin (0.15)
    pm.follow()
    check(comm, pm, 2, props=("rho", "u"))
    assert pm.n_rebuilds == built + 1
    if comm.rank == last and pa.num_real_particles:
        pa.remove_particles(np.array([0]))
    pa.properties["rho"][:pa.num_real_particles] += 1.0
    pm.follow()
    check(comm, pm, 2, props=("rho", "u"))
    assert pm.n_rebuilds == built + 2


def test_refresh_plan_header_reaches_every_rank_block():
    """A header is written at the start of every rank's block, before that
    block's copies, and read back per rank (serial: one block, to itself)."""
    from psph.parallel.refresh import RefreshPlan

    comm = SerialCommunicator()
    pa = make_fluid(comm, 2, False, 200)
    pm = ParallelManager([pa], dim=2, comm=comm, domain=domain_for("xy"))
    pm.distribute()
    pat = pm.halo.patterns["fluid"]
    plan = RefreshPlan([(pa, pat, ("rho",))], 1, 2, header_bytes=16)
    assert plan.send_layout[0] == [16 + 8 * pat.n_sent]
    plan.pack()
    plan.write_header(np.array([3.0, -1.5]))
    plan.recvbuf[:] = plan.sendbuf
    assert plan.read_headers().tolist() == [[3.0, -1.5]]
    pa.properties["rho"][pat.n_local:] = 0.0
    plan.unpack()
    n = pa.num_real_particles
    assert np.array_equal(pa.properties["rho"][n:], value_of(pa.properties["gid"][n:]))
    with pytest.raises(ValueError, match="a header of 8 bytes for a layout of 16"):
        plan.write_header(np.zeros(1))


def test_skin_scan_measures_the_largest_displacement():
    """The largest move since the reference, two particles at a time and the
    odd one: a NaN or the largest move anywhere is found; beyond n nothing
    is read."""
    from psph.base._motion import skin_scan

    def moved(cur, ref, n):
        out = np.empty(3)
        dim = len(cur)
        skin_scan([cur], [ref], [None], np.array([n], dtype=np.int64),
                  ((False,) * dim, [0.0] * dim, [1.0] * dim), out)
        assert out[0] == 0.0 and out[2] == -np.inf
        return out[1]

    rng = np.random.default_rng(8)
    for dim in (1, 2, 3):
        ref = [rng.random(50) for _ in range(dim)]
        cur = [c + 0.01 * rng.standard_normal(50) for c in ref]
        want = np.max(sum((c[:40] - r[:40]) ** 2 for c, r in zip(cur, ref)))
        assert moved(cur, ref, 40) == pytest.approx(np.sqrt(want), rel=1e-14)
    assert moved([np.zeros(3)], [np.zeros(3)], 0) == 0.0
    assert moved([np.array([0.0, np.nan]), np.zeros(2)], [np.zeros(2), np.zeros(2)],
                 2) == np.inf
    for n in (3, 4, 7):
        for i in range(n):
            far = np.zeros(n + 1)
            far[n] = 9.0  # (past n: not read)
            far[i] = 2.0
            assert moved([far], [np.zeros(n + 1)], n) == 2.0
            far[i] = np.nan
            assert moved([far], [np.zeros(n + 1)], n) == np.inf


@pytest.mark.mpi
def test_refresh_after_a_property_changes_type():
    """A property dropped and added again with another type and stride is
    refreshed with its new layout (the refresh layout is cached)."""
    comm = get_communicator()
    pa = make_fluid(comm, 2, False, 800)
    pm = ParallelManager([pa], dim=2, comm=comm, domain=domain_for("x"))
    pm.distribute()
    pm.refresh("fluid", ["sigma"])  # stride 3, float64: the layout is cached
    pa.remove_property("sigma")
    pa.add_property("sigma", type="int")
    n = pa.num_real_particles
    pa.sigma[:n] = (pa.gid[:n] % 13).astype(pa.sigma.dtype)
    pm.refresh("fluid", ["sigma"])
    copies = slice(n, None)
    ok = np.array_equal(pa.properties["sigma"][copies], pa.properties["gid"][copies] % 13)
    assert_all_ranks(comm, [] if ok else ["copies of the re-typed property are wrong"],
                     "re-typed refresh")


@pytest.mark.mpi
def test_attributes_are_the_real_particles_with_copies():
    """``pa.x`` is a view of the real particles, as PySPH's, while other ranks'
    copies and periodic ghosts follow them; writes go to the real particles."""
    comm = get_communicator()
    pa = make_fluid(comm, 2, False, 800)
    pm = ParallelManager([pa], dim=2, comm=comm, domain=domain_for("xy"))
    pm.distribute()
    props, n = pa.properties, pa.num_real_particles
    tag = props["tag"]
    problems = []
    n_remote = comm.allreduce(int(np.count_nonzero(tag == Remote)), "sum")
    n_ghost = comm.allreduce(int(np.count_nonzero(tag == Ghost)), "sum")
    if (n_remote > 0) != (comm.size > 1) or n_ghost == 0:
        problems.append(f"{n_remote} remote copies and {n_ghost} ghosts to check")
    if pa.x.size != n or pa.sigma.size != 3 * n or not np.array_equal(pa.x, pa.get("x")):
        problems.append("pa.x or pa.sigma is not the real particles")
    copies = props["rho"][n:].copy()
    pa.rho[:] = -1.0  # through the view
    pa.sigma.reshape(-1, 3)[:, 1] = -2.0
    if np.any(props["rho"][:n] != -1.0) or np.any(props["sigma"][1:3 * n:3] != -2.0):
        problems.append("writes through pa.rho / pa.sigma did not reach the real particles")
    pa.u = 3.0
    pa.v = np.arange(n)
    if np.any(props["u"][:n] != 3.0) or not np.array_equal(props["v"][:n], np.arange(n)):
        problems.append("assignment of a scalar or one value per real particle")
    if not np.array_equal(props["rho"][n:], copies):
        problems.append("writes to the real particles changed the copies")
    pm.refresh("fluid", ["rho"])  # the copies follow their owners
    if np.any(props["rho"] != -1.0):
        problems.append("refresh did not carry the new rho to the copies")
    assert_all_ranks(comm, problems, "pa.x")


@pytest.mark.parametrize("dtype, stride", [(np.float64, 1), (np.int32, 1), (np.float64, 3),
                                           (np.int16, 1), (np.uint8, 1)])
def test_pack_fields_gathers_every_width(dtype, stride):
    """The refresh's compiled gather, for the widths it copies with a fixed
    size (8 and 4 bytes) and the others (a run-time width), with and
    without a periodic shift on a coordinate; unpacking scatters it back."""
    from psph.parallel._pack import pack_fields, unpack_fields

    rng = np.random.default_rng(3)
    n, idx = 50, np.array([7, 0, 49, 3, 3, 21], dtype=np.int64)
    values = (rng.random(n * stride) * 100).astype(dtype)
    coord = rng.random(n)
    shift = rng.random((idx.size, 2))
    width = stride * values.itemsize
    # (field, offset, start, count, width, axis): idx[1:5] of values, then
    # the coordinate of idx[0:6] with shift[:, 1], after a 3-byte gap
    table = np.array([[0, 0, 1, 4, width, -1],
                      [1, 4 * width + 3, 0, 6, 8, 1]], dtype=np.int64)
    out = np.zeros(4 * width + 3 + 48, dtype=np.uint8)
    pack_fields([values, coord], table, idx, shift, out)
    got = np.frombuffer(out[:4 * width].tobytes(), dtype=dtype).reshape(4, stride)
    np.testing.assert_array_equal(got, values.reshape(n, stride)[idx[1:5]])
    np.testing.assert_array_equal(np.frombuffer(out[4 * width + 3:].tobytes()),
                                  coord[idx] + shift[:, 1])
    copies = np.zeros(10 * stride, dtype=dtype)
    unpack_fields([copies], np.array([[0, 0, 2, 4, width]], dtype=np.int64), out, 3)
    np.testing.assert_array_equal(copies.reshape(10, stride)[5:9],
                                  values.reshape(n, stride)[idx[1:5]])


@pytest.mark.mpi
def test_a_repeated_refresh_checks_its_arrays_once():
    """A refresh repeated with unchanged arrays reuses the checks and layout
    of the first (one refresh of the Adami walls every evaluation); a
    property added (a new array version) has them made again, and the
    copies still get the new values."""
    comm = get_communicator()
    pa = make_fluid(comm, 2, False, 800)
    pm = ParallelManager([pa], dim=2, comm=comm, domain=domain_for("x"))
    pm.distribute()
    halo = pm.halo
    checks = []
    entries = halo._entries
    halo._entries = lambda items: (checks.append(1), entries(items))[1]
    n = pa.num_real_particles
    for k in range(3):
        pa.properties["rho"][:n] = value_of(pa.properties["gid"][:n], 3.0 + k)
        pm.refresh_all({"fluid": ["rho"]})
    first = len(checks)
    pa.add_property("extra")
    pa.properties["rho"][:n] = value_of(pa.properties["gid"][:n], 9.0)
    pm.refresh_all({"fluid": ["rho"]})
    assert_all_ranks(comm, [] if (first, len(checks)) == (1, 2) else
                     [f"checks made {first} times in 3 refreshes, {len(checks)} in 4"],
                     "repeated refresh")
    check(comm, pm, 2, props=("rho",))
    # Arrays replaced again and again without a new exchange: the kept
    # layouts stay few (each holds a receive buffer), and the copies right.
    for k in range(40):
        pa.add_property(f"extra{k}")
        pm.refresh_all({"fluid": ["rho"]})
    kept = len(halo._recent)
    assert_all_ranks(comm, [] if kept <= 16 else [f"{kept} refresh layouts kept"],
                     "kept layouts")
    check(comm, pm, 2, props=("rho",))


def test_skin_scan_gives_the_flags_of_the_motion_and_h_scans():
    """One compiled pass over every array gives what numpy gives array by
    array: the largest move (the same sums in the same order, so the same
    value), a coordinate outside the periodic box or an h that is not
    finite as bad, and the largest h."""
    from psph.base._motion import skin_scan

    rng = np.random.default_rng(21)

    def flags(arrays, periodic):
        out = np.full(3, 7.0)
        skin_scan([a[0] for a in arrays], [a[1] for a in arrays], [a[2] for a in arrays],
                  np.array([a[3] for a in arrays], dtype=np.int64), periodic, out)
        return out

    def expected(arrays, periodic):
        axes, plo, phi = periodic
        bad, d2max, hmax = False, 0.0, -np.inf
        for cur, ref, h, n in arrays:
            if not n:
                continue
            d2 = sum((c[:n] - r[:n]) * (c[:n] - r[:n]) for c, r in zip(cur, ref))
            d2max = np.inf if np.isnan(d2).any() else max(d2max, float(d2.max()))
            bad |= any(p and bool(((cur[d][:n] < plo[d]) | (cur[d][:n] >= phi[d])).any())
                       for d, p in enumerate(axes))
            if h is not None:
                finite = bool(np.isfinite(h[:n]).all())
                bad |= not finite
                hmax = max(hmax, float(h[:n].max())) if finite else hmax
        return [1.0 if bad else 0.0, d2max ** 0.5, hmax]

    for dim in (1, 2, 3):
        periodic = ((True,) + (False,) * (dim - 1), [0.0] * dim, [1.0] * dim)
        for sizes in ([7], [40, 0, 13], [1, 2, 3, 4]):
            arrays = []
            for m in sizes:
                ref = [rng.random(m + 3) * 0.8 + 0.1 for _ in range(dim)]
                cur = [r + 0.01 * rng.standard_normal(m + 3) for r in ref]
                h = 0.05 + 0.01 * rng.random(m + 3)
                arrays.append((cur, ref, h, m))
            got, want = flags(arrays, periodic), expected(arrays, periodic)
            assert got[0] == want[0] == 0.0 and got[1] == want[1]
            assert got[2] == want[2] or (not sum(sizes) and got[2] == -np.inf)
            # each kind of trouble at each place of the longest array, both
            # in the two-at-a-time loop and the last particle
            k = int(np.argmax(sizes))
            cur, ref, h, m = arrays[k]
            for i in (0, m - 2, m - 1):
                for what in ("nan x", "below", "above", "nan h", "inf h", "moved"):
                    c2, h2 = [c.copy() for c in cur], h.copy()
                    if what == "nan x":
                        c2[dim - 1][i] = np.nan
                    elif what == "below":
                        c2[0][i] = -1e-9
                    elif what == "above":
                        c2[0][i] = 1.0
                    elif what == "nan h":
                        h2[i] = np.nan
                    elif what == "inf h":
                        h2[i] = np.inf
                    else:
                        c2[dim - 1][i] += 0.5
                    trial = list(arrays)
                    trial[k] = (c2, ref, h2, m)
                    got, want = flags(trial, periodic), expected(trial, periodic)
                    assert got[0] == want[0] and got[1] == want[1], (dim, sizes, i, what)
                    if not want[0]:
                        assert got[2] == want[2]
    # h may be missing; no arrays at all; beyond n nothing is read
    cur, ref = [np.array([0.5, 0.5, np.nan])], [np.array([0.5, 0.25, 0.0])]
    assert flags([(cur, ref, None, 2)], ((False,), [0.0], [1.0])).tolist() == [0.0, 0.25,
                                                                                -np.inf]
    assert flags([], ((False,), [0.0], [1.0])).tolist() == [0.0, 0.0, -np.inf]
    with pytest.raises(ValueError, match="an array of 2 items for n = 3"):
        flags([(cur, ref, np.zeros(2), 3)], ((False,), [0.0], [1.0]))
    with pytest.raises(ValueError, match="array 0 has 1 coordinates"):
        flags([(cur, ref, None, 2)], ((False, False), [0.0] * 2, [1.0] * 2))


def test_refresh_plan_header_max_is_the_largest_of_every_ranks_header():
    """The compiled header writer and the largest header, value by value,
    as read_headers().max(axis=0) gives it (a NaN wins, as in numpy)."""
    from psph.parallel._pack import header_max, put_header

    starts = np.array([0, 40, 64], dtype=np.int64)
    buf = np.zeros(100, dtype=np.uint8)
    rows = np.array([[0.0, 2.5, -np.inf], [1.0, -3.0, 0.5], [0.0, 2.0, np.inf]])
    for s, row in zip(starts, rows):
        buf[s:s + 24] = row.view(np.uint8)
    out = np.empty(3)
    header_max(buf, starts, out)
    assert out.tolist() == rows.max(axis=0).tolist()
    rows[1, 1] = np.nan
    buf[40:64] = rows[1].view(np.uint8)
    header_max(buf, starts, out)
    assert np.array_equal(out, rows.max(axis=0), equal_nan=True)
    sendbuf = np.zeros(100, dtype=np.uint8)
    put_header(sendbuf, starts, rows[0].view(np.uint8))
    for s in starts:
        assert np.array_equal(sendbuf[s:s + 24], rows[0].view(np.uint8))
    assert not sendbuf[24:40].any()
    with pytest.raises(IndexError, match="runs past the buffer"):
        header_max(buf, np.array([80], dtype=np.int64), out)
    with pytest.raises(IndexError, match="runs past the buffer"):
        put_header(sendbuf, np.array([90], dtype=np.int64), rows[0].view(np.uint8))
