r"""Entropically damped artificial compressibility (EDAC) for SPH.

>>> from psph.sph.wc.edac import (EDACEquation, ComputeAveragePressure,
...     MomentumEquationPressureGradient, EDACPressureUpdate, EDACTVFIntegrator)

Ramachandran & Puri (2019) replace the equation of state of weakly
compressible SPH by Clausen's (2013) pressure evolution equation

.. math::

    \frac{dp}{dt} = -\rho c_s^2\, \nabla\cdot\mathbf{u} + \nu_{e} \nabla^2 p,
    \qquad \nu_e = \frac{\alpha h c_s}{8},

whose diffusion damps the acoustic pressure waves of artificial
compressibility (:math:`\alpha \approx 0.5`). For internal flows they
combine it with the transport-velocity formulation of Adami et al. (2013):
particles move with :math:`\tilde{\mathbf{u}}`, corrected by a background
pressure :math:`p_b`, and the momentum equation keeps the artificial stress
and laminar viscosity of :mod:`psph.sph.wc.transport_velocity`; the pressure
gradient uses the pressure minus the local average of the neighbours'
pressures, which removes the error a constant pressure offset causes on an
uneven particle distribution.

Notation as in :mod:`psph.sph.wc.transport_velocity`: ``V`` holds the number
density :math:`\sum_j W_{ij}`, the volume is :math:`\mathcal{V} = 1/V`.

Equations for a periodic (internal) flow, one evaluation::

    [Group([SummationDensity('fluid', ['fluid']),           # rho and V
            ComputeAveragePressure('fluid', ['fluid'])]),
     Group([EDACEquationTVF('fluid', ['fluid'], cs=c0, nu=nu_e, rho0=rho0)]),
     Group([EDACPressureUpdate('fluid', None),             # p += dt ap
            MomentumEquationPressureGradient('fluid', ['fluid'], pb=p0),
            MomentumEquationViscosity('fluid', ['fluid'], nu=nu),
            MomentumEquationArtificialStress('fluid', ['fluid'])])]

with ``SummationDensity``, ``MomentumEquationViscosity`` and
``MomentumEquationArtificialStress`` from
:mod:`psph.sph.wc.transport_velocity`, stepped by :class:`EDACTVFIntegrator`
with :class:`psph.sph.integrator_step.TransportVelocityStep`. The pressure
rate needs the volumes of the new positions (so its own group after the
summation), and the momentum equation needs the new pressure (so a group
after that); see :class:`EDACPressureUpdate` for why the pressure is advanced
inside the evaluation.

References
----------
.. [Ramachandran2019] P. Ramachandran, K. Puri, "Entropically damped
   artificial compressibility for SPH", Comput. Fluids 179 (2019) 579-594.
.. [Clausen2013] J. R. Clausen, "Entropically damped form of artificial
   compressibility for explicit simulation of incompressible flow",
   Phys. Rev. E 87 (2013) 013309.
.. [Adami2013] S. Adami, X. Y. Hu, N. A. Adams, "A transport-velocity
   formulation for smoothed particle hydrodynamics", J. Comput. Phys. 241
   (2013) 292-307.
"""

from __future__ import annotations

import logging
from typing import Any, Mapping, Optional, Sequence, Union

from ...base.particle_array import ParticleArray
from ...base.utils import get_particle_array
from ..equation import Equation, Group
from ..integrator import PECTransportIntegrator
from ..integrator_step import IntegratorStep
from ..scheme import Scheme, add_bool_argument, wall_viscous_terms
from .transport_velocity import MomentumEquationPressureGradient as TVFPressureGradient
from .transport_velocity import SolidWallPressureBC as TVFSolidWallPressureBC

__all__ = [
    "EDACEquation", "EDACEquationTVF", "ComputeAveragePressure",
    "MomentumEquationPressureGradient", "EDACPressureUpdate", "EDACTVFIntegrator", "edac_nu",
    "SourceNumberDensity", "SolidWallPressureBC", "SetWallVelocity", "ClampWallPressure",
    "NoSlipVelocityExtrapolation", "NoSlipAdvVelocityExtrapolation", "MomentumEquation",
    "EDACStep", "EDACTVFStep", "EDACScheme", "get_particle_array_edac",
    "get_particle_array_edac_solid",
]

# (typing's spelling: a module-level alias is evaluated at import, and
# ``X | Y`` of types needs Python 3.10; psph supports 3.9)
Sources = Optional[Union[Sequence[str], str]]

logger = logging.getLogger("psph")


def edac_nu(alpha: float, h: float, cs: float) -> float:
    r"""The EDAC pressure diffusivity :math:`\nu_e = \alpha h c_s / 8`
    [Ramachandran2019]_."""
    return alpha * h * cs / 8.0


class EDACEquation(Equation):
    r"""The EDAC pressure evolution [Ramachandran2019]_, [Clausen2013]_, as
    PySPH 1.0b2 has it:

    .. math::

        \frac{d p_i}{dt} = \sum_j \frac{\rho_i}{\rho_j} m_j c_s^2\,
            \mathbf{u}_{ij}\cdot\nabla_i W_{ij}
          + \frac{1}{m_i}\sum_j \left(\mathcal{V}_i^2 + \mathcal{V}_j^2\right)
            \tilde{\eta}_{ij}\,
            \frac{\nabla_i W_{ij}\cdot\mathbf{x}_{ij}}{r_{ij}^2 + \epsilon^2}
            (p_i - p_j),

    with :math:`\eta = \rho\nu_e`, :math:`\tilde{\eta}_{ij} =
    2\eta_i\eta_j/(\eta_i + \eta_j)` and :math:`\epsilon^2 = 0.01 h_{ij}^2`.
    The first sum is :math:`-\rho c_s^2\nabla\cdot\mathbf{u}`, the second
    the damping :math:`\nu_e\nabla^2 p` in the form of the TVF viscous term.
    With a transport velocity the paper adds the change of pressure seen by
    a particle moving with :math:`\tilde{\mathbf{u}}`:
    :class:`EDACEquationTVF`.

    Parameters
    ----------
    dest, sources
        Destination and source arrays.
    cs
        Artificial speed of sound :math:`c_s`.
    nu
        Pressure diffusivity :math:`\nu_e` (see :func:`edac_nu`).
    rho0
        Reference density (kept for PySPH's signature).

    Notes
    -----
    Writes ``ap`` (zeroed in ``initialize``); reads ``V`` (number density).
    """

    def __init__(self, dest: str, sources: Sources, cs: float, nu: float,
                 rho0: float) -> None:
        self.cs = float(cs)
        self.cs2 = self.cs * self.cs
        self.nu = float(nu)
        self.rho0 = float(rho0)
        super().__init__(dest, sources)

    def initialize(self, d_idx, d_ap):
        d_ap[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_m, s_m, d_rho, s_rho, d_p, s_p, d_V, s_V, d_ap, DWIJ, VIJ,
             XIJ, R2IJ, EPS):
        rhoi = d_rho[d_idx]
        rhoj = s_rho[s_idx]
        vdotdw = VIJ[0] * DWIJ[0] + VIJ[1] * DWIJ[1] + VIJ[2] * DWIJ[2]
        # -rho c^2 div(u)
        d_ap[d_idx] += rhoi / rhoj * s_m[s_idx] * self.cs2 * vdotdw
        # nu_e lap(p), TVF (Morris) form with the harmonic mean of eta = rho nu
        # (written so that nu = 0 is allowed)
        etaij = 2.0 * self.nu * rhoi * rhoj / (rhoi + rhoj)
        voli = 1.0 / d_V[d_idx]
        volj = 1.0 / s_V[s_idx]
        xdotdw = XIJ[0] * DWIJ[0] + XIJ[1] * DWIJ[1] + XIJ[2] * DWIJ[2]
        d_ap[d_idx] += (voli * voli + volj * volj) * etaij * xdotdw * \
            (d_p[d_idx] - s_p[s_idx]) / ((R2IJ + EPS) * d_m[d_idx])


