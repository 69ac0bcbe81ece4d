"""Particle arrays: named, contiguous per-particle properties.

A :class:`ParticleArray` holds the particles of one kind (``fluid``,
``boundary``...) as a set of numpy arrays, one per property, all with the same
number of particles. It follows PySPH's ``ParticleArray`` so that code written
against PySPH's design overview runs with the import prefix changed.

Bookkeeping properties present on every array:

``tag``
    0 for a local (real) particle, 1 for a remote copy of a particle owned by
    another rank, 2 for a periodic ghost. After :meth:`ParticleArray.align_particles`
    local particles come first, so the real particles are the prefix
    ``[0, num_real_particles)``.
``gid``
    a global id, unique within the array and stable for the particle's life.
``pid``
    the rank that owns the particle.
"""

from __future__ import annotations

import weakref
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from .buffers import new_buffer, storage_owner

#: Tag values, as in PySPH.
Local = 0
Remote = 1
Ghost = 2

#: psph's C type names and their numpy dtypes. The generated code uses the
#: C names, users may use either.
TYPE_TO_DTYPE: dict[str, np.dtype] = {
    "double": np.dtype(np.float64),
    "float": np.dtype(np.float32),
    "int": np.dtype(np.int32),
    "unsigned int": np.dtype(np.uint32),
    "long": np.dtype(np.int64),
    "unsigned long": np.dtype(np.uint64),
}
DTYPE_TO_TYPE = {v: k for k, v in TYPE_TO_DTYPE.items()}

#: Properties every array has, with their types.
BOOKKEEPING = {"tag": "int", "pid": "int", "gid": "long"}

#: The properties written to output unless the user says otherwise.
DEFAULT_OUTPUT = ["x", "y", "z", "u", "v", "w", "rho", "m", "h", "p", "pid", "gid", "tag"]

# Names that cannot be properties or constants: attribute access would find
# these first, or they are keyword arguments of the constructor.
_INSTANCE_ATTRS = {"name", "properties", "stride", "default_values", "constants",
                   "output_property_arrays", "lb_props", "num_real_particles", "_version",
                   "version", "_spare", "_views"}

#: Spare room a property's buffer gets when it grows, as a fraction of the
#: size asked for (amortised growth: n appends copy O(n) values in all).
SPARE = 0.25
_INIT_KEYWORDS = {"name", "default_particle_tag", "constants", "backend"}


def _resolve_type(type_: Any, where: str) -> str:
    """Return psph's C type name for ``type_`` (a name or a numpy dtype)."""
    if isinstance(type_, str) and type_ in TYPE_TO_DTYPE:
        return type_
    try:
        dt = np.dtype(type_)
    except TypeError:
        dt = None
    if dt is not None and dt in DTYPE_TO_TYPE:
        return DTYPE_TO_TYPE[dt]
    raise TypeError(
        f"{where}: unsupported type {type_!r}; use one of {sorted(TYPE_TO_DTYPE)}"
    )


def _as_numeric(values: Any, where: str) -> np.ndarray:
    """``values`` as a numpy array of real numbers (TypeError otherwise)."""
    try:
        arr = np.asarray(values)
    except ValueError as exc:  # ragged nested lists
        raise ValueError(f"{where}: values are not a regular array ({exc})") from None
    if arr.dtype.kind not in "biuf":
        raise TypeError(f"{where}: values of dtype {arr.dtype} are not real numbers")
    return arr


def coerce_values(values: Any, dtype: np.dtype, where: str,
                  storage: bool = False) -> np.ndarray:
    """A flat, contiguous copy of ``values`` with the given dtype.

    With ``storage`` the copy is a property buffer (:func:`new_buffer`).

    Raises
    ------
    TypeError
        If the values are not real numbers, or if an integer dtype is asked for
        and the values are not integers or do not fit it (numpy would silently
        truncate or wrap them).
    """
    flat = _as_numeric(values, where).ravel()
    if dtype.kind in "iu" and flat.size and flat.dtype.kind != "b":
        ctype = DTYPE_TO_TYPE.get(dtype, str(dtype))
        if flat.dtype.kind == "f" and not np.all(np.isfinite(flat) & (flat == np.trunc(flat))):
            raise TypeError(f"{where}: non-integer values for a property of type {ctype!r}")
        lo, hi = flat.min().item(), flat.max().item()
        info = np.iinfo(dtype)
        if lo < info.min or hi > info.max:
            raise TypeError(f"{where}: values from {lo} to {hi} do not fit type {ctype!r}")
    if storage:
        out = new_buffer(flat.size, dtype)
        out[...] = flat
        return out
    return np.array(flat, dtype=dtype)


def _as_indices(indices: Any, n: int, where: str) -> np.ndarray:
    """Particle indices (int64) from integers or a boolean mask of ``n`` values."""
    arr = np.asarray(indices)
    if arr.dtype.kind == "b":
        if arr.size != n:
            raise IndexError(f"{where}: boolean mask of {arr.size} values for {n} particles")
        return np.flatnonzero(arr.ravel())
    if arr.size == 0:  # ``[]`` is float64 to numpy
        return np.zeros(0, dtype=np.int64)
    if arr.dtype.kind not in "iu":
        raise TypeError(f"{where}: indices must be integers, got dtype {arr.dtype}")
    idx = arr.astype(np.int64).ravel()
    if idx.min() < 0 or idx.max() >= n:
        raise IndexError(f"{where}: index out of range for {n} particles "
                         f"(got {idx.min()} .. {idx.max()})")
    return idx


