r"""Weakly compressible SPH (WCSPH) equations, as in PySPH's ``pysph.sph.wc.basic``.

>>> from psph.sph.wc.basic import TaitEOS, MomentumEquation

Notation as in :mod:`psph.sph.basic_equations`: :math:`\mathbf{x}_{ij} =
\mathbf{x}_i - \mathbf{x}_j`, :math:`\mathbf{v}_{ij} = \mathbf{v}_i -
\mathbf{v}_j`, :math:`h_{ij} = (h_i + h_j)/2`, :math:`\bar\rho_{ij} = (\rho_i +
\rho_j)/2`, :math:`W_{ij} = W(r_{ij}, h_{ij})`, :math:`V_j = m_j/\rho_j` and
:math:`\eta^2 = 0.01 h_{ij}^2` (the precomputed ``EPS``).

References
----------
.. [Batchelor1967] G. K. Batchelor, "An Introduction to Fluid Dynamics",
   Cambridge University Press (1967).
.. [Monaghan1992] J. J. Monaghan, "Smoothed particle hydrodynamics",
   Annu. Rev. Astron. Astrophys. 30 (1992) 543-574.
.. [Monaghan1994] J. J. Monaghan, "Simulating free surface flows with SPH",
   J. Comput. Phys. 110 (1994) 399-406.
.. [Monaghan2000] J. J. Monaghan, "SPH without a tensile instability",
   J. Comput. Phys. 159 (2000) 290-311.
.. [Monaghan2005] J. J. Monaghan, "Smoothed particle hydrodynamics",
   Rep. Prog. Phys. 68 (2005) 1703-1759.
.. [HughesGraham2010] J. P. Hughes and D. I. Graham, "Comparison of
   incompressible and weakly-compressible SPH models for free-surface water
   flows", J. Hydraul. Res. 48 (2010) 105-117.
.. [Ferrari2009] A. Ferrari, M. Dumbser, E. F. Toro and A. Armanini, "A new
   3D parallel SPH scheme for free surface flows", Comput. Fluids 38 (2009)
   1203-1217.
.. [Antuono2010] M. Antuono, A. Colagrossi, S. Marrone and D. Molteni,
   "Free-surface flows solved by means of SPH schemes with numerical
   diffusive terms", Comput. Phys. Commun. 181 (2010) 532-549.
.. [Marrone2011] S. Marrone, M. Antuono, A. Colagrossi, G. Colicchio,
   D. Le Touze and G. Graziani, "delta-SPH model for simulating violent
   impact flows", Comput. Methods Appl. Mech. Engrg. 200 (2011) 1526-1542.
"""

from __future__ import annotations

from math import fabs, nan, pow
from typing import Any, Sequence, Union

from ..equation import Equation
from ..pair_helpers import monaghan_pi, tensile_term

__all__ = [
    "TaitEOS", "TaitEOSHGCorrection", "MomentumEquation", "UpdateSmoothingLengthFerrari",
    "ContinuityEquationDeltaSPHPreStep", "ContinuityEquationDeltaSPH",
    "MomentumEquationDeltaSPH",
]

Sources = Union[Sequence[str], str, None]


def _positive(owner: str, name: str, value: Any) -> float:
    v = float(value)
    if not v > 0.0:
        raise ValueError(f"{owner}: {name} must be positive, got {value!r}")
    return v


