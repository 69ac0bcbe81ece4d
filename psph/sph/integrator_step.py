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
