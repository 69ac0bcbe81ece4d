r"""Implicit incompressible SPH (IISPH) of Ihmsen et al. (2014), as PySPH's
``pysph.sph.iisph``.

>>> from psph.sph.iisph import IISPHScheme, IISPHStep, PressureSolve

Each step predicts the velocity without pressure,
:math:`\mathbf{u}^{adv} = \mathbf{u} + \Delta t\,\mathbf{a}^{nonp}`, and
the density it would give, :math:`\rho^{adv}`, then solves the pressure
Poisson equation

.. math::

    \sum_j a_{ij}\, p_j = \rho_0 - \rho_i^{adv}

by relaxed Jacobi iterations (:class:`PressureSolve`), written with the
displacement coefficients :math:`\mathbf{d}_{ii} = -\Delta t^2\sum_j
\frac{m_j}{\rho_i^2}\nabla_i W_{ij}` and :math:`\sum_j \mathbf{d}_{ij}p_j =
-\Delta t^2\sum_j \frac{m_j}{\rho_j^2}p_j\nabla_i W_{ij}` (here without the
:math:`\Delta t^2`, which the solve puts back), and finally adds the pressure
force. Boundaries are particles with a number density :math:`V` (their
"volume" is :math:`1/V`) standing for fluid of density :math:`\rho_0`
(Akinci et al.'s boundary volume, :math:`\Psi_b = \rho_0/V_b`).

Properties a fluid needs: those of
:func:`psph.base.utils.get_particle_array_iisph`.

References
----------
.. [Ihmsen2014] M. Ihmsen, J. Cornelis, B. Solenthaler, C. Horvath,
   M. Teschner, "Implicit incompressible SPH", IEEE Trans. Vis. Comput.
   Graph. 20 (2014) 426-435.
.. [Akinci2012] N. Akinci, M. Ihmsen, G. Akinci, B. Solenthaler,
   M. Teschner, "Versatile rigid-fluid coupling for incompressible SPH",
   ACM Trans. Graph. 31 (2012) 62.
"""

from __future__ import annotations

import logging
from math import fabs, sqrt
from typing import Any, Mapping, Sequence, Union

import numpy as np

from ..base.particle_array import ParticleArray
from ..base.reduce_array import parallel_reduce_array
from .equation import Equation, Group
from .integrator_step import IntegratorStep
from .scheme import PropertySpec, Scheme, add_bool_argument

__all__ = [
    "IISPHStep", "NumberDensity", "SummationDensity", "SummationDensityBoundary",
    "NormalizedSummationDensity", "AdvectionAcceleration", "ViscosityAcceleration",
    "ViscosityAccelerationBoundary", "ComputeDII", "ComputeDIIBoundary",
    "ComputeRhoAdvection", "ComputeRhoBoundary", "ComputeAII", "ComputeAIIBoundary",
    "ComputeDIJPJ", "PressureSolve", "PressureSolveBoundary", "PressureForce",
    "PressureForceBoundary", "IISPHScheme",
]

Sources = Union[Sequence[str], str, None]
logger = logging.getLogger("psph")


class IISPHStep(IntegratorStep):
    r"""The IISPH update (one stage, for the Euler integrator):

    .. math::

        \mathbf{u}^{n+1} = \mathbf{u}^{adv} + \Delta t\,\mathbf{a}^{p}, \qquad
        \mathbf{x}^{n+1} = \mathbf{x}^n + \Delta t\,\mathbf{u}^{n+1},

    with the predicted velocity ``uadv, vadv, wadv`` and the pressure
    acceleration ``au, av, aw`` of :class:`PressureForce`.
    """

    def stage1(self, d_idx, d_x, d_y, d_z, d_u, d_v, d_w, d_uadv, d_vadv, d_wadv, d_au,
               d_av, d_aw, dt):
        d_u[d_idx] = d_uadv[d_idx] + dt * d_au[d_idx]
        d_v[d_idx] = d_vadv[d_idx] + dt * d_av[d_idx]
        d_w[d_idx] = d_wadv[d_idx] + dt * d_aw[d_idx]
        d_x[d_idx] += dt * d_u[d_idx]
        d_y[d_idx] += dt * d_v[d_idx]
        d_z[d_idx] += dt * d_w[d_idx]


