r"""The transport-velocity formulation (TVF) of Adami, Hu & Adams (2013).

>>> from psph.sph.wc.transport_velocity import (SummationDensity, StateEquation,
...     MomentumEquationPressureGradient, MomentumEquationViscosity,
...     MomentumEquationArtificialStress, SolidWallPressureBC, SetWallVelocity,
...     SolidWallNoSlipBC)

Weakly compressible SPH with a constant *background pressure* :math:`p_b`
that keeps the particles evenly spread: particles move with a transport
velocity :math:`\tilde{\mathbf{u}}` that differs from the momentum velocity
:math:`\mathbf{u}` by the acceleration of :math:`p_b`, and the momentum
equation gets the artificial stress :math:`\mathbf{A} = \rho\,\mathbf{u}
\otimes(\tilde{\mathbf{u}} - \mathbf{u})` that this difference causes. The
time step is :class:`psph.sph.integrator_step.TransportVelocityStep` with
:class:`psph.sph.integrator.PECTransportIntegrator` (kick-drift-kick).

Notation: :math:`i` is the destination particle, :math:`j` a neighbour,
:math:`\mathbf{x}_{ij} = \mathbf{x}_i - \mathbf{x}_j`, :math:`r_{ij} =
|\mathbf{x}_{ij}|`, :math:`\mathbf{u}_{ij} = \mathbf{u}_i - \mathbf{u}_j`,
:math:`W_{ij} = W(r_{ij}, h_{ij})`, :math:`\nabla_i W_{ij}` its gradient
with respect to :math:`\mathbf{x}_i`, and the particle volume
:math:`V_i = 1/\sum_j W_{ij}`. Property ``V`` holds the *number density*
:math:`\sum_j W_{ij}` (the inverse of the volume), as in PySPH.

References
----------
.. [Adami2013] S. Adami, X. Y. Hu, N. A. Adams, "A transport-velocity
   formulation for smoothed particle hydrodynamics", J. Comput. Phys. 241
   (2013) 292-307.
.. [Morris1997] J. P. Morris, P. J. Fox, Y. Zhu, "Modeling low Reynolds
   number incompressible flows using SPH", J. Comput. Phys. 136 (1997)
   214-226.
.. [Hu2006] X. Y. Hu, N. A. Adams, "A multi-phase SPH method for
   macroscopic and mesoscopic flows", J. Comput. Phys. 213 (2006) 844-861.
.. [Adami2012] S. Adami, X. Y. Hu, N. A. Adams, "A generalized wall
   boundary condition for smoothed particle hydrodynamics", J. Comput. Phys.
   231 (2012) 7057-7075.

Solid walls (the generalised wall boundary of [Adami2012]_) are the
equations :class:`SetWallVelocity` or :class:`SetFreeSlipWallVelocity` and
:class:`SolidWallPressureBC` on the wall particles (sources: the fluids),
then :class:`SolidWallNoSlipBC` and :class:`SolidWallArtificialViscosity` on
the fluid (sources: the walls) for the viscous terms. In a time step:

1. after the fluid's equation of state (``TaitEOS`` or
   :class:`StateEquation`), and in a group of its own (both accumulate the
   Shepard sum ``wij``), ``SetWallVelocity(dest=wall, sources=fluids)``;
2. in the next group ``SolidWallPressureBC(dest=wall, sources=fluids)``,
   which writes the wall's ``p`` and ``rho``;
3. with the momentum equation, the wall among its sources (the pressure
   force), and ``SolidWallNoSlipBC`` (laminar viscosity) or
   ``SolidWallArtificialViscosity`` (Monaghan's) from the walls' ghost
   velocities ``ug, vg, wg``; after them, optionally, the safety net
   :class:`SolidWallRepulsion` (it acts only on a fluid particle past a
   wall's face).

Wall particles need ``p, rho, m, wij, uf, vf, wf, ug, vg, wg`` and their
own acceleration ``au, av, aw`` (zero for a wall at rest), free-slip walls
also the unit normal ``normal`` (stride 3) pointing into the fluid.
"""

from __future__ import annotations

from math import pi, pow, sin
from typing import Optional, Sequence, Union

from ..equation import Equation

__all__ = [
    "SummationDensity", "VolumeSummation", "VolumeFromMassDensity", "ContinuityEquation",
    "ContinuitySolid", "StateEquation", "MomentumEquationPressureGradient",
    "MomentumEquationViscosity", "MomentumEquationArtificialViscosity",
    "MomentumEquationArtificialStress", "SolidWallPressureBC", "SetWallVelocity",
    "SetFreeSlipWallVelocity", "SolidWallNoSlipBC", "SolidWallArtificialViscosity",
    "ClampWallPressure", "SolidWallRepulsion",
]

# (typing's spelling: a module-level alias is evaluated at import, and
# ``X | Y`` of types needs Python 3.10; psph supports 3.9)
Sources = Optional[Union[Sequence[str], str]]


class SummationDensity(Equation):
    r"""Density and number density by kernel summation [Adami2013]_ (eq. 8),
    [Hu2006]_.

    .. math::

        \rho_i = m_i \sum_j W_{ij}, \qquad
        \mathcal{V}_i^{-1} = \sum_j W_{ij}

    The density is the particle's own mass times its number density, so
    that it depends on the particle distribution only (a uniform lattice of
    equal masses has a uniform density). Writes ``rho`` and ``V`` (the number
    density).
    """

    def initialize(self, d_idx, d_rho, d_V):
        d_rho[d_idx] = 0.0
        d_V[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_V, WIJ):
        d_V[d_idx] += WIJ

    def post_loop(self, d_idx, d_rho, d_V, d_m):
        d_rho[d_idx] = d_m[d_idx] * d_V[d_idx]


