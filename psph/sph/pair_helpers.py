"""Helper functions for equation methods (listed in an equation's
``_get_helpers_``): :func:`pair_vector` for ``loop_all`` methods, which walk
the neighbour list ``NBRS`` themselves and so compute the pair quantities that
``loop`` gets as precomputed symbols; :func:`monaghan_pi` and
:func:`tensile_term`, the pair terms that a ``loop`` and its ``loop_pair``
share.

>>> from psph.sph.pair_helpers import pair_vector
>>> xij = [0.0, 0.0, 0.0]
>>> pair_vector([1.0], [2.0], [0.0], 0, [0.0], [0.0], [0.0], 0, 2, xij)
2.23606797749979
"""

from __future__ import annotations

from math import fabs, sqrt

__all__ = ["monaghan_pi", "pair_vector", "tensile_term"]


def pair_vector(d_x=[0.0], d_y=[0.0], d_z=[0.0], d_idx=0,  # noqa: B006
                s_x=[0.0], s_y=[0.0], s_z=[0.0], s_idx=0, dim=3,  # noqa: B006
                xij=[0.0, 0.0, 0.0]):  # noqa: B006
    r"""Write :math:`\mathbf{x}_{ij} = \mathbf{x}_i - \mathbf{x}_j` (its first
    ``dim`` components; the others 0) into ``xij`` and return
    :math:`r_{ij} = |\mathbf{x}_{ij}|`."""
    xij[0] = d_x[d_idx] - s_x[s_idx]
    xij[1] = 0.0
    xij[2] = 0.0
    if dim > 1:
        xij[1] = d_y[d_idx] - s_y[s_idx]
    if dim > 2:
        xij[2] = d_z[d_idx] - s_z[s_idx]
    return sqrt(xij[0] * xij[0] + xij[1] * xij[1] + xij[2] * xij[2])


def monaghan_pi(vijdotxij=0.0, cij=0.0, hij=0.0, r2ij=0.0, eps=0.0, alpha=0.0, beta=0.0,
                rhoij1=0.0):
    r"""Monaghan's artificial viscosity [Monaghan1992]_

    .. math::

        \Pi_{ij} = \frac{-\alpha \bar c_{ij} \mu_{ij} + \beta \mu_{ij}^2}
                         {\bar\rho_{ij}}, \qquad
        \mu_{ij} = \frac{h_{ij}\, \mathbf{v}_{ij}\cdot\mathbf{x}_{ij}}
                         {r_{ij}^2 + \eta^2}

    for approaching particles (:math:`\mathbf{v}_{ij}\cdot\mathbf{x}_{ij} < 0`),
    else 0; ``rhoij1`` is :math:`1/\bar\rho_{ij}`, ``eps`` :math:`\eta^2`.
    Symmetric in i and j."""
    piij = 0.0
    if vijdotxij < 0.0:
        muij = hij * vijdotxij / (r2ij + eps)
        piij = (-alpha * cij * muij + beta * muij * muij) * rhoij1
    return piij


def tensile_term(pi=0.0, pri=0.0, pj=0.0, prj=0.0, fij=0.0):
    r"""Monaghan's (2000) tensile correction :math:`(R_i + R_j) f_{ij}^4`,
    with ``pri`` :math:`= p_i/\rho_i^2` (``prj`` alike) and

    .. math::

        R_i = \begin{cases} 0.01\, p_i/\rho_i^2, & p_i > 0, \\
                            0.2\, |p_i|/\rho_i^2, & p_i \le 0. \end{cases}
    """
    ri = 0.01 * pri if pi > 0.0 else 0.2 * fabs(pri)
    rj = 0.01 * prj if pj > 0.0 else 0.2 * fabs(prj)
    fij2 = fij * fij
    return (ri + rj) * fij2 * fij2
