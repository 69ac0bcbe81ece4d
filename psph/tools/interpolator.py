r"""Interpolate particle properties onto points or a uniform grid (PySPH's
``pysph.tools.interpolator``).

>>> interp = Interpolator([fluid], num_points=10000)   # a grid over the particles
>>> p = interp.interpolate('p')                        # shaped like interp.x

Methods (``method=``), with :math:`V_j = m_j/\rho_j` and :math:`f_j` the
property of source particle :math:`j`:

``'shepard'`` (the default)
    :math:`f(\mathbf{x}) = \sum_j f_j W_{ij} / \sum_j W_{ij}`;
``'sph'``
    :math:`f(\mathbf{x}) = \sum_j V_j f_j W_{ij}`;
``'splash'``
    as ``'sph'`` with the source's own smoothing length, :math:`W(r, h_j)`;
``'splash_norm'``
    ``'splash'`` divided by :math:`\sum_j V_j W(r, h_j)`;
``'order1'``
    the first-order consistent estimate of :math:`f` and its gradient: the
    moments :math:`\sum_j V_j [W, -\mathbf{x}_{ij} W; \nabla W,
    -\mathbf{x}_{ij} \otimes \nabla W]` form a 4x4 system solved per point
    (``interpolate(prop, comp)``: ``comp`` 0 is the value, 1-3 the
    gradient's components). The source densities are recomputed by
    summation first, as PySPH does.

The interpolation points are a particle array ``interpolate`` with the
largest ``h`` of the source arrays; the default kernel is PySPH's
``Gaussian``.

Under MPI
---------
Arrays that are a rank's part of a parallel run (the run's arrays on each
rank: its own particles and the halo copies its kernel needs) are
interpolated over the whole run, as a serial run's would be. Each rank
passes its part, and **every rank of the run makes the interpolator and
calls** :meth:`~Interpolator.interpolate` **together, with the same
property and method** (a tool's ``post_step`` does; so does code after
``app.run()`` that every rank runs); every rank gets the values at its
points. The sums of ``'shepard'``, ``'sph'``, ``'splash'`` and
``'splash_norm'`` are additive over the source particles: each rank sums
its own particles' (and their periodic images') terms at every point, and
one allreduce adds them up before the division. So are ``'order1'``'s
moments and right-hand sides, added up before each point's system is
solved; its source densities are summed first over each rank's own
particles and a halo of the other ranks' one support of the interpolation's
kernel deep, made for the call. Only user ``equations`` (which may do
anything) are evaluated over the whole run's particles, gathered on every
rank (memory for every particle on each rank). The values equal a
serial interpolation over the same particles to round-off (the sums run in
another order). Ranks may pass different points (each rank its own): the
points are gathered (not the particles), interpolated at together, and
each rank gets its own points' values. Ranks that pass different
properties or methods all get a ValueError naming the difference; a rank
that does not call at all (``if rank == 0: interp.interpolate(...)``, as
PySPH's scripts do) is found by the collective watchdog
(:mod:`psph.parallel.watchdog`, its labelled collectives): about a second
after a rank starts waiting in the call while another waits in a collective
elsewhere, or at once when another rank exits, the job ends with a message
that names the call and what to do.
``collective=False`` keeps to this rank's arrays as they are (with a
:class:`RankPartInterpolationWarning`).
"""

from __future__ import annotations

import contextlib
import warnings
import zlib
from typing import Any, Sequence

import numpy as np

from ..base.domain_manager import DomainManager, ghost_maker
from ..base.kernels import Gaussian
from ..base.particle_array import ParticleArray, Remote
from ..base.utils import get_particle_array
from ..sph.basic_equations import SummationDensity
from ..sph.equation import Equation, Group
from .sph_evaluator import SPHEvaluator

#: what the watchdog says when a rank skips a collective Interpolator call
_SKIPPED_CALL_ADVICE = (
    "{call} over a parallel run's arrays is collective: every rank of the run must "
    "make the call together (under `if rank == 0:`, as in PySPH's scripts, the other "
    "ranks go on without it and wait elsewhere). Make the call on every rank and use "
    "its values on the rank that needs them, or pass collective=False for this rank's "
    "particles only (docs/porting.md, \"The Interpolator under MPI\").")

__all__ = ["Interpolator", "RankPartInterpolationWarning", "InterpolateFunction", "InterpolateSPH",
           "SPLASHInterpolateProperty", "SPLASHInterpolatePropertyNormalized",
           "SPHFirstOrderApproximationPreStep", "SPHFirstOrderApproximation",
           "get_bounding_box", "get_nx_ny_nz"]