class TaitEOS(Equation):
    r"""The Tait equation of state [Batchelor1967]_, [Monaghan1994]_.

    .. math::

        p_i = p_0 + B \left[\left(\frac{\rho_i}{\rho_0}\right)^{\gamma}
        - 1\right], \qquad
        c_i = c_0 \left(\frac{\rho_i}{\rho_0}\right)^{(\gamma - 1)/2}, \qquad
        B = \frac{\rho_0 c_0^2}{\gamma}

    Writes ``p`` and the sound speed ``cs``. Usually in a
    ``Group(real=False)`` so that copies of other ranks' particles get their
    pressure too.

    Parameters
    ----------
    dest, sources
        Destination array; ``sources`` is unused (pass None).
    rho0
        Reference density :math:`\rho_0`.
    c0
        Reference speed of sound :math:`c_0`.
    gamma
        Polytropic exponent :math:`\gamma` (7 for water).
    p0
        Background pressure :math:`p_0`.
    """

    def __init__(self, dest: str, sources: Sources, rho0: float, c0: float, gamma: float,
                 p0: float = 0.0) -> None:
        name = self.__class__.__name__
        self.rho0 = _positive(name, "rho0", rho0)
        self.rho01 = 1.0 / self.rho0
        self.c0 = _positive(name, "c0", c0)
        self.gamma = _positive(name, "gamma", gamma)
        self.gamma1 = 0.5 * (self.gamma - 1.0)
        self.B = self.rho0 * self.c0 * self.c0 / self.gamma
        self.p0 = float(p0)
        super().__init__(dest, sources)

    def loop(self, d_idx, d_rho, d_p, d_cs):
        ratio = d_rho[d_idx] * self.rho01
        if self.gamma == 7.0:
            # Water's exponent: products instead of two calls to pow().
            r3 = ratio * ratio * ratio
            d_p[d_idx] = self.p0 + self.B * (r3 * r3 * ratio - 1.0)
            d_cs[d_idx] = self.c0 * r3
        else:
            d_p[d_idx] = self.p0 + self.B * (pow(ratio, self.gamma) - 1.0)
            d_cs[d_idx] = self.c0 * pow(ratio, self.gamma1)


class TaitEOSHGCorrection(Equation):
    r"""The Tait equation of state with the Hughes-Graham correction for
    boundary particles [HughesGraham2010]_.

    A boundary particle whose density fell below the reference density is
    reset to it, so that walls never pull the fluid:

    .. math::

        \rho_i \leftarrow \max(\rho_i, \rho_0), \qquad
        p_i = B \left[\left(\frac{\rho_i}{\rho_0}\right)^{\gamma} - 1\right],
        \qquad c_i = c_0 \left(\frac{\rho_i}{\rho_0}\right)^{(\gamma - 1)/2}

    with :math:`B = \rho_0 c_0^2/\gamma`. Writes ``rho`` (only where it was
    below :math:`\rho_0`), ``p`` and ``cs``.

    Parameters
    ----------
    dest, sources
        Destination array; ``sources`` is unused (pass None).
    rho0, c0, gamma
        As for :class:`TaitEOS`.
    """

    def __init__(self, dest: str, sources: Sources, rho0: float, c0: float,
                 gamma: float) -> None:
        name = self.__class__.__name__
        self.rho0 = _positive(name, "rho0", rho0)
        self.rho01 = 1.0 / self.rho0
        self.c0 = _positive(name, "c0", c0)
        self.gamma = _positive(name, "gamma", gamma)
        self.gamma1 = 0.5 * (self.gamma - 1.0)
        self.B = self.rho0 * self.c0 * self.c0 / self.gamma
        super().__init__(dest, sources)

    def loop(self, d_idx, d_rho, d_p, d_cs):
        if d_rho[d_idx] < self.rho0:
            d_rho[d_idx] = self.rho0
        ratio = d_rho[d_idx] * self.rho01
        if self.gamma == 7.0:
            r3 = ratio * ratio * ratio  # water's exponent without pow()
            d_p[d_idx] = self.B * (r3 * r3 * ratio - 1.0)
            d_cs[d_idx] = self.c0 * r3
        else:
            d_p[d_idx] = self.B * (pow(ratio, self.gamma) - 1.0)
            d_cs[d_idx] = self.c0 * pow(ratio, self.gamma1)


