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


def sampling_shear(sample, declare=None, **options):
    """The periodic shear wave with a tool that keeps an Interpolator over
    its fluid at :data:`POINTS` (made at the first step, with ``options``,
    updated after) and calls ``sample(fluid, interpolator)`` after every
    step (its post_step decorated with ``declare``, e.g. ``reads_only``)."""
    from periodic_app import PeriodicShear

    from psph.solver.tools import Tool

    class Sample(Tool):
        def __init__(self, app):
            self.app = app
            self.interp = None

        def post_step(self, solver):
            fluid = self.app.particles[0]
            if self.interp is None:
                self.interp = Interpolator([fluid], **POINTS, **options)
            else:
                self.interp.update()
            sample(fluid, self.interp)

        if declare is not None:
            post_step = declare(post_step)

    class Sampled(PeriodicShear):
        def create_tools(self):
            return [Sample(self)]

    return Sampled


@pytest.mark.parametrize("method", ["shepard", "order1"])
def test_an_interpolator_in_a_periodic_run_reads_current_ghosts(tmp_path, method):
    """A user's Interpolator over a periodic run's arrays (a tool after each
    step) reads the kept periodic ghosts: they must be those of now, with
    every property (the run keeps on them only what its equations read, and
    refreshes them when it next needs them). Near the faces it gives what
    the same interpolation over the real particles alone, with fresh
    ghosts, gives. ``'order1'`` computes the sources' summation densities
    first, on the ghosts too: a ghost near the layer's outer edge summed
    only part of its neighbours (u 2.9e-8 off), until the ghosts got their
    originals' densities before the next group, as a run's do."""

    from psph.base.nnps import DomainManager

    got, want = [], []

    def sample(fluid, interp):
        got.append([interp.interpolate(p) for p in ("au", "u", "p")])
        real = fluid.extract_particles(np.arange(fluid.num_real_particles))
        fresh = Interpolator([real], **POINTS, method=method, domain_manager=DomainManager(
            xmin=0.0, xmax=1.0, ymin=0.0, ymax=1.0, periodic_in_x=True,
            periodic_in_y=True))
        want.append([fresh.interpolate(p) for p in ("au", "u", "p")])

    Sampled = sampling_shear(sample, method=method)

    Sampled(fname="sampled").run(["--nx", "12", "--max-steps", "3", "--disable-output",
                                  "-q", "--no-progress", "-d", str(tmp_path)])
    assert len(got) == 3
    for step, (g, w) in enumerate(zip(got, want)):
        for name, a, b in zip(("au", "u", "p"), g, w):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max(),
                                       err_msg=f"{name} after step {step + 1}")


def test_an_interpolator_in_a_callback_declared_read_only(tmp_path):
    """A sampling tool whose post_step is declared ``@reads_only`` (the
    particles read-only during the call): serially its Interpolator added
    ``temp_prop`` to the run's array and wrote it and the periodic ghosts, a
    CallbackWriteError, where on MPI ranks (over copies) it worked. It now
    interpolates over copies, with the same values as over the arrays
    themselves; ``'order1'``, which leaves its densities in ``rho``, is
    refused as on the ranks."""
    from psph.base.nnps import DomainManager
    from psph.base.read_only import CallbackWriteError, reads_only

    got, want = [], []

    def sample(fluid, interp):
        got.append([interp.interpolate(p) for p in ("au", "u", "p")])
        real = fluid.extract_particles(np.arange(fluid.num_real_particles))
        fresh = Interpolator([real], **POINTS, domain_manager=DomainManager(
            xmin=0.0, xmax=1.0, ymin=0.0, ymax=1.0, periodic_in_x=True,
            periodic_in_y=True))
        want.append([fresh.interpolate(p) for p in ("au", "u", "p")])

    argv = ["--nx", "12", "--max-steps", "3", "--disable-output", "-q", "--no-progress",
            "-d", str(tmp_path)]
    app = sampling_shear(sample, declare=reads_only)(fname="sampled")
    app.run(argv)
    assert len(got) == 3 and "temp_prop" not in app.particles[0].properties
    for step, (g, w) in enumerate(zip(got, want)):
        for name, a, b in zip(("au", "u", "p"), g, w):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max(),
                                       err_msg=f"{name} after step {step + 1}")
    assert np.abs(got[-1][1]).max() > 0.1
    with pytest.raises(CallbackWriteError, match="declared to only read the particles"):
        sampling_shear(lambda fluid, interp: interp.interpolate("u"), declare=reads_only,
                       method="order1")(fname="sampled").run(argv)


