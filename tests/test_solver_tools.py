"""PySPH's DensityCorrection tool (psph.solver.tools) against a NumPy brute
force: every ``freq``-th step each named array's density becomes its Shepard
filter over the array's own particles, periodic neighbours included."""

from types import SimpleNamespace

import numpy as np
import pytest
from tvf_reference import make_pairs

from psph.base.kernels import QuinticSpline
from psph.base.nnps import DomainManager, LinkedListNNPS
from psph.base.utils import get_particle_array
from psph.solver.tools import DensityCorrection

NX = 12
DX = 1.0 / NX


def square(name, offset, seed):
    """A jittered periodic lattice on the unit square with uneven densities."""
    rng = np.random.default_rng(seed)
    xs = (np.arange(NX) + offset) * DX
    x, y = (a.ravel() for a in np.meshgrid(xs, xs))
    x = (x + 0.2 * DX * rng.uniform(-1, 1, x.size)) % 1.0
    y = (y + 0.2 * DX * rng.uniform(-1, 1, y.size)) % 1.0
    return get_particle_array(name=name, x=x, y=y, h=1.1 * DX, m=DX * DX,
                              rho=rng.uniform(0.9, 1.1, x.size))


def app_over(particles):
    """What the tool needs of an application: a set-up serial solver over a
    periodic unit square."""
    dm = DomainManager(xmin=0.0, xmax=1.0, ymin=0.0, ymax=1.0, periodic_in_x=True,
                       periodic_in_y=True)
    kernel = QuinticSpline(dim=2)
    nnps = LinkedListNNPS(2, particles, radius_scale=kernel.radius_scale, domain=dm)
    solver = SimpleNamespace(particles=particles, kernel=kernel, dim=2, nnps=nnps, t=0.0,
                             dt=1e-3, parallel_manager=None)
    return SimpleNamespace(solver=solver)


def shepard(p):
    """sum_b m_b W_ab / sum_b (m_b / rho_b) W_ab over the periodic square."""
    pr = make_pairs(p, box=1.0)
    n = len(p["x"])
    return pr.sum(p["m"][pr.j] * pr.WIJ, n) / pr.sum(p["m"][pr.j] / p["rho"][pr.j] * pr.WIJ, n)


def test_density_correction_every_freq_steps():
    fluid, wall, other = square("fluid", 0.5, 1), square("wall", 0.0, 2), square("other", 0.25, 3)
    app = app_over([fluid, wall, other])
    tool = DensityCorrection(app, ["fluid", "wall"], corr="shepard", freq=3,
                             kernel=QuinticSpline)
    before = {pa.name: {k: pa.get(k, only_real_particles=True).copy()
                        for k in ("x", "y", "h", "m", "rho", "u", "v")}
              for pa in (fluid, wall, other)}
    for _ in range(2):  # steps 1 and 2 of every 3: nothing
        tool.post_step(app.solver)
        for pa in (fluid, wall):
            np.testing.assert_array_equal(pa.rho[:pa.num_real_particles],
                                          before[pa.name]["rho"])
    tool.post_step(app.solver)
    for pa in (fluid, wall):
        n = pa.num_real_particles
        want = shepard(before[pa.name])
        assert np.abs(want - before[pa.name]["rho"]).max() > 1e-2  # it changed
        np.testing.assert_allclose(pa.rho[:n], want, rtol=1e-12)
        np.testing.assert_array_equal(pa.rhotmp[:n], before[pa.name]["rho"])
    # the array not named is left alone (it is no source of the others either)
    np.testing.assert_array_equal(other.rho[:other.num_real_particles], before["other"]["rho"])
    assert "rhotmp" not in other.properties


def test_density_correction_errors():
    app = app_over([square("fluid", 0.5, 1)])
    with pytest.raises(ValueError, match="corr must be one of"):
        DensityCorrection(app, ["fluid"], corr="mls")
    with pytest.raises(ValueError, match="'mls3d_1' is for 3D runs; this run is 2D"):
        DensityCorrection(app, ["fluid"], corr="mls3d_1")
    with pytest.raises(ValueError, match="DensityCorrection: no particle array 'water'"):
        DensityCorrection(app, ["fluid", "water"])


@pytest.mark.mpi
def test_density_correction_on_ranks_equals_serial():
    """Under MPI the filter sums over the other ranks' particles too (their
    halo copies carry the density although the solver's equations would not
    send it): the result equals the serial tool's by gid."""
    from psph.parallel.communicator import get_communicator
    from psph.parallel.manager import ParallelManager
    from psph.parallel.periodic import PeriodicBox
    from psph.parallel.testing import assert_all_ranks, gather_particles

    comm = get_communicator()
    serial = square("fluid", 0.5, 4)
    app = app_over([serial])
    DensityCorrection(app, ["fluid"], freq=1, kernel=QuinticSpline).post_step(app.solver)

    pa = square("fluid", 0.5, 4)
    if comm.rank != 0:
        pa.remove_particles(np.arange(pa.get_number_of_particles()))
    kernel = QuinticSpline(dim=2)
    box = PeriodicBox(xmin=0.0, xmax=1.0, ymin=0.0, ymax=1.0, periodic_in_x=True,
                      periodic_in_y=True)
    pm = ParallelManager([pa], dim=2, radius_scale=kernel.radius_scale, comm=comm,
                         domain=box, halo_props={"fluid": ["m"]})
    pm.distribute()
    nnps = LinkedListNNPS(2, [pa], radius_scale=kernel.radius_scale)
    solver = SimpleNamespace(comm=comm, parallel_manager=pm, particles=[pa], kernel=kernel,
                             dim=2, nnps=nnps, t=0.0, dt=1e-3)
    DensityCorrection(SimpleNamespace(solver=solver), ["fluid"], freq=1).post_step(solver)
    out = gather_particles(pm, props=["rho"])
    problems = []
    if comm.size > 1 and pa.get_number_of_particles() == pa.num_real_particles:
        problems.append("no halo copies: the test would not exercise them")
    if out is not None:
        n = serial.num_real_particles
        want = serial.rho[:n][np.argsort(serial.gid[:n])]
        got = out["fluid"].properties["rho"]
        if got.shape != want.shape:
            problems.append(f"rho: {got.shape} particles, serial {want.shape}")
        elif not np.allclose(got, want, rtol=1e-12, atol=0):
            problems.append(f"rho differs from serial by {np.max(np.abs(got - want))}")
    assert_all_ranks(comm, problems, "DensityCorrection on ranks")
