r"""A model of what each particle costs in one acceleration evaluation.

Load balancing needs the cost of every particle, not only of every rank:
bisecting measured rank times spreads a rank's time evenly over its
particles, while the time of a particle depends on how many neighbours its
loops find (a particle inside the fluid has about twice as many as one at
the free surface, a wall particle far from the fluid none). The model
counts, for particle :math:`i` of array :math:`A`,

.. math::

    c_i = \sum_{p \in N(A)} \Big(c_s + \sum_{s \in p}
          \big(m_{i,s} + c_c\, n_{i,s}\big)\Big) + c_p\,|P(A)|,

with :math:`N(A)` the neighbour passes over :math:`A`, :math:`m_{i,s}` the
neighbours of :math:`i` in source :math:`s` (the pairs whose equations
run), :math:`n_{i,s}` the candidates in its cell stencil (each costs a
distance test, from
:meth:`~psph.base.nnps.LinkedListNNPS.count_candidates`), :math:`P(A)` the
particle passes (including integrator stages), and :math:`c_s`,
:math:`c_c`, :math:`c_p` the cost of locating a stencil, of one candidate
and of one particle pass, in units of one neighbour.

The unit differs between arrays (different equations run in their loops),
so the load balancer scales each array's model to its measured seconds
(:func:`psph.parallel.load_balance.calibrate`).
On the dam break at dx = 0.01 (2 ranks, this machine) the fluid's
neighbour pass took 17.3 and 17.4 ns per neighbour on the two ranks in one
run and 17.4 and 17.2 in another, while its time per candidate differed by
up to 3 % between the ranks: the neighbour count is the better measure.

Under MPI a step's work is cut into *phases* by its collectives (the time
step's reduction, the domain update, a refresh inside the evaluation), and
every rank waits at each for the slowest of that phase. Given the phases
each pass runs in, :func:`particle_costs` gives each particle's cost per
phase, :math:`c_{i,k}`: the sum above over the passes that run in phase
:math:`k` (a pass run in two phases, as in a two-evaluation integrator,
counts in both).
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from ..base.particle_array import ParticleArray
from ..base.protocols import NeighbourSearch
from ..codegen.plan import ModulePlan
from ..codegen.plan import Pass as ModulePlanPass

#: cost of locating one cell stencil (the loop set-up per destination
#: particle and source), in neighbours
STENCIL_COST = 0.5
#: cost of one candidate's distance test, in neighbours
CANDIDATE_COST = 0.1
#: cost of one particle pass per particle, in neighbours
PARTICLE_COST = 0.2


def particle_costs(plan: ModulePlan, arrays: Mapping[str, ParticleArray],
                   nnps: NeighbourSearch | None,
                   nnps_index: Mapping[str, int],
                   phases: Mapping[int, Sequence[int]] | None = None,
                   nphases: int = 1) -> dict[str, np.ndarray]:
    """The model cost :math:`c_i` of every real particle, per array (per
    phase with ``phases``).

    Parameters
    ----------
    plan
        The :class:`~psph.codegen.plan.ModulePlan` whose passes run.
    arrays
        Array name -> :class:`~psph.base.particle_array.ParticleArray`.
    nnps
        The neighbour search the passes use (binned at its last update), or
        None when no pass has neighbours.
    nnps_index
        Array name -> index of the array in ``nnps``.
    phases
        None, or pass index -> the phases (``0 .. nphases - 1``) of a step
        the pass runs in; a pass not named (it did not run) then costs
        nothing.
    nphases
        The number of phases (with ``phases``).

    Returns
    -------
    dict
        Array name -> float64 array, one value per real particle; with
        ``phases``, ``(n, nphases)``.
    """
    if phases is None:
        costs = {name: np.zeros(pa.num_real_particles) for name, pa in arrays.items()}
        for p in plan.passes:  # the evaluation's passes and the integrator stages
            c = costs.get(p.dest)
            if c is not None and c.size:
                _add_pass_cost(c, p, nnps, nnps_index)
        return costs
    if nphases < 1 or any(not 0 <= k < nphases for ks in phases.values() for k in ks):
        raise ValueError(f"particle_costs: the passes' phases {dict(phases)} do not lie "
                         f"in 0..{nphases - 1}")
    out = {name: np.zeros((pa.num_real_particles, nphases)) for name, pa in arrays.items()}
    for p in plan.passes:
        where = phases.get(p.index)
        c = out.get(p.dest)
        if not where or c is None or not c.size:
            continue
        one = np.zeros(c.shape[0])
        _add_pass_cost(one, p, nnps, nnps_index)
        for k in where:
            c[:, k] += one
    return out


def _add_pass_cost(c: np.ndarray, p: ModulePlanPass, nnps: NeighbourSearch | None,
                   nnps_index: Mapping[str, int]) -> None:
    """Add pass ``p``'s model cost of each particle to ``c`` (its
    destination's real particles)."""
    n = c.size
    if p.kind != "neighbours":
        c += PARTICLE_COST
        return
    c += STENCIL_COST * len(p.sources)
    if nnps is None:
        return
    for loop in p.sources:
        src, dst = nnps_index[loop.source], nnps_index[p.dest]
        c += nnps.count_neighbors(src, dst)[:n]
        c += CANDIDATE_COST * nnps.count_candidates(src, dst)[:n]
