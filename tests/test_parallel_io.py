"""Output and restart on several ranks: no gather, bounded pieces, files equal
by gid whatever the number of ranks that wrote or read them.

Run under ``mpiexec -n 2`` and ``-n 3`` with ``--with-mpi``. Groups of 1, 2,
... ranks of the job (sub-communicators) write and read, so that a job of
N ranks checks every pair of writer and reader counts up to N.
"""

import os
import sys
import tracemalloc

import numpy as np
import pytest

from psph.base.utils import get_particle_array
from psph.parallel.communicator import MPICommunicator, get_communicator, install_parallel_reducer
from psph.parallel.testing import assert_all_ranks, shared_tempdir
from psph.solver import io
from psph.solver.share import Share

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLES = os.path.join(ROOT, "examples")


def shared_dir(comm):
    return shared_tempdir(comm, "psph-mpi-io-")


def whole_scene(n=700):
    """The same arrays on every rank: scalars, vectors, ints, longs."""
    rng = np.random.default_rng(42)
    fluid = get_particle_array(name="fluid", x=rng.random(n), y=rng.random(n),
                               rho=1000 + rng.random(n), m=rng.random(n), h=0.1)
    fluid.add_property("acc", stride=3, data=rng.random(3 * n))
    fluid.add_property("sigma", stride=9, data=rng.random(9 * n), default=-1.0)
    fluid.add_property("count", type="int", data=rng.integers(-9, 9, n))
    fluid.add_property("big", type="long", data=rng.integers(2**40, 2**41, n))
    fluid.add_constant("c0", [1.5, 2.5])
    wall = get_particle_array(name="wall", x=rng.random(5), y=rng.random(5), h=0.1)
    return [fluid, wall]


def my_share(arrays, share):
    return [pa.extract_particles(np.arange(*share.range(pa.get_number_of_particles())))
            for pa in arrays]