class VolumeSummation(Equation):
    r"""Number density by kernel summation [Adami2013]_:

    .. math::

        \mathcal{V}_i^{-1} = \sum_j W_{ij}

    Writes ``V``.
    """

    def initialize(self, d_idx, d_V):
        d_V[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_V, WIJ):
        d_V[d_idx] += WIJ


class VolumeFromMassDensity(Equation):
    r"""Number density from the mass density (PySPH's name):

    .. math::

        \mathcal{V}_i^{-1} = \frac{\rho_i}{m_i}

    Writes ``V``; for arrays whose density evolves by a continuity equation.
    """

    def loop(self, d_idx, d_V, d_rho, d_m):
        d_V[d_idx] = d_rho[d_idx] / d_m[d_idx]


class ContinuityEquation(Equation):
    r"""Continuity equation of the generalised wall scheme [Adami2012]_ (eq. 6):

    .. math::

        \frac{d\rho_i}{dt} = \rho_i \sum_j \frac{m_j}{\rho_j}\,
            \mathbf{u}_{ij}\cdot\nabla_i W_{ij}

    Zeroes ``arho`` in ``initialize``. For the fluid's wall neighbours use
    :class:`ContinuitySolid`, which takes the walls' ghost velocity.
    """

    def initialize(self, d_idx, d_arho):
        d_arho[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_arho, d_rho, s_m, s_rho, VIJ, DWIJ):
        udotdw = VIJ[0] * DWIJ[0] + VIJ[1] * DWIJ[1] + VIJ[2] * DWIJ[2]
        d_arho[d_idx] += d_rho[d_idx] * s_m[s_idx] / s_rho[s_idx] * udotdw


class ContinuitySolid(Equation):
    r"""The walls' part of the continuity equation [Adami2012]_, with the
    walls' ghost velocity :math:`\mathbf{u}^g_w` (``ug, vg, wg``, from
    :class:`SetWallVelocity`) in place of their velocity:

    .. math::

        \frac{d\rho_i}{dt} \mathrel{+}= \rho_i \sum_w \frac{m_w}{\rho_w}
            \left(\mathbf{u}_i - \mathbf{u}^g_w\right)\cdot\nabla_i W_{iw}

    Adds to ``arho`` (put it after :class:`ContinuityEquation`, which zeroes
    it).
    """

    def loop(self, d_idx, s_idx, d_arho, d_rho, d_u, d_v, d_w, s_m, s_rho, s_ug, s_vg,
             s_wg, DWIJ):
        udotdw = ((d_u[d_idx] - s_ug[s_idx]) * DWIJ[0] + (d_v[d_idx] - s_vg[s_idx]) * DWIJ[1]
                  + (d_w[d_idx] - s_wg[s_idx]) * DWIJ[2])
        d_arho[d_idx] += d_rho[d_idx] * s_m[s_idx] / s_rho[s_idx] * udotdw


class StateEquation(Equation):
    r"""The equation of state of [Adami2013]_ (eq. 7):

    .. math::

        p_i = p_0 \left[\left(\frac{\rho_i}{\rho_0}\right)^{b} - 1\right]

    with :math:`p_0 = \rho_0 c_0^2 / b` for speed of sound :math:`c_0`
    (the paper uses :math:`b = 1`, linear in the density).

    Parameters
    ----------
    dest, sources
        Destination array; ``sources`` is unused (pass None).
    p0
        Reference pressure :math:`p_0`.
    rho0
        Reference density :math:`\rho_0`.
    b
        Exponent (1 by default; 7 gives Tait's equation).
    """

    def __init__(self, dest: str, sources: Sources, p0: float, rho0: float,
                 b: float = 1.0) -> None:
        self.p0 = float(p0)
        self.rho0 = float(rho0)
        self.b = float(b)
        super().__init__(dest, sources)

    def loop(self, d_idx, d_rho, d_p):
        # From rho0 itself (no cached inverse): PySPH scripts change
        # ``eq.rho0`` after construction (rayleigh_taylor.py does).
        d_p[d_idx] = self.p0 * (pow(d_rho[d_idx] / self.rho0, self.b) - 1.0)


