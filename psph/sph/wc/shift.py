r"""Particle shifting: keep the particles evenly spread (a smoother density and
pressure field) by moving them down the gradient of their concentration.

>>> from psph.sph.wc.shift import FickianShiftVelocity

PySPH's position shifts are here too: :class:`SimpleShift` (Xu, Stansby &
Laurence 2009), :class:`FickianShift` and :class:`CorrectVelocities`, which
PySPH's :class:`ShiftPositions` tool applies every few steps
(``from psph.sph.wc.shift import ShiftPositions``; the tool itself lives in
:mod:`psph.solver.tools`).

The Fickian shifting of Lind, Xu, Stansby & Rogers (2012), with the
velocity-scaled diffusion coefficient of Skillen, Lind, Stansby & Rogers
(2013) and no shift near a free surface, written as a correction of
the *advection* velocity (``ax, ay, az``, which the WCSPH steppers move the
particles with) rather than as a displacement after the step: over a step
:math:`\Delta t` the particle moves by the shift
:math:`\delta\mathbf{r}_i = \Delta t\,\mathbf{u}^s_i` on top of its
advection. The momentum velocity is not corrected (the shift is at most a
small fraction of :math:`h` per step).

References
----------
.. [Lind2012] S. J. Lind, R. Xu, P. K. Stansby, B. D. Rogers,
   "Incompressible smoothed particle hydrodynamics for free-surface flows: a
   generalised diffusion-based algorithm for stability and validations for
   impulsive flows and propagating waves", J. Comput. Phys. 231 (2012)
   1499-1523.
.. [XuStaLau2009] R. Xu, P. Stansby, D. Laurence, "Accuracy and stability in
   incompressible SPH (ISPH) based on the projection method and a new
   approach", J. Comput. Phys. 228 (2009) 6703-6725.
.. [Skillen2013] A. Skillen, S. Lind, P. K. Stansby, B. D. Rogers,
   "Incompressible smoothed particle hydrodynamics (SPH) with reduced
   temporal noise and generalised Fickian smoothing applied to body-water
   slam and efficient wave-body interaction", Comput. Methods Appl. Mech.
   Engrg. 265 (2013) 163-173.
"""

from __future__ import annotations

from math import sqrt
from typing import Any, Optional, Sequence, Union

from ..equation import Equation, declare
from ..pair_helpers import pair_vector

# (ShiftPositions is also importable from here, loaded on first use.)
__all__ = ["FickianShiftVelocity", "SimpleShift", "FickianShift", "CorrectVelocities"]

# (typing's spelling: a module-level alias is evaluated at import, and
# ``X | Y`` of types needs Python 3.10; psph supports 3.9)
Sources = Optional[Union[Sequence[str], str]]


