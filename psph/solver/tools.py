"""Tools: objects whose hooks run with the solver's steps (PySPH's
``pysph.solver.tools``).

An application returns tools from ``create_tools()`` (or calls
``add_tool``); each tool's ``pre_step(solver)``, ``post_step(solver)`` and
``post_stage(current_time, dt, stage)`` run when the tool overrides them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["Tool", "ShiftPositions", "SimpleRemesher", "DensityCorrection"]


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


def _updater(solver: Any) -> Any:
    """What brings the copies (MPI halos or periodic ghosts) up to date
    after positions or properties changed: the parallel manager's update, or
    the periodic domain's; None when there are no copies."""
    pm = getattr(solver, "parallel_manager", None)
    if pm is not None:
        return pm.update
    nnps = solver.nnps
    return nnps.update_domain if getattr(nnps, "domain", None) is not None else None


def _widen_halo(pm: Any, needed: dict[str, Any]) -> None:
    """Let the halo copies carry what a tool reads of them too, when the
    solver's own equations do not read it."""
    # The tool's passes may write what the solver's plan does not: every
    # domain update refreshes everything again.
    pm.writes_unknown()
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


def _solver_evaluator(solver: Any, groups: list[Any], kernel: Any = None) -> Any:
    """An evaluator of a tool's ``groups`` over the solver's particles that
    shares the solver's neighbour search and the keeper of its copies (the
    MPI parallel manager, whose halo then carries what the groups read, or
    the periodic domain)."""
    from ..sph.acceleration_eval import AccelerationEval

    ae = AccelerationEval(solver.particles, groups, kernel or solver.kernel, dim=solver.dim)
    ae.set_nnps(solver.nnps)
    pm = getattr(solver, "parallel_manager", None)
    if pm is not None:
        ae.set_halo(pm)
        _widen_halo(pm, ae.plan.copy_properties)
    elif getattr(solver.nnps, "domain", None) is not None:
        ae.set_halo(solver.nnps.domain)
    return ae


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
        self.solver = app.solver
        self.array = _array_named(self.solver, array_name, "ShiftPositions")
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
            updater = _updater(self.solver)
            if self.correct_velocity:
                if "gradv" not in arr.properties:
                    arr.add_property("gradv", stride=9)
                # At the shifted positions: the copies follow the particles
                # (which may change rank under MPI), then the neighbour
                # search is rebuilt.
                groups.append(Group([CorrectVelocities(name, [name])], pre=updater,
                                    update_nnps=True))
            self._eval = _solver_evaluator(self.solver, groups)
        return self._eval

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
            updater = _updater(solver)
            if updater is not None:
                updater()  # the copies at the step's end positions
            ae.compute(solver.t, solver.dt)
            # The copies and cells follow the shifted particles.
            if updater is not None:
                updater()
        self.count += 1