class EDACEquationTVF(EDACEquation):
    r"""The EDAC pressure evolution with the transport-velocity term of
    [Ramachandran2019]_ (a psph extension; PySPH 1.0b2 leaves it out):
    :class:`EDACEquation` plus

    .. math::

        \frac{d p_i}{dt} \mathrel{+}= (\tilde{\mathbf{u}}_i -
            \mathbf{u}_i)\cdot\sum_j \frac{m_j}{\rho_j}(p_j - p_i)
            \nabla_i W_{ij},

    the change of pressure seen by a particle that moves with the transport
    velocity :math:`\tilde{\mathbf{u}}` rather than with :math:`\mathbf{u}`:
    :math:`(\tilde{\mathbf{u}} - \mathbf{u})\cdot\nabla p`; it vanishes
    without a transport velocity (``uhat = u``). Reads ``uhat, vhat, what``
    besides what :class:`EDACEquation` reads.
    """

    def loop(self, d_idx, s_idx, d_m, s_m, d_rho, s_rho, d_p, s_p, d_V, s_V, d_ap, d_u, d_v,
             d_w, d_uhat, d_vhat, d_what, DWIJ, VIJ, XIJ, R2IJ, EPS):
        rhoi = d_rho[d_idx]
        rhoj = s_rho[s_idx]
        pij = d_p[d_idx] - s_p[s_idx]
        vdotdw = VIJ[0] * DWIJ[0] + VIJ[1] * DWIJ[1] + VIJ[2] * DWIJ[2]
        d_ap[d_idx] += rhoi / rhoj * s_m[s_idx] * self.cs2 * vdotdw
        etaij = 2.0 * self.nu * rhoi * rhoj / (rhoi + rhoj)
        voli = 1.0 / d_V[d_idx]
        volj = 1.0 / s_V[s_idx]
        xdotdw = XIJ[0] * DWIJ[0] + XIJ[1] * DWIJ[1] + XIJ[2] * DWIJ[2]
        d_ap[d_idx] += (voli * voli + volj * volj) * etaij * xdotdw * pij / \
            ((R2IJ + EPS) * d_m[d_idx])
        # (u_hat - u) . grad p
        dudw = (d_uhat[d_idx] - d_u[d_idx]) * DWIJ[0] + \
            (d_vhat[d_idx] - d_v[d_idx]) * DWIJ[1] + (d_what[d_idx] - d_w[d_idx]) * DWIJ[2]
        d_ap[d_idx] -= s_m[s_idx] / rhoj * pij * dudw


class ComputeAveragePressure(Equation):
    r"""The average pressure of the neighbours [Ramachandran2019]_:

    .. math::

        p_{avg,i} = \frac{1}{N_i}\sum_{j} p_j,

    over the :math:`N_i` neighbours :math:`j` (:math:`i` included) of the
    neighbour search (closer than the kernel's support). Writes ``pavg``
    and ``nnbr`` (the count, as a double).
    """

    def initialize(self, d_idx, d_pavg, d_nnbr):
        d_pavg[d_idx] = 0.0
        d_nnbr[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_pavg, d_nnbr, s_p):
        d_pavg[d_idx] += s_p[s_idx]
        d_nnbr[d_idx] += 1.0

    def post_loop(self, d_idx, d_pavg, d_nnbr):
        if d_nnbr[d_idx] > 0.0:
            d_pavg[d_idx] /= d_nnbr[d_idx]


