"""Tests of psph.solver.io (HDF5 output, restart files, XDMF) and psph.solver.utils."""

import inspect
import os
import subprocess
import sys
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

import psph.solver.io as io
from psph.base.particle_array import ParticleArray
from psph.base.utils import get_particle_array
from psph.solver import utils
from psph.solver.io import (
    ArrayData,
    OutputFileError,
    OutputWriteError,
    array_data,
    concatenate_array_data,
    dump,
    file_info,
    get_files,
    iter_output,
    load,
    load_share,
    output_filename,
    update_xdmf,
    write_xdmf,
)


def same_bits(a, b):
    """True if two arrays have the same dtype, shape and bytes."""
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def make_fluid(n=7, seed=0):
    rng = np.random.default_rng(seed)
    pa = get_particle_array(name="fluid", x=rng.random(n), y=rng.random(n), z=rng.random(n),
                            m=rng.random(n), h=0.1, rho=1000.0 + rng.random(n))
    pa.add_property("count", type="int", data=rng.integers(-5, 5, n), default=3)
    pa.add_property("big", type="long", data=rng.integers(2**40, 2**41, n))
    pa.add_property("acc", stride=3, data=rng.random(3 * n))
    pa.add_property("sigma", stride=9, data=rng.random(9 * n), default=-1.5)
    pa.add_constant("c0", 12.5)
    pa.add_constant("ids", np.array([3, 1, 2], dtype=np.int64))
    pa.add_constant("gravity", [0.0, -9.81, 0.0])
    pa.add_output_arrays(["acc", "count"])
    return pa


def make_with_remote():
    """An array with local, remote and ghost particles."""
    pa = get_particle_array(name="halo", x=np.arange(6.0), y=np.arange(6.0) * 2,
                            tag=np.array([0, 1, 0, 2, 0, 1], dtype=np.int32),
                            gid=np.array([10, 11, 12, 13, 14, 15]))
    pa.add_property("vec", stride=3, data=np.arange(18.0))
    return pa


def assert_same_array(loaded, ref):
    assert loaded.name == ref.name
    assert set(loaded.properties) == set(ref.properties)
    for pname, arr in ref.properties.items():
        assert loaded.stride[pname] == ref.stride[pname], pname
        assert same_bits(loaded.properties[pname], arr), pname
    assert set(loaded.constants) == set(ref.constants)
    for cname, value in ref.constants.items():
        assert same_bits(loaded.constants[cname], value), cname
    assert loaded.output_property_arrays == ref.output_property_arrays


# -- round trip -------------------------------------------------------------------

def test_round_trip_detailed_is_bitwise(tmp_path):
    fluid = make_fluid()
    empty = get_particle_array(name="empty")
    empty.add_property("acc", stride=3)
    halo = make_with_remote()
    fn = dump(tmp_path / "run_0.hdf5", [fluid, empty, halo], {"t": 0.5}, detailed_output=True)
    assert fn == str(tmp_path / "run_0.hdf5")
    data = load(fn)
    assert list(data["arrays"]) == ["fluid", "empty", "halo"]
    assert_same_array(data["arrays"]["fluid"], fluid)
    assert data["arrays"]["empty"].get_number_of_particles() == 0
    assert_same_array(data["arrays"]["empty"], empty)
    # only_real (the default): the remote and ghost copies are not written.
    got = data["arrays"]["halo"]
    real = halo.extract_particles(np.flatnonzero(halo.properties["tag"] == 0))
    assert got.get_number_of_particles() == 3
    assert_same_array(got, real)
    assert list(got.gid) == [10, 12, 14]
    assert data["info"]["detailed_output"] is True and data["info"]["only_real"] is True


def test_types_defaults_and_property_order_are_kept(tmp_path):
    fluid = make_fluid()
    fluid.add_property("f32", type="float", data=np.linspace(0, 1, 7))
    fluid.add_property("u32", type="unsigned int", data=np.arange(7))
    dump(tmp_path / "a.hdf5", [fluid], {}, detailed_output=True)
    got = load(tmp_path / "a.hdf5")["arrays"]["fluid"]
    for pname in fluid.properties:
        assert got.get_property_type(pname) == fluid.get_property_type(pname), pname
    assert got.get_property_type("big") == "long" and got.get_property_type("count") == "int"
    assert list(got.properties) == list(fluid.properties)
    assert got.default_values["count"] == 3 and got.default_values["sigma"] == -1.5
    got.extend(2)
    assert list(got.count[-2:]) == [3, 3]
    assert np.all(got.sigma[-18:] == -1.5)


def test_only_real_false_keeps_remote_and_ghost(tmp_path):
    halo = make_with_remote()
    dump(tmp_path / "a.hdf5", [halo], {}, detailed_output=True, only_real=False)
    got = load(tmp_path / "a.hdf5")["arrays"]["halo"]
    assert_same_array(got, halo)
    assert got.num_real_particles == 3
    assert list(got.properties["tag"]) == list(halo.properties["tag"])


def test_only_real_with_tags_changed_without_align(tmp_path):
    pa = get_particle_array(name="f", x=np.arange(5.0))
    pa.properties["tag"][:] = [1, 0, 0, 2, 0]   # not aligned, num_real_particles stale
    dump(tmp_path / "a.hdf5", [pa], {})
    got = load(tmp_path / "a.hdf5")["arrays"]["f"]
    assert list(got.x) == [1.0, 2.0, 4.0]


def test_output_arrays_selection(tmp_path):
    fluid = make_fluid()
    dump(tmp_path / "out.hdf5", [fluid], {})
    with h5py.File(tmp_path / "out.hdf5", "r") as f:
        written = list(f["particles/fluid/arrays"])
        assert f["particles/fluid/arrays/acc"].attrs["stride"] == 3
        assert f["particles/fluid/arrays/acc"].attrs["type"] == "double"
        assert f["particles/fluid/arrays/count"].attrs["type"] == "int"
    assert written == fluid.output_property_arrays
    assert "sigma" not in written and "big" not in written
    got = load(tmp_path / "out.hdf5")
    assert got["info"]["detailed_output"] is False
    assert got["arrays"]["fluid"].output_property_arrays == fluid.output_property_arrays
    for pname in written:
        assert same_bits(got["arrays"]["fluid"].properties[pname], fluid.properties[pname])

    dump(tmp_path / "restart.hdf5", [fluid], {}, for_restart=True)
    with h5py.File(tmp_path / "restart.hdf5", "r") as f:
        assert list(f["particles/fluid/arrays"]) == list(fluid.properties)
        assert bool(f.attrs["detailed_output"]) is True
    with pytest.raises(ValueError, match="restart"):
        dump(tmp_path / "bad.hdf5", [fluid], {}, for_restart=True, only_real=False)


def test_compressed_round_trip(tmp_path):
    fluid = make_fluid(n=500)
    dump(tmp_path / "c.hdf5", [fluid], {}, detailed_output=True, compress=True)
    with h5py.File(tmp_path / "c.hdf5", "r") as f:
        assert f["particles/fluid/arrays/x"].compression == "gzip"
    assert_same_array(load(tmp_path / "c.hdf5")["arrays"]["fluid"], fluid)


