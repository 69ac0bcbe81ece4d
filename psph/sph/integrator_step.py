r"""Integrator steppers: per-particle update rules in the equation language.

A stepper's ``initialize``, ``stage1``, ``stage2``... methods take ``d_idx``,
``d_<prop>`` arrays, ``t`` and ``dt``; psph compiles them like equations and
runs each over the local particles of the array it is attached to
(``PECIntegrator(fluid=WCSPHStep())``). ``dt`` is always the full time step;
a stepper takes the fraction its stage needs.
"""

from __future__ import annotations

from typing import Any

from .equation import Equation


class IntegratorStep:
    """Base class of steppers (define ``initialize``/``stageN`` methods)."""

    #: properties of which the evaluation must write at least one on the
    #: stepper's array (checked by :meth:`~psph.sph.integrator.Integrator.setup`
    #: when no Python runs among the groups): a stage that reads a rate
    #: nothing writes would silently step with its initial value
    rates_written: tuple[str, ...] = ()

    def parameters(self) -> dict[str, Any]:
        """Numeric attributes available as ``self.<name>`` in compiled stages."""
        return Equation.parameters(self)  # type: ignore[arg-type]

    def __repr__(self) -> str:
        return f"{self.__class__.__name__}()"


class EulerStep(IntegratorStep):
    r"""Forward (symplectic) Euler:

    .. math::

        \mathbf{u}^{n+1} = \mathbf{u}^n + \Delta t\, \mathbf{a}^n, \quad
        \mathbf{x}^{n+1} = \mathbf{x}^n + \Delta t\, \mathbf{u}^{n+1}, \quad
        \rho^{n+1} = \rho^n + \Delta t\, \frac{d\rho}{dt}^n.
    """

    def stage1(self, d_idx, d_u, d_v, d_w, d_au, d_av, d_aw, d_x, d_y, d_z, d_rho,
               d_arho, dt):
        d_u[d_idx] += dt * d_au[d_idx]
        d_v[d_idx] += dt * d_av[d_idx]
        d_w[d_idx] += dt * d_aw[d_idx]
        d_x[d_idx] += dt * d_u[d_idx]
        d_y[d_idx] += dt * d_v[d_idx]
        d_z[d_idx] += dt * d_w[d_idx]
        d_rho[d_idx] += dt * d_arho[d_idx]


class WCSPHStep(IntegratorStep):
    r"""The predictor-corrector (midpoint) step of weakly compressible SPH.

    With :math:`\mathbf{x}^0, \mathbf{u}^0, \rho^0` stored by ``initialize``,
    ``stage1`` predicts to the half step and ``stage2`` corrects over the
    whole step with the accelerations evaluated at the half step:

    .. math::

        \phi^{n+1/2} = \phi^0 + \tfrac{\Delta t}{2}\, \dot\phi^{n}, \qquad
        \phi^{n+1} = \phi^0 + \Delta t\, \dot\phi^{n+1/2},

    for :math:`\phi = (\mathbf{u}, \mathbf{x}, \rho)` and
    :math:`\dot\phi = (\mathbf{a}, \mathbf{a}_x, \dot\rho)`, where
    :math:`\mathbf{a}_x` (``ax, ay, az``) is the transport velocity (the
    velocity, or its XSPH correction).
    """

    def initialize(self, d_idx, d_x0, d_y0, d_z0, d_x, d_y, d_z, d_u0, d_v0, d_w0, d_u,
                   d_v, d_w, d_rho0, d_rho):
        d_x0[d_idx] = d_x[d_idx]
        d_y0[d_idx] = d_y[d_idx]
        d_z0[d_idx] = d_z[d_idx]
        d_u0[d_idx] = d_u[d_idx]
        d_v0[d_idx] = d_v[d_idx]
        d_w0[d_idx] = d_w[d_idx]
        d_rho0[d_idx] = d_rho[d_idx]

    def stage1(self, d_idx, d_x0, d_y0, d_z0, d_x, d_y, d_z, d_u0, d_v0, d_w0, d_u, d_v,
               d_w, d_rho0, d_rho, d_au, d_av, d_aw, d_ax, d_ay, d_az, d_arho, dt):
        dtb2 = 0.5 * dt
        d_u[d_idx] = d_u0[d_idx] + dtb2 * d_au[d_idx]
        d_v[d_idx] = d_v0[d_idx] + dtb2 * d_av[d_idx]
        d_w[d_idx] = d_w0[d_idx] + dtb2 * d_aw[d_idx]
        d_x[d_idx] = d_x0[d_idx] + dtb2 * d_ax[d_idx]
        d_y[d_idx] = d_y0[d_idx] + dtb2 * d_ay[d_idx]
        d_z[d_idx] = d_z0[d_idx] + dtb2 * d_az[d_idx]
        d_rho[d_idx] = d_rho0[d_idx] + dtb2 * d_arho[d_idx]

    def stage2(self, d_idx, d_x0, d_y0, d_z0, d_x, d_y, d_z, d_u0, d_v0, d_w0, d_u, d_v,
               d_w, d_rho0, d_rho, d_au, d_av, d_aw, d_ax, d_ay, d_az, d_arho, dt):
        d_u[d_idx] = d_u0[d_idx] + dt * d_au[d_idx]
        d_v[d_idx] = d_v0[d_idx] + dt * d_av[d_idx]
        d_w[d_idx] = d_w0[d_idx] + dt * d_aw[d_idx]
        d_x[d_idx] = d_x0[d_idx] + dt * d_ax[d_idx]
        d_y[d_idx] = d_y0[d_idx] + dt * d_ay[d_idx]
        d_z[d_idx] = d_z0[d_idx] + dt * d_az[d_idx]
        d_rho[d_idx] = d_rho0[d_idx] + dt * d_arho[d_idx]