class MomentumEquationPressureGradient(TVFPressureGradient):
    r"""The TVF pressure gradient with the local average pressure removed,
    and the background-pressure acceleration [Ramachandran2019]_,
    [Adami2013]_:

    .. math::

        \frac{d\mathbf{u}_i}{dt} = -\frac{1}{m_i}\sum_j
            \left(\mathcal{V}_i^2 + \mathcal{V}_j^2\right) \tilde{p}_{ij}\,
            \nabla_i W_{ij} + \mathbf{g}, \qquad
        \tilde{p}_{ij} = \frac{\rho_j (p_i - q_i) + \rho_i (p_j -
            q_i)}{\rho_i + \rho_j},

    .. math::

        \frac{d\tilde{\mathbf{u}}_i}{dt} - \frac{d\mathbf{u}_i}{dt} =
            -\frac{p_b}{m_i}\sum_j
            \left(\mathcal{V}_i^2 + \mathcal{V}_j^2\right) \nabla_i W_{ij}.

    Subtracting the same :math:`q_i` from both pressures changes the exact
    gradient by nothing, but removes the discretisation error of the constant
    part of the pressure (its sum of :math:`\nabla W` is not zero on an
    uneven particle distribution). Ramachandran & Puri take :math:`q_i =
    p_{avg,i}`, the average of the neighbours' pressures (``pavg='dest'``,
    the default). The force of :math:`j` on :math:`i` is then not the
    opposite of that of :math:`i` on :math:`j`, so the total momentum is not
    conserved exactly (a symmetric :math:`q_{ij}` would be, but subtracts the
    gradient of the smoothed pressure from the pressure gradient: it is not
    consistent). ``pavg='none'`` gives :math:`q = 0`, the plain TVF form.

    Parameters
    ----------
    dest, sources
        Destination and source arrays.
    pb
        Background pressure :math:`p_b` (0 disables the transport velocity).
    gx, gy, gz
        Body force per unit mass.
    tdamp
        If positive, the body force ramps up over :math:`[0, t_{damp}]` as
        :math:`\frac12(\sin(\pi(t/t_{damp} - \frac12)) + 1)`.
    pavg
        ``'dest'`` (default) to subtract ``pavg`` (from
        :class:`ComputeAveragePressure`), ``'none'`` for :math:`q = 0`.

    Notes
    -----
    Zeroes ``au, av, aw`` and ``auhat, avhat, awhat`` in ``initialize``.
    """

    def __init__(self, dest: str, sources: Sources, pb: float, gx: float = 0.0,
                 gy: float = 0.0, gz: float = 0.0, tdamp: float = 0.0,
                 pavg: str = "dest") -> None:
        if pavg not in ("dest", "none"):
            raise ValueError(f"MomentumEquationPressureGradient: pavg must be 'dest' or "
                             f"'none', got {pavg!r}")
        self.pavg = pavg
        self.use_pavg = 1.0 if pavg == "dest" else 0.0
        super().__init__(dest, sources, pb, gx, gy, gz, tdamp)

    # initialize and post_loop (zeroing, the ramped body force) are the TVF's.

    def loop(self, d_idx, s_idx, d_m, d_rho, s_rho, d_p, s_p, d_pavg, d_V, s_V, d_au, d_av,
             d_aw, d_auhat, d_avhat, d_awhat, DWIJ):
        rhoi = d_rho[d_idx]
        rhoj = s_rho[s_idx]
        pavg = self.use_pavg * d_pavg[d_idx]
        voli = 1.0 / d_V[d_idx]
        volj = 1.0 / s_V[s_idx]
        fac = (voli * voli + volj * volj) / d_m[d_idx]
        pij = (rhoj * (d_p[d_idx] - pavg) + rhoi * (s_p[s_idx] - pavg)) / (rhoi + rhoj)
        tmp = -pij * fac
        d_au[d_idx] += tmp * DWIJ[0]
        d_av[d_idx] += tmp * DWIJ[1]
        d_aw[d_idx] += tmp * DWIJ[2]
        tmp = -self.pb * fac
        d_auhat[d_idx] += tmp * DWIJ[0]
        d_avhat[d_idx] += tmp * DWIJ[1]
        d_awhat[d_idx] += tmp * DWIJ[2]


class EDACPressureUpdate(Equation):
    r"""Advance the pressure by its EDAC rate inside the evaluation:

    .. math::

        p_i \leftarrow p_i + \Delta t\, \dot p_i

    with :math:`\dot p` (``ap``) from :class:`EDACEquation` of an earlier
    group. Run after the drift and before the momentum equation, it makes
    the pressure that accelerates the particles the one of the new
    velocity divergence (:math:`p^{n+1} = p^n + \Delta t\, \dot
    p(\mathbf{u}^{n+1/2})`): with the kick-drift-kick step the
    velocity-pressure pair is then advanced by the symplectic Euler rule,
    stable for acoustic modes up to :math:`\omega \Delta t < 2`. Advancing
    the pressure in the stepper instead, with the rate of the previous
    evaluation, updates both with old values (the explicit Euler rule) and
    amplifies every acoustic mode by about :math:`\sqrt{1 + \omega^2\Delta
    t^2}` per step, more than the EDAC damping removes at
    :math:`\Delta t = 0.25 h/c_s`.

    Use it with :class:`EDACTVFIntegrator`, whose first evaluation (before
    the first step) passes :math:`\Delta t = 0`.
    """

    def loop(self, d_idx, d_p, d_ap, dt):
        d_p[d_idx] += dt * d_ap[d_idx]


class EDACTVFIntegrator(PECTransportIntegrator):
    r"""Kick-drift-kick of the transport velocity for EDAC
    (:class:`psph.sph.integrator_step.TransportVelocityStep` on the fluid):

    .. math::

        \mathbf{u}^{n+\frac12} = \mathbf{u}^n + \tfrac{\Delta t}{2}\mathbf{a}^n,
        \quad
        \tilde{\mathbf{u}}^{n+\frac12} = \mathbf{u}^{n+\frac12} +
            \tfrac{\Delta t}{2}\mathbf{a}_{b}^n,
        \quad
        \mathbf{x}^{n+1} = \mathbf{x}^n + \Delta t\,\tilde{\mathbf{u}}^{n+\frac12},

    then the evaluation at :math:`t^{n+1}`, in which
    :class:`EDACPressureUpdate` sets :math:`p^{n+1} = p^n + \Delta t\,
    \dot p^{n+1/2}` before the momentum equation, and
    :math:`\mathbf{u}^{n+1} = \mathbf{u}^{n+\frac12} +
    \tfrac{\Delta t}{2}\mathbf{a}^{n+1}`. The evaluation before the first
    step uses :math:`\Delta t = 0`, so that it computes rates only and
    leaves the initial pressure as given.
    """

    def initial_acceleration(self, t: float, dt: float) -> None:
        self.t, self.dt = t, 0.0
        self.compute_accelerations(t)
        self.dt = dt


# -- PySPH's EDAC scheme: walls, the external-flow momentum equation, steppers --------
class SourceNumberDensity(Equation):
    r"""The Shepard sum of the source particles, :math:`w_i = \sum_j W_{ij}`
    (``wij``), for :class:`SolidWallPressureBC` and :class:`SetWallVelocity`
    in the same group (as PySPH's)."""

    def initialize(self, d_idx, d_wij):
        d_wij[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_wij, WIJ):
        d_wij[d_idx] += WIJ


