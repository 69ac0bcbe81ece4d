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
"""

from __future__ import annotations

import warnings
from typing import Any, Sequence

import numpy as np

from ..base.kernels import Gaussian
from ..base.particle_array import ParticleArray, Remote
from ..base.utils import get_particle_array
from ..sph.basic_equations import SummationDensity
from ..sph.equation import Equation, Group
from .sph_evaluator import SPHEvaluator

__all__ = ["Interpolator", "RankPartInterpolationWarning", "InterpolateFunction", "InterpolateSPH",
           "SPLASHInterpolateProperty", "SPLASHInterpolatePropertyNormalized",
           "SPHFirstOrderApproximationPreStep", "SPHFirstOrderApproximation",
           "get_bounding_box", "get_nx_ny_nz"]


class RankPartInterpolationWarning(UserWarning):
    """An :class:`Interpolator` over one rank's part of a parallel run's
    arrays: its values near other ranks' particles are not a serial run's."""


class InterpolateFunction(Equation):
    r"""Shepard interpolation:
    :math:`f_i = \sum_j f_j W_{ij} / \sum_j W_{ij}` (0 where no source is near)."""

    def initialize(self, d_idx, d_prop, d_number_density):
        d_prop[d_idx] = 0.0
        d_number_density[d_idx] = 0.0

    def loop(self, d_idx, s_idx, s_temp_prop, d_prop, d_number_density, WIJ):
        d_number_density[d_idx] += WIJ
        d_prop[d_idx] += WIJ * s_temp_prop[s_idx]

    def post_loop(self, d_idx, d_prop, d_number_density):
        if d_number_density[d_idx] > 1e-12:
            d_prop[d_idx] /= d_number_density[d_idx]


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


class SPLASHInterpolatePropertyNormalized(Equation):
    r"""SPLASH's normalised interpolation:
    :math:`f_i = \sum_j V_j f_j W(r_{ij}, h_j) / \sum_j V_j W(r_{ij}, h_j)`."""

    def initialize(self, d_idx, d_unity, d_prop):
        d_unity[d_idx] = 0.0
        d_prop[d_idx] = 0.0

    def loop(self, d_idx, s_idx, s_rho, s_m, s_temp_prop, WJ, d_unity, d_prop):
        vw = s_m[s_idx] / s_rho[s_idx] * WJ
        d_unity[d_idx] += vw
        d_prop[d_idx] += vw * s_temp_prop[s_idx]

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


def get_bounding_box(particle_arrays: Sequence[ParticleArray], tight: bool = False,
                     stretch: float = 0.05) -> np.ndarray:
    """``(xmin, xmax, ymin, ymax, zmin, zmax)`` of the particles, widened on
    each side by ``stretch`` times the extent unless ``tight``."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for pa in particle_arrays:
        for k, c in enumerate("xyz"):
            v = np.asarray(pa.get(c))
            if v.size:
                lo[k] = min(lo[k], v.min())
                hi[k] = max(hi[k], v.max())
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
    """

    METHODS = ["shepard", "sph", "order1", "splash", "splash_norm"]

    def __init__(self, particle_arrays: Sequence[ParticleArray], num_points: int = 125000,
                 kernel: Any = None, x: Any = None, y: Any = None, z: Any = None,
                 domain_manager: Any = None, equations: Any = None,
                 method: str = "shepard") -> None:
        if method not in self.METHODS:
            raise ValueError(f"Interpolator: unknown method {method!r} "
                             f"(one of {self.METHODS})")
        self._set_particle_arrays(particle_arrays)
        bounds = get_bounding_box(self.particle_arrays)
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
        """Call after the source particles moved."""
        assert self.evaluator is not None and self.pa is not None
        self.evaluator.update_particle_arrays(self.particle_arrays + [self.pa])

    def update_particle_arrays(self, particle_arrays: Sequence[ParticleArray]) -> None:
        """Interpolate from new arrays (same names and properties), e.g. the
        arrays of the next output file."""
        self._set_particle_arrays(particle_arrays)
        assert self.pa is not None  # (set_domain or the points made it)
        arrays = self.particle_arrays + [self.pa]
        if self.evaluator is None:
            self.evaluator = SPHEvaluator(arrays, self._equations(), dim=self.kernel.dim,
                                          kernel=self.kernel,
                                          domain_manager=self.domain_manager)
        else:
            self.evaluator.update_particle_arrays(arrays)

    # -- internals -----------------------------------------------------------------------
    def _warn_if_one_ranks_part(self) -> None:
        """Warn (once per interpolator) when a source array is one rank's
        part of a run on several ranks: its particles and their halo copies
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
                    "from a serial run's, and points far from this rank's get none. "
                    "Interpolate from the run's output files (psph.solver.utils.load) for "
                    "the whole flow", RankPartInterpolationWarning, stacklevel=3)
                return

    def _equations(self) -> list[Any]:
        if self.equations is not None:
            return list(self.equations)
        names = [pa.name for pa in self.particle_arrays]
        simple = {"shepard": InterpolateFunction, "sph": InterpolateSPH,
                  "splash": SPLASHInterpolateProperty,
                  "splash_norm": SPLASHInterpolatePropertyNormalized}
        if self.method in simple:
            return [simple[self.method](dest="interpolate", sources=names)]
        return [
            Group([SummationDensity(dest=n, sources=names) for n in names], real=False),
            Group([SPHFirstOrderApproximationPreStep("interpolate", names, dim=self.dim),
                   SPHFirstOrderApproximation("interpolate", names, dim=self.dim)]),
        ]

    def _solve_first_order(self) -> np.ndarray:
        assert self.pa is not None
        n = self.pa.num_real_particles
        m = np.array(self.pa.get_carray("moment")[:16 * n]).reshape(n, 4, 4)
        b = np.array(self.pa.get_carray("p_sph")[:4 * n]).reshape(n, 4)
        # Unused dimensions give zero rows: put 1 on their diagonal.
        for k in range(self.dim + 1, 4):
            m[:, k, k] = 1.0
        out = np.zeros((n, 4))
        ok = np.abs(np.linalg.det(m)) > 1e-300
        if ok.any():
            out[ok] = np.linalg.solve(m[ok], b[ok][..., None])[..., 0]
        return out

    def _points_array(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> ParticleArray:
        hmax = max(float(np.max(pa.get("h"))) for pa in self.particle_arrays
                   if pa.get_number_of_particles())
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
        for pa in self.particle_arrays:
            if "temp_prop" not in pa.properties:
                pa.add_property("temp_prop")