class WCSPHTVDRK3Step(IntegratorStep):
    r"""The stages of :class:`~psph.sph.integrator.TVDRK3Integrator` (Shu &
    Osher 1988) for :math:`\phi = (\mathbf{u}, \mathbf{x}, \rho)` with the
    rates :math:`\dot\phi = (\mathbf{a}, \mathbf{a}_x, \dot\rho)` of the
    evaluation before each stage and :math:`\phi^0` stored by ``initialize``:

    .. math::

        \phi^{(1)} = \phi^0 + \Delta t\, \dot\phi^0, \qquad
        \phi^{(2)} = \tfrac34 \phi^0 + \tfrac14 (\phi^{(1)} + \Delta t\, \dot\phi^{(1)}),
        \qquad
        \phi^{n+1} = \tfrac13 \phi^0 + \tfrac23 (\phi^{(2)} + \Delta t\, \dot\phi^{(2)}).
    """

    # (the state at the step's start, as WCSPHStep stores it)
    initialize = WCSPHStep.initialize

    def stage1(self, d_idx, d_x0, d_y0, d_z0, d_x, d_y, d_z, d_u0, d_v0, d_w0, d_u, d_v,
               d_w, d_rho0, d_rho, d_au, d_av, d_aw, d_ax, d_ay, d_az, d_arho, dt):
        d_u[d_idx] = d_u0[d_idx] + dt * d_au[d_idx]
        d_v[d_idx] = d_v0[d_idx] + dt * d_av[d_idx]
        d_w[d_idx] = d_w0[d_idx] + dt * d_aw[d_idx]
        d_x[d_idx] = d_x0[d_idx] + dt * d_ax[d_idx]
        d_y[d_idx] = d_y0[d_idx] + dt * d_ay[d_idx]
        d_z[d_idx] = d_z0[d_idx] + dt * d_az[d_idx]
        d_rho[d_idx] = d_rho0[d_idx] + dt * d_arho[d_idx]

    def stage2(self, d_idx, d_x0, d_y0, d_z0, d_x, d_y, d_z, d_u0, d_v0, d_w0, d_u, d_v,
               d_w, d_rho0, d_rho, d_au, d_av, d_aw, d_ax, d_ay, d_az, d_arho, dt):
        d_u[d_idx] = 0.75 * d_u0[d_idx] + 0.25 * (d_u[d_idx] + dt * d_au[d_idx])
        d_v[d_idx] = 0.75 * d_v0[d_idx] + 0.25 * (d_v[d_idx] + dt * d_av[d_idx])
        d_w[d_idx] = 0.75 * d_w0[d_idx] + 0.25 * (d_w[d_idx] + dt * d_aw[d_idx])
        d_x[d_idx] = 0.75 * d_x0[d_idx] + 0.25 * (d_x[d_idx] + dt * d_ax[d_idx])
        d_y[d_idx] = 0.75 * d_y0[d_idx] + 0.25 * (d_y[d_idx] + dt * d_ay[d_idx])
        d_z[d_idx] = 0.75 * d_z0[d_idx] + 0.25 * (d_z[d_idx] + dt * d_az[d_idx])
        d_rho[d_idx] = 0.75 * d_rho0[d_idx] + 0.25 * (d_rho[d_idx] + dt * d_arho[d_idx])

    def stage3(self, d_idx, d_x0, d_y0, d_z0, d_x, d_y, d_z, d_u0, d_v0, d_w0, d_u, d_v,
               d_w, d_rho0, d_rho, d_au, d_av, d_aw, d_ax, d_ay, d_az, d_arho, dt):
        a = 1.0 / 3.0
        b = 2.0 / 3.0
        d_u[d_idx] = a * d_u0[d_idx] + b * (d_u[d_idx] + dt * d_au[d_idx])
        d_v[d_idx] = a * d_v0[d_idx] + b * (d_v[d_idx] + dt * d_av[d_idx])
        d_w[d_idx] = a * d_w0[d_idx] + b * (d_w[d_idx] + dt * d_aw[d_idx])
        d_x[d_idx] = a * d_x0[d_idx] + b * (d_x[d_idx] + dt * d_ax[d_idx])
        d_y[d_idx] = a * d_y0[d_idx] + b * (d_y[d_idx] + dt * d_ay[d_idx])
        d_z[d_idx] = a * d_z0[d_idx] + b * (d_z[d_idx] + dt * d_az[d_idx])
        d_rho[d_idx] = a * d_rho0[d_idx] + b * (d_rho[d_idx] + dt * d_arho[d_idx])