class SolidWallPressureBC(TVFSolidWallPressureBC):
    r"""Wall pressure extrapolated from the fluid [Adami2012]_ (eq. 27), as
    :class:`psph.sph.wc.transport_velocity.SolidWallPressureBC` but leaving
    the wall's density alone (EDAC has no equation of state to invert) and
    dividing by the Shepard sum ``wij`` of :class:`SourceNumberDensity`
    (put that in the same group, before):

    .. math::

        p_w = \frac{\sum_f p_f W_{wf} + (\mathbf{g} - \mathbf{a}_w)\cdot
            \sum_f \rho_f \mathbf{x}_{wf} W_{wf}}{\sum_f W_{wf}}.

    A wall particle with :math:`\sum_f W_{wf} \le 10^{-14}` gets
    :math:`p_w = 0`.

    Parameters
    ----------
    dest, sources
        The wall array and the fluid arrays.
    gx, gy, gz
        Body force per unit mass :math:`\mathbf{g}`.
    """

    def __init__(self, dest: str, sources: Sources, gx: float = 0.0, gy: float = 0.0,
                 gz: float = 0.0) -> None:
        super().__init__(dest, sources, rho0=1.0, p0=1.0, b=1.0, gx=gx, gy=gy, gz=gz)

    def initialize(self, d_idx, d_p):
        d_p[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_p, d_au, d_av, d_aw, s_p, s_rho, XIJ, WIJ):
        gdotx = ((self.gx - d_au[d_idx]) * XIJ[0] + (self.gy - d_av[d_idx]) * XIJ[1] +
                 (self.gz - d_aw[d_idx]) * XIJ[2])
        d_p[d_idx] += (s_p[s_idx] + s_rho[s_idx] * gdotx) * WIJ

    def post_loop(self, d_idx, d_p, d_wij):
        if d_wij[d_idx] > 1e-14:
            d_p[d_idx] = d_p[d_idx] / d_wij[d_idx]
        else:
            d_p[d_idx] = 0.0


class SetWallVelocity(Equation):
    r"""No-slip ghost velocities of wall particles [Adami2012]_ (eqs. 22, 23),
    PySPH's EDAC form: as :class:`psph.sph.wc.transport_velocity.SetWallVelocity`
    but with the Shepard sum ``wij`` of :class:`SourceNumberDensity` (in the
    same group, before) rather than its own:

    .. math::

        \tilde{\mathbf{u}}_w = \frac{\sum_f \mathbf{u}_f W_{wf}}{\sum_f W_{wf}},
        \qquad \mathbf{u}^g_w = 2\mathbf{u}_w - \tilde{\mathbf{u}}_w,

    with :math:`\tilde{\mathbf{u}}_w = 0` where :math:`\sum_f W_{wf} \le
    10^{-12}` (PySPH's). Writes ``uf, vf, wf, ug, vg, wg``.
    """

    def initialize(self, d_idx, d_uf, d_vf, d_wf):
        d_uf[d_idx] = 0.0
        d_vf[d_idx] = 0.0
        d_wf[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_uf, d_vf, d_wf, s_u, s_v, s_w, WIJ):
        d_uf[d_idx] += s_u[s_idx] * WIJ
        d_vf[d_idx] += s_v[s_idx] * WIJ
        d_wf[d_idx] += s_w[s_idx] * WIJ

    def post_loop(self, d_idx, d_uf, d_vf, d_wf, d_wij, d_u, d_v, d_w, d_ug, d_vg, d_wg):
        if d_wij[d_idx] > 1e-12:
            d_uf[d_idx] /= d_wij[d_idx]
            d_vf[d_idx] /= d_wij[d_idx]
            d_wf[d_idx] /= d_wij[d_idx]
        d_ug[d_idx] = 2.0 * d_u[d_idx] - d_uf[d_idx]
        d_vg[d_idx] = 2.0 * d_v[d_idx] - d_vf[d_idx]
        d_wg[d_idx] = 2.0 * d_w[d_idx] - d_wf[d_idx]


class ClampWallPressure(Equation):
    r"""Walls that never pull (PySPH's): after the wall pressure of its group,

    .. math::

        p_w \leftarrow \max(p_w, 0).

    A ``post_loop``, so that it runs after :class:`SolidWallPressureBC` of the
    same group; :class:`psph.sph.wc.transport_velocity.ClampWallPressure`
    is the form for a group of its own (which can also reset the density).
    """

    def post_loop(self, d_idx, d_p):
        if d_p[d_idx] < 0.0:
            d_p[d_idx] = 0.0


class NoSlipVelocityExtrapolation(Equation):
    r"""Velocity of inviscid (slip) wall particles: the fluid's Shepard
    average with its normal part reflected (PySPH's), with the wall's unit
    normal :math:`\mathbf{n}` (``xn, yn, zn``) and the Shepard sum ``wij`` of
    :class:`SourceNumberDensity`:

    .. math::

        \bar{\mathbf{u}}_w = \frac{\sum_f \mathbf{u}_f W_{wf}}{\sum_f W_{wf}},
        \qquad \mathbf{u}_w = \bar{\mathbf{u}}_w - 2(\bar{\mathbf{u}}_w\cdot
            \mathbf{n})\mathbf{n}.

    Writes ``u, v, w`` of the wall.
    """

    def initialize(self, d_idx, d_u, d_v, d_w):
        d_u[d_idx] = 0.0
        d_v[d_idx] = 0.0
        d_w[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_u, d_v, d_w, s_u, s_v, s_w, WIJ):
        d_u[d_idx] += s_u[s_idx] * WIJ
        d_v[d_idx] += s_v[s_idx] * WIJ
        d_w[d_idx] += s_w[s_idx] * WIJ

    def post_loop(self, d_idx, d_wij, d_u, d_v, d_w, d_xn, d_yn, d_zn):
        if d_wij[d_idx] > 1e-14:
            d_u[d_idx] /= d_wij[d_idx]
            d_v[d_idx] /= d_wij[d_idx]
            d_w[d_idx] /= d_wij[d_idx]
        un = d_u[d_idx] * d_xn[d_idx] + d_v[d_idx] * d_yn[d_idx] + d_w[d_idx] * d_zn[d_idx]
        d_u[d_idx] -= 2.0 * un * d_xn[d_idx]
        d_v[d_idx] -= 2.0 * un * d_yn[d_idx]
        d_w[d_idx] -= 2.0 * un * d_zn[d_idx]