class MomentumEquationPressureGradient(Equation):
    r"""Pressure gradient and background-pressure acceleration [Adami2013]_
    (eqs. 5, 13).

    .. math::

        \frac{d\mathbf{u}_i}{dt} = -\frac{1}{m_i}\sum_j
            \left(\mathcal{V}_i^2 + \mathcal{V}_j^2\right) \tilde{p}_{ij}\,
            \nabla_i W_{ij} + \mathbf{g}, \qquad
        \tilde{p}_{ij} = \frac{\rho_j p_i + \rho_i p_j}{\rho_i + \rho_j},

    .. math::

        \frac{d\tilde{\mathbf{u}}_i}{dt} - \frac{d\mathbf{u}_i}{dt} =
            -\frac{p_b}{m_i}\sum_j
            \left(\mathcal{V}_i^2 + \mathcal{V}_j^2\right) \nabla_i W_{ij},

    with :math:`\mathcal{V} = 1/\sum W` from the property ``V`` (the number
    density, see :class:`SummationDensity`). The second line, ``auhat``, is
    what the background pressure :math:`p_b` adds to the transport velocity
    (it vanishes for an even particle distribution).

    Parameters
    ----------
    dest, sources
        Destination and source arrays.
    pb
        Background pressure :math:`p_b` (the paper takes the reference
        pressure :math:`p_0 = \rho_0 c_0^2`).
    gx, gy, gz
        Body force per unit mass :math:`\mathbf{g}`.
    tdamp
        If positive, the body force is ramped up over :math:`0 \le t \le
        t_{damp}` as :math:`\frac12(\sin(\pi(t/t_{damp} - \frac12)) + 1)`.

    Notes
    -----
    Zeroes ``au, av, aw`` and ``auhat, avhat, awhat`` in ``initialize``; put
    it before the other momentum terms of its group.
    """

    def __init__(self, dest: str, sources: Sources, pb: float, gx: float = 0.0,
                 gy: float = 0.0, gz: float = 0.0, tdamp: float = 0.0) -> None:
        self.pb = float(pb)
        self.gx = float(gx)
        self.gy = float(gy)
        self.gz = float(gz)
        self.tdamp = float(tdamp)
        super().__init__(dest, sources)

    def initialize(self, d_idx, d_au, d_av, d_aw, d_auhat, d_avhat, d_awhat):
        d_au[d_idx] = 0.0
        d_av[d_idx] = 0.0
        d_aw[d_idx] = 0.0
        d_auhat[d_idx] = 0.0
        d_avhat[d_idx] = 0.0
        d_awhat[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_m, d_rho, s_rho, d_p, s_p, d_V, s_V, d_au, d_av, d_aw,
             d_auhat, d_avhat, d_awhat, DWIJ):
        rhoi = d_rho[d_idx]
        rhoj = s_rho[s_idx]
        vi = 1.0 / d_V[d_idx]
        vj = 1.0 / s_V[s_idx]
        fac = (vi * vi + vj * vj) / d_m[d_idx]
        pij = (rhoj * d_p[d_idx] + rhoi * s_p[s_idx]) / (rhoi + rhoj)
        tmp = -pij * fac
        d_au[d_idx] += tmp * DWIJ[0]
        d_av[d_idx] += tmp * DWIJ[1]
        d_aw[d_idx] += tmp * DWIJ[2]
        tmp = -self.pb * fac
        d_auhat[d_idx] += tmp * DWIJ[0]
        d_avhat[d_idx] += tmp * DWIJ[1]
        d_awhat[d_idx] += tmp * DWIJ[2]

    def post_loop(self, d_idx, d_au, d_av, d_aw, t):
        damp = 1.0
        if self.tdamp > 0.0 and t < self.tdamp:
            damp = 0.5 * (sin(pi * (t / self.tdamp - 0.5)) + 1.0)
        d_au[d_idx] += damp * self.gx
        d_av[d_idx] += damp * self.gy
        d_aw[d_idx] += damp * self.gz


class MomentumEquationViscosity(Equation):
    r"""Laminar viscosity with the inter-particle averaged shear viscosity
    [Adami2013]_ (eqs. 6, 9), after [Morris1997]_ and [Hu2006]_:

    .. math::

        \frac{d\mathbf{u}_i}{dt} = \frac{1}{m_i}\sum_j
            \left(\mathcal{V}_i^2 + \mathcal{V}_j^2\right)\tilde{\eta}_{ij}
            \frac{\nabla_i W_{ij}\cdot\mathbf{x}_{ij}}{r_{ij}^2 + \epsilon^2}\,
            \mathbf{u}_{ij}, \qquad
        \tilde{\eta}_{ij} = \frac{2\eta_i\eta_j}{\eta_i + \eta_j},

    with :math:`\eta = \rho\nu` and :math:`\epsilon^2 = e\, h_{ij}^2`
    keeping near pairs finite (the paper's
    :math:`\frac{1}{r}\frac{\partial W}{\partial r}` is
    :math:`\nabla W\cdot\mathbf{x}/r^2`).

    Parameters
    ----------
    dest, sources
        Destination and source arrays.
    nu
        Kinematic viscosity :math:`\nu`.
    eps
        :math:`e`, 0.01 by default (Morris et al.'s :math:`\eta^2 = 0.01
        h^2`). For kernels whose derivative vanishes at the origin (the
        quintic spline, Wendland kernels) :math:`W'(r)/r` stays finite as
        :math:`r \to 0` and a much smaller value is safe; it removes the
        bias of about :math:`e` that the regularisation puts on the nearest
        neighbours' contribution (a viscous decay that is too slow).
    """

    def __init__(self, dest: str, sources: Sources, nu: float, eps: float = 0.01) -> None:
        self.nu = float(nu)
        self.eps = float(eps)
        super().__init__(dest, sources)

    def loop(self, d_idx, s_idx, d_m, d_rho, s_rho, d_V, s_V, d_au, d_av, d_aw, R2IJ, HIJ,
             DWIJ, VIJ, XIJ):
        rhoi = d_rho[d_idx]
        rhoj = s_rho[s_idx]
        # harmonic mean of eta = rho nu (written so that nu = 0 is allowed)
        etaij = 2.0 * self.nu * rhoi * rhoj / (rhoi + rhoj)
        vi = 1.0 / d_V[d_idx]
        vj = 1.0 / s_V[s_idx]
        xdotdw = XIJ[0] * DWIJ[0] + XIJ[1] * DWIJ[1] + XIJ[2] * DWIJ[2]
        tmp = (vi * vi + vj * vj) * etaij * xdotdw / \
            ((R2IJ + self.eps * HIJ * HIJ) * d_m[d_idx])
        d_au[d_idx] += tmp * VIJ[0]
        d_av[d_idx] += tmp * VIJ[1]
        d_aw[d_idx] += tmp * VIJ[2]


