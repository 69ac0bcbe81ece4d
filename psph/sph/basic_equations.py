r"""Basic SPH equations, as in PySPH's ``pysph.sph.basic_equations``.

>>> from psph.sph.basic_equations import ContinuityEquation, XSPHCorrection

Notation used in the docstrings: :math:`i` is the destination particle,
:math:`j` a neighbour (source) particle, :math:`\mathbf{x}_{ij} = \mathbf{x}_i
- \mathbf{x}_j`, :math:`\mathbf{v}_{ij} = \mathbf{v}_i - \mathbf{v}_j`,
:math:`r_{ij} = |\mathbf{x}_{ij}|`, :math:`h_{ij} = (h_i + h_j)/2`,
:math:`\bar\rho_{ij} = (\rho_i + \rho_j)/2`, :math:`W_{ij} = W(r_{ij}, h_{ij})`
and :math:`\nabla_i W_{ij}` its gradient with respect to :math:`\mathbf{x}_i`.
Sums over :math:`j` include :math:`j = i` when the source is the destination
array (the self term of :math:`W` counts, the self gradient is zero).

References
----------
.. [Monaghan1992] J. J. Monaghan, "Smoothed particle hydrodynamics",
   Annu. Rev. Astron. Astrophys. 30 (1992) 543-574.
.. [Monaghan1989] J. J. Monaghan, "On the problem of penetration in particle
   methods", J. Comput. Phys. 82 (1989) 1-15.
.. [Monaghan2005] J. J. Monaghan, "Smoothed particle hydrodynamics",
   Rep. Prog. Phys. 68 (2005) 1703-1759.
"""

from __future__ import annotations

from typing import Sequence, Union

from .equation import Equation
from .pair_helpers import monaghan_pi

__all__ = [
    "SummationDensity", "ContinuityEquation", "IsothermalEOS", "BodyForce",
    "MonaghanArtificialViscosity", "XSPHCorrection", "XSPHCorrectionForLeapFrog",
]

Sources = Union[Sequence[str], str, None]


class SummationDensity(Equation):
    r"""Density by kernel summation [Monaghan1992]_.

    .. math::

        \rho_i = \sum_j m_j W_{ij}

    Writes ``rho`` (zeroed in ``initialize``); reads ``m`` of the sources.
    """

    def initialize(self, d_idx, d_rho):
        d_rho[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_rho, s_m, WIJ):
        d_rho[d_idx] += s_m[s_idx] * WIJ


class ContinuityEquation(Equation):
    r"""Rate of change of density from the continuity equation
    [Monaghan1992]_, [Monaghan2005]_.

    .. math::

        \frac{d\rho_i}{dt} = \sum_j m_j\, \mathbf{v}_{ij} \cdot \nabla_i W_{ij}

    Writes ``arho`` (zeroed in ``initialize``).
    """

    def initialize(self, d_idx, d_arho):
        d_arho[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_arho, s_m, DWIJ, VIJ):
        vijdotdwij = DWIJ[0] * VIJ[0] + DWIJ[1] * VIJ[1] + DWIJ[2] * VIJ[2]
        d_arho[d_idx] += s_m[s_idx] * vijdotdwij

    def loop_pair(self, d_idx, s_idx, d_arho, s_arho, d_m, s_m, DWIJ, VIJ):
        # v_ji . grad_j W_ji = v_ij . grad_i W_ij: one product for both.
        vijdotdwij = DWIJ[0] * VIJ[0] + DWIJ[1] * VIJ[1] + DWIJ[2] * VIJ[2]
        d_arho[d_idx] += s_m[s_idx] * vijdotdwij
        s_arho[s_idx] += d_m[d_idx] * vijdotdwij


class IsothermalEOS(Equation):
    r"""Isothermal (linear) equation of state.

    .. math::

        p_i = p_0 + c_0^2 (\rho_i - \rho_0)

    Parameters
    ----------
    dest, sources
        Destination array; ``sources`` is unused (pass None).
    rho0
        Reference density :math:`\rho_0`.
    c0
        Speed of sound :math:`c_0`.
    p0
        Background pressure :math:`p_0`.
    """

    def __init__(self, dest: str, sources: Sources, rho0: float, c0: float,
                 p0: float) -> None:
        self.rho0 = float(rho0)
        self.c0 = float(c0)
        self.c02 = self.c0 * self.c0
        self.p0 = float(p0)
        super().__init__(dest, sources)

    def loop(self, d_idx, d_rho, d_p):
        d_p[d_idx] = self.p0 + self.c02 * (d_rho[d_idx] - self.rho0)


class BodyForce(Equation):
    r"""A constant body force per unit mass.

    .. math::

        \frac{d\mathbf{v}_i}{dt} = \mathbf{f}

    ``initialize`` zeroes ``au, av, aw`` and the loop (which has no
    neighbours) adds :math:`(f_x, f_y, f_z)`, so put it first among the
    equations of a group that write the accelerations, or alone.

    Parameters
    ----------
    dest, sources
        Destination array; ``sources`` is unused (pass None).
    fx, fy, fz
        The force per unit mass.
    """

    def __init__(self, dest: str, sources: Sources = None, fx: float = 0.0,
                 fy: float = 0.0, fz: float = 0.0) -> None:
        self.fx = float(fx)
        self.fy = float(fy)
        self.fz = float(fz)
        super().__init__(dest, sources)

    def initialize(self, d_idx, d_au, d_av, d_aw):
        d_au[d_idx] = 0.0
        d_av[d_idx] = 0.0
        d_aw[d_idx] = 0.0

    def loop(self, d_idx, d_au, d_av, d_aw):
        d_au[d_idx] += self.fx
        d_av[d_idx] += self.fy
        d_aw[d_idx] += self.fz