def whole_copy(comm, pa):
    """Every rank's own particles of ``pa`` in one array, on every rank (a
    serial run's arrays, for the reference)."""
    n = pa.num_real_particles
    parts = comm.allgather({p: np.array(a[:n * pa.stride[p]])
                            for p, a in pa.properties.items()})
    whole = pa.empty_clone()
    whole.add_particles(**{p: np.concatenate([q[p] for q in parts]).reshape(-1, pa.stride[p])
                           for p in parts[0]})
    return whole


@pytest.mark.mpi
@pytest.mark.parametrize("method", ["shepard", "order1"])
def test_an_interpolator_over_a_parallel_runs_arrays_equals_serial(tmp_path_factory, method):
    """On several ranks each rank's arrays hold its own particles and the
    halo copies of the run's kernel (one radius of the cubic spline deep,
    2 h, where the Gaussian reaches 3 h). An Interpolator over them (a tool
    after each step, every rank) interpolates over the whole run: each rank
    gets every point's value as a serial interpolation over all the run's
    particles gives it, near the ranks' and the periodic faces too. Before,
    each rank interpolated over its part: this scene's u was off by up to
    0.06 on 2 ranks and 0.85 on 3."""
    from psph.base.nnps import DomainManager
    from psph.parallel.communicator import get_communicator

    comm = get_communicator()
    got, want = [], []

    def sample(fluid, interp):
        got.append([interp.interpolate(p) for p in ("au", "u", "p")])
        serial = Interpolator([whole_copy(comm, fluid)], **POINTS, method=method,
                              domain_manager=DomainManager(
                                  xmin=0.0, xmax=1.0, ymin=0.0, ymax=1.0,
                                  periodic_in_x=True, periodic_in_y=True))
        want.append([serial.interpolate(p) for p in ("au", "u", "p")])

    Sampled = sampling_shear(sample, method=method)
    out = comm.bcast(str(tmp_path_factory.mktemp("interp")) if comm.rank == 0 else None)
    Sampled(fname="sampled").run(["--nx", "12", "--max-steps", "3", "--disable-output",
                                  "-q", "--no-progress", "-d", out])
    assert len(got) == 3
    for step, (g, w) in enumerate(zip(got, want)):
        for name, a, b in zip(("au", "u", "p"), g, w):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max(),
                                       err_msg=f"{name} after step {step + 1}")
    assert np.abs(got[-1][1]).max() > 0.1  # (a flow, not zeros everywhere)


@pytest.mark.mpi
def test_an_order1_sample_keeps_the_runs_cut_refresh_and_fresh_copies(tmp_path_factory):
    """``'order1'`` leaves its summation densities in the sources' ``rho``
    (each rank its own particles'). A sampling tool declared
    ``@writes_only(fluid=["rho"])`` keeps the run's cut domain updates, and
    the densities reach the halo copies at once. Before, the interpolation
    turned the cut off for the rest of the run (every update refreshed
    every property) and the copies got them only at the next update."""
    from psph.base.particle_array import Remote
    from psph.base.read_only import writes_only
    from psph.parallel.communicator import get_communicator

    comm = get_communicator()
    stale = []

    def sample(fluid, interp):
        interp.interpolate("u")
        n = fluid.num_real_particles
        owners = {}
        for gids, rhos in comm.allgather((np.array(fluid.get_carray("gid")[:n]),
                                          np.array(fluid.get_carray("rho")[:n]))):
            owners.update(zip(gids.tolist(), rhos.tolist()))
        tag, gid, rho = fluid.get("tag", "gid", "rho", only_real_particles=False)
        copies = np.flatnonzero(tag == Remote)
        assert copies.size
        stale.extend(int(gid[i]) for i in copies if rho[i] != owners[int(gid[i])])

    Sampled = sampling_shear(sample, declare=writes_only(fluid=["rho"]), method="order1")
    out = comm.bcast(str(tmp_path_factory.mktemp("interp")) if comm.rank == 0 else None)
    app = Sampled(fname="sampled")
    app.run(["--nx", "12", "--max-steps", "3", "--disable-output", "-q", "--no-progress",
             "-d", out])
    assert not stale, f"copies whose rho is not their original's: gids {stale[:5]}"
    assert app.solver.parallel_manager._stale is not None, "the domain updates were not cut"