class WCSPHBoundaryStep(IntegratorStep):
    r"""For fixed solid particles under dynamic boundary conditions: density
    evolves by the continuity equation, positions do not move.

    .. math::

        \rho^{n+1/2} = \rho^0 + \tfrac{\Delta t}{2}\dot\rho^n, \qquad
        \rho^{n+1} = \rho^0 + \Delta t\, \dot\rho^{n+1/2}.
    """

    def initialize(self, d_idx, d_rho0, d_rho):
        d_rho0[d_idx] = d_rho[d_idx]

    def stage1(self, d_idx, d_rho0, d_rho, d_arho, dt):
        d_rho[d_idx] = d_rho0[d_idx] + 0.5 * dt * d_arho[d_idx]

    def stage2(self, d_idx, d_rho0, d_rho, d_arho, dt):
        d_rho[d_idx] = d_rho0[d_idx] + dt * d_arho[d_idx]


class WCSPHTVDRK3BoundaryStep(IntegratorStep):
    r""":class:`WCSPHTVDRK3Step` for fixed solid particles under dynamic boundary
    conditions (psph's): the density alone, by the same three stages.

    .. math::

        \rho^{(1)} = \rho^0 + \Delta t\, \dot\rho^0, \quad
        \rho^{(2)} = \tfrac34 \rho^0 + \tfrac14 (\rho^{(1)} + \Delta t\, \dot\rho^{(1)}),
        \quad
        \rho^{n+1} = \tfrac13 \rho^0 + \tfrac23 (\rho^{(2)} + \Delta t\, \dot\rho^{(2)}).
    """

    # (the density at the step's start, as WCSPHBoundaryStep stores it)
    initialize = WCSPHBoundaryStep.initialize

    def stage1(self, d_idx, d_rho0, d_rho, d_arho, dt):
        d_rho[d_idx] = d_rho0[d_idx] + dt * d_arho[d_idx]

    def stage2(self, d_idx, d_rho0, d_rho, d_arho, dt):
        d_rho[d_idx] = 0.75 * d_rho0[d_idx] + 0.25 * (d_rho[d_idx] + dt * d_arho[d_idx])

    def stage3(self, d_idx, d_rho0, d_rho, d_arho, dt):
        a = 1.0 / 3.0
        b = 2.0 / 3.0
        d_rho[d_idx] = a * d_rho0[d_idx] + b * (d_rho[d_idx] + dt * d_arho[d_idx])


class WCSPHClampedBoundaryStep(WCSPHBoundaryStep):
    r""":class:`WCSPHBoundaryStep` whose density never falls below ``rho_ref``:
    the Hughes-Graham correction on the density the step integrates.

    .. math::

        \rho^{n+1/2} = \max\left(\rho^0 + \tfrac{\Delta t}{2}\dot\rho^n,\ \rho_{ref}\right),
        \qquad
        \rho^{n+1} = \max\left(\rho^0 + \Delta t\, \dot\rho^{n+1/2},\ \rho_{ref}\right).

    :class:`~psph.sph.wc.basic.TaitEOSHGCorrection` resets only the density
    the evaluation sees: the corrector then recomputes the wall's density
    from the step's stored start, which was never reset, so the deficit left
    by water moving off a wall accumulates from step to step (wall densities
    of 370-800 kg/m^3 in the 3D dam break at dx = 0.04), and such a wall
    pushes back only after water has compressed it through the whole deficit:
    fluid particles then sink into it. Clamping the integrated density, as
    DualSPHysics does for its dynamic boundaries, keeps the wall ready to push.

    Parameters
    ----------
    rho_ref
        The least density (the fluid's reference density), > 0.
    """

    def __init__(self, rho_ref: float) -> None:
        if not rho_ref > 0.0:
            raise ValueError(f"WCSPHClampedBoundaryStep: rho_ref must be > 0, got {rho_ref!r}")
        self.rho_ref = float(rho_ref)

    def stage1(self, d_idx, d_rho0, d_rho, d_arho, dt):
        d_rho[d_idx] = max(d_rho0[d_idx] + 0.5 * dt * d_arho[d_idx], self.rho_ref)

    def stage2(self, d_idx, d_rho0, d_rho, d_arho, dt):
        d_rho[d_idx] = max(d_rho0[d_idx] + dt * d_arho[d_idx], self.rho_ref)

    def __repr__(self) -> str:
        return f"{self.__class__.__name__}(rho_ref={self.rho_ref!r})"


