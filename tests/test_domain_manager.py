"""Tests of the periodic DomainManager with LinkedListNNPS (minimum-image brute force)."""

import numpy as np
import pytest

from psph.base.nnps import DomainManager, LinkedListNNPS
from psph.base.utils import get_particle_array

AXES = "xyz"
RS = 2.0


def make_array(name, pos, h, **extra):
    pos = np.asarray(pos, dtype=float)
    props = {AXES[d]: pos[:, d] for d in range(pos.shape[1])}
    props["h"] = np.broadcast_to(np.asarray(h, dtype=float), (pos.shape[0],)).copy()
    props.update(extra)
    return get_particle_array(name=name, **props)


def box_kwargs(lo, hi, periodic):
    kw = {}
    for d, a in enumerate(AXES):
        kw[f"{a}min"], kw[f"{a}max"] = lo[d], hi[d]
        kw[f"periodic_in_{a}"] = periodic[d]
    return kw


def min_image_gids(dst, i, src, dim, lo, hi, periodic):
    """gids of the real particles of src within the radius of particle i of dst,
    with minimum-image distances along the periodic directions."""
    real = np.flatnonzero(src.properties["tag"] != 2)
    d2 = np.zeros(real.size)
    for d in range(dim):
        a = AXES[d]
        diff = dst.properties[a][i] - src.properties[a][real]
        if periodic[d]:
            length = hi[d] - lo[d]
            diff = diff - length * np.round(diff / length)
        d2 = d2 + diff * diff
    r = RS * np.maximum(dst.properties["h"][i], src.properties["h"][real])
    return set(src.properties["gid"][real[d2 < r * r]].tolist())


def found_gids(nnps, s, src, d, i):
    nbrs = nnps.get_neighbors(s, d, i)
    gids = src.properties["gid"][nbrs].tolist()
    assert len(gids) == len(set(gids)), "a particle was found through two images"
    return set(gids)