def test_extension_added_and_dict_of_arrays(tmp_path):
    fluid = make_fluid()
    fn = dump(str(tmp_path / "noext"), {"fluid": fluid}, {"t": 1.0})
    assert fn.endswith("noext.hdf5") and os.path.exists(fn)
    assert list(load(fn)["arrays"]) == ["fluid"]


# -- solver data and parameters ------------------------------------------------------

def test_solver_data_and_parameters_round_trip(tmp_path):
    sd = {"t": 0.125, "dt": 1e-4, "iteration": 4000, "count": 7, "scheme": "wcsph",
          "adaptive": True, "n_ranks": np.int32(3), "tf": np.float32(2.5), "cfl": 0.1,
          "bounds": np.array([0.0, 1.0, -2.0]), "names": ["fluid", "wall"]}
    params = {"tf": 2.5, "nx": 40, "opts": {"kernel": "WendlandQuintic", "alpha": [0.1, 0.2]},
              "flag": None, "np_value": np.float64(3.5), "np_array": np.arange(3)}
    dump(tmp_path / "a.hdf5", [make_fluid()], sd, parameters=params)
    got = load(tmp_path / "a.hdf5")
    s = got["solver_data"]
    assert s["t"] == 0.125 and type(s["t"]) is float
    assert s["dt"] == 1e-4 and type(s["dt"]) is float
    assert s["iteration"] == 4000 and type(s["iteration"]) is int
    assert s["count"] == 7 and type(s["count"]) is int
    assert s["scheme"] == "wcsph" and s["adaptive"] is True and s["n_ranks"] == 3
    assert s["tf"] == 2.5 and s["cfl"] == 0.1 and type(s["cfl"]) is float
    assert same_bits(s["bounds"], np.array([0.0, 1.0, -2.0]))
    assert s["names"] == ["fluid", "wall"]
    assert got["parameters"] == {"tf": 2.5, "nx": 40, "flag": None, "np_value": 3.5,
                                 "opts": {"kernel": "WendlandQuintic", "alpha": [0.1, 0.2]},
                                 "np_array": [0, 1, 2]}
    with h5py.File(tmp_path / "a.hdf5", "r") as f:
        assert f.attrs["format"] == io.FORMAT_NAME
        assert f.attrs["format_version"] == io.FORMAT_VERSION
        assert f.attrs["psph_version"] == __import__("psph").__version__


def test_solver_data_defaults(tmp_path):
    dump(tmp_path / "a.hdf5", [make_fluid()], None)
    got = load(tmp_path / "a.hdf5")
    assert got["solver_data"] == {"t": 0.0, "dt": 0.0, "iteration": 0, "count": 0}
    assert got["parameters"] == {}


@pytest.mark.parametrize("sd, key", [({"t": "soon"}, "t"), ({"iteration": 1.5}, "iteration"),
                                     ({"extra": None}, "extra"), ({"obj": object()}, "obj"),
                                     ({"huge": np.zeros(100000)}, "huge")])
def test_bad_solver_data_names_key_and_file(tmp_path, sd, key):
    target = tmp_path / "a.hdf5"
    with pytest.raises((TypeError, ValueError)) as err:
        dump(target, [make_fluid()], sd)
    assert repr(key) in str(err.value) and "a.hdf5" in str(err.value)
    assert not target.exists()


def test_bad_parameters_name_key(tmp_path):
    with pytest.raises(TypeError, match="'kernel'"):
        dump(tmp_path / "a.hdf5", [make_fluid()], {}, parameters={"tf": 1, "kernel": object()})
    with pytest.raises(TypeError, match="dict"):
        dump(tmp_path / "a.hdf5", [make_fluid()], {}, parameters=[1, 2])


# -- atomic write --------------------------------------------------------------------

def crash_on_dataset(monkeypatch, after):
    """Make h5py's create_dataset raise on call number ``after`` + 1."""
    original = h5py.Group.create_dataset
    calls = {"n": 0}

    def failing(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] > after:
            raise OSError("simulated disk failure")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", failing)
    return calls


def test_crash_mid_write_leaves_old_file_intact(tmp_path, monkeypatch):
    target = tmp_path / "run_10.hdf5"
    old = make_fluid(seed=1)
    dump(target, [old], {"t": 1.0, "iteration": 10})
    before = target.read_bytes()

    calls = crash_on_dataset(monkeypatch, after=3)
    with pytest.raises(OutputWriteError) as err:
        dump(target, [make_fluid(seed=2)], {"t": 2.0, "iteration": 10}, detailed_output=True)
    assert calls["n"] == 4
    assert "run_10.hdf5" in str(err.value) and "simulated disk failure" in str(err.value)
    assert isinstance(err.value.__cause__, OSError)
    monkeypatch.undo()

    assert sorted(os.listdir(tmp_path)) == ["run_10.hdf5"]   # temp file removed
    assert target.read_bytes() == before
    data = load(target)
    assert data["solver_data"]["t"] == 1.0
    assert_same_array(data["arrays"]["fluid"].extract_particles(
        np.arange(7), props=old.output_property_arrays),
        old.extract_particles(np.arange(7), props=old.output_property_arrays))


def test_crash_mid_write_without_old_file_leaves_nothing(tmp_path, monkeypatch):
    crash_on_dataset(monkeypatch, after=1)
    target = tmp_path / "run_0.hdf5"
    with pytest.raises(OutputWriteError, match="run_0.hdf5"):
        dump(target, [make_fluid()], {})
    monkeypatch.undo()
    assert os.listdir(tmp_path) == []


def test_temporary_name_is_hidden_in_same_directory(tmp_path, monkeypatch):
    seen = []
    original = io.writer._write_hdf5

    def spy(tmp, *args):
        seen.append(tmp)
        original(tmp, *args)
        assert os.path.exists(tmp) and not (tmp_path / "x.hdf5").exists()

    monkeypatch.setattr(io.writer, "_write_hdf5", spy)
    dump(tmp_path / "x.hdf5", [make_fluid()], {})
    assert os.path.dirname(seen[0]) == str(tmp_path)
    assert os.path.basename(seen[0]) == f".x.hdf5.tmp-{os.getpid()}"
    assert sorted(os.listdir(tmp_path)) == ["x.hdf5"]


def test_missing_directory_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere"):
        dump(tmp_path / "nowhere" / "a.hdf5", [make_fluid()], {})


# -- errors on reading ----------------------------------------------------------------

def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing_3.hdf5"):
        load(tmp_path / "missing_3.hdf5")


def test_not_hdf5(tmp_path):
    path = tmp_path / "notes.hdf5"
    path.write_text("just text\n")
    with pytest.raises(OutputFileError, match="notes.hdf5.*not an HDF5 file"):
        load(path)


def test_hdf5_but_not_psph(tmp_path):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("x", data=np.arange(3))
    with pytest.raises(OutputFileError, match="other.h5.*'format'"):
        load(path)