def _order_after_removal(n: int, removed: np.ndarray) -> np.ndarray:
    """The old indices, in their new order, of the particles that stay when
    ``removed`` are taken out PySPH's way (see ``remove_particles``)."""
    removed = np.unique(removed)
    length = n - removed.size
    if removed.size == 0 or removed[0] >= length:  # the tail (or everything) goes
        return np.arange(length)
    order = np.arange(n)
    length = n
    for i in removed[::-1]:
        length -= 1
        order[i] = order[length]
    return order[:length]


def _check_stride(stride: Any, where: str) -> int:
    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise ValueError(f"{where}: stride must be a positive integer, got {stride!r}")
    return int(stride)


class ParticleArray:
    """A named set of particles and their properties.

    Parameters
    ----------
    name
        The array's name, used by equations (``dest='fluid'``).
    default_particle_tag
        The tag new particles get unless told otherwise (``Local``).
    constants
        Mapping of constant name to value (a scalar or an array that is not
        per particle).
    backend
        Accepted for PySPH compatibility and ignored (psph has one backend).
    **props
        Each property either as array-like data (always double unless it is
        ``tag``, ``pid`` or ``gid``), or as a dict with the keys ``data``,
        ``type`` (``'double'``, ``'int'``, ``'long'``, ...), ``stride`` and
        ``default``. Data of one particle (a scalar, or ``stride`` values) is
        broadcast to all particles, as in PySPH.

    Notes
    -----
    Properties are contiguous numpy arrays of length ``n * stride``, reachable
    as attributes (``pa.x``) and by name (``pa.properties['x']``, ``pa.get('x')``).
    As in PySPH, the attribute ``pa.x`` (like ``pa.get('x')``) is a view of the
    real particles only, the first ``num_real_particles * stride`` values: not
    the copies of other ranks' particles nor the periodic ghosts that follow
    them during a run. Writes through the view (``pa.x[:] += dx``) change the
    real particles. All particles are ``pa.properties['x']`` or
    ``pa.get('x', only_real_particles=False)``.

    Assigning to an attribute (``pa.x = values``) writes into the existing
    array: a scalar, or one value per element of the real particles
    (``num_real_particles * stride`` values), writes the real particles and
    leaves copies and ghosts alone; one value per element of all particles
    writes all of them (as PySPH's ``set`` does); any other size is a
    ValueError. ``pa.set(x=values)`` follows the same rules. Assigning to a
    name that is neither a property nor a constant is an error (it is almost
    always a typo).
    """

    #: PySPH's device helper; psph has no GPU backend, so it is always None.
    gpu = None
    #: the array's name (set in ``__init__`` through ``__dict__``)
    name: str

    def __init__(self, name: str = "", default_particle_tag: int = Local,
                 constants: Mapping[str, Any] | None = None, backend: Any = None,
                 **props: Any) -> None:
        if not isinstance(name, str):
            raise TypeError(f"ParticleArray name must be a string, got {name!r}")
        d = self.__dict__
        d["name"] = name
        d["properties"] = {}
        d["stride"] = {}
        d["default_values"] = {}
        d["constants"] = {}
        d["output_property_arrays"] = []
        d["lb_props"] = None
        # Bumped whenever a property array is replaced, resized or permuted, so
        # that compiled code holding raw pointers or neighbour lists knows to
        # fetch them again.
        d["_version"] = 0
        # Property name -> the buffer (with spare room) its array is the
        # prefix view of; see _set_count.
        d["_spare"] = {}
        # Property name -> the prefix view of its buffer that _set_count
        # made (the property while it is that object: no address to check).
        d["_views"] = {}
        d["num_real_particles"] = 0

        specs = {pname: self._normalise_spec(pname, spec) for pname, spec in props.items()}
        n = self._infer_count(specs)
        for pname, (data, type_, stride, default) in specs.items():
            if data is not None and data.ndim and data.size == stride and n != 1:
                data = np.tile(data.ravel(), n)  # one particle's values, broadcast
            self.add_property(pname, type=type_, default=default, data=data,
                              stride=stride, _count=n)
        for pname, ptype in BOOKKEEPING.items():
            if pname in self.properties:
                continue
            if pname == "gid":
                self.add_property(pname, type=ptype, data=np.arange(n), _count=n)
            else:
                fill = default_particle_tag if pname == "tag" else 0
                self.add_property(pname, type=ptype, default=fill, _count=n)
        if specs.get("tag", (None, None, 1, None))[3] is None:
            self.default_values["tag"] = coerce_values(
                default_particle_tag, TYPE_TO_DTYPE["int"], f"ParticleArray {name!r}, "
                "default_particle_tag").item()
        for cname, value in (constants or {}).items():
            self.add_constant(cname, value)
        self.set_output_arrays([p for p in DEFAULT_OUTPUT if p in self.properties])
        self.align_particles()

    # -- construction helpers -------------------------------------------------
    def _normalise_spec(self, pname: str, spec: Any) -> tuple:
        """(data array or None, type, stride, default) of a constructor argument."""
        where = f"ParticleArray {self.name!r}, property {pname!r}"
        if isinstance(spec, dict):
            unknown = set(spec) - {"data", "type", "stride", "default", "name"}
            if unknown:
                raise ValueError(f"{where}: unknown keys {sorted(unknown)}")
            data, type_ = spec.get("data"), spec.get("type")
            stride, default = spec.get("stride", 1), spec.get("default")
        else:
            data, type_, stride, default = spec, None, 1, None
        stride = _check_stride(stride, where)
        data = None if data is None else _as_numeric(data, where)
        return data, type_, stride, default

    def _infer_count(self, specs: Mapping[str, tuple]) -> int:
        """The number of particles the constructor's data describe."""
        counts = {}
        for pname, (data, _, stride, _) in specs.items():
            if data is None:
                continue
            if data.ndim == 0:
                counts[pname] = 1
                continue
            if data.size % stride:
                raise ValueError(
                    f"ParticleArray {self.name!r}: property {pname!r} has {data.size} "
                    f"values, which stride {stride} does not divide"
                )
            counts[pname] = data.size // stride
        # Data of one particle broadcast; the others must agree. An array of
        # one particle beside empty arrays is a mistake, not a broadcast.
        many = {k: v for k, v in counts.items() if v != 1}
        ones = [k for k, v in counts.items() if v == 1 and specs[k][0].ndim]
        if len(set(many.values())) > 1 or (ones and 0 in many.values()):
            detail = ", ".join(f"{k}: {v}" for k, v in counts.items())
            raise ValueError(
                f"ParticleArray {self.name!r}: properties have unequal numbers of "
                f"particles ({detail})"
            )
        if many:
            return next(iter(many.values()))
        return 1 if counts else 0

    def _check_name(self, name: Any, kind: str) -> None:
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"ParticleArray {self.name!r}: {name!r} is not a valid "
                             f"{kind} name")
        if name in _INSTANCE_ATTRS or name in _INIT_KEYWORDS or hasattr(ParticleArray, name):
            raise ValueError(f"ParticleArray {self.name!r}: {name!r} cannot be a {kind} "
                             "name, it is an attribute or method of ParticleArray")

    def __getstate__(self) -> dict[str, Any]:
        # (a pickled view is a copy: the views kept by _set_count would no
        # longer be views of their buffers)
        # (the weak references to who keeps the array, its ghost maker and
        # parallel manager, are not the copy's)
        state = {k: v for k, v in self.__dict__.items() if not isinstance(v, weakref.ref)}
        state["_views"] = {}
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state.setdefault("_views", {})
        self.__dict__.update(state)

    # -- attribute access -----------------------------------------------------
    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):  # pickle and copy probe for these
            raise AttributeError(name)
        d = self.__dict__
        props, consts = d.get("properties", {}), d.get("constants", {})
        if name in props:
            arr = props[name]
            end = d["num_real_particles"] * d["stride"][name]
            return arr[:end] if end < arr.size else arr
        if name in consts:
            return consts[name]
        raise AttributeError(
            f"ParticleArray {d.get('name', '')!r} has no property or constant {name!r}"
        )

    def __setattr__(self, name: str, value: Any) -> None:
        d = self.__dict__
        if "properties" not in d:  # a subclass's __init__ before ours
            d[name] = value
        elif name in d["properties"]:
            self._assign(name, value)
        elif name in d["constants"]:
            self._assign_constant(name, value)
        elif name in d or name.startswith("_") or hasattr(type(self), name):
            d[name] = value
        else:
            raise AttributeError(
                f"ParticleArray {self.name!r} has no property or constant {name!r} "
                "(add it first with add_property or add_constant)"
            )

    def _assign(self, name: str, value: Any) -> None:
        """Write ``value`` into property ``name``: one value or one per element
        of the real particles into the real particles, one per element of all
        particles into all of them (see the class notes)."""
        arr = self.properties[name]
        where = f"ParticleArray {self.name!r}, property {name!r}"
        new = coerce_values(value, arr.dtype, where)
        nreal = self.num_real_particles * self.stride[name]
        if new.size == arr.size:
            arr[...] = new
        elif new.size in (1, nreal):
            arr[:nreal] = new
        else:
            raise ValueError(f"{where}: cannot assign {new.size} values to a property "
                             f"of {nreal} values for the real particles "
                             f"({arr.size} for all particles)")

    def _assign_constant(self, name: str, value: Any) -> None:
        arr = self.constants[name]
        where = f"ParticleArray {self.name!r}, constant {name!r}"
        new = coerce_values(value, arr.dtype, where)
        if new.size not in (1, arr.size):
            raise ValueError(f"{where}: cannot assign {new.size} values to a constant "
                             f"of {arr.size} values")
        arr[...] = new

    def __dir__(self) -> list[str]:
        return sorted(set(super().__dir__()) | set(self.properties) | set(self.constants))

    def __repr__(self) -> str:
        return (f"ParticleArray(name={self.name!r}, n={self.get_number_of_particles()}, "
                f"properties={sorted(self.properties)})")

    def __len__(self) -> int:
        return self.get_number_of_particles()

    # -- properties and constants ---------------------------------------------
    def add_property(self, name: str, type: Any = None, default: Any = None,
                     data: Any = None, stride: int | None = None,
                     _count: int | None = None) -> None:
        """Add a per-particle property, or update the default or data of one.

        Parameters
        ----------
        name
            Property name.
        type
            ``'double'`` (the default), ``'int'``, ``'long'``, ``'unsigned int'``,
            ``'unsigned long'``, ``'float'`` or a numpy dtype. ``tag`` and ``pid``
            are always ``'int'``, ``gid`` always ``'long'``. For an existing
            property, None means its current type.
        default
            The value new particles get (0 unless given): a scalar, or
            ``stride`` values.
        data
            Initial values: a scalar, or ``n * stride`` values. Adding data to
            an array without particles gives it that many particles, as in PySPH.
        stride
            Values per particle (3 for a vector, 9 for a 3x3 matrix); 1 for a
            new property, the current stride for an existing one.
        """
        where = f"ParticleArray {self.name!r}, property {name!r}"
        self._check_name(name, "property")
        if name in self.constants:
            raise ValueError(f"{where}: a constant of this name exists")
        exists = name in self.properties
        if stride is None:
            stride = self.stride[name] if exists else 1
        stride = _check_stride(stride, where)
        arr_data = None if data is None else _as_numeric(data, where)
        if name in BOOKKEEPING:
            if stride != 1:
                raise ValueError(f"{where}: a bookkeeping property has stride 1")
            ctype = BOOKKEEPING[name]
        elif type is None:
            ctype = DTYPE_TO_TYPE[self.properties[name].dtype] if exists else "double"
        else:
            ctype = _resolve_type(type, where)
        dtype = TYPE_TO_DTYPE[ctype]
        if default is not None:
            default = self._check_default(default, dtype, stride, where)

        n = self.get_number_of_particles() if _count is None else _count
        if _count is None and n == 0 and arr_data is not None and arr_data.size \
                and arr_data.ndim:
            if arr_data.size % stride:
                raise ValueError(f"{where}: {arr_data.size} values, which stride {stride} "
                                 "does not divide")
            self.extend(arr_data.size // stride)
            n = self.get_number_of_particles()

        if exists:
            old = self.properties[name]
            if self.stride[name] != stride or old.dtype != dtype:
                raise ValueError(f"{where}: exists with type "
                                 f"{DTYPE_TO_TYPE[old.dtype]!r} and stride "
                                 f"{self.stride[name]}")
            if default is not None:
                self.default_values[name] = default
            if arr_data is not None:
                self._assign(name, arr_data)
            return

        if arr_data is None:
            arr = self._filled(n * stride, 0 if default is None else default, dtype,
                               storage=True)
        elif arr_data.ndim == 0:
            arr = self._filled(n * stride, coerce_values(arr_data, dtype, where)[0], dtype,
                               storage=True)
        else:
            arr = coerce_values(arr_data, dtype, where, storage=True)
            if arr.size != n * stride:
                raise ValueError(
                    f"{where}: has {arr.size} values but the array has {n} particles "
                    f"with stride {stride} ({n * stride} values expected)"
                )
        self.properties[name] = arr
        self._spare[name] = arr  # its own storage: room to shrink into
        self._views.pop(name, None)
        self.stride[name] = stride
        self.default_values[name] = dtype.type(0).item() if default is None else default
        self._bump()

    @staticmethod
    def _check_default(default: Any, dtype: np.dtype, stride: int, where: str) -> Any:
        values = coerce_values(default, dtype, f"{where} default")
        if values.size not in (1, stride):
            raise ValueError(f"{where}: default has {values.size} values; give 1 or "
                             f"stride = {stride}")
        return values[0].item() if values.size == 1 else values

    @staticmethod
    def _filled(size: int, value: Any, dtype: np.dtype, storage: bool = False
                ) -> np.ndarray:
        """``size`` values: ``value`` repeated (a scalar or one particle's values);
        with ``storage`` in a property buffer (:func:`new_buffer`)."""
        value = np.asarray(value, dtype=dtype).ravel()
        if not storage:
            return np.tile(value, size // value.size) if size else np.zeros(0, dtype)
        out = new_buffer(size, dtype)
        if size:
            out.reshape(-1, value.size)[...] = value
        return out

    def remove_property(self, name: str) -> None:
        """Remove a property (not one of the bookkeeping ones)."""
        if name in BOOKKEEPING:
            raise ValueError(f"ParticleArray {self.name!r}: cannot remove {name!r}")
        self._spare.pop(name, None)
        self._views.pop(name, None)
        self._check_props([name])
        del self.properties[name], self.stride[name], self.default_values[name]
        if name in self.output_property_arrays:
            self.output_property_arrays.remove(name)
        if self.lb_props is not None and name in self.lb_props:
            self.lb_props.remove(name)
        self._bump()

    def add_constant(self, name: str, data: Any) -> None:
        """Add (or replace) a constant: a value or array that is not per particle.

        Floating data is stored as double, integer data as long.
        """
        self._check_name(name, "constant")
        where = f"ParticleArray {self.name!r}, constant {name!r}"
        if name in self.properties:
            raise ValueError(f"{where}: clashes with a property")
        arr = np.atleast_1d(_as_numeric(data, where)).ravel()
        kind_dtype = {"f": np.float64, "b": np.int32, "i": np.int64, "u": np.uint64}
        self.constants[name] = np.array(arr, dtype=kind_dtype[arr.dtype.kind])
        self._bump()

    def has_array(self, name: str) -> bool:
        """True if ``name`` is a property of this array."""
        return name in self.properties

    def get(self, *names: str, only_real_particles: bool = True) -> Any:
        """The numpy arrays of the named properties or constants.

        One array for one name, a tuple for several. As in PySPH, the property
        arrays stop after the real particles (the local ones, tag 0: not the
        copies of other ranks' particles or the periodic ghosts), in place (a
        view, as the attributes ``pa.x`` are); ``only_real_particles=False``
        gives all particles (the arrays themselves, ``pa.properties[name]``).
        """
        if not names:
            return None
        missing = [n for n in names if n not in self.properties and n not in self.constants]
        if missing:
            self._check_props(missing)
        nreal = self.num_real_particles
        out = []
        for n in names:
            if n in self.properties:
                arr = self.properties[n]
                end = nreal * self.stride[n]
                out.append(arr[:end] if only_real_particles and end < arr.size else arr)
            else:
                out.append(self.constants[n])
        return out[0] if len(out) == 1 else tuple(out)

    def set(self, **props: Any) -> None:
        """Write values into existing properties or constants (in place)."""
        missing = [n for n in props if n not in self.properties and n not in self.constants]
        if missing:
            self._check_props(missing)
        for pname, value in props.items():
            setattr(self, pname, value)

    def get_carray(self, name: str) -> np.ndarray:
        """The contiguous storage of a property or constant (numpy in psph)."""
        if name in self.constants:
            return self.constants[name]
        self._check_props([name])
        return self.properties[name]

    def get_property_type(self, name: str) -> str:
        """psph's C type name of a property (``'double'``, ``'int'``, ...)."""
        self._check_props([name])
        return DTYPE_TO_TYPE[self.properties[name].dtype]

    def property_names(self) -> list[str]:
        return list(self.properties)

    def get_property_arrays(self, all: bool = True, only_real: bool = True
                            ) -> dict[str, np.ndarray]:
        """Property name -> array (a view), as in PySPH.

        ``all=False`` gives only the output arrays (all if none are set);
        ``only_real`` stops each array after the real particles.
        """
        names = list(self.properties) if all or not self.output_property_arrays \
            else self.output_property_arrays
        count = self.get_number_of_particles(real=only_real)
        return {p: self.properties[p][:count * self.stride[p]] for p in names}

    def _check_props(self, names: Iterable[str]) -> None:
        missing = [n for n in names if n not in self.properties]
        if missing:
            raise KeyError(
                f"ParticleArray {self.name!r} has no propert"
                f"{'y' if len(missing) == 1 else 'ies'} {', '.join(map(repr, missing))}"
            )

    def _bump(self) -> None:
        self.__dict__["_version"] += 1

    @property
    def version(self) -> int:
        """A counter that grows whenever the property arrays are replaced or
        reordered (resized, particles moved, a property added or removed):
        code holding pointers to them (compiled passes, halo patterns) takes
        them again when it changed."""
        return int(self.__dict__["_version"])

    # -- output and load balancing ---------------------------------------------
    def set_output_arrays(self, props: Sequence[str]) -> None:
        """Set the properties that output writes (restart adds what it needs)."""
        self._check_props(props)
        self.__dict__["output_property_arrays"] = list(dict.fromkeys(props))

    def add_output_arrays(self, props: Sequence[str]) -> None:
        """Add properties to those that output writes."""
        self._check_props(props)
        self.set_output_arrays(list(self.output_property_arrays) + list(props))

    def set_lb_props(self, lb_props: Sequence[str]) -> None:
        """Set the properties sent when particles move between ranks."""
        self._check_props(lb_props)
        self.__dict__["lb_props"] = list(dict.fromkeys(lb_props))

    def get_lb_props(self) -> list[str]:
        """The properties sent when particles move between ranks (all unless set)."""
        return list(self.properties) if self.lb_props is None else list(self.lb_props)

    # -- counts and order ------------------------------------------------------
    def get_number_of_particles(self, real: bool = False) -> int:
        """Number of particles; with ``real=True`` only the local ones (tag 0),
        as counted by the last :meth:`align_particles`."""
        if real:
            return self.num_real_particles
        tag = self.properties.get("tag")
        if tag is not None:
            return tag.size
        # During construction, before ``tag`` exists, any property tells.
        for pname, arr in self.properties.items():
            return arr.size // self.stride[pname]
        return 0

    def align_particles(self) -> None:
        """Put local particles (tag 0) first, keeping the order within each tag.

        After this, ``num_real_particles`` is the number of local particles and
        they are the prefix of every property. Arrays are permuted in place.
        """
        tag = self.properties["tag"]
        local = tag == Local
        nreal = int(np.count_nonzero(local))
        if nreal != tag.size and not np.all(local[:nreal]):
            self._permute(np.argsort(~local, kind="stable"))
        self.__dict__["num_real_particles"] = nreal

    def _permute(self, order: np.ndarray) -> None:
        """Reorder all particles in place: new particle k is old particle order[k]."""
        for pname, arr in self.properties.items():
            view = arr.reshape(-1, self.stride[pname])
            view[...] = view[order]
        self._bump()

    def reorder(self, order: Any) -> None:
        """Permute the particles (``order`` lists old indices in the new order).

        Used to keep spatially close particles close in memory. Local particles
        are put first again afterwards (see :meth:`align_particles`).
        """
        n = self.get_number_of_particles()
        arr = np.asarray(order)
        if not (arr.size == n and (n == 0 or arr.dtype.kind in "iu")
                and np.array_equal(np.sort(arr.ravel()), np.arange(n))):
            raise ValueError(f"ParticleArray {self.name!r}: reorder needs a permutation "
                             f"of the {n} integer indices 0 .. {n - 1}")
        if n:
            self._permute(arr.astype(np.int64).ravel())
        self.align_particles()

    # -- adding and removing particles ----------------------------------------
    def _new_gids(self, count: int, below: int | None = None) -> np.ndarray:
        gid = self.properties["gid"] if below is None else self.properties["gid"][:below]
        start = int(gid.max()) + 1 if gid.size else 0
        return np.arange(start, start + count, dtype=gid.dtype)

    def add_particles(self, align: bool = True, **props: Any) -> None:
        """Append particles; properties not given take their default values.

        Properties that the array does not have are an error (add them first
        with :meth:`add_property`). New particles get fresh global ids unless
        ``gid`` is given. With ``align`` the local particles are put first.
        """
        unknown = [p for p in props if p not in self.properties]
        if unknown:
            raise KeyError(f"ParticleArray {self.name!r}: add_particles got unknown "
                           f"propert{'y' if len(unknown) == 1 else 'ies'} "
                           f"{', '.join(map(repr, unknown))}")
        if not props:
            return
        values, counts = {}, {}
        for p, v in props.items():
            where = f"ParticleArray {self.name!r}, add_particles, property {p!r}"
            new = coerce_values(v, self.properties[p].dtype, where)
            if new.size % self.stride[p]:
                raise ValueError(f"{where}: got {new.size} values, not a multiple of its "
                                 f"stride {self.stride[p]}")
            values[p], counts[p] = new, new.size // self.stride[p]
        if len(set(counts.values())) > 1:
            raise ValueError(f"ParticleArray {self.name!r}: add_particles got unequal "
                             f"numbers of particles {counts}")
        count = next(iter(counts.values()))
        if count == 0:
            return
        n = self.get_number_of_particles()
        self._set_count(n + count, keep=n)
        for pname, arr in self.properties.items():
            s = self.stride[pname]
            tail = arr[n * s:]
            if pname in values:
                tail[...] = values[pname]
            elif pname == "gid":
                tail[...] = self._new_gids(count, below=n)
            else:
                tail[...] = self._filled(count * s, self.default_values[pname], arr.dtype)
        if align:
            self.align_particles()

    def extend(self, count: int) -> None:
        """Append ``count`` particles with default values (and fresh gids)."""
        if count > 0:
            self.add_particles(tag=self._filled(count, self.default_values["tag"],
                                                self.properties["tag"].dtype))

    def remove_particles(self, indices: Any, align: bool = True) -> None:
        """Remove the particles at ``indices`` (integers or a boolean mask).

        As in PySPH, from the highest index down, each removed particle's
        place is taken by the current last particle, so the particles that
        stay keep their order except for those moved into the holes (a
        PySPH scene that removes particles gets them in the same order).
        Repeated indices count once.
        """
        n = self.get_number_of_particles()
        idx = _as_indices(indices, n, f"ParticleArray {self.name!r}, remove_particles")
        if idx.size == 0:
            return
        self._take(_order_after_removal(n, idx))
        if align:
            self.align_particles()

    def remove_tagged_particles(self, tag: int, align: bool = True) -> None:
        """Remove all particles with the given tag (e.g. all remote copies)."""
        self.remove_particles(np.flatnonzero(self.properties["tag"] == tag), align=align)

    def _take(self, keep: np.ndarray) -> None:
        """Keep the particles ``keep`` (distinct indices), in that order,
        moving them down within the existing storage."""
        m = int(keep.size)
        # Increasing and ending at m - 1: the first m particles, unmoved.
        prefix = m == 0 or (int(keep[-1]) == m - 1 and bool(np.all(np.diff(keep) > 0)))
        if not prefix:
            for pname, arr in self.properties.items():
                s = self.stride[pname]
                view = arr if s == 1 else arr.reshape(-1, s)
                if arr.base is None or self._buffer_of(pname, arr) is not None:
                    view[:m] = view[keep]
                else:  # a view of memory the array does not own: leave it alone
                    self.properties[pname] = view[keep].ravel()
        self._set_count(m, keep=m)

    # -- storage with spare room -------------------------------------------------
    def _buffer_of(self, pname: str, arr: np.ndarray) -> np.ndarray | None:
        """The spare-room buffer ``arr`` is the prefix view of, if any."""
        buf: np.ndarray | None = self._spare.get(pname)
        if buf is None:
            return None
        if arr is buf or arr is self._views.get(pname):
            return buf  # (the buffer itself, or the view cut from it here)
        if storage_owner(arr) is not storage_owner(buf) or \
                (arr.size and arr.ctypes.data != buf.ctypes.data):
            return None
        return buf

    def _set_count(self, count: int, keep: int | None = None, spare: bool = True) -> None:
        """Make every property hold ``count`` particles, keeping the values of
        the first ``keep`` (default: all that fit); the others are undefined.

        Each property is the prefix view of a buffer with spare room, so
        shrinking is a new view and growing within the room copies nothing;
        a buffer that must grow gets ``SPARE`` more room than asked for
        (none with ``spare=False``, for arrays made once at their size).
        Bumps ``version`` (the arrays are new objects). Tags are not
        looked at: call :meth:`align_particles` when they are right.
        """
        n_old = self.get_number_of_particles()
        keep = min(count, n_old) if keep is None else keep
        if keep > min(count, n_old):
            raise ValueError(f"ParticleArray {self.name!r}: cannot keep {keep} of {n_old} "
                             f"particles in {count}")
        for pname, arr in list(self.properties.items()):
            s = self.stride[pname]
            need = count * s
            buf = self._buffer_of(pname, arr)
            if buf is None and arr.base is None and arr.size >= need and count <= n_old:
                buf = arr  # shrinking a plain array: its own storage is the room
                self._spare[pname] = buf
            if buf is not None and buf.size >= need:
                self.properties[pname] = self._views[pname] = buf[:need]
                continue
            room = count + int(SPARE * count) + 16 if spare else count
            fresh = new_buffer(room * s, arr.dtype)  # (placed apart in the cache)
            fresh[:keep * s] = arr[:keep * s]
            self._spare[pname] = fresh
            self.properties[pname] = self._views[pname] = fresh[:need]
        self._bump()

    def resize(self, count: int) -> None:
        """Keep the first ``count`` particles, or extend with defaults to ``count``."""
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
            raise ValueError(f"ParticleArray {self.name!r}: resize needs a count >= 0, "
                             f"got {count!r}")
        n = self.get_number_of_particles()
        if count < n:
            self._set_count(count, keep=count)  # a view of the same storage
            self.align_particles()
        else:
            self.extend(count - n)

    def clear(self) -> None:
        """Remove all particles and all properties but the bookkeeping ones."""
        for pname in list(self.properties):
            if pname not in BOOKKEEPING:
                self.remove_property(pname)
        self._take(np.zeros(0, dtype=np.int64))
        self.__dict__["num_real_particles"] = 0

    def empty_clone(self, props: Sequence[str] | None = None) -> "ParticleArray":
        """A new array without particles, with the same properties (types,
        strides, defaults), constants and output arrays; ``props`` limits the
        properties (the bookkeeping ones are always there)."""
        if props is not None:
            self._check_props(props)
        wanted = set(self.properties if props is None else props) | set(BOOKKEEPING)
        spec: dict[str, Any] = {p: {"type": DTYPE_TO_TYPE[arr.dtype], "stride": self.stride[p],
                    "default": self.default_values[p]}
                for p, arr in self.properties.items() if p in wanted}
        out = ParticleArray(self.name, constants=self.constants, **spec)
        out.set_output_arrays([p for p in self.output_property_arrays if p in wanted])
        if self.lb_props is not None:
            out.set_lb_props([p for p in self.lb_props if p in wanted])
        return out

    def ensure_properties(self, src: "ParticleArray", props: Sequence[str] | None = None
                          ) -> None:
        """Add the properties of ``src`` (or those named) that this array lacks."""
        for pname in (src.properties if props is None else props):
            if pname not in self.properties:
                src._check_props([pname])
                self.add_property(pname, type=src.get_property_type(pname),
                                  default=src.default_values[pname],
                                  stride=src.stride[pname])

    def extract_particles(self, indices: Any, dest_array: "ParticleArray | None" = None,
                          align: bool = True, props: Sequence[str] | None = None
                          ) -> "ParticleArray":
        """Copies of the particles at ``indices``, in a new array or appended to
        ``dest_array`` (which must have the properties copied).

        ``props`` limits the copied properties (the bookkeeping ones are always
        copied). Indices may repeat.
        """
        if dest_array is not None and not isinstance(dest_array, ParticleArray):
            raise TypeError(f"ParticleArray {self.name!r}: extract_particles dest_array "
                            f"must be a ParticleArray, got {type(dest_array).__name__} "
                            "(pass props= by keyword)")
        n = self.get_number_of_particles()
        idx = _as_indices(indices, n, f"ParticleArray {self.name!r}, extract_particles")
        if props is not None:
            self._check_props(props)
        names = list(self.properties) if props is None else \
            list(dict.fromkeys(list(props) + list(BOOKKEEPING)))
        dest = self.empty_clone(props) if dest_array is None else dest_array
        if idx.size:
            data = {p: self.properties[p].reshape(-1, self.stride[p])[idx] for p in names}
            dest.add_particles(align=align, **data)
        return dest

    def copy(self) -> "ParticleArray":
        """A deep copy of the array (same particle order and real count)."""
        out = self.extract_particles(np.arange(self.get_number_of_particles()), align=False)
        out.__dict__["num_real_particles"] = self.num_real_particles
        return out

    def append_parray(self, other: "ParticleArray", align: bool = True,
                      update_constants: bool = False) -> None:
        """Append the particles of ``other``, gids kept unless they clash.

        Properties of ``other`` that this array lacks are added first (as in
        PySPH); with ``update_constants`` so are its constants. When a gid of
        ``other`` is already used here (two arrays made apart number their
        particles from 0 alike), the appended particles get fresh gids, so
        that gids stay unique (a parallel run needs them so).
        """
        if not isinstance(other, ParticleArray):
            raise TypeError(f"ParticleArray {self.name!r}: append_parray needs a "
                            f"ParticleArray, got {type(other).__name__}")
        clash = [p for p in other.properties
                 if p in self.properties and self.stride[p] != other.stride[p]]
        if clash:
            raise ValueError(f"ParticleArray {self.name!r}: append_parray from "
                             f"{other.name!r}: properties {clash} have different strides")
        if other.get_number_of_particles() == 0:
            return
        self.ensure_properties(other)
        if update_constants:
            for cname, value in other.constants.items():
                if cname not in self.constants:
                    self.add_constant(cname, value)
        props = dict(other.properties)
        theirs = np.asarray(props["gid"])
        mine = self.properties["gid"][:self.get_number_of_particles()]
        if np.unique(theirs).size < theirs.size or np.intersect1d(mine, theirs).size:
            del props["gid"]
        self.add_particles(align=align, **props)

    def copy_properties(self, source: "ParticleArray", start_index: int = 0,
                        end_index: int | None = None) -> None:
        """Copy the values of the properties shared with ``source`` into
        particles ``start_index`` .. ``end_index`` of this array."""
        n = source.get_number_of_particles()
        end = start_index + n if end_index is None else end_index
        for pname, arr in source.properties.items():
            if pname in self.properties:
                s = self.stride[pname]
                self.properties[pname][start_index * s:end * s] = arr[:(end - start_index) * s]

    def set_name(self, name: str) -> None:
        """Rename the array (as PySPH's ``set_name``).

        Raises
        ------
        ValueError
            When ``name`` is not a non-empty string.
        """
        if not isinstance(name, str) or not name:
            raise ValueError(f"ParticleArray {self.__dict__.get('name')!r}: set_name needs a "
                             f"non-empty string, got {name!r}")
        self.__dict__["name"] = name

    def set_tag(self, tag: int, indices: Any = None) -> None:
        """Set the tag of the given particles (all when ``indices`` is None).

        As in PySPH this does not move particles: call :meth:`align_particles`
        afterwards to put the local ones first again.
        """
        if indices is None:
            self.properties["tag"][:] = tag
        else:
            n = self.get_number_of_particles()
            self.properties["tag"][_as_indices(indices, n, f"ParticleArray "
                                               f"{self.name!r}, set_tag")] = tag

    def set_pid(self, pid: int) -> None:
        """Set the owner rank of all particles."""
        self.properties["pid"][:] = pid

    # -- PySPH's other per-array helpers -----------------------------------------
    def set_to_zero(self, props: Sequence[str]) -> None:
        """Set the named properties of all particles to zero (PySPH's)."""
        self._check_props(props)
        for pname in props:
            self.properties[pname][:] = 0

    def copy_over_properties(self, props: Mapping[str, str]) -> None:
        """Copy properties into others, of all particles (PySPH's):
        ``{'x': 'x0', 'y': 'y0'}`` copies ``x`` into ``x0`` and ``y`` into
        ``y0``.

        Raises
        ------
        KeyError
            When a property is not in the array.
        ValueError
            When the two properties of a pair have different strides.
        """
        self._check_props(list(props) + list(props.values()))
        for src, dst in props.items():
            if self.stride[src] != self.stride[dst]:
                raise ValueError(
                    f"ParticleArray {self.name!r}, copy_over_properties: {src!r} has "
                    f"stride {self.stride[src]} and {dst!r} stride {self.stride[dst]}")
            self.properties[dst][:] = self.properties[src]

    def set_time(self, time: float) -> None:
        """Set the array's time (the solver sets it to its own after each
        step, as PySPH's does)."""
        self.__dict__["_time"] = float(time)

    def get_time(self) -> float:
        """The array's time (:meth:`set_time`; 0 until set)."""
        return float(self.__dict__.get("_time", 0.0))

    def set_num_real_particles(self, value: int) -> None:
        """Set the count of real particles (PySPH's; :meth:`align_particles`
        counts them from the tags, which is what psph itself does)."""
        n = self.get_number_of_particles()
        if not 0 <= int(value) <= n:
            raise ValueError(f"ParticleArray {self.name!r}: set_num_real_particles({value}) "
                             f"is not between 0 and the {n} particles")
        self.__dict__["num_real_particles"] = int(value)

    def update_backend(self, backend: str | None = None) -> None:
        """PySPH's backend switch: psph has one backend (Cython on the
        CPU), so only ``None`` and ``'cython'`` are accepted."""
        if backend not in (None, "cython"):
            raise ValueError(f"ParticleArray {self.name!r}: update_backend({backend!r}): "
                             "psph has only the Cython (CPU) backend, no OpenCL or CUDA")

    def set_device_helper(self, gpu: Any) -> None:
        """Not in psph: PySPH's OpenCL/CUDA copy of the array."""
        raise NotImplementedError(f"ParticleArray {self.name!r}: set_device_helper is not in "
                                  "psph, which has no OpenCL or CUDA backend")

    def update_min_max(self, props: Sequence[str] | None = None) -> None:
        """Not in psph: PySPH keeps each array's ``minimum`` and ``maximum`` on
        its ``cyarray`` for its own neighbour search; psph's properties are
        numpy arrays."""
        raise NotImplementedError(
            f"ParticleArray {self.name!r}: update_min_max is not in psph, whose "
            "properties are numpy arrays without PySPH's 'minimum' and 'maximum': take "
            "pa.x.min() and pa.x.max() (the real particles) or "
            "pa.get('x', only_real_particles=False).min() (all particles) instead")