class NumberDensity(Equation):
    r"""Number density :math:`V_i = \sum_j W_{ij}` (``V``), for boundary
    particles."""

    def initialize(self, d_idx, d_V):
        d_V[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_V, WIJ):
        d_V[d_idx] += WIJ


class SummationDensity(Equation):
    r"""Density by summation, :math:`\rho_i = \sum_j m_j W_{ij}`."""

    def initialize(self, d_idx, d_rho):
        d_rho[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_rho, s_m, WIJ):
        d_rho[d_idx] += s_m[s_idx] * WIJ


class SummationDensityBoundary(Equation):
    r"""The boundary's share of the fluid density [Akinci2012]_:
    :math:`\rho_i \mathrel{+}= \sum_b \frac{\rho_0}{V_b} W_{ib}`.

    Parameters
    ----------
    dest, sources
        The fluid and the boundary arrays.
    rho0
        Reference density.
    """

    def __init__(self, dest: str, sources: Sources, rho0: float) -> None:
        self.rho0 = float(rho0)
        super().__init__(dest, sources)

    def loop(self, d_idx, s_idx, d_rho, s_V, WIJ):
        d_rho[d_idx] += self.rho0 / s_V[s_idx] * WIJ


class NormalizedSummationDensity(Equation):
    r"""Shepard-normalised summation density (PySPH's):

    .. math::

        \rho_i = \frac{\sum_j m_j W_{ij}}{\sum_j \frac{m_j}{\rho^0_j} W_{ij}},

    with the densities :math:`\rho^0` before the update (stored in ``rho0``).
    Also writes ``rho_adv`` (the denominator) and the number density ``V``.
    """

    def initialize(self, d_idx, d_rho, d_rho_adv, d_rho0, d_V):
        d_rho0[d_idx] = d_rho[d_idx]
        d_rho[d_idx] = 0.0
        d_rho_adv[d_idx] = 0.0
        d_V[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_rho, d_rho_adv, d_V, s_m, s_rho0, WIJ):
        mw = s_m[s_idx] * WIJ
        d_rho[d_idx] += mw
        d_rho_adv[d_idx] += mw / s_rho0[s_idx]
        d_V[d_idx] += WIJ

    def post_loop(self, d_idx, d_rho, d_rho_adv):
        d_rho[d_idx] /= d_rho_adv[d_idx]


class AdvectionAcceleration(Equation):
    r"""The non-pressure acceleration starts with the body force, and the
    predicted velocity :math:`\mathbf{u}^{adv} = \mathbf{u} + \Delta t\,
    \mathbf{a}^{nonp}` is formed after the group's other (viscous) terms
    added theirs. Writes ``au, av, aw`` and ``uadv, vadv, wadv``.

    Parameters
    ----------
    dest, sources
        The fluid (sources: None).
    gx, gy, gz
        Body force per unit mass.
    """

    def __init__(self, dest: str, sources: Sources = None, gx: float = 0.0,
                 gy: float = 0.0, gz: float = 0.0) -> None:
        self.gx = float(gx)
        self.gy = float(gy)
        self.gz = float(gz)
        super().__init__(dest, sources)

    def initialize(self, d_idx, d_au, d_av, d_aw, d_uadv, d_vadv, d_wadv):
        d_au[d_idx] = self.gx
        d_av[d_idx] = self.gy
        d_aw[d_idx] = self.gz
        d_uadv[d_idx] = 0.0
        d_vadv[d_idx] = 0.0
        d_wadv[d_idx] = 0.0

    def post_loop(self, d_idx, d_au, d_av, d_aw, d_uadv, d_vadv, d_wadv, d_u, d_v, d_w,
                  dt):
        d_uadv[d_idx] = d_u[d_idx] + dt * d_au[d_idx]
        d_vadv[d_idx] = d_v[d_idx] + dt * d_av[d_idx]
        d_wadv[d_idx] = d_w[d_idx] + dt * d_aw[d_idx]


