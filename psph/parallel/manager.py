"""The parallel manager: decomposition, migration, halos and load balance.

:class:`ParallelManager` is what the solver talks to. ``distribute()`` sets a
run up (it also spreads particles that exist only on rank 0, as after reading
a restart file there), ``follow()`` follows moving particles, ``rebalance()``
decomposes anew (by count or by given per-particle weights), ``update()``
follows and rebalances by count when its :class:`LoadBalancer` says so, and
``refresh()`` re-sends properties to the existing halo copies. When to
rebalance by cost is the balancer's decision alone
(:mod:`psph.parallel.load_balance`). It works the same on one rank, where it
still makes the periodic ghosts.
"""

from __future__ import annotations

import math
import time
import weakref
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from psph.base._motion import skin_scan
from psph.base.particle_array import Ghost, ParticleArray, Remote

from .communicator import Communicator, get_communicator, install_parallel_reducer
from .decomposition import Decomposition, recursive_coordinate_bisection
from .halo import HaloExchange
from .load_balance import LoadBalancer
from .migration import AXES, drop_non_local, migrate, positions
from .packing import (
    array_from_schema,
    schema,
    signature,
)
from .periodic import periodicity, wrap_coordinate

#: on up to this many ranks the halo skin's test travels with the halo refresh
#: (a header to every rank: one exchange a step instead of an allreduce and an
#: exchange); on more, it is an allreduce (see ParallelManager._keep_halos)
FLAGS_WITH_REFRESH_MAX_RANKS = 8


def manager_of(pa: ParticleArray) -> "ParallelManager | None":
    """The :class:`ParallelManager` that keeps ``pa`` (its rank's part of a
    run), or None for an array that is no part of a parallel run."""
    ref = pa.__dict__.get("_parallel_manager")
    pm = ref() if ref is not None else None
    if pm is None or not any(p is pa for p in pm.particles):
        return None
    return pm


def _has_repeats(values: np.ndarray) -> bool:
    """True if some value occurs twice (a sort: faster than np.unique here)."""
    if values.size < 2:
        return False
    v = np.sort(values)
    return bool(np.any(v[1:] == v[:-1]))