class MomentumEquationArtificialViscosity(Equation):
    r"""Artificial viscosity in the momentum equation [Adami2012]_ (eq. 11),
    with a constant speed of sound:

    .. math::

        \frac{d\mathbf{u}_i}{dt} \mathrel{+}= \sum_j m_j \frac{\alpha c_0
            \mu_{ij}}{\bar\rho_{ij}}\nabla_i W_{ij}, \qquad
        \mu_{ij} = \frac{h_{ij}\,\mathbf{u}_{ij}\cdot\mathbf{x}_{ij}}
            {r_{ij}^2 + \eta^2} \ \text{ if } \mathbf{u}_{ij}\cdot
            \mathbf{x}_{ij} < 0, \text{ else } 0,

    with :math:`\bar\rho_{ij} = (\rho_i + \rho_j)/2` and :math:`\eta^2 =
    0.01 h_{ij}^2`. Adds to ``au, av, aw`` (PySPH's zeroes them in
    ``initialize``, which in a group after another momentum term's
    ``initialize`` changes nothing: put it after
    :class:`MomentumEquationPressureGradient`).

    Parameters
    ----------
    dest, sources
        Destination and source arrays.
    c0
        Speed of sound :math:`c_0`.
    alpha
        Coefficient :math:`\alpha` (0.1 by default).
    """

    def __init__(self, dest: str, sources: Sources, c0: float, alpha: float = 0.1) -> None:
        self.c0 = float(c0)
        self.alpha = float(alpha)
        super().__init__(dest, sources)

    def loop(self, d_idx, s_idx, s_m, d_au, d_av, d_aw, RHOIJ1, R2IJ, EPS, DWIJ, VIJ, XIJ,
             HIJ):
        udotx = VIJ[0] * XIJ[0] + VIJ[1] * XIJ[1] + VIJ[2] * XIJ[2]
        if udotx < 0.0:
            muij = HIJ * udotx / (R2IJ + EPS)
            tmp = s_m[s_idx] * self.alpha * self.c0 * muij * RHOIJ1
            d_au[d_idx] += tmp * DWIJ[0]
            d_av[d_idx] += tmp * DWIJ[1]
            d_aw[d_idx] += tmp * DWIJ[2]


class MomentumEquationArtificialStress(Equation):
    r"""The artificial stress of the transport velocity [Adami2013]_ (eqs. 4,
    10):

    .. math::

        \frac{d\mathbf{u}_i}{dt} = \frac{1}{m_i}\sum_j
            \left(\mathcal{V}_i^2 + \mathcal{V}_j^2\right)
            \tfrac12\left(\mathbf{A}_i + \mathbf{A}_j\right)\cdot
            \nabla_i W_{ij}, \qquad
        \mathbf{A} = \rho\, \mathbf{u}\otimes(\tilde{\mathbf{u}} - \mathbf{u}),

    i.e. :math:`(\mathbf{A}\cdot\nabla W)_a = \sum_b \rho u_a (\tilde u_b -
    u_b) \partial_b W`. Reads ``uhat, vhat, what`` (the transport velocity).
    """

    def loop(self, d_idx, s_idx, d_m, d_rho, s_rho, d_V, s_V, d_u, d_v, d_w, s_u, s_v, s_w,
             d_uhat, d_vhat, d_what, s_uhat, s_vhat, s_what, d_au, d_av, d_aw, DWIJ):
        rhoi = d_rho[d_idx]
        rhoj = s_rho[s_idx]
        ui = d_u[d_idx]
        vi_ = d_v[d_idx]
        wi = d_w[d_idx]
        uj = s_u[s_idx]
        vj_ = s_v[s_idx]
        wj = s_w[s_idx]
        # (u_hat - u) . grad W for each particle: A . grad W = rho u (du . grad W)
        di = ((d_uhat[d_idx] - ui) * DWIJ[0] + (d_vhat[d_idx] - vi_) * DWIJ[1] +
              (d_what[d_idx] - wi) * DWIJ[2]) * rhoi
        dj = ((s_uhat[s_idx] - uj) * DWIJ[0] + (s_vhat[s_idx] - vj_) * DWIJ[1] +
              (s_what[s_idx] - wj) * DWIJ[2]) * rhoj
        voli = 1.0 / d_V[d_idx]
        volj = 1.0 / s_V[s_idx]
        fac = 0.5 * (voli * voli + volj * volj) / d_m[d_idx]
        d_au[d_idx] += fac * (ui * di + uj * dj)
        d_av[d_idx] += fac * (vi_ * di + vj_ * dj)
        d_aw[d_idx] += fac * (wi * di + wj * dj)