class ViscosityAcceleration(Equation):
    r"""Laminar viscosity between fluid particles:

    .. math::

        \mathbf{a}_i \mathrel{+}= \sum_j \frac{2\nu\, m_j}{\bar\rho_{ij}}
            \frac{\nabla_i W_{ij}\cdot\mathbf{x}_{ij}}{r_{ij}^2 + \epsilon^2}
            \mathbf{u}_{ij},

    :math:`\bar\rho_{ij} = (\rho_i + \rho_j)/2`, :math:`\epsilon^2 = 0.01
    h_{ij}^2`.
    """

    def __init__(self, dest: str, sources: Sources, nu: float) -> None:
        self.nu = float(nu)
        super().__init__(dest, sources)

    def loop(self, d_idx, s_idx, d_au, d_av, d_aw, s_m, EPS, VIJ, XIJ, RHOIJ1, R2IJ, DWIJ):
        xdotdw = DWIJ[0] * XIJ[0] + DWIJ[1] * XIJ[1] + DWIJ[2] * XIJ[2]
        fac = 2.0 * self.nu * s_m[s_idx] * RHOIJ1 * xdotdw / (R2IJ + EPS)
        d_au[d_idx] += fac * VIJ[0]
        d_av[d_idx] += fac * VIJ[1]
        d_aw[d_idx] += fac * VIJ[2]


class ViscosityAccelerationBoundary(Equation):
    r"""The boundary's laminar viscosity on the fluid, with
    :math:`\Psi_b = \rho_0/V_b`:

    .. math::

        \mathbf{a}_i \mathrel{+}= \sum_b \frac{2\nu\,\Psi_b}{\rho_i}
            \frac{\nabla_i W_{ib}\cdot\mathbf{x}_{ib}}{r_{ib}^2 + \epsilon^2}
            \mathbf{u}_{ib}.
    """

    def __init__(self, dest: str, sources: Sources, rho0: float, nu: float) -> None:
        self.nu = float(nu)
        self.rho0 = float(rho0)
        super().__init__(dest, sources)

    def loop(self, d_idx, s_idx, d_au, d_av, d_aw, d_rho, s_V, EPS, VIJ, XIJ, R2IJ, DWIJ):
        psi = self.rho0 / (s_V[s_idx] * d_rho[d_idx])
        xdotdw = DWIJ[0] * XIJ[0] + DWIJ[1] * XIJ[1] + DWIJ[2] * XIJ[2]
        fac = 2.0 * self.nu * psi * xdotdw / (R2IJ + EPS)
        d_au[d_idx] += fac * VIJ[0]
        d_av[d_idx] += fac * VIJ[1]
        d_aw[d_idx] += fac * VIJ[2]


class ComputeDII(Equation):
    r""":math:`\mathbf{d}_{ii} = -\sum_j \frac{m_j}{\rho_i^2}\nabla_i W_{ij}`
    (``dii0, dii1, dii2``; without the :math:`\Delta t^2`)."""

    def initialize(self, d_idx, d_dii0, d_dii1, d_dii2):
        d_dii0[d_idx] = 0.0
        d_dii1[d_idx] = 0.0
        d_dii2[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_rho, d_dii0, d_dii1, d_dii2, s_m, DWIJ):
        fac = -s_m[s_idx] / (d_rho[d_idx] * d_rho[d_idx])
        d_dii0[d_idx] += fac * DWIJ[0]
        d_dii1[d_idx] += fac * DWIJ[1]
        d_dii2[d_idx] += fac * DWIJ[2]


class ComputeDIIBoundary(Equation):
    r"""The boundary's part of :math:`\mathbf{d}_{ii}`:
    :math:`-\sum_b \frac{\Psi_b}{\rho_i^2}\nabla_i W_{ib}`."""

    def __init__(self, dest: str, sources: Sources, rho0: float) -> None:
        self.rho0 = float(rho0)
        super().__init__(dest, sources)

    def loop(self, d_idx, s_idx, d_dii0, d_dii1, d_dii2, d_rho, s_V, DWIJ):
        fac = -self.rho0 / (s_V[s_idx] * d_rho[d_idx] * d_rho[d_idx])
        d_dii0[d_idx] += fac * DWIJ[0]
        d_dii1[d_idx] += fac * DWIJ[1]
        d_dii2[d_idx] += fac * DWIJ[2]


