r"""Time integrators: the order of stages and acceleration evaluations.

An :class:`Integrator` is built with one stepper per particle array
(``PECIntegrator(fluid=WCSPHStep(), boundary=WCSPHBoundaryStep())``); the
steppers' stage methods are compiled together with the equations. Its
:meth:`Integrator.one_timestep` says in which order to call ``initialize``,
``stage1``/``stage2``, :meth:`Integrator.compute_accelerations`,
:meth:`Integrator.update_domain` (periodic ghosts, MPI halos) and
:meth:`Integrator.do_post_stage`.

Adaptive time step
------------------
Equations may record, per particle, ``dt_cfl`` (a signal speed,
:math:`c_i + \max_j h_{ij} |\mathbf{v}_{ij}\cdot\mathbf{x}_{ij}|/r_{ij}^2`),
``dt_force`` (:math:`|\mathbf{a}_i|^2`) and ``dt_visc`` (a viscous rate
:math:`\nu/h`). With :math:`h_{min}` the smallest smoothing length,

.. math::

    \Delta t = C_{cfl} \min\left(\frac{h_{min}}{\max_i dt_{cfl,i}},\;
        \sqrt{\frac{h_{min}}{\max_i \sqrt{dt_{force,i}}}},\;
        \frac{h_{min}}{\max_i dt_{visc,i}}\right),

(the CFL, body-force and viscous limits of Monaghan 1992 and Morris, Fox &
Zhu 1997, in the form PySPH uses, so that ``cfl`` means the same in both),
each term taken only where some array has that property and a positive value;
over MPI ranks the factors are reduced with max and :math:`h_{min}` with min.
"""

from __future__ import annotations

import math
import re
from typing import Any, Callable, Sequence

import numpy as np

from ..base import reduce_array
from ..base._scan import finite_range
from ..base.protocols import HaloRefresher, Kernel, NeighbourSearch
from ..base.read_only import run_callbacks
from ..base.reduce_array import parallel_reduce_array
from .acceleration_eval import AccelerationEval
from .integrator_step import PEFRL_CHI, PEFRL_XI

_STAGE = re.compile(r"^stage(\d+)$")


def _parallel() -> bool:
    """True when parallel reductions combine over several ranks."""
    return reduce_array._parallel_reducer is not None


