r"""Density diffusion terms for the continuity equation of WCSPH.

>>> from psph.sph.wc.density_diffusion import DensityDiffusion

These equations add a diffusive term :math:`D_i` to ``arho`` (they have no
``initialize``): put them after a
:class:`~psph.sph.basic_equations.ContinuityEquation` of the same destination
in the same group. With :math:`\mathbf{x}_{ij} = \mathbf{x}_i - \mathbf{x}_j`,
:math:`h_{ij} = (h_i + h_j)/2`, :math:`V_j = m_j/\rho_j` and :math:`\eta^2 =
0.01 h_{ij}^2` (the precomputed ``EPS``, which keeps the self pair finite) they
all have the form

.. math::

    D_i = \delta\, h_{ij}\, c_0 \sum_j \boldsymbol{\psi}_{ij} \cdot
    \nabla_i W_{ij}\, V_j .

The delta-SPH form of Antuono et al. [Antuono2010]_, with renormalised
density gradients in :math:`\boldsymbol{\psi}_{ij}`, is
:class:`psph.sph.wc.basic.ContinuityEquationDeltaSPH`.

References
----------
.. [MolteniColagrossi2009] D. Molteni and A. Colagrossi, "A simple procedure
   to improve the pressure evaluation in hydrodynamic context using the
   SPH", Comput. Phys. Commun. 180 (2009) 861-872.
.. [Antuono2010] M. Antuono, A. Colagrossi, S. Marrone and D. Molteni,
   "Free-surface flows solved by means of SPH schemes with numerical
   diffusive terms", Comput. Phys. Commun. 181 (2010) 532-549.
.. [Antuono2012] M. Antuono, A. Colagrossi and S. Marrone, "Numerical
   diffusive terms in weakly-compressible SPH schemes", Comput. Phys.
   Commun. 183 (2012) 2570-2580.
.. [Fourtakas2019] G. Fourtakas, J. M. Dominguez, R. Vacondio and
   B. D. Rogers, "Local uniform stencil (LUST) boundary condition for
   arbitrary 3-D boundaries in parallel smoothed particle hydrodynamics
   (SPH) models", Comput. Fluids 190 (2019) 346-361.
"""

from __future__ import annotations

from math import pow
from typing import Sequence, Union

from ..equation import Equation

__all__ = ["DensityDiffusion", "DensityDiffusionFourtakas"]

Sources = Union[Sequence[str], str, None]


def _positive(owner: str, name: str, value: float) -> float:
    v = float(value)
    if not v > 0.0:
        raise ValueError(f"{owner}: {name} must be positive, got {value!r}")
    return v


class DensityDiffusion(Equation):
    r"""The density diffusion term of Molteni and Colagrossi
    [MolteniColagrossi2009]_.

    .. math::

        \frac{d\rho_i}{dt} \mathrel{+}= \delta\, h_{ij}\, c_0 \sum_j
        \boldsymbol{\psi}_{ij}\cdot\nabla_i W_{ij}\, \frac{m_j}{\rho_j},
        \qquad
        \boldsymbol{\psi}_{ij} = 2 (\rho_i - \rho_j)
        \frac{\mathbf{x}_{ij}}{r_{ij}^2 + \eta^2}

    (:math:`\mathbf{x}_{ij} = \mathbf{x}_i - \mathbf{x}_j`, so a denser
    neighbour raises :math:`\rho_i`). It diffuses any density difference,
    also the hydrostatic one of a still tank, which is then balanced by a
    small spurious flow; :class:`DensityDiffusionFourtakas` removes that.

    Parameters
    ----------
    dest, sources
        Destination and source arrays (usually fluid <- fluid).
    c0
        Reference speed of sound.
    delta
        The diffusion coefficient :math:`\delta` (0.1 is usual).
    """

    def __init__(self, dest: str, sources: Sources, c0: float, delta: float = 0.1) -> None:
        self.c0 = _positive(self.__class__.__name__, "c0", c0)
        self.delta = float(delta)
        super().__init__(dest, sources)

    def loop(self, d_idx, s_idx, d_arho, d_rho, s_m, s_rho, DWIJ, XIJ, R2IJ, HIJ, EPS):
        xijdotdwij = XIJ[0] * DWIJ[0] + XIJ[1] * DWIJ[1] + XIJ[2] * DWIJ[2]
        # One division for 1/(r^2 + eta^2) and the volume m_j/rho_j together.
        d_arho[d_idx] += (2.0 * self.delta * HIJ * self.c0 * (d_rho[d_idx] - s_rho[s_idx])
                          * xijdotdwij * s_m[s_idx] / (s_rho[s_idx] * (R2IJ + EPS)))

    def loop_pair(self, d_idx, s_idx, d_arho, s_arho, d_m, s_m, d_rho, s_rho, DWIJ, XIJ,
                  R2IJ, HIJ, EPS):
        # psi_ji . grad_j W_ji = -psi_ij . grad_i W_ij. Each side's term is
        # computed as loop computes it (sharing one division would differ from
        # loop by round-off).
        xijdotdwij = XIJ[0] * DWIJ[0] + XIJ[1] * DWIJ[1] + XIJ[2] * DWIJ[2]
        common = 2.0 * self.delta * HIJ * self.c0 * (d_rho[d_idx] - s_rho[s_idx]) * xijdotdwij
        d_arho[d_idx] += common * s_m[s_idx] / (s_rho[s_idx] * (R2IJ + EPS))
        s_arho[s_idx] -= common * d_m[d_idx] / (d_rho[d_idx] * (R2IJ + EPS))