class ComputeRhoAdvection(Equation):
    r"""The predicted density :math:`\rho^{adv}_i = \rho_i + \Delta t\sum_j
    m_j\,\mathbf{u}^{adv}_{ij}\cdot\nabla_i W_{ij}` (``rho_adv``); also keeps
    the old pressure in ``p0`` and starts the iteration from half of it
    (``piter``)."""

    def initialize(self, d_idx, d_rho_adv, d_rho, d_p0, d_p, d_piter):
        d_rho_adv[d_idx] = d_rho[d_idx]
        d_p0[d_idx] = d_p[d_idx]
        d_piter[d_idx] = 0.5 * d_p[d_idx]

    def loop(self, d_idx, s_idx, d_rho_adv, d_uadv, d_vadv, d_wadv, s_m, s_uadv, s_vadv,
             s_wadv, DWIJ, dt):
        udotdw = ((d_uadv[d_idx] - s_uadv[s_idx]) * DWIJ[0] +
                  (d_vadv[d_idx] - s_vadv[s_idx]) * DWIJ[1] +
                  (d_wadv[d_idx] - s_wadv[s_idx]) * DWIJ[2])
        d_rho_adv[d_idx] += dt * s_m[s_idx] * udotdw


class ComputeRhoBoundary(Equation):
    r"""The boundary's part of :math:`\rho^{adv}`: :math:`\Delta t\sum_b
    \Psi_b (\mathbf{u}^{adv}_i - \mathbf{u}_b)\cdot\nabla_i W_{ib}`."""

    def __init__(self, dest: str, sources: Sources, rho0: float) -> None:
        self.rho0 = float(rho0)
        super().__init__(dest, sources)

    def loop(self, d_idx, s_idx, d_rho_adv, d_uadv, d_vadv, d_wadv, s_u, s_v, s_w, s_V,
             DWIJ, dt):
        psi = self.rho0 / s_V[s_idx]
        udotdw = ((d_uadv[d_idx] - s_u[s_idx]) * DWIJ[0] +
                  (d_vadv[d_idx] - s_v[s_idx]) * DWIJ[1] +
                  (d_wadv[d_idx] - s_w[s_idx]) * DWIJ[2])
        d_rho_adv[d_idx] += dt * psi * udotdw


class ComputeAII(Equation):
    r"""The diagonal :math:`a_{ii} = \sum_j m_j (\mathbf{d}_{ii} -
    \mathbf{d}_{ji})\cdot\nabla_i W_{ij}` with :math:`\mathbf{d}_{ji} =
    -\frac{m_i}{\rho_i^2}\nabla_j W_{ji}` (``aii``; without
    :math:`\Delta t^2`)."""

    def initialize(self, d_idx, d_aii):
        d_aii[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_aii, d_dii0, d_dii1, d_dii2, d_m, d_rho, s_m, DWIJ):
        fac = d_m[d_idx] / (d_rho[d_idx] * d_rho[d_idx])
        ddotdw = ((d_dii0[d_idx] - fac * DWIJ[0]) * DWIJ[0] +
                  (d_dii1[d_idx] - fac * DWIJ[1]) * DWIJ[1] +
                  (d_dii2[d_idx] - fac * DWIJ[2]) * DWIJ[2])
        d_aii[d_idx] += s_m[s_idx] * ddotdw


class ComputeAIIBoundary(Equation):
    r"""The boundary's part of :math:`a_{ii}` (with :math:`\Psi_b` in place of
    :math:`m_j`)."""

    def __init__(self, dest: str, sources: Sources, rho0: float) -> None:
        self.rho0 = float(rho0)
        super().__init__(dest, sources)

    def loop(self, d_idx, s_idx, d_m, d_aii, d_dii0, d_dii1, d_dii2, d_rho, s_V, DWIJ):
        psi = self.rho0 / s_V[s_idx]
        fac = d_m[d_idx] / (d_rho[d_idx] * d_rho[d_idx])
        ddotdw = ((d_dii0[d_idx] - fac * DWIJ[0]) * DWIJ[0] +
                  (d_dii1[d_idx] - fac * DWIJ[1]) * DWIJ[1] +
                  (d_dii2[d_idx] - fac * DWIJ[2]) * DWIJ[2])
        d_aii[d_idx] += psi * ddotdw


