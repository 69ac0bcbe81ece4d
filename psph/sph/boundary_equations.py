r"""Repulsive boundary forces: walls that push fluid particles away
(PySPH's ``pysph.sph.boundary_equations``).

Both act on a fluid (the destination) from a line or surface of boundary
particles (the sources) and add to the fluid's acceleration ``au, av, aw``.
They keep particles from passing a wall; they do not give the wall a
pressure (see :mod:`psph.sph.wc.transport_velocity` for walls that do).

>>> from psph.sph.boundary_equations import MonaghanKajtarBoundaryForce
>>> eq = MonaghanKajtarBoundaryForce("fluid", ["wall"], K=1.0, beta=2.0, h=0.1)

References
----------
.. [Monaghan2005] J. J. Monaghan, "Smoothed particle hydrodynamics", Rep.
   Prog. Phys. 68 (2005) 1703-1759, section 5.2 (the force of Monaghan &
   Kos 1999).
.. [MonaghanKajtar2009] J. J. Monaghan, J. B. Kajtar, "SPH particle boundary
   forces for arbitrary boundaries", Comput. Phys. Commun. 180 (2009)
   1811-1820.

The formulas as PySPH 1.0b2 evaluates them (including the form of the
boundary kernel) were read from its ``boundary_equations`` module.
"""

from __future__ import annotations

from math import fabs
from typing import Optional, Sequence, Union

from .equation import Equation

__all__ = ["MonaghanBoundaryForce", "MonaghanKajtarBoundaryForce", "wendland_quintic"]

# (typing's spelling: a module-level alias is evaluated at import, and
# ``X | Y`` of types needs Python 3.10; psph supports 3.9)
Sources = Optional[Union[Sequence[str], str]]


def wendland_quintic(rij=1.0, h=1.0):
    r"""The (unnormalised) boundary kernel of [MonaghanKajtar2009]_,
    :math:`W(q) = (1 + \tfrac52 q + 2q^2)(2 - q)^5` for :math:`q = r/h < 2`,
    else 0."""
    q = rij / h
    val = 0.0
    if q < 2.0:
        q1 = 2.0 - q
        val = (1.0 + 2.5 * q + 2.0 * q * q) * q1 * q1 * q1 * q1 * q1
    return val


class MonaghanBoundaryForce(Equation):
    r"""The boundary force of Monaghan & Kos [Monaghan2005]_, along each
    boundary particle's normal:

    .. math::

        \mathbf{a}_i \mathrel{+}= \sum_b \frac{m_b}{m_i + m_b}\,
        \Gamma\!\left(\frac{y}{h_i}\right) \chi(x)\,
        \frac{0.02\,c_i^2}{y}\,\hat{\mathbf{n}}_b, \qquad
        x = \mathbf{x}_{ib}\cdot\hat{\mathbf{t}}_b,\quad
        y = \mathbf{x}_{ib}\cdot\hat{\mathbf{n}}_b,

    with :math:`\chi(x) = 1 - |x|/\Delta p` for :math:`|x| \le \Delta p`
    (else 0) and :math:`\Gamma(q) = 2/3` on :math:`(0, 2/3]`,
    :math:`2q(1 - 3q/4)` on :math:`(2/3, 1]`, :math:`(2 - q)^2/2` on
    :math:`(1, 2]`, else 0. A particle on or behind the boundary line
    (:math:`y \le 0`) gets no force from it (PySPH divides by :math:`y = 0`
    there).

    The sources carry unit normals ``nx, ny, nz`` (into the fluid) and
    tangents ``tx, ty, tz``; the fluid its sound speed ``cs``.

    Parameters
    ----------
    deltap
        The boundary particles' spacing :math:`\Delta p`.
    """

    def __init__(self, dest: str, sources: Sources, deltap: float) -> None:
        if not deltap > 0:
            raise ValueError(f"MonaghanBoundaryForce: deltap must be positive, got {deltap!r}")
        self.deltap = float(deltap)
        super().__init__(dest, sources)

    def loop(self, d_idx, s_idx, d_m, s_m, d_cs, d_h, s_tx, s_ty, s_tz, s_nx, s_ny, s_nz,
             d_au, d_av, d_aw, XIJ):
        along = XIJ[0] * s_tx[s_idx] + XIJ[1] * s_ty[s_idx] + XIJ[2] * s_tz[s_idx]
        y = XIJ[0] * s_nx[s_idx] + XIJ[1] * s_ny[s_idx] + XIJ[2] * s_nz[s_idx]
        xabs = fabs(along)
        q = y / d_h[d_idx]
        gamma = 0.0
        if q > 0.0 and q <= 2.0 / 3.0:
            gamma = 2.0 / 3.0
        elif q > 2.0 / 3.0 and q <= 1.0:
            gamma = 2.0 * q * (1.0 - 0.75 * q)
        elif q > 1.0 and q <= 2.0:
            gamma = 0.5 * (2.0 - q) * (2.0 - q)
        force = 0.0
        if gamma > 0.0 and xabs <= self.deltap:
            cs = d_cs[d_idx]
            force = (s_m[s_idx] / (d_m[d_idx] + s_m[s_idx]) * gamma
                     * (1.0 - xabs / self.deltap) * 0.02 * cs * cs / y)
        d_au[d_idx] += force * s_nx[s_idx]
        d_av[d_idx] += force * s_ny[s_idx]
        d_aw[d_idx] += force * s_nz[s_idx]


class MonaghanKajtarBoundaryForce(Equation):
    r"""The boundary force of Monaghan & Kajtar [MonaghanKajtar2009]_, along
    the line between the particles:

    .. math::

        \mathbf{a}_i \mathrel{+}= \sum_b \frac{K}{\beta}\,
        \frac{W(r_{ib}/h)}{r_{ib}^2}\,\frac{2 m_b}{m_i + m_b}\,
        \mathbf{x}_{ib},

    :math:`W` the boundary kernel :func:`wendland_quintic`.

    Parameters
    ----------
    K
        The force's strength (of the order of :math:`g H` or :math:`c^2`).
    beta
        The ratio of the fluid's to the boundary particles' spacing.
    h
        The length of the boundary kernel (the force reaches :math:`2h`;
        the neighbour search must reach that far).
    """

    def __init__(self, dest: str, sources: Sources, K: float | None = None,
                 beta: float | None = None, h: float | None = None) -> None:
        for name, value in (("K", K), ("beta", beta), ("h", h)):
            if value is None or not value > 0:
                raise ValueError(f"MonaghanKajtarBoundaryForce: {name} must be given and "
                                 f"positive, got {value!r}")
        self.K = float(K)  # type: ignore[arg-type]
        self.beta = float(beta)  # type: ignore[arg-type]
        self.h = float(h)  # type: ignore[arg-type]
        super().__init__(dest, sources)

    def _get_helpers_(self):
        return [wendland_quintic]

    def loop(self, d_idx, s_idx, d_m, s_m, d_au, d_av, d_aw, RIJ, R2IJ, XIJ):
        force = 0.0
        if R2IJ > 1e-30:
            w = wendland_quintic(RIJ, self.h)
            force = self.K / self.beta * w / R2IJ * 2.0 * s_m[s_idx] / (d_m[d_idx]
                                                                         + s_m[s_idx])
        d_au[d_idx] += force * XIJ[0]
        d_av[d_idx] += force * XIJ[1]
        d_aw[d_idx] += force * XIJ[2]