def test_psph_file_missing_group(tmp_path):
    path = tmp_path / "half.hdf5"
    dump(path, [make_fluid()], {})
    with h5py.File(path, "a") as f:
        del f["particles"]
    with pytest.raises(OutputFileError, match="half.hdf5.*'/particles'"):
        load(path)


def test_newer_format_version_refused(tmp_path):
    path = tmp_path / "new.hdf5"
    dump(path, [make_fluid()], {})
    with h5py.File(path, "a") as f:
        f.attrs["format_version"] = np.int64(io.FORMAT_VERSION + 1)
    with pytest.raises(OutputFileError, match="new.hdf5.*newer"):
        load(path)


def test_dataset_of_wrong_length_names_array_and_property(tmp_path):
    path = tmp_path / "cut.hdf5"
    dump(path, [make_fluid()], {}, detailed_output=True)
    with h5py.File(path, "a") as f:
        acc = f["particles/fluid/arrays/acc"]
        attrs = dict(acc.attrs)
        short = acc[:-4]
        del f["particles/fluid/arrays/acc"]
        new = f["particles/fluid/arrays"].create_dataset("acc", data=short)
        new.attrs.update(attrs)
    with pytest.raises(OutputFileError) as err:
        load(path)
    msg = str(err.value)
    assert "cut.hdf5" in msg and "'fluid'" in msg and "'acc'" in msg and "17" in msg
    with pytest.raises(OutputFileError, match="'acc'"):
        file_info(path)


def test_dataset_of_wrong_type_is_reported(tmp_path):
    path = tmp_path / "t.hdf5"
    dump(path, [make_fluid()], {}, detailed_output=True)
    with h5py.File(path, "a") as f:
        f["particles/fluid/arrays/count"].attrs["type"] = "double"
    with pytest.raises(OutputFileError, match="'count'.*'double'"):
        load(path)


def test_truncated_file_names_file(tmp_path):
    path = tmp_path / "trunc_5.hdf5"
    dump(path, [make_fluid(n=2000)], {}, detailed_output=True)
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(OutputFileError, match="trunc_5.hdf5"):
        load(path)


def test_a_directory_for_a_file_names_its_newest_output(tmp_path):
    """``--restart run_output`` (the directory, not a file of it)."""
    with pytest.raises(OutputFileError, match=r"is a directory, not a psph output file "
                                              r"\(and it holds no output files\)"):
        load_share(tmp_path)
    for it in (5, 40, 100):
        dump(tmp_path / f"run_{it}.hdf5", [make_fluid(n=3)], {})
    (tmp_path / "run.xdmf").write_text("")
    newest = str(tmp_path / "run_100.hdf5")
    with pytest.raises(OutputFileError, match=f"its newest output file is '{newest}'"):
        load_share(tmp_path)


def test_an_output_file_reserves_at_least_its_own_size(tmp_path, monkeypatch):
    """Rank 0 claims the file's size before HDF5 writes (a full disk then
    stops the run cleanly instead of crashing the process at exit). The
    claim was the number of ranks in bytes: a disk with room for 1 byte
    passed it, and the run died of a segmentation fault."""
    from psph.solver.io import atomic
    claimed = []
    real = atomic.reserve_space
    monkeypatch.setattr(atomic, "reserve_space",
                        lambda tmp, nbytes: (claimed.append(nbytes), real(tmp, nbytes)))
    pa = get_particle_array(name="fluid", x=np.arange(5000.0), y=np.ones(5000))
    fn = dump(tmp_path / "big_0.hdf5", [pa], {"t": 0.0})
    assert len(claimed) == 1 and claimed[0] >= os.path.getsize(fn) > 5000 * 16


def test_damaged_headers_name_the_file(tmp_path):
    """Bytes spoiled in a file's first 2.5 KiB (its HDF5 superblock, root
    group and attributes): every reader either reads it or raises
    OutputFileError naming the file, never h5py's bare OSError or KeyError.
    (Further in, some spoilt headers make HDF5 itself loop for ever: not
    tested.)"""
    good = tmp_path / "good_5.hdf5"
    dump(good, [make_fluid(n=50)], {"t": 0.5}, detailed_output=True)
    raw = good.read_bytes()
    path = tmp_path / "damaged_5.hdf5"
    failures = 0
    for offset in range(0, 2500, 61):
        path.write_bytes(raw[:offset] + b"\xff" * 64 + raw[offset + 64:])
        for read in (load, lambda p: load_share(p, 0, 2), file_info):
            try:
                read(path)
            except OutputFileError as exc:
                assert "damaged_5.hdf5" in str(exc)
                failures += 1
    assert failures > 0


