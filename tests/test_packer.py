"""The periodic particle packer (psph.tools.packer) and PySPH's
get_packed_periodic_packed_particles (psph.tools.geometry)."""

import math
import os

import numpy as np
import pytest

from psph.tools import geometry, packer

DX, L, B = 0.1, 0.8, 1.0


def _min_image(x, y, sizes):
    """All pair separations under the minimum-image convention."""
    d = [a[:, None] - a[None, :] for a in (x, y)]
    return [di - s * np.round(di / s) for di, s in zip(d, sizes)]


def _number_density(x, y, h, sizes):
    """sum_j W_ij of the 2D quintic spline, periodic images included (NumPy)."""
    dx, dy = _min_image(x, y, sizes)
    q = np.hypot(dx, dy) / h
    w = np.where(q < 3, (3 - q) ** 5, 0.0)
    w -= np.where(q < 2, 6 * (2 - q) ** 5, 0.0)
    w += np.where(q < 1, 15 * (1 - q) ** 5, 0.0)
    return 7.0 / (478.0 * math.pi * h * h) * w.sum(axis=1)


@pytest.fixture(scope="module")
def packed():
    return packer.pack_periodic(DX, L, B, tol=0.1)


def test_packing_is_uniform_periodic_and_inside(packed):
    x, y, z = packed
    assert x.size == 8 * 10 and np.all(z == 0.0)
    assert np.all((x >= -L / 2) & (x < L / 2) & (y >= -B / 2) & (y < B / 2))
    h = 1.2 * DX
    n = _number_density(x, y, h, (L, B))
    (x0, y0, _), _ = packer._jittered_lattice(DX, np.array([-L / 2, -B / 2, 0.0]),
                                              np.array([L / 2, B / 2, 0.0]), 2, 10)
    n0 = _number_density(x0, y0, h, (L, B))
    spread, spread0 = np.ptp(n) / n.mean(), np.ptp(n0) / n0.mean()
    # the jittered start is 47 % from uniform; packed (tol 0.1 %) 1.1 %
    assert spread0 > 0.3 and spread < 0.02
    # as many particles as the box holds at spacing DX: the mean number
    # density is the lattice's 1/DX^2 (to the kernel's discretisation error)
    assert n.mean() == pytest.approx(1.0 / DX ** 2, rel=0.01)
    # periodic: the particles next to a face have neighbours across it at the
    # interior's spacing (no gap, no overlap at the faces)
    sx, sy = _min_image(x, y, (L, B))
    r = np.hypot(sx, sy) + np.eye(x.size) * 1e9
    nearest = r.min(axis=1)
    assert nearest.min() > 0.8 * DX
    edge = (np.abs(x) > L / 2 - DX / 2) | (np.abs(y) > B / 2 - DX / 2)
    across = (np.abs(x[:, None] - x[None, :]) > L / 2) | (np.abs(y[:, None] - y[None, :]) > B / 2)
    assert edge.sum() > 10
    assert np.all(np.where(across, r, 1e9)[edge].min(axis=1) < 1.2 * DX)
    assert nearest[edge].mean() == pytest.approx(nearest[~edge].mean(), rel=0.03)


def test_packing_is_reproducible_and_checks_its_input(packed):
    again = packer.pack_periodic(DX, L, B, tol=0.1)
    for a, b in zip(packed, again):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="dim must be 2 or 3"):
        packer.pack_periodic(DX, L, B, dim=1)
    with pytest.raises(ValueError, match="box size B must be positive"):
        packer.pack_periodic(DX, L, 0.0)
    with pytest.raises(ValueError, match="box size H must be positive"):
        packer.pack_periodic(DX, L, B, dim=3)


def test_get_packed_periodic_packed_particles_caches_in_pysphs_file(tmp_path, monkeypatch,
                                                                      packed):
    calls = []

    def fake_pack(dx, L_, B_, H=0.0, **kw):
        calls.append((dx, L_, B_, H, kw))
        return packed

    monkeypatch.setattr(packer, "pack_periodic", fake_pack)
    folder = str(tmp_path / "run" / "output")
    out = geometry.get_packed_periodic_packed_particles(None, folder, DX, L=L, B=B, tol=0.1)
    res = tmp_path / "run" / "preprocess" / "output_0.1000.npz"
    assert res.exists() and len(calls) == 1 and calls[0][4]["tol"] == 0.1
    xs, ys, zs, xf, yf, zf = out
    assert xs.size == ys.size == zs.size == 0
    np.testing.assert_array_equal(xf, packed[0])
    np.testing.assert_array_equal(yf, packed[1])
    # read back, not packed again
    again = geometry.get_packed_periodic_packed_particles(None, folder, DX, L=L, B=B)
    assert len(calls) == 1
    np.testing.assert_array_equal(again[3], xf)
    assert not [f for f in os.listdir(res.parent) if f.endswith(".tmp.npz")]
    np.savez(res, xf=xf)
    with pytest.raises(ValueError, match="not a packing file: it has no xs"):
        packer.readdata(str(res))


@pytest.mark.mpi
def test_ranks_packing_one_scene_at_once_share_one_file():
    """Under MPI every rank creates the scene (psph keeps rank 0's): ranks
    packing the same folder at once all get the same particles and leave one
    whole packing file."""
    from psph.parallel.communicator import get_communicator
    from psph.parallel.testing import assert_all_ranks, shared_tempdir

    comm = get_communicator()
    base = shared_tempdir(comm, "psph-mpi-packer-")
    folder = os.path.join(base, "output")
    out = geometry.get_packed_periodic_packed_particles(None, folder, DX, L=L, B=B, tol=0.3)
    everyone = comm.allgather(np.concatenate(out[3:]))
    files = sorted(os.listdir(os.path.join(base, "preprocess")))
    problems = [f"rank {r} packed other points" for r, pts in enumerate(everyone)
                if not np.array_equal(pts, everyone[0])]
    if files != ["output_0.1000.npz"]:
        problems.append(f"the preprocess folder holds {files}")
    assert_all_ranks(comm, problems, "packing on ranks")


def test_a_spacing_that_makes_too_many_points_is_an_error_before_packing():
    with pytest.raises(ValueError, match=r"^pack_periodic: the particle spacing dx=1e-09 would "
                                         r"make about 1e\+18 points"):
        packer.pack_periodic(1e-9, 1.0, 1.0)