class TransportVelocityStep(IntegratorStep):
    r"""Kick-drift-kick step of the transport-velocity formulation (Adami, Hu
    & Adams 2013), PySPH's two stages: ``stage1`` kicks the momentum velocity
    :math:`\mathbf{u}` by half a step, sets the transport velocity
    :math:`\tilde{\mathbf{u}}` (``uhat``) from it and the background-pressure
    acceleration ``auhat`` and drifts the particles with it; after the
    evaluation at the new positions ``stage2`` kicks again and records the
    speed squared ``vmag2``.

    .. math::

        \mathbf{u}^{n+1/2} = \mathbf{u}^n + \tfrac{\Delta t}{2}\mathbf{a}^n,\quad
        \tilde{\mathbf{u}}^{n+1/2} = \mathbf{u}^{n+1/2} +
            \tfrac{\Delta t}{2}\mathbf{a}_{bg}^n,\quad
        \mathbf{x}^{n+1} = \mathbf{x}^n + \Delta t\, \tilde{\mathbf{u}}^{n+1/2},\quad
        \mathbf{u}^{n+1} = \mathbf{u}^{n+1/2} + \tfrac{\Delta t}{2}\mathbf{a}^{n+1}.

    Run it with :class:`~psph.sph.integrator.PECIntegrator` (as PySPH's
    TVF scheme does; the evaluation is at :math:`t + \Delta t/2` in time,
    at the new positions) or
    :class:`~psph.sph.integrator.PECTransportIntegrator` (the same with the
    evaluation at :math:`t + \Delta t`).
    """

    def stage1(self, d_idx, d_u, d_v, d_w, d_au, d_av, d_aw, d_uhat, d_vhat, d_what,
               d_auhat, d_avhat, d_awhat, d_x, d_y, d_z, dt):
        dtb2 = 0.5 * dt
        d_u[d_idx] += dtb2 * d_au[d_idx]
        d_v[d_idx] += dtb2 * d_av[d_idx]
        d_w[d_idx] += dtb2 * d_aw[d_idx]
        d_uhat[d_idx] = d_u[d_idx] + dtb2 * d_auhat[d_idx]
        d_vhat[d_idx] = d_v[d_idx] + dtb2 * d_avhat[d_idx]
        d_what[d_idx] = d_w[d_idx] + dtb2 * d_awhat[d_idx]
        d_x[d_idx] += dt * d_uhat[d_idx]
        d_y[d_idx] += dt * d_vhat[d_idx]
        d_z[d_idx] += dt * d_what[d_idx]

    def stage2(self, d_idx, d_u, d_v, d_w, d_au, d_av, d_aw, d_vmag2, dt):
        dtb2 = 0.5 * dt
        d_u[d_idx] += dtb2 * d_au[d_idx]
        d_v[d_idx] += dtb2 * d_av[d_idx]
        d_w[d_idx] += dtb2 * d_aw[d_idx]
        d_vmag2[d_idx] = (d_u[d_idx] * d_u[d_idx] + d_v[d_idx] * d_v[d_idx] +
                          d_w[d_idx] * d_w[d_idx])


class _PrescribedMotionStep(IntegratorStep):
    """Stores the start-of-step positions and velocities of a moving boundary."""

    def initialize(self, d_idx, d_x, d_y, d_z, d_x0, d_y0, d_z0, d_u, d_v, d_w, d_u0,
                   d_v0, d_w0):
        d_x0[d_idx] = d_x[d_idx]
        d_y0[d_idx] = d_y[d_idx]
        d_z0[d_idx] = d_z[d_idx]
        d_u0[d_idx] = d_u[d_idx]
        d_v0[d_idx] = d_v[d_idx]
        d_w0[d_idx] = d_w[d_idx]