class RankPartInterpolationWarning(UserWarning):
    """An :class:`Interpolator` with ``collective=False`` over one rank's
    part of a parallel run's arrays: its values near other ranks' particles
    are not a serial run's."""


class _ShepardSums(Equation):
    r"""The two sums of :class:`InterpolateFunction` without its division:
    :math:`\sum_j f_j W_{ij}` and :math:`\sum_j W_{ij}` (added over the
    ranks of a parallel run before the division)."""

    def initialize(self, d_idx, d_prop, d_number_density):
        d_prop[d_idx] = 0.0
        d_number_density[d_idx] = 0.0

    def loop(self, d_idx, s_idx, s_temp_prop, d_prop, d_number_density, WIJ):
        d_number_density[d_idx] += WIJ
        d_prop[d_idx] += WIJ * s_temp_prop[s_idx]


class InterpolateFunction(_ShepardSums):
    r"""Shepard interpolation:
    :math:`f_i = \sum_j f_j W_{ij} / \sum_j W_{ij}` (0 where no source is near)."""

    def post_loop(self, d_idx, d_prop, d_number_density):
        if d_number_density[d_idx] > 1e-12:
            d_prop[d_idx] /= d_number_density[d_idx]


class _SplashNormSums(Equation):
    r"""The two sums of :class:`SPLASHInterpolatePropertyNormalized` without
    its division: :math:`\sum_j V_j f_j W(r_{ij}, h_j)` and
    :math:`\sum_j V_j W(r_{ij}, h_j)`."""

    def initialize(self, d_idx, d_unity, d_prop):
        d_unity[d_idx] = 0.0
        d_prop[d_idx] = 0.0

    def loop(self, d_idx, s_idx, s_rho, s_m, s_temp_prop, WJ, d_unity, d_prop):
        vw = s_m[s_idx] / s_rho[s_idx] * WJ
        d_unity[d_idx] += vw
        d_prop[d_idx] += vw * s_temp_prop[s_idx]


class InterpolateSPH(Equation):
    r"""SPH interpolation: :math:`f_i = \sum_j \frac{m_j}{\rho_j} f_j W_{ij}`."""

    def initialize(self, d_idx, d_prop):
        d_prop[d_idx] = 0.0

    def loop(self, d_idx, s_idx, s_rho, s_m, s_temp_prop, d_prop, WIJ):
        d_prop[d_idx] += s_m[s_idx] / s_rho[s_idx] * WIJ * s_temp_prop[s_idx]


class SPLASHInterpolateProperty(Equation):
    r"""SPLASH's interpolation with the source's smoothing length:
    :math:`f_i = \sum_j \frac{m_j}{\rho_j} f_j W(r_{ij}, h_j)`."""

    def initialize(self, d_idx, d_prop):
        d_prop[d_idx] = 0.0

    def loop(self, d_idx, s_idx, s_rho, s_m, s_temp_prop, d_prop, WJ):
        d_prop[d_idx] += s_m[s_idx] / s_rho[s_idx] * WJ * s_temp_prop[s_idx]


class SPLASHInterpolatePropertyNormalized(_SplashNormSums):
    r"""SPLASH's normalised interpolation:
    :math:`f_i = \sum_j V_j f_j W(r_{ij}, h_j) / \sum_j V_j W(r_{ij}, h_j)`."""

    def post_loop(self, d_idx, d_unity, d_prop):
        if d_unity[d_idx] > 1e-12:
            d_prop[d_idx] /= d_unity[d_idx]


class _WithDim(Equation):
    """An equation with PySPH's ``dim`` argument (kept for its signature)."""

    def __init__(self, dest: str, sources: Sequence[str], dim: int = 1) -> None:
        self.dim = dim
        super().__init__(dest, sources)