def distributed_two_arrays(comm, periodic, seed=3):
    """:func:`two_arrays` whole (the serial reference), spread over the
    ranks by a ParallelManager (the run's kernel radius 2 h; periodic in x
    with ``periodic``), and the manager."""
    from psph.parallel.manager import ParallelManager
    from psph.parallel.periodic import PeriodicBox

    serial_arrays = two_arrays(seed=seed, periodic=periodic)
    parts = list(two_arrays(seed=seed, periodic=periodic))
    if comm.rank:
        for pa in parts:
            pa.remove_particles(np.arange(pa.get_number_of_particles()))
    box = PeriodicBox(xmin=0.0, xmax=1.0, periodic_in_x=True) if periodic else None
    pm = ParallelManager(parts, dim=2, radius_scale=2.0, comm=comm, domain=box)
    pm.distribute()
    return serial_arrays, parts, pm  # (keep pm: the arrays know it by a weak reference)


def two_arrays(seed=3, periodic=False):
    """A fluid block and a wall below it, jittered, with fields that vary
    (the same on every rank); ``periodic``: a lattice that repeats in x
    with period 1."""
    rng = np.random.default_rng(seed)
    x, y = (a.ravel() for a in np.mgrid[0:1:30j, 0:0.6:18j])
    if periodic:
        x = x * 29 / 30 + 1 / 60
    x = x + rng.uniform(-0.005, 0.005, x.size)
    fluid = get_particle_array(name="fluid", x=x, y=y, h=0.045, m=0.0012,
                               rho=1.0 + 0.1 * rng.random(x.size), p=np.sin(3 * x) + y,
                               u=np.cos(2 * y) * x)
    wx, wy = (a.ravel() for a in np.mgrid[0:1:30j, -0.1:-0.03:3j])
    if periodic:
        wx = wx * 29 / 30 + 1 / 60
    wall = get_particle_array(name="wall", x=wx, y=wy, h=0.05, m=0.0013, rho=1.05,
                              p=0.5 + wx, u=np.zeros_like(wx))
    return fluid, wall