# -- the generalised wall boundary of Adami, Hu & Adams (2012) ---------------------------
class SolidWallPressureBC(Equation):
    r"""Wall pressure extrapolated from the fluid, and the wall density from
    it [Adami2012]_ (eqs. 27, 28).

    .. math::

        p_w = \frac{\sum_f p_f W_{wf} + (\mathbf{g} - \mathbf{a}_w)\cdot
            \sum_f \rho_f \mathbf{x}_{wf} W_{wf}}{\sum_f W_{wf}}, \qquad
        \rho_w = \rho_0 \left(\frac{p_w}{p_0} + 1\right)^{1/b},

    over the fluid neighbours :math:`f` of wall particle :math:`w`, with
    :math:`\mathbf{x}_{wf} = \mathbf{x}_w - \mathbf{x}_f` and the wall's
    acceleration :math:`\mathbf{a}_w` (``au, av, aw``; zero for a wall at
    rest). The second term is the hydrostatic (and inertial) pressure
    difference between the fluid particle and the wall particle, so that a
    still tank's walls carry :math:`\rho g (H - y)` at their own height. The
    density inverts the state equation :math:`p = p_0 [(\rho/\rho_0)^b - 1]`
    (:class:`StateEquation`; Tait's with :math:`p_0 = \rho_0 c_0^2/\gamma`,
    :math:`b = \gamma`), so the fluid's pressure force on the wall pair uses a
    consistent density.

    A wall particle with no fluid neighbour (:math:`\sum_f W_{wf} \le 10^{-14}`) gets
    :math:`p_w = 0` and :math:`\rho_w = \rho_0`; :math:`p_w/p_0 + 1` is kept
    at least :math:`10^{-6}` so that the density stays positive. Writes
    ``p``, ``rho`` and the Shepard sum ``wij``.

    PySPH 1.0b2 sets :math:`\rho_w = \rho_0 (p_w/p_0 + b)`, which is the
    inverse of the state equation for :math:`b = 1` only; psph inverts it
    for any :math:`b`.

    Parameters
    ----------
    dest, sources
        The wall array and the fluid arrays.
    rho0
        Reference density :math:`\rho_0`.
    p0
        Reference pressure :math:`p_0` of the state equation.
    b
        Exponent of the state equation (1 for TVF, :math:`\gamma` = 7 for
        Tait's).
    gx, gy, gz
        Body force per unit mass :math:`\mathbf{g}`.
    """

    def __init__(self, dest: str, sources: Sources, rho0: float, p0: float, b: float = 1.0,
                 gx: float = 0.0, gy: float = 0.0, gz: float = 0.0) -> None:
        name = self.__class__.__name__
        self.rho0 = float(rho0)
        self.p0 = float(p0)
        self.b = float(b)
        for what, value in (("rho0", self.rho0), ("p0", self.p0), ("b", self.b)):
            if not value > 0.0:
                raise ValueError(f"{name}(dest={dest!r}): {what} must be positive, got {value!r}")
        self.gx = float(gx)
        self.gy = float(gy)
        self.gz = float(gz)
        super().__init__(dest, sources)

    def initialize(self, d_idx, d_p, d_wij):
        d_p[d_idx] = 0.0
        d_wij[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_p, d_wij, d_au, d_av, d_aw, s_p, s_rho, XIJ, WIJ):
        gdotx = ((self.gx - d_au[d_idx]) * XIJ[0] + (self.gy - d_av[d_idx]) * XIJ[1] +
                 (self.gz - d_aw[d_idx]) * XIJ[2])
        d_p[d_idx] += (s_p[s_idx] + s_rho[s_idx] * gdotx) * WIJ
        d_wij[d_idx] += WIJ

    def post_loop(self, d_idx, d_p, d_rho, d_wij):
        # PySPH's threshold: a wall particle at the edge of the fluid's
        # support (a Shepard sum of round-off size) gets no pressure.
        if d_wij[d_idx] > 1e-14:
            d_p[d_idx] = d_p[d_idx] / d_wij[d_idx]
        else:
            d_p[d_idx] = 0.0
        # rho0, p0 and b read here, not cached: they may be changed after
        # construction, as in PySPH.
        base = d_p[d_idx] / self.p0 + 1.0
        if base < 1e-6:
            base = 1e-6
        if self.b == 1.0:
            d_rho[d_idx] = self.rho0 * base
        else:
            d_rho[d_idx] = self.rho0 * pow(base, 1.0 / self.b)


class SetWallVelocity(Equation):
    r"""No-slip ghost velocities of wall particles [Adami2012]_ (eqs. 22, 23).

    .. math::

        \tilde{\mathbf{u}}_w = \frac{\sum_f \mathbf{u}_f W_{wf}}{\sum_f W_{wf}},
        \qquad \mathbf{u}^g_w = 2\mathbf{u}_w - \tilde{\mathbf{u}}_w,

    the Shepard average of the fluid velocity (``uf, vf, wf``) and the
    velocity ``ug, vg, wg`` that makes the velocity vanish relative to the
    wall (whose prescribed velocity is ``u, v, w``) half-way between the
    fluid and the wall: the no-slip condition for the viscous terms
    (:class:`SolidWallNoSlipBC`, :class:`SolidWallArtificialViscosity`).
    A wall particle with no fluid neighbour takes :math:`\tilde{\mathbf{u}}_w
    = \mathbf{u}_w` (PySPH leaves :math:`\tilde{\mathbf{u}}_w = 0`; nothing
    reads it there). Writes ``uf, vf, wf, ug, vg, wg`` and the Shepard sum
    ``wij`` (so not in the group of :class:`SolidWallPressureBC`).
    (The sum is taken of the fluid's velocity relative to the wall's, which
    is the same average and needs no special case for a wall particle
    without fluid neighbours.)

    Parameters
    ----------
    dest, sources
        The wall array and the fluid arrays.
    """

    def initialize(self, d_idx, d_uf, d_vf, d_wf, d_wij):
        d_uf[d_idx] = 0.0
        d_vf[d_idx] = 0.0
        d_wf[d_idx] = 0.0
        d_wij[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_uf, d_vf, d_wf, d_wij, d_u, d_v, d_w, s_u, s_v, s_w,
             WIJ):
        d_uf[d_idx] += (s_u[s_idx] - d_u[d_idx]) * WIJ
        d_vf[d_idx] += (s_v[s_idx] - d_v[d_idx]) * WIJ
        d_wf[d_idx] += (s_w[s_idx] - d_w[d_idx]) * WIJ
        d_wij[d_idx] += WIJ

    def post_loop(self, d_idx, d_uf, d_vf, d_wf, d_wij, d_u, d_v, d_w, d_ug, d_vg, d_wg):
        # uf holds the weighted sum of the fluid's velocity relative to the
        # wall's: the average relative velocity (0 without fluid neighbours)
        # is all the ghost velocity needs.
        wij1 = 0.0
        if d_wij[d_idx] > 0.0:
            wij1 = 1.0 / d_wij[d_idx]
        d_ug[d_idx] = d_u[d_idx] - d_uf[d_idx] * wij1
        d_vg[d_idx] = d_v[d_idx] - d_vf[d_idx] * wij1
        d_wg[d_idx] = d_w[d_idx] - d_wf[d_idx] * wij1
        d_uf[d_idx] = 2.0 * d_u[d_idx] - d_ug[d_idx]
        d_vf[d_idx] = 2.0 * d_v[d_idx] - d_vg[d_idx]
        d_wf[d_idx] = 2.0 * d_w[d_idx] - d_wg[d_idx]