class NoSlipAdvVelocityExtrapolation(Equation):
    r"""The transport velocity ``uhat, vhat, what`` of inviscid wall
    particles, as :class:`NoSlipVelocityExtrapolation` does the velocity:

    .. math::

        \bar{\tilde{\mathbf{u}}}_w = \frac{\sum_f \tilde{\mathbf{u}}_f W_{wf}}
            {\sum_f W_{wf}}, \qquad \tilde{\mathbf{u}}_w =
            \bar{\tilde{\mathbf{u}}}_w - 2(\bar{\tilde{\mathbf{u}}}_w\cdot
            \mathbf{n})\mathbf{n}.
    """

    def initialize(self, d_idx, d_uhat, d_vhat, d_what):
        d_uhat[d_idx] = 0.0
        d_vhat[d_idx] = 0.0
        d_what[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_uhat, d_vhat, d_what, s_uhat, s_vhat, s_what, WIJ):
        d_uhat[d_idx] += s_uhat[s_idx] * WIJ
        d_vhat[d_idx] += s_vhat[s_idx] * WIJ
        d_what[d_idx] += s_what[s_idx] * WIJ

    def post_loop(self, d_idx, d_wij, d_uhat, d_vhat, d_what, d_xn, d_yn, d_zn):
        if d_wij[d_idx] > 1e-14:
            d_uhat[d_idx] /= d_wij[d_idx]
            d_vhat[d_idx] /= d_wij[d_idx]
            d_what[d_idx] /= d_wij[d_idx]
        un = (d_uhat[d_idx] * d_xn[d_idx] + d_vhat[d_idx] * d_yn[d_idx] +
              d_what[d_idx] * d_zn[d_idx])
        d_uhat[d_idx] -= 2.0 * un * d_xn[d_idx]
        d_vhat[d_idx] -= 2.0 * un * d_yn[d_idx]
        d_what[d_idx] -= 2.0 * un * d_zn[d_idx]


class MomentumEquation(Equation):
    r"""Pressure gradient in the number-density form of Hu & Adams (2006),
    for EDAC without a transport velocity (PySPH's):

    .. math::

        \frac{d\mathbf{u}_i}{dt} = -\frac{1}{m_i}\sum_j
            \left(\mathcal{V}_i^2 + \mathcal{V}_j^2\right) \tilde{p}_{ij}\,
            \nabla_i W_{ij} + \mathbf{g}, \qquad
        \tilde{p}_{ij} = \frac{\rho_j p_i + \rho_i p_j}{\rho_i + \rho_j},

    with the body force ramped up over ``tdamp`` as in
    :class:`psph.sph.wc.transport_velocity.MomentumEquationPressureGradient`
    (which adds the background-pressure acceleration). Zeroes ``au, av, aw``
    in ``initialize``.

    Parameters
    ----------
    dest, sources
        Destination and source arrays.
    c0
        Speed of sound (kept for PySPH's signature).
    gx, gy, gz
        Body force per unit mass.
    tdamp
        Ramp time of the body force (0: none).
    """

    def __init__(self, dest: str, sources: Sources, c0: float, gx: float = 0.0,
                 gy: float = 0.0, gz: float = 0.0, tdamp: float = 0.0) -> None:
        self.c0 = float(c0)
        self.gx = float(gx)
        self.gy = float(gy)
        self.gz = float(gz)
        self.tdamp = float(tdamp)
        super().__init__(dest, sources)

    def initialize(self, d_idx, d_au, d_av, d_aw):
        d_au[d_idx] = 0.0
        d_av[d_idx] = 0.0
        d_aw[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_m, d_rho, s_rho, d_p, s_p, d_V, s_V, d_au, d_av, d_aw,
             DWIJ):
        rhoi = d_rho[d_idx]
        rhoj = s_rho[s_idx]
        voli = 1.0 / d_V[d_idx]
        volj = 1.0 / s_V[s_idx]
        pij = (rhoj * d_p[d_idx] + rhoi * s_p[s_idx]) / (rhoi + rhoj)
        tmp = -pij * (voli * voli + volj * volj) / d_m[d_idx]
        d_au[d_idx] += tmp * DWIJ[0]
        d_av[d_idx] += tmp * DWIJ[1]
        d_aw[d_idx] += tmp * DWIJ[2]

    post_loop = TVFPressureGradient.post_loop


class EDACStep(IntegratorStep):
    r"""Predictor-corrector (midpoint) step of EDAC without a transport
    velocity (PySPH's): as :class:`psph.sph.integrator_step.WCSPHStep` with
    the pressure in place of the density,

    .. math::

        \phi^{n+1/2} = \phi^0 + \tfrac{\Delta t}{2}\dot\phi^n, \qquad
        \phi^{n+1} = \phi^0 + \Delta t\,\dot\phi^{n+1/2}

    for :math:`\phi = (\mathbf{u}, \mathbf{x}, p)` and :math:`\dot\phi =
    (\mathbf{a}, \mathbf{a}_x, \dot p)` (``ax, ay, az`` the XSPH velocity).
    """

    def initialize(self, d_idx, d_x0, d_y0, d_z0, d_x, d_y, d_z, d_u0, d_v0, d_w0, d_u,
                   d_v, d_w, d_p0, d_p):
        d_x0[d_idx] = d_x[d_idx]
        d_y0[d_idx] = d_y[d_idx]
        d_z0[d_idx] = d_z[d_idx]
        d_u0[d_idx] = d_u[d_idx]
        d_v0[d_idx] = d_v[d_idx]
        d_w0[d_idx] = d_w[d_idx]
        d_p0[d_idx] = d_p[d_idx]

    def stage1(self, d_idx, d_x0, d_y0, d_z0, d_x, d_y, d_z, d_u0, d_v0, d_w0, d_u, d_v,
               d_w, d_p0, d_p, d_au, d_av, d_aw, d_ax, d_ay, d_az, d_ap, dt):
        dtb2 = 0.5 * dt
        d_u[d_idx] = d_u0[d_idx] + dtb2 * d_au[d_idx]
        d_v[d_idx] = d_v0[d_idx] + dtb2 * d_av[d_idx]
        d_w[d_idx] = d_w0[d_idx] + dtb2 * d_aw[d_idx]
        d_x[d_idx] = d_x0[d_idx] + dtb2 * d_ax[d_idx]
        d_y[d_idx] = d_y0[d_idx] + dtb2 * d_ay[d_idx]
        d_z[d_idx] = d_z0[d_idx] + dtb2 * d_az[d_idx]
        d_p[d_idx] = d_p0[d_idx] + dtb2 * d_ap[d_idx]

    def stage2(self, d_idx, d_x0, d_y0, d_z0, d_x, d_y, d_z, d_u0, d_v0, d_w0, d_u, d_v,
               d_w, d_p0, d_p, d_au, d_av, d_aw, d_ax, d_ay, d_az, d_ap, dt):
        d_u[d_idx] = d_u0[d_idx] + dt * d_au[d_idx]
        d_v[d_idx] = d_v0[d_idx] + dt * d_av[d_idx]
        d_w[d_idx] = d_w0[d_idx] + dt * d_aw[d_idx]
        d_x[d_idx] = d_x0[d_idx] + dt * d_ax[d_idx]
        d_y[d_idx] = d_y0[d_idx] + dt * d_ay[d_idx]
        d_z[d_idx] = d_z0[d_idx] + dt * d_az[d_idx]
        d_p[d_idx] = d_p0[d_idx] + dt * d_ap[d_idx]