class Integrator:
    """Base class: holds the steppers and runs their compiled stages.

    Subclasses say in :meth:`one_timestep` how a step runs; the base class's
    own step is :class:`PECIntegrator`'s, as in PySPH (a PySPH script may run
    ``Integrator(fluid=..., obstacle=...)`` itself).

    Parameters
    ----------
    **steppers
        Particle array name -> :class:`~psph.sph.integrator_step.IntegratorStep`.
    """

    #: number of acceleration evaluations per step (for cost reports)
    evaluations_per_step = 1
    #: whether a step uses the accelerations of the evaluation before it
    needs_initial_acceleration = True

    def __init__(self, **steppers: Any) -> None:
        for name, stepper in steppers.items():
            if isinstance(stepper, type):
                raise TypeError(f"{type(self).__name__}: the stepper of array {name!r} is the "
                                f"class {stepper.__name__}; pass an instance, "
                                f"{name}={stepper.__name__}()")
        self.steppers = dict(steppers)
        self.acceleration_eval: AccelerationEval | None = None
        self.domain_updater: Callable[[], None] | None = None
        self._domain_stale = False
        # A change on some ranks only (particles removed) that the ranks have
        # not yet agreed on: see :meth:`update_domain_if_changed`.
        self._agreement_due = False
        self._changed_here = False
        self.post_stage_callbacks: list[Callable[[float, float, int], None]] = []
        self.t = 0.0
        self.dt = 0.0
        # the time the stages have reached (PySPH's: what the last
        # post-stage call said), given to the steppers' py_<stage> methods
        self._stage_time = 0.0
        self._python_stages: dict[str, list[tuple[str, Callable[..., Any]]]] = {}
        self.particles: list[Any] = []

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}={v!r}" for k, v in self.steppers.items())
        return f"{self.__class__.__name__}({inner})"

    # -- set-up ---------------------------------------------------------------------
    def stage_names(self) -> list[str]:
        """The stages the steppers have: ``initialize`` and ``stage<N>``
        (compiled), also those given only as ``py_<stage>`` methods."""
        names = set()
        for st in self.steppers.values():
            for attr in dir(st):
                name = attr[3:] if attr.startswith("py_") else attr
                if (name == "initialize" or _STAGE.match(name)) and \
                        callable(getattr(st, attr)):
                    names.add(name)
        def order(name: str) -> tuple[bool, int]:
            m = _STAGE.match(name)
            return (name != "initialize", int(m.group(1)) if m else 0)

        return sorted(names, key=order)

    def setup(self, particles: Sequence[Any], equations: Sequence[Any], kernel: Kernel,
              dim: int, nnps: NeighbourSearch | None, halo: HaloRefresher | None = None,
              domain_updater: Callable[[], None] | None = None, openmp: bool = False,
              add_properties: bool = False, compile_hook: Any = None,
              symmetric: bool = True, overlap_refreshes: bool = False) -> AccelerationEval:
        """Compile the equations and stages; called by the solver (``symmetric``
        and ``overlap_refreshes`` as for
        :class:`~psph.sph.acceleration_eval.AccelerationEval`)."""
        self.particles = list(particles)
        ae = AccelerationEval(particles, equations, kernel, dim=dim, steppers=self.steppers,
                              stages=self.stage_names(), openmp=openmp,
                              add_properties=add_properties, compile_hook=compile_hook,
                              symmetric=symmetric, overlap_refreshes=overlap_refreshes)
        if nnps is not None:
            ae.set_nnps(nnps)
        if halo is not None:
            ae.set_halo(halo)
        self.acceleration_eval = ae
        self.domain_updater = domain_updater
        self._python_stages = self.python_stages()
        self._check_rates_written(ae)
        return ae

    def _check_rates_written(self, ae: AccelerationEval) -> None:
        """Refuse a stepper whose ``rates_written`` no equation writes on its
        array (unless Python the plan does not see runs among the groups)."""
        plan = ae.plan
        if plan.stale_at_update is None:
            return
        written: dict[str, set[str]] = {}
        for gp in plan.groups:
            for p in gp.passes:
                written.setdefault(p.dest, set()).update(p.writes)
        for name, stepper in self.steppers.items():
            needed = tuple(getattr(stepper, "rates_written", ()))
            if needed and not set(needed) & written.get(name, set()):
                raise ValueError(
                    f"{type(stepper).__name__} of array {name!r} steps with "
                    f"{', '.join(needed)}, which no equation writes on {name!r}: they would "
                    f"keep their initial values every step; add an equation that writes "
                    f"them (XSPHCorrection({name!r}, [{name!r}]) writes the transport "
                    f"velocity ax = u + its correction)")

    def set_post_stage_callback(self, callback: Callable[[float, float, int], None]) -> None:
        """``callback(t, dt, stage)`` runs after every stage."""
        self.post_stage_callbacks.append(callback)

    # -- the building blocks ----------------------------------------------------------
    def python_stages(self) -> dict[str, list[tuple[str, Callable[..., Any]]]]:
        """Stage name -> ``[(array, stepper.py_<stage>)]``: PySPH's Python
        stage methods, ``py_stage1(self, dest, t, dt)``, which run on the
        array (its local particles) before the compiled stage of the same
        name, at the time the stages have reached, as in PySPH."""
        out: dict[str, list[tuple[str, Callable[..., Any]]]] = {}
        for array in sorted(self.steppers):
            stepper = self.steppers[array]
            for attr in dir(stepper):
                name = attr[3:]
                if attr.startswith("py_") and (name == "initialize" or _STAGE.match(name)) \
                        and callable(getattr(stepper, attr)):
                    out.setdefault(name, []).append((array, getattr(stepper, attr)))
        return out

    def _stage(self, name: str) -> None:
        ae = self.acceleration_eval
        assert ae is not None, "Integrator.setup was not called"
        hooks = self._python_stages.get(name)
        if hooks:
            ae._finish_refresh()  # (a refresh in flight completes first)
            arrays = {pa.name: pa for pa in self.particles}
            for array, hook in hooks:
                hook(arrays[array], self._stage_time, self.dt)
        ae.run_stage(name, self.t, self.dt)

    def initialize(self) -> None:
        """Run the steppers' ``initialize`` (store the start-of-step state)."""
        self._stage("initialize")

    def stage1(self) -> None:
        self._stage("stage1")

    def stage2(self) -> None:
        self._stage("stage2")

    def stage3(self) -> None:
        self._stage("stage3")

    def compute_accelerations(self, t: float | None = None) -> None:
        """Evaluate all groups of equations at time ``t`` (default: now)."""
        assert self.acceleration_eval is not None, "Integrator.setup was not called"
        self.flush_domain()
        self.acceleration_eval.compute(self.t if t is None else t, self.dt)

    def update_domain(self) -> None:
        """Mark the periodic ghosts / MPI halos out of date after particles moved.

        The update itself runs when something next needs the copies (the next
        acceleration evaluation, a post-stage callback, output): stages touch
        only local particles, so two updates with only stages between them
        (the one after a corrector and the one after the next predictor)
        collapse into one.
        """
        if self.domain_updater is not None:
            self._domain_stale = True
            # (every rank's update is pending now: nothing left to agree on)
            self._agreement_due = self._changed_here = False

    def update_domain_if_changed(self, changed: bool) -> None:
        """Mark the domain update pending if ``changed`` is true on any rank.

        Every rank calls this at the same point, ``changed`` saying whether
        its own particles changed (some were removed, say). The update is
        collective, so the ranks must agree on it, but an agreement costs a
        reduction: it is made only when needed, at the latest possible
        moment. When the update is pending already (it always is on every
        rank alike) there is nothing to agree on; else the ranks agree in the
        next of: an :meth:`update_domain` on every rank (the next stage),
        the reduction of the next adaptive time step
        (:meth:`compute_time_step`), or, if a :meth:`flush_domain` comes
        first, a reduction of one number there. Serially, ``changed`` marks
        the update pending.
        """
        if self.domain_updater is None or self._domain_stale:
            return
        if not _parallel():
            self._domain_stale = bool(changed)  # (it was not pending)
            return
        self._agreement_due = True
        self._changed_here = self._changed_here or bool(changed)

    def _agree(self, changed_anywhere: float) -> None:
        self._agreement_due = self._changed_here = False
        if changed_anywhere > 0:
            self._domain_stale = True

    def flush_domain(self) -> None:
        """Run a pending domain update now."""
        if self._agreement_due:
            self._agree(float(parallel_reduce_array(float(self._changed_here), "max")))
        if self._domain_stale and self.domain_updater is not None:
            self._domain_stale = False
            self.domain_updater()

    def do_post_stage(self, stage_dt: float, stage: int) -> None:
        """Call the post-stage callbacks with the time reached by the stage."""
        self._stage_time = self.t + stage_dt
        if self.post_stage_callbacks:
            self.flush_domain()  # callbacks may look at the copies
            run_callbacks(self.post_stage_callbacks, self.particles, self.t + stage_dt,
                          self.dt, stage)

    def initial_acceleration(self, t: float, dt: float) -> None:
        """Evaluate accelerations before the first step (for PEC)."""
        self.t, self.dt = t, dt
        self.compute_accelerations(t)

    def step(self, t: float, dt: float) -> None:
        """Advance the particles from ``t`` to ``t + dt``."""
        self.t, self.dt = t, dt
        self._stage_time = t
        self.one_timestep(t, dt)

    def one_timestep(self, t: float, dt: float) -> None:
        """Predict, evaluate at the half step, correct (see :class:`PECIntegrator`)."""
        self.initialize()
        self._predict_evaluate_correct(t, dt)

    def _predict_evaluate_correct(self, t: float, dt: float) -> None:
        """``stage1`` to the half step, an evaluation there, ``stage2``."""
        self.stage1()
        self.update_domain()
        self.do_post_stage(0.5 * dt, 1)
        self.compute_accelerations(t + 0.5 * dt)
        self.stage2()
        self.update_domain()
        self.do_post_stage(dt, 2)

    # -- adaptive time step ------------------------------------------------------------
    def compute_time_step(self, dt: float, cfl: float) -> float | None:
        """The stable time step from ``dt_cfl``/``dt_force``/``dt_visc`` (see the
        module docstring), or None if no array records any of them."""
        cfl_fac = force_fac = visc_fac = 0.0
        hmin = math.inf
        found = False
        for pa in self.particles:
            n = pa.num_real_particles
            if n == 0:
                continue
            props = pa.properties
            names = [p for p in ("dt_cfl", "dt_force", "dt_visc") if p in props]
            if not names:
                continue
            found = True
            # One compiled pass per property for the extremes (exact: the
            # same values numpy's min and max give, NaN aside).
            _, lows, highs = finite_range([props["h"]] + [props[p] for p in names], n)
            hmin = min(hmin, float(lows[0]))
            for k, p in enumerate(names, start=1):
                value = float(highs[k])
                if p == "dt_cfl":
                    cfl_fac = max(cfl_fac, value)
                elif p == "dt_force":
                    force_fac = max(force_fac, value)
                else:
                    visc_fac = max(visc_fac, value)
        facs = [cfl_fac, force_fac, visc_fac, -hmin, 1.0 if found else 0.0]
        if _parallel():
            # (a change the ranks have to agree on rides along: the flag is
            # due on every rank alike, so the reduced arrays match)
            agreeing = self._agreement_due
            if agreeing:
                facs.append(float(self._changed_here))
            facs = [float(v) for v in parallel_reduce_array(np.array(facs), "max")]
            if agreeing:
                self._agree(facs.pop())
        cfl_fac, force_fac, visc_fac, neg_hmin, found_any = facs
        if not found_any:
            return None
        hmin = -neg_hmin
        limits = []
        if cfl_fac > 0:
            limits.append(hmin / cfl_fac)
        if force_fac > 0:
            limits.append(math.sqrt(hmin / math.sqrt(force_fac)))
        if visc_fac > 0:
            limits.append(hmin / visc_fac)
        if not limits:
            return None
        return cfl * min(limits)