class FickianShiftVelocity(Equation):
    r"""Fickian particle shifting as an advection-velocity correction
    [Lind2012]_, [Skillen2013]_.

    .. math::

        C_i = \sum_j V_j W_{ij}, \qquad
        \mathbf{g}_i = \sum_j V_j \left[1 + R\left(\frac{W_{ij}}
            {W(\Delta p, h_{ij})}\right)^n\right] \nabla_i W_{ij}, \qquad
        \mathbf{u}^s_i = -A\, h_i |\mathbf{u}_i|\, \mathbf{g}_i,

    with :math:`V_j = m_j/\rho_j`, :math:`\Delta p = h_{ij}/h_{dx}` the
    particle spacing (the :math:`R` term, :math:`R = 0.2, n = 4`, keeps
    particles from pairing, as Monaghan's tensile correction) and the shift
    over a step :math:`\delta\mathbf{r}_i = \mathbf{u}^s_i \Delta t = -A h_i
    |\mathbf{u}_i| \Delta t\, \mathbf{g}_i`, Skillen et al.'s coefficient
    :math:`D = A h |\mathbf{u}| \Delta t`. Near a free surface
    (:math:`C_i < C_s`) there is no shift, so that the particles do not
    spread out of the surface (Lind et al. keep the part tangential to the
    surface, which needs a surface normal computed apart from
    :math:`\mathbf{g}_i`; psph leaves it out). The shift of one step is at
    most ``max_shift`` :math:`h_i`. ``post_loop`` adds
    :math:`\mathbf{u}^s_i` to ``ax, ay, az``: put it after
    :class:`psph.sph.basic_equations.XSPHCorrection` (which sets them) in
    the same group. Writes ``shift_c`` (:math:`C_i`) and ``shift_u, shift_v,
    shift_w`` (:math:`\mathbf{u}^s_i`).

    Parameters
    ----------
    dest, sources
        The fluid and the arrays that fill its kernel support (the fluid and
        the walls, so that a particle next to a wall is not drawn into it).
    hdx
        :math:`h/\Delta p` of the scene (the spacing in the :math:`R` term).
    A
        :math:`A` (2 by default; Skillen et al. use 1-6).
    R, n
        The anti-pairing term's coefficient and power.
    surface
        :math:`C_s`, the concentration below which a particle is near the
        free surface (0.9 by default; inside the fluid :math:`C \approx 1`, on the
        surface about 1/2).
    max_shift
        The largest shift of one step, in units of :math:`h` (0.1).
    """

    def __init__(self, dest: str, sources: Sources, hdx: float, A: float = 2.0,
                 R: float = 0.2, n: float = 4.0, surface: float = 0.9,
                 max_shift: float = 0.1) -> None:
        name = self.__class__.__name__
        for what, value in (("hdx", hdx), ("A", A), ("max_shift", max_shift)):
            if not float(value) > 0.0:
                raise ValueError(f"{name}(dest={dest!r}): {what} must be positive, "
                                 f"got {value!r}")
        if not 0.5 < float(surface) <= 1.5:
            raise ValueError(f"{name}(dest={dest!r}): surface must be in (0.5, 1.5], "
                             f"got {surface!r}")
        self.hdx1 = 1.0 / float(hdx)
        self.A = float(A)
        self.R = float(R)
        self.n = float(n)
        self.surface = float(surface)
        self.max_shift = float(max_shift)
        super().__init__(dest, sources)

    def initialize(self, d_idx, d_shift_c, d_shift_u, d_shift_v, d_shift_w,
                   d_shift_gradrho):
        d_shift_c[d_idx] = 0.0
        d_shift_u[d_idx] = 0.0
        d_shift_v[d_idx] = 0.0
        d_shift_w[d_idx] = 0.0
        d_shift_gradrho[3 * d_idx] = 0.0
        d_shift_gradrho[3 * d_idx + 1] = 0.0
        d_shift_gradrho[3 * d_idx + 2] = 0.0

    def loop(self, d_idx, s_idx, s_m, s_rho, d_rho, d_shift_c, d_shift_u, d_shift_v,
             d_shift_w, d_shift_gradrho, XIJ, HIJ, WIJ, DWIJ, SPH_KERNEL):
        vj = s_m[s_idx] / s_rho[s_idx]
        d_shift_c[d_idx] += vj * WIJ
        drho = vj * (s_rho[s_idx] - d_rho[d_idx])
        d_shift_gradrho[3 * d_idx] += drho * DWIJ[0]
        d_shift_gradrho[3 * d_idx + 1] += drho * DWIJ[1]
        d_shift_gradrho[3 * d_idx + 2] += drho * DWIJ[2]
        wdp = SPH_KERNEL.kernel(XIJ, HIJ * self.hdx1, HIJ)
        fac = vj
        if wdp > 0.0:
            fac = vj * (1.0 + self.R * pow(WIJ / wdp, self.n))
        # g_i accumulates in shift_u, v, w; post_loop turns it into u^s
        d_shift_u[d_idx] += fac * DWIJ[0]
        d_shift_v[d_idx] += fac * DWIJ[1]
        d_shift_w[d_idx] += fac * DWIJ[2]

    def post_loop(self, d_idx, d_h, d_u, d_v, d_w, d_shift_c, d_shift_u, d_shift_v,
                  d_shift_w, d_shift_gradrho, d_ax, d_ay, d_az, d_arho, dt):
        gx = d_shift_u[d_idx]
        gy = d_shift_v[d_idx]
        gz = d_shift_w[d_idx]
        c = d_shift_c[d_idx]
        if c < self.surface:
            # Near a free surface (or in spray) the gradient is mostly the
            # surface's own: following it would spread the particles out.
            gx = 0.0
            gy = 0.0
            gz = 0.0
        speed = sqrt(d_u[d_idx] * d_u[d_idx] + d_v[d_idx] * d_v[d_idx] +
                     d_w[d_idx] * d_w[d_idx])
        k = -self.A * d_h[d_idx] * speed
        us = k * gx
        vs = k * gy
        ws = k * gz
        mag = sqrt(us * us + vs * vs + ws * ws)
        cap = self.max_shift * d_h[d_idx] / dt if dt > 0.0 else 0.0
        if mag > cap:
            scale = cap / mag if mag > 0.0 else 0.0
            us = us * scale
            vs = vs * scale
            ws = ws * scale
        d_shift_u[d_idx] = us
        d_shift_v[d_idx] = vs
        d_shift_w[d_idx] = ws
        d_ax[d_idx] += us
        d_ay[d_idx] += vs
        d_az[d_idx] += ws
        d_arho[d_idx] += (us * d_shift_gradrho[3 * d_idx] + vs * d_shift_gradrho[3 * d_idx + 1]
                          + ws * d_shift_gradrho[3 * d_idx + 2])