class DensityDiffusionFourtakas(Equation):
    r"""Density diffusion with the hydrostatic correction of Fourtakas et al.
    [Fourtakas2019]_.

    The Molteni-Colagrossi term of :class:`DensityDiffusion` with the
    hydrostatic part of the density difference taken out, so that a fluid at
    rest under gravity is not diffused:

    .. math::

        \frac{d\rho_i}{dt} \mathrel{+}= \delta\, h_{ij}\, c_0 \sum_j
        \boldsymbol{\psi}_{ij}\cdot\nabla_i W_{ij}\, \frac{m_j}{\rho_j},
        \qquad
        \boldsymbol{\psi}_{ij} = -2 \left[(\rho_j - \rho_i) - \rho^H_{ji}\right]
        \frac{\mathbf{x}_{ij}}{r_{ij}^2 + \eta^2},

    where :math:`\rho^H_{ji}` is the density difference of a hydrostatic
    fluid between :math:`j` and :math:`i` for the Tait equation of state
    (:math:`p_j - p_i = \rho_0\, \mathbf{g}\cdot\mathbf{x}_{ji}`, :math:`i` at
    :math:`\rho_0`, :math:`B = \rho_0 c_0^2/\gamma`):

    .. math::

        \rho^H_{ji} = \rho_0 \left[\left(1 - \frac{\gamma\, \mathbf{g} \cdot
        \mathbf{x}_{ij}}{c_0^2}\right)^{1/\gamma} - 1\right] .

    (The term needs :math:`\gamma |\mathbf{g}| r_{ij} < c_0^2`, true of any
    weakly compressible set-up.) As in Fourtakas et al. the hydrostatic
    difference is referred to :math:`\rho_0` at particle :math:`i`, so the
    pair sum is not exactly antisymmetric (the departure is of order
    :math:`(\gamma g r/c_0^2)^2`), and in a tank whose density varies by a
    fraction :math:`\epsilon` a residual of about :math:`(\gamma - 1)\epsilon`
    of the uncorrected term is left (6 % for :math:`c_0 = 10\sqrt{gH}`).

    With ``local_reference=True`` (a psph extension) the difference is
    referred to the density of particle :math:`i` instead, which is exact for
    the Tait state :math:`p = \rho_0\, \mathbf{g}\cdot(\mathbf{x} -
    \mathbf{x}_s)` of a still tank:

    .. math::

        \rho^H_{ji} = \rho_i \left[\left(1 - \frac{\gamma\, \mathbf{g} \cdot
        \mathbf{x}_{ij}}{c_0^2\, (\rho_i/\rho_0)^{\gamma}}\right)^{1/\gamma}
        - 1\right] .

    Parameters
    ----------
    dest, sources
        Destination and source arrays (usually fluid <- fluid).
    c0
        Reference speed of sound.
    rho0
        Reference density.
    delta
        The diffusion coefficient :math:`\delta`.
    gamma
        The Tait exponent.
    gx, gy, gz
        Gravity, as given to the momentum equation.
    local_reference
        Refer the hydrostatic difference to :math:`\rho_i` (exact for a
        still tank) instead of :math:`\rho_0` (Fourtakas et al.).
    """

    def __init__(self, dest: str, sources: Sources, c0: float, rho0: float,
                 delta: float = 0.1, gamma: float = 7.0, gx: float = 0.0, gy: float = 0.0,
                 gz: float = 0.0, local_reference: bool = False) -> None:
        name = self.__class__.__name__
        self.c0 = _positive(name, "c0", c0)
        self.rho0 = _positive(name, "rho0", rho0)
        self.rho01 = 1.0 / self.rho0
        self.delta = float(delta)
        self.gamma = _positive(name, "gamma", gamma)
        self.gamma_inv = 1.0 / self.gamma
        self.gx = float(gx)
        self.gy = float(gy)
        self.gz = float(gz)
        # gamma/c0^2, the factor of g.x_ij in the hydrostatic density ratio.
        self.hfac = self.gamma / (self.c0 * self.c0)
        self.local_reference = bool(local_reference)
        super().__init__(dest, sources)

    def loop(self, d_idx, s_idx, d_arho, d_rho, s_m, s_rho, DWIJ, XIJ, R2IJ, HIJ, EPS):
        gdotxij = self.gx * XIJ[0] + self.gy * XIJ[1] + self.gz * XIJ[2]
        if self.local_reference:
            ratio = pow(d_rho[d_idx] * self.rho01, self.gamma)
            rhoh = d_rho[d_idx] * (pow(1.0 - self.hfac * gdotxij / ratio, self.gamma_inv)
                                   - 1.0)
        else:
            rhoh = self.rho0 * (pow(1.0 - self.hfac * gdotxij, self.gamma_inv) - 1.0)
        drho = (s_rho[s_idx] - d_rho[d_idx]) - rhoh
        xijdotdwij = XIJ[0] * DWIJ[0] + XIJ[1] * DWIJ[1] + XIJ[2] * DWIJ[2]
        psidotdwij = -2.0 * drho * xijdotdwij / (R2IJ + EPS)
        d_arho[d_idx] += self.delta * HIJ * self.c0 * psidotdwij * s_m[s_idx] / s_rho[s_idx]