class MonaghanArtificialViscosity(Equation):
    r"""The artificial viscosity of Monaghan [Monaghan1992]_ alone.

    .. math::

        \frac{d\mathbf{v}_i}{dt} = -\sum_j m_j \Pi_{ij} \nabla_i W_{ij},
        \qquad
        \Pi_{ij} = \begin{cases}
            \dfrac{-\alpha \bar c_{ij} \mu_{ij} + \beta \mu_{ij}^2}{\bar\rho_{ij}},
                & \mathbf{v}_{ij}\cdot\mathbf{x}_{ij} < 0, \\
            0, & \text{otherwise},
        \end{cases}

    with :math:`\mu_{ij} = h_{ij}\, \mathbf{v}_{ij}\cdot\mathbf{x}_{ij} /
    (r_{ij}^2 + \eta^2)`, :math:`\eta^2 = 0.01 h_{ij}^2` and
    :math:`\bar c_{ij} = (c_i + c_j)/2` from the particles' sound speeds
    ``cs``. ``initialize`` zeroes ``au, av, aw``.

    Parameters
    ----------
    dest, sources
        Destination and source arrays.
    alpha, beta
        The linear and quadratic viscosity coefficients.
    """

    def __init__(self, dest: str, sources: Sources, alpha: float = 1.0,
                 beta: float = 1.0) -> None:
        self.alpha = float(alpha)
        self.beta = float(beta)
        super().__init__(dest, sources)

    def initialize(self, d_idx, d_au, d_av, d_aw):
        d_au[d_idx] = 0.0
        d_av[d_idx] = 0.0
        d_aw[d_idx] = 0.0

    def _get_helpers_(self):
        return [monaghan_pi]

    def loop(self, d_idx, s_idx, d_cs, d_au, d_av, d_aw, s_m, s_cs,
             VIJ, XIJ, HIJ, R2IJ, RHOIJ1, EPS, DWIJ):
        vijdotxij = VIJ[0] * XIJ[0] + VIJ[1] * XIJ[1] + VIJ[2] * XIJ[2]
        piij = monaghan_pi(vijdotxij, 0.5 * (d_cs[d_idx] + s_cs[s_idx]), HIJ, R2IJ, EPS,
                           self.alpha, self.beta, RHOIJ1)
        tmp = -s_m[s_idx] * piij
        d_au[d_idx] += tmp * DWIJ[0]
        d_av[d_idx] += tmp * DWIJ[1]
        d_aw[d_idx] += tmp * DWIJ[2]


class XSPHCorrectionForLeapFrog(Equation):
    r"""The XSPH correction alone, without the velocity [Monaghan1989]_.

    .. math::

        \Delta\dot{\mathbf{x}}_i = -\epsilon \sum_j
        \frac{m_j}{\bar\rho_{ij}}\, \mathbf{v}_{ij} W_{ij}

    Writes ``ax, ay, az`` (zeroed in ``initialize``), for integrators that add
    the velocity themselves.

    Parameters
    ----------
    dest, sources
        Destination and source arrays (usually the fluid only).
    eps
        The XSPH coefficient :math:`\epsilon`.
    """

    def __init__(self, dest: str, sources: Sources, eps: float = 0.5) -> None:
        self.eps = float(eps)
        super().__init__(dest, sources)

    def initialize(self, d_idx, d_ax, d_ay, d_az):
        d_ax[d_idx] = 0.0
        d_ay[d_idx] = 0.0
        d_az[d_idx] = 0.0

    def loop(self, d_idx, s_idx, s_m, d_ax, d_ay, d_az, WIJ, RHOIJ1, VIJ):
        tmp = -self.eps * s_m[s_idx] * WIJ * RHOIJ1
        d_ax[d_idx] += tmp * VIJ[0]
        d_ay[d_idx] += tmp * VIJ[1]
        d_az[d_idx] += tmp * VIJ[2]

    def loop_pair(self, d_idx, s_idx, d_m, s_m, d_ax, d_ay, d_az, s_ax, s_ay, s_az, WIJ,
                  RHOIJ1, VIJ):
        # W and the mean density are symmetric, v_ji = -v_ij (each side's
        # factor computed as loop computes it, so the sums are loop's).
        tmpi = -self.eps * s_m[s_idx] * WIJ * RHOIJ1
        tmpj = -self.eps * d_m[d_idx] * WIJ * RHOIJ1
        d_ax[d_idx] += tmpi * VIJ[0]
        d_ay[d_idx] += tmpi * VIJ[1]
        d_az[d_idx] += tmpi * VIJ[2]
        s_ax[s_idx] -= tmpj * VIJ[0]
        s_ay[s_idx] -= tmpj * VIJ[1]
        s_az[s_idx] -= tmpj * VIJ[2]


class XSPHCorrection(XSPHCorrectionForLeapFrog):
    r"""The XSPH velocity correction of Monaghan [Monaghan1989]_.

    .. math::

        \frac{d\mathbf{x}_i}{dt} = \mathbf{v}_i - \epsilon \sum_j
        \frac{m_j}{\bar\rho_{ij}}\, \mathbf{v}_{ij} W_{ij}

    Writes the position rates ``ax, ay, az``: zeroed in ``initialize``, the
    correction accumulated in ``loop`` and the velocity added in
    ``post_loop``.

    Parameters
    ----------
    dest, sources
        Destination and source arrays (usually the fluid only).
    eps
        The XSPH coefficient :math:`\epsilon`.
    """

    def post_loop(self, d_idx, d_ax, d_ay, d_az, d_u, d_v, d_w):
        d_ax[d_idx] += d_u[d_idx]
        d_ay[d_idx] += d_v[d_idx]
        d_az[d_idx] += d_w[d_idx]