def _flip_data_byte(path, prop, value, array="fluid"):
    """Flip one bit of the stored ``value``-th value of ``prop`` in its data
    region (where HDF5 keeps the bytes: a chunk, or the contiguous block)."""
    with h5py.File(path, "r") as f:
        dset = f["particles"][array]["arrays"][prop]
        size = dset.dtype.itemsize
        if dset.chunks is None:
            at = dset.id.get_offset() + value * size
        else:
            index = value // dset.chunks[0]
            at = dset.id.get_chunk_info(index).byte_offset + \
                (value - index * dset.chunks[0]) * size
    raw = bytearray(path.read_bytes())
    raw[at + size // 2] ^= 0x04
    path.write_bytes(bytes(raw))


def test_a_damaged_byte_in_the_data_is_an_error_naming_file_and_dataset(tmp_path,
                                                                         monkeypatch):
    """One bit flipped in a dataset's data: every reader raises an error that
    names the file, the array and the property and says the checksum failed
    (without the checksum it read back as a wrong number, silently); the
    other properties, and the undamaged chunks of that one, still read."""
    monkeypatch.setattr(io.writer, "CHUNK_BYTES", 64)  # (several chunks of 50 values)
    path = tmp_path / "damaged_5.hdf5"
    pa = make_fluid(n=50)
    dump(path, [pa], {"t": 0.5}, detailed_output=True)
    with h5py.File(path, "r") as f:
        dset = f["particles/fluid/arrays/rho"]
        assert dset.fletcher32 and dset.chunks == (8,)
    _flip_data_byte(path, "rho", 21)
    want = (rf"'{path}': particle array 'fluid', property 'rho'.*do not match their "
            r"checksum \(Fletcher32\): the file is damaged")
    for read in (load, lambda p: load_share(p, 0, 1), lambda p: load_share(p, 0, 2)):
        with pytest.raises(OutputFileError, match=want):
            read(path)
    # the other rank's share lies in undamaged chunks; other properties read
    second = load_share(path, 1, 2)["arrays"]["fluid"]
    assert same_bits(second.rho, pa.rho[25:])
    assert same_bits(load(path, properties=["x"])["arrays"]["fluid"].x, pa.x)


def test_files_without_the_checksum_still_read(tmp_path):
    """A file written without the checksum (as before it; contiguous datasets)
    reads as ever, and a flipped bit in it goes unseen: what the checksum is
    for."""
    path = tmp_path / "old_5.hdf5"
    pa = make_fluid(n=50)
    dump(path, [pa], {"t": 0.5}, detailed_output=True, checksum=False)
    with h5py.File(path, "r") as f:
        dset = f["particles/fluid/arrays/rho"]
        assert not dset.fletcher32 and dset.chunks is None
    assert_same_array(load(path)["arrays"]["fluid"], pa)
    _flip_data_byte(path, "rho", 21)
    rho = load(path)["arrays"]["fluid"].rho
    assert rho[21] != pa.rho[21] and same_bits(np.delete(rho, 21), np.delete(pa.rho, 21))


# -- gathered data -------------------------------------------------------------------

def test_array_data_pieces_concatenate_to_whole(tmp_path):
    fluid = make_fluid(n=9)
    first = fluid.extract_particles(np.arange(4))
    second = fluid.extract_particles(np.arange(4, 9))
    parts = [array_data(first, detailed_output=True), array_data(second, detailed_output=True)]
    whole = concatenate_array_data(parts)
    assert whole.num_particles == 9
    dump(tmp_path / "g.hdf5", [whole], {}, detailed_output=True)
    assert_same_array(load(tmp_path / "g.hdf5")["arrays"]["fluid"], fluid)


def test_array_data_views_and_errors(tmp_path):
    fluid = make_fluid()
    data = array_data(fluid)
    assert list(data.properties) == fluid.output_property_arrays
    assert np.shares_memory(data.properties["x"], fluid.x)     # no copy of the real prefix
    other = array_data(make_with_remote())
    with pytest.raises(ValueError, match="'fluid' and 'halo'"):
        concatenate_array_data([data, other])
    bad = ArrayData(name="bad", num_particles=3, properties={"x": np.zeros(2)},
                    stride={"x": 1}, types={"x": "double"})
    with pytest.raises(ValueError, match=r"bad.hdf5.*'bad'.*'x'"):
        dump(tmp_path / "bad.hdf5", [bad], {})
    wrong_type = ArrayData(name="w", num_particles=2, properties={"x": np.zeros(2)},
                           stride={"x": 1}, types={"x": "int"})
    with pytest.raises(TypeError, match="'x'"):
        dump(tmp_path / "w.hdf5", [wrong_type], {})
    assert not (tmp_path / "bad.hdf5").exists()


def test_bad_particles_argument(tmp_path):
    with pytest.raises(TypeError, match="ParticleArray"):
        dump(tmp_path / "a.hdf5", [{"x": [1.0]}], {})
    twin = make_fluid()
    with pytest.raises(ValueError, match="fluid"):
        dump(tmp_path / "a.hdf5", [twin, twin], {})
    slash = get_particle_array(name="a/b", x=[1.0])
    with pytest.raises(ValueError, match="'a/b'"):
        dump(tmp_path / "a.hdf5", [slash], {})


class FakeComm:
    def __init__(self, size):
        self.size = size

    def Get_size(self):
        return self.size


def test_mpi_comm_of_one_rank_and_bad_comm(tmp_path):
    from psph.parallel.communicator import SerialCommunicator

    dump(tmp_path / "a.hdf5", [make_fluid()], {}, mpi_comm=FakeComm(1))
    dump(tmp_path / "b.hdf5", [make_fluid()], {}, mpi_comm=SerialCommunicator())
    assert (tmp_path / "a.hdf5").exists() and (tmp_path / "b.hdf5").exists()
    with pytest.raises(TypeError, match="mpi_comm"):
        dump(tmp_path / "c.hdf5", [make_fluid()], {}, mpi_comm=object())


def test_no_mpi4py_import():
    code = ("import sys, psph.solver.io, psph.solver.utils; "
            "sys.exit(1 if 'mpi4py' in sys.modules else 0)")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONPATH=root)
    assert subprocess.run([sys.executable, "-c", code], env=env).returncode == 0


# -- files of a run --------------------------------------------------------------------

def test_output_filename(tmp_path):
    assert output_filename(tmp_path, "dam", 120) == os.path.join(str(tmp_path), "dam_120.hdf5")
    with pytest.raises(ValueError, match="iteration"):
        output_filename(tmp_path, "dam", -1)
    with pytest.raises(ValueError, match="iteration"):
        output_filename(tmp_path, "dam", 1.5)


def test_get_files_numeric_order_and_filtering(tmp_path):
    run = tmp_path / "dam_output"
    run.mkdir()
    pa = make_fluid()
    for it in [10, 9, 100, 0, 2]:
        dump(output_filename(run, "dam", it), [pa], {"iteration": it})
    for junk in ["dam_break_3.hdf5", "dam_5.txt", ".dam_7.hdf5.tmp-12", "dam.xdmf", "dam_x.hdf5"]:
        (run / junk).write_text("x")
    (run / "dam_11.h5").write_bytes((run / "dam_10.hdf5").read_bytes())
    names = [os.path.basename(f) for f in get_files(run, "dam")]
    assert names == ["dam_0.hdf5", "dam_2.hdf5", "dam_9.hdf5", "dam_10.hdf5", "dam_11.h5",
                     "dam_100.hdf5"]
    assert all(os.path.isabs(f) for f in get_files(run, "dam"))
    # fname from the directory name, as PySPH does ('<fname>_output').
    assert get_files(run) == get_files(run, "dam")
    assert [os.path.basename(f) for f in get_files(run, "dam", endswith="h5")] == ["dam_11.h5"]
    assert [os.path.basename(f) for f in get_files(run, "dam_break")] == ["dam_break_3.hdf5"]
    assert get_files(None) == []


def test_get_files_guessing(tmp_path):
    pa = make_fluid()
    dump(output_filename(tmp_path, "solo", 3), [pa], {})
    assert [os.path.basename(f) for f in get_files(tmp_path)] == ["solo_3.hdf5"]
    dump(output_filename(tmp_path, "other", 1), [pa], {})
    with pytest.raises(ValueError, match="other.*solo"):
        get_files(tmp_path)
    (tmp_path / "solo.info").write_text("{}")
    assert [os.path.basename(f) for f in get_files(tmp_path)] == ["solo_3.hdf5"]
    with pytest.raises(FileNotFoundError, match="absent"):
        get_files(tmp_path / "absent")


def test_iter_output(tmp_path):
    fluid, halo = make_fluid(), make_with_remote()
    for it in range(3):
        fluid.x[:] = it
        dump(output_filename(tmp_path, "r", it * 10),
             [fluid, halo], {"t": 0.1 * it, "iteration": it * 10})
    files = get_files(tmp_path, "r")
    seen = [(sd["iteration"], float(arrays["fluid"].x[0]), sorted(arrays))
            for sd, arrays in iter_output(files)]
    assert seen == [(0, 0.0, ["fluid", "halo"]), (10, 1.0, ["fluid", "halo"]),
                    (20, 2.0, ["fluid", "halo"])]
    triples = list(iter_output(files, "halo", "fluid"))
    assert len(triples) == 3 and all(len(t) == 3 for t in triples)
    sd, h, f = triples[2]
    assert sd["t"] == pytest.approx(0.2) and h.name == "halo" and f.name == "fluid"
    single = list(iter_output(files[0], "fluid"))
    assert len(single) == 1 and single[0][1].name == "fluid"
    with pytest.raises(KeyError, match=r"r_0.hdf5.*'wall'"):
        list(iter_output(files, "wall"))