class SPHFirstOrderApproximationPreStep(_WithDim):
    r"""The moment matrix of the first-order estimate at each point (row
    major, stride 16):

    .. math::

        M_i = \sum_j V_j \begin{pmatrix} W_{ij} & -\mathbf{x}_{ij}^T W_{ij} \\
        \nabla W_{ij} & -\nabla W_{ij}\, \mathbf{x}_{ij}^T \end{pmatrix}.
    """

    def initialize(self, d_idx, d_moment):
        k = declare("int")  # noqa: F821
        for k in range(16):
            d_moment[16 * d_idx + k] = 0.0

    def loop(self, d_idx, s_idx, s_rho, s_m, WIJ, XIJ, DWIJ, d_moment):
        vj = s_m[s_idx] / s_rho[s_idx]
        i16 = declare("int")  # noqa: F821
        i16 = 16 * d_idx
        d_moment[i16 + 0] += WIJ * vj
        d_moment[i16 + 1] += -XIJ[0] * WIJ * vj
        d_moment[i16 + 2] += -XIJ[1] * WIJ * vj
        d_moment[i16 + 3] += -XIJ[2] * WIJ * vj
        d_moment[i16 + 4] += DWIJ[0] * vj
        d_moment[i16 + 5] += -XIJ[0] * DWIJ[0] * vj
        d_moment[i16 + 6] += -XIJ[1] * DWIJ[0] * vj
        d_moment[i16 + 7] += -XIJ[2] * DWIJ[0] * vj
        d_moment[i16 + 8] += DWIJ[1] * vj
        d_moment[i16 + 9] += -XIJ[0] * DWIJ[1] * vj
        d_moment[i16 + 10] += -XIJ[1] * DWIJ[1] * vj
        d_moment[i16 + 11] += -XIJ[2] * DWIJ[1] * vj
        d_moment[i16 + 12] += DWIJ[2] * vj
        d_moment[i16 + 13] += -XIJ[0] * DWIJ[2] * vj
        d_moment[i16 + 14] += -XIJ[1] * DWIJ[2] * vj
        d_moment[i16 + 15] += -XIJ[2] * DWIJ[2] * vj


class SPHFirstOrderApproximation(_WithDim):
    r"""The right-hand side of the first-order estimate (stride 4),
    :math:`b_i = \sum_j V_j f_j (W_{ij}, \nabla W_{ij})`; the 4x4 systems
    :math:`M_i (f, \nabla f)_i = b_i` are solved by :class:`Interpolator`
    after the loop."""

    def initialize(self, d_idx, d_p_sph):
        k = declare("int")  # noqa: F821
        for k in range(4):
            d_p_sph[4 * d_idx + k] = 0.0

    def loop(self, d_idx, s_idx, s_rho, s_m, WIJ, DWIJ, s_temp_prop, d_p_sph):
        vj = s_m[s_idx] / s_rho[s_idx] * s_temp_prop[s_idx]
        i4 = declare("int")  # noqa: F821
        i4 = 4 * d_idx
        d_p_sph[i4 + 0] += WIJ * vj
        d_p_sph[i4 + 1] += DWIJ[0] * vj
        d_p_sph[i4 + 2] += DWIJ[1] * vj
        d_p_sph[i4 + 3] += DWIJ[2] * vj


