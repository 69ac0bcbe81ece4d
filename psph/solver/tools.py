"""Tools: objects whose hooks run with the solver's steps (PySPH's
``pysph.solver.tools``).

An application returns tools from ``create_tools()`` (or calls
``add_tool``); each tool's ``pre_step(solver)``, ``post_step(solver)`` and
``post_stage(current_time, dt, stage)`` run when the tool overrides them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["Tool", "ShiftPositions"]


class Tool:
    """Base class of tools; override the hooks you need."""

    def pre_step(self, solver: Any) -> None:
        """Called before every step."""

    def post_step(self, solver: Any) -> None:
        """Called after every step."""

    def post_stage(self, current_time: float, dt: float, stage: int) -> None:
        """Called after every stage of the integrator."""


class ShiftPositions(Tool):
    """Shift the particles of one array every ``freq`` steps, as PySPH's
    ``pysph.sph.wc.shift.ShiftPositions`` (also importable from there).

    After every ``freq``-th step the equations of :mod:`psph.sph.wc.shift`
    run once over the array and its own neighbours: :class:`SimpleShift`
    (``shift_kind='simple'``, :math:`\\beta` = ``parameter`` or 0.04) or
    :class:`FickianShift` (``'fickian'``, :math:`A` = ``parameter`` or 4),
    then, with ``correct_velocity``, :class:`CorrectVelocities`. The step
    :math:`\\Delta t` of the shift is the solver's current step (PySPH takes
    the step at the tool's creation). The array gets the constant ``vmax``
    and the properties ``dpos`` (and ``gradv``) it needs.

    Serial and MPI runs alike: under MPI the halo copies are brought up to
    date before the shift and again before the velocity correction (the
    particles that moved may change rank), :math:`v_{max}` is the maximum
    over all ranks, and the result equals the serial one by gid to
    round-off.

    Parameters
    ----------
    app
        The application (its solver must be set up: create the tool in
        ``create_tools``).
    array_name
        The array to shift.
    freq
        Shift after every ``freq``-th step (0: never).
    shift_kind
        ``'simple'`` or ``'fickian'``.
    correct_velocity
        Carry the velocities to the shifted positions.
    parameter
        The shift's constant (see above); None for the default.
    """

    KINDS = ("simple", "fickian")

    def __init__(self, app: Any, array_name: str, freq: int = 1, shift_kind: str = "simple",
                 correct_velocity: bool = False, parameter: float | None = None) -> None:
        if shift_kind not in self.KINDS:
            raise ValueError(f"ShiftPositions: shift_kind must be one of {self.KINDS}, got "
                             f"{shift_kind!r}")
        solver = app.solver
        arrays = {pa.name: pa for pa in solver.particles}
        if array_name not in arrays:
            raise ValueError(f"ShiftPositions: no particle array {array_name!r} (arrays: "
                             f"{sorted(arrays)})")
        self.solver = solver
        self.array = arrays[array_name]
        self.freq = int(freq)
        self.kind = shift_kind
        self.correct_velocity = bool(correct_velocity)
        self.parameter = parameter
        self.count = 1
        self._eval: Any = None

    def _updater(self) -> Any:
        """What brings the copies (MPI halos or periodic ghosts) up to date
        after positions changed: the parallel manager's update, or the
        periodic domain's; None when there are no copies."""
        pm = getattr(self.solver, "parallel_manager", None)
        if pm is not None:
            return pm.update
        nnps = self.solver.nnps
        return nnps.update_domain if getattr(nnps, "domain", None) is not None else None

    def _evaluator(self) -> Any:
        from ..sph.acceleration_eval import AccelerationEval
        from ..sph.equation import Group
        from ..sph.wc.shift import CorrectVelocities, FickianShift, SimpleShift

        if self._eval is None:
            arr, name = self.array, self.array.name
            if "vmax" not in arr.constants:
                arr.add_constant("vmax", [0.0])
            if "dpos" not in arr.properties:
                arr.add_property("dpos", stride=3)
            if self.kind == "simple":
                shift: Any = SimpleShift(name, [name], const=self.parameter or 0.04)
            else:
                shift = FickianShift(name, [name], fickian_const=self.parameter or 4)
            groups = [Group([shift])]
            updater = self._updater()
            if self.correct_velocity:
                if "gradv" not in arr.properties:
                    arr.add_property("gradv", stride=9)
                # At the shifted positions: the copies follow the particles
                # (which may change rank under MPI), then the neighbour
                # search is rebuilt.
                groups.append(Group([CorrectVelocities(name, [name])], pre=updater,
                                    update_nnps=True))
            solver = self.solver
            ae = AccelerationEval(solver.particles, groups, solver.kernel, dim=solver.dim)
            ae.set_nnps(solver.nnps)
            pm = getattr(solver, "parallel_manager", None)
            if pm is not None:
                ae.set_halo(pm)
                self._widen_halo(pm, ae.plan.copy_properties)
            elif getattr(solver.nnps, "domain", None) is not None:
                ae.set_halo(solver.nnps.domain)
            self._eval = ae
        return self._eval

    @staticmethod
    def _widen_halo(pm: Any, needed: dict[str, Any]) -> None:
        """Let the halo copies carry what the shift reads of them too, when the
        solver's own equations do not read it."""
        current = {k: list(v) for k, v in pm.halo.halo_props.items()}
        if not current:
            return  # every property already goes
        changed = False
        for name, props in needed.items():
            if name not in current:
                continue  # this array's copies get every property
            have = current[name]
            for prop in props:
                if prop not in have:
                    have.append(prop)
                    changed = True
        if changed:
            pm.set_halo_props(current)

    def post_step(self, solver: Any) -> None:
        if self.freq > 0 and self.count % self.freq == 0:
            ae = self._evaluator()
            arr = self.array
            n = arr.num_real_particles
            speed = np.sqrt(arr.u[:n] ** 2 + arr.v[:n] ** 2 + arr.w[:n] ** 2)
            vmax = float(speed.max()) if n else 0.0
            comm = getattr(solver, "comm", None)
            if comm is not None and comm.size > 1:
                vmax = float(comm.allreduce(vmax, "max"))
            arr.constants["vmax"][0] = vmax
            updater = self._updater()
            if updater is not None:
                updater()  # the copies at the step's end positions
            ae.compute(solver.t, solver.dt)
            # The copies and cells follow the shifted particles.
            if updater is not None:
                updater()
        self.count += 1