@pytest.mark.mpi
@pytest.mark.parametrize("periodic", [False, True], ids=["walls", "periodic_x"])
def test_every_method_over_distributed_arrays_equals_serial(periodic):
    """Arrays spread over the ranks by a ParallelManager (the run's kernel
    radius 2 h: halos shallower than the Gaussian's 3 h), two sources, the
    default grid and points near the ranks' boundaries: every method and
    user equations give every rank what a serial interpolation over the
    whole arrays gives, to round-off; in a domain periodic in x too (the
    run's box: the periodic images come from it, against a serial
    interpolation given that domain). Ranks that ask for different points
    all get a ValueError (none waits)."""
    from psph.base.nnps import DomainManager
    from psph.parallel.communicator import get_communicator

    comm = get_communicator()
    serial_arrays, parts, pm = distributed_two_arrays(comm, periodic)
    assert comm.allreduce(int(parts[0].num_real_particles < 540), "sum") == comm.size
    rng = np.random.default_rng(8)
    points = dict(x=rng.uniform(-0.05, 1.05, 60), y=rng.uniform(-0.12, 0.65, 60))

    def both(**options):
        dm = DomainManager(xmin=0.0, xmax=1.0, periodic_in_x=True) if periodic else None
        return (Interpolator(serial_arrays, domain_manager=dm, **options),
                Interpolator(parts, **options))

    for method in Interpolator.METHODS:
        serial, parallel = both(**points, method=method)
        for prop in ("p", "u", "rho"):
            for comp in range(3 if method == "order1" else 1):
                a = parallel.interpolate(prop, comp)
                b = serial.interpolate(prop, comp)
                np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max(),
                                           err_msg=f"{method} {prop} {comp}")
                assert np.abs(b).max() > 0.1
    serial, parallel = both(num_points=900)
    assert parallel.x.shape == serial.x.shape
    np.testing.assert_array_equal(parallel.x, serial.x)
    np.testing.assert_allclose(parallel.interpolate("p"), serial.interpolate("p"),
                               rtol=1e-12, atol=1e-12)
    from psph.tools.interpolator import InterpolateSPH
    custom = dict(**points, equations=[InterpolateSPH("interpolate", ["fluid", "wall"])])
    serial, parallel = both(**custom)
    np.testing.assert_allclose(parallel.interpolate("p"), serial.interpolate("p"),
                               rtol=1e-12, atol=1e-12)
    # each rank its own points (some ranks more, one none): each gets its
    # own points' values, a serial interpolation's at them, every method
    count = (3, 0, 9)[comm.rank]
    mine = dict(x=rng.uniform(-0.05, 1.05, count), y=rng.uniform(-0.12, 0.65, count))
    for method in Interpolator.METHODS:
        serial, parallel = both(**mine, method=method)
        for comp in range(2 if method == "order1" else 1):
            a = parallel.interpolate("p", comp)
            b = serial.interpolate("p", comp)
            assert a.shape == b.shape == mine["x"].shape
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12,
                                       err_msg=f"own points: {method} {comp}")
    assert comm.allreduce(float(np.abs(b).max()) if b.size else 0.0, "max") > 0.1
    # another property on one rank: every rank says so
    odd = Interpolator(parts, **points)
    with pytest.raises(ValueError, match=f"rank 0 and rank {comm.size - 1} differ in the "
                                         "property"):
        odd.interpolate("p" if comm.rank != comm.size - 1 else "u")


@pytest.mark.mpi
def test_an_interpolator_over_one_ranks_part_of_a_run_warns(tmp_path_factory):
    """With ``collective=False`` an Interpolator keeps to this rank's arrays
    as they are (own particles and the halo copies of the run's kernel):
    values near other ranks' particles differ from a serial run's. It says
    so, once, instead of silently."""

    from psph.parallel.communicator import get_communicator
    from psph.tools.interpolator import RankPartInterpolationWarning

    comm = get_communicator()
    got = []
    Sampled = sampling_shear(lambda fluid, interp: got.append(interp.interpolate("u")),
                             collective=False)

    out = comm.bcast(str(tmp_path_factory.mktemp("interp")) if comm.rank == 0 else None)
    with pytest.warns(RankPartInterpolationWarning, match="'fluid' is this rank's part of a "
                      "run on several MPI ranks") as caught:
        Sampled(fname="sampled").run(["--nx", "12", "--max-steps", "2", "--disable-output",
                                      "-q", "--no-progress", "-d", out])
    assert len([w for w in caught if w.category is RankPartInterpolationWarning]) == 1
    assert len(got) == 2


#: an Interpolator over a run's arrays, distributed over the job's ranks
DISTRIBUTED_INTERPOLATOR = """
    import numpy as np
    from psph.base.utils import get_particle_array
    from psph.parallel.communicator import get_communicator
    from psph.parallel.manager import ParallelManager
    from psph.tools.interpolator import Interpolator

    comm = get_communicator()
    x = np.linspace(0.0, 1.0, 40) if comm.rank == 0 else np.zeros(0)
    fluid = get_particle_array(name="fluid", x=x, h=0.05, m=0.025, rho=1.0, p=x)
    pm = ParallelManager([fluid], dim=1, comm=comm)
    pm.distribute()
    interp = Interpolator([fluid], x=np.linspace(0.1, 0.9, 5))
"""