class SetFreeSlipWallVelocity(SetWallVelocity):
    r"""Free-slip ghost velocities of wall particles (after [Adami2012]_,
    section 2.3: free slip mirrors only the normal velocity).

    .. math::

        \tilde{\mathbf{u}}_w = \frac{\sum_f \mathbf{u}_f W_{wf}}{\sum_f W_{wf}},
        \qquad \mathbf{u}^g_w = \tilde{\mathbf{u}}_w - 2\left[(\tilde{\mathbf{u}}_w
            - \mathbf{u}_w)\cdot\mathbf{n}_w\right]\mathbf{n}_w,

    with the wall's unit normal :math:`\mathbf{n}_w` (property ``normal``,
    stride 3, pointing into the fluid) and prescribed velocity
    :math:`\mathbf{u}_w` (``u, v, w``): the ghost velocity keeps the fluid's
    tangential velocity (no shear at the wall) and mirrors its normal
    velocity relative to the wall (no flow through it). Writes ``uf, vf, wf``,
    ``ug, vg, wg`` and the Shepard sum ``wij`` (so not in the group of
    :class:`SolidWallPressureBC`). A wall particle with no fluid neighbour
    takes :math:`\tilde{\mathbf{u}}_w = \mathbf{u}_w`. The sums are those of
    :class:`SetWallVelocity` (it inherits them); only the ghost velocity
    differs. A psph extension (PySPH 1.0b2 has no free-slip ghost velocity;
    its schemes leave the wall out of the viscous terms instead). The normals
    of a tank's walls: :func:`psph.tools.geometry.box_wall_normals`.

    Parameters
    ----------
    dest, sources
        The wall array and the fluid arrays.
    """

    def post_loop(self, d_idx, d_uf, d_vf, d_wf, d_wij, d_u, d_v, d_w, d_ug, d_vg, d_wg,
                  d_normal):
        wij1 = 0.0
        if d_wij[d_idx] > 0.0:
            wij1 = 1.0 / d_wij[d_idx]
        # the fluid's mean velocity relative to the wall, and its normal part
        du = d_uf[d_idx] * wij1
        dv = d_vf[d_idx] * wij1
        dw = d_wf[d_idx] * wij1
        nx = d_normal[3 * d_idx]
        ny = d_normal[3 * d_idx + 1]
        nz = d_normal[3 * d_idx + 2]
        un2 = 2.0 * (du * nx + dv * ny + dw * nz)
        d_uf[d_idx] = d_u[d_idx] + du
        d_vf[d_idx] = d_v[d_idx] + dv
        d_wf[d_idx] = d_w[d_idx] + dw
        d_ug[d_idx] = d_uf[d_idx] - un2 * nx
        d_vg[d_idx] = d_vf[d_idx] - un2 * ny
        d_wg[d_idx] = d_wf[d_idx] - un2 * nz