class EulerIntegrator(Integrator):
    """One acceleration evaluation, then the steppers' ``stage1``."""

    needs_initial_acceleration = False

    def one_timestep(self, t: float, dt: float) -> None:
        self.compute_accelerations(t)
        self.stage1()
        self.update_domain()
        self.do_post_stage(dt, 1)


class PECIntegrator(Integrator):
    """Predict-evaluate-correct with one evaluation per step.

    ``initialize``; predict to the half step with the accelerations of the
    previous evaluation (``stage1``); evaluate at the half step; correct over
    the whole step (``stage2``). The solver evaluates once before the first
    step (:meth:`initial_acceleration`). This is the step of the base
    class :class:`Integrator`.
    """


class EPECIntegrator(Integrator):
    """Evaluate-predict-evaluate-correct: two evaluations per step, the first
    at the start of the step (second order for any stepper of the WCSPH form)."""

    evaluations_per_step = 2
    needs_initial_acceleration = False

    def one_timestep(self, t: float, dt: float) -> None:
        self.initialize()
        self.compute_accelerations(t)
        self._predict_evaluate_correct(t, dt)


class PECTransportIntegrator(Integrator):
    """Kick-drift-kick for :class:`~psph.sph.integrator_step.TransportVelocityStep`:
    ``stage1`` (kick and drift), evaluate at :math:`t + \\Delta t` (the time
    of the new positions), ``stage2`` (kick). :class:`PECIntegrator` runs the
    same stages, as PySPH does, with the evaluation at :math:`t + \\Delta t/2`."""

    def one_timestep(self, t: float, dt: float) -> None:
        self.stage1()
        self.update_domain()
        self.do_post_stage(dt, 1)
        self.compute_accelerations(t + dt)
        self.stage2()
        self.do_post_stage(dt, 2)