class MomentumEquation(Equation):
    r"""The WCSPH momentum equation: pressure gradient, Monaghan's artificial
    viscosity, gravity and optionally Monaghan's tensile correction
    [Monaghan1992]_, [Monaghan1994]_, [Monaghan2000]_, [Monaghan2005]_.

    .. math::

        \frac{d\mathbf{v}_i}{dt} = -\sum_j m_j \left(\frac{p_i}{\rho_i^2}
        + \frac{p_j}{\rho_j^2} + (R_i + R_j) f_{ij}^4 + \Pi_{ij}\right)
        \nabla_i W_{ij} + \mathbf{g}

    with the artificial viscosity

    .. math::

        \Pi_{ij} = \begin{cases}
            \dfrac{-\alpha \bar c_{ij} \mu_{ij} + \beta \mu_{ij}^2}{\bar\rho_{ij}},
                & \mathbf{v}_{ij}\cdot\mathbf{x}_{ij} < 0, \\
            0, & \text{otherwise},
        \end{cases}
        \qquad
        \mu_{ij} = \frac{h_{ij}\, \mathbf{v}_{ij}\cdot\mathbf{x}_{ij}}
                        {r_{ij}^2 + \eta^2},

    :math:`\bar c_{ij} = (c_i + c_j)/2` from the particles' sound speeds
    ``cs`` (written by :class:`TaitEOS`), and, when ``tensile_correction`` is
    on, :math:`f_{ij} = W_{ij} / W(\Delta p\, h_{ij}, h_{ij})` with
    :math:`\Delta p` the kernel's ``get_deltap()`` and

    .. math::

        R_i = \begin{cases} 0.01\, p_i/\rho_i^2, & p_i > 0, \\
                            0.2\, |p_i|/\rho_i^2, & p_i \le 0, \end{cases}

    (:math:`R = 0` when the correction is off).

    Time-step outputs: ``dt_cfl`` (zeroed in ``initialize``) becomes
    :math:`\max_j \left(c_0 + |\mu_{ij}|\right)` over neighbours with
    :math:`r_{ij}^2 > 10^{-12}`, the signal speed of
    Monaghan's criterion [Monaghan1992]_ with the same :math:`\eta^2` as
    :math:`\mu_{ij}` (so that two particles that come very close do not
    collapse the time step: without it the speed grows as :math:`1/r_{ij}`;
    PySPH divides by :math:`r_{ij}^2` alone), and
    ``dt_force`` :math:`= |d\mathbf{v}_i/dt|^2` including gravity (in
    ``post_loop``). ``initialize`` zeroes ``au, av, aw``.

    Parameters
    ----------
    dest, sources
        Destination and source arrays (fluid <- fluid and boundary).
    c0
        Reference speed of sound (for ``dt_cfl``).
    alpha, beta
        Artificial viscosity coefficients.
    gx, gy, gz
        Gravity (body force per unit mass).
    tensile_correction
        Add Monaghan's (2000) tensile instability correction.
    deltap
        psph extension: :math:`\Delta p` of the tensile correction as a
        fraction of :math:`h`; ``None`` (default) means the kernel's
        ``get_deltap()``, filled in by :meth:`set_kernel`. Needed only when
        ``tensile_correction`` is on.

    Notes
    -----
    psph has no precomputed ``WDP`` symbol and equations are built before the
    kernel is known, so with ``tensile_correction=True`` and no ``deltap``
    the equation must be given the kernel with :meth:`set_kernel` before the
    equations are compiled; compiling without it is an error that says so.
    :math:`W(\Delta p\, h_{ij}, h_{ij})` is evaluated with the kernel per pair.
    """

    def __init__(self, dest: str, sources: Sources, c0: float, alpha: float = 1.0,
                 beta: float = 1.0, gx: float = 0.0, gy: float = 0.0, gz: float = 0.0,
                 tensile_correction: bool = False, deltap: float | None = None) -> None:
        self.c0 = _positive(self.__class__.__name__, "c0", c0)
        self.alpha = float(alpha)
        self.beta = float(beta)
        self.gx = float(gx)
        self.gy = float(gy)
        self.gz = float(gz)
        self.tensile_correction = bool(tensile_correction)
        # NaN until known, so a correction switched on later cannot pass silently.
        self.deltap = nan if deltap is None else \
            _positive(self.__class__.__name__, "deltap", deltap)
        super().__init__(dest, sources)

    def set_kernel(self, kernel: Any) -> None:
        """Take :math:`\\Delta p` of the tensile correction from ``kernel``
        (unless ``deltap`` was given)."""
        if self.deltap != self.deltap:  # NaN: not given
            self.deltap = float(kernel.get_deltap())

    def parameters(self) -> dict[str, Any]:
        if self.tensile_correction and self.deltap != self.deltap:
            raise ValueError(
                f"{self.__class__.__name__}(dest={self.dest!r}): tensile_correction=True "
                "needs the kernel's deltap: call eq.set_kernel(kernel) or pass "
                "deltap=kernel.get_deltap()")
        return super().parameters()

    def _get_helpers_(self):
        return [monaghan_pi, tensile_term]

    def initialize(self, d_idx, d_au, d_av, d_aw, d_dt_cfl):
        d_au[d_idx] = 0.0
        d_av[d_idx] = 0.0
        d_aw[d_idx] = 0.0
        d_dt_cfl[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_rho, d_cs, d_p, d_au, d_av, d_aw, d_dt_cfl,
             s_m, s_rho, s_cs, s_p, VIJ, XIJ, HIJ, R2IJ, RHOIJ1, EPS, DWIJ, WIJ,
             SPH_KERNEL):
        rhoi21 = 1.0 / (d_rho[d_idx] * d_rho[d_idx])
        rhoj21 = 1.0 / (s_rho[s_idx] * s_rho[s_idx])
        vijdotxij = VIJ[0] * XIJ[0] + VIJ[1] * XIJ[1] + VIJ[2] * XIJ[2]
        piij = monaghan_pi(vijdotxij, 0.5 * (d_cs[d_idx] + s_cs[s_idx]), HIJ, R2IJ, EPS,
                           self.alpha, self.beta, RHOIJ1)

        # The CFL speed of this pair (the self pair has no direction):
        # c0 + |h v.x| / (r^2 + eta^2), divided out only when it beats the
        # maximum so far.
        if R2IJ > 1e-12:
            hvx = fabs(HIJ * vijdotxij)
            r2eta = R2IJ + EPS
            if hvx > (d_dt_cfl[d_idx] - self.c0) * r2eta:
                cfl = self.c0 + hvx / r2eta
                if cfl > d_dt_cfl[d_idx]:
                    d_dt_cfl[d_idx] = cfl

        tensile = 0.0
        if self.tensile_correction:
            fij = WIJ / SPH_KERNEL.kernel(XIJ, self.deltap * HIJ, HIJ)
            tensile = tensile_term(d_p[d_idx], d_p[d_idx] * rhoi21, s_p[s_idx],
                                   s_p[s_idx] * rhoj21, fij)

        tmp = -s_m[s_idx] * (d_p[d_idx] * rhoi21 + s_p[s_idx] * rhoj21 + tensile + piij)
        d_au[d_idx] += tmp * DWIJ[0]
        d_av[d_idx] += tmp * DWIJ[1]
        d_aw[d_idx] += tmp * DWIJ[2]

    def loop_pair(self, d_idx, s_idx, d_rho, s_rho, d_cs, s_cs, d_p, s_p, d_m, s_m,
                  d_au, d_av, d_aw, s_au, s_av, s_aw, d_dt_cfl, s_dt_cfl,
                  VIJ, XIJ, HIJ, R2IJ, RHOIJ1, EPS, DWIJ, WIJ, SPH_KERNEL):
        # Everything but the masses is symmetric in i and j, and
        # grad_j W_ji = -grad_i W_ij: the bracket serves both particles.
        rhoi21 = 1.0 / (d_rho[d_idx] * d_rho[d_idx])
        rhoj21 = 1.0 / (s_rho[s_idx] * s_rho[s_idx])
        vijdotxij = VIJ[0] * XIJ[0] + VIJ[1] * XIJ[1] + VIJ[2] * XIJ[2]
        piij = monaghan_pi(vijdotxij, 0.5 * (d_cs[d_idx] + s_cs[s_idx]), HIJ, R2IJ, EPS,
                           self.alpha, self.beta, RHOIJ1)

        if R2IJ > 1e-12:
            hvx = fabs(HIJ * vijdotxij)
            r2eta = R2IJ + EPS
            if (hvx > (d_dt_cfl[d_idx] - self.c0) * r2eta
                    or hvx > (s_dt_cfl[s_idx] - self.c0) * r2eta):
                cfl = self.c0 + hvx / r2eta
                if cfl > d_dt_cfl[d_idx]:
                    d_dt_cfl[d_idx] = cfl
                if cfl > s_dt_cfl[s_idx]:
                    s_dt_cfl[s_idx] = cfl

        tensile = 0.0
        if self.tensile_correction:
            fij = WIJ / SPH_KERNEL.kernel(XIJ, self.deltap * HIJ, HIJ)
            tensile = tensile_term(d_p[d_idx], d_p[d_idx] * rhoi21, s_p[s_idx],
                                   s_p[s_idx] * rhoj21, fij)

        bracket = d_p[d_idx] * rhoi21 + s_p[s_idx] * rhoj21 + tensile + piij
        tmpi = -s_m[s_idx] * bracket
        tmpj = d_m[d_idx] * bracket
        d_au[d_idx] += tmpi * DWIJ[0]
        d_av[d_idx] += tmpi * DWIJ[1]
        d_aw[d_idx] += tmpi * DWIJ[2]
        s_au[s_idx] += tmpj * DWIJ[0]
        s_av[s_idx] += tmpj * DWIJ[1]
        s_aw[s_idx] += tmpj * DWIJ[2]

    def post_loop(self, d_idx, d_au, d_av, d_aw, d_dt_force):
        d_au[d_idx] += self.gx
        d_av[d_idx] += self.gy
        d_aw[d_idx] += self.gz
        d_dt_force[d_idx] = (d_au[d_idx] * d_au[d_idx] + d_av[d_idx] * d_av[d_idx]
                             + d_aw[d_idx] * d_aw[d_idx])


