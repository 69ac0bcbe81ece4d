"""Periodic domains: wrap particles into the box and make ghost copies.

A :class:`DomainManager` describes an axis-aligned box ``[xmin, xmax) x
[ymin, ymax) x [zmin, zmax)`` that is periodic in some directions. Its
:meth:`~DomainManager.update`, which the neighbour search calls before binning,

1. wraps local particles (tag 0) that left the box along a periodic direction
   back in (``x -> x - L`` or ``x + L``);
2. removes the ghosts (tag 2) made by the previous update;
3. creates new ghosts, appended after the local and remote particles: for each
   periodic direction in turn (x, then y, then z) every particle (local,
   remote and the ghosts made for earlier directions, which gives the edge
   and corner copies) closer than the interaction radius ``r = radius_scale *
   max(h)`` (over all arrays) to the low (high) face is copied, all
   properties, shifted by ``+L`` (``-L``). Ghosts keep the gid of the
   particle they copy.

With periodic lengths of at least ``2 r`` every pair of particles has at most
one periodic image within ``r`` (the minimum-image convention), so the ghost
neighbours of a particle are exactly its periodic neighbours.

The manager remembers, for each ghost, the real particle (tag 0 or 1) it copies
and its shift, so :meth:`~DomainManager.refresh` can update ghost properties
with a cheap gather after an equation group changed them.

With a *skin* (a fraction of the interaction radius, :attr:`DomainManager.skin`)
the ghosts are made that much deeper, and an update keeps them, refreshing
their properties (:meth:`~DomainManager.set_ghost_props`), while they still
hold every periodic neighbour: no real particle has moved more than half
the skin since they were made (less what the radius grew) and no array was
resized or reordered, as for the MPI halo
(:class:`psph.parallel.manager.ParallelManager`). Particles are wrapped at
rebuilds only: in between, one that crossed a periodic face is outside the
box by less than that move, and its ghost (made at the rebuild, refreshed
since) is its image inside. Kept ghosts are a superset, in another order,
of the ghosts a rebuild would make, so results differ from a run without a
skin by round-off only (the neighbours are the same; their sums run in
another order).
"""

from __future__ import annotations

import math
import weakref
from typing import Iterable, Mapping, Sequence

import numpy as np

from ._gather import copy_rows
from ._motion import skin_scan
from .particle_array import Ghost, Local, ParticleArray

_AXES = ("x", "y", "z")


def _row_bytes(pa: ParticleArray, names: list[str]) -> np.ndarray:
    """Bytes per particle of each of ``names`` (the compiled row copy's widths)."""
    return np.array([pa.stride[p] * pa.properties[p].dtype.itemsize for p in names],
                    dtype=np.int64)


def ghost_maker(pa: ParticleArray) -> "DomainManager | None":
    """The periodic :class:`DomainManager` that makes the ghosts of ``pa``
    (the one it was last attached to), or None."""
    ref = pa.__dict__.get("_ghost_maker")
    maker = ref() if ref is not None else None
    if maker is None or not any(p is pa for p in maker.particles):
        return None
    return maker