class _PositionShift(Equation):
    """What the position shifts share: ``dpos`` starts at zero and, once
    every shift is known, the particles move by it (``post_loop``)."""

    def _get_helpers_(self):
        return [pair_vector]

    def initialize(self, d_idx, d_dpos):
        d_dpos[3 * d_idx] = 0.0
        d_dpos[3 * d_idx + 1] = 0.0
        d_dpos[3 * d_idx + 2] = 0.0

    def post_loop(self, d_idx, d_x, d_y, d_z, d_dpos):
        d_x[d_idx] += d_dpos[3 * d_idx]
        d_y[d_idx] += d_dpos[3 * d_idx + 1]
        d_z[d_idx] += d_dpos[3 * d_idx + 2]


class SimpleShift(_PositionShift):
    r"""The position shift of [XuStaLau2009]_ (eq. 35):

    .. math::

        \delta\mathbf{r}_i = \beta\, \bar r_i^2\, v_{max}\, \Delta t
        \sum_j \frac{\mathbf{x}_{ij}}{r_{ij}^3 + 10^{-8}}, \qquad
        \bar r_i = \frac{1}{N_i} \sum_j r_{ij},

    over the :math:`N_i` neighbours of each source (a ``loop_all``), with
    :math:`v_{max}` the largest speed, which the constant ``vmax`` of the
    destination must hold (:class:`ShiftPositions` sets it). Writes
    ``dpos`` (stride 3, :math:`\delta\mathbf{r}_i`) and, in ``post_loop``,
    moves the particles by it. (PySPH moves each particle as soon as its shift
    is known, so that later particles see it moved; psph moves them all
    after every shift is computed, which does not depend on the order of
    the particles.)

    Parameters
    ----------
    dest, sources
        The array to shift and its neighbours (itself, as PySPH's tool).
    const
        :math:`\beta` (0.04; 0.01-0.1 in the paper).
    """

    def __init__(self, dest: str, sources: Sources, const: float = 0.04) -> None:
        self.beta = float(const)
        super().__init__(dest, sources)


    def loop_all(self, d_idx, d_x, d_y, d_z, s_x, s_y, s_z, d_vmax, d_dpos, dt, NBRS,
                 N_NBRS):
        k, s_idx = declare("int", 2)
        xij = declare("matrix(3)")
        if N_NBRS == 0:
            return
        rsum = 0.0
        sx = 0.0
        sy = 0.0
        sz = 0.0
        for k in range(N_NBRS):
            s_idx = NBRS[k]
            rij = pair_vector(d_x, d_y, d_z, d_idx, s_x, s_y, s_z, s_idx, 3, xij)
            r3 = rij * rij * rij + 1e-8
            sx += xij[0] / r3
            sy += xij[1] / r3
            sz += xij[2] / r3
            rsum += rij
        rmean = rsum / N_NBRS
        fac = self.beta * rmean * rmean * d_vmax[0] * dt
        d_dpos[3 * d_idx] += fac * sx
        d_dpos[3 * d_idx + 1] += fac * sy
        d_dpos[3 * d_idx + 2] += fac * sz