class ComputeDIJPJ(Equation):
    r""":math:`\sum_j \mathbf{d}_{ij}p_j = -\sum_j \frac{m_j}{\rho_j^2}
    p^{iter}_j\nabla_i W_{ij}` (``dijpj0, dijpj1, dijpj2``)."""

    def initialize(self, d_idx, d_dijpj0, d_dijpj1, d_dijpj2):
        d_dijpj0[d_idx] = 0.0
        d_dijpj1[d_idx] = 0.0
        d_dijpj2[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_dijpj0, d_dijpj1, d_dijpj2, s_m, s_rho, s_piter, DWIJ):
        fac = -s_m[s_idx] * s_piter[s_idx] / (s_rho[s_idx] * s_rho[s_idx])
        d_dijpj0[d_idx] += fac * DWIJ[0]
        d_dijpj1[d_idx] += fac * DWIJ[1]
        d_dijpj2[d_idx] += fac * DWIJ[2]


class PressureSolve(Equation):
    r"""One relaxed Jacobi iteration of the pressure equation
    [Ihmsen2014]_ (eq. 12):

    .. math::

        p_i \leftarrow \max\Big((1 - \omega)\,p^{iter}_i + \frac{\omega}
            {a_{ii}\Delta t^2}\big(\rho_0 - \rho^{adv}_i - \Delta t^2
            \textstyle\sum_{j\ne i} a_{ij}p_j\big),\ 0\Big),

    where :math:`\sum_{j\ne i} a_{ij}p_j = \sum_j m_j\big(\sum_k
    \mathbf{d}_{ik}p_k - \mathbf{d}_{jj}p_j - \sum_{k\ne i}\mathbf{d}_{jk}
    p_k\big)\cdot\nabla_i W_{ij}`; a particle with :math:`|a_{ii}|\Delta t^2
    \le 10^{-9}` gets :math:`p = 0`. ``compression`` records
    :math:`|a_{ii}\Delta t^2 p_i - (\rho_0 - \rho^{adv}_i - \ldots)| + \rho_0`
    (:math:`\rho_0` where :math:`p = 0`), and :meth:`reduce` the mean relative
    compression over all real particles of all ranks; the iteration has
    converged (:meth:`converged`) when it is at most ``tolerance``.

    Parameters
    ----------
    dest, sources
        The fluid arrays.
    rho0
        Reference density :math:`\rho_0`.
    omega
        Relaxation :math:`\omega` (0.5).
    tolerance
        Largest mean relative compression (0.01).
    debug
        Log the compression of each iteration.
    """

    def __init__(self, dest: str, sources: Sources, rho0: float, omega: float = 0.5,
                 tolerance: float = 1e-2, debug: bool = False) -> None:
        self.rho0 = float(rho0)
        self.omega = float(omega)
        self.tolerance = float(tolerance)
        self.debug = bool(debug)
        self.compression = 0.0
        super().__init__(dest, sources)

    def initialize(self, d_idx, d_p, d_compression):
        d_p[d_idx] = 0.0
        d_compression[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_p, d_piter, d_rho, d_m, d_dijpj0, d_dijpj1, d_dijpj2,
             s_m, s_dii0, s_dii1, s_dii2, s_piter, s_dijpj0, s_dijpj1, s_dijpj2, DWIJ):
        # d_jk p_k summed over k != i: the neighbour's sum minus its i term
        fac = d_m[d_idx] * d_piter[d_idx] / (d_rho[d_idx] * d_rho[d_idx])
        t0 = d_dijpj0[d_idx] - s_dii0[s_idx] * s_piter[s_idx] - (s_dijpj0[s_idx] -
                                                                 fac * DWIJ[0])
        t1 = d_dijpj1[d_idx] - s_dii1[s_idx] * s_piter[s_idx] - (s_dijpj1[s_idx] -
                                                                 fac * DWIJ[1])
        t2 = d_dijpj2[d_idx] - s_dii2[s_idx] * s_piter[s_idx] - (s_dijpj2[s_idx] -
                                                                 fac * DWIJ[2])
        # sum_j a_ij p_j (j != i) so far; the update is in post_loop
        d_p[d_idx] += s_m[s_idx] * (t0 * DWIJ[0] + t1 * DWIJ[1] + t2 * DWIJ[2])

    def post_loop(self, d_idx, d_piter, d_p, d_aii, d_rho_adv, d_compression, dt):
        dt2 = dt * dt
        rhs = self.rho0 - d_rho_adv[d_idx] - d_p[d_idx] * dt2
        diag = d_aii[d_idx] * dt2
        p = 0.0
        if fabs(diag) > 1e-9:
            p = max((1.0 - self.omega) * d_piter[d_idx] + self.omega / diag * rhs, 0.0)
        if p != 0.0:
            d_compression[d_idx] = fabs(p * diag - rhs) + self.rho0
        else:
            d_compression[d_idx] = self.rho0
        d_piter[d_idx] = p
        d_p[d_idx] = p

    def reduce(self, dst: ParticleArray, t: float, dt: float) -> None:
        n = dst.num_real_particles
        comp = np.asarray(dst.compression[:n])
        counts = np.array([float(np.count_nonzero(comp > 0.0)), float(comp.sum())])
        counts = np.asarray(parallel_reduce_array(counts, "sum"), dtype=float)
        avg = counts[1] / counts[0] if counts[0] > 0 else self.rho0
        self.compression = abs(avg - self.rho0) / self.rho0
        if self.debug:
            logger.info("IISPH %s: compression %g", self.dest, self.compression)

    def converged(self) -> float:
        return -1.0 if self.compression > self.tolerance else 1.0