class UpdateSmoothingLengthFerrari(Equation):
    r"""Smoothing length from the particle volume [Ferrari2009]_.

    .. math::

        h_i = h_{dx} \left(\frac{m_i}{\rho_i}\right)^{1/d}

    Parameters
    ----------
    dest, sources
        Destination array; ``sources`` is unused (pass None).
    dim
        Number of space dimensions :math:`d`.
    hdx
        Ratio :math:`h_{dx}` of the smoothing length to the particle spacing.
    """

    def __init__(self, dest: str, sources: Sources, dim: int, hdx: float) -> None:
        if dim not in (1, 2, 3):
            raise ValueError(f"UpdateSmoothingLengthFerrari: dim must be 1, 2 or 3, "
                             f"got {dim!r}")
        self.dim = int(dim)
        self.dim1 = 1.0 / self.dim
        self.hdx = _positive(self.__class__.__name__, "hdx", hdx)
        super().__init__(dest, sources)

    def loop(self, d_idx, d_m, d_rho, d_h):
        d_h[d_idx] = self.hdx * pow(d_m[d_idx] / d_rho[d_idx], self.dim1)


class ContinuityEquationDeltaSPHPreStep(Equation):
    r"""The density gradient used by the delta-SPH diffusion term
    [Antuono2010]_, [Marrone2011]_.

    .. math::

        \langle\nabla\rho\rangle_i = \sum_j (\rho_j - \rho_i)\, V_j\, \nabla_i W_{ij}

    Writes the stride-3 property ``gradrho`` (add it with
    ``pa.add_property('gradrho', stride=3)``). Antuono et al. use the
    renormalised kernel gradient here; put a gradient-correction equation
    before this one in the same group to get it.
    """

    def initialize(self, d_idx, d_gradrho):
        d_gradrho[3 * d_idx] = 0.0
        d_gradrho[3 * d_idx + 1] = 0.0
        d_gradrho[3 * d_idx + 2] = 0.0

    def loop(self, d_idx, s_idx, d_rho, d_gradrho, s_m, s_rho, DWIJ):
        tmp = (s_rho[s_idx] - d_rho[d_idx]) * s_m[s_idx] / s_rho[s_idx]
        d_gradrho[3 * d_idx] += tmp * DWIJ[0]
        d_gradrho[3 * d_idx + 1] += tmp * DWIJ[1]
        d_gradrho[3 * d_idx + 2] += tmp * DWIJ[2]