def test_file_info(tmp_path):
    fluid = make_fluid()
    dump(tmp_path / "a.hdf5", [fluid], {"t": 3.0}, detailed_output=True, parameters={"a": 1})
    info = file_info(tmp_path / "a.hdf5")
    assert info["solver_data"]["t"] == 3.0 and info["parameters"] == {"a": 1}
    assert info["arrays"]["fluid"]["num_particles"] == 7
    assert info["arrays"]["fluid"]["properties"]["sigma"] == (9, "double")
    assert info["arrays"]["fluid"]["properties"]["big"] == (1, "long")


# -- XDMF -----------------------------------------------------------------------------

def xdmf_items(path):
    """Parse an XDMF file; return (root, list of (hdf5 path, dataset, dims))."""
    root = ET.parse(path).getroot()
    base = os.path.dirname(os.path.abspath(path))
    refs = []
    for item in root.iter("DataItem"):
        if item.get("Format") == "HDF":
            fname, dset = item.text.strip().split(":")
            assert not os.path.isabs(fname)
            dims = [int(d) for d in item.get("Dimensions").split()]
            refs.append((os.path.join(base, fname), dset, dims, item))
    return root, refs


def test_write_xdmf_structure(tmp_path):
    out = tmp_path / "results" / "dam_output"
    out.mkdir(parents=True)
    fluid = make_fluid(n=5)
    wall = get_particle_array(name="wall", x=[0.0, 1.0, 2.0], y=[0.0, 0.0, 0.0])
    inlet = get_particle_array(name="inlet", x=[0.5], y=[0.5])
    flat = ParticleArray("flat", x=np.arange(4.0), y=np.arange(4.0))   # no z: 2D geometry
    times = [0.0, 0.25, 0.5]
    for k, t in enumerate(times):
        fluid.x[:] += 1.0
        arrays = [fluid, wall, flat] + ([inlet] if k == 1 else
                                        [get_particle_array(name="inlet")])
        dump(output_filename(out, "dam", 100 * k), arrays, {"t": t, "iteration": 100 * k})
    files = get_files(out, "dam")
    xdmf = tmp_path / "results" / "dam.xdmf"    # a directory above the data
    assert write_xdmf(files, xdmf) == str(xdmf)
    root, refs = xdmf_items(xdmf)
    assert root.tag == "Xdmf" and root.get("Version") == "3.0"
    series = root.find("Domain/Grid")
    assert series.get("GridType") == "Collection"
    assert series.get("CollectionType") == "Temporal"
    steps = series.findall("Grid")
    assert [float(s.find("Time").get("Value")) for s in steps] == times
    assert all(s.get("CollectionType") == "Spatial" for s in steps)
    names = [[g.get("Name") for g in s.findall("Grid")] for s in steps]
    # the inlet is empty in the first and last file: left out there.
    assert names == [["fluid", "wall", "flat"], ["fluid", "wall", "flat", "inlet"],
                     ["fluid", "wall", "flat"]]

    sizes = {"fluid": 5, "wall": 3, "flat": 4, "inlet": 1}
    for step in steps:
        for grid in step.findall("Grid"):
            n = sizes[grid.get("Name")]
            topo = grid.find("Topology")
            assert topo.get("TopologyType") == "Polyvertex"
            assert int(topo.get("NumberOfElements")) == n
            slab = topo.find("DataItem")
            assert slab.get("ItemType") == "HyperSlab"
            assert slab.find("DataItem").text.split() == ["0", "1", str(n)]
            geom = grid.find("Geometry")
            expected = "X_Y" if grid.get("Name") == "flat" else "X_Y_Z"
            assert geom.get("GeometryType") == expected
            coords = [i.text.rsplit("/", 1)[1] for i in geom.findall("DataItem")]
            assert coords == (["x", "y"] if expected == "X_Y" else ["x", "y", "z"])
            attrs = {a.get("Name"): a for a in grid.findall("Attribute")}
            if grid.get("Name") == "fluid":
                assert set(attrs) == set(fluid.output_property_arrays)
                assert attrs["acc"].get("AttributeType") == "Vector"
                assert attrs["rho"].get("AttributeType") == "Scalar"
                vec = attrs["acc"].find("DataItem")
                assert vec.get("ItemType") == "HyperSlab" and vec.get("Dimensions") == f"{n} 3"
                assert vec.find("DataItem").text.split() == ["0", "1", str(3 * n)]
            for a in attrs.values():
                assert a.get("Center") == "Node"

    # every referenced dataset exists with the stated size and number type
    assert len(refs) > 50
    for h5path, dset, dims, item in refs:
        with h5py.File(h5path, "r") as f:
            assert dset in f, (h5path, dset)
            data = f[dset]
            assert list(data.shape) == dims, (h5path, dset)
            assert int(item.get("Precision")) == data.dtype.itemsize
            kind = {"f": "Float", "i": "Int", "u": "UInt"}[data.dtype.kind]
            assert item.get("NumberType") == kind
    index = [r for r in refs if r[1] == "/index"]
    assert index and all(r[2][0] >= 5 for r in index)
    assert os.path.basename(index[0][0]) == "dam.index.hdf"
    with h5py.File(index[0][0], "r") as f:
        assert same_bits(f["index"][:5], np.arange(5, dtype=np.int64))
    # only a selection of arrays
    write_xdmf(files, xdmf, arrays=["wall"])
    root, _ = xdmf_items(xdmf)
    assert {g.get("Name") for g in root.iter("Grid") if g.get("GridType") == "Uniform"} \
        == {"wall"}


def test_xdmf_index_grows_and_needs_coordinates(tmp_path):
    big = get_particle_array(name="big", x=np.zeros(3000), y=np.zeros(3000))
    dump(output_filename(tmp_path, "g", 0), [big], {})
    update_xdmf(tmp_path, "g")
    with h5py.File(tmp_path / "g.index.hdf", "r") as f:
        assert f["index"].size >= 3000
        assert f["index"][2999] == 2999
    nox = ParticleArray("nox", u=np.zeros(2))
    dump(output_filename(tmp_path, "h", 0), [nox], {})
    with pytest.raises(ValueError, match="'nox'.*x and y"):
        update_xdmf(tmp_path, "h")