class ParallelManager:
    """Keeps every rank's particles, halos and load in order.

    Parameters
    ----------
    particles
        The particle arrays of this rank (a list, or a dict name -> array).
        Every rank passes its own part; ranks may pass empty arrays or, in a
        list, none at all (they are then created, empty, and appended to the
        list).
    dim
        1, 2 or 3: the coordinates ``x``, ``y``, ``z`` used.
    radius_scale
        Kernel support in units of h: the interaction radius is
        ``radius_scale * max(h)`` over all particles.
    comm
        The communicator (:func:`get_communicator` when None).
    domain
        Object with ``xmin..zmax`` and ``periodic_in_x/y/z`` (a
        ``DomainManager`` or :class:`~psph.parallel.periodic.PeriodicBox`);
        None for no periodicity.
    lb_threshold
        Rebalance when the load imbalance exceeds this.
    halo_props
        Optional mapping array name -> properties the halo copies receive
        (others get their defaults); None sends all properties.

    Notes
    -----
    Creating a manager installs the allreduce behind
    :func:`psph.base.reduce_array.parallel_reduce_array` (when there is more
    than one rank).
    """

    def __init__(self, particles: Sequence[ParticleArray] | Mapping[str, ParticleArray],
                 dim: int, radius_scale: float = 2.0, comm: Communicator | None = None,
                 domain: Any = None, lb_threshold: float = 0.1,
                 halo_props: Mapping[str, Sequence[str]] | None = None,
                 skin: float = 0.0) -> None:
        self.comm = get_communicator() if comm is None else comm
        if isinstance(particles, Mapping):
            particles = list(particles.values())
        if not isinstance(particles, list):
            particles = list(particles)
        self.particles: list[ParticleArray] = particles
        self.dim = int(dim)
        self.periodicity = periodicity(domain, self.dim)
        self._periodic_axes = np.flatnonzero(self.periodicity.periodic)
        #: (periodic flag per axis, the box's bounds) for the skin's test
        self._periodic_box = (tuple(bool(p) for p in self.periodicity.periodic),
                              [float(v) for v in self.periodicity.lo],
                              [float(v) for v in self.periodicity.hi])
        if not radius_scale > 0:
            raise ValueError(f"ParallelManager: radius_scale must be positive, "
                             f"got {radius_scale!r}")
        self.radius_scale = float(radius_scale)
        self.domain = domain
        self.halo = HaloExchange(self.comm, self.dim, domain, halo_props)
        self._items_cache: tuple[tuple, list[tuple[ParticleArray, tuple[str, ...]]]] | None = None
        #: array -> the properties a step can leave stale on its copies, and
        #: array -> the properties a step can change (see
        #: :meth:`set_step_writes`); None: any property may change
        self._stale: dict[str, frozenset[str]] | None = None
        self._changing: dict[str, frozenset[str]] | None = None
        #: the next refresh of the domain update carries every property
        self._refresh_everything = True
        self._unknown_writes = False
        self._update_cache: tuple[list, list[tuple[ParticleArray, tuple[str, ...]]]] | None = None
        #: the skin flags of the arrays a step cannot move, taken once after
        #: each build
        self._still_flags: np.ndarray | None = None
        self.balancer = LoadBalancer(self.comm, lb_threshold)
        self.decomposition: Decomposition | None = None
        self.names: list[str] = []
        self.interaction_radius = 0.0
        self.n_updates = 0
        # Cost of one particle of each array (relative); 1 for arrays not named.
        self.array_weights: dict[str, float] = {}
        # Halo skin (a fraction of the interaction radius): halos are built
        # that much wider, and kept (only refreshed) while no particle has
        # moved more than half the skin since they were built.
        if not skin >= 0:
            raise ValueError(f"ParallelManager: skin must be >= 0, got {skin!r}")
        self.skin = float(skin)
        self.n_rebuilds = 0
        self._built: dict[str, Any] | None = None
        self.last_migration: dict[str, tuple[int, int]] = {}
        self.timers = {"decompose": 0.0, "migrate": 0.0, "halo": 0.0, "refresh": 0.0}
        install_parallel_reducer(self.comm)

    # -- the arrays -----------------------------------------------------------
    @property
    def arrays(self) -> dict[str, ParticleArray]:
        """Name -> array, in the order every rank uses."""
        by_name = {pa.name: pa for pa in self.particles}
        return {n: by_name[n] for n in self.names} if self.names else by_name

    def _ordered(self) -> list[ParticleArray]:
        arrays = self.arrays
        return [arrays[n] for n in self.names]

    def _sync_arrays(self) -> None:
        """Agree on the arrays and their properties; create missing ones."""
        comm = self.comm
        mine = [pa.name for pa in self.particles]
        dups = sorted({n for n in mine if mine.count(n) > 1})
        if dups:
            raise ValueError(f"ParallelManager: two particle arrays are named {dups[0]!r}")
        sigs = comm.allgather({pa.name: signature(pa) for pa in self.particles})
        names: list[str] = []
        for rank_sigs in sigs:
            names.extend(n for n in rank_sigs if n not in names)
        for name in names:
            seen = [(r, s[name]) for r, s in enumerate(sigs) if name in s]
            r0, ref = seen[0]
            for r, sig in seen[1:]:
                if sig != ref:
                    a, b = dict((p, (t, st)) for p, t, st in ref), \
                        dict((p, (t, st)) for p, t, st in sig)
                    diff = sorted(set(a.items()) ^ set(b.items()))
                    prop = diff[0][0] if diff else "?"
                    raise ValueError(
                        f"ParallelManager: ParticleArray {name!r} differs between rank "
                        f"{r0} and rank {r} in property {prop!r} (ranks must create the "
                        "same properties, with the same types and strides)")
        missing_anywhere = [n for n in names if any(n not in s for s in sigs)]
        if missing_anywhere:
            have = {pa.name: pa for pa in self.particles}
            offers = comm.allgather({n: schema(have[n]) for n in missing_anywhere
                                     if n in have})
            for n in missing_anywhere:
                if n not in have:
                    desc = next(o[n] for o in offers if n in o)
                    self.particles.append(array_from_schema(desc))
        self.names = names
        for pa in self.particles:
            # (so that a reader of the arrays, an Interpolator, finds the run)
            pa._parallel_manager = weakref.ref(self)

    def _make_gids_unique(self) -> None:
        """Offset the gids of each rank if ranks created overlapping ones."""
        comm = self.comm
        for pa in self._ordered():
            n = pa.num_real_particles
            gid = pa.properties["gid"][:n]
            local_dup = _has_repeats(gid)
            bad = [r for r, d in enumerate(comm.allgather(local_dup)) if d]
            if bad:
                raise ValueError(f"ParallelManager: ParticleArray {pa.name!r} has repeated "
                                 f"global ids (gid) on rank {bad[0]}")
            if comm.size == 1:
                continue
            span = (int(gid.min()), int(gid.max())) if n else None
            ranges = sorted(s for s in comm.allgather(span) if s is not None)
            overlap = any(b[0] <= a[1] for a, b in zip(ranges, ranges[1:]))
            if not overlap:
                continue
            # Ranges overlap: exact test, each gid sent to rank gid % size.
            dest = np.mod(gid, comm.size)
            order = np.argsort(dest, kind="stable")
            counts = np.bincount(dest, minlength=comm.size)
            recv, _ = comm.alltoallv_flat(np.ascontiguousarray(gid[order]), counts)
            clash = comm.allreduce(int(_has_repeats(recv)), "max")
            if clash:
                offset = comm.exscan_sum(span[1] - span[0] + 1 if span else 0)
                if span is not None:
                    gid -= span[0] - offset

    def _wrap(self) -> None:
        per = self.periodicity
        for pa in self._ordered():
            n = pa.num_real_particles
            for d in np.flatnonzero(per.periodic):
                ax = AXES[d]
                if ax not in pa.properties:
                    raise KeyError(f"ParticleArray {pa.name!r} has no property {ax!r}")
                wrap_coordinate(pa.properties[ax][:n], per.lo[d], per.hi[d])

    def set_halo_props(self, halo_props: Mapping[str, Sequence[str]] | None) -> None:
        """Send only these properties to the halo copies (array name -> names;
        coordinates, ``h`` and the bookkeeping properties always go). Takes
        effect at the next halo build."""
        self.halo.halo_props = dict(halo_props or {})
        self._items_cache = None
        self._built = None  # the next update rebuilds with the new set

    def set_step_writes(self, stale: Mapping[str, Iterable[str]] | None,
                        changing: Mapping[str, Iterable[str]] | None) -> None:
        """Say what a step can change, so that the domain update does less.

        ``stale``: per array, the properties whose copies a step can leave
        different from their originals by the time of a domain update
        (:attr:`psph.codegen.plan.ModulePlan.stale_at_update`); the update's
        refresh then carries only those of the halo properties (the others
        are equal on the copies already). ``changing``: per array, the
        properties a step can write on its particles
        (:attr:`~psph.codegen.plan.ModulePlan.written`); the skin test then
        skips the arrays whose coordinates and ``h`` no step changes (their
        flags, taken once after each build, stay true). None (either): any
        property may change, every property is refreshed and every array
        tested, as without this call.

        Every rank must pass the same. The next update's refresh carries
        every property (what changed before this call is sent once). After
        :meth:`writes_unknown`, both are None whatever is passed.
        """
        if self._unknown_writes:
            stale = changing = None
        self._stale = None if stale is None else \
            {k: frozenset(v) for k, v in stale.items()}
        self._changing = None if changing is None else \
            {k: frozenset(v) for k, v in changing.items()}
        self._items_cache = None
        self._still_flags = None
        self._refresh_everything = True

    def writes_unknown(self) -> None:
        """Something the plan does not see may write any property from now
        on (a tool's passes over the run's arrays): every domain update
        refreshes every halo property and tests every array, for good."""
        self._unknown_writes = True
        self.set_step_writes(None, None)

    def _moves(self, pa: ParticleArray) -> bool:
        """Whether a step can change the coordinates or ``h`` of ``pa``."""
        if self._changing is None:
            return True
        writes = self._changing.get(pa.name, frozenset())
        return not writes.isdisjoint(AXES[:self.dim] + ("h",))

    def set_array_weights(self, weights: Mapping[str, float]) -> None:
        """Weigh the particles of each array by its cost per particle.

        ``weights`` maps array name -> relative cost of one of its particles
        (e.g. measured seconds per particle per step); arrays not named weigh
        1. The load of a rank and the bisection then count weighted particles,
        so that a rank with many cheap wall particles gets more of them.
        """
        bad = [k for k, v in weights.items() if not (v > 0 and np.isfinite(v))]
        if bad:
            raise ValueError(f"ParallelManager.set_array_weights: weights must be positive "
                             f"and finite, got {bad[0]!r}: {weights[bad[0]]!r}")
        self.array_weights = {k: float(v) for k, v in weights.items()}

    def _weights_of(self, pa: ParticleArray, weights: Mapping[str, np.ndarray]) -> np.ndarray:
        """The per-particle weights given for the real particles of ``pa``
        (the array's weight when none are given), checked."""
        n = pa.num_real_particles
        # (per-phase weights, (n, K), in every array named: see
        # psph.parallel.decomposition)
        phases = max((np.shape(v)[1] for v in weights.values() if np.ndim(v) == 2),
                     default=0)
        w = weights.get(pa.name)
        if w is None:
            weight = self.array_weights.get(pa.name, 1.0)
            return np.full((n, phases), weight / phases) if phases else np.full(n, weight)
        w = np.asarray(w, dtype=float)
        if w.shape != ((n, phases) if phases else (n,)):
            raise ValueError(f"ParallelManager.update: the weights of ParticleArray "
                             f"{pa.name!r} have shape {w.shape}, expected "
                             f"{(n, phases) if phases else (n,)} (one per real particle"
                             f"{', one column per phase' if phases else ''})")
        if not np.all(np.isfinite(w)) or (n and w.min() < 0):
            raise ValueError(f"ParallelManager.update: the weights of ParticleArray "
                             f"{pa.name!r} must be finite and non-negative")
        return w

    def _local_load(self) -> float:
        return sum(self.array_weights.get(pa.name, 1.0) * pa.num_real_particles
                   for pa in self._ordered())

    def _decompose(self, cost: float | None = None,
                   particle_weights: Mapping[str, np.ndarray] | None = None) -> None:
        t0 = time.perf_counter()
        arrays = self._ordered()
        pos = np.concatenate([positions(pa, self.dim) for pa in arrays]) if arrays \
            else np.empty((0, self.dim))
        weights = None
        if particle_weights is not None:
            weights = np.concatenate([self._weights_of(pa, particle_weights)
                                      for pa in arrays]) if arrays else np.empty(0)
        elif self.array_weights and len(pos):
            weights = np.concatenate([np.full(pa.num_real_particles,
                                              self.array_weights.get(pa.name, 1.0))
                                      for pa in arrays])
        if particle_weights is None and cost is not None and len(pos):
            # Scale this rank's particles so that they add up to its measured
            # cost (keeping the relative weights of the arrays).
            if weights is None:
                weights = np.ones(len(pos))
            total = float(weights.sum())
            weights *= float(cost) / total if total > 0 else 0.0
        self.decomposition = recursive_coordinate_bisection(self.comm, pos, self.dim,
                                                            weights=weights,
                                                            domain=self.domain)
        self.timers["decompose"] += time.perf_counter() - t0

    def _migrate(self) -> None:
        t0 = time.perf_counter()
        assert self.decomposition is not None
        self.last_migration = migrate(self.comm, self._ordered(), self.decomposition)
        self.timers["migrate"] += time.perf_counter() - t0

    def _check_periods(self) -> None:
        """A period shorter than twice the interaction radius is refused, as
        the serial DomainManager refuses it: a pair could then interact
        through two images, and the ranks ran on (the same on every rank:
        the radius is reduced over them)."""
        r = self.interaction_radius
        for d in self._periodic_axes:
            length = float(self.periodicity.length[d])
            if length < 2.0 * r:
                raise ValueError(
                    f"ParallelManager: the periodic length in {AXES[d]} ({length}) is "
                    f"shorter than twice the interaction radius (2 * {r:.6g} = "
                    f"{2.0 * r:.6g}); enlarge the box or reduce h")

    def _exchange_halos(self) -> None:
        t0 = time.perf_counter()
        arrays = self._ordered()
        hmax = -np.inf
        has_h = False
        for pa in arrays:
            if "h" in pa.properties:
                has_h = True
                n = pa.num_real_particles
                if n:
                    hmax = max(hmax, float(pa.properties["h"][:n].max()))
        if not has_h and arrays:
            raise KeyError("ParallelManager: no particle array has the property 'h', "
                           "needed for the interaction radius")
        hmax = self.comm.allreduce(hmax, "max")
        self.interaction_radius = self.radius_scale * hmax if np.isfinite(hmax) else 0.0
        self._check_periods()
        built_radius = self.interaction_radius * (1.0 + self.skin)
        assert self.decomposition is not None
        self.halo.exchange(arrays, self.decomposition, built_radius)
        self.n_rebuilds += 1
        self._still_flags = None
        self._refresh_everything = False  # (every copy is new)
        if self.skin > 0:
            self._built = {
                "radius": built_radius,
                "pos": {pa.name: [pa.properties[ax][:pa.num_real_particles].copy()
                                  for ax in AXES[:self.dim]] for pa in arrays},
            }
        self.timers["halo"] += time.perf_counter() - t0

    def _skin_flags(self) -> tuple[np.ndarray, bool]:
        """This rank's part of the halo skin's test: ``[bad, largest move since
        the build, largest h]`` (bad is 1 when this rank needs new halos
        whatever the others say) and whether its patterns still fit its
        particles (counts and order unchanged), so that it can pack a refresh.
        One compiled pass over each array's coordinates and h
        (:func:`psph.base._motion.skin_scan`)."""
        built = self._built
        assert built is not None
        fits = True
        axes = AXES[:self.dim]
        moving: tuple[list, list, list, list] = ([], [], [], [])
        still: tuple[list, list, list, list] = ([], [], [], [])
        for pa in self._ordered():
            r = built["pos"].get(pa.name)
            n = pa.num_real_particles
            if r is None or r[0].shape[0] != n or \
                    not self.halo.pattern_is_current(pa):  # counts and order unchanged
                fits = False
                continue
            if not self._moves(pa) and self._still_flags is not None:
                continue  # (its flags are taken)
            cur, ref, hs, ns = moving if self._moves(pa) else still
            props = pa.properties
            cur.append([props[ax] for ax in axes])
            ref.append(r)
            h = props.get("h")
            if h is not None and h.dtype != np.float64:
                h = np.ascontiguousarray(h[:n], dtype=np.float64)
            hs.append(h)
            ns.append(n)
        flags = np.empty(3)
        cur, ref, hs, ns = moving
        skin_scan(cur, ref, hs, np.array(ns, dtype=np.int64), self._periodic_box, flags)
        if self._changing is not None:
            if self._still_flags is None:
                # The arrays no step moves, once after each build: their
                # flags (no move, the same h) hold until the next build.
                cur, ref, hs, ns = still
                self._still_flags = np.empty(3)
                skin_scan(cur, ref, hs, np.array(ns, dtype=np.int64), self._periodic_box,
                          self._still_flags)
            np.maximum(flags, self._still_flags, out=flags)
        if not fits:
            flags[0] = 1.0
        return flags, fits

    def _skin_holds(self, flags: Sequence[float] | np.ndarray) -> bool:
        """Whether the halos built last still hold every neighbour, from the
        largest flags of all ranks (see :meth:`_skin_flags`): no particle has
        moved more than half the skin since the build and the interaction
        radius has not grown past what the skin allows."""
        assert self._built is not None
        bad, moved, hmax = (float(v) for v in flags)
        if bad > 0 or not math.isfinite(moved):
            return False
        radius = self.radius_scale * hmax if math.isfinite(hmax) else 0.0
        return bool(radius + 2.0 * moved <= self._built["radius"])

    def _halo_reusable(self) -> bool:
        """True when the halos built last still hold every neighbour
        (collective: one allreduce; see :meth:`_skin_holds`)."""
        if self._built is None or self.skin <= 0:
            return False
        flags, _ = self._skin_flags()
        return self._skin_holds(np.asarray(self.comm.allreduce(flags, "max"), dtype=float))

    def _keep_halos(self) -> bool:
        """Refresh the halos if they still hold every neighbour, else return
        False (the caller builds them anew). Collective.

        On up to :data:`FLAGS_WITH_REFRESH_MAX_RANKS` ranks the skin test's
        flags travel with the refresh itself, so that the test and the
        refresh are one exchange: every rank sends its flags and the copies'
        values, every rank finds the same verdict in the flags, and the
        values are written only if the halos are kept. On more ranks a
        header to every rank would cost more than an allreduce: the test is
        an allreduce, then the refresh.
        """
        if self._built is None or self.skin <= 0:
            return False
        if self.comm.size == 1 or self.comm.size > FLAGS_WITH_REFRESH_MAX_RANKS:
            if not self._halo_reusable():
                return False
            self._refresh_halos()
            return True
        flags, fits = self._skin_flags()
        t0 = time.perf_counter()
        largest, plan = self.halo.refresh_with_flags(self._update_items(), flags, send=fits)
        keep = self._skin_holds(largest)
        if keep:
            plan.unpack()
            self._refresh_everything = False
        self.timers["refresh"] += time.perf_counter() - t0
        return keep

    def _refresh_items(self) -> list[tuple[ParticleArray, tuple[str, ...]]]:
        """``(array, the properties its copies receive)`` of every array,
        worked out again only when an array's version or the halo
        properties changed."""
        arrays = self._ordered()
        key = (id(self.halo.halo_props),) + tuple((id(pa), pa.version) for pa in arrays)
        cached = self._items_cache
        if cached is None or cached[0] != key:
            cached = self._items_cache = (key, [(pa, tuple(self.halo.props_for(pa)))
                                                for pa in arrays])
        return cached[1]

    def _update_items(self) -> list[tuple[ParticleArray, tuple[str, ...]]]:
        """The items of a domain update's refresh: :meth:`_refresh_items`,
        each array's properties cut to those a step can leave stale on its
        copies (see :meth:`set_step_writes`), arrays left with none left out."""
        items = self._refresh_items()
        stale = self._stale
        if stale is None or self._refresh_everything:
            return items
        cached = self._update_cache
        if cached is None or cached[0] is not items:
            cut = []
            for pa, props in items:
                keep = tuple(p for p in props if p in stale.get(pa.name, frozenset()))
                if keep:
                    cut.append((pa, keep))
            cached = self._update_cache = (items, cut)
        return cached[1]

    def _refresh_halos(self) -> None:
        """Send the halo properties' current values along the kept patterns
        (those a step can leave stale: :meth:`_update_items`)."""
        t0 = time.perf_counter()
        items = self._update_items()
        if items:
            self.halo.refresh_many(items)
        self._refresh_everything = False
        self.timers["refresh"] += time.perf_counter() - t0

    # -- the public steps -----------------------------------------------------
    def distribute(self) -> None:
        """Set the run up: agree on arrays and gids, decompose, migrate, halos.

        Collective. Particles may start anywhere, e.g. all on rank 0. Ranks
        that created their parts with overlapping gids (each ``0..n-1``) get
        their gids offset (by the sum of the lower ranks' gid spans).
        """
        self._sync_arrays()
        for pa in self._ordered():
            drop_non_local(pa)
        self._make_gids_unique()
        self._wrap()
        self._decompose()
        self._migrate()
        self.balancer.check(self._local_load())
        self._exchange_halos()

    def follow(self) -> None:
        """Follow moved particles without rebalancing. Collective.

        While the halos built last still hold every neighbour (see the skin)
        only their properties are re-sent; otherwise the copies are dropped,
        periodic coordinates wrapped, particles migrated to their owners and
        the halos built anew.
        """
        if self.decomposition is None:
            self.distribute()
            return
        self.n_updates += 1
        if self._keep_halos():
            return
        self._move_to_owners()
        self._exchange_halos()

    def update(self) -> None:
        """Follow moved particles; rebalance by particle count when due.

        Collective; call it whenever positions changed (the integrator's
        domain update). When the balancer balances by cost
        (:attr:`LoadBalancer.by_cost`), counts are no measure of load and
        this is :meth:`follow`; otherwise the (array-weighted) particle
        count is checked against the balancer's threshold.
        """
        if self.decomposition is None or self.balancer.by_cost:
            self.follow()
            return
        if self._keep_halos():
            self.n_updates += 1
            return
        self.n_updates += 1
        self._move_to_owners()
        if self.balancer.check(self._local_load()):
            self._rebalance_now(None, None)
        self._exchange_halos()

    def rebalance(self, weights: Mapping[str, np.ndarray] | None = None,
                  cost: float | None = None) -> None:
        """Decompose anew and migrate now, then build the halos. Collective.

        Parameters
        ----------
        weights
            Optional per-particle costs, name -> one value per real particle
            of the array as it is now, or ``(n, K)``: its costs in each of
            ``K`` phases of a step (an array not named weighs its array
            weight, spread evenly over the phases); the bisection then
            balances their sums (per phase: see
            :mod:`psph.parallel.decomposition`).
        cost
            Optional measured load of this rank (e.g. seconds of computing),
            spread over its particles by their array weights; ignored when
            ``weights`` are given.
        """
        if self.decomposition is None:
            self.distribute()
        self.n_updates += 1
        per_array = None
        if weights is not None:
            # Weights belong to the particles as they are now: bisect before
            # migration moves them (one migration then serves both).
            per_array = {pa.name: self._weights_of(pa, weights) for pa in self._ordered()}
            for pa in self._ordered():
                drop_non_local(pa)
            self._wrap()
        else:
            self._move_to_owners()
        self._rebalance_now(per_array, cost)
        self._exchange_halos()

    def _rebalance_now(self, per_array: Mapping[str, np.ndarray] | None,
                       cost: float | None) -> None:
        before = self.balancer.last_imbalance
        self._decompose(cost=cost, particle_weights=per_array)
        self._migrate()
        assert self.decomposition is not None
        self.balancer.rebalanced(before, self.decomposition.imbalance,
                                 self.decomposition.total_imbalance)

    def use_cost_model(self, cost_model: Callable[[], Mapping[str, np.ndarray]]) -> None:
        """Balance by cost from now on: ``cost_model()`` gives this rank's
        per-particle costs as the particles are now (see
        :meth:`LoadBalancer.use_cost_model`)."""
        self.balancer.use_cost_model(cost_model, lambda weights: self.rebalance(weights))

    def _move_to_owners(self) -> None:
        """Drop the copies, wrap periodic coordinates, migrate."""
        for pa in self._ordered():
            drop_non_local(pa)
        self._wrap()
        self._migrate()

    def refresh(self, array_name: str, props: Sequence[str]) -> None:
        """Re-send ``props`` of array ``array_name`` to its halo copies. Collective."""
        arrays = self.arrays
        if array_name not in arrays:
            raise KeyError(f"ParallelManager: no particle array named {array_name!r} "
                           f"(have {sorted(arrays)})")
        t0 = time.perf_counter()
        self.halo.refresh(arrays[array_name], props)
        self.timers["refresh"] += time.perf_counter() - t0

    def _named_refresh_items(
            self, props: Mapping[str, Sequence[str]]
    ) -> list[tuple[ParticleArray, Sequence[str]]]:
        """``[(array, props)]`` of a refresh of several arrays, in the
        arrays' order, those with no property left out; a name that is no
        array is a KeyError naming it."""
        arrays = self.arrays
        unknown = [n for n in props if n not in arrays]
        if unknown:
            raise KeyError(f"ParallelManager: no particle array named {unknown[0]!r} "
                           f"(have {sorted(arrays)})")
        order = self.names or sorted(props)
        return [(arrays[n], props[n]) for n in order if n in props and props[n]]

    def refresh_all(self, props: Mapping[str, Sequence[str]]) -> None:
        """:meth:`refresh` for several arrays, ``{array_name: props}``, in one
        exchange. Collective."""
        items = self._named_refresh_items(props)
        if not items:
            return
        t0 = time.perf_counter()
        self.halo.refresh_many(items)
        self.timers["refresh"] += time.perf_counter() - t0

    def post_refresh_all(self, props: Mapping[str, Sequence[str]]) -> Any:
        """:meth:`refresh_all` posted, completed by the returned object's
        ``wait()`` (:class:`psph.parallel.halo.PostedRefresh`; None when there
        is nothing to refresh): the exchange travels while this rank runs
        passes that neither read nor write what it carries (the plan's
        :attr:`~psph.codegen.plan.ModulePlan.overlaps`). Collective."""
        items = self._named_refresh_items(props)
        if not items:
            return None
        t0 = time.perf_counter()
        posted = self.halo.post_refresh_many(items)
        self.timers["refresh"] += time.perf_counter() - t0
        return _TimedRefresh(posted, self.timers)

    def refresh_written(self, written: Mapping[str, Sequence[str]]) -> None:
        """Send to the halo copies the properties that code the plan does not
        see has just written on this rank's own particles (array name ->
        names; those the copies do not receive are left out), in one
        exchange, so that the copies equal their originals at once and the
        run keeps its cut domain updates. Collective: every rank passes the
        same."""
        arrays = self.arrays
        todo = {}
        for name, props in written.items():
            carried = set(self.halo.props_for(arrays[name]))
            keep = [p for p in props if p in carried]
            if keep:
                todo[name] = keep
        self.refresh_all(todo)

    def every_and_some_rank(self, converged: bool) -> tuple[bool, bool]:
        """``(true on every rank, true on some rank)`` for this rank's
        ``converged`` (an iterated group's test, a group's condition): one
        allreduce. Collective."""
        both = self.comm.allreduce(np.array([int(converged), -int(converged)], np.int64),
                                   "min")
        return bool(both[0]), not bool(both[1] == 0)

    scatter_from_root = distribute

    # -- information ----------------------------------------------------------
    @property
    def local_box(self) -> tuple[np.ndarray, np.ndarray]:
        """This rank's box ``(lo, hi)`` (each of length ``dim``)."""
        if self.decomposition is None:
            raise RuntimeError("ParallelManager: call distribute() first")
        return self.decomposition.box(self.comm.rank)

    @property
    def stats(self) -> dict[str, Any]:
        """Counts, imbalance and timings of this rank.

        Keys: ``imbalance`` (last measured), ``n_local``, ``n_remote``,
        ``n_ghost`` and ``n_halo_sent`` (dicts per array), ``n_migrated``
        (array -> (sent, received) in the last update), ``comm_time`` (seconds
        in communicator calls), ``bytes_sent``, ``n_rebalances``,
        ``n_updates``, ``interaction_radius`` and ``timers`` (seconds in
        decompose, migrate, halo and refresh, communication
        included).
        """
        n_local, n_remote, n_ghost, sent = {}, {}, {}, {}
        for name, pa in self.arrays.items():
            tag = pa.properties["tag"]
            n_local[name] = pa.num_real_particles
            n_remote[name] = int(np.count_nonzero(tag == Remote))
            n_ghost[name] = int(np.count_nonzero(tag == Ghost))
            pat = self.halo.patterns.get(name)
            sent[name] = pat.n_sent if pat is not None else 0
        return {
            "imbalance": self.balancer.last_imbalance,
            "n_local": n_local,
            "n_remote": n_remote,
            "n_ghost": n_ghost,
            "n_halo_sent": sent,
            "n_migrated": dict(self.last_migration),
            "comm_time": self.comm.comm_time,
            "bytes_sent": self.comm.bytes_sent,
            "n_rebalances": self.balancer.n_rebalances,
            "n_updates": self.n_updates,
            "n_rebuilds": self.n_rebuilds,
            "interaction_radius": self.interaction_radius,
            "timers": dict(self.timers),
        }



class _TimedRefresh:
    """A posted refresh whose wait counts in the manager's refresh timer."""

    def __init__(self, posted: Any, timers: dict[str, float]) -> None:
        self.posted, self.timers = posted, timers

    def test(self) -> bool:
        return bool(self.posted.test())

    def wait(self, unpack: bool = True) -> None:
        t0 = time.perf_counter()
        self.posted.wait(unpack)
        self.timers["refresh"] += time.perf_counter() - t0