class ContinuityEquationDeltaSPH(Equation):
    r"""The delta-SPH density diffusion term of Antuono et al.
    [Antuono2010]_, [Marrone2011]_, added to ``arho``.

    .. math::

        \frac{d\rho_i}{dt} \mathrel{+}= \delta\, h_{ij}\, c_0 \sum_j
        \boldsymbol{\psi}_{ij} \cdot \nabla_i W_{ij}\, V_j, \qquad
        \boldsymbol{\psi}_{ij} = -2 (\rho_j - \rho_i)
        \frac{\mathbf{x}_{ij}}{r_{ij}^2 + \eta^2}
        - \left(\langle\nabla\rho\rangle_i + \langle\nabla\rho\rangle_j\right)

    with the gradients ``gradrho`` of :class:`ContinuityEquationDeltaSPHPreStep`
    (an earlier group). It has no ``initialize``: put it after a
    :class:`~psph.sph.basic_equations.ContinuityEquation` of the same
    destination in the same group. Sources: the fluid only.

    Parameters
    ----------
    dest, sources
        Destination and source arrays.
    c0
        Reference speed of sound.
    delta
        The diffusion coefficient :math:`\delta`.
    """

    def __init__(self, dest: str, sources: Sources, c0: float, delta: float = 0.1) -> None:
        self.c0 = _positive(self.__class__.__name__, "c0", c0)
        self.delta = float(delta)
        super().__init__(dest, sources)

    def loop(self, d_idx, s_idx, d_arho, d_rho, d_gradrho, s_m, s_rho, s_gradrho,
             DWIJ, XIJ, R2IJ, HIJ, EPS):
        i3 = 3 * d_idx
        j3 = 3 * s_idx
        rhoij = s_rho[s_idx] - d_rho[d_idx]
        fac = -2.0 * rhoij / (R2IJ + EPS)
        psi0 = fac * XIJ[0] - (d_gradrho[i3] + s_gradrho[j3])
        psi1 = fac * XIJ[1] - (d_gradrho[i3 + 1] + s_gradrho[j3 + 1])
        psi2 = fac * XIJ[2] - (d_gradrho[i3 + 2] + s_gradrho[j3 + 2])
        psidotdwij = psi0 * DWIJ[0] + psi1 * DWIJ[1] + psi2 * DWIJ[2]
        d_arho[d_idx] += self.delta * HIJ * self.c0 * psidotdwij * s_m[s_idx] / s_rho[s_idx]