#: rank 0 interpolates over a two-rank run's arrays, rank 1 does not (it ends)
ONE_RANK_CALLS = DISTRIBUTED_INTERPOLATOR + """
    if comm.rank == 0:
        interp.interpolate("p")
        print("not reached", flush=True)
"""


def test_a_rank_that_does_not_interpolate_ends_the_job_not_a_hang(tmp_path):
    """Interpolation over a run's arrays is collective: when one rank never
    calls it, the others do not wait forever (the collective watchdog sees
    the rank that ended and ends the job, naming it, the call and what to
    do)."""
    from test_parallel_guard import run_on_two_ranks

    out, text = run_on_two_ranks(tmp_path, "one_rank.py", ONE_RANK_CALLS, timeout=120)
    assert out.returncode != 0, text
    assert "but rank 1 has exited" in out.stderr, text
    assert "(in Interpolator.interpolate)" in out.stderr, text
    assert "Make the call on every rank" in out.stderr, text
    assert "not reached" not in out.stdout, text


#: rank 0 interpolates in the run's loop, rank 1 goes on to the loop's next
#: collective (PySPH's ``if rank == 0: interp.interpolate(...)``)
ONE_RANK_CALLS_IN_THE_RUN = DISTRIBUTED_INTERPOLATOR + """
    for step in range(3):
        if comm.rank == 0 and step == 1:
            interp.interpolate("p")
        comm.allreduce(float(step), "max")  # (the step's time step, say)
    print("not reached", flush=True)
"""


@pytest.mark.parametrize("ranks", [2, 3])
def test_a_rank_that_skips_an_interpolate_in_the_run_is_named_early(tmp_path, ranks):
    """A rank that skips a collective interpolate and goes on to the run's
    next collective: the job ended only through the watchdog's timeout
    (30 minutes by default). The rank waiting in the interpolate now asks
    the others where they are after a second, and the job ends with a
    message naming the call, where the other ranks wait and what to do."""
    import subprocess
    import sys
    import textwrap
    import time

    from test_parallel_guard import clean_env

    from psph.parallel.launcher import mpiexec_command
    script = tmp_path / "skip.py"
    script.write_text(textwrap.dedent(ONE_RANK_CALLS_IN_THE_RUN))
    t0 = time.monotonic()
    out = subprocess.run([*mpiexec_command(ranks), sys.executable, str(script)],
                         env=clean_env(), capture_output=True, text=True, timeout=120,
                         cwd=tmp_path)
    text = out.stdout + out.stderr
    assert time.monotonic() - t0 < 60, text
    assert out.returncode != 0 and "not reached" not in text, text
    assert f"psph: rank 0 of {ranks} waits in Interpolator.interpolate (called at skip.py:" \
        in text, text
    assert "but rank 1 waits in another collective call (allreduce at skip.py:" in text, text
    assert "Make the call on every rank and use its values on the rank" in text, text
    assert "collective watchdog: rank" not in text  # (not the timeout's message)