def same_bits(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def differences(loaded, reference):
    """What differs between two loaded files (arrays sorted by gid)."""
    problems = []
    for name, ref in reference["arrays"].items():
        got = loaded["arrays"].get(name)
        if got is None:
            problems.append(f"no array {name!r}")
            continue
        for pname, arr in ref.properties.items():
            if pname == "pid":
                continue  # the writing rank
            if not same_bits(got.properties.get(pname), arr):
                problems.append(f"{name}.{pname} differs")
        if set(got.constants) != set(ref.constants):
            problems.append(f"{name}: constants differ")
    return problems


@pytest.mark.mpi
def test_files_written_and_read_on_any_rank_count(monkeypatch):
    comm = get_communicator()
    base = shared_dir(comm)
    scene = whole_scene()
    # No rank may gather: the writer and the reader only exchange counts.
    monkeypatch.setattr(MPICommunicator, "gatherv_flat",
                        lambda *a, **k: pytest.fail("output gathered particles"))
    problems = []
    limit = 100
    for k in range(1, comm.size + 1):
        sub = comm.split(0 if comm.rank < k else 1)
        if comm.rank < k:
            io.buffer_stats.reset()
            io.dump(os.path.join(base, f"w{k}.hdf5"), my_share(scene, Share(sub.rank, k)),
                    {"t": 0.25, "iteration": 3}, for_restart=True, mpi_comm=sub,
                    buffer_bytes=limit)
            # A sigma row (72 bytes) is the largest piece under a 100-byte limit.
            if not 0 < io.buffer_stats.largest <= limit:
                problems.append(f"{k} writers: a piece of {io.buffer_stats.largest} bytes")
        comm.barrier()
    if comm.rank == 0:
        io.dump(os.path.join(base, "serial.hdf5"), scene, {"t": 0.25, "iteration": 3},
                for_restart=True)
        reference = io.load(os.path.join(base, "serial.hdf5"))
        for k in range(1, comm.size + 1):
            got = io.load(os.path.join(base, f"w{k}.hdf5"))
            problems += [f"written on {k}: {p}" for p in differences(got, reference)]
            if got["solver_data"]["iteration"] != 3:
                problems.append(f"written on {k}: solver data {got['solver_data']}")
    comm.barrier()
    # Every file, read back in shares by 1 .. N ranks, gives every particle once.
    for k in range(1, comm.size + 1):
        path = os.path.join(base, f"w{k}.hdf5")
        for m in range(1, comm.size + 1):
            part = None
            if comm.rank < m:
                io.buffer_stats.reset()
                part = io.load_share(path, comm.rank, m, buffer_bytes=limit)
                if io.buffer_stats.pieces and io.buffer_stats.largest > limit:
                    problems.append(f"read by {m}: a piece of {io.buffer_stats.largest} bytes")
            pieces = comm.allgather(None if part is None else
                                    {n: (pa.gid.copy(), pa.sigma.copy() if n == "fluid"
                                         else pa.x.copy())
                                     for n, pa in part["arrays"].items()})
            pieces = [p for p in pieces if p is not None]
            for pa in scene:
                gid = np.concatenate([p[pa.name][0] for p in pieces])
                order = np.argsort(gid)
                if not np.array_equal(gid[order], np.arange(pa.get_number_of_particles())):
                    problems.append(f"file of {k} read by {m}: {pa.name} gids {gid}")
                    continue
                values = np.concatenate([p[pa.name][1] for p in pieces])
                stride = 9 if pa.name == "fluid" else 1
                ref = pa.sigma if pa.name == "fluid" else pa.x
                if not same_bits(values.reshape(-1, stride)[order].ravel(), ref):
                    problems.append(f"file of {k} read by {m}: {pa.name} values differ")
    assert_all_ranks(comm, problems, "files on any rank count")


@pytest.mark.mpi
def test_compressed_files_on_any_rank_count_equal_serial_without_dead_space(monkeypatch):
    """gzip under MPI: a chunk shared by two ranks' rows is written once,
    whole, by the upper rank (the lower one hands its rows on), so a file
    written on k ranks holds the serial file's bits and no chunk is written
    by two ranks. (Each rank completing the chunk compressed it again,
    larger, elsewhere in the file, leaving the first copy's space dead.)"""
    import h5py

    comm = get_communicator()
    base = shared_dir(comm)
    # 64 doubles a chunk: every rank boundary falls inside one, sigma's
    # (9 values a row) chunks end inside rows
    monkeypatch.setattr(io.writer, "CHUNK_BYTES", 512)
    scene = whole_scene(700)
    problems = []
    # the chunks each rank writes into, by file and dataset
    written = set()
    setitem = h5py.Dataset.__setitem__

    def noting(dset, where, value):
        if dset.chunks and isinstance(where, slice) and where.stop > where.start:
            step = dset.chunks[0]
            written.update((dset.file.filename, dset.name, c)
                           for c in range(where.start // step, (where.stop - 1) // step + 1))
        setitem(dset, where, value)

    monkeypatch.setattr(h5py.Dataset, "__setitem__", noting)
    for k in range(1, comm.size + 1):
        sub = comm.split(0 if comm.rank < k else 1)
        if comm.rank < k:
            io.dump(os.path.join(base, f"z{k}.hdf5"), my_share(scene, Share(sub.rank, k)),
                    {}, for_restart=True, mpi_comm=sub, compress=True, buffer_bytes=100)
        comm.barrier()
    monkeypatch.setattr(h5py.Dataset, "__setitem__", setitem)
    everyone = comm.allgather(written)
    for a in range(comm.size):
        for b in range(a + 1, comm.size):
            twice = everyone[a] & everyone[b]
            if twice:
                problems.append(f"ranks {a} and {b} both wrote {len(twice)} chunks, e.g. "
                                f"{sorted(twice)[0][1:]}")
    if comm.rank == 0:
        io.dump(os.path.join(base, "serial.hdf5"), scene, {}, for_restart=True,
                compress=True)
        reference = io.load(os.path.join(base, "serial.hdf5"))
        size = os.path.getsize(os.path.join(base, "serial.hdf5"))
        for k in range(1, comm.size + 1):
            path = os.path.join(base, f"z{k}.hdf5")
            problems += [f"written on {k}: {p}" for p in differences(io.load(path), reference)]
            if os.path.getsize(path) > size + 4096:
                problems.append(f"written on {k}: {os.path.getsize(path)} bytes, "
                                f"serially {size}")
    comm.barrier()
    # a restart's shares read back the same values
    for k in range(1, comm.size + 1):
        part = io.load_share(os.path.join(base, f"z{k}.hdf5"), comm.rank, comm.size)
        mine = my_share(scene, Share(comm.rank, comm.size))[0]
        if not same_bits(part["arrays"]["fluid"].sigma, mine.sigma):
            problems.append(f"file of {k} ranks: rank {comm.rank}'s share of sigma differs")
    assert_all_ranks(comm, problems, "compressed files")


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("compress", [False, True])
def test_no_rank_allocates_more_than_a_piece_while_writing(tmp_path_factory, monkeypatch,
                                                           compress):
    """If any rank gathered the particles (or copied its own), its traced
    allocations would reach the data's size; they stay at a few pieces.
    Compressed (with 4 KiB chunks), a rank hands on under a chunk of each
    dataset and copies no more (it copied each property's rows whole with
    what it was handed: 366 KB on rank 1 of 2)."""
    if compress:
        monkeypatch.setattr(io.writer, "CHUNK_BYTES", 4096)
    comm = get_communicator()
    base = shared_dir(comm)
    n_local = 20000
    rng = np.random.default_rng(comm.rank)
    props = {p: rng.random(n_local) for p in ("x", "y", "z", "u", "v", "w", "rho", "m", "p")}
    pa = get_particle_array(name="fluid", h=0.1, **props)
    pa.gid[:] = comm.exscan_sum(n_local) + np.arange(n_local)
    own = sum(a.nbytes for a in pa.properties.values())
    limit = 16 * 1024
    comm.barrier()
    tracemalloc.start()
    io.dump(os.path.join(base, "big.hdf5"), [pa], {}, for_restart=True, mpi_comm=comm,
            buffer_bytes=limit, compress=compress)
    _, write_peak = tracemalloc.get_traced_memory()
    tracemalloc.reset_peak()
    mine = io.load_share(os.path.join(base, "big.hdf5"), comm.rank, comm.size,
                         buffer_bytes=limit)
    _, read_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    problems = []
    # Own data is ~1.9 MB per rank, the whole file N times that.
    if write_peak > own / 8:
        problems.append(f"writing allocated {write_peak} bytes at once (own data {own})")
    # Reading allocates the rank's share (new arrays) but not more.
    if read_peak > 2.2 * own:
        problems.append(f"reading allocated {read_peak} bytes (own share {own})")
    if mine["arrays"]["fluid"].num_real_particles != n_local:
        problems.append("the share read back has the wrong size")
    assert_all_ranks(comm, problems, "bounded output")


@pytest.mark.mpi
@pytest.mark.parametrize("compress", [False, True])
def test_one_rank_failing_to_write_fails_every_rank_and_leaves_no_file(monkeypatch,
                                                                       compress):
    """... and, compressed, leaves no rows handed on for the next file."""
    comm = get_communicator()
    base = shared_dir(comm)
    target = os.path.join(base, "run_1.hdf5")
    last = comm.size - 1
    original = io.writer._append_hdf5 if comm.size > 1 else io.writer._write_hdf5

    def failing(tmp, *args):
        if comm.rank == last:
            raise OSError("simulated disk full")
        return original(tmp, *args)

    monkeypatch.setattr(io.writer, "_append_hdf5" if comm.size > 1 else "_write_hdf5",
                        failing)
    scene = my_share(whole_scene(50), Share(comm.rank, comm.size))
    problems = []
    try:
        io.dump(target, scene, {}, mpi_comm=comm, compress=compress)
        problems.append("dump did not fail")
    except io.OutputWriteError as exc:
        if f"rank {last}" not in str(exc) or "simulated disk full" not in str(exc):
            problems.append(f"message {exc}")
    comm.barrier()
    if comm.rank == 0 and os.listdir(base):
        problems.append(f"left {os.listdir(base)}")
    monkeypatch.undo()
    io.dump(target, scene, {}, mpi_comm=comm, compress=compress, for_restart=True)
    if comm.rank == 0:
        whole = whole_scene(50)
        io.dump(os.path.join(base, "serial.hdf5"), whole, {}, for_restart=True)
        problems += [f"the next file: {p}" for p in
                     differences(io.load(target), io.load(os.path.join(base, "serial.hdf5")))]
    assert_all_ranks(comm, problems, "failed write")


# -- the solver: write on k ranks, restart on m ranks ------------------------------------

def dam_break_app():
    sys.path.insert(0, EXAMPLES)
    from dam_break import DamBreak2D
    return DamBreak2D


def compare_by_gid(file_a, file_b, props=("x", "y", "u", "v", "rho"), rtol=1e-10):
    a, b = io.load(file_a)["arrays"], io.load(file_b)["arrays"]
    problems = []
    for name in a:
        pa, pb = a[name], b[name]
        if not np.array_equal(pa.gid, pb.gid):
            problems.append(f"{name}: different gids")
            continue
        for p in props:
            va, vb = pa.get(p), pb.get(p)
            err = np.abs(va - vb).max(initial=0.0) / max(np.abs(va).max(initial=0.0), 1e-300)
            if err > rtol:
                problems.append(f"{name}.{p}: max relative difference {err:.3e}")
    return problems


@pytest.mark.mpi
def test_solver_output_and_restart_on_any_rank_count(monkeypatch):
    """The dam break written on k ranks with a 512-byte buffer, restarted from
    its middle output on m ranks, for all k, m up to the job's size: every
    run ends where the uninterrupted serial run ends."""
    comm = get_communicator()
    base = shared_dir(comm)
    app_cls = dam_break_app()
    monkeypatch.setattr(MPICommunicator, "gatherv_flat",
                        lambda *a, **k: pytest.fail("the solver gathered particles"))
    args = ["-q", "--no-plot", "--dx", "0.04", "--io-buffer", str(512 / 2**20)]
    sizes = range(1, comm.size + 1)
    problems = []
    try:
        for k in sizes:
            sub = comm.split(0 if comm.rank < k else 1)
            if comm.rank < k:
                io.buffer_stats.reset()
                app = app_cls(fname="dam_break", comm=sub)
                app.run([*args, "-d", os.path.join(base, f"w{k}"), "--max-steps", "10",
                         "--pfreq", "5"])
                if io.buffer_stats.largest > 512:
                    problems.append(f"{k} ranks: a piece of {io.buffer_stats.largest} bytes")
                # the run's ranks, whose temporaries an abort removes (test_io)
                job = (os.path.abspath(os.path.join(base, f"w{k}")),
                       frozenset(sub.allgather(os.getpid())))
                if k > 1 and io.atomic._JOB != job:
                    problems.append(f"{k} ranks: job writers {io.atomic._JOB}, not {job}")
            comm.barrier()
        for k in sizes:
            middle = os.path.join(base, f"w{k}", "dam_break_5.hdf5")
            for m in sizes:
                sub = comm.split(0 if comm.rank < m else 1)
                if comm.rank < m:
                    app = app_cls(fname="dam_break", comm=sub)
                    app.run([*args, "-d", os.path.join(base, f"r{k}_{m}"), "--max-steps",
                             "10", "--pfreq", "5", "--restart", middle])
                comm.barrier()
    finally:
        install_parallel_reducer(comm)  # the sub-runs installed theirs
    if comm.rank == 0:
        final = os.path.join(base, "w1", "dam_break_10.hdf5")
        for k in sizes:
            problems += [f"written on {k}: {p}" for p in
                         compare_by_gid(final, os.path.join(base, f"w{k}", "dam_break_10.hdf5"))]
            for m in sizes:
                last = io.get_files(os.path.join(base, f"r{k}_{m}"), "dam_break")[-1]
                if os.path.basename(last) != "dam_break_10.hdf5":
                    problems.append(f"restart {k}->{m}: last output {last}")
                    continue
                problems += [f"restart {k}->{m}: {p}" for p in compare_by_gid(final, last)]
        # Written serially and restarted serially: exactly the same bits.
        problems += [f"serial restart: {p}" for p in
                     compare_by_gid(final, os.path.join(base, "r1_1", "dam_break_10.hdf5"),
                                    rtol=0.0)]
    assert_all_ranks(comm, problems, "solver output and restart")


@pytest.mark.mpi
def test_the_writers_summary_of_a_parallel_file_is_what_the_file_holds():
    """The XDMF update takes rank 0's summary of the file dump has just
    written on every rank (io.xdmf.note_written) instead of reading its
    metadata back: the totals over the ranks, the layouts and the time are
    what the file holds, and the series is the one read back, byte for
    byte."""
    from psph.solver.io import xdmf
    comm = get_communicator()
    base = shared_dir(comm)
    scene = whole_scene()
    share = Share(comm.rank, comm.size)
    cache: dict = {}
    for it in (0, 5, 10):
        path = io.dump(io.output_filename(base, "run", it), my_share(scene, share),
                       {"t": 0.1 * it, "iteration": it}, for_restart=True, mpi_comm=comm)
        if comm.rank == 0:
            io.update_xdmf(base, "run", cache=cache)
    problems = []
    if comm.rank == 0:
        stamp, known = xdmf._WRITTEN[os.path.abspath(path)]
        xdmf.REUSE_WRITTEN = False
        try:
            read = xdmf._summary(path)
            whole = io.write_xdmf(io.get_files(base, "run"), os.path.join(base, "back.xdmf"))
        finally:
            xdmf.REUSE_WRITTEN = True
        if known != read:
            problems.append(f"the writer's summary {known} is not the file's {read}")
        if known["arrays"]["fluid"]["num_particles"] != 700:
            problems.append("not the total over the ranks")
        appended = open(os.path.join(base, "run.xdmf"), "rb").read()
        if appended != open(whole, "rb").read().replace(b"back", b"run"):
            problems.append("the appended series differs from the one read back")
    assert_all_ranks(comm, problems)