class MomentumEquationDeltaSPH(Equation):
    r"""The artificial viscosity of the delta-SPH scheme [Marrone2011]_,
    [Antuono2010]_, added to ``au, av, aw``.

    .. math::

        \frac{d\mathbf{v}_i}{dt} \mathrel{+}= \alpha\, h_{ij}\, c_0\, \rho_0
        \sum_j \frac{\mathbf{v}_{ij}\cdot\mathbf{x}_{ij}}{r_{ij}^2 + \eta^2}
        \frac{V_j}{\rho_i} \nabla_i W_{ij}

    It has no ``initialize``: it adds to the accelerations of a
    :class:`MomentumEquation` (with ``alpha=0``) earlier in the same group.

    Parameters
    ----------
    dest, sources
        Destination and source arrays.
    rho0
        Reference density.
    c0
        Reference speed of sound.
    alpha
        The viscosity coefficient :math:`\alpha`.
    """

    def __init__(self, dest: str, sources: Sources, rho0: float, c0: float,
                 alpha: float = 1.0) -> None:
        name = self.__class__.__name__
        self.rho0 = _positive(name, "rho0", rho0)
        self.c0 = _positive(name, "c0", c0)
        self.alpha = float(alpha)
        super().__init__(dest, sources)

    def loop(self, d_idx, s_idx, d_rho, d_au, d_av, d_aw, s_m, s_rho, VIJ, XIJ, HIJ,
             R2IJ, EPS, DWIJ):
        vijdotxij = VIJ[0] * XIJ[0] + VIJ[1] * XIJ[1] + VIJ[2] * XIJ[2]
        tmp = (self.alpha * HIJ * self.c0 * self.rho0 * vijdotxij / (R2IJ + EPS)
               * s_m[s_idx] / (s_rho[s_idx] * d_rho[d_idx]))
        d_au[d_idx] += tmp * DWIJ[0]
        d_av[d_idx] += tmp * DWIJ[1]
        d_aw[d_idx] += tmp * DWIJ[2]