@pytest.mark.mpi
@pytest.mark.parametrize("periodic", [False, True], ids=["walls", "periodic_x"])
def test_order1_over_distributed_arrays_gathers_no_particles(periodic):
    """``'order1'`` over a run's parts sums each rank's own particles'
    moments and adds the ranks' sums: no rank gathers the whole run's
    particles (it did: one allgather of every property of every particle).
    Every object the ranks exchange by allgather, gather or bcast is small
    (the call's checks), the halo for the summation densities carries a
    part of the other ranks' particles, and the densities ``order1`` leaves
    in ``rho`` are a serial interpolation's (by gid, to 1e-12). User
    equations still gather (the recording sees it)."""
    import pickle

    from psph.base.nnps import DomainManager
    from psph.parallel.communicator import get_communicator
    from psph.tools.interpolator import InterpolateSPH

    comm = get_communicator()
    serial_arrays, parts, pm = distributed_two_arrays(comm, periodic, seed=5)
    total = sum(pa.get_number_of_particles() for pa in serial_arrays)
    rng = np.random.default_rng(4)
    points = dict(x=rng.uniform(-0.05, 1.05, 40), y=rng.uniform(-0.12, 0.65, 40))
    dm = DomainManager(xmin=0.0, xmax=1.0, periodic_in_x=True) if periodic else None
    serial = Interpolator(serial_arrays, domain_manager=dm, **points, method="order1")
    parallel = Interpolator(parts, **points, method="order1")

    objects, halo = [], []
    originals = {name: getattr(comm, name) for name in ("allgather", "gather", "bcast",
                                                          "alltoallv_flat")}

    def recording(name):
        def call(obj, *args, **kwargs):
            if name == "alltoallv_flat":
                halo.append(int(np.asarray(obj).nbytes))
            else:
                objects.append(len(pickle.dumps(obj)))
            return originals[name](obj, *args, **kwargs)
        return call

    for name in originals:
        setattr(comm, name, recording(name))
    try:
        for comp in range(3):
            got = parallel.interpolate("p", comp)
            want = serial.interpolate("p", comp)
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max(),
                                       err_msg=f"comp {comp}")
        assert objects and max(objects) < 2000, objects
        # the halo sent per call: its copies carry 10 properties of 8 bytes
        per_call = sum(halo) / 3
        assert halo and per_call < 0.5 * total * 80, (per_call, total * 80)
        for pa, whole in zip(parts, serial_arrays):
            n = pa.num_real_particles
            at = np.searchsorted(whole.get("gid"), pa.get("gid")[:n])
            assert np.array_equal(whole.get("gid")[at], pa.get("gid")[:n])
            np.testing.assert_allclose(pa.get("rho")[:n], whole.get("rho")[at], rtol=1e-12,
                                       err_msg=pa.name)
            assert np.abs(whole.get("rho") - 1.0).max() > 0.05  # (summed, not the start's)
        objects.clear()
        custom = Interpolator(parts, **points,
                              equations=[InterpolateSPH("interpolate", ["fluid", "wall"])])
        custom.interpolate("p")
        assert max(objects) > 2000  # (user equations gather: the recording sees it)
    finally:
        for name in originals:
            delattr(comm, name)


#: a correct job: rank 1 is slow before a gather to rank 2; rank 0 leaves the
#: gather at once and waits in a labelled block while rank 2 still waits in
#: the gather (behind, not skipping)
BEHIND_NOT_SKIPPING = """
    import time
    from psph.parallel.communicator import get_communicator
    comm = get_communicator()
    wd = comm.watchdog
    if comm.rank == 1:
        time.sleep(3.0)
    comm.gather(comm.rank, root=2)
    with wd.labelled("Interpolator.interpolate", "advice"):
        comm.allreduce(1.0, "sum")
    comm.send(1, (comm.rank + 1) % comm.size)  # (point-to-point: not counted as
    comm.recv((comm.rank - 1) % comm.size)      # collectives)
    with wd.labelled("Interpolator.interpolate", "advice"):
        comm.allreduce(1.0, "sum")
    print(f"done {comm.rank}", flush=True)  # (one write: print's parts interleaved across ranks)
"""


def test_a_rank_behind_in_an_earlier_collective_is_not_taken_for_one_that_skipped(tmp_path):
    """The labelled check ended a correct job: a rank still waiting in an
    earlier collective that has not completed for it (a gather to a root
    that waits for a slow rank) is behind, not elsewhere; the ranks' counts
    of collectives tell the two apart."""
    import subprocess
    import sys
    import textwrap

    from test_parallel_guard import clean_env

    from psph.parallel.launcher import mpiexec_command
    script = tmp_path / "behind.py"
    script.write_text(textwrap.dedent(BEHIND_NOT_SKIPPING))
    out = subprocess.run([*mpiexec_command(3), sys.executable, str(script)],
                         env=clean_env(), capture_output=True, text=True, timeout=120,
                         cwd=tmp_path)
    text = out.stdout + out.stderr
    assert "waits in another collective call" not in text, text
    assert out.returncode == 0, text
    assert all(f"done {r}" in out.stdout for r in range(3)), text