class TwoStageRigidBodyStep(_PrescribedMotionStep):
    r"""Moves boundary particles with a prescribed velocity or acceleration
    (PySPH's name): a paddle, a piston, a moving obstacle or tank.

    The application prescribes the motion: it sets ``u, v, w`` (for instance
    in ``pre_step``) or ``au, av, aw`` (with an equation). Nothing here reacts
    to the fluid's forces: bodies moved by the fluid (rigid-body dynamics) are
    not in psph. Each stage advances from the start-of-step state
    (``initialize``) by :math:`\tau = \Delta t/2` (``stage1``) and
    :math:`\tau = \Delta t` (``stage2``), moving with the time-centred
    velocity, which makes a constant acceleration's motion exact:

    .. math::

        \mathbf{u} = \mathbf{u}^0 + \tau\, \mathbf{a}, \qquad
        \mathbf{x} = \mathbf{x}^0 + \tfrac{\tau}{2}\,(\mathbf{u} + \mathbf{u}^0).
    """

    def stage1(self, d_idx, d_x, d_y, d_z, d_x0, d_y0, d_z0, d_u, d_v, d_w, d_u0, d_v0,
               d_w0, d_au, d_av, d_aw, dt):
        tau = 0.5 * dt
        d_u[d_idx] = d_u0[d_idx] + tau * d_au[d_idx]
        d_v[d_idx] = d_v0[d_idx] + tau * d_av[d_idx]
        d_w[d_idx] = d_w0[d_idx] + tau * d_aw[d_idx]
        d_x[d_idx] = d_x0[d_idx] + 0.5 * tau * (d_u[d_idx] + d_u0[d_idx])
        d_y[d_idx] = d_y0[d_idx] + 0.5 * tau * (d_v[d_idx] + d_v0[d_idx])
        d_z[d_idx] = d_z0[d_idx] + 0.5 * tau * (d_w[d_idx] + d_w0[d_idx])

    def stage2(self, d_idx, d_x, d_y, d_z, d_x0, d_y0, d_z0, d_u, d_v, d_w, d_u0, d_v0,
               d_w0, d_au, d_av, d_aw, dt):
        d_u[d_idx] = d_u0[d_idx] + dt * d_au[d_idx]
        d_v[d_idx] = d_v0[d_idx] + dt * d_av[d_idx]
        d_w[d_idx] = d_w0[d_idx] + dt * d_aw[d_idx]
        d_x[d_idx] = d_x0[d_idx] + 0.5 * dt * (d_u[d_idx] + d_u0[d_idx])
        d_y[d_idx] = d_y0[d_idx] + 0.5 * dt * (d_v[d_idx] + d_v0[d_idx])
        d_z[d_idx] = d_z0[d_idx] + 0.5 * dt * (d_w[d_idx] + d_w0[d_idx])


class OneStageRigidBodyStep(_PrescribedMotionStep):
    r"""Moves boundary particles with a prescribed acceleration once per
    step, in the last stage of a two-stage integrator (PySPH's name).

    As :class:`TwoStageRigidBodyStep`, the application prescribes ``au, av,
    aw`` (or ``u, v, w``); the boundary stays where it is during the first
    stage and the evaluation at the half step, then ``stage2`` adds the whole
    step, with the time-centred velocity:

    .. math::

        \mathbf{u} \leftarrow \mathbf{u} + \Delta t\, \mathbf{a}, \qquad
        \mathbf{x} \leftarrow \mathbf{x} + \tfrac{\Delta t}{2}\,(\mathbf{u} + \mathbf{u}^0).

    With a one-stage integrator (``EulerIntegrator``) it never moves.
    """

    def stage1(self, d_idx, d_x, d_y, d_z, d_x0, d_y0, d_z0, d_u, d_v, d_w, d_u0, d_v0,
               d_w0, d_au, d_av, d_aw, dt):
        # The boundary waits for the half-step evaluation. Both stages take
        # PySPH's arguments, in its order, for scripts that call them.
        pass

    def stage2(self, d_idx, d_x, d_y, d_z, d_x0, d_y0, d_z0, d_u, d_v, d_w, d_u0, d_v0,
               d_w0, d_au, d_av, d_aw, dt):
        d_u[d_idx] += dt * d_au[d_idx]
        d_v[d_idx] += dt * d_av[d_idx]
        d_w[d_idx] += dt * d_aw[d_idx]
        d_x[d_idx] += 0.5 * dt * (d_u[d_idx] + d_u0[d_idx])
        d_y[d_idx] += 0.5 * dt * (d_v[d_idx] + d_v0[d_idx])
        d_z[d_idx] += 0.5 * dt * (d_w[d_idx] + d_w0[d_idx])


# The coefficients of the position-extended Forest-Ruth-like scheme
# (Omelyan, Mryglod & Folk 2002, Comput. Phys. Commun. 146, 188, eq. 20:
# the fourth-order splitting with the smallest error constant of its family).
PEFRL_XI = 0.1786178958448091
PEFRL_LAMBDA = -0.2123418310626054
PEFRL_CHI = -0.06626458266981849