@pytest.mark.parametrize("reuse", [True, False], ids=["writers_summary", "read_back"])
def test_update_xdmf_appends_and_rewrites_when_needed(tmp_path, monkeypatch, reuse):
    monkeypatch.setattr(io.xdmf, "REUSE_WRITTEN", reuse)
    fluid = make_fluid()
    calls = []
    original = io.xdmf.file_info
    monkeypatch.setattr(io.xdmf, "file_info", lambda p: calls.append(p) or original(p))
    cache = {}
    path = None
    for it in range(0, 40, 10):
        dump(output_filename(tmp_path, "run", it), [fluid], {"t": float(it), "iteration": it})
        path = update_xdmf(tmp_path, "run", cache=cache)
    assert path == os.path.join(str(tmp_path), "run.xdmf")
    # after the first, each call opens only the new file (reads its metadata
    # back), or none: dump's summary of the file it has just written is
    # taken (io.xdmf.note_written); the cache holds one state, not a record
    # per file
    names = [os.path.basename(c) for c in calls]
    if reuse:
        assert names == []
    else:
        assert names[-3:] == ["run_10.hdf5", "run_20.hdf5", "run_30.hdf5"]
    assert len(cache) == 1
    # the appended file is the file a whole rewrite gives, byte for byte
    appended = open(path, "rb").read()
    write_xdmf(get_files(tmp_path, "run"), tmp_path / "whole.xdmf")
    assert appended == open(tmp_path / "whole.xdmf", "rb").read().replace(b"whole", b"run")
    root, refs = xdmf_items(path)
    steps = root.find("Domain/Grid").findall("Grid")
    assert [s.get("Name") for s in steps] == ["run_0", "run_10", "run_20", "run_30"]
    assert all(os.path.exists(r[0]) for r in refs)

    def counts():
        root, _ = xdmf_items(path)
        return [int(s.find("Grid/Topology").get("NumberOfElements"))
                for s in root.find("Domain/Grid").findall("Grid")]

    # the last file rewritten: the series is rewritten and shows it
    dump(output_filename(tmp_path, "run", 30), [make_fluid(n=3)], {"t": 30.0, "iteration": 30})
    update_xdmf(tmp_path, "run", cache=cache)
    assert counts() == [7, 7, 7, 3]
    # a file inserted before the last one (a restart from an earlier output)
    dump(output_filename(tmp_path, "run", 25), [make_fluid(n=5)], {"t": 25.0, "iteration": 25})
    update_xdmf(tmp_path, "run", cache=cache)
    assert counts() == [7, 7, 7, 5, 3]
    # the XDMF file cut short (a kill during an append) or edited by hand
    with open(path, "r+b") as fh:
        fh.truncate(os.path.getsize(path) - 20)
    dump(output_filename(tmp_path, "run", 40), [fluid], {"t": 40.0, "iteration": 40})
    update_xdmf(tmp_path, "run", cache=cache)
    assert counts() == [7, 7, 7, 5, 3, 7]
    # an array larger than the index list: rewritten with a longer one that
    # every step refers to
    dump(output_filename(tmp_path, "run", 50), [make_fluid(n=2000)], {"t": 50.0, "iteration": 50})
    update_xdmf(tmp_path, "run", cache=cache)
    root, refs = xdmf_items(path)
    index = {tuple(r[2]) for r in refs if r[1] == "/index"}
    assert len(index) == 1 and next(iter(index))[0] >= 2000
    assert counts() == [7, 7, 7, 5, 3, 7, 2000]
    assert not [n for n in os.listdir(tmp_path) if ".tmp-" in n]


# -- utils --------------------------------------------------------------------------

def test_utils_reexports_and_helpers(tmp_path):
    for name in ["dump", "load", "get_files", "iter_output", "output_filename",
                 "write_xdmf", "update_xdmf"]:
        assert getattr(utils, name) is getattr(io, name)
    deep = tmp_path / "a" / "b"
    utils.mkdir(deep)
    utils.mkdir(deep)
    assert deep.is_dir()
    (tmp_path / "file").write_text("x")
    with pytest.raises(FileExistsError, match="file"):
        utils.mkdir(tmp_path / "file")
    fluid, halo = make_fluid(), make_with_remote()
    assert utils.get_array_by_name([fluid, halo], "halo") is halo
    with pytest.raises(KeyError, match="'wall'"):
        utils.get_array_by_name([fluid, halo], "wall")


# -- slabs: offsets and bounded pieces -------------------------------------------------

