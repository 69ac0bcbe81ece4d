"""Equations for integrator and solver tests: particles on independent springs.

Each particle obeys x'' = -omega^2 x (and likewise y), so its exact motion is
known: x(t) = x0 cos(omega t) + u0 / omega sin(omega t).
"""

from psph.sph.equation import Equation


class Spring(Equation):
    """a = -omega^2 x, transport velocity = velocity, no density change."""

    def __init__(self, dest, sources=None, omega=1.0):
        self.omega = omega
        super().__init__(dest, sources)

    def loop(self, d_idx, d_x, d_y, d_u, d_v, d_au, d_av, d_ax, d_ay, d_arho):
        w2 = self.omega * self.omega
        d_au[d_idx] = -w2 * d_x[d_idx]
        d_av[d_idx] = -w2 * d_y[d_idx]
        d_ax[d_idx] = d_u[d_idx]
        d_ay[d_idx] = d_v[d_idx]
        d_arho[d_idx] = 0.0


class SpringWithTimeStep(Spring):
    """Also records a signal speed so that the adaptive step is h / (omega h) * cfl."""

    def post_loop(self, d_idx, d_h, d_dt_cfl):
        d_dt_cfl[d_idx] = self.omega * d_h[d_idx] * 10.0


class FailAtTime(Equation):
    """Writes NaN into the acceleration once t passes ``t_fail`` (to test blow-up
    detection): the next stage carries it into the velocity."""

    def __init__(self, dest, sources=None, t_fail=1.0):
        self.t_fail = t_fail
        super().__init__(dest, sources)

    def loop(self, d_idx, d_au, t):
        if t > self.t_fail:
            d_au[d_idx] = NAN  # noqa: F821 - a C constant in the equation language


class PrescribedAcceleration(Equation):
    """Sets a constant acceleration (ax, ay, az) and records the position at
    which the evaluation saw the particle (``xseen``): for the steps of
    boundaries with a prescribed motion."""

    def __init__(self, dest, sources=None, ax=0.0, ay=0.0, az=0.0):
        self.ax = ax
        self.ay = ay
        self.az = az
        super().__init__(dest, sources)

    def initialize(self, d_idx, d_x, d_au, d_av, d_aw, d_xseen):
        d_au[d_idx] = self.ax
        d_av[d_idx] = self.ay
        d_aw[d_idx] = self.az
        d_xseen[d_idx] = d_x[d_idx]


class Drain(Equation):
    """A density rate of ``-rate`` (a wall that water keeps moving away from)."""

    def __init__(self, dest, sources=None, rate=1.0):
        self.rate = rate
        super().__init__(dest, sources)

    def loop(self, d_idx, d_arho):
        d_arho[d_idx] = -self.rate


class SpringDriftAlone(Equation):
    """a = -omega^2 x - gamma u with no correction of the drift (``ax = 0``),
    for the leap-frog steppers that drift with ``u + ax``; the density and
    energy rates are zero. ``gamma`` > 0 damps the spring with a force that
    depends on the velocity."""

    def __init__(self, dest, sources=None, omega=1.0, gamma=0.0):
        self.omega = omega
        self.gamma = gamma
        super().__init__(dest, sources)

    def loop(self, d_idx, d_x, d_y, d_u, d_v, d_au, d_av, d_ax, d_ay, d_arho, d_ae):
        w2 = self.omega * self.omega
        d_au[d_idx] = -w2 * d_x[d_idx] - self.gamma * d_u[d_idx]
        d_av[d_idx] = -w2 * d_y[d_idx] - self.gamma * d_v[d_idx]
        d_ax[d_idx] = 0.0
        d_ay[d_idx] = 0.0
        d_arho[d_idx] = 0.0
        d_ae[d_idx] = 0.0