class TVDRK3Integrator(Integrator):
    r"""The third-order total-variation-diminishing Runge-Kutta scheme of Shu &
    Osher (1988), as PySPH's: three evaluations per step, each followed by a
    stage of the steppers (:class:`~psph.sph.integrator_step.WCSPHTVDRK3Step`),

    .. math::

        y^{(1)} = y^n + \Delta t\, F(y^n), \qquad
        y^{(2)} = \tfrac34 y^n + \tfrac14 \left(y^{(1)} + \Delta t\, F(y^{(1)})\right),

        y^{n+1} = \tfrac13 y^n + \tfrac23 \left(y^{(2)} + \Delta t\, F(y^{(2)})\right).

    The stages' states belong to the times :math:`t + \Delta t` and
    :math:`t + \Delta t/2`, at which the second and third evaluations run
    and the post-stage callbacks are told they are (PySPH 1.0b2 says
    :math:`t + \Delta t/3` and :math:`t + 2\Delta t/3`: the same states, only
    a time-dependent equation sees the difference).
    """

    evaluations_per_step = 3
    needs_initial_acceleration = False

    def one_timestep(self, t: float, dt: float) -> None:
        self.initialize()
        self.compute_accelerations(t)
        self.stage1()
        self.update_domain()
        self.do_post_stage(dt, 1)
        self.compute_accelerations(t + dt)
        self.stage2()
        self.update_domain()
        self.do_post_stage(0.5 * dt, 2)
        self.compute_accelerations(t + 0.5 * dt)
        self.stage3()
        self.update_domain()
        self.do_post_stage(dt, 3)