class LeapFrogStep(IntegratorStep):
    r"""Drift-kick-drift leap-frog (the Störmer-Verlet splitting) of
    :class:`~psph.sph.integrator.LeapFrogIntegrator`, with PySPH's stages.

    ``stage1`` drifts half a step; after the evaluation there ``stage2``
    kicks the velocity, density and thermal energy over the whole step with
    the rates of that evaluation and drifts the second half:

    .. math::

        \mathbf{x}^{n+1/2} = \mathbf{x}^n + \tfrac{\Delta t}{2}
            (\mathbf{u}^n + \delta\mathbf{u}), \qquad
        \psi^{n+1} = \psi^n + \Delta t\, \dot\psi^{n+1/2}, \qquad
        \mathbf{x}^{n+1} = \mathbf{x}^{n+1/2} + \tfrac{\Delta t}{2}
            (\mathbf{u}^{n+1} + \delta\mathbf{u}),

    for :math:`\psi = (\mathbf{u}, \rho, e)` with the rates
    :math:`(\mathbf{a}, \dot\rho, \dot e)` (``au, arho, ae``), where
    :math:`\delta\mathbf{u}` (``ax, ay, az``) is a correction of the drift
    *alone*, such as
    :class:`~psph.sph.basic_equations.XSPHCorrectionForLeapFrog` writes
    (zero for none); an equation that writes the whole transport velocity
    into ``ax`` (``XSPHCorrection``) would count the velocity twice. The
    arrays need ``e`` and ``ae``, as in PySPH.

    Symplectic and second order for forces that depend on the positions
    alone; a rate that depends on the velocity or the density (viscosity,
    the continuity equation, a pressure from an integrated density) is
    evaluated with their start-of-step values, which makes those terms
    first order (measured on a damped spring in tests/test_integrator.py).
    """

    def stage1(self, d_idx, d_x, d_y, d_z, d_u, d_v, d_w, d_ax, d_ay, d_az, dt):
        dtb2 = 0.5 * dt
        d_x[d_idx] += dtb2 * (d_u[d_idx] + d_ax[d_idx])
        d_y[d_idx] += dtb2 * (d_v[d_idx] + d_ay[d_idx])
        d_z[d_idx] += dtb2 * (d_w[d_idx] + d_az[d_idx])

    def stage2(self, d_idx, d_x, d_y, d_z, d_u, d_au, d_v, d_av, d_w, d_aw, d_ax, d_ay,
               d_az, d_rho, d_arho, d_e, d_ae, dt):
        d_u[d_idx] += dt * d_au[d_idx]
        d_v[d_idx] += dt * d_av[d_idx]
        d_w[d_idx] += dt * d_aw[d_idx]
        d_rho[d_idx] += dt * d_arho[d_idx]
        d_e[d_idx] += dt * d_ae[d_idx]
        dtb2 = 0.5 * dt
        d_x[d_idx] += dtb2 * (d_u[d_idx] + d_ax[d_idx])
        d_y[d_idx] += dtb2 * (d_v[d_idx] + d_ay[d_idx])
        d_z[d_idx] += dtb2 * (d_w[d_idx] + d_az[d_idx])