class SolidWallNoSlipBC(Equation):
    r"""The laminar viscous force of the walls on the fluid, from the walls'
    ghost velocities [Adami2012]_ (eq. 23 in the viscous term of
    [Adami2013]_, eq. 6):

    .. math::

        \frac{d\mathbf{u}_i}{dt} \mathrel{+}= \frac{1}{m_i}\sum_w
            \left(\mathcal{V}_i^2 + \mathcal{V}_w^2\right)\tilde{\eta}_{iw}
            \frac{\nabla_i W_{iw}\cdot\mathbf{x}_{iw}}{r_{iw}^2 + \epsilon^2}
            \left(\mathbf{u}_i - \mathbf{u}^g_w\right), \qquad
        \tilde{\eta}_{iw} = \frac{2\eta_i\eta_w}{\eta_i + \eta_w},

    :class:`MomentumEquationViscosity` with the wall's velocity replaced by
    its ghost velocity ``ug, vg, wg`` (no-slip from :class:`SetWallVelocity`,
    free-slip from :class:`SetFreeSlipWallVelocity`), :math:`\eta = \rho\nu`,
    :math:`\mathcal{V} = 1/\sum W` from the property ``V`` (the number
    density) and :math:`\epsilon^2 = e\,h_{iw}^2`.

    Unlike PySPH's, it does not zero ``au, av, aw`` in ``initialize``: it
    adds to the momentum equation of its group (put it after
    :class:`MomentumEquationPressureGradient` or another term that zeroes
    them, as PySPH's schemes do anyway).

    Parameters
    ----------
    dest, sources
        The fluid array and the wall arrays.
    nu
        Kinematic viscosity :math:`\nu`.
    eps
        :math:`e`, 0.01 by default (as :class:`MomentumEquationViscosity`;
        PySPH's ``EPS``).
    """

    def __init__(self, dest: str, sources: Sources, nu: float, eps: float = 0.01) -> None:
        self.nu = float(nu)
        self.eps = float(eps)
        super().__init__(dest, sources)

    def loop(self, d_idx, s_idx, d_m, d_rho, s_rho, d_V, s_V, d_u, d_v, d_w, s_ug, s_vg,
             s_wg, d_au, d_av, d_aw, R2IJ, HIJ, DWIJ, XIJ):
        rhoi = d_rho[d_idx]
        rhoj = s_rho[s_idx]
        etaij = 2.0 * self.nu * rhoi * rhoj / (rhoi + rhoj)
        vi = 1.0 / d_V[d_idx]
        vj = 1.0 / s_V[s_idx]
        xdotdw = XIJ[0] * DWIJ[0] + XIJ[1] * DWIJ[1] + XIJ[2] * DWIJ[2]
        tmp = (vi * vi + vj * vj) * etaij * xdotdw / \
            ((R2IJ + self.eps * HIJ * HIJ) * d_m[d_idx])
        d_au[d_idx] += tmp * (d_u[d_idx] - s_ug[s_idx])
        d_av[d_idx] += tmp * (d_v[d_idx] - s_vg[s_idx])
        d_aw[d_idx] += tmp * (d_w[d_idx] - s_wg[s_idx])


class SolidWallArtificialViscosity(Equation):
    r"""Monaghan's artificial viscosity between fluid and wall particles, from
    the walls' ghost velocities (for weakly compressible SPH with the walls of
    [Adami2012]_; the viscous term of :class:`psph.sph.wc.basic.MomentumEquation`
    with the wall's velocity replaced by ``ug, vg, wg``):

    .. math::

        \frac{d\mathbf{u}_i}{dt} \mathrel{+}= -\sum_w m_w \Pi_{iw}
            \nabla_i W_{iw}, \qquad
        \Pi_{iw} = \begin{cases}
            -\alpha \bar c_{iw}\mu_{iw}/\bar\rho_{iw}, & \mu_{iw} < 0,\\
            0, & \text{otherwise},\end{cases} \qquad
        \mu_{iw} = \frac{h_{iw} (\mathbf{u}_i - \mathbf{u}^g_w)\cdot
            \mathbf{x}_{iw}}{r_{iw}^2 + \eta^2},

    with :math:`\bar c_{iw} = (c_i + c_w)/2` from ``cs``, :math:`\bar\rho_{iw}
    = (\rho_i + \rho_w)/2` and :math:`\eta^2 = 0.01 h_{iw}^2`. With free-slip
    ghost velocities (:class:`SetFreeSlipWallVelocity`) it damps only the
    motion normal to the wall; with no-slip ones (:class:`SetWallVelocity`)
    it also drags the fluid along the wall.

    Parameters
    ----------
    dest, sources
        The fluid array and the wall arrays.
    alpha
        Artificial viscosity coefficient :math:`\alpha`.
    """

    def __init__(self, dest: str, sources: Sources, alpha: float = 0.1) -> None:
        self.alpha = float(alpha)
        super().__init__(dest, sources)

    def loop(self, d_idx, s_idx, d_u, d_v, d_w, d_cs, s_cs, s_m, s_ug, s_vg, s_wg, d_au,
             d_av, d_aw, XIJ, HIJ, R2IJ, EPS, RHOIJ1, DWIJ):
        vx = ((d_u[d_idx] - s_ug[s_idx]) * XIJ[0] + (d_v[d_idx] - s_vg[s_idx]) * XIJ[1] +
              (d_w[d_idx] - s_wg[s_idx]) * XIJ[2])
        if vx < 0.0:
            cij = 0.5 * (d_cs[d_idx] + s_cs[s_idx])
            muij = HIJ * vx / (R2IJ + EPS)
            tmp = s_m[s_idx] * self.alpha * cij * muij * RHOIJ1
            d_au[d_idx] += tmp * DWIJ[0]
            d_av[d_idx] += tmp * DWIJ[1]
            d_aw[d_idx] += tmp * DWIJ[2]


class ClampWallPressure(Equation):
    r"""Walls that never pull: a negative wall pressure is set to zero (as
    PySPH's ``pysph.sph.wc.edac.ClampWallPressure``), and, given
    :math:`\rho_0`, the wall density to :math:`\rho_0` with it.

    .. math::

        p_w \leftarrow \max(p_w, 0), \qquad
        \rho_w \leftarrow \rho_0 \ \text{where}\ p_w < 0.

    Put it in a group after that of :class:`SolidWallPressureBC`. Without it
    a wall under a fluid at negative pressure (a jet leaving the wall, a
    splash landing) attracts the fluid into it, as the Hughes-Graham
    correction prevents for dynamic walls.

    Parameters
    ----------
    dest, sources
        The wall array; ``sources`` is unused (pass None).
    rho0
        Reference density; ``None`` leaves the density alone (PySPH's
        behaviour, for schemes whose momentum equation does not read the
        wall density).
    """

    def __init__(self, dest: str, sources: Sources = None, rho0: float | None = None) -> None:
        self.reset_rho = 0.0 if rho0 is None else 1.0
        self.rho0 = 0.0 if rho0 is None else float(rho0)
        super().__init__(dest, sources)

    def loop(self, d_idx, d_p, d_rho):
        if d_p[d_idx] < 0.0:
            d_p[d_idx] = 0.0
            if self.reset_rho > 0.0:
                d_rho[d_idx] = self.rho0


