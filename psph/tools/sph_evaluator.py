"""Evaluate groups of equations once over given particle arrays.

As PySPH's ``pysph.tools.sph_evaluator``: for tests, post-processing and
interpolation, without an integrator or a solver.

>>> ev = SPHEvaluator([fluid], [SummationDensity('fluid', ['fluid'])], dim=2)
>>> ev.evaluate()          # fluid.rho now holds the summation density
"""

from __future__ import annotations

from typing import Any, Sequence

from ..base.domain_manager import ghost_maker
from ..base.kernels import Gaussian
from ..base.nnps import LinkedListNNPS
from ..base.particle_array import ParticleArray
from ..sph.acceleration_eval import AccelerationEval
from ..sph.equation import Equation, Group


class _KeptGhosts:
    """Between the groups, the periodic ghosts that a run's domain manager
    keeps in the arrays (an evaluator given no domain manager of its own)
    get what a group wrote on their originals, as the run's passes do: a
    later group reads the ghosts' values, which are their originals' (a
    group writing every particle, ghosts too, as ``real=False`` does, gave
    the ghosts near the layer's outer edge sums over only part of their
    neighbours: ``'order1'`` interpolation's summation densities)."""

    def __init__(self, evaluator: "SPHEvaluator") -> None:
        self.evaluator = evaluator

    def refresh(self, array_name: str, props: Sequence[str] | None = None) -> None:
        for pa in self.evaluator.arrays:
            maker = ghost_maker(pa) if pa.name == array_name else None
            if maker is not None:
                maker.refresh(array_name, props)


class SPHEvaluator:
    """Compile a list of groups once and evaluate it on demand.

    Parameters
    ----------
    arrays
        The particle arrays.
    equations
        Groups (or a flat list) of equations.
    dim
        Space dimension.
    kernel
        The kernel (default: ``Gaussian(dim)``, as in PySPH).
    domain_manager
        Optional periodic :class:`psph.base.nnps.DomainManager`.
    openmp
        Run the loops on OpenMP threads.
    add_properties
        Add missing properties the equations name (as zeros).
    """

    def __init__(self, arrays: Sequence[ParticleArray],
                 equations: Sequence[Equation | Group], dim: int, kernel: Any = None,
                 domain_manager: Any = None, backend: str | None = None,
                 openmp: bool = False, add_properties: bool = False) -> None:
        self.arrays = list(arrays)
        self.dim = dim
        self.kernel = kernel if kernel is not None else Gaussian(dim=dim)
        self.domain_manager = domain_manager
        self.nnps = LinkedListNNPS(dim, self.arrays, radius_scale=self.kernel.radius_scale,
                                   domain=domain_manager)
        self.acceleration_eval = AccelerationEval(self.arrays, equations, self.kernel,
                                                  dim=dim, openmp=openmp,
                                                  add_properties=add_properties)
        self.acceleration_eval.set_nnps(self.nnps)
        if domain_manager is not None:
            self.acceleration_eval.set_halo(domain_manager)
        else:
            self.acceleration_eval.set_halo(_KeptGhosts(self))

    def evaluate(self, t: float = 0.0, dt: float = 0.1) -> None:
        """Refresh periodic ghosts (if any) and run the equations once.

        Arrays of a periodic run (their ghosts made by the run's domain
        manager, kept between its updates with only what its equations
        read) get ghosts of every property as of now first."""
        makers = {id(m): m for m in map(ghost_maker, self.arrays) if m is not None}
        for maker in makers.values():
            maker.make_ghosts_current(self.kernel.radius_scale)
        self.nnps.update_domain()
        self.acceleration_eval.compute(t, dt)

    def update_particle_arrays(self, arrays: Sequence[ParticleArray]) -> None:
        """Evaluate on other arrays of the same names and properties."""
        names = [pa.name for pa in self.arrays]
        if [pa.name for pa in arrays] != names:
            raise ValueError(f"update_particle_arrays needs arrays named {names}")
        self.arrays = list(arrays)
        self.nnps = LinkedListNNPS(self.dim, self.arrays,
                                   radius_scale=self.kernel.radius_scale,
                                   domain=self.domain_manager)
        ae = self.acceleration_eval
        ae.particles = self.arrays
        ae.arrays = {pa.name: pa for pa in self.arrays}
        ae._bound.clear()
        ae.set_nnps(self.nnps)