class LeapFrogIntegrator(PECIntegrator):
    r"""Drift-kick-drift leap-frog for
    :class:`~psph.sph.integrator_step.LeapFrogStep` (PySPH's): ``stage1``
    drifts to the half step, one evaluation there at :math:`t + \Delta t/2`,
    ``stage2`` kicks and drifts the second half.

    The order of stages is that of :class:`PECIntegrator`, ``initialize``
    included (for steppers that store the step's start, such as
    :class:`~psph.sph.integrator_step.WCSPHBoundaryStep` beside a leap-frog
    fluid; PySPH 1.0b2 does not call it), so any PEC stepper runs with it as
    with :class:`PECIntegrator`. The first stage uses no accelerations: the
    evaluation the solver makes before the first step is not needed.
    """

    needs_initial_acceleration = False


class PEFRLIntegrator(Integrator):
    r"""The position-extended Forest-Ruth-like integrator of Omelyan, Mryglod
    & Folk (2002, Comput. Phys. Commun. 146, 188) for
    :class:`~psph.sph.integrator_step.PEFRLStep` (PySPH's): five stages with
    an evaluation between each two, four a step, fourth order and
    symplectic for forces that depend on the positions alone.

    The stages' drifts carry the positions to the times
    :math:`t + c_k \Delta t`, :math:`c = (\xi, \xi + \chi, 1 - \xi - \chi,
    1 - \xi, 1)`, at which the evaluations after them run and the
    post-stage callbacks are told they are (the same times as PySPH's). With
    the kicks' weights :math:`((1 - 2\lambda)/2, \lambda, \lambda,
    (1 - 2\lambda)/2)` these are a quadrature rule exact for cubics in time.
    """

    evaluations_per_step = 4
    needs_initial_acceleration = False

    def stage4(self) -> None:
        self._stage("stage4")

    def stage5(self) -> None:
        self._stage("stage5")

    def one_timestep(self, t: float, dt: float) -> None:
        times = (PEFRL_XI, PEFRL_XI + PEFRL_CHI, 1.0 - PEFRL_XI - PEFRL_CHI, 1.0 - PEFRL_XI)
        self.initialize()
        for stage, fraction in enumerate(times, start=1):
            self._stage(f"stage{stage}")
            self.update_domain()
            self.do_post_stage(fraction * dt, stage)
            self.compute_accelerations(t + fraction * dt)
        self.stage5()
        self.update_domain()
        self.do_post_stage(dt, 5)