class PEFRLStep(IntegratorStep):
    r"""The five stages of :class:`~psph.sph.integrator.PEFRLIntegrator`, the
    position-extended Forest-Ruth-like scheme of Omelyan, Mryglod & Folk
    (2002, eq. 20), with PySPH's stages: drifts of the positions alternate
    with kicks of :math:`\psi = (\mathbf{u}, \rho, e)`,

    .. math::

        \mathbf{x} \mathrel{+}= \xi\Delta t\,(\mathbf{u} + \delta\mathbf{u}),\;
        \psi \mathrel{+}= \tfrac{1 - 2\lambda}{2}\Delta t\,\dot\psi,\;
        \mathbf{x} \mathrel{+}= \chi\Delta t\,(\mathbf{u} + \delta\mathbf{u}),\;
        \psi \mathrel{+}= \lambda\Delta t\,\dot\psi,\;
        \mathbf{x} \mathrel{+}= (1 - 2(\chi + \xi))\Delta t\,(\mathbf{u} + \delta\mathbf{u}),

    then the same kicks and drifts in the reverse order (a symmetric
    scheme), with :math:`\xi = 0.1786178958448091`,
    :math:`\lambda = -0.2123418310626054` and
    :math:`\chi = -0.06626458266981849`. Each kick uses the rates
    :math:`(\mathbf{a}, \dot\rho, \dot e)` of the evaluation just before it
    (four a step). :math:`\delta\mathbf{u}` (``ax, ay, az``) is a correction
    of the drift alone, as for :class:`LeapFrogStep`; the arrays need ``e``
    and ``ae``.

    Symplectic and fourth order for forces that depend on the positions
    alone; terms that depend on the velocity or the density are first order
    (as for :class:`LeapFrogStep`).
    """

    def __init__(self) -> None:
        self.xi = PEFRL_XI
        self.lamda = PEFRL_LAMBDA
        self.chi = PEFRL_CHI

    def stage1(self, d_idx, d_x, d_y, d_z, d_u, d_v, d_w, d_ax, d_ay, d_az, dt):
        f = self.xi * dt
        d_x[d_idx] += f * (d_u[d_idx] + d_ax[d_idx])
        d_y[d_idx] += f * (d_v[d_idx] + d_ay[d_idx])
        d_z[d_idx] += f * (d_w[d_idx] + d_az[d_idx])

    def stage2(self, d_idx, d_x, d_y, d_z, d_u, d_au, d_v, d_av, d_w, d_aw, d_ax, d_ay,
               d_az, d_rho, d_arho, d_e, d_ae, dt):
        k = 0.5 * (1.0 - 2.0 * self.lamda) * dt
        d_u[d_idx] += k * d_au[d_idx]
        d_v[d_idx] += k * d_av[d_idx]
        d_w[d_idx] += k * d_aw[d_idx]
        d_rho[d_idx] += k * d_arho[d_idx]
        d_e[d_idx] += k * d_ae[d_idx]
        f = self.chi * dt
        d_x[d_idx] += f * (d_u[d_idx] + d_ax[d_idx])
        d_y[d_idx] += f * (d_v[d_idx] + d_ay[d_idx])
        d_z[d_idx] += f * (d_w[d_idx] + d_az[d_idx])

    def stage3(self, d_idx, d_x, d_y, d_z, d_u, d_au, d_v, d_av, d_w, d_aw, d_ax, d_ay,
               d_az, d_rho, d_arho, d_e, d_ae, dt):
        k = self.lamda * dt
        d_u[d_idx] += k * d_au[d_idx]
        d_v[d_idx] += k * d_av[d_idx]
        d_w[d_idx] += k * d_aw[d_idx]
        d_rho[d_idx] += k * d_arho[d_idx]
        d_e[d_idx] += k * d_ae[d_idx]
        f = (1.0 - 2.0 * (self.chi + self.xi)) * dt
        d_x[d_idx] += f * (d_u[d_idx] + d_ax[d_idx])
        d_y[d_idx] += f * (d_v[d_idx] + d_ay[d_idx])
        d_z[d_idx] += f * (d_w[d_idx] + d_az[d_idx])

    def stage4(self, d_idx, d_x, d_y, d_z, d_u, d_au, d_v, d_av, d_w, d_aw, d_ax, d_ay,
               d_az, d_rho, d_arho, d_e, d_ae, dt):
        k = self.lamda * dt
        d_u[d_idx] += k * d_au[d_idx]
        d_v[d_idx] += k * d_av[d_idx]
        d_w[d_idx] += k * d_aw[d_idx]
        d_rho[d_idx] += k * d_arho[d_idx]
        d_e[d_idx] += k * d_ae[d_idx]
        f = self.chi * dt
        d_x[d_idx] += f * (d_u[d_idx] + d_ax[d_idx])
        d_y[d_idx] += f * (d_v[d_idx] + d_ay[d_idx])
        d_z[d_idx] += f * (d_w[d_idx] + d_az[d_idx])

    def stage5(self, d_idx, d_x, d_y, d_z, d_u, d_au, d_v, d_av, d_w, d_aw, d_ax, d_ay,
               d_az, d_rho, d_arho, d_e, d_ae, dt):
        k = 0.5 * (1.0 - 2.0 * self.lamda) * dt
        d_u[d_idx] += k * d_au[d_idx]
        d_v[d_idx] += k * d_av[d_idx]
        d_w[d_idx] += k * d_aw[d_idx]
        d_rho[d_idx] += k * d_arho[d_idx]
        d_e[d_idx] += k * d_ae[d_idx]
        f = self.xi * dt
        d_x[d_idx] += f * (d_u[d_idx] + d_ax[d_idx])
        d_y[d_idx] += f * (d_v[d_idx] + d_ay[d_idx])
        d_z[d_idx] += f * (d_w[d_idx] + d_az[d_idx])