#: The wall fraction beyond which :class:`SolidWallRepulsion` pushes: that of
#: a particle a quarter of a spacing past a flat wall's face, half-way to the
#: first layer of wall particles (the fraction is 1/2 on the face, 0.79
#: between two particles of the first layer). Fluid particles at their
#: lattice sites lie well below it: 0.22 half a spacing from a flat wall,
#: 0.39 in a 2D corner, 0.52 in a 3D corner (Wendland quintic, h = 1.3 dx).
WALL_REPULSION_ONSET = 0.65


class SolidWallRepulsion(Equation):
    r"""A safety net for the generalised walls: a fluid particle that has
    gone past a wall's face is pushed back out (a psph extension, not part
    of [Adami2012]_).

    .. math::

        \phi_i = \sum_w \frac{m_w}{\rho_w} W_{iw}, \qquad
        \frac{d\mathbf{u}_i}{dt} \mathrel{+}= -k\, c_0^2
            \max(0, \phi_i - \phi_0)\, \nabla_i \phi_i, \qquad
        \nabla_i \phi_i = \sum_w \frac{m_w}{\rho_w} \nabla_i W_{iw},

    over the wall neighbours :math:`w` of fluid particle :math:`i`.
    :math:`\phi_i` is the share of the particle's kernel support that lies
    in the walls: 1/2 on a flat wall's face, rising to 1 inside the wall,
    and its gradient points into the wall (along the diagonal in a corner),
    smoothly across the gaps between the wall particles. The force is that
    of the potential :math:`\tfrac12 k c_0^2 (\phi_i - \phi_0)^2`: zero up
    to the onset :math:`\phi_0` (:data:`WALL_REPULSION_ONSET`, 0.65: a
    particle a quarter of a spacing past a flat wall's face; fluid particles
    at their lattice sites, corners included, lie well below it), continuous beyond
    it, and as stiff as the fluid's own equation of state (a particle whose
    support overlaps the wall by a fraction :math:`\epsilon` feels the
    pressure :math:`\rho_0 c_0^2 \epsilon` of a compression by
    :math:`\epsilon`).

    Why a safety net: the generalised wall is impermeable only through the
    pressure term's lattice restoring force (a wall is frozen fluid at the
    extrapolated pressure), and where that pressure falls short of the
    fluid's (the extrapolation is of order zero in the dynamic pressure) a
    slow particle can creep through the gaps between the wall particles
    (docs/accuracy.md, walls). Put it after the momentum equation in its
    group (it adds to ``au, av, aw`` and updates ``dt_force``).

    The fluid needs ``wall_phi`` and the stride-3 ``wall_gradphi``.

    Parameters
    ----------
    dest, sources
        The fluid array and the wall arrays.
    c0
        Speed of sound :math:`c_0`.
    k
        Stiffness :math:`k` in units of :math:`c_0^2` (1 by default).
    phi0
        The onset :math:`\phi_0`.
    """

    def __init__(self, dest: str, sources: Sources, c0: float, k: float = 1.0,
                 phi0: float = WALL_REPULSION_ONSET) -> None:
        name = self.__class__.__name__
        self.c0 = float(c0)
        self.k = float(k)
        self.phi0 = float(phi0)
        if not self.c0 > 0.0 or not self.k >= 0.0:
            raise ValueError(f"{name}(dest={dest!r}): c0 must be positive and k "
                             f"non-negative, got c0={c0!r}, k={k!r}")
        if not 0.0 < self.phi0 < 1.0:
            raise ValueError(f"{name}(dest={dest!r}): phi0 must lie in (0, 1), got {phi0!r}")
        self.stiffness = self.k * self.c0 * self.c0
        super().__init__(dest, sources)

    def initialize(self, d_idx, d_wall_phi, d_wall_gradphi):
        d_wall_phi[d_idx] = 0.0
        d_wall_gradphi[3 * d_idx] = 0.0
        d_wall_gradphi[3 * d_idx + 1] = 0.0
        d_wall_gradphi[3 * d_idx + 2] = 0.0

    def loop(self, d_idx, s_idx, d_wall_phi, d_wall_gradphi, s_m, s_rho, WIJ, DWIJ):
        vol = s_m[s_idx] / s_rho[s_idx]
        d_wall_phi[d_idx] += vol * WIJ
        d_wall_gradphi[3 * d_idx] += vol * DWIJ[0]
        d_wall_gradphi[3 * d_idx + 1] += vol * DWIJ[1]
        d_wall_gradphi[3 * d_idx + 2] += vol * DWIJ[2]

    def post_loop(self, d_idx, d_wall_phi, d_wall_gradphi, d_au, d_av, d_aw, d_dt_force):
        over = d_wall_phi[d_idx] - self.phi0
        if over > 0.0:
            tmp = self.stiffness * over
            d_au[d_idx] -= tmp * d_wall_gradphi[3 * d_idx]
            d_av[d_idx] -= tmp * d_wall_gradphi[3 * d_idx + 1]
            d_aw[d_idx] -= tmp * d_wall_gradphi[3 * d_idx + 2]
            d_dt_force[d_idx] = (d_au[d_idx] * d_au[d_idx] + d_av[d_idx] * d_av[d_idx]
                                 + d_aw[d_idx] * d_aw[d_idx])
