"""Tools: objects whose hooks run with the solver's steps (PySPH's
``pysph.solver.tools``).

An application returns tools from ``create_tools()`` (or calls
``add_tool``); each tool's ``pre_step(solver)``, ``post_step(solver)`` and
``post_stage(current_time, dt, stage)`` run when the tool overrides them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["Tool", "ShiftPositions", "DensityCorrection"]


class Tool:
    """Base class of tools; override the hooks you need."""

    def pre_step(self, solver: Any) -> None:
        """Called before every step."""

    def post_step(self, solver: Any) -> None:
        """Called after every step."""

    def post_stage(self, current_time: float, dt: float, stage: int) -> None:
        """Called after every stage of the integrator."""


def _array_named(solver: Any, name: str, tool: str) -> Any:
    """The solver's particle array ``name``, or an error naming the tool."""
    arrays = {pa.name: pa for pa in solver.particles}
    if name not in arrays:
        raise ValueError(f"{tool}: no particle array {name!r} (arrays: {sorted(arrays)})")
    return arrays[name]


def _solver_evaluator(solver: Any, groups: list[Any], kernel: Any = None) -> Any:
    """An evaluator of ``groups`` over the solver's particles that shares the
    solver's neighbour search and the keeper of its copies (the periodic
    domain, or the MPI parallel manager)."""
    from ..sph.acceleration_eval import AccelerationEval

    ae = AccelerationEval(solver.particles, groups, kernel or solver.kernel, dim=solver.dim)
    ae.set_nnps(solver.nnps)
    copies = _copies_keeper(solver)
    if copies is not None:
        ae.set_halo(copies)
    return ae


def _copies_keeper(solver: Any) -> Any:
    pm = getattr(solver, "parallel_manager", None)
    return pm if pm is not None else getattr(solver.nnps, "domain", None)


def _update_copies(solver: Any) -> None:
    """Bring the periodic ghosts / MPI halo copies to the particles as they
    are now (particles moved, or a tool changed their properties)."""
    pm = getattr(solver, "parallel_manager", None)
    if pm is not None:
        pm.update()
    elif getattr(solver.nnps, "domain", None) is not None:
        solver.nnps.update_domain()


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

    Serial runs only (with or without periodic ghosts): under MPI the
    shifted positions would need their own halo exchange, which psph's
    tools do not have yet; it says so at creation.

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
        if solver.comm.size > 1:
            raise NotImplementedError("ShiftPositions runs in serial runs only in psph (the "
                                      "shifted positions need a halo exchange of their own)")
        self.solver = solver
        self.array = _array_named(solver, array_name, "ShiftPositions")
        self.freq = int(freq)
        self.kind = shift_kind
        self.correct_velocity = bool(correct_velocity)
        self.parameter = parameter
        self.count = 1
        self._eval: Any = None

    def _evaluator(self) -> Any:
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
            if self.correct_velocity:
                if "gradv" not in arr.properties:
                    arr.add_property("gradv", stride=9)
                # at the shifted positions: the neighbour search is rebuilt
                groups.append(Group([CorrectVelocities(name, [name])], update_nnps=True))
            self._eval = _solver_evaluator(self.solver, groups)
        return self._eval

    def post_step(self, solver: Any) -> None:
        if self.freq > 0 and self.count % self.freq == 0:
            ae = self._evaluator()
            arr = self.array
            n = arr.num_real_particles
            speed = np.sqrt(arr.u[:n] ** 2 + arr.v[:n] ** 2 + arr.w[:n] ** 2)
            arr.constants["vmax"][0] = float(speed.max()) if n else 0.0
            _update_copies(solver)
            ae.compute(solver.t, solver.dt)
            _update_copies(solver)  # the copies and cells follow the shifted particles
        self.count += 1


class DensityCorrection(Tool):
    r"""Reinitialise the density of some arrays every ``freq`` steps, as
    PySPH's ``pysph.solver.tools.DensityCorrection``.

    After every ``freq``-th step each named array's density is filtered over
    the array's own particles (each array is its only source) with an
    equation of :mod:`psph.sph.wc.density_correction`: the zeroth-order
    Shepard filter (``corr='shepard'``, :class:`ShepardFilter`),

    .. math::

        \rho_a = \frac{\sum_b m_b W_{ab}}{\sum_b \frac{m_b}{\rho_b} W_{ab}},

    or the first-order moving-least-squares filter in 2D or 3D
    (``'mls2d_1'``, ``'mls3d_1'``: :class:`MLSFirstOrder2D`,
    :class:`MLSFirstOrder3D`), with the densities before the filter (copied
    to ``rhotmp``, which the arrays get) on the right-hand side.

    Unlike PySPH's tool, whose evaluator has no periodic domain, it sums
    over the periodic ghosts and, under MPI, the other ranks' particles: the
    filter sees the neighbours the equations see, and a run gives the same
    result on any number of ranks.

    Parameters
    ----------
    app
        The application (its solver set up: create the tool in
        ``create_tools``).
    arr_names
        The arrays whose density is reinitialised.
    corr
        ``'shepard'``, ``'mls2d_1'`` or ``'mls3d_1'``.
    freq
        Filter after every ``freq``-th step (0: never).
    kernel
        The kernel (a class, made with the solver's dimension, as PySPH
        takes it, or an instance); None: the solver's kernel.
    """

    KINDS = ("shepard", "mls2d_1", "mls3d_1")

    def __init__(self, app: Any, arr_names: list[str], corr: str = "shepard",
                 freq: int = 10, kernel: Any = None) -> None:
        if corr not in self.KINDS:
            raise ValueError(f"DensityCorrection: corr must be one of {self.KINDS}, got "
                             f"{corr!r}")
        solver = app.solver
        self.dim = solver.dim
        need = {"mls2d_1": 2, "mls3d_1": 3}.get(corr)
        if need is not None and self.dim != need:
            raise ValueError(f"DensityCorrection: corr={corr!r} is for {need}D runs; this "
                             f"run is {self.dim}D")
        if isinstance(arr_names, str):
            arr_names = [arr_names]
        self.solver = solver
        self.names = list(arr_names)
        self.arrs = [_array_named(solver, n, "DensityCorrection") for n in self.names]
        self.corr = corr
        self.freq = int(freq)
        self.kernel = kernel(dim=self.dim) if isinstance(kernel, type) else kernel
        self.count = 1
        self._eval: Any = None

    def _evaluator(self) -> Any:
        from ..sph.equation import Group
        from ..sph.wc.density_correction import MLSFirstOrder2D, MLSFirstOrder3D, ShepardFilter

        if self._eval is None:
            filt = {"shepard": ShepardFilter, "mls2d_1": MLSFirstOrder2D,
                    "mls3d_1": MLSFirstOrder3D}[self.corr]
            for arr in self.arrs:
                if "rhotmp" not in arr.properties:
                    arr.add_property("rhotmp")
            # real=False: the copies take rhotmp from their own density.
            groups = [Group([filt(n, [n]) for n in self.names], real=False)]
            self._eval = _solver_evaluator(self.solver, groups, self.kernel)
        return self._eval

    def post_step(self, solver: Any) -> None:
        if self.freq > 0 and self.count % self.freq == 0:
            ae = self._evaluator()
            _update_copies(solver)
            pm = getattr(solver, "parallel_manager", None)
            if pm is not None:
                # what the filter reads from the copies, as it is now
                pm.refresh_all(ae.plan.copy_properties)
            ae.compute(solver.t, solver.dt)
            _update_copies(solver)  # the copies carry the new densities
        self.count += 1