class DomainManager:
    """A box, periodic in some directions, that makes ghost particles.

    Parameters
    ----------
    xmin, xmax, ymin, ymax, zmin, zmax
        The box. Only the bounds of periodic directions are used.
    periodic_in_x, periodic_in_y, periodic_in_z
        Which directions wrap around.
    n_layers
        Accepted for PySPH compatibility; ghosts always fill the interaction
        radius ``radius_scale * max(h)`` next to each periodic face.
    skin
        Ghosts are made this fraction of the interaction radius deeper and
        kept (only refreshed) while they hold every neighbour (see the
        module docstring); 0 rebuilds them at every update.

    Notes
    -----
    Particles outside the box along a non-periodic direction are left alone.
    Ghosts are created from the particles present at :meth:`update` (local
    and remote), so run the halo exchange before it.
    """

    def __init__(self, xmin: float = -1000.0, xmax: float = 1000.0,
                 ymin: float = -1000.0, ymax: float = 1000.0,
                 zmin: float = -1000.0, zmax: float = 1000.0,
                 periodic_in_x: bool = False, periodic_in_y: bool = False,
                 periodic_in_z: bool = False, n_layers: float = 2.0,
                 skin: float = 0.0) -> None:
        self.lo = np.array([xmin, ymin, zmin], dtype=np.float64)
        self.hi = np.array([xmax, ymax, zmax], dtype=np.float64)
        self.periodic = (bool(periodic_in_x), bool(periodic_in_y), bool(periodic_in_z))
        self.n_layers = n_layers
        for d, axis in enumerate(_AXES):
            if not (np.isfinite(self.lo[d]) and np.isfinite(self.hi[d])):
                raise ValueError(f"DomainManager: {axis}min and {axis}max must be finite, "
                                 f"got {self.lo[d]} and {self.hi[d]}")
            if self.periodic[d] and not self.lo[d] < self.hi[d]:
                raise ValueError(f"DomainManager: periodic in {axis} needs {axis}min < "
                                 f"{axis}max, got {self.lo[d]} and {self.hi[d]}")
        self.lengths = self.hi - self.lo
        self.particles: list[ParticleArray] = []
        self.radius_scale = 2.0
        self.dim = 3
        self.radius = 0.0
        self.skin = skin
        #: ghost rebuilds (updates that did not keep the ghosts)
        self.n_rebuilds = 0
        #: what the ghosts were made from, while they may be kept: the depth
        #: they were made to and, per array, (real count, total count,
        #: version, gid array, the real particles' coordinates then)
        self._built: tuple[float, dict[str, tuple]] | None = None
        #: array name -> the properties kept ghosts are refreshed with (see
        #: set_ghost_props); arrays not named get all of them
        self._ghost_props: dict[str, list[str]] = {}
        self._attached = False
        # Per array name: ghost positions in the array, their originals, shifts,
        # and the gid array object they refer to (replaced on any resize).
        self._ghosts: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, object]] = {}
        #: (array name, properties) -> the array's version, their bytes per
        #: particle and shift columns, for the compiled copy (see _rows_layout)
        self._layouts: dict[tuple, tuple[int, np.ndarray, np.ndarray]] = {}

    # PySPH's names for the box and its periodicity.
    xmin = property(lambda self: float(self.lo[0]), doc="lower x bound")
    xmax = property(lambda self: float(self.hi[0]), doc="upper x bound")
    ymin = property(lambda self: float(self.lo[1]), doc="lower y bound")
    ymax = property(lambda self: float(self.hi[1]), doc="upper y bound")
    zmin = property(lambda self: float(self.lo[2]), doc="lower z bound")
    zmax = property(lambda self: float(self.hi[2]), doc="upper z bound")
    periodic_in_x = property(lambda self: self.periodic[0], doc="periodic in x")
    periodic_in_y = property(lambda self: self.periodic[1], doc="periodic in y")
    periodic_in_z = property(lambda self: self.periodic[2], doc="periodic in z")

    @property
    def skin(self) -> float:
        """The ghosts' skin, a fraction of the interaction radius (0: none)."""
        return self._skin

    @skin.setter
    def skin(self, value: float) -> None:
        if not value >= 0:
            raise ValueError(f"DomainManager: skin must be >= 0, got {value!r}")
        self._skin = float(value)
        self._built = None

    def set_ghost_props(self, props: Mapping[str, Iterable[str]] | None) -> None:
        """Refresh kept ghosts with only these properties (array name ->
        names, e.g. what the compiled passes read from neighbours; the
        coordinates, ``h`` and ``gid`` always); arrays not named, and all
        arrays when None, get every property. A rebuild copies every
        property."""
        out = {}
        for name, names in (props or {}).items():
            pa = next((p for p in self.particles if p.name == name), None)
            have = pa.properties if pa is not None else {}
            always = {"h", "gid", *_AXES[:self.dim]} & set(have)
            out[name] = sorted((set(names) | always) - {"tag"})
        self._ghost_props = out

    @property
    def is_periodic(self) -> bool:
        """True if any direction is periodic."""
        return any(self.periodic)

    def set_particles(self, particles: Sequence[ParticleArray], radius_scale: float,
                      dim: int) -> None:
        """Attach the particle arrays (the neighbour search calls this)."""
        if dim not in (1, 2, 3):
            raise ValueError(f"DomainManager: dim must be 1, 2 or 3, got {dim}")
        for d in range(dim, 3):
            if self.periodic[d]:
                raise ValueError(f"DomainManager: periodic_in_{_AXES[d]} needs dim > {d}, "
                                 f"got dim {dim}")
        if not radius_scale > 0:
            raise ValueError(f"DomainManager: radius_scale must be positive, got "
                             f"{radius_scale}")
        names = [pa.name for pa in particles]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"DomainManager: particle array names must be unique, "
                             f"repeated: {dup}")
        self.particles = list(particles)
        self.radius_scale = float(radius_scale)
        self.dim = int(dim)
        self._ghosts = {}
        self._built = None
        self._attached = True
        for pa in self.particles:
            # (so that a reader of the arrays finds who makes their ghosts)
            pa._ghost_maker = weakref.ref(self)

    # -- the update --------------------------------------------------------------
    def update(self, rebuild: bool = False) -> None:
        """Wrap local particles into the box, then rebuild all ghosts (or,
        with a skin, refresh them while they hold; ``rebuild`` rebuilds
        them anyway).

        Ghost slots are rewritten in place and the arrays only grow or shrink
        by the change in the ghost count, so a steady state costs a gather of
        the ghosts rather than a copy of every array.
        """
        if not self._attached:
            raise RuntimeError("DomainManager.update: no particle arrays; call "
                               "set_particles first (LinkedListNNPS(domain=...) does)")
        if not rebuild and self._ghosts_hold():
            for pa in self.particles:
                self.refresh(pa.name, self._ghost_props.get(pa.name))
            return
        self._rebuild(self.radius_scale)

    def _rebuild(self, radius_scale: float) -> None:
        """Wrap, and make all ghosts anew for a reach of ``radius_scale``
        times the largest ``h`` (plus the skin)."""
        self._built = None
        self.n_rebuilds += 1
        self._ghosts = {}
        nreal = [self._ghosts_to_tail(pa) for pa in self.particles]
        if not self.is_periodic:
            for pa, m in zip(self.particles, nreal):
                if m < pa.get_number_of_particles():
                    pa.resize(m)
            return
        for pa in self.particles:
            self._wrap(pa)
        self.radius = self._interaction_radius(nreal, radius_scale)
        for d, axis in enumerate(_AXES):
            if self.periodic[d] and self.lengths[d] < 2.0 * self.radius:
                raise ValueError(
                    f"DomainManager: the periodic length in {axis} ({self.lengths[d]}) is "
                    f"shorter than twice the interaction radius (2 * {self.radius} = "
                    f"{2.0 * self.radius}); enlarge the box or reduce h")
        depth = self.radius * (1.0 + self._skin)
        for pa, m in zip(self.particles, nreal):
            src, shift = self._ghost_sources(pa, m, depth)
            self._install(pa, m, src, shift)
            ghosts = np.arange(m, m + src.size, dtype=np.int64)
            self._ghosts[pa.name] = (ghosts, src, shift, pa.properties["gid"])
        if self._skin > 0:
            axes = _AXES[:self.dim]
            self._built = (depth, {
                pa.name: (m, pa.get_number_of_particles(), pa.version, pa.properties["gid"],
                          [pa.properties[ax][:m].copy() for ax in axes])
                for pa, m in zip(self.particles, nreal)})

    def make_ghosts_current(self, radius_scale: float | None = None) -> None:
        """Give every ghost all the properties of its original as they are
        now, as a rebuild would: for readers other than the run's equations
        (a user's :class:`~psph.tools.interpolator.Interpolator` or
        :class:`~psph.tools.sph_evaluator.SPHEvaluator`), which may read
        what kept ghosts do not carry, between updates, with a kernel that
        reaches ``radius_scale`` times ``h`` (when that is more than the
        run's). Kept ghosts that still hold every neighbour of that reach
        are refreshed in place (the run's own next update finds them as it
        left them); others are made anew, at the positions the run's next
        update would use, deep enough for both."""
        if not self._attached or not self.is_periodic:
            return
        scale = max(self.radius_scale, radius_scale or 0.0)
        if self._ghosts_hold(scale):
            for pa in self.particles:
                self.refresh(pa.name, None)
        else:
            self._rebuild(scale)

    def _ghosts_hold(self, radius_scale: float | None = None) -> bool:
        """Whether the ghosts made last still hold every periodic neighbour
        (see the module docstring), of a reach of ``radius_scale`` (default
        :attr:`radius_scale`) times ``h``."""
        if self._built is None:
            return False
        depth, built = self._built
        axes = _AXES[:self.dim]
        cur, refs, hs, ns = [], [], [], []
        for pa in self.particles:
            entry = built.get(pa.name)
            if entry is None:
                return False
            m, total, version, gid, ref = entry
            if pa.version != version or pa.properties["gid"] is not gid or \
                    pa.get_number_of_particles() != total or pa.num_real_particles > m:
                return False  # resized, reordered or particles added
            h = pa.properties["h"]
            cur.append([pa.properties[ax] for ax in axes])
            refs.append(ref)
            hs.append(h if h.dtype == np.float64 else
                      np.ascontiguousarray(h[:m], dtype=np.float64))
            ns.append(m)
        # One compiled pass over every array (the halos' skin test's): no
        # periodic face is tested (a particle that crossed one stays
        # unwrapped, by less than the move allowed, until the next rebuild).
        flags = np.empty(3)
        skin_scan(cur, refs, hs, np.array(ns, dtype=np.int64),
                  ((False,) * self.dim, [0.0] * self.dim, [0.0] * self.dim), flags)
        bad, moved, hmax = (float(v) for v in flags)
        if bad or not math.isfinite(moved):
            return False
        hmax = max(hmax, 0.0)
        scale = self.radius_scale if radius_scale is None else radius_scale
        return scale * hmax + 2.0 * moved <= depth

    @staticmethod
    def _ghosts_to_tail(pa: ParticleArray) -> int:
        """Make the array's ghosts (if any) its tail; the number of the others."""
        tag = pa.properties["tag"]
        ghost = tag == Ghost
        m = tag.size - int(np.count_nonzero(ghost))
        if m < tag.size and not np.all(ghost[m:]):
            pa.remove_tagged_particles(Ghost)  # something was appended after them
        return m

    def _wrap(self, pa: ParticleArray) -> None:
        nloc = int(np.count_nonzero(pa.properties["tag"] == Local))
        for d, axis in enumerate(_AXES):
            if not self.periodic[d] or nloc == 0:
                continue
            c = pa.properties[axis][:nloc]  # locals are the prefix
            lo, length = self.lo[d], self.lengths[d]
            out = np.flatnonzero((c < lo) | (c >= self.hi[d]))
            if out.size:
                v = lo + np.mod(c[out] - lo, length)
                v[v >= self.hi[d]] = lo  # round-off of mod near the top face
                c[out] = v

    def _interaction_radius(self, nreal: Sequence[int], radius_scale: float) -> float:
        hmax = 0.0
        for pa, m in zip(self.particles, nreal):
            h = pa.properties.get("h")
            if h is None:
                raise KeyError(f"DomainManager: particle array {pa.name!r} has no "
                               "property 'h'")
            if m:
                hmax = max(hmax, float(np.max(h[:m])))
        return radius_scale * hmax

    def _ghost_sources(self, pa: ParticleArray, m: int, r: float
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Originals (indices below m) and shifts of the ghosts of one array:
        the copies of the particles within ``r`` of a periodic face."""
        src = np.zeros(0, dtype=np.int64)
        shift = np.zeros((0, 3))
        for d, axis in enumerate(_AXES):
            if not self.periodic[d]:
                continue
            c = pa.properties[axis]
            real = c[:m]
            earlier = c[src] + shift[:, d]  # ghosts made for earlier directions
            new_src, new_shift = [src], [shift]
            low, high = self.lo[d] + r, self.hi[d] - r
            for sign, in_real, in_earlier in ((1.0, real <= low, earlier <= low),
                                              (-1.0, real >= high, earlier >= high)):
                idx = np.flatnonzero(in_real)
                moved = np.zeros((idx.size, 3))
                moved[:, d] = sign * self.lengths[d]
                new_src.append(idx.astype(np.int64))
                new_shift.append(moved)
                idx = np.flatnonzero(in_earlier)
                moved = shift[idx]
                moved[:, d] += sign * self.lengths[d]
                new_src.append(src[idx])
                new_shift.append(moved)
            src = np.concatenate(new_src)
            shift = np.concatenate(new_shift)
        return src, shift

    @staticmethod
    def _install(pa: ParticleArray, m: int, src: np.ndarray, shift: np.ndarray) -> None:
        """Make particles m.. of the array the ghosts src + shift (all properties).

        The array is set to its new count within its spare room (no new
        particles with defaults and fresh gids that the copies then
        overwrite), and every property of the ghosts is written in place."""
        old = pa.get_number_of_particles() - m
        new = src.size
        if new != old:
            pa._set_count(m + new, keep=m + min(old, new))
        if not new:
            return
        props = pa.properties
        names = list(props)
        widths = _row_bytes(pa, names)
        # (a coordinate that no ghost shifts is copied as it is)
        axes = np.array([_AXES.index(p) if p in _AXES and np.any(shift[:, _AXES.index(p)])
                         else -1 for p in names], dtype=np.int64)
        copy_rows([props[p] for p in names], widths, axes, src,
                  np.arange(m, m + new, dtype=np.int64), np.ascontiguousarray(shift))
        props["tag"][m:m + new] = Ghost

    # -- bookkeeping -------------------------------------------------------------
    def _entry(self, array_name: str) -> tuple[ParticleArray, tuple]:
        pa = next((p for p in self.particles if p.name == array_name), None)
        if pa is None:
            raise KeyError(f"DomainManager: no particle array named {array_name!r} "
                           f"(have {[p.name for p in self.particles]})")
        entry = self._ghosts.get(array_name)
        if entry is None:
            n = 0
            entry = (np.zeros(n, np.int64), np.zeros(n, np.int64), np.zeros((n, 3)),
                     pa.properties["gid"])
        elif entry[3] is not pa.properties["gid"]:
            raise RuntimeError(f"DomainManager: particle array {array_name!r} was resized "
                               "or reordered since the last update(); call update() "
                               "(or permute() after a reorder)")
        return pa, entry

    def ghost_indices(self, array_name: str) -> np.ndarray:
        """Indices, in array ``array_name``, of the ghosts of the last update."""
        return self._entry(array_name)[1][0].copy()

    def ghost_origin(self, array_name: str) -> np.ndarray:
        """For each ghost (in :meth:`ghost_indices` order), the index of the real
        particle (tag 0 or 1) it copies."""
        return self._entry(array_name)[1][1].copy()

    def ghost_shift(self, array_name: str) -> np.ndarray:
        """For each ghost, its shift (n_ghosts x 3) from the particle it copies."""
        return self._entry(array_name)[1][2].copy()

    def refresh(self, array_name: str, props: str | Iterable[str] | None = None) -> None:
        """Copy the current values of ``props`` from the originals to their ghosts.

        Positions ``x``, ``y``, ``z`` get the ghost's shift added. ``None``
        refreshes every property except the bookkeeping ``tag``.
        """
        pa, (ghosts, src, shift, _) = self._entry(array_name)
        if props is None:
            props = [p for p in pa.properties if p != "tag"]
        elif isinstance(props, str):
            props = [props]
        props = list(props)
        missing = [p for p in props if p not in pa.properties]
        if missing:
            raise KeyError(f"DomainManager.refresh: particle array {array_name!r} has no "
                           f"propert{'y' if len(missing) == 1 else 'ies'} {missing}")
        if ghosts.size == 0:
            return
        # One compiled call for all the properties (the arithmetic of
        # ``arr[ghosts] = arr[src] + shift``, bit for bit).
        widths, axes = self._rows_layout(pa, props)
        copy_rows([pa.properties[p] for p in props], widths, axes, src, ghosts, shift)

    def _rows_layout(self, pa: ParticleArray, props: list[str]
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Bytes per particle and shift column (-1: none) of each property,
        worked out once per array and list of properties while the array's
        ``version`` holds (a property removed and added again with another
        stride or type must not be copied with its old row width)."""
        key = (pa.name, tuple(props))
        cached = self._layouts.get(key)
        if cached is not None and cached[0] == pa.version:
            return cached[1], cached[2]
        layout = (_row_bytes(pa, props),
                  np.array([_AXES.index(p) if p in _AXES else -1 for p in props],
                           dtype=np.int64))
        if len(self._layouts) > 64:  # (callers that refresh ever new lists)
            self._layouts.clear()
        self._layouts[key] = (pa.version, *layout)
        return layout

    def permute(self, array_name: str, order: np.ndarray) -> None:
        """Follow ``ParticleArray.reorder(order)`` of array ``array_name`` (new
        particle k is old particle ``order[k]``) so refresh stays valid.

        ``order`` must keep the local particles first (as
        ``LinkedListNNPS.get_spatially_ordered_indices`` does), so that the
        reorder applies it unchanged.
        """
        entry = self._ghosts.get(array_name)
        pa = next((p for p in self.particles if p.name == array_name), None)
        # (the next update rebuilds: the build's positions are in the old order)
        self._built = None
        if entry is None or pa is None:
            return
        order = np.asarray(order, dtype=np.int64)
        inv = np.empty_like(order)
        inv[order] = np.arange(order.size, dtype=np.int64)
        ghosts, src, shift, _ = entry
        self._ghosts[array_name] = (inv[ghosts], inv[src], shift, pa.properties["gid"])