class EDACTVFStep(EDACStep):
    r"""Predictor-corrector step of EDAC with a transport velocity (PySPH's):
    the velocity and pressure advance as in :class:`EDACStep`, the particles
    move with the transport velocity :math:`\tilde{\mathbf{u}} = \mathbf{u}
    + \Delta t\,\mathbf{a}_b` made from the new velocity and the
    background-pressure acceleration ``auhat``:

    .. math::

        \mathbf{u}^{n+1/2} = \mathbf{u}^0 + \tfrac{\Delta t}{2}\mathbf{a}^n,\quad
        \tilde{\mathbf{u}} = \mathbf{u}^{n+1/2} + \tfrac{\Delta t}{2}\mathbf{a}_b^n,
        \quad \mathbf{x}^{n+1/2} = \mathbf{x}^0 + \tfrac{\Delta t}{2}
            \tilde{\mathbf{u}},

    and the same over the whole step with :math:`\Delta t` in ``stage2``.
    """

    def stage1(self, d_idx, d_x0, d_y0, d_z0, d_x, d_y, d_z, d_u0, d_v0, d_w0, d_u, d_v,
               d_w, d_p0, d_p, d_au, d_av, d_aw, d_auhat, d_avhat, d_awhat, d_uhat, d_vhat,
               d_what, d_ap, dt):
        dtb2 = 0.5 * dt
        d_u[d_idx] = d_u0[d_idx] + dtb2 * d_au[d_idx]
        d_v[d_idx] = d_v0[d_idx] + dtb2 * d_av[d_idx]
        d_w[d_idx] = d_w0[d_idx] + dtb2 * d_aw[d_idx]
        d_uhat[d_idx] = d_u[d_idx] + dtb2 * d_auhat[d_idx]
        d_vhat[d_idx] = d_v[d_idx] + dtb2 * d_avhat[d_idx]
        d_what[d_idx] = d_w[d_idx] + dtb2 * d_awhat[d_idx]
        d_x[d_idx] = d_x0[d_idx] + dtb2 * d_uhat[d_idx]
        d_y[d_idx] = d_y0[d_idx] + dtb2 * d_vhat[d_idx]
        d_z[d_idx] = d_z0[d_idx] + dtb2 * d_what[d_idx]
        d_p[d_idx] = d_p0[d_idx] + dtb2 * d_ap[d_idx]

    def stage2(self, d_idx, d_x0, d_y0, d_z0, d_x, d_y, d_z, d_u0, d_v0, d_w0, d_u, d_v,
               d_w, d_p0, d_p, d_au, d_av, d_aw, d_auhat, d_avhat, d_awhat, d_uhat, d_vhat,
               d_what, d_ap, dt):
        d_u[d_idx] = d_u0[d_idx] + dt * d_au[d_idx]
        d_v[d_idx] = d_v0[d_idx] + dt * d_av[d_idx]
        d_w[d_idx] = d_w0[d_idx] + dt * d_aw[d_idx]
        d_uhat[d_idx] = d_u[d_idx] + dt * d_auhat[d_idx]
        d_vhat[d_idx] = d_v[d_idx] + dt * d_avhat[d_idx]
        d_what[d_idx] = d_w[d_idx] + dt * d_awhat[d_idx]
        d_x[d_idx] = d_x0[d_idx] + dt * d_uhat[d_idx]
        d_y[d_idx] = d_y0[d_idx] + dt * d_vhat[d_idx]
        d_z[d_idx] = d_z0[d_idx] + dt * d_what[d_idx]
        d_p[d_idx] = d_p0[d_idx] + dt * d_ap[d_idx]


# -- particle arrays and the scheme -----------------------------------------------------
#: The properties PySPH's EDAC fluid (without a transport velocity) and solid
#: arrays add to the default ones.
EDAC_PROPS = ("ap", "au", "av", "aw", "ax", "ay", "az", "x0", "y0", "z0", "u0", "v0", "w0",
              "p0", "V")
EDAC_SOLID_PROPS = ("ap", "p0", "wij", "uf", "vf", "wf", "ug", "vg", "wg", "ax", "ay", "az",
                    "V")
#: ... and with a transport velocity (the scheme's internal-flow form).
EDAC_TVF_FLUID_PROPS = ("uhat", "vhat", "what", "ap", "auhat", "avhat", "awhat", "V", "p0",
                        "u0", "v0", "w0", "x0", "y0", "z0", "pavg", "nnbr")
EDAC_TVF_SOLID_PROPS = ("V", "wij", "ax", "ay", "az", "uf", "vf", "wf", "ug", "vg", "wg")
#: What inviscid (slip) walls add.
EDAC_INVISCID_SOLID_PROPS = ("xn", "yn", "zn", "uhat", "vhat", "what")
EDAC_OUTPUT = ["x", "y", "z", "u", "v", "w", "rho", "p", "m", "h", "V"]


def get_particle_array_edac(constants: dict | None = None, **props) -> ParticleArray:
    """A fluid array for EDAC without a transport velocity (as PySPH's)."""
    pa = get_particle_array(constants=constants, additional_props=list(EDAC_PROPS), **props)
    pa.set_output_arrays(["x", "y", "z", "u", "v", "w", "rho", "p", "au", "av", "aw", "ap",
                          "m", "h"])
    return pa


def get_particle_array_edac_solid(constants: dict | None = None, **props) -> ParticleArray:
    """A solid array for EDAC without a transport velocity (as PySPH's)."""
    pa = get_particle_array(constants=constants, additional_props=list(EDAC_SOLID_PROPS),
                            **props)
    pa.set_output_arrays(["x", "y", "z", "u", "v", "w", "rho", "p", "h"])
    return pa