class FickianShift(_PositionShift):
    r"""The Fickian position shift of [Lind2012]_ (eqs. 21-24) with the
    coefficient of [Skillen2013]_ (eq. 13), as PySPH's:

    .. math::

        \delta\mathbf{r}_i = -A\, h_i |\mathbf{u}_i| \Delta t \sum_j V_j
        (1 + f_{ij}) \nabla_i W_{ij}, \qquad
        f_{ij} = R \left(\frac{W_{ij}}{W(h_i/h_{dx}, h_i)}\right)^n

    (:math:`f_{ij} = 0` unless ``tensile_correction``), :math:`V_j =
    m_j/\rho_j`. Writes ``dpos`` (stride 3) and, in ``post_loop``, moves the
    particles by it (all after every shift is known; see :class:`SimpleShift`).
    :class:`FickianShiftVelocity` is psph's form of the same shift as an
    advection velocity, applied every step.

    Parameters
    ----------
    dest, sources
        The array to shift and its neighbours.
    fickian_const
        :math:`A` (10, as PySPH's default; its tool uses 4).
    tensile_const, tensile_pow
        :math:`R` and :math:`n` of the anti-pairing term (0.2 and 4).
    hdx
        :math:`h/\Delta p` (1).
    tensile_correction
        Add the anti-pairing term (False).
    """

    def __init__(self, dest: str, sources: Sources, fickian_const: float = 10,
                 tensile_const: float = 0.2, tensile_pow: float = 4, hdx: float = 1.0,
                 tensile_correction: bool = False) -> None:
        self.fickian_const = float(fickian_const)
        self.tensile_const = float(tensile_const)
        self.tensile_pow = float(tensile_pow)
        self.hdx = float(hdx)
        self.tensile_correction = bool(tensile_correction)
        super().__init__(dest, sources)


    def loop_all(self, d_idx, d_x, d_y, d_z, s_x, s_y, s_z, d_u, d_v, d_w, d_h, s_h, s_m,
                 s_rho, dt, d_dpos, SPH_KERNEL, NBRS, N_NBRS):
        k, s_idx = declare("int", 2)
        xij = declare("matrix(3)")
        dwij = declare("matrix(3)")
        dp = declare("matrix(3)")
        hi = d_h[d_idx]
        dp[0] = hi / self.hdx
        dp[1] = 0.0
        dp[2] = 0.0
        wdp = SPH_KERNEL.kernel(dp, dp[0], hi)
        gx = 0.0
        gy = 0.0
        gz = 0.0
        for k in range(N_NBRS):
            s_idx = NBRS[k]
            rij = pair_vector(d_x, d_y, d_z, d_idx, s_x, s_y, s_z, s_idx, 3, xij)
            hij = 0.5 * (hi + s_h[s_idx])
            SPH_KERNEL.gradient(xij, rij, hij, dwij)
            fij = 0.0
            if self.tensile_correction:
                fij = self.tensile_const * pow(SPH_KERNEL.kernel(xij, rij, hij) / wdp,
                                               self.tensile_pow)
            vj = s_m[s_idx] / s_rho[s_idx] * (1.0 + fij)
            gx += vj * dwij[0]
            gy += vj * dwij[1]
            gz += vj * dwij[2]
        speed = sqrt(d_u[d_idx] * d_u[d_idx] + d_v[d_idx] * d_v[d_idx] +
                     d_w[d_idx] * d_w[d_idx])
        fac = -self.fickian_const * hi * speed * dt
        d_dpos[3 * d_idx] += fac * gx
        d_dpos[3 * d_idx + 1] += fac * gy
        d_dpos[3 * d_idx + 2] += fac * gz


class CorrectVelocities(Equation):
    r"""Carry the velocity to the shifted position [XuStaLau2009]_ (eq. 34):

    .. math::

        \mathbf{u}_i \leftarrow \mathbf{u}_i + (\nabla\mathbf{u})_i \cdot
        \delta\mathbf{r}_i, \qquad
        \frac{\partial u_a}{\partial x_b}\Big|_i = -\sum_j V_j\,
        (u_{a,i} - u_{a,j}) \frac{\partial W_{ij}}{\partial x_b},

    with the shift ``dpos`` of :class:`SimpleShift` or :class:`FickianShift`
    (run them in an earlier group). Writes ``gradv`` (stride 9, ``3*b + a``
    holds :math:`\partial u_a/\partial x_b`, as PySPH) and ``u, v, w``.
    (PySPH 1.0b2 contracts the shift with the other index of the gradient,
    :math:`\partial u_b/\partial x_a`; the two agree when the gradient is
    symmetric.)
    """

    def initialize(self, d_idx, d_gradv):
        i = declare("int")
        for i in range(9):
            d_gradv[9 * d_idx + i] = 0.0

    def loop(self, d_idx, s_idx, s_m, s_rho, d_gradv, DWIJ, VIJ):
        a, b = declare("int", 2)
        vj = s_m[s_idx] / s_rho[s_idx]
        for a in range(3):
            for b in range(3):
                d_gradv[9 * d_idx + 3 * b + a] -= vj * VIJ[a] * DWIJ[b]

    def post_loop(self, d_idx, d_u, d_v, d_w, d_gradv, d_dpos):
        a, b = declare("int", 2)
        du = declare("matrix(3)")
        for a in range(3):
            du[a] = 0.0
            for b in range(3):
                du[a] += d_gradv[9 * d_idx + 3 * b + a] * d_dpos[3 * d_idx + b]
        d_u[d_idx] += du[0]
        d_v[d_idx] += du[1]
        d_w[d_idx] += du[2]


def __getattr__(name: str) -> Any:
    # PySPH's path to its shifting tool; the tool is a solver tool, so it
    # lives in psph.solver.tools (imported on first use: sph is below solver).
    if name == "ShiftPositions":
        from ...solver.tools import ShiftPositions
        return ShiftPositions
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