def _extent(particle_arrays: Sequence[ParticleArray]) -> tuple[np.ndarray, np.ndarray]:
    """The smallest and largest x, y, z of the (real) particles (inf and
    -inf where there are none)."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for pa in particle_arrays:
        for k, c in enumerate("xyz"):
            v = np.asarray(pa.get(c))
            if v.size:
                lo[k] = min(lo[k], v.min())
                hi[k] = max(hi[k], v.max())
    return lo, hi


def get_bounding_box(particle_arrays: Sequence[ParticleArray], tight: bool = False,
                     stretch: float = 0.05) -> np.ndarray:
    """``(xmin, xmax, ymin, ymax, zmin, zmax)`` of the particles, widened on
    each side by ``stretch`` times the extent unless ``tight``."""
    return _box(*_extent(particle_arrays), tight=tight, stretch=stretch)


def _box(lo: np.ndarray, hi: np.ndarray, tight: bool = False,
         stretch: float = 0.05) -> np.ndarray:
    if not np.all(np.isfinite(lo)):
        raise ValueError("get_bounding_box: the particle arrays have no particles")
    if not tight:
        ext = stretch * (hi - lo)
        lo, hi = lo - ext, hi + ext
    return np.column_stack([lo, hi]).ravel()


def get_nx_ny_nz(num_points: int, bounds: Sequence[float] | np.ndarray) -> np.ndarray:
    """Points along x, y, z of a uniform grid of about ``num_points`` points
    in ``bounds`` (1 along directions of negligible extent)."""
    b = np.asarray(bounds, dtype=float)
    length = b[1::2] - b[::2]
    rel = length / length.sum()
    used = rel > 1e-3
    dim = int(used.sum())
    delta = (np.prod(length[used]) / num_points) ** (1.0 / dim)
    n = np.ones(3, dtype=int)
    for k in range(3):
        if rel[k] > 1e-4:
            n[k] = int(round(length[k] / delta))
    return n


class Interpolator:
    """Interpolate the properties of particle arrays onto points.

    Parameters
    ----------
    particle_arrays
        The source arrays.
    num_points
        Points of the default grid over the arrays' bounding box.
    kernel
        The kernel (default ``Gaussian`` of the grid's dimension).
    x, y, z
        The points (any shape; missing coordinates are 0) instead of a grid.
    domain_manager
        A periodic :class:`psph.base.nnps.DomainManager`, or None.
    equations
        Equations to use instead of the method's (they write ``prop`` of the
        array ``interpolate``).
    method
        ``'shepard'``, ``'sph'``, ``'order1'``, ``'splash'`` or
        ``'splash_norm'`` (see the module docstring).
    collective
        For arrays that are a rank's part of a parallel run: interpolate
        over the whole run (True, the default; every rank of the run makes
        the interpolator and calls :meth:`interpolate` together, with the
        same points; see the module docstring), or over this rank's arrays
        as they are, its own particles and halo copies (False: not a serial
        run's values near other ranks' particles).
    """

    METHODS = ["shepard", "sph", "order1", "splash", "splash_norm"]

    def __init__(self, particle_arrays: Sequence[ParticleArray], num_points: int = 125000,
                 kernel: Any = None, x: Any = None, y: Any = None, z: Any = None,
                 domain_manager: Any = None, equations: Any = None,
                 method: str = "shepard", collective: bool = True) -> None:
        if method not in self.METHODS:
            raise ValueError(f"Interpolator: unknown method {method!r} "
                             f"(one of {self.METHODS})")
        self.collective = bool(collective)
        #: the parallel run whose parts the arrays are (None: whole arrays)
        self._run: Any = None
        self._set_particle_arrays(particle_arrays)
        bounds = self._bounding_box()
        shape = get_nx_ny_nz(num_points, bounds)
        self.dim = 3 - list(shape).count(1)
        self.kernel = kernel if kernel is not None else Gaussian(dim=self.dim)
        self.method = method
        self.equations = equations
        self.domain_manager = domain_manager
        self.pa: ParticleArray | None = None
        self.evaluator: SPHEvaluator | None = None
        if x is None and y is None and z is None:
            self.set_domain(bounds, shape)
        else:
            self.set_interpolation_points(x=x, y=y, z=z)

    # -- PySPH's interface ----------------------------------------------------------
    def set_interpolation_points(self, x: Any = None, y: Any = None, z: Any = None) -> None:
        """Interpolate onto these points (coordinates not given are 0)."""
        given = [c for c in (x, y, z) if c is not None]
        if not given:
            raise ValueError("Interpolator.set_interpolation_points: give at least one "
                             "of x, y, z")
        like = np.asarray(given[0], dtype=float)
        x, y, z = (np.asarray(c, dtype=float) if c is not None else np.zeros_like(like)
                   for c in (x, y, z))
        self.shape = x.shape
        self.x, self.y, self.z = x.squeeze(), y.squeeze(), z.squeeze()
        self.pa = self._points_array(x.ravel(), y.ravel(), z.ravel())
        self.evaluator = None
        self.update_particle_arrays(self.particle_arrays)

    def set_domain(self, bounds: Sequence[float] | np.ndarray,
                   shape: Sequence[int] | np.ndarray) -> None:
        """Interpolate onto a uniform grid: ``bounds`` ``(xmin, xmax, ymin,
        ymax, zmin, zmax)``, ``shape`` ``(nx, ny, nz)``."""
        self.bounds = np.asarray(bounds, dtype=float)
        n = [int(v) for v in shape]
        axes = [np.linspace(self.bounds[2 * k], self.bounds[2 * k + 1], n[k])
                for k in range(3)]
        x, y, z = np.meshgrid(*axes, indexing="ij")
        self.set_interpolation_points(x, y, z)

    def interpolate(self, prop: str, comp: int = 0) -> np.ndarray:
        """The property ``prop`` at the points, shaped like them (0 where an
        array lacks it). ``comp`` (``'order1'`` only): 0 the value, 1, 2, 3
        the gradient's x, y, z components."""
        if not isinstance(comp, (int, np.integer)):
            raise TypeError("Interpolator.interpolate: comp must be an integer")
        if comp and self.method != "order1":
            raise ValueError("Interpolator.interpolate: gradients (comp > 0) need "
                             "method='order1'")
        if not 0 <= comp <= 3:
            raise ValueError("Interpolator.interpolate: comp must be 0, 1, 2 or 3")
        if self._run is not None or self._read_only():
            with self._together("Interpolator.interpolate"):
                whole = self._interpolate_whole_run(prop, int(comp))
            return whole.reshape(self.shape).squeeze()
        if self.evaluator is None:  # (made while the arrays were read-only)
            self.update_particle_arrays(self.particle_arrays)
        self._warn_if_one_ranks_part()
        for pa in self.particle_arrays:
            n = pa.get_number_of_particles()
            temp = pa.get_carray("temp_prop")
            temp[:n] = pa.get_carray(prop)[:n] if prop in pa.properties else 0.0
        assert self.evaluator is not None and self.pa is not None
        self.evaluator.evaluate()
        if self.method == "order1" and self.equations is None:
            result = self._solve_first_order()[:, comp]
        else:
            result = np.array(self.pa.get_carray("prop")[:self.pa.num_real_particles])
        return result.reshape(self.shape).squeeze()

    def update(self, update_domain: bool = True) -> None:
        """Call after the source particles moved (over a parallel run's
        parts: nothing to do, each call reads the particles as they are)."""
        if self._run is not None or self._read_only() or self.evaluator is None:
            return
        assert self.evaluator is not None and self.pa is not None
        self.evaluator.update_particle_arrays(self.particle_arrays + [self.pa])

    def update_particle_arrays(self, particle_arrays: Sequence[ParticleArray]) -> None:
        """Interpolate from new arrays (same names and properties), e.g. the
        arrays of the next output file."""
        was = self._run
        self._set_particle_arrays(particle_arrays)
        assert self.pa is not None  # (set_domain or the points made it)
        if self._run is not None or was is not None or self._read_only():
            # parts of a run, or arrays read-only now: the evaluator runs over
            # copies made at each interpolation (see _interpolate_whole_run)
            self.evaluator = None
            if self._run is not None or self._read_only():
                return
        arrays = self.particle_arrays + [self.pa]
        if self.evaluator is None:
            self.evaluator = SPHEvaluator(arrays, self._equations(), dim=self.kernel.dim,
                                          kernel=self.kernel,
                                          domain_manager=self.domain_manager)
        else:
            self.evaluator.update_particle_arrays(arrays)

    # -- over a parallel run's parts -----------------------------------------------------
    def _find_run(self) -> Any:
        """The parallel run whose parts the source arrays are (with
        ``collective``), or None; an error for a mix of parts and others."""
        if not self.collective:
            return None
        from ..parallel.manager import manager_of
        runs = [manager_of(pa) for pa in self.particle_arrays]
        found = {id(r): r for r in runs if r is not None}
        if not found:
            return None
        if len(found) > 1 or any(r is None for r in runs):
            parts = [pa.name for pa, r in zip(self.particle_arrays, runs) if r is not None]
            others = [pa.name for pa, r in zip(self.particle_arrays, runs) if r is None]
            raise ValueError(
                f"Interpolator: the arrays {parts} are parts of a parallel run but "
                f"{others or 'some'} are not (or are another run's): interpolate a run's "
                "arrays together, and other arrays with another Interpolator")
        return next(iter(found.values()))

    def _read_only(self) -> bool:
        """Whether a source array cannot be written now (a callback declared
        to only read the particles, :func:`psph.base.read_only.reads_only`,
        runs): then the interpolation runs over copies of the particles, as
        over a parallel run's parts, and adds or writes nothing in the
        arrays (their ``temp_prop``, their periodic ghosts)."""
        return any(not a.flags.writeable for pa in self.particle_arrays
                   for a in pa.properties.values())

    def _together(self, call: str) -> Any:
        """A block of this call's collectives over the run's ranks, which
        every rank must make together: the collective watchdog ends the job
        early, saying so, when a rank waits in one while another waits in a
        collective elsewhere (it skipped the call: ``if rank == 0:``)."""
        wd = getattr(self._run.comm, "watchdog", None) if self._run is not None else None
        if wd is None:
            return contextlib.nullcontext()
        return wd.labelled(call, _SKIPPED_CALL_ADVICE.format(call=call))

    def _bounding_box(self) -> np.ndarray:
        lo, hi = _extent(self.particle_arrays)
        if self._run is not None:
            with self._together("Interpolator(...) (its bounding box)"):
                lo = self._run.comm.allreduce(lo, "min")
                hi = self._run.comm.allreduce(hi, "max")
        return _box(lo, hi)

    def _check_same_call(self, prop: str, comp: int) -> tuple[int, np.ndarray] | None:
        """Every rank asks for the same property, method and kernel from the
        same arrays (collective): else a ValueError on every rank, naming
        what differs. Ranks may pass different points (each its own):
        then ``(where this rank's points start, every rank's points as a
        (3, n) array in rank order)``; None when every rank passes the same."""
        assert self.pa is not None
        pts = np.ascontiguousarray(np.stack([np.ravel(self.x), np.ravel(self.y),
                                             np.ravel(self.z)]))
        fields = ("the property", "the component", "the method", "the kernel",
                  "the source arrays")
        mine = (prop, comp, self.method, type(self.kernel).__name__,
                tuple(pa.name for pa in self.particle_arrays))
        where = (int(pts.shape[1]), zlib.crc32(pts.tobytes()))
        comm = self._run.comm
        every = comm.allgather((mine, where))
        for r, (theirs, _) in enumerate(every):
            if theirs != every[0][0]:
                k = next(i for i in range(len(mine)) if theirs[i] != every[0][0][i])
                raise ValueError(
                    f"Interpolator.interpolate over a parallel run's arrays is collective: "
                    f"every rank calls it together with the same property and method, "
                    f"but rank 0 and rank {r} differ in {fields[k]} "
                    f"({every[0][0][k]!r} and {theirs[k]!r})")
        if all(w == every[0][1] for _, w in every):
            return None
        # each rank its own points: interpolate at all of them together (the
        # points, not the particles, are gathered), each rank keeps its own
        start = sum(w[0] for _, w in every[:comm.rank])
        return start, np.concatenate(comm.allgather(pts), axis=1)

    def _own_part(self, pa: ParticleArray, prop: str) -> ParticleArray:
        """A copy of this rank's own particles of ``pa`` (no halo copies),
        with what the sums read and ``temp_prop`` the property."""
        n = pa.num_real_particles
        names = [p for p in ("x", "y", "z", "h", "m", "rho") if p in pa.properties]
        part = pa.extract_particles(np.arange(n), props=names)
        part.add_property("temp_prop")
        if prop in pa.properties:
            part.get_carray("temp_prop")[:n] = pa.get_carray(prop)[:n]
        return part

    def _whole(self, pa: ParticleArray, prop: str) -> ParticleArray:
        """Every rank's own particles of ``pa``, all properties, gathered
        (rank by rank), with ``temp_prop`` the property."""
        n = pa.num_real_particles
        mine = {p: np.array(a[:n * pa.stride[p]]) for p, a in pa.properties.items()
                if p != "temp_prop"}
        run = self._run
        parts = run.comm.allgather(mine) if run is not None else [mine]
        whole = pa.empty_clone([p for p in mine])
        data = {p: np.concatenate([part[p] for part in parts]).reshape(-1, pa.stride[p])
                for p in mine}
        whole.add_particles(align=False, **data)
        whole.add_property("temp_prop")
        if prop in whole.properties:
            total = whole.get_number_of_particles()
            whole.get_carray("temp_prop")[:total] = whole.get_carray(prop)[:total]
        return whole

    def _periodic_box(self) -> Any:
        """The box whose periodicity the copies take: the given domain's,
        else the run's (its halo, or serially its ghost maker, makes the
        run's periodic images, which the copies do not have); None for none."""
        if self.domain_manager is not None:
            return self.domain_manager
        if self._run is not None:
            return self._run.domain
        return next((m for m in map(ghost_maker, self.particle_arrays) if m is not None),
                    None)

    def _whole_run_domain(self) -> DomainManager | None:
        """A periodic domain for the copies, with :meth:`_periodic_box`'s
        periodic directions (None when there are none)."""
        run = self._run
        box = self._periodic_box()
        if box is None:
            return None
        from ..parallel.periodic import periodicity
        per = periodicity(box, run.dim if run is not None else
                          int(getattr(box, "dim", None) or self.dim))
        if not per.any:
            return None
        bounds: dict[str, Any] = {}
        for d, ax in enumerate("xyz"[:per.dim]):
            if per.periodic[d]:
                bounds.update({f"{ax}min": float(per.lo[d]), f"{ax}max": float(per.hi[d]),
                               f"periodic_in_{ax}": True})
        return DomainManager(**bounds)

    def _summation_densities(self, parts: list[ParticleArray]) -> None:
        """``'order1'``'s source densities, :math:`\\rho_j = \\sum_k m_k W_{jk}`
        over every source particle, in ``rho`` of the copies of this rank's
        own particles ``parts``. Over a run's parts each rank sums over its
        own particles and a halo of the other ranks' (and the periodic
        images) one support of the interpolation's kernel deep (the run's
        halo is one of its own kernel's, which may be shallower: the
        Gaussian reaches 3 h, the cubic spline 2 h), exchanged for these
        copies only: no rank holds the whole run's particles."""
        run = self._run
        names = [pa.name for pa in parts]
        if run is None:
            arrays, dm = parts, self._whole_run_domain()
        else:
            from ..parallel.halo import HaloExchange
            hmax = max((float(np.max(pa.get("h"))) for pa in parts if pa.num_real_particles),
                       default=0.0)
            me, dec = run.comm.rank, run.decomposition
            lo, hi = np.asarray(dec.open_lo[me], float), np.asarray(dec.open_hi[me], float)
            # Particles a step moved out of this rank's region (until the
            # run's next update) need the halo that much deeper.
            out = 0.0
            for pa in parts:
                if pa.num_real_particles:
                    pos = np.stack([pa.get(ax) for ax in "xyz"[:run.dim]], axis=1)
                    gap = np.maximum(np.maximum(lo - pos, pos - hi), 0.0)
                    out = max(out, float(np.sqrt(np.einsum("ij,ij->i", gap, gap).max())))
            hmax, out = run.comm.allreduce(np.array([hmax, out]), "max")
            radius = self.kernel.radius_scale * hmax * (1.0 + 1e-9) + out
            HaloExchange(run.comm, run.dim, self._periodic_box()).exchange(parts, dec, radius)
            arrays, dm = parts, None
        key = tuple(names)
        if getattr(self, "_density_key", None) != key:
            self._density_eval = SPHEvaluator(
                arrays, [Group([SummationDensity(dest=n, sources=names) for n in names],
                               real=False)],
                dim=self.kernel.dim, kernel=self.kernel, domain_manager=dm)
            self._density_key = key
        else:
            self._density_eval.update_particle_arrays(arrays)
        self._density_eval.evaluate()
        if run is not None:
            from ..parallel.migration import drop_non_local
            for pa in parts:
                drop_non_local(pa)

    def _keep_summation_densities(self, parts: list[ParticleArray]) -> None:
        """``'order1'`` recomputes the sources' densities by summation, and
        a serial run's arrays keep them (as PySPH's do): so do this rank's
        own particles, and the run's halo copies get them at once (the run
        keeps its cut domain updates)."""
        for pa, part in zip(self.particle_arrays, parts):
            n = pa.num_real_particles
            pa.get_carray("rho")[:n] = part.get_carray("rho")[:n]
        if self._run is not None:
            self._run.refresh_written({pa.name: ["rho"] for pa in self.particle_arrays})

    def _interpolate_whole_run(self, prop: str, comp: int) -> np.ndarray:
        """:meth:`interpolate` over copies of the arrays' own particles: over
        a parallel run's parts (collective), or over arrays read-only now."""
        assert self.pa is not None
        spread = self._check_same_call(prop, comp) if self._run is not None else None
        if spread is None:
            return self._interpolate_copies(self.pa, prop, comp)
        start, every = spread
        mine = self.pa.num_real_particles
        return self._interpolate_copies(self._points_array(*every), prop,
                                        comp)[start:start + mine]

    def _interpolate_copies(self, points: ParticleArray, prop: str, comp: int) -> np.ndarray:
        """The values at ``points`` (every rank's same points) over copies of
        the arrays' own particles."""
        whole = self.equations is not None  # (user equations may do anything)
        sources = [self._whole(pa, prop) if whole else self._own_part(pa, prop)
                   for pa in self.particle_arrays]
        first_order = self.method == "order1" and not whole
        if first_order:
            self._summation_densities(sources)
        arrays = sources + [points]
        if self.evaluator is None:
            self.evaluator = SPHEvaluator(arrays, self._equations(sums=not whole),
                                          dim=self.kernel.dim, kernel=self.kernel,
                                          domain_manager=self._whole_run_domain())
        else:
            self.evaluator.update_particle_arrays(arrays)
        self.evaluator.evaluate()
        n = points.num_real_particles
        if whole:
            return np.array(points.get_carray("prop")[:n])
        if first_order:
            self._keep_summation_densities(sources)
            # the moments and right-hand sides add over the particles: the
            # ranks' sums are added, then each point's system is solved
            local = np.concatenate([points.get_carray(name)[:k * n]
                                    for name, k in (("moment", 16), ("p_sph", 4))])
            total = self._run.comm.allreduce(local, "sum") if self._run is not None \
                else local
            points.get_carray("moment")[:16 * n] = total[:16 * n]
            points.get_carray("p_sph")[:4 * n] = total[16 * n:]
            return self._solve_first_order(points)[:, comp]
        weight = {"shepard": "number_density", "splash_norm": "unity"}.get(self.method)
        names = ["prop"] + ([weight] if weight else [])
        local = np.concatenate([points.get_carray(name)[:n] for name in names])
        total = self._run.comm.allreduce(local, "sum") if self._run is not None else local
        value = total[:n].copy()
        if weight:
            w = total[n:]
            np.divide(value, w, out=value, where=w > 1e-12)
        return value

    # -- internals -----------------------------------------------------------------------
    def _warn_if_one_ranks_part(self) -> None:
        """Warn (once per interpolator) when a source array is one rank's
        part of a run on several ranks (``collective=False``, or a mix the
        collective path cannot take): its particles and their halo copies
        (tagged ``Remote``) reach one interaction radius of the run's kernel
        beyond the rank's own region, and the interpolator's kernel (the
        Gaussian: 3 h) further, so values near another rank's particles are
        not a serial run's (a periodic shear wave, |u| <= 0.54, five points
        near a face: u off by up to 0.06 on 2 ranks, 0.85 on 3, where a
        rank has no particle near a point)."""
        if getattr(self, "_warned_part", False):
            return
        for pa in self.particle_arrays:
            tag = pa.properties.get("tag")
            if tag is not None and np.any(tag[pa.num_real_particles:
                                              pa.get_number_of_particles()] == Remote):
                self._warned_part = True
                warnings.warn(
                    f"Interpolator: the array {pa.name!r} is this rank's part of a run on "
                    "several MPI ranks (its own particles and the halo copies the run's "
                    "kernel needs): values at points near another rank's particles differ "
                    "from a serial run's, and points far from this rank's get none "
                    "(collective=False; the default interpolates over the whole run, "
                    "every rank calling it together)", RankPartInterpolationWarning,
                    stacklevel=3)
                return

    def _equations(self, sums: bool = False) -> list[Any]:
        """The method's equations (``sums``: the sums only, for the
        divisions after the ranks' sums are added)."""
        if self.equations is not None:
            return list(self.equations)
        names = [pa.name for pa in self.particle_arrays]
        simple = {"shepard": _ShepardSums if sums else InterpolateFunction,
                  "sph": InterpolateSPH, "splash": SPLASHInterpolateProperty,
                  "splash_norm": _SplashNormSums if sums else
                  SPLASHInterpolatePropertyNormalized}
        if self.method in simple:
            return [simple[self.method](dest="interpolate", sources=names)]
        if sums:  # (the densities are summed first, see _summation_densities)
            return [Group([SPHFirstOrderApproximationPreStep("interpolate", names,
                                                             dim=self.dim),
                           SPHFirstOrderApproximation("interpolate", names, dim=self.dim)])]
        return [
            Group([SummationDensity(dest=n, sources=names) for n in names], real=False),
            Group([SPHFirstOrderApproximationPreStep("interpolate", names, dim=self.dim),
                   SPHFirstOrderApproximation("interpolate", names, dim=self.dim)]),
        ]

    def _solve_first_order(self, points: ParticleArray | None = None) -> np.ndarray:
        pa = self.pa if points is None else points
        assert pa is not None
        n = pa.num_real_particles
        m = np.array(pa.get_carray("moment")[:16 * n]).reshape(n, 4, 4)
        b = np.array(pa.get_carray("p_sph")[:4 * n]).reshape(n, 4)
        # Unused dimensions give zero rows: put 1 on their diagonal.
        for k in range(self.dim + 1, 4):
            m[:, k, k] = 1.0
        out = np.zeros((n, 4))
        ok = np.abs(np.linalg.det(m)) > 1e-300
        if ok.any():
            out[ok] = np.linalg.solve(m[ok], b[ok][..., None])[..., 0]
        return out

    def _points_array(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> ParticleArray:
        hs = [float(np.max(pa.get("h"))) for pa in self.particle_arrays
              if pa.num_real_particles]
        hmax = max(hs, default=-np.inf)
        if self._run is not None:
            with self._together("Interpolator's points (Interpolator(...), set_domain or "
                                "set_interpolation_points)"):
                hmax = self._run.comm.allreduce(hmax, "max")
        if not np.isfinite(hmax):
            raise ValueError("Interpolator: the particle arrays have no particles")
        pa = get_particle_array(name="interpolate", x=x, y=y, z=z, h=hmax,
                                number_density=0.0)
        if self.method == "order1":
            pa.add_property("moment", stride=16)
            pa.add_property("p_sph", stride=4)
            pa.add_property("prop", stride=4)
        else:
            pa.add_property("prop")
            if self.method == "splash_norm":
                pa.add_property("unity")
        return pa

    def _set_particle_arrays(self, particle_arrays: Sequence[ParticleArray]) -> None:
        self.particle_arrays = list(particle_arrays)
        self._run = self._find_run()
        if self._run is not None or self._read_only():
            return  # (the copies get temp_prop; the run's arrays keep their layout)
        for pa in self.particle_arrays:
            if "temp_prop" not in pa.properties:
                pa.add_property("temp_prop")