class EDACScheme(Scheme):
    r"""The EDAC scheme of Ramachandran & Puri (2019), as PySPH's, with the
    walls of Adami, Hu & Adams (2012).

    With a background pressure (``pb != 0``, internal flows) the particles
    move with the transport velocity:

    1. (``real=False``) ``SummationDensity`` of the fluids (from
       :mod:`~psph.sph.wc.transport_velocity`), with ``bql`` and no solids
       also ``ComputeAveragePressure``; for each solid
       :class:`SourceNumberDensity`, ``VolumeSummation``,
       :class:`SolidWallPressureBC`, :class:`SetWallVelocity`;
    2. with ``bql`` and solids, ``ComputeAveragePressure`` (after the wall
       pressure);
    3. :class:`MomentumEquationPressureGradient` (``pavg`` subtracted with
       ``bql``), ``MomentumEquationArtificialViscosity`` (``alpha > 0``),
       ``MomentumEquationViscosity`` and ``SolidWallNoSlipBC`` (``nu > 0``),
       ``MomentumEquationArtificialStress``, :class:`EDACEquation`;

    stepped by :class:`EDACTVFStep`. Without it (external flows, free
    surfaces) group 1 is the same (and :class:`ClampWallPressure` with
    ``clamp_p``), then :class:`MomentumEquation`, the viscous terms,
    :class:`EDACEquation` and ``XSPHCorrection(eps)``, stepped by
    :class:`EDACStep`. Both in a :class:`~psph.sph.integrator.PECIntegrator`
    with the quintic spline by default. The pressure diffusivity is
    :math:`\nu_e = \alpha_e h c_0/8` (``edac_alpha``, ``h``), or ``nu``
    when that is 0.

    Parameters
    ----------
    fluids, solids
        Names of the fluid and solid arrays.
    dim
        Space dimension.
    c0, nu, rho0
        Speed of sound, kinematic viscosity, reference density.
    pb
        Background pressure (0: no transport velocity).
    gx, gy, gz
        Body force per unit mass.
    tdamp
        Ramp time of the body force.
    eps
        XSPH coefficient (external flows).
    h
        Smoothing length for :math:`\nu_e`.
    edac_alpha
        :math:`\alpha_e` (0.5).
    alpha
        Artificial viscosity coefficient (0: none).
    bql
        Subtract the neighbours' average pressure (Basa, Quinlan & Lastiwka
        2009) in the pressure gradient (internal flows).
    clamp_p
        Clamp the wall pressure to non-negative values (external flows).
    inlet_outlet_manager
        Inlets and outlets are not in psph: must be None.
    inviscid_solids
        Slip walls (they need the normals ``xn, yn, zn``).

    Notes
    -----
    Command-line options: ``--alpha``, ``--edac-alpha``,
    ``--[no-]clamp-pressure``, ``--[no-]use-bql``, ``--tdamp``.
    """

    def __init__(self, fluids: Sequence[str], solids: Sequence[str], dim: int,
                 c0: float | None, nu: float | None, rho0: float, pb: float | None = 0.0,
                 gx: float = 0.0, gy: float = 0.0, gz: float = 0.0, tdamp: float = 0.0,
                 eps: float = 0.0, h: float | None = 0.0, edac_alpha: float = 0.5,
                 alpha: float = 0.0, bql: bool = True, clamp_p: bool = False,
                 inlet_outlet_manager: Any = None,
                 inviscid_solids: Sequence[str] | None = None) -> None:
        if inlet_outlet_manager is not None:
            raise NotImplementedError("EDACScheme: inlets and outlets are not in psph "
                                      "(inlet_outlet_manager must be None)")
        self.c0 = c0
        self.nu = nu
        self.rho0 = rho0
        self.pb = pb
        self.gx = gx
        self.gy = gy
        self.gz = gz
        self.tdamp = tdamp
        self.eps = eps
        self.h = h
        self.edac_alpha = edac_alpha
        self.alpha = alpha
        self.bql = bql
        self.clamp_p = clamp_p
        self.inlet_outlet_manager = None
        self.inviscid_solids = list(inviscid_solids or [])
        self.use_tvf = False
        self.art_nu = 0.0
        super().__init__(fluids, solids, dim)

    def attributes_changed(self) -> None:
        """Check the parameters that are set; ``use_tvf`` from ``pb`` and the
        pressure diffusivity ``art_nu`` from ``edac_alpha``, ``h``, ``c0``."""
        self._check_arrays()
        self._check_numbers(positive=("rho0", "c0"),
                            non_negative=("nu", "alpha", "tdamp", "h", "edac_alpha", "eps"),
                            any_sign=("gx", "gy", "gz", "pb"))
        if self.pb is not None:
            self.use_tvf = abs(float(self.pb)) > 1e-14
        if self.h is not None and self.c0 is not None:
            self.art_nu = edac_nu(float(self.edac_alpha), float(self.h), float(self.c0))

    # -- command line -----------------------------------------------------------------
    def add_user_options(self, group: Any) -> None:
        group.add_argument("--alpha", action="store", type=float, dest="alpha",
                           default=None, help="alpha of the artificial viscosity")
        group.add_argument("--edac-alpha", action="store", type=float, dest="edac_alpha",
                           default=None, help="alpha of the EDAC pressure diffusion")
        add_bool_argument(group, "clamp-pressure", dest="clamp_p",
                          help="Clamp the wall pressure to non-negative values.",
                          default=None)
        add_bool_argument(group, "use-bql", dest="bql",
                          help="Use the Basa-Quinlan-Lastiwka correction.", default=None)
        group.add_argument("--tdamp", action="store", type=float, dest="tdamp",
                           default=None, help="time over which the body force is ramped up")

    def consume_user_options(self, options: Any) -> None:
        names = ("alpha", "edac_alpha", "clamp_p", "bql", "tdamp")
        self._configure_from_options(options, names)

    # -- solver ---------------------------------------------------------------------------
    def configure_solver(self, kernel: Any = None, integrator_cls: type | None = None,
                         extra_steppers: Mapping[str, Any] | None = None,
                         **kw: Any) -> None:
        """Create ``self.solver``: ``integrator_cls`` (default
        :class:`~psph.sph.integrator.PECIntegrator`) with :class:`EDACTVFStep`
        (``pb != 0``) or :class:`EDACStep` on the fluids, the ``kernel``
        (default ``QuinticSpline(dim)``); other keywords go to the solver."""
        from ...base.kernels import QuinticSpline
        from ..integrator import PECIntegrator

        self.attributes_changed()
        kernel = QuinticSpline(dim=self.dim) if kernel is None else kernel
        cls = self._integrator_class(integrator_cls, PECIntegrator)
        step = EDACTVFStep if self.use_tvf else EDACStep
        steppers = dict(extra_steppers or {})
        for name in self.fluids:
            steppers.setdefault(name, step())
        self._make_solver(cls(**steppers), kernel, **kw)

    # -- equations ------------------------------------------------------------------------
    def _edac_nu(self) -> float:
        if self.art_nu > 0:
            logger.info("EDACScheme: artificial pressure diffusivity nu = %g", self.art_nu)
            return float(self.art_nu)
        nu = float(self.nu or 0.0)
        logger.info("EDACScheme: pressure diffusivity from the viscosity, nu = %g", nu)
        return nu

    def _wall_groups(self, real_false: list[Any]) -> None:
        """The wall equations of group 1 (appended to ``real_false``)."""
        from .transport_velocity import VolumeSummation

        everything = self.fluids + self.solids + self.inviscid_solids
        gravity = {"gx": float(self.gx), "gy": float(self.gy), "gz": float(self.gz)}
        for solid in self.solids:
            real_false += [SourceNumberDensity(dest=solid, sources=self.fluids),
                           VolumeSummation(dest=solid, sources=everything),
                           SolidWallPressureBC(dest=solid, sources=self.fluids, **gravity),
                           SetWallVelocity(dest=solid, sources=self.fluids)]
            if self.clamp_p and not self.use_tvf:
                real_false.append(ClampWallPressure(dest=solid, sources=None))
        for solid in self.inviscid_solids:
            real_false += [SourceNumberDensity(dest=solid, sources=self.fluids),
                           NoSlipVelocityExtrapolation(dest=solid, sources=self.fluids)]
            if self.use_tvf:
                real_false.append(NoSlipAdvVelocityExtrapolation(dest=solid,
                                                                 sources=self.fluids))
            real_false += [VolumeSummation(dest=solid, sources=everything),
                           SolidWallPressureBC(dest=solid, sources=self.fluids, **gravity)]

    def _viscous_terms(self, fluid: str) -> list[Any]:
        alpha = float(self.alpha)
        c0 = self._require("c0", "the artificial viscosity uses it") if alpha > 0 else 0.0
        return wall_viscous_terms(fluid, self.fluids, self.solids, alpha=alpha, c0=c0,
                                  nu=float(self.nu or 0.0))

    def get_equations(self) -> list[Group]:
        """The groups listed in the class docstring.

        Raises
        ------
        ValueError
            When ``c0`` or ``pb`` is still None.
        """
        from ..basic_equations import XSPHCorrection
        from .transport_velocity import MomentumEquationArtificialStress
        from .transport_velocity import SummationDensity as TVFSummationDensity

        self.attributes_changed()
        c0 = self._require("c0", "the equations use it")
        pb = self._require("pb", "the equations use it")
        everything = self.fluids + self.solids + self.inviscid_solids
        has_solids = bool(self.solids or self.inviscid_solids)
        nu_e = self._edac_nu()
        gravity = {"gx": float(self.gx), "gy": float(self.gy), "gz": float(self.gz),
                   "tdamp": float(self.tdamp)}
        first: list[Any] = []
        average: list[Any] = []
        for fluid in self.fluids:
            first.append(TVFSummationDensity(dest=fluid, sources=everything))
            if self.use_tvf and self.bql:
                eq = ComputeAveragePressure(dest=fluid, sources=everything)
                (average if has_solids else first).append(eq)
        self._wall_groups(first)
        equations = [Group(first, real=False)]
        if average:
            equations.append(Group(average))
        rates: list[Any] = []
        for fluid in self.fluids:
            if self.use_tvf:
                rates.append(MomentumEquationPressureGradient(
                    dest=fluid, sources=everything, pb=pb,
                    pavg="dest" if self.bql else "none", **gravity))
            else:
                rates.append(MomentumEquation(dest=fluid, sources=everything,
                                              c0=c0, **gravity))
            rates += self._viscous_terms(fluid)
            if self.use_tvf:
                rates.append(MomentumEquationArtificialStress(dest=fluid, sources=self.fluids))
            rates.append(EDACEquation(dest=fluid, sources=everything, nu=nu_e,
                                      cs=c0, rho0=float(self.rho0)))
            if not self.use_tvf:
                rates.append(XSPHCorrection(dest=fluid, sources=[fluid], eps=float(self.eps)))
        equations.append(Group(rates))
        return equations

    # -- properties ---------------------------------------------------------------------
    def scheme_properties(self, name: str) -> list[Any]:
        """PySPH's EDAC properties: the default ones and those of a fluid or a
        solid (with or without the transport velocity)."""
        from ...base.utils import DEFAULT_PROPS

        extra: tuple[str, ...]
        if name in self.fluids:
            extra = EDAC_TVF_FLUID_PROPS if self.use_tvf else EDAC_PROPS
        else:
            extra = EDAC_TVF_SOLID_PROPS if self.use_tvf else EDAC_SOLID_PROPS
            if name in self.inviscid_solids:
                extra = extra + EDAC_INVISCID_SOLID_PROPS
        return sorted(set(DEFAULT_PROPS) | set(extra))

    def setup_properties(self, particles: Sequence[ParticleArray], clean: bool = True
                         ) -> None:
        """Give the scheme's arrays :meth:`scheme_properties` and the output
        arrays ``x y z u v w rho p m h V`` (and ``pavg`` where present).

        Raises
        ------
        ValueError
            When an array of the scheme is not among ``particles``.
        """
        self.attributes_changed()
        by_name = {pa.name: pa for pa in particles}
        for name in self.fluids + self.solids + self.inviscid_solids:
            if name not in by_name:
                raise ValueError(f"EDACScheme: array {name!r} is not among the particle "
                                 f"arrays {sorted(by_name)}")
            pa = by_name[name]
            self._ensure_properties(pa, self.scheme_properties(name), clean)
            pa.set_output_arrays(EDAC_OUTPUT)
            if name in self.fluids and "pavg" in pa.properties:
                pa.add_output_arrays(["pavg"])