class PressureSolveBoundary(Equation):
    r"""The boundary's part of :math:`\sum_{j\ne i} a_{ij}p_j`:
    :math:`\sum_b \Psi_b \big(\sum_k\mathbf{d}_{ik}p_k\big)\cdot\nabla_i
    W_{ib}`."""

    def __init__(self, dest: str, sources: Sources, rho0: float) -> None:
        self.rho0 = float(rho0)
        super().__init__(dest, sources)

    def loop(self, d_idx, s_idx, d_p, d_dijpj0, d_dijpj1, d_dijpj2, s_V, DWIJ):
        psi = self.rho0 / s_V[s_idx]
        d_p[d_idx] += psi * (d_dijpj0[d_idx] * DWIJ[0] + d_dijpj1[d_idx] * DWIJ[1] +
                             d_dijpj2[d_idx] * DWIJ[2])


class PressureForce(Equation):
    r"""The pressure acceleration

    .. math::

        \mathbf{a}^p_i = -\sum_j m_j\Big(\frac{p_i}{\rho_i^2} +
            \frac{p_j}{\rho_j^2}\Big)\nabla_i W_{ij},

    and the time-step limits ``dt_cfl`` :math:`= 2|\mathbf{u}^{adv}|`,
    ``dt_force`` :math:`= 2|\mathbf{a}^p|^2` (PySPH's). Zeroes ``au, av, aw``.
    """

    def initialize(self, d_idx, d_au, d_av, d_aw):
        d_au[d_idx] = 0.0
        d_av[d_idx] = 0.0
        d_aw[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_rho, d_p, d_au, d_av, d_aw, s_m, s_rho, s_p, DWIJ):
        fac = -s_m[s_idx] * (d_p[d_idx] / (d_rho[d_idx] * d_rho[d_idx]) +
                             s_p[s_idx] / (s_rho[s_idx] * s_rho[s_idx]))
        d_au[d_idx] += fac * DWIJ[0]
        d_av[d_idx] += fac * DWIJ[1]
        d_aw[d_idx] += fac * DWIJ[2]

    def post_loop(self, d_idx, d_au, d_av, d_aw, d_uadv, d_vadv, d_wadv, d_dt_cfl,
                  d_dt_force):
        a2 = d_au[d_idx] * d_au[d_idx] + d_av[d_idx] * d_av[d_idx] + d_aw[d_idx] * d_aw[d_idx]
        speed = sqrt(d_uadv[d_idx] * d_uadv[d_idx] + d_vadv[d_idx] * d_vadv[d_idx] +
                     d_wadv[d_idx] * d_wadv[d_idx])
        d_dt_cfl[d_idx] = 2.0 * speed
        d_dt_force[d_idx] = 2.0 * a2