class VerletSymplecticWCSPHStep(IntegratorStep):
    r"""The symplectic drift-kick-drift Verlet step of Monaghan (2005, Rep.
    Prog. Phys. 68, 1703, eqs. 5.39-5.41), for
    :class:`~psph.sph.integrator.PECIntegrator`: ``stage1`` drifts half a
    step with the velocity; after the evaluation at the half step
    ``stage2`` kicks the velocity over the whole step and drifts the second
    half with the *new* velocity,

    .. math::

        \mathbf{x}^{n+1/2} = \mathbf{x}^n + \tfrac{\Delta t}{2}\mathbf{u}^n, \qquad
        \mathbf{u}^{n+1} = \mathbf{u}^n + \Delta t\, \mathbf{a}^{n+1/2}, \qquad
        \mathbf{x}^{n+1} = \mathbf{x}^{n+1/2} + \tfrac{\Delta t}{2}
            (\mathbf{u}^{n+1} + \delta\mathbf{u}),

    where the drift's correction :math:`\delta\mathbf{u} = \mathbf{a}_x -
    \mathbf{u}^n` is what the evaluation's transport velocity ``ax, ay, az``
    (``XSPHCorrection``'s velocity plus correction) adds to the velocity
    (zero when ``ax`` is the velocity). The density is not integrated:
    compute it by summation (``SummationDensity``), as in PySPH.

    An equation must write ``ax, ay, az`` at every evaluation
    (``XSPHCorrection``, or ``ax = u``): with none, :math:`\delta\mathbf{u} =
    -\mathbf{u}^n` would halve the drift (PySPH's drifts half as far too);
    :meth:`~psph.sph.integrator.Integrator.setup` refuses it, naming the array.

    Symplectic and second order for forces that depend on the positions
    alone; a force that depends on the velocity (viscosity) is evaluated
    with :math:`\mathbf{u}^n`, which makes that term first order.

    PySPH 1.0b2's stage drifts the second half with ``ax`` itself, the
    velocity *before* the kick: that makes its positions first order and,
    on a spring, its energy grow without bound (docs/porting.md). Both agree
    to round-off when ``ax`` is a velocity that does not change in the step.
    """

    rates_written = ("ax", "ay", "az")

    def stage1(self, d_idx, d_x, d_y, d_z, d_u, d_v, d_w, dt):
        dtb2 = 0.5 * dt
        d_x[d_idx] += dtb2 * d_u[d_idx]
        d_y[d_idx] += dtb2 * d_v[d_idx]
        d_z[d_idx] += dtb2 * d_w[d_idx]

    def stage2(self, d_idx, d_x, d_y, d_z, d_ax, d_ay, d_az, d_u, d_v, d_w, d_au, d_av,
               d_aw, dt):
        dtb2 = 0.5 * dt
        # (the correction the evaluation added to the velocity it saw)
        cx = d_ax[d_idx] - d_u[d_idx]
        cy = d_ay[d_idx] - d_v[d_idx]
        cz = d_az[d_idx] - d_w[d_idx]
        d_u[d_idx] += dt * d_au[d_idx]
        d_v[d_idx] += dt * d_av[d_idx]
        d_w[d_idx] += dt * d_aw[d_idx]
        d_x[d_idx] += dtb2 * (d_u[d_idx] + cx)
        d_y[d_idx] += dtb2 * (d_v[d_idx] + cy)
        d_z[d_idx] += dtb2 * (d_w[d_idx] + cz)


class VelocityVerletSymplecticWCSPHStep(IntegratorStep):
    r"""The symplectic kick-drift-kick (velocity) Verlet step of Monaghan
    (2005, Rep. Prog. Phys. 68, 1703, eqs. 5.51-5.53), for
    :class:`~psph.sph.integrator.PECIntegrator`: ``stage1`` kicks half a
    step with the accelerations of the last evaluation, which stood at the
    step's start positions, and drifts the whole step; the evaluation then
    stands at the new positions, and ``stage2`` kicks the second half,

    .. math::

        \mathbf{u}^{n+1/2} = \mathbf{u}^n + \tfrac{\Delta t}{2}\mathbf{a}(\mathbf{x}^n),
        \qquad
        \mathbf{x}^{n+1} = \mathbf{x}^n + \Delta t\, \mathbf{u}^{n+1/2}, \qquad
        \mathbf{u}^{n+1} = \mathbf{u}^{n+1/2} + \tfrac{\Delta t}{2}
            \mathbf{a}(\mathbf{x}^{n+1}).

    The density is not integrated (summation density, as in PySPH). The
    evaluation stands at the positions of :math:`t + \Delta t`; equations
    that depend on time itself see :math:`t + \Delta t/2` under
    :class:`~psph.sph.integrator.PECIntegrator` and :math:`t + \Delta t`
    under :class:`~psph.sph.integrator.PECTransportIntegrator`.

    Symplectic and second order for forces that depend on the positions
    alone; a force that depends on the velocity (viscosity) is evaluated
    with :math:`\mathbf{u}^{n+1/2}`, which makes that term first order.

    PySPH 1.0b2 drifts in ``stage2``, after the evaluation, so that its
    kicks use accelerations evaluated one step late: first order, and on a
    spring its energy grows without bound (docs/porting.md).
    """

    def stage1(self, d_idx, d_x, d_y, d_z, d_u, d_v, d_w, d_au, d_av, d_aw, dt):
        dtb2 = 0.5 * dt
        d_u[d_idx] += dtb2 * d_au[d_idx]
        d_v[d_idx] += dtb2 * d_av[d_idx]
        d_w[d_idx] += dtb2 * d_aw[d_idx]
        d_x[d_idx] += dt * d_u[d_idx]
        d_y[d_idx] += dt * d_v[d_idx]
        d_z[d_idx] += dt * d_w[d_idx]

    def stage2(self, d_idx, d_u, d_v, d_w, d_au, d_av, d_aw, dt):
        dtb2 = 0.5 * dt
        d_u[d_idx] += dtb2 * d_au[d_idx]
        d_v[d_idx] += dtb2 * d_av[d_idx]
        d_w[d_idx] += dtb2 * d_aw[d_idx]