def scene(dim, periodic, seed, with_remote=True):
    """Two arrays in the unit box: fluid (variable h, some remote particles),
    and a coarser wall array."""
    rng = np.random.default_rng(seed)
    n = {1: 60, 2: 300, 3: 500}[dim]
    fluid_h = 0.04 * (1.0 + rng.random(n))
    tag = np.zeros(n, dtype=np.int32)
    if with_remote:
        tag[rng.choice(n, n // 5, replace=False)] = 1
    fluid = make_array("fluid", rng.random((n, dim)), fluid_h, tag=tag)
    wall = make_array("wall", rng.random((n // 3, dim)), 0.06)
    fluid.add_property("vel", stride=3, data=rng.random(3 * n))
    lo, hi = [0.0] * 3, [1.0] * 3
    dm = DomainManager(**box_kwargs(lo, hi, periodic))
    return fluid, wall, dm, lo, hi


CASES = [
    (1, (True, False, False)),
    (2, (True, False, False)),
    (2, (True, True, False)),
    (3, (True, True, True)),
    (3, (False, True, False)),
]
IDS = ["1d-x", "2d-x", "2d-xy", "3d-xyz", "3d-y"]


@pytest.mark.parametrize("dim,periodic", CASES, ids=IDS)
def test_periodic_neighbours_match_minimum_image(dim, periodic):
    fluid, wall, dm, lo, hi = scene(dim, periodic, seed=dim)
    arrays = [fluid, wall]
    nnps = LinkedListNNPS(dim, arrays, radius_scale=RS, domain=dm)
    ghosts = sum(int(np.count_nonzero(pa.properties["tag"] == 2)) for pa in arrays)
    assert ghosts > 0
    across = 0
    for d, dst in enumerate(arrays):
        local = np.flatnonzero(dst.properties["tag"] == 0)
        for s, src in enumerate(arrays):
            for i in local:
                want = min_image_gids(dst, i, src, dim, lo, hi, periodic)
                assert found_gids(nnps, s, src, d, i) == want, (d, s, i)
                across += want != min_image_gids(dst, i, src, dim, lo, hi, (False,) * 3)
    assert across > 10  # the test exercises the periodic images


@pytest.mark.parametrize("dim,periodic", CASES[1:4], ids=IDS[1:4])
def test_moving_particles_keep_periodic_neighbours(dim, periodic):
    """Ghost counts grow and shrink as particles move and wrap; stays exact."""
    fluid, wall, dm, lo, hi = scene(dim, periodic, seed=40 + dim)
    arrays = [fluid, wall]
    nnps = LinkedListNNPS(dim, arrays, radius_scale=RS, domain=dm)
    rng = np.random.default_rng(1)
    counts = set()
    for step in range(5):
        for pa in arrays:
            local = pa.properties["tag"] == 0
            for a in AXES[:dim]:
                pa.properties[a][local] += 0.03 * rng.standard_normal(np.count_nonzero(local))
        if step == 2:
            # Something appended after the ghosts (as a halo exchange might).
            fluid.add_particles(x=[0.5], y=[0.5], z=[0.5], h=[0.05],
                                tag=np.array([1], dtype=np.int32))
            assert fluid.properties["tag"][-1] == 1
        nnps.update_domain()
        nnps.update()
        counts.add(int(np.count_nonzero(fluid.properties["tag"] == 2)))
        for d, dst in enumerate(arrays):
            assert np.all(dst.properties["tag"][dst.get_number_of_particles() - np.count_nonzero(
                dst.properties["tag"] == 2):] == 2)  # ghosts are the tail
            for k in range(dim):
                c = dst.properties[AXES[k]][dst.properties["tag"] == 0]
                assert not periodic[k] or np.all((c >= lo[k]) & (c < hi[k]))  # wrapped
            for s, src in enumerate(arrays):
                for i in np.flatnonzero(dst.properties["tag"] == 0)[::3]:
                    want = min_image_gids(dst, i, src, dim, lo, hi, periodic)
                    assert found_gids(nnps, s, src, d, i) == want, (step, d, s, i)
        gidx, orig = dm.ghost_indices("fluid"), dm.ghost_origin("fluid")
        np.testing.assert_array_equal(fluid.properties["gid"][gidx], fluid.properties["gid"][orig])
    assert len(counts) > 1


def test_ghost_bookkeeping():
    fluid, wall, dm, lo, hi = scene(3, (True, True, True), seed=5)
    LinkedListNNPS(3, [fluid, wall], domain=dm)
    n = fluid.get_number_of_particles()
    gidx = dm.ghost_indices("fluid")
    orig = dm.ghost_origin("fluid")
    shift = dm.ghost_shift("fluid")
    assert gidx.size == orig.size == shift.shape[0] > 0
    np.testing.assert_array_equal(gidx, np.flatnonzero(fluid.properties["tag"] == 2))
    assert gidx[-1] == n - 1  # appended after local and remote
    assert np.all(fluid.properties["tag"][orig] != 2)  # chains resolved to real particles
    np.testing.assert_array_equal(fluid.properties["gid"][gidx], fluid.properties["gid"][orig])
    for d, a in enumerate(AXES):
        c = fluid.properties[a]
        np.testing.assert_allclose(c[gidx], c[orig] + shift[:, d])
    assert set(np.unique(shift)) <= {-1.0, 0.0, 1.0}
    # Corner copies: some ghosts are shifted in all three directions.
    assert np.any(np.all(shift != 0, axis=1))
    vel = fluid.properties["vel"].reshape(-1, 3)
    np.testing.assert_array_equal(vel[gidx], vel[orig])
    # Remote particles get ghosts too.
    assert np.any(fluid.properties["tag"][orig] == 1)
    # Each ghost copies a particle within r of the faces it was shifted across.
    r = dm.radius
    for d, a in enumerate(AXES):
        moved = shift[:, d] != 0
        c = fluid.properties[a][orig[moved]]
        assert np.all((c <= lo[d] + r) | (c >= hi[d] - r))


def test_repeated_updates_do_not_accumulate_ghosts():
    fluid, wall, dm, lo, hi = scene(2, (True, True, False), seed=6)
    nnps = LinkedListNNPS(2, [fluid, wall], domain=dm)
    counts = (fluid.get_number_of_particles(), wall.get_number_of_particles())
    for _ in range(3):
        nnps.update_domain()
        nnps.update()
    assert (fluid.get_number_of_particles(), wall.get_number_of_particles()) == counts


def test_refresh_copies_values_to_ghosts():
    fluid, wall, dm, lo, hi = scene(2, (True, True, False), seed=7)
    LinkedListNNPS(2, [fluid, wall], domain=dm)
    gidx, orig, shift = (dm.ghost_indices("fluid"), dm.ghost_origin("fluid"),
                         dm.ghost_shift("fluid"))
    rng = np.random.default_rng(0)
    real = fluid.properties["tag"] != 2
    fluid.properties["rho"][real] = rng.random(np.count_nonzero(real))
    fluid.properties["x"][real] += 1e-3
    vel = fluid.properties["vel"].reshape(-1, 3)
    vel[real] = rng.random((np.count_nonzero(real), 3))
    assert not np.allclose(fluid.properties["rho"][gidx], fluid.properties["rho"][orig])
    untouched = fluid.properties["p"][gidx].copy()
    fluid.properties["p"][real] = 7.0
    dm.refresh("fluid", ["rho", "x", "vel"])
    np.testing.assert_array_equal(fluid.properties["rho"][gidx], fluid.properties["rho"][orig])
    x = fluid.properties["x"]
    np.testing.assert_array_equal(x[gidx], x[orig] + shift[:, 0])
    np.testing.assert_array_equal(vel[gidx], vel[orig])
    np.testing.assert_array_equal(fluid.properties["p"][gidx], untouched)  # not asked for
    dm.refresh("fluid", "p")
    np.testing.assert_array_equal(fluid.properties["p"][gidx], 7.0)
    dm.refresh("wall")  # all properties; nothing changed, nothing breaks
    with pytest.raises(KeyError, match="'fluid' has no property.*'nope'"):
        dm.refresh("fluid", ["rho", "nope"])
    with pytest.raises(KeyError, match="no particle array named 'air'"):
        dm.refresh("air", ["rho"])
    fluid.add_particles(x=[0.5], y=[0.5], h=[0.05])
    with pytest.raises(RuntimeError, match="'fluid' was resized"):
        dm.refresh("fluid", ["rho"])


def test_wrap_particles_that_left_the_box():
    pos = np.array([[1.2, 5.0], [-0.3, 0.5], [0.5, -2.0], [0.999, 0.5], [3.25, 0.1]])
    pa = make_array("fluid", pos, 0.01)
    dm = DomainManager(xmin=0.0, xmax=1.0, periodic_in_x=True)
    LinkedListNNPS(2, [pa], domain=dm)
    real = pa.properties["tag"] == 0
    np.testing.assert_allclose(pa.properties["x"][real], [0.2, 0.7, 0.5, 0.999, 0.25])
    np.testing.assert_array_equal(pa.properties["y"][real], pos[:, 1])  # y is not periodic
    assert np.all((pa.properties["x"][real] >= 0.0) & (pa.properties["x"][real] < 1.0))
    # The particle at 0.999 is within r = 0.02 of the top face: one ghost.
    np.testing.assert_allclose(pa.properties["x"][pa.properties["tag"] == 2], [0.999 - 1.0])


def test_remote_particles_are_not_wrapped():
    pa = make_array("fluid", np.array([[0.5, 0.5], [1.5, 0.5]]), 0.01,
                    tag=np.array([0, 1], dtype=np.int32))
    dm = DomainManager(xmin=0.0, xmax=1.0, periodic_in_x=True)
    LinkedListNNPS(2, [pa], domain=dm)
    np.testing.assert_array_equal(pa.properties["x"][pa.properties["tag"] != 2], [0.5, 1.5])


def test_short_periodic_box_is_an_error():
    pa = make_array("fluid", np.random.default_rng(0).random((20, 2)) * [1.0, 0.3], 0.1)
    dm = DomainManager(xmin=0.0, xmax=1.0, ymin=0.0, ymax=0.3, periodic_in_x=True,
                       periodic_in_y=True)
    with pytest.raises(ValueError, match=r"periodic length in y \(0\.3\d*\) is shorter "
                                         r"than twice the interaction radius.*0\.4"):
        LinkedListNNPS(2, [pa], domain=dm)


def test_non_periodic_manager_only_removes_ghosts():
    pa = make_array("fluid", np.random.default_rng(1).random((30, 2)), 0.05,
                    tag=np.array([0] * 25 + [2] * 5, dtype=np.int32))
    dm = DomainManager()
    assert not dm.is_periodic
    LinkedListNNPS(2, [pa], domain=dm)
    assert pa.get_number_of_particles() == 25 and np.all(pa.properties["tag"] == 0)


def test_spatial_reorder_keeps_refresh_valid():
    fluid, wall, dm, lo, hi = scene(2, (True, True, False), seed=8)
    nnps = LinkedListNNPS(2, [fluid, wall], domain=dm)
    gids_before = sorted(zip(fluid.properties["gid"][fluid.properties["tag"] == 2].tolist(),
                             fluid.properties["x"][fluid.properties["tag"] == 2].tolist()))
    nnps.spatially_order_particles(0)
    gidx, orig = dm.ghost_indices("fluid"), dm.ghost_origin("fluid")
    assert np.all(fluid.properties["tag"][gidx] == 2) and np.all(fluid.properties["tag"][orig] != 2)
    gid, x = fluid.properties["gid"], fluid.properties["x"]
    assert sorted(zip(gid[gidx].tolist(), x[gidx].tolist())) == gids_before
    np.testing.assert_array_equal(fluid.properties["gid"][gidx], fluid.properties["gid"][orig])
    not_ghost = fluid.properties["tag"] != 2
    fluid.properties["rho"][not_ghost] = np.arange(np.count_nonzero(not_ghost))
    dm.refresh("fluid", ["rho"])
    np.testing.assert_array_equal(fluid.properties["rho"][gidx], fluid.properties["rho"][orig])


def test_bad_configuration_errors():
    with pytest.raises(ValueError, match="periodic in x needs xmin < xmax"):
        DomainManager(xmin=1.0, xmax=1.0, periodic_in_x=True)
    with pytest.raises(ValueError, match="ymin and ymax must be finite"):
        DomainManager(ymin=-np.inf)
    pa = make_array("fluid", np.zeros((3, 2)), 0.1)
    with pytest.raises(ValueError, match="periodic_in_z needs dim > 2"):
        LinkedListNNPS(2, [pa], domain=DomainManager(periodic_in_z=True))
    with pytest.raises(RuntimeError, match="set_particles"):
        DomainManager(periodic_in_x=True).update()
    twin = make_array("fluid", np.zeros((3, 2)), 0.1)
    with pytest.raises(ValueError, match="unique.*'fluid'"):
        LinkedListNNPS(2, [pa, twin], domain=DomainManager(periodic_in_x=True))


def test_pysph_attribute_names():
    dm = DomainManager(xmin=-1.0, xmax=2.0, ymin=0.5, ymax=1.5, periodic_in_y=True)
    assert (dm.xmin, dm.xmax, dm.ymin, dm.ymax) == (-1.0, 2.0, 0.5, 1.5)
    assert (dm.zmin, dm.zmax) == (-1000.0, 1000.0)
    assert (dm.periodic_in_x, dm.periodic_in_y, dm.periodic_in_z) == (False, True, False)


def test_attributes_are_the_real_particles_with_ghosts():
    """``pa.x`` has the real particles only, as PySPH's, once periodic ghosts
    (and remote copies) follow them; writes go to the real particles."""
    fluid, wall, dm, lo, hi = scene(2, (True, True, False), seed=3)
    LinkedListNNPS(2, [fluid, wall], domain=dm)
    props = fluid.properties
    n, total = fluid.num_real_particles, fluid.get_number_of_particles()
    assert np.count_nonzero(props["tag"] == 2) > 0 and np.all(props["tag"][:n] == 0)
    assert fluid.x.size == n and fluid.vel.size == 3 * n
    np.testing.assert_array_equal(fluid.x, fluid.get("x"))
    np.testing.assert_array_equal(fluid.vel, props["vel"][:3 * n])
    copies = props["rho"][n:].copy()
    fluid.rho[:] = 5.0
    fluid.vel.reshape(-1, 3)[:, 0] = -1.0
    assert np.all(props["rho"][:n] == 5.0) and np.all(props["vel"][:3 * n:3] == -1.0)
    np.testing.assert_array_equal(props["rho"][n:], copies)
    fluid.rho = 2.0
    assert np.all(props["rho"][:n] == 2.0)
    fluid.rho = np.arange(n)
    np.testing.assert_array_equal(props["rho"][:n], np.arange(n))
    np.testing.assert_array_equal(props["rho"][n:], copies)
    fluid.rho = np.ones(total)  # one value per particle: all of them
    assert np.all(props["rho"] == 1.0)
    with pytest.raises(ValueError, match="for the real particles"):
        fluid.rho = np.ones(n + 1)
    dm.refresh("fluid", ["rho"])  # the ghosts follow the real particles
    np.testing.assert_array_equal(props["rho"][dm.ghost_indices("fluid")],
                                  props["rho"][dm.ghost_origin("fluid")])


@pytest.mark.parametrize("dim,periodic", CASES[1:4], ids=IDS[1:4])
def test_skin_keeps_ghosts_while_they_hold_every_neighbour(dim, periodic):
    """With a skin, small moves (across the periodic faces too) keep the
    ghosts: refreshed, never rebuilt, and every particle still finds its
    minimum-image neighbours; a move past half the skin, a reorder or
    ``rebuild=True`` makes them anew."""
    rng = np.random.default_rng(60 + dim)
    n = {2: 400, 3: 1500}[dim]
    # One h: the ghosts' depth is every pair's radius, so a ghost missing
    # for a particle that came closer to a face than it was loses a pair.
    fluid = make_array("fluid", rng.random((n, dim)), 0.05)
    fluid.add_property("vel", stride=3, data=rng.random(3 * n))
    wall = make_array("wall", rng.random((n // 3, dim)), 0.05)
    lo, hi = [0.0] * 3, [1.0] * 3
    dm = DomainManager(**box_kwargs(lo, hi, periodic), skin=0.5)
    arrays = [fluid, wall]
    nnps = LinkedListNNPS(dim, arrays, radius_scale=RS, domain=dm)
    dm.set_ghost_props({"fluid": ["vel"]})
    assert dm.n_rebuilds == 1
    crossed = 0
    for step in range(4):
        for pa, sign in zip(arrays, (1.0, -1.0)):
            # The arrays drift apart along x, 0.006 a step each: after 4 steps
            # the ghosts, made 0.15 deep for a radius of 0.1, still hold
            # (2 x 0.024 <= 0.05), and the pairs across the faces are new.
            pa.properties["x"][:pa.num_real_particles] += sign * 0.006
        fluid.properties["vel"][:] = rng.random(fluid.properties["vel"].size)
        nnps.update_domain()
        nnps.update()
        assert dm.n_rebuilds == 1, step
        for k in range(dim):
            c = fluid.properties[AXES[k]][fluid.properties["tag"] == 0]
            crossed += int(np.count_nonzero((c < lo[k]) | (c >= hi[k])))
        for d, dst in enumerate(arrays):
            for s, src in enumerate(arrays):
                for i in np.flatnonzero(dst.properties["tag"] == 0):
                    want = min_image_gids(dst, i, src, dim, lo, hi, periodic)
                    assert found_gids(nnps, s, src, d, i) == want, (step, d, s, i)
        gidx, orig, shift = (dm.ghost_indices("fluid"), dm.ghost_origin("fluid"),
                             dm.ghost_shift("fluid"))
        vel = fluid.properties["vel"].reshape(-1, 3)
        np.testing.assert_array_equal(vel[gidx], vel[orig])
        for k in range(dim):
            x = fluid.properties[AXES[k]]
            np.testing.assert_array_equal(x[gidx], x[orig] + shift[:, k])
    assert crossed > 0  # some particles are outside the box, unwrapped, and still right
    dm.update(rebuild=True)
    assert dm.n_rebuilds == 2
    for k in range(dim):
        c = fluid.properties[AXES[k]][fluid.properties["tag"] == 0]
        assert not periodic[k] or np.all((c >= lo[k]) & (c < hi[k]))  # wrapped at a rebuild
    wall.properties["x"][:wall.num_real_particles] += 0.03  # past half the skin
    dm.update()
    assert dm.n_rebuilds == 3
    nnps.update()
    nnps.spatially_order_particles(0)  # the build's positions are in the old order
    dm.update()
    assert dm.n_rebuilds == 4
    dm.update()
    assert dm.n_rebuilds == 4
    with pytest.raises(ValueError, match="skin must be >= 0"):
        dm.skin = -0.1


def test_the_ghosts_skin_test_is_the_halos_one_scan(monkeypatch):
    """The periodic ghosts' skin test makes the one compiled scan the MPI
    halos' makes (psph.base._motion.skin_scan), once for all arrays per
    update, and its verdicts: a move past half the skin, an h grown past it
    or an h that is not finite (in any array) makes the ghosts anew."""
    import psph.base.domain_manager as domain_manager

    rng = np.random.default_rng(12)
    fluid = make_array("fluid", rng.random((300, 2)), 0.05)
    wall = make_array("wall", rng.random((90, 2)), 0.05)
    dm = DomainManager(**box_kwargs([0.0] * 3, [1.0] * 3, (True, True, False)), skin=0.5)
    arrays = [fluid, wall]
    nnps = LinkedListNNPS(2, arrays, radius_scale=RS, domain=dm)
    scans = []
    scan = domain_manager.skin_scan
    monkeypatch.setattr(domain_manager, "skin_scan",
                        lambda *args: scans.append(len(args[0])) or scan(*args))
    fluid.properties["x"][:fluid.num_real_particles] += 0.01
    dm.update()
    nnps.update()
    assert dm.n_rebuilds == 1 and scans == [2]
    for change in ("move", "h", "nan h"):
        pa = wall if change == "nan h" else fluid
        if change == "move":
            pa.properties["y"][:pa.num_real_particles] += 0.03  # past half the skin
        elif change == "h":
            pa.properties["h"][3] = 0.08  # 2 x 0.08 > 0.15, the ghosts' depth
        else:
            pa.properties["h"][pa.num_real_particles - 1] = np.nan
        before = dm.n_rebuilds
        dm.update()
        assert dm.n_rebuilds == before + 1, change
        if change == "nan h":
            pa.properties["h"][pa.num_real_particles - 1] = 0.05
        else:
            pa.properties["h"][3] = 0.05
        dm.update(rebuild=True)
        nnps.update()


def test_refresh_follows_a_property_made_anew_with_another_layout():
    """A property removed and added again with another stride (or type) is
    copied with its new row width, not the one of the earlier refreshes."""
    fluid, wall, dm, lo, hi = scene(2, (True, True, False), seed=7)
    LinkedListNNPS(2, [fluid, wall], domain=dm)
    gidx, orig = dm.ghost_indices("fluid"), dm.ghost_origin("fluid")
    dm.refresh("fluid", ["rho"])
    fluid.remove_property("rho")
    fluid.add_property("rho", stride=2)
    rho = fluid.properties["rho"].reshape(-1, 2)
    rho[:] = np.arange(rho.size, dtype=np.float64).reshape(-1, 2)
    dm.refresh("fluid", ["rho"])
    np.testing.assert_array_equal(rho[gidx], rho[orig])