class SimpleRemesher(Tool):
    """Every ``freq`` steps, put the particles of one array back on fixed
    points and give them the properties interpolated there (PySPH's
    ``pysph.solver.tools.SimpleRemesher``), after the same steps as PySPH:
    steps ``freq + 1``, ``2 freq + 1``, ...

    The properties ``props`` are interpolated (Shepard, or ``equations``
    writing ``prop`` of the array ``interpolate``; see
    :class:`psph.tools.interpolator.Interpolator`) from every array of the
    run, as PySPH does, at the points, all of them from the state before
    the remesh; then each particle moves to its point and takes the values.
    The points are the array's positions when the remesher is made, or
    ``xi, yi, zi``, one per particle. They belong to the particles by
    ``gid``, so psph's particle reordering does not mix them up. Periodic
    ghost copies are brought up to date first and follow after.

    Serial runs only: under MPI a point can lie on another rank than its
    particle; it says so at creation.

    Parameters
    ----------
    app
        The application (its solver set up: create the tool in
        ``create_tools``).
    array_name
        The array to remesh.
    props
        The properties to interpolate.
    freq
        Remesh every ``freq`` steps (0: never).
    xi, yi, zi
        The points (default: the array's positions now).
    kernel
        The interpolation kernel (default: the solver's).
    equations
        Interpolation equations instead of Shepard's.
    """

    def __init__(self, app: Any, array_name: str, props: Any, freq: int = 100,
                 xi: Any = None, yi: Any = None, zi: Any = None, kernel: Any = None,
                 equations: Any = None) -> None:
        solver = app.solver
        if solver.comm.size > 1:
            raise NotImplementedError("SimpleRemesher runs in serial runs only in psph (a "
                                      "particle's point can lie on another rank)")
        arr = _array_named(solver, array_name, "SimpleRemesher")
        props = [props] if isinstance(props, str) else list(props)
        missing = [p for p in props if p not in arr.properties]
        if missing:
            raise ValueError(f"SimpleRemesher: array {array_name!r} has no propert"
                             f"{'y' if len(missing) == 1 else 'ies'} "
                             f"{', '.join(map(repr, missing))}")
        strided = [p for p in props if arr.stride.get(p, 1) != 1]
        if strided:
            raise ValueError(f"SimpleRemesher: property {strided[0]!r} of array "
                             f"{array_name!r} has several values per particle; only "
                             f"scalar properties are interpolated")
        n = arr.num_real_particles
        points = []
        for name, given in (("xi", xi), ("yi", yi), ("zi", zi)):
            c = np.array(arr.properties[name[0]][:n] if given is None else given,
                         dtype=float).ravel()
            if c.shape != (n,):
                raise ValueError(f"SimpleRemesher: {name} has {c.size} points, array "
                                 f"{array_name!r} {n} particles")
            points.append(c)
        order = np.argsort(arr.gid[:n], kind="stable")
        self._gids = np.array(arr.gid[:n][order])
        if np.any(np.diff(self._gids) == 0):
            raise ValueError(f"SimpleRemesher: array {array_name!r} has repeated gids")
        self._points = [c[order] for c in points]
        self.solver = solver
        self.array = arr
        self.props = props
        self.freq = int(freq)
        self.kernel = kernel if kernel is not None else solver.kernel
        self.equations = equations
        self._interp: Any = None

    def post_step(self, solver: Any) -> None:
        # PySPH's schedule: its post-step hooks see the step count before it
        # advances (psph's see it after), and it remeshes when that count
        # is a positive multiple of freq: after steps freq + 1, 2 freq + 1, ...
        before = solver.count - 1
        if self.freq > 0 and before > 0 and before % self.freq == 0:
            self.remesh()

    def remesh(self) -> None:
        """Interpolate and move the particles now."""
        from ..tools.interpolator import Interpolator

        integ = getattr(self.solver, "integrator", None)
        if integ is not None:
            integ.flush_domain()  # the ghost copies at the step's end
        domain = getattr(getattr(self.solver, "nnps", None), "domain", None)
        if domain is not None and getattr(domain, "skin", 0.0) > 0:
            # Kept periodic ghosts carry only what the solver's equations read
            # of them; the interpolation reads ``props`` (the accelerations,
            # say), so the ghosts are made anew, with every property.
            domain.update(rebuild=True)
        arr = self.array
        n = arr.num_real_particles
        gids = arr.gid[:n]
        k = np.searchsorted(self._gids, gids)
        k = np.minimum(k, len(self._gids) - 1)
        if n and not np.array_equal(self._gids[k], gids):
            raise ValueError(f"SimpleRemesher: array {arr.name!r} has particles that were "
                             f"not there when the remesher was made")
        # The points stay in gid order: one interpolator for the whole run,
        # its neighbour search rebuilt over the moved sources each time.
        if self._interp is None:
            self._interp = Interpolator(self.solver.particles, x=self._points[0],
                                        y=self._points[1], z=self._points[2],
                                        kernel=self.kernel, equations=self.equations,
                                        collective=False)
            if self.kernel is self.solver.kernel:
                # the points are this rank's own particles' and the kernel the
                # run's, whose reach the halo copies are built for: no warning
                self._interp._warned_part = True
        else:
            self._interp.update()
        values = {p: np.atleast_1d(self._interp.interpolate(p))[k] for p in self.props}
        arr.x[:n], arr.y[:n], arr.z[:n] = (c[k] for c in self._points)
        for p, v in values.items():
            arr.properties[p][:n] = v
        if integ is not None:
            integ.update_domain()  # the copies and cells follow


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
            updater = _updater(solver)
            if updater is not None:
                updater()  # the copies at the step's end
            ae.compute(solver.t, solver.dt)
            if updater is not None:
                updater()  # the copies carry the new densities
        self.count += 1