class PressureForceBoundary(Equation):
    r"""The boundary's pressure force: :math:`\mathbf{a}^p_i \mathrel{+}=
    -\sum_b \Psi_b\frac{p_i}{\rho_i^2}\nabla_i W_{ib}`."""

    def __init__(self, dest: str, sources: Sources, rho0: float) -> None:
        self.rho0 = float(rho0)
        super().__init__(dest, sources)

    def loop(self, d_idx, s_idx, d_rho, d_au, d_av, d_aw, d_p, s_V, DWIJ):
        fac = -d_p[d_idx] / (d_rho[d_idx] * d_rho[d_idx]) * self.rho0 / s_V[s_idx]
        d_au[d_idx] += fac * DWIJ[0]
        d_av[d_idx] += fac * DWIJ[1]
        d_aw[d_idx] += fac * DWIJ[2]


class IISPHScheme(Scheme):
    r"""IISPH [Ihmsen2014]_ with boundary particles [Akinci2012]_, as PySPH's.

    Groups: ``NumberDensity`` of the solids (with solids);
    ``SummationDensity`` of the fluids (``real=False``) and, with solids,
    ``SummationDensityBoundary``; ``AdvectionAcceleration``, ``ComputeDII``
    and the viscous and boundary terms (``real=False``); ``ComputeRhoAdvection``
    and ``ComputeAII`` (and their boundary terms); the pressure solve, a
    group of the groups ``ComputeDIJPJ`` and ``PressureSolve``
    (``PressureSolveBoundary``) iterated between 2 and 30 times until the
    mean compression is below ``tolerance``; ``PressureForce``
    (``PressureForceBoundary``). Fluids are stepped by :class:`IISPHStep`
    in an :class:`~psph.sph.integrator.EulerIntegrator`; the default kernel
    is the cubic spline.

    Parameters
    ----------
    fluids, solids
        Names of the fluid and solid arrays.
    dim
        Space dimension.
    rho0
        Reference density.
    nu
        Kinematic viscosity (0 or None: inviscid).
    gx, gy, gz
        Body force per unit mass.
    omega
        Relaxation of the Jacobi iterations (0.5).
    tolerance
        Convergence tolerance of the mean relative compression (0.01).
    debug
        Log the compression of each iteration.
    has_ghosts
        Accepted for PySPH's signature: psph refreshes the pressure-solve
        properties of periodic ghosts itself, so PySPH's ``UpdateGhostProps``
        and ``UpdateGhostPressure`` groups are not needed.

    Notes
    -----
    Command-line options: ``--omega``, ``--tolerance``, ``--[no-]iisph-debug``.
    """

    def __init__(self, fluids: Sequence[str], solids: Sequence[str], dim: int,
                 rho0: float, nu: float | None = 0.0, gx: float = 0.0, gy: float = 0.0,
                 gz: float = 0.0, omega: float = 0.5, tolerance: float = 1e-2,
                 debug: bool = False, has_ghosts: bool = False) -> None:
        self.rho0 = rho0
        self.nu = nu
        self.gx = gx
        self.gy = gy
        self.gz = gz
        self.omega = omega
        self.tolerance = tolerance
        self.debug = debug
        self.has_ghosts = has_ghosts
        super().__init__(fluids, solids, dim)

    def attributes_changed(self) -> None:
        """Check the parameters that are set."""
        self._check_arrays()
        self._check_numbers(positive=("rho0", "omega", "tolerance"), non_negative=("nu",),
                            any_sign=("gx", "gy", "gz"))

    def add_user_options(self, group: Any) -> None:
        group.add_argument("--omega", action="store", type=float, dest="omega",
                           default=None, help="relaxation of the Jacobi iterations")
        group.add_argument("--tolerance", action="store", type=float, dest="tolerance",
                           default=None, help="convergence tolerance of the pressure solve")
        add_bool_argument(group, "iisph-debug", dest="debug",
                          help="Log the convergence of the pressure iterations.",
                          default=None)

    def consume_user_options(self, options: Any) -> None:
        self._configure_from_options(options, ("omega", "tolerance", "debug"))

    def configure_solver(self, kernel: Any = None, integrator_cls: type | None = None,
                         extra_steppers: Mapping[str, Any] | None = None,
                         **kw: Any) -> None:
        """Create ``self.solver``: ``integrator_cls`` (default
        :class:`~psph.sph.integrator.EulerIntegrator`) with
        :class:`IISPHStep` on the fluids and the ``kernel`` (default
        ``CubicSpline(dim)``); other keywords go to the solver."""
        from ..base.kernels import CubicSpline
        from .integrator import EulerIntegrator

        self.attributes_changed()
        kernel = CubicSpline(dim=self.dim) if kernel is None else kernel
        cls = self._integrator_class(integrator_cls, EulerIntegrator)
        steppers = dict(extra_steppers or {})
        for name in self.fluids:
            steppers.setdefault(name, IISPHStep())
        self._make_solver(cls(**steppers), kernel, **kw)

    def get_equations(self) -> list[Group]:
        """The groups listed in the class docstring."""
        self.attributes_changed()
        fluids, solids = self.fluids, self.solids
        rho0 = float(self.rho0)
        nu = float(self.nu or 0.0)
        equations: list[Group] = []
        if solids:
            equations.append(Group([NumberDensity(dest=s, sources=[s]) for s in solids]))
        equations.append(Group([SummationDensity(dest=f, sources=fluids) for f in fluids],
                               real=False))
        if solids:
            equations.append(Group([SummationDensityBoundary(dest=f, sources=solids,
                                                             rho0=rho0) for f in fluids],
                                   real=False))
        advection: list[Any] = []
        for f in fluids:
            advection += [AdvectionAcceleration(dest=f, sources=None, gx=float(self.gx),
                                                gy=float(self.gy), gz=float(self.gz)),
                          ComputeDII(dest=f, sources=fluids)]
            if nu > 0.0:
                advection.append(ViscosityAcceleration(dest=f, sources=fluids, nu=nu))
            if solids:
                if nu > 0.0:
                    advection.append(ViscosityAccelerationBoundary(dest=f, sources=solids,
                                                                   nu=nu, rho0=rho0))
                advection.append(ComputeDIIBoundary(dest=f, sources=solids, rho0=rho0))
        equations.append(Group(advection, real=False))
        predicted: list[Any] = []
        for f in fluids:
            predicted += [ComputeRhoAdvection(dest=f, sources=fluids),
                          ComputeAII(dest=f, sources=fluids)]
            if solids:
                predicted += [ComputeRhoBoundary(dest=f, sources=solids, rho0=rho0),
                              ComputeAIIBoundary(dest=f, sources=solids, rho0=rho0)]
        equations.append(Group(predicted))
        solve: list[Any] = []
        for f in fluids:
            solve.append(PressureSolve(dest=f, sources=fluids, rho0=rho0,
                                       omega=float(self.omega),
                                       tolerance=float(self.tolerance),
                                       debug=bool(self.debug)))
            if solids:
                solve.append(PressureSolveBoundary(dest=f, sources=solids, rho0=rho0))
        equations.append(Group([Group([ComputeDIJPJ(dest=f, sources=fluids)
                                       for f in fluids]),
                                Group(solve)],
                               iterate=True, max_iterations=30, min_iterations=2))
        force: list[Any] = []
        for f in fluids:
            force.append(PressureForce(dest=f, sources=fluids))
            if solids:
                force.append(PressureForceBoundary(dest=f, sources=solids, rho0=rho0))
        equations.append(Group(force))
        return equations

    def scheme_properties(self, name: str) -> list[PropertySpec]:
        """The properties of :func:`psph.base.utils.get_particle_array_iisph`."""
        from ..base.utils import get_particle_array_iisph

        return list(get_particle_array_iisph(name="junk").properties)

    def setup_properties(self, particles: Sequence[ParticleArray], clean: bool = True
                         ) -> None:
        """Give every array the IISPH properties, the constant ``tmp_comp``
        and PySPH's output arrays (as PySPH, all arrays, fluid or not), and
        the fluids ``orig_idx`` with ``has_ghosts`` (as PySPH)."""
        from ..base.utils import get_particle_array_iisph

        dummy = get_particle_array_iisph(name="junk")
        for pa in particles:
            self._ensure_properties(pa, list(dummy.properties), clean)
            for c, v in dummy.constants.items():
                if c not in pa.constants:
                    pa.add_constant(c, v)
            pa.set_output_arrays(list(dummy.output_property_arrays))
        if self.has_ghosts:
            # PySPH's index of each ghost's original; psph does not need it,
            # but PySPH's scripts set it (taylor_green.py).
            for pa in particles:
                if pa.name in self.fluids and "orig_idx" not in pa.properties:
                    pa.add_property("orig_idx", type="int")
