"""psph.tools.interpolator: Shepard and first-order interpolation."""

import numpy as np
import pytest

from psph.base.utils import get_particle_array
from psph.tools.interpolator import Interpolator, get_bounding_box, get_nx_ny_nz


def lattice():
    x, y = np.mgrid[0:1:21j, 0:1:21j]
    x, y = x.ravel(), y.ravel()
    return get_particle_array(name="fluid", x=x, y=y, h=0.06, m=0.0025, rho=1.0,
                              p=2.0 * x - 3.0 * y + 0.5, u=np.ones_like(x))


def test_shepard_reproduces_constants_on_a_grid():
    pa = lattice()
    ip = Interpolator([pa], num_points=400)
    assert ip.x.shape == (20, 20) and ip.kernel.__class__.__name__ == "Gaussian"
    np.testing.assert_allclose(ip.interpolate("u"), 1.0, rtol=1e-13)
    assert np.all(ip.interpolate("no_such_property") == 0.0)
    with pytest.raises(ValueError, match="order1"):
        ip.interpolate("p", comp=1)


def test_first_order_reproduces_a_linear_field_and_its_gradient():
    pa = lattice()
    rng = np.random.default_rng(4)
    px, py = rng.uniform(0.2, 0.8, 25), rng.uniform(0.2, 0.8, 25)
    ip = Interpolator([pa], x=px, y=py, method="order1")
    np.testing.assert_allclose(ip.interpolate("p"), 2 * px - 3 * py + 0.5, atol=1e-10)
    np.testing.assert_allclose(ip.interpolate("p", 1), 2.0, atol=1e-9)
    np.testing.assert_allclose(ip.interpolate("p", 2), -3.0, atol=1e-9)
    # The points follow new arrays (as when reading the next output file).
    moved = lattice()
    moved.p[:] = 1.0
    ip.update_particle_arrays([moved])
    np.testing.assert_allclose(ip.interpolate("p"), 1.0, atol=1e-10)


def test_bounds_and_grid_shape():
    pa = lattice()
    b = get_bounding_box([pa])
    np.testing.assert_allclose(b, [-0.05, 1.05, -0.05, 1.05, 0.0, 0.0])
    assert list(get_nx_ny_nz(400, b)) == [20, 20, 1]
    with pytest.raises(ValueError, match="unknown method"):
        Interpolator([pa], method="nearest")


@pytest.mark.parametrize("method", ["shepard", "order1"])
def test_periodic_domain_points_on_the_boundary(method):
    """With a periodic domain manager the points get ghosts too: the result
    has one value per point, and a point at x = 1 sees what one at x = 0
    sees (PySPH's lattice_cylinders interpolates along x = L)."""
    from psph.base.nnps import DomainManager

    n = 20
    xs = (np.arange(n) + 0.5) / n
    x, y = (a.ravel() for a in np.meshgrid(xs, xs))
    pa = get_particle_array(name="fluid", x=x, y=y, h=1.2 / n, m=1.0 / n ** 2, rho=1.0,
                            u=np.cos(2 * np.pi * x))
    py = np.linspace(0.3, 0.7, 7)
    dm = DomainManager(xmin=0.0, xmax=1.0, periodic_in_x=True)
    at0 = Interpolator([pa], x=np.zeros(7), y=py, domain_manager=dm, method=method)
    u0 = at0.interpolate("u")
    at0.set_interpolation_points(x=np.ones(7), y=py)
    u1 = at0.interpolate("u")
    assert u0.shape == (7,) and u1.shape == (7,)
    np.testing.assert_allclose(u0, 1.0, atol=0.05)
    np.testing.assert_allclose(u1, u0, atol=1e-12)


#: five points near a face of the periodic shear wave's box
POINTS = dict(x=np.full(5, 0.01), y=np.linspace(0.1, 0.9, 5))


def sampling_shear(sample):
    """The periodic shear wave with a tool that keeps an Interpolator over
    its fluid at :data:`POINTS` (made at the first step, updated after) and
    calls ``sample(fluid, interpolator)`` after every step."""
    from periodic_app import PeriodicShear

    from psph.solver.tools import Tool

    class Sample(Tool):
        def __init__(self, app):
            self.app = app
            self.interp = None

        def post_step(self, solver):
            fluid = self.app.particles[0]
            if self.interp is None:
                self.interp = Interpolator([fluid], **POINTS)
            else:
                self.interp.update()
            sample(fluid, self.interp)

    class Sampled(PeriodicShear):
        def create_tools(self):
            return [Sample(self)]

    return Sampled


def test_an_interpolator_in_a_periodic_run_reads_current_ghosts(tmp_path):
    """A user's Interpolator over a periodic run's arrays (a tool after each
    step) reads the kept periodic ghosts: they must be those of now, with
    every property (the run keeps on them only what its equations read, and
    refreshes them when it next needs them). Near the faces it gives what
    the same interpolation over the real particles alone, with fresh
    ghosts, gives."""

    from psph.base.nnps import DomainManager

    got, want = [], []

    def sample(fluid, interp):
        got.append([interp.interpolate(p) for p in ("au", "u", "p")])
        real = fluid.extract_particles(np.arange(fluid.num_real_particles))
        fresh = Interpolator([real], **POINTS, domain_manager=DomainManager(
            xmin=0.0, xmax=1.0, ymin=0.0, ymax=1.0, periodic_in_x=True,
            periodic_in_y=True))
        want.append([fresh.interpolate(p) for p in ("au", "u", "p")])

    Sampled = sampling_shear(sample)

    Sampled(fname="sampled").run(["--nx", "12", "--max-steps", "3", "--disable-output",
                                  "-q", "--no-progress", "-d", str(tmp_path)])
    assert len(got) == 3
    for step, (g, w) in enumerate(zip(got, want)):
        for name, a, b in zip(("au", "u", "p"), g, w):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max(),
                                       err_msg=f"{name} after step {step + 1}")


@pytest.mark.mpi
def test_an_interpolator_over_one_ranks_part_of_a_run_warns(tmp_path_factory):
    """On several ranks each rank's arrays hold its own particles and the
    halo copies of the run's kernel: an Interpolator there (a tool after each
    step) gives values that differ from a serial run's near the ranks'
    boundaries (this scene, five points near a face, |u| <= 0.54: u off by up
    to 0.06 on 2 ranks, 0.85 on 3). It says so, once, instead of silently."""

    from psph.parallel.communicator import get_communicator
    from psph.tools.interpolator import RankPartInterpolationWarning

    comm = get_communicator()
    got = []
    Sampled = sampling_shear(lambda fluid, interp: got.append(interp.interpolate("u")))

    out = comm.bcast(str(tmp_path_factory.mktemp("interp")) if comm.rank == 0 else None)
    with pytest.warns(RankPartInterpolationWarning, match="'fluid' is this rank's part of a "
                      "run on several MPI ranks") as caught:
        Sampled(fname="sampled").run(["--nx", "12", "--max-steps", "2", "--disable-output",
                                      "-q", "--no-progress", "-d", out])
    assert len([w for w in caught if w.category is RankPartInterpolationWarning]) == 1
    assert len(got) == 2