def test_offsets_and_ranges_beyond_32_bits():
    from psph.solver.io.slabs import offsets, share, value_range

    # Three ranks of 2**31 - 1, 2**31 + 5 and 3 * 2**30 particles: nothing is
    # allocated, the arithmetic must not wrap at 2**31 or 2**32.
    counts = [2**31 - 1, 2**31 + 5, 3 * 2**30]
    firsts, total = offsets([np.int64(c) for c in counts])
    assert firsts == [0, 2**31 - 1, 2**32 + 4]
    assert total == 2**32 + 4 + 3 * 2**30
    assert all(type(v) is int for v in firsts + [total])
    # A stride-9 double property of the last rank: values and bytes past 2**35.
    start, stop = value_range(firsts[2], counts[2], 9)
    assert start == 9 * (2**32 + 4) and stop - start == 9 * 3 * 2**30
    assert (stop - start) * 8 > 2**37
    # Shares of a huge array: consecutive, cover everything, lengths within 1.
    n = 2**33 + 7
    pieces = [share(n, r, 5) for r in range(5)]
    assert pieces[0][0] == 0 and pieces[-1][1] == n
    assert all(a[1] == b[0] for a, b in zip(pieces, pieces[1:]))
    assert {hi - lo for lo, hi in pieces} <= {n // 5, n // 5 + 1}


def test_chunk_rows_bounds_every_piece():
    from psph.solver.io.slabs import MAX_PIECE_BYTES, chunk_rows

    pieces = list(chunk_rows(1000, 24, 100))
    assert pieces[0] == (0, 4) and pieces[-1] == (996, 1000)
    assert all((hi - lo) * 24 <= 100 for lo, hi in pieces)
    assert [lo for lo, _ in pieces[1:]] == [hi for _, hi in pieces[:-1]]
    # A row larger than the bound is its own piece.
    assert list(chunk_rows(3, 500, 100)) == [(0, 1), (1, 2), (2, 3)]
    # Even an unbounded buffer never gives a piece of 2**31 bytes: rows of a
    # 5e9-particle stride-3 double property, without allocating any.
    gen = chunk_rows(5 * 10**9, 24, 2**40)
    lo, hi = next(gen)
    assert (hi - lo) * 24 <= MAX_PIECE_BYTES < (hi - lo + 1) * 24
    assert list(chunk_rows(0, 8, 100)) == []


def test_buffer_limit_bounds_what_dump_and_load_share_move(tmp_path):
    from psph.solver.io import buffer_stats

    fluid = make_fluid(n=500)
    buffer_stats.reset()
    dump(tmp_path / "a.hdf5", [fluid], {}, detailed_output=True, buffer_bytes=256)
    assert 0 < buffer_stats.largest <= 256
    assert buffer_stats.pieces > 500 * 9 * 8 // 256        # sigma alone needs that many
    buffer_stats.reset()
    data = io.load_share(tmp_path / "a.hdf5", 0, 1, buffer_bytes=100)
    assert 0 < buffer_stats.largest <= 100 or buffer_stats.largest == 72  # one sigma row
    assert_same_array(data["arrays"]["fluid"], fluid)
    with pytest.raises(ValueError, match="buffer_bytes"):
        dump(tmp_path / "b.hdf5", [fluid], {}, buffer_bytes=0)


def test_load_sorts_by_gid_and_load_share_reads_rows(tmp_path):
    fluid = make_fluid(n=11)
    order = np.array([5, 0, 9, 1, 10, 2, 8, 3, 7, 4, 6])
    shuffled = fluid.extract_particles(order)     # file rows not in gid order
    dump(tmp_path / "s.hdf5", [shuffled], {}, detailed_output=True)
    assert_same_array(load(tmp_path / "s.hdf5")["arrays"]["fluid"], fluid)
    # Shares of 3 ranks: rows 0-2, 3-6, 7-10 of the file, in file order.
    got = [io.load_share(tmp_path / "s.hdf5", r, 3, buffer_bytes=40) for r in range(3)]
    assert [g["info"]["rows"]["fluid"] for g in got] == [(0, 3, 11), (3, 7, 11), (7, 11, 11)]
    for g, (lo, hi) in zip(got, [(0, 3), (3, 7), (7, 11)]):
        part = g["arrays"]["fluid"]
        assert part.num_real_particles == hi - lo
        for pname, arr in shuffled.properties.items():
            s = shuffled.stride[pname]
            assert same_bits(part.properties[pname], arr[lo * s:hi * s]), pname
        assert part.constants.keys() == fluid.constants.keys()
        assert g["solver_data"]["t"] == 0.0
    # More ranks than particles: the extra ranks read nothing.
    empty = io.load_share(tmp_path / "s.hdf5", 0, 20)["arrays"]["fluid"]
    assert empty.get_number_of_particles() == 0 and "sigma" in empty.properties


def test_xdmf_index_written_in_pieces(tmp_path):
    from psph.solver.io import buffer_stats

    dump(output_filename(tmp_path, "run", 0), [make_fluid(n=3000)], {})
    buffer_stats.reset()
    update_xdmf(tmp_path, "run", buffer_bytes=1000)
    assert 0 < buffer_stats.largest <= 1000
    with h5py.File(tmp_path / "run.index.hdf", "r") as f:
        index = f["index"][()]
    assert index.size >= 3000 and np.array_equal(index, np.arange(index.size))


# -- shares of a scene ------------------------------------------------------------------

def test_share_pieces_make_the_whole_lattice():
    from psph.solver.share import Share

    xs, ys = np.arange(7) * 0.5, np.arange(5) * 0.25
    whole = [a.ravel() for a in np.meshgrid(xs, ys, indexing="ij")]
    for size in (1, 2, 3, 8, 40):
        parts = [Share(r, size).grid(xs, ys) for r in range(size)]
        for axis in range(2):
            assert same_bits(np.concatenate([p[axis] for p in parts]), whole[axis])
        assert [Share(r, size).range(35) for r in range(size)] == \
            [(35 * r // size, 35 * (r + 1) // size) for r in range(size)]
    share = Share(1, 3)
    assert list(share.chunks(100, 10)) == [(33, 43), (43, 53), (53, 63), (63, 66)]
    assert same_bits(share.indices(10), np.arange(3, 6, dtype=np.int64))
    assert Share().whole and not share.whole
    with pytest.raises(ValueError, match="rank"):
        Share(3, 3)
    with pytest.raises(ValueError, match="count"):
        share.range(-1)


def test_load_only_some_properties(tmp_path):
    fluid = make_fluid(n=9)
    dump(tmp_path / "a.hdf5", [fluid], {}, detailed_output=True)
    part = load(tmp_path / "a.hdf5", properties=["x", "acc"])["arrays"]["fluid"]
    assert set(part.properties) == {"x", "acc", "gid", "pid", "tag"}
    assert same_bits(part.x, fluid.x) and same_bits(part.acc, fluid.acc)
    assert set(part.output_property_arrays) == {"x", "gid", "pid", "tag", "acc"}
    (_, only), = iter_output([tmp_path / "a.hdf5"], "fluid", properties=["m"])
    assert same_bits(only.m, fluid.m) and "x" not in only.properties


def test_load_share_of_a_file_without_bookkeeping(tmp_path):
    fluid = make_fluid(n=6)
    fluid.set_output_arrays(["x"])
    dump(tmp_path / "a.hdf5", [fluid], {})
    part = io.load_share(tmp_path / "a.hdf5", 1, 2)["arrays"]["fluid"]
    assert np.array_equal(part.gid, [3, 4, 5]) and np.all(part.tag == 0)
    assert part.num_real_particles == 3 and same_bits(part.x, fluid.x[3:])


def test_a_bounded_block_that_never_returns_ends_the_process_with_the_message():
    code = ("import ctypes\n"
            "from psph.solver.io.deadline import end_process_after\n"
            "with end_process_after(0.1, 'quick'):\n"
            "    pass\n"
            "with end_process_after(1.0, 'psph: stuck reading X'):\n"
            "    ctypes.PyDLL(None).sleep(600)  # holds the GIL, as libhdf5's loop\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == -15, out
    assert out.stderr.strip().splitlines() == ["psph: stuck reading X"], out


def test_particle_data_leave_the_ranks_by_one_path():
    """Only :mod:`psph.solver.io.writer` writes particle files (and
    :mod:`~psph.solver.io.xdmf` its 0..n-1 index); everything else, the
    solver's outputs and restarts included, goes through ``io.dump``. A
    second writer (a gather to rank 0 and a serial write, say) would open
    an HDF5 file for writing somewhere else."""
    import ast

    root = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "psph")
    writers = set()
    for folder, _, files in os.walk(root):
        for name in files:
            if not name.endswith(".py"):
                continue
            path = os.path.join(folder, name)
            with open(path) as fh:
                tree = ast.parse(fh.read())
            for node in ast.walk(tree):
                if isinstance(node, ast.Call) and ast.unparse(node.func) == "h5py.File":
                    modes = list(node.args[1:2]) + \
                        [k.value for k in node.keywords if k.arg == "mode"]
                    mode = ast.literal_eval(modes[0]) if modes else "r"
                    if mode != "r":
                        writers.add(os.path.relpath(path, root))
    assert writers == {os.path.join("solver", "io", "writer.py"),
                       os.path.join("solver", "io", "xdmf.py")}, writers
    from psph.solver import solver as solver_module
    source = inspect.getsource(solver_module.Solver.dump_output)
    assert "io.dump(" in source and "gather" not in source


def test_set_aside_takes_no_file_of_another_run(tmp_path):
    """A product pattern that matches another run's numbered file or one of
    the files named in ``keep`` leaves them where they are."""
    for name in ("a_0.hdf5", "a_1.hdf5", "b_1.hdf5", "b_probes.csv", "plot_1.png", "x.csv"):
        (tmp_path / name).write_text(name)
    folder, moved = io.set_aside_outputs(tmp_path, "a", products=["*_1.*", "*.csv"],
                                         keep=["b_probes.csv"])
    assert moved == ["a_0.hdf5", "a_1.hdf5"]
    assert sorted(os.listdir(folder)) == ["a_0.hdf5", "a_1.hdf5", "plot_1.png", "x.csv"]
    assert sorted(os.listdir(tmp_path)) == ["a_superseded_1", "b_1.hdf5", "b_probes.csv"]


# -- an MPI job that ends while an output file is being written -----------------------
#: rank ``FAIL`` is interrupted (KeyboardInterrupt, as Ctrl-C or SIGTERM in
#: the time loop) inside the collective write of an output file: rank 1
#: while appending its rows, rank 0 while waiting for the others' parts.
INTERRUPTED_WRITE = """
    import os, sys
    import numpy as np
    from psph.base.utils import get_particle_array
    from psph.parallel import get_communicator, install_abort_on_exception
    from psph.solver import io
    from psph.solver.io import writer

    comm = get_communicator()
    install_abort_on_exception(comm)
    where, out = sys.argv[1], sys.argv[2]
    if where == "append" and comm.rank == 1:
        def append(*args, **kwargs):
            raise KeyboardInterrupt
        writer._append_hdf5 = append
    if where == "wait" and comm.rank == 0:
        recv = comm.recv
        def interrupted(source, tag):
            if tag == writer._TOKEN_TAG:
                raise KeyboardInterrupt
            return recv(source, tag)
        comm.recv = interrupted
    if where == "xdmf":
        # rank 0 writes a file of its own (as the XDMF file) when rank 1
        # ends the job; the job's ranks are known as Application knows them
        io.atomic.set_job_writers(out, set(comm.allgather(os.getpid())))
        if comm.rank == 0:
            tmp = io.atomic.begin(os.path.join(out, "run.xdmf"), "XDMF file")
            io.atomic.reserve_space(tmp, 100)
            comm.barrier()
            import time
            time.sleep(60)
        else:
            comm.barrier()
            raise KeyboardInterrupt
    pa = get_particle_array(name="fluid", x=np.arange(4.0) + 4 * comm.rank, h=1.0, m=1.0)
    io.dump(os.path.join(out, "run_1.hdf5"), [pa], {"t": 0.0, "dt": 0.1, "iteration": 1},
            mpi_comm=comm)
    print("not reached", flush=True)
"""


@pytest.mark.parametrize("where", ["append", "wait", "xdmf"])
@pytest.mark.parametrize("ranks", [2, 3])
def test_an_interrupted_mpi_write_leaves_no_hidden_file(tmp_path, where, ranks):
    """Ctrl-C under MPI while an output file was being written left its
    hidden temporary file (``.run_1.hdf5.tmp-PID``) until the next run in
    the directory: the rank that ends the job (MPI Abort) now removes the
    temporaries it and the job's other ranks were writing."""
    import subprocess
    import sys
    import textwrap

    from test_parallel_guard import clean_env

    from psph.parallel.launcher import mpiexec_command
    script = tmp_path / "write.py"
    script.write_text(textwrap.dedent(INTERRUPTED_WRITE))
    out = tmp_path / "out"
    out.mkdir()
    run = subprocess.run([*mpiexec_command(ranks), sys.executable, str(script), where,
                          str(out)], env=clean_env(), capture_output=True, text=True,
                         timeout=60, cwd=tmp_path)
    text = run.stdout + run.stderr
    assert run.returncode != 0 and "not reached" not in text, text
    assert "was interrupted (Ctrl-C, SIGINT); the whole job ends" in text, text
    assert sorted(os.listdir(out)) == [], text


def test_a_held_temporary_is_removed_by_discard_held_only_while_held(tmp_path):
    from psph.solver.io import atomic
    target = str(tmp_path / "a.hdf5")
    tmp = atomic.begin(target, "file")
    atomic.reserve_space(tmp, 10)
    atomic.hold(tmp)
    atomic.release(tmp)
    assert atomic.discard_held() == [] and os.path.exists(tmp)
    atomic.hold(tmp)
    assert atomic.discard_held() == [tmp] and not os.path.exists(tmp)


def _xdmf_series(folder, steps, reuse, monkeypatch, arrays_at, **dump_options):
    """The XDMF file of a series of outputs written and appended as a run
    does, with the summaries read back (``reuse`` False) or the writer's."""
    monkeypatch.setattr(io.xdmf, "REUSE_WRITTEN", reuse)
    os.makedirs(folder)
    cache = {}
    for it in steps:
        dump(output_filename(folder, "run", it), arrays_at(it),
             {"t": 0.1 * it + 1e-17, "iteration": it}, **dump_options)
        path = update_xdmf(folder, "run", cache=cache)
    with open(path, "rb") as fh:
        return fh.read()


@pytest.mark.parametrize("options", [{"for_restart": True}, {}, {"compress": True}],
                         ids=["restart", "output_arrays", "compressed"])
def test_the_xdmf_from_the_writers_summary_is_the_one_read_back(tmp_path, monkeypatch,
                                                                 options):
    """The XDMF update took each new file's summary by reading its metadata
    back (some 40 % of an output's time: scripts/bench_xdmf_update.py);
    it now takes what dump knew. The XDMF file is the same byte for byte:
    several arrays, one empty in some files, growing counts (the index file
    grows: a rewrite), vector, tensor, integer and long properties."""
    def arrays_at(it):
        fluid = make_fluid(n=7 + it, seed=it)
        walls = make_with_remote() if it % 2 else get_particle_array(name="halo", x=[],
                                                                     y=[])
        if not it % 2:
            walls.add_property("vec", stride=3)
        return [fluid, walls]

    steps = [0, 1, 2, 3, 1500, 1501]
    read_back = _xdmf_series(str(tmp_path / "a"), steps, False, monkeypatch, arrays_at,
                             **options)
    calls = []
    original = io.xdmf.file_info
    monkeypatch.setattr(io.xdmf, "file_info", lambda p: calls.append(p) or original(p))
    from_writer = _xdmf_series(str(tmp_path / "b"), steps, True, monkeypatch, arrays_at,
                               **options)
    assert from_writer == read_back
    assert b"run_1501.hdf5" in from_writer
    # only the rewrite of the series (its first file, the larger index) reads
    # files back: not each appended step
    assert len(calls) < 2 * len(steps)
    assert not any(c.endswith(("run_2.hdf5", "run_3.hdf5")) for c in calls)


def test_a_file_changed_after_it_was_written_is_read_back(tmp_path, monkeypatch):
    """The writer's summary holds while the file is as written (its stamp:
    modification time and size); a file rewritten by someone else since
    (here with other particles) is read back."""
    cache = {}
    dump(output_filename(tmp_path, "run", 0), [make_fluid()], {"t": 0.0, "iteration": 0})
    update_xdmf(tmp_path, "run", cache=cache)
    path = output_filename(tmp_path, "run", 1)
    dump(path, [make_fluid()], {"t": 1.0, "iteration": 1})
    known = dict(io.xdmf._WRITTEN)
    other = str(tmp_path / "other.hdf5")
    dump(other, [make_fluid(n=30)], {"t": 1.0, "iteration": 1})
    os.replace(other, path)  # (the stamp of the file dump wrote is not its own now)
    io.xdmf._WRITTEN.clear()
    io.xdmf._WRITTEN.update(known)
    update_xdmf(tmp_path, "run", cache=cache)
    root, _ = xdmf_items(os.path.join(str(tmp_path), "run.xdmf"))
    counts = [int(s.find("Grid/Topology").get("NumberOfElements"))
              for s in root.find("Domain/Grid").findall("Grid")]
    assert counts == [7, 30]
