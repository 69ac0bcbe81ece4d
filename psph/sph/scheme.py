r"""SPH schemes: a method's equations, integrator and solver in one object.

As in PySPH's ``pysph.sph.scheme``, a scheme knows which equations a method
needs for given fluid and solid arrays, which properties the arrays must have,
which integrator steppers move them and what command-line options tune it.
An application returns one from ``create_scheme()``::

    from psph.solver.application import Application
    from psph.sph.scheme import WCSPHScheme

    class DamBreak(Application):
        def create_scheme(self):
            return WCSPHScheme(['fluid'], ['boundary'], dim=2, rho0=1000.0,
                               c0=62.6, h0=0.039, hdx=1.3, gy=-9.81)

        def configure_scheme(self):
            self.scheme.configure_solver(kernel=WendlandQuintic(dim=2), tf=1.0,
                                         adaptive_timestep=True)

        def create_particles(self):
            ...
            self.scheme.setup_properties([fluid, boundary])
            return [fluid, boundary]

and the application takes the equations (``get_equations()``) and the solver
(``get_solver()``) from it unless it defines ``create_equations`` or
``create_solver`` itself. :class:`SchemeChooser` offers several schemes behind
a ``--scheme`` option.

psph extension: :meth:`Scheme.check_particles` (called by the application
after ``create_particles``) checks that the scheme's arrays exist and adds
the properties the scheme needs that an array lacks.
"""

from __future__ import annotations

import argparse
import logging
from typing import Any, Mapping, Sequence, Union

from ..base.errors import OptionError
from ..base.kernels import CubicSpline
from ..base.particle_array import ParticleArray
from ..base.utils import get_particle_array_wcsph
from .basic_equations import ContinuityEquation, SummationDensity, XSPHCorrection
from .equation import Group
from .integrator import EPECIntegrator, Integrator, PECIntegrator, TVDRK3Integrator
from .integrator_step import WCSPHBoundaryStep, WCSPHStep, WCSPHTVDRK3BoundaryStep, WCSPHTVDRK3Step
from .wc.basic import (
    ContinuityEquationDeltaSPH,
    ContinuityEquationDeltaSPHPreStep,
    MomentumEquation,
    MomentumEquationDeltaSPH,
    TaitEOS,
    TaitEOSHGCorrection,
    UpdateSmoothingLengthFerrari,
)

__all__ = ["AdamiHuAdamsScheme", "Scheme", "SchemeChooser", "TVFScheme", "UnavailableScheme",
           "WCSPHScheme",
           "add_bool_argument"]

logger = logging.getLogger("psph")

#: A property wanted by a scheme: a name, or a dict of
#: :meth:`ParticleArray.add_property` arguments with a ``name``.
PropertySpec = Union[str, Mapping[str, Any]]

#: The properties PySPH's WCSPHScheme writes to output.
WCSPH_OUTPUT = ["x", "y", "z", "u", "v", "w", "rho", "m", "h", "pid", "gid", "tag", "p"]

#: The solid walls :class:`WCSPHScheme` has: dynamic boundary particles or the
#: generalised walls of Adami, Hu & Adams (2012).
WALL_TYPES = ("dynamic", "adami")

#: The ghost velocities of a generalised wall: no slip or free slip.
WALL_SLIPS = ("no", "free")

#: What a generalised (Adami) wall needs: the Shepard sum, the fluid's
#: smoothed velocity and the ghost velocity.
ADAMI_WALL_PROPERTIES = ("wij", "uf", "vf", "wf", "ug", "vg", "wg")

#: What the fluid needs for the generalised walls' safety net
#: (:class:`psph.sph.wc.transport_velocity.SolidWallRepulsion`): its wall
#: fraction and that fraction's gradient.
ADAMI_REPULSION_PROPERTIES: tuple[PropertySpec, ...] = (
    "wall_phi", {"name": "wall_gradphi", "stride": 3})


def _names(owner: str, what: str, names: Any) -> list[str]:
    """``names`` as a list of array names (one name may be given as a string)."""
    if names is None:
        return []
    if isinstance(names, str):
        names = [names]
    try:
        out = list(names)
    except TypeError:
        raise TypeError(f"{owner}: {what} must be a list of particle array names, "
                        f"got {names!r}") from None
    for n in out:
        if not isinstance(n, str) or not n:
            raise TypeError(f"{owner}: {what} must be particle array names, got {n!r}")
    return out


def add_bool_argument(group: Any, arg: str, dest: str, help: str,
                      default: bool | None) -> None:
    """Add the pair ``--<arg>`` / ``--no-<arg>`` of flags setting ``dest``.

    Parameters
    ----------
    group
        An argparse parser or argument group.
    arg
        The option name without dashes (``"hg-correction"``).
    dest
        The attribute of the parsed options.
    help
        Help of the positive flag; the negative one gets "Do not ...".
    default
        The value when neither flag is given (None: keep the scheme's value).
    """
    group.add_argument(f"--{arg}", action="store_true", dest=dest, default=default,
                       help=help)
    neg = "Do not " + help[0].lower() + help[1:]
    group.add_argument(f"--no-{arg}", action="store_false", dest=dest, default=default,
                       help=neg)


class Scheme:
    """The interface of an SPH scheme (as PySPH's).

    Parameters
    ----------
    fluids
        Names of the fluid particle arrays.
    solids
        Names of the solid (boundary) particle arrays.
    dim
        Space dimension.

    Notes
    -----
    Subclasses define :meth:`configure_solver`, :meth:`get_equations` and
    :meth:`setup_properties`, and usually :meth:`add_user_options`,
    :meth:`consume_user_options` and :meth:`attributes_changed`. The solver
    made by :meth:`configure_solver` is kept in ``self.solver``.
    """

    def __init__(self, fluids: Sequence[str], solids: Sequence[str], dim: int) -> None:
        self.fluids = _names(type(self).__name__, "fluids", fluids)
        self.solids = _names(type(self).__name__, "solids", solids)
        self.dim = dim
        self.solver: Any = None
        self.attributes_changed()

    # -- public protocol (PySPH's) ------------------------------------------------------
    def add_user_options(self, group: argparse._ArgumentGroup) -> None:
        """Add the scheme's command-line options to ``group``."""

    def attributes_changed(self) -> None:
        """Recompute what depends on the scheme's parameters (called by
        :meth:`configure`); also the place to check them."""

    def configure(self, **kw: Any) -> None:
        """Set parameters of the scheme (``scheme.configure(h0=0.039)``).

        Raises
        ------
        RuntimeError
            For a name that is not a parameter of the scheme (as PySPH).
        """
        for key, value in kw.items():
            if not hasattr(self, key):
                raise RuntimeError(f"Parameter {key} not defined for "
                                   f"{type(self).__name__}.")
            setattr(self, key, value)
        self.attributes_changed()

    def consume_user_options(self, options: argparse.Namespace) -> None:
        """Take the scheme's parameters from the parsed command line."""

    def configure_solver(self, kernel: Any = None, integrator_cls: type | None = None,
                         extra_steppers: Mapping[str, Any] | None = None,
                         **kw: Any) -> None:
        """Create the solver (``self.solver``) this scheme runs with.

        Parameters
        ----------
        kernel
            The kernel (a scheme default when None).
        integrator_cls
            The integrator class (a scheme default when None).
        extra_steppers
            Array name -> stepper, for arrays the scheme does not integrate
            itself or to replace the scheme's stepper of an array.
        **kw
            Passed on to :class:`psph.solver.solver.Solver` (``tf``, ``dt``,
            ``adaptive_timestep``, ``cfl``, ``output_at_times``...).
        """
        raise NotImplementedError(f"{type(self).__name__} must define configure_solver()")

    def get_equations(self) -> list[Group]:
        """The groups of equations of the scheme."""
        raise NotImplementedError(f"{type(self).__name__} must define get_equations()")

    def get_solver(self) -> Any:
        """The solver made by :meth:`configure_solver` (None before)."""
        return self.solver

    def setup_properties(self, particles: Sequence[ParticleArray], clean: bool = True
                         ) -> None:
        """Give the arrays the properties this scheme needs.

        Parameters
        ----------
        particles
            The particle arrays.
        clean
            Remove the properties the scheme does not need.
        """
        raise NotImplementedError(f"{type(self).__name__} must define setup_properties()")

    # -- psph extensions ----------------------------------------------------------------
    def scheme_properties(self, name: str) -> list[PropertySpec]:
        """The properties the scheme needs on the array ``name`` (none here;
        used by :meth:`check_particles`)."""
        return []

    def check_particles(self, particles: Sequence[ParticleArray]) -> None:
        """Check that every fluid and solid of the scheme is among
        ``particles`` and add the properties of :meth:`scheme_properties` that
        an array lacks (nothing is removed, output arrays are kept). The
        application calls this after ``create_particles``.

        Raises
        ------
        ValueError
            When a fluid or solid array of the scheme is not in ``particles``,
            or an array has a needed property with another stride.
        """
        by_name = {pa.name: pa for pa in particles}
        owner = type(self).__name__
        for kind, names in (("fluid", self.fluids), ("solid", self.solids)):
            for name in names:
                if name not in by_name:
                    raise ValueError(f"{owner}: {kind} array {name!r} is not among the "
                                     f"particle arrays {sorted(by_name)}")
        for name in self.fluids + self.solids:
            pa = by_name[name]
            added = self._ensure_properties(pa, self.scheme_properties(name), clean=False)
            if added:
                logger.debug("%s: added properties %s to array %r", owner, added, name)

    # -- private protocol ---------------------------------------------------------------
    def _ensure_properties(self, pa: ParticleArray, desired: Sequence[PropertySpec],
                           clean: bool = True) -> list[str]:
        """Add the ``desired`` properties ``pa`` lacks; with ``clean`` also
        remove the ones not desired. Returns the names added."""
        specs: dict[str, dict[str, Any]] = {}
        for p in desired:
            spec = {"name": p} if isinstance(p, str) else dict(p)
            specs.setdefault(spec["name"], spec)
        owner = type(self).__name__
        for name, spec in specs.items():
            stride = int(spec.get("stride", 1))
            if name in pa.properties and pa.stride[name] != stride:
                raise ValueError(f"{owner}: array {pa.name!r} has property {name!r} with "
                                 f"stride {pa.stride[name]}, the scheme needs stride "
                                 f"{stride}")
        if clean:
            for name in [n for n in pa.properties if n not in specs]:
                pa.remove_property(name)
        added = [n for n in specs if n not in pa.properties]
        for name in added:
            spec = dict(specs[name])
            spec.pop("name")
            pa.add_property(name, **spec)
        return added

    def _check_number(self, name: str, positive: bool) -> None:
        """Check that parameter ``name`` is a number (not NaN), positive if
        asked."""
        value = getattr(self, name)
        owner = type(self).__name__
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise TypeError(f"{owner}: {name} must be a number, got {value!r}") from None
        if v != v:
            raise ValueError(f"{owner}: {name} is NaN")
        if positive and not v > 0:
            raise ValueError(f"{owner}: {name} must be positive, got {value!r}")

    def _check_numbers(self, positive: Sequence[str] = (), non_negative: Sequence[str] = (),
                       any_sign: Sequence[str] = ()) -> None:
        """Check the parameters that are set (not None): ``positive`` ones
        must be > 0, ``non_negative`` ones >= 0, ``any_sign`` ones numbers."""
        for name in positive:
            if getattr(self, name) is not None:
                self._check_number(name, positive=True)
        for name in list(non_negative) + list(any_sign):
            if getattr(self, name) is not None:
                self._check_number(name, positive=False)
        for name in non_negative:
            value = getattr(self, name)
            if value is not None and float(value) < 0:
                raise ValueError(f"{type(self).__name__}: {name} must not be negative, "
                                 f"got {value!r}")

    def _check_arrays(self, need_fluid: bool = True) -> None:
        """Fluids and solids are lists of names, disjoint, with at least one
        fluid (if ``need_fluid``); ``dim`` is 1, 2 or 3."""
        owner = type(self).__name__
        self.fluids = _names(owner, "fluids", self.fluids)
        self.solids = _names(owner, "solids", self.solids)
        if need_fluid and not self.fluids:
            raise ValueError(f"{owner}: no fluid arrays given")
        both = sorted(set(self.fluids) & set(self.solids))
        if both:
            raise ValueError(f"{owner}: array {both[0]!r} is both a fluid and a solid")
        if self.dim not in (1, 2, 3):
            raise ValueError(f"{owner}: dim must be 1, 2 or 3, got {self.dim!r}")

    def _require(self, name: str, why: str) -> float:
        """The parameter ``name`` as a float; an error saying ``why`` it is
        needed when it is still None."""
        value = getattr(self, name)
        if value is None:
            raise ValueError(f"{type(self).__name__}: {name} is not set ({why}); pass "
                             f"{name}= or call configure({name}=...)")
        return float(value)

    def _make_solver(self, integrator: Integrator, kernel: Any, **kw: Any) -> None:
        """``self.solver``: a :class:`~psph.solver.solver.Solver` in ``dim``
        dimensions (the one place the schemes reach up to the solver)."""
        from ..solver.solver import Solver

        self.solver = Solver(dim=self.dim, integrator=integrator, kernel=kernel, **kw)

    def _integrator_class(self, integrator_cls: type | None, default: type) -> type:
        """``integrator_cls`` (``default`` when None), checked to be an
        :class:`~psph.sph.integrator.Integrator` class."""
        cls = default if integrator_cls is None else integrator_cls
        if not (isinstance(cls, type) and issubclass(cls, Integrator)):
            raise TypeError(f"{type(self).__name__}: integrator_cls must be an Integrator "
                            f"class, got {integrator_cls!r}")
        return cls

    def _smart_getattr(self, obj: Any, var: str) -> Any:
        """``obj.var`` unless it is None (or missing): then ``self.var``."""
        value = getattr(obj, var, None)
        return getattr(self, var) if value is None else value

    def _configure_from_options(self, options: argparse.Namespace,
                                names: Sequence[str]) -> None:
        """:meth:`configure` with the parameters ``names`` taken from the
        parsed command line (those not given keep their values). A value
        that :meth:`attributes_changed` refuses (``--alpha -1``) is a bad
        option value: an :class:`~psph.base.errors.OptionError`, which the
        run says as argparse says a bad option (once, status 2), not a
        traceback."""
        values = {n: self._smart_getattr(options, n) for n in names}
        try:
            self.configure(**values)
        except OptionError:
            raise
        except ValueError as exc:
            # (configure's checks of the values the command line gave)
            raise OptionError(str(exc)) from exc


class UnavailableScheme(Scheme):
    """A PySPH scheme that psph does not have: it takes PySPH's constructor
    arguments (a subclass states them), so that an application offering it
    among other schemes (a :class:`SchemeChooser`) runs with the others, and
    stops with a clear error naming the scheme and its PySPH module as soon
    as it is chosen and set up (``configure_solver``, ``get_equations`` or
    ``setup_properties``). It adds no command-line options.
    """

    #: the PySPH module the scheme comes from (set by each subclass)
    pysph_module = ""

    def _keep(self, args: Mapping[str, Any]) -> None:
        """Keep the constructor's arguments as attributes (``configure``
        accepts them, as PySPH's would)."""
        for key, value in args.items():
            if key not in ("self", "__class__", "fluids", "solids", "dim"):
                setattr(self, key, value)

    def _unavailable(self) -> Any:
        raise NotImplementedError(
            f"{type(self).__name__} ({self.pysph_module} in PySPH) is not in psph yet; "
            "choose another scheme (--scheme)")

    def configure_solver(self, kernel: Any = None, integrator_cls: type | None = None,
                         extra_steppers: Mapping[str, Any] | None = None,
                         **kw: Any) -> None:
        self._unavailable()

    def get_equations(self) -> list[Group]:
        return self._unavailable()

    def setup_properties(self, particles: Sequence[ParticleArray], clean: bool = True
                         ) -> None:
        self._unavailable()


class SchemeChooser(Scheme):
    """Several schemes, one of which a ``--scheme`` option selects.

    Every method delegates to the selected scheme (``self.scheme``).

    Parameters
    ----------
    default
        Name of the scheme used when ``--scheme`` is not given.
    **schemes
        Name -> :class:`Scheme`.

    Examples
    --------
    >>> s = SchemeChooser(default='wcsph', wcsph=WCSPHScheme(
    ...     ['fluid'], [], dim=2, rho0=1.0, c0=10.0, h0=0.1, hdx=1.3))
    >>> s.scheme is s.schemes['wcsph']
    True
    """

    def __init__(self, default: str, **schemes: Scheme) -> None:
        if not schemes:
            raise ValueError("SchemeChooser: give at least one scheme (name=Scheme(...))")
        for name, scheme in schemes.items():
            if not isinstance(scheme, Scheme):
                raise TypeError(f"SchemeChooser: scheme {name!r} is not a Scheme, got "
                                f"{scheme!r}")
        if default not in schemes:
            raise ValueError(f"SchemeChooser: default scheme {default!r} is not one of "
                             f"{list(schemes)}")
        self.default = default
        self.schemes = dict(schemes)
        self.scheme = self.schemes[default]

    def add_user_options(self, group: argparse._ArgumentGroup) -> None:
        """Add every scheme's options (shared names must agree; the
        application's scheme group resolves repeats) and ``--scheme``."""
        for scheme in self.schemes.values():
            scheme.add_user_options(group)
        choices = list(self.schemes)
        group.add_argument("--scheme", action="store", dest="scheme", default=self.default,
                           choices=choices, help=f"the SPH scheme (one of {choices})")

    def attributes_changed(self) -> None:
        self.scheme.attributes_changed()

    def configure(self, **kw: Any) -> None:
        self.scheme.configure(**kw)

    def consume_user_options(self, options: argparse.Namespace) -> None:
        """Select the scheme named by ``options.scheme`` and let it read the
        options."""
        name = getattr(options, "scheme", None) or self.default
        if name not in self.schemes:
            raise OptionError(f"SchemeChooser: unknown scheme {name!r}; choose one of "
                             f"{list(self.schemes)}")
        self.scheme = self.schemes[name]
        self.scheme.consume_user_options(options)

    def configure_solver(self, kernel: Any = None, integrator_cls: type | None = None,
                         extra_steppers: Mapping[str, Any] | None = None,
                         **kw: Any) -> None:
        self.scheme.configure_solver(kernel=kernel, integrator_cls=integrator_cls,
                                     extra_steppers=extra_steppers, **kw)

    def get_equations(self) -> list[Group]:
        return self.scheme.get_equations()

    def get_solver(self) -> Any:
        return self.scheme.get_solver()

    def setup_properties(self, particles: Sequence[ParticleArray], clean: bool = True
                         ) -> None:
        self.scheme.setup_properties(particles, clean)

    def scheme_properties(self, name: str) -> list[PropertySpec]:
        return self.scheme.scheme_properties(name)

    def check_particles(self, particles: Sequence[ParticleArray]) -> None:
        self.scheme.check_particles(particles)


class WCSPHScheme(Scheme):
    r"""Weakly compressible SPH with dynamic boundary particles, as PySPH's
    ``WCSPHScheme``.

    Fluids: Tait equation of state, continuity equation (or summation
    density), the momentum equation with Monaghan's artificial viscosity and
    gravity, XSPH; solids: Tait equation of state (optionally with the
    Hughes-Graham correction) and the continuity equation from the fluids, so
    that walls push back through their pressure (Crespo et al. 2007).

    The groups :meth:`get_equations` builds, in order (each ``for`` over the
    fluids or solids, in the order given):

    0. with ``summation_density``, ``Group(real=False)``:
       ``SummationDensity(fluid <- fluids + solids)``;
    1. ``Group(real=False)``: ``TaitEOS(fluid)``, then for each solid
       ``TaitEOSHGCorrection(solid)`` with ``hg_correction`` else
       ``TaitEOS(solid)``; all with ``rho0, c0, gamma`` (and :math:`p_0 = 0`);
    2. with ``delta_sph`` (and not ``summation_density``):
       ``Group(real=False)``: ``GradientCorrectionPreStep(fluid <- fluid,
       dim)``, then ``Group``: ``GradientCorrection(fluid <- fluid)``,
       ``ContinuityEquationDeltaSPHPreStep(fluid <- fluid)`` (the density
       gradient with the renormalised kernel gradient);
    3. ``Group``: ``ContinuityEquation(solid <- fluids)``; for each fluid
       ``ContinuityEquation(fluid <- fluids + solids)`` (not with
       ``summation_density``), ``ContinuityEquationDeltaSPH(fluid <- fluid,
       c0, delta)`` (with ``delta_sph`` and not ``summation_density``),
       ``MomentumEquation(fluid <- fluids + solids, c0, alpha, beta, gx, gy,
       gz, tensile_correction)`` (``alpha = 0`` with ``delta_sph``),
       ``MomentumEquationDeltaSPH(fluid <- fluid, rho0, c0, alpha)`` (with
       ``delta_sph``), with ``nu > 0`` ``LaminarViscosity(fluid <- fluids +
       solids, nu)`` (``LaminarViscosityDeltaSPH(dim, rho0, nu)`` with
       ``delta_sph``), ``XSPHCorrection(fluid <- fluid)`` (:math:`\epsilon =
       0.5`);
    4. with ``update_h``, ``Group(real=False)``:
       ``UpdateSmoothingLengthFerrari(fluid, dim, hdx)``.

    With ``wall="adami"`` the solids are the generalised walls of Adami, Hu
    & Adams (2012) instead (the equations of ``examples/dam_break.py`` and
    ``examples/dam_break_lobovsky.py``, which take them from here): group 1
    has no equation of state for them; then ``Group``:
    ``SetWallVelocity(solid <- fluids)`` (no-slip ghost velocities;
    ``SetFreeSlipWallVelocity`` with ``wall_slip="free"``; on local walls
    only, so that under MPI the copies' ghost velocities travel in one
    refresh with their pressure and density); then ``Group``:
    ``SolidWallPressureBC(solid <- fluids, rho0, p0 = rho0 c0^2 / gamma, b =
    gamma, gx, gy, gz)`` (the pressure extrapolated from the fluid with the
    hydrostatic term, the density from it); with ``clamp_wall_pressure``
    ``Group``: ``ClampWallPressure(solid, rho0)`` (walls never pull); in
    the rates' group (3) the solids have no continuity equation; each fluid's
    ``ContinuityEquation`` is followed, with ``delta > 0``, by the density
    diffusion of Molteni & Colagrossi ``DensityDiffusion(fluid <- fluids +
    solids, c0, delta)``, whose sources include the walls (with
    ``wall_diffusion``, the default) with the density they take from the
    extrapolated pressure; its ``MomentumEquation`` sums over the fluids,
    followed by ``MomentumEquation(fluid <- solids, c0, alpha = beta = 0)``
    (the walls' pressure force) and, with ``alpha > 0``,
    ``SolidWallArtificialViscosity(fluid <- solids, alpha)`` and, with
    ``wall_repulsion`` (the default), the safety net
    ``SolidWallRepulsion(fluid <- solids, c0)``, which pushes back only a
    fluid particle that has gone past a wall's face (without it slow
    particles creep through the gaps between the wall particles where the
    extrapolated pressure falls short; docs/accuracy.md, walls). Solids get
    no stepper. The walls belong among the diffusion's sources: next to a wall
    a fluid-only sum has a one-sided support and pulls a particle's density
    towards that of the lighter fluid above it, so the particle loses the
    pressure that holds it off the wall and creeps into it
    (docs/accuracy.md, walls). ``delta_sph`` is refused with these walls:
    its diffusion sums over the fluid only.

    Parameters
    ----------
    fluids
        Names of the fluid arrays.
    solids
        Names of the solid (wall) arrays.
    dim
        Space dimension (1, 2 or 3).
    rho0
        Reference density :math:`\rho_0`.
    c0
        Reference speed of sound :math:`c_0`.
    h0
        Reference smoothing length (for the default time step
        :math:`0.5\, h_0 / c_0`); may be set later with ``configure(h0=...)``.
    hdx
        Ratio of :math:`h` to the particle spacing (for ``update_h``).
    gamma
        Exponent of the Tait equation of state.
    gx, gy, gz
        Body force per unit mass (gravity).
    alpha, beta
        Coefficients of the artificial viscosity.
    delta
        Density diffusion coefficient :math:`\delta` of the delta-SPH terms.
    nu
        Kinematic viscosity (laminar viscosity of Morris et al. 1997, or
        of Sun et al. 2017 with ``delta_sph``); None or 0 for none.
    tensile_correction
        Monaghan's tensile instability correction in the momentum equation.
    hg_correction
        Hughes-Graham correction: solid densities below :math:`\rho_0` are
        reset to it before the pressure is computed.
    update_h
        Update the fluids' smoothing lengths from their densities (Ferrari et
        al. 2009) after every evaluation.
    delta_sph
        Add the delta-SPH density diffusion and viscosity (Marrone et al.
        2011) in place of Monaghan's viscosity.
    summation_density
        Density of the fluids by kernel summation instead of the continuity
        equation.
    wall
        ``"dynamic"`` (boundary particles, PySPH's) or ``"adami"`` (the
        generalised walls; see above).
    clamp_wall_pressure
        With ``wall="adami"``: negative wall pressures are set to zero.
    wall_slip
        With ``wall="adami"``: the ghost velocities of the walls for the
        viscous terms, ``"no"`` (no slip) or ``"free"`` (only the normal
        velocity is mirrored; the solids then need their unit normals, in
        the stride-3 property ``normal``, for example from
        :func:`psph.tools.geometry.box_wall_normals`).
    wall_diffusion
        With ``wall="adami"``: the walls are among the density diffusion's
        sources (``False`` leaves them out, to show the leaks that causes).
    wall_repulsion
        With ``wall="adami"``: the safety net
        :class:`~psph.sph.wc.transport_velocity.SolidWallRepulsion` (the
        fluids then need ``wall_phi`` and the stride-3 ``wall_gradphi``,
        which :meth:`setup_properties` gives them).

    Notes
    -----
    Command-line options (:meth:`add_user_options`), all defaulting to the
    constructor's values: ``--alpha``, ``--beta``, ``--delta``, ``--gamma``,
    ``--[no-]tensile-correction``, ``--[no-]hg-correction``,
    ``--[no-]update-h``, ``--[no-]delta-sph``, ``--[no-]summation-density``,
    ``--wall dynamic|adami``, ``--wall-slip no|free``.

    With ``wall="adami"``, ``delta`` is the coefficient of Molteni &
    Colagrossi's density diffusion (0 leaves it out); with dynamic walls it
    is used only by ``delta_sph``, as in PySPH.

    Differences from PySPH 1.0b2:

    * ``--delta`` is honoured (PySPH defines the option but ignores it).
    * Solids are integrated with
      :class:`~psph.sph.integrator_step.WCSPHBoundaryStep` (density only),
      PySPH gives them a ``WCSPHStep`` whose accelerations stay zero: the
      same motion (none), without the dead updates.
    * The integrators with default steppers are
      :class:`~psph.sph.integrator.PECIntegrator` (default),
      :class:`~psph.sph.integrator.EPECIntegrator` and
      :class:`~psph.sph.integrator.TVDRK3Integrator` (fluids with
      :class:`~psph.sph.integrator_step.WCSPHTVDRK3Step`, dynamic walls with
      :class:`~psph.sph.integrator_step.WCSPHTVDRK3BoundaryStep`). Other
      integrator classes need ``extra_steppers`` for every fluid and solid.
    * Solid arrays get no ``lb_weight`` constant: psph balances load by
      measured cost.
    """

    def __init__(self, fluids: Sequence[str], solids: Sequence[str], dim: int,
                 rho0: float, c0: float, h0: float | None, hdx: float | None,
                 gamma: float = 7.0, gx: float = 0.0, gy: float = 0.0, gz: float = 0.0,
                 alpha: float = 0.1, beta: float = 0.0, delta: float = 0.1,
                 nu: float | None = 0.0, tensile_correction: bool = False,
                 hg_correction: bool = False, update_h: bool = False,
                 delta_sph: bool = False, summation_density: bool = False,
                 wall: str = "dynamic", clamp_wall_pressure: bool = True,
                 wall_slip: str = "no", wall_diffusion: bool = True,
                 wall_repulsion: bool = True) -> None:
        self.wall = wall
        self.wall_repulsion = wall_repulsion
        self.clamp_wall_pressure = clamp_wall_pressure
        self.wall_slip = wall_slip
        self.wall_diffusion = wall_diffusion
        self.rho0 = rho0
        self.c0 = c0
        self.gamma = gamma
        self.h0 = h0
        self.hdx = hdx
        self.gx = gx
        self.gy = gy
        self.gz = gz
        self.alpha = alpha
        self.beta = beta
        self.delta = delta
        self.nu = nu
        self.tensile_correction = tensile_correction
        self.hg_correction = hg_correction
        self.update_h = update_h
        self.delta_sph = delta_sph
        self.summation_density = summation_density
        super().__init__(fluids, solids, dim)

    # -- parameters -------------------------------------------------------------------
    def attributes_changed(self) -> None:
        """Check the parameters (called on construction and by :meth:`configure`).

        Raises
        ------
        ValueError
            For an array both fluid and solid, no fluid, a dimension other
            than 1, 2, 3, a non-positive ``rho0``, ``c0``, ``gamma``, ``h0`` or
            ``hdx``, or a negative ``alpha``, ``beta``, ``delta`` or ``nu``.
        """
        self._check_arrays()
        for name in ("rho0", "c0", "gamma", "alpha", "beta", "delta", "gx", "gy", "gz"):
            self._check_number(name, positive=name in ("rho0", "c0", "gamma"))
        self._check_numbers(positive=("h0", "hdx"),
                            non_negative=("alpha", "beta", "delta", "nu"))
        if self.wall not in WALL_TYPES:
            raise ValueError(f"WCSPHScheme: wall must be one of {WALL_TYPES}, got "
                             f"{self.wall!r}")
        if self.wall_slip not in WALL_SLIPS:
            raise ValueError(f"WCSPHScheme: wall_slip must be one of {WALL_SLIPS}, got "
                             f"{self.wall_slip!r}")
        if self.wall == "adami" and self.delta_sph:
            # Its diffusion sums over the fluid alone; next to a generalised
            # wall that lets particles creep into it (docs/accuracy.md, walls).
            raise ValueError("WCSPHScheme: delta_sph is not available with wall='adami' "
                             "(its density diffusion has no wall term); use "
                             "wall='dynamic', or leave delta_sph off: the Adami walls' "
                             "own density diffusion (delta) has the walls among its "
                             "sources")

    # -- command line -----------------------------------------------------------------
    def add_user_options(self, group: argparse._ArgumentGroup) -> None:
        """``--alpha``, ``--beta``, ``--delta``, ``--gamma`` and the
        ``--[no-]`` switches (see the class Notes)."""
        group.add_argument("--alpha", action="store", type=float, dest="alpha",
                           default=None, help="alpha of the artificial viscosity")
        group.add_argument("--beta", action="store", type=float, dest="beta",
                           default=None, help="beta of the artificial viscosity")
        group.add_argument("--delta", action="store", type=float, dest="delta",
                           default=None, help="delta of the delta-SPH density diffusion")
        group.add_argument("--gamma", action="store", type=float, dest="gamma",
                           default=None, help="gamma of the Tait equation of state")
        add_bool_argument(group, "tensile-correction", dest="tensile_correction",
                          help="Use the tensile instability correction.", default=None)
        add_bool_argument(group, "hg-correction", dest="hg_correction",
                          help="Use the Hughes-Graham correction on solids.", default=None)
        add_bool_argument(group, "update-h", dest="update_h",
                          help="Update the smoothing length as per Ferrari et al.",
                          default=None)
        add_bool_argument(group, "delta-sph", dest="delta_sph",
                          help="Use the delta-SPH correction terms.", default=None)
        add_bool_argument(group, "summation-density", dest="summation_density",
                          help="Use summation density instead of continuity.",
                          default=None)
        group.add_argument("--wall", choices=WALL_TYPES, dest="wall", default=None,
                           help="solid walls: dynamic boundary particles (PySPH's) or the "
                                "generalised walls of Adami, Hu & Adams (2012)")
        group.add_argument("--wall-slip", choices=WALL_SLIPS, dest="wall_slip", default=None,
                           help="generalised walls: no-slip or free-slip ghost velocities "
                                "for the viscous terms")

    def consume_user_options(self, options: argparse.Namespace) -> None:
        """Take every option that was given; the others keep their values."""
        names = ["gamma", "tensile_correction", "hg_correction", "update_h", "delta_sph",
                 "alpha", "beta", "delta", "summation_density", "wall", "wall_slip"]
        self._configure_from_options(options, names)

    # -- solver ---------------------------------------------------------------------------
    def get_timestep(self, cfl: float = 0.5) -> float:
        """The default time step :math:`C\\, h_0 / c_0`."""
        return cfl * self._require("h0", "the default time step uses it") / float(self.c0)

    def configure_solver(self, kernel: Any = None, integrator_cls: type | None = None,
                         extra_steppers: Mapping[str, Any] | None = None,
                         **kw: Any) -> None:
        """Create ``self.solver``: a :class:`~psph.solver.solver.Solver` with
        ``integrator_cls`` (default :class:`~psph.sph.integrator.PECIntegrator`)
        stepping the fluids with :class:`~psph.sph.integrator_step.WCSPHStep`
        and the solids with :class:`~psph.sph.integrator_step.WCSPHBoundaryStep`
        (``extra_steppers`` add or replace steppers), the ``kernel`` (default
        ``CubicSpline(dim)``) and ``dt`` (default :meth:`get_timestep`).
        Other keywords go to the solver.

        Raises
        ------
        TypeError
            When ``integrator_cls`` is not an Integrator class.
        ValueError
            When the integrator class has no default WCSPH steppers and
            ``extra_steppers`` does not cover every fluid and solid.
        """
        owner = type(self).__name__
        self.attributes_changed()
        kernel = CubicSpline(dim=self.dim) if kernel is None else kernel
        cls = self._integrator_class(integrator_cls, PECIntegrator)
        steppers = dict(extra_steppers or {})
        missing = [n for n in self.fluids + self.solids if n not in steppers]
        rk3 = issubclass(cls, TVDRK3Integrator)
        if missing and not (rk3 or issubclass(cls, (PECIntegrator, EPECIntegrator))):
            raise ValueError(f"{owner}: the WCSPH steppers run only with PECIntegrator, "
                             f"EPECIntegrator or TVDRK3Integrator, not {cls.__name__}; give "
                             f"extra_steppers for arrays {missing}")
        for name in self.fluids:
            steppers.setdefault(name, WCSPHTVDRK3Step() if rk3 else WCSPHStep())
        if self.wall == "dynamic":
            # (generalised walls take their density from their pressure)
            for name in self.solids:
                steppers.setdefault(name, WCSPHTVDRK3BoundaryStep() if rk3
                                    else WCSPHBoundaryStep())
        if kw.get("dt") is None:
            kw["dt"] = self.get_timestep()
        self._make_solver(cls(**steppers), kernel, **kw)

    # -- equations ------------------------------------------------------------------------
    def get_equations(self) -> list[Group]:
        """The groups of equations (listed in the class docstring)."""
        from .wc.density_diffusion import DensityDiffusion
        from .wc.kernel_correction import GradientCorrection, GradientCorrectionPreStep
        from .wc.transport_velocity import (
            ClampWallPressure,
            SetFreeSlipWallVelocity,
            SetWallVelocity,
            SolidWallArtificialViscosity,
            SolidWallPressureBC,
            SolidWallRepulsion,
        )
        from .wc.viscosity import LaminarViscosity, LaminarViscosityDeltaSPH

        self.attributes_changed()
        rho0, c0, gamma = float(self.rho0), float(self.c0), float(self.gamma)
        everything = self.fluids + self.solids
        continuity = not self.summation_density
        delta_sph = self.delta_sph and continuity
        equations: list[Group] = []

        if self.summation_density:
            equations.append(Group([SummationDensity(dest=name, sources=everything)
                                    for name in self.fluids], real=False))

        eos: list[Any] = [TaitEOS(dest=name, sources=None, rho0=rho0, c0=c0, gamma=gamma)
                          for name in self.fluids]
        adami = self.wall == "adami" and bool(self.solids)
        if adami:
            ghost = SetFreeSlipWallVelocity if self.wall_slip == "free" else SetWallVelocity
            equations.append(Group(eos, real=False))
            # On local walls only: a wall copy gets its ghost velocity from
            # its owner in the refresh that brings its pressure and density
            # (one exchange; in a real=False group the copies' own Shepard
            # sums would need a refresh of their own first).
            equations.append(Group([ghost(dest=name, sources=self.fluids)
                                    for name in self.solids]))
            equations.append(Group([SolidWallPressureBC(
                dest=name, sources=self.fluids, rho0=rho0, p0=rho0 * c0 * c0 / gamma,
                b=gamma, gx=float(self.gx), gy=float(self.gy), gz=float(self.gz))
                for name in self.solids]))
            if self.clamp_wall_pressure:
                equations.append(Group([ClampWallPressure(dest=name, sources=None, rho0=rho0)
                                        for name in self.solids]))
        else:
            solid_eos = TaitEOSHGCorrection if self.hg_correction else TaitEOS
            eos += [solid_eos(dest=name, sources=None, rho0=rho0, c0=c0, gamma=gamma)
                    for name in self.solids]
            equations.append(Group(eos, real=False))

        if delta_sph:
            # The density gradient with the renormalised kernel gradient.
            equations.append(Group([GradientCorrectionPreStep(dest=name, sources=[name],
                                                              dim=self.dim)
                                    for name in self.fluids], real=False))
            pre: list[Any] = []
            for name in self.fluids:
                pre += [GradientCorrection(dest=name, sources=[name]),
                        ContinuityEquationDeltaSPHPreStep(dest=name, sources=[name])]
            equations.append(Group(pre))

        rates: list[Any] = [] if adami else [
            ContinuityEquation(dest=name, sources=self.fluids) for name in self.solids]
        # with generalised walls the walls push through their extrapolated
        # pressure and their ghost velocities, in their own terms
        pushers = self.fluids if adami else everything
        for name in self.fluids:
            if continuity:
                rates.append(ContinuityEquation(dest=name, sources=everything))
            if adami and continuity and float(self.delta) > 0:
                # The walls among the sources, with the density they take from
                # their extrapolated pressure: a fluid-only sum has a one-sided
                # support next to a wall and lets particles creep into it
                # (docs/accuracy.md, walls).
                rates.append(DensityDiffusion(
                    dest=name, sources=everything if self.wall_diffusion else self.fluids,
                    c0=c0, delta=float(self.delta)))
            if delta_sph:
                rates.append(ContinuityEquationDeltaSPH(dest=name, sources=[name], c0=c0,
                                                        delta=float(self.delta)))
            # With delta-SPH its own viscosity term replaces Monaghan's.
            rates.append(MomentumEquation(
                dest=name, sources=pushers, c0=c0,
                alpha=0.0 if self.delta_sph else float(self.alpha), beta=float(self.beta),
                gx=float(self.gx), gy=float(self.gy), gz=float(self.gz),
                tensile_correction=bool(self.tensile_correction)))
            if adami:
                rates.append(MomentumEquation(
                    dest=name, sources=self.solids, c0=c0, alpha=0.0, beta=0.0,
                    tensile_correction=bool(self.tensile_correction)))
                if float(self.alpha) > 0:
                    rates.append(SolidWallArtificialViscosity(
                        dest=name, sources=self.solids, alpha=float(self.alpha)))
                if self.wall_repulsion:
                    rates.append(SolidWallRepulsion(dest=name, sources=self.solids, c0=c0))
            if self.delta_sph:
                rates.append(MomentumEquationDeltaSPH(dest=name, sources=[name], rho0=rho0,
                                                      c0=c0, alpha=float(self.alpha)))
            nu = float(self.nu or 0.0)  # None (PySPH's examples pass it): no viscosity
            if abs(nu) > 1e-14:
                rates.append(LaminarViscosityDeltaSPH(dest=name, sources=everything,
                                                      dim=self.dim, rho0=rho0, nu=nu)
                             if self.delta_sph else
                             LaminarViscosity(dest=name, sources=everything, nu=nu))
            rates.append(XSPHCorrection(dest=name, sources=[name]))
        equations.append(Group(rates))

        if self.update_h:
            hdx = self._require("hdx", "update_h uses it")
            equations.append(Group([UpdateSmoothingLengthFerrari(dest=name, sources=None,
                                                                 dim=self.dim, hdx=hdx)
                                    for name in self.fluids], real=False))
        return equations

    # -- properties ---------------------------------------------------------------------
    def scheme_properties(self, name: str) -> list[PropertySpec]:
        """The WCSPH property set (that of
        :func:`psph.base.utils.get_particle_array_wcsph`), plus the stride-9
        ``m_mat`` and stride-3 ``gradrho`` with ``delta_sph``; with
        ``wall="adami"`` the solids also get the walls' properties (and the
        stride-3 ``normal`` with ``wall_slip="free"``)."""
        props: list[PropertySpec] = list(get_particle_array_wcsph(name="junk").properties)
        if self.delta_sph:
            props += [{"name": "m_mat", "stride": 9}, {"name": "gradrho", "stride": 3}]
        if self.wall == "adami" and self.wall_repulsion and name in self.fluids:
            props += list(ADAMI_REPULSION_PROPERTIES)
        if self.wall == "adami" and name in self.solids:
            props += list(ADAMI_WALL_PROPERTIES)
            if self.wall_slip == "free":
                # the walls' unit normals, which the scene sets
                props.append({"name": "normal", "stride": 3})
        return props

    def setup_properties(self, particles: Sequence[ParticleArray], clean: bool = True
                         ) -> None:
        """Give every array in ``particles`` the WCSPH properties
        (:meth:`scheme_properties`) and the output arrays ``x y z u v w rho m
        h pid gid tag p``.

        Parameters
        ----------
        particles
            The particle arrays (fluids, solids, or any other).
        clean
            Remove the properties that are not in the WCSPH set (as PySPH).
        """
        for pa in particles:
            self._ensure_properties(pa, self.scheme_properties(pa.name), clean)
            pa.set_output_arrays(WCSPH_OUTPUT)


class TVFScheme(Scheme):
    r"""The transport-velocity formulation of Adami, Hu & Adams (2013) with
    the generalised walls of Adami, Hu & Adams (2012), as PySPH's.

    Groups of equations (PySPH's, from :mod:`psph.sph.wc.transport_velocity`):

    1. ``SummationDensity`` of every fluid over fluids and solids
       (``real=False``);
    2. ``StateEquation`` (:math:`p = p_0(\rho/\rho_0 - 1)`) of the fluids and
       ``SetWallVelocity`` of the solids (``real=False``);
    3. ``SolidWallPressureBC`` of the solids from the fluids (``real=False``);
    4. for each fluid ``MomentumEquationPressureGradient`` (with the
       background pressure ``pb``, gravity and ``tdamp``), with ``alpha > 0``
       ``MomentumEquationArtificialViscosity``, with ``nu > 0``
       ``MomentumEquationViscosity`` (fluids) and ``SolidWallNoSlipBC``
       (solids), and ``MomentumEquationArtificialStress`` (fluids).

    Fluids are stepped by
    :class:`~psph.sph.integrator_step.TransportVelocityStep` in a
    :class:`~psph.sph.integrator.PECIntegrator`; solids do not move. The
    default kernel is the quintic spline.

    Parameters
    ----------
    fluids, solids
        Names of the fluid and solid arrays.
    dim
        Space dimension.
    rho0, c0
        Reference density and speed of sound.
    nu
        Kinematic viscosity (0 or None: inviscid).
    p0
        Reference pressure of the state equation (:math:`\rho_0 c_0^2`).
    pb
        Background pressure (usually ``p0``).
    h0
        Reference smoothing length (for :meth:`get_timestep`).
    gx, gy, gz
        Body force per unit mass.
    alpha
        Artificial viscosity coefficient (0: none).
    tdamp
        The body force is ramped up over this time.

    Notes
    -----
    Parameters may be None at construction (PySPH's examples set them in
    ``consume_user_options``) and must be set before :meth:`get_equations`.
    Command-line options: ``--alpha``, ``--tdamp``. PySPH 1.0b2 ignores the
    ``tdamp`` given to the constructor (only ``--tdamp`` or
    :meth:`configure` set it); psph honours it.
    """

    def __init__(self, fluids: Sequence[str], solids: Sequence[str], dim: int,
                 rho0: float, c0: float | None, nu: float | None, p0: float | None,
                 pb: float | None, h0: float | None, gx: float | None = 0.0,
                 gy: float = 0.0, gz: float = 0.0, alpha: float = 0.0,
                 tdamp: float = 0.0) -> None:
        self.rho0 = rho0
        self.c0 = c0
        self.nu = nu
        self.p0 = p0
        self.pb = pb
        self.h0 = h0
        self.gx = gx
        self.gy = gy
        self.gz = gz
        self.alpha = alpha
        self.tdamp = tdamp
        super().__init__(fluids, solids, dim)

    def attributes_changed(self) -> None:
        """Check the parameters that are set.

        Raises
        ------
        ValueError
            For an array both fluid and solid, no fluid, a bad ``dim``, a
            non-positive ``rho0``, ``c0``, ``h0`` or a negative ``nu``,
            ``alpha``, ``tdamp``, ``p0``, ``pb``.
        """
        self._check_arrays()
        self._check_numbers(positive=("rho0", "c0", "h0"),
                            non_negative=("nu", "alpha", "tdamp", "p0", "pb"),
                            any_sign=("gx", "gy", "gz"))

    def _value(self, name: str, default: float | None = None) -> float:
        """A parameter for the equations: its value, ``default`` if None and a
        default is given, else an error naming it."""
        if getattr(self, name) is None and default is not None:
            return default
        return self._require(name, "the equations use it")

    # -- command line -----------------------------------------------------------------
    def add_user_options(self, group: argparse._ArgumentGroup) -> None:
        """``--alpha`` and ``--tdamp``."""
        group.add_argument("--alpha", action="store", type=float, dest="alpha",
                           default=None, help="alpha of the artificial viscosity")
        group.add_argument("--tdamp", action="store", type=float, dest="tdamp",
                           default=None, help="time over which the body force is ramped up")

    def consume_user_options(self, options: argparse.Namespace) -> None:
        self._configure_from_options(options, ("alpha", "tdamp"))

    # -- solver ---------------------------------------------------------------------------
    def get_timestep(self, cfl: float = 0.25) -> float:
        r"""The smaller of the acoustic step :math:`C h_0/c_0` and, with
        viscosity, the viscous step :math:`h_0^2/(8\nu)` (and 1)."""
        h0 = self._require("h0", "the time step uses it")
        dt = min(cfl * h0 / self._require("c0", "the time step uses it"), 1.0)
        nu = float(self.nu or 0.0)
        if nu > 1e-12:
            dt = min(dt, 0.125 * h0 * h0 / nu)
        return dt

    def _default_kernel_and_integrator(self, kernel: Any, integrator_cls: type | None
                                       ) -> tuple[Any, type]:
        from ..base.kernels import QuinticSpline

        kernel = QuinticSpline(dim=self.dim) if kernel is None else kernel
        return kernel, self._integrator_class(integrator_cls, PECIntegrator)

    def _fluid_stepper(self) -> Any:
        from .integrator_step import TransportVelocityStep

        return TransportVelocityStep()

    def configure_solver(self, kernel: Any = None, integrator_cls: type | None = None,
                         extra_steppers: Mapping[str, Any] | None = None,
                         **kw: Any) -> None:
        """Create ``self.solver``: ``integrator_cls`` (default
        :class:`~psph.sph.integrator.PECIntegrator`) stepping the fluids (the
        solids stay fixed unless ``extra_steppers`` move them), the
        ``kernel`` (default ``QuinticSpline(dim)``); other keywords go to the
        solver (give ``dt``: as in PySPH the scheme does not set it; see
        :meth:`get_timestep`)."""
        self.attributes_changed()
        kernel, cls = self._default_kernel_and_integrator(kernel, integrator_cls)
        steppers = dict(extra_steppers or {})
        for name in self.fluids:
            steppers.setdefault(name, self._fluid_stepper())
        self._make_solver(cls(**steppers), kernel, **kw)

    # -- equations ------------------------------------------------------------------------
    def _gravity(self) -> dict[str, float]:
        return {"gx": self._value("gx", 0.0), "gy": self._value("gy", 0.0),
                "gz": self._value("gz", 0.0)}

    def _viscous_terms(self, fluid: str) -> list[Any]:
        """The artificial and laminar viscosity of ``fluid`` (see
        :func:`wall_viscous_terms`)."""
        alpha = self._value("alpha", 0.0)
        return wall_viscous_terms(fluid, self.fluids, self.solids, alpha=alpha,
                                  c0=self._value("c0") if alpha > 0.0 else 0.0,
                                  nu=self._value("nu", 0.0))

    def get_equations(self) -> list[Group]:
        """The four groups listed in the class docstring (the wall groups only
        with solids)."""
        from .wc.transport_velocity import (
            MomentumEquationArtificialStress,
            MomentumEquationPressureGradient,
            SetWallVelocity,
            SolidWallPressureBC,
            StateEquation,
        )
        from .wc.transport_velocity import SummationDensity as TVFSummationDensity

        self.attributes_changed()
        everything = self.fluids + self.solids
        rho0, p0 = self._value("rho0"), self._value("p0")
        gravity = self._gravity()
        equations = [Group([TVFSummationDensity(dest=f, sources=everything)
                            for f in self.fluids], real=False)]
        state: list[Any] = [StateEquation(dest=f, sources=None, p0=p0, rho0=rho0, b=1.0)
                            for f in self.fluids]
        state += [SetWallVelocity(dest=s, sources=self.fluids) for s in self.solids]
        equations.append(Group(state, real=False))
        if self.solids:
            equations.append(Group([SolidWallPressureBC(dest=s, sources=self.fluids, b=1.0,
                                                        rho0=rho0, p0=p0, **gravity)
                                    for s in self.solids], real=False))
        momentum: list[Any] = []
        for fluid in self.fluids:
            momentum.append(MomentumEquationPressureGradient(
                dest=fluid, sources=everything, pb=self._value("pb", 0.0),
                tdamp=self._value("tdamp", 0.0), **gravity))
            momentum += self._viscous_terms(fluid)
            momentum.append(MomentumEquationArtificialStress(dest=fluid, sources=self.fluids))
        equations.append(Group(momentum))
        return equations

    # -- properties ---------------------------------------------------------------------
    def scheme_properties(self, name: str) -> list[PropertySpec]:
        """PySPH's transport-velocity fluid properties for a fluid, its solid
        properties for a solid (and for any other array)."""
        from ..base.utils import get_particle_array_tvf_fluid, get_particle_array_tvf_solid

        make = (get_particle_array_tvf_fluid if name in self.fluids
                else get_particle_array_tvf_solid)
        return list(make(name="junk").properties)

    def _output_arrays(self, name: str) -> list[str]:
        from ..base.utils import get_particle_array_tvf_fluid, get_particle_array_tvf_solid

        make = (get_particle_array_tvf_fluid if name in self.fluids
                else get_particle_array_tvf_solid)
        return list(make(name="junk").output_property_arrays)

    def setup_properties(self, particles: Sequence[ParticleArray], clean: bool = True
                         ) -> None:
        """Give the fluids and solids of the scheme the properties of
        :meth:`scheme_properties` and PySPH's output arrays (other arrays are
        left alone, as in PySPH).

        Raises
        ------
        ValueError
            When a fluid or solid of the scheme is not among ``particles``.
        """
        by_name = {pa.name: pa for pa in particles}
        for name in self.fluids + self.solids:
            if name not in by_name:
                raise ValueError(f"{type(self).__name__}: array {name!r} is not among the "
                                 f"particle arrays {sorted(by_name)}")
            pa = by_name[name]
            self._ensure_properties(pa, self.scheme_properties(name), clean)
            pa.set_output_arrays(self._output_arrays(name))


#: The properties PySPH's Adami-Hu-Adams scheme adds to the fluids (for the
#: continuity equation and the WCSPH step).
AHA_FLUID_PROPS = ["cs", "arho", "rho0", "u0", "v0", "w0", "x0", "y0", "z0", "ax", "ay",
                   "az"]


class AdamiHuAdamsScheme(TVFScheme):
    r"""Weakly compressible SPH with the generalised walls of Adami, Hu &
    Adams (2012), as PySPH's (which steps it with the WCSPH
    predictor-corrector rather than the paper's integrator).

    Groups of equations (from :mod:`psph.sph.wc.transport_velocity` and
    :mod:`psph.sph.wc.basic`):

    1. ``VolumeSummation`` and ``TaitEOS`` (with background pressure ``p0``)
       of the fluids, ``VolumeSummation`` and ``SetWallVelocity`` of the
       solids (``real=False``);
    2. ``SolidWallPressureBC`` of the solids with :math:`p_0 = B = \rho_0
       c_0^2/\gamma`, :math:`b = 1` (``real=False``);
    3. for each fluid ``ContinuityEquation`` (fluids), ``ContinuitySolid``
       (solids, with their ghost velocity), ``MomentumEquationPressureGradient``
       (no background pressure), the viscous terms of :class:`TVFScheme`
       and ``XSPHCorrection``.

    Fluids are stepped by :class:`~psph.sph.integrator_step.WCSPHStep` in a
    :class:`~psph.sph.integrator.PECIntegrator`; solids do not move. Default
    kernel: the quintic spline.

    Parameters
    ----------
    fluids, solids, dim, rho0, c0, nu, h0, gx, gy, gz, tdamp, alpha
        As :class:`TVFScheme`.
    p0
        Background pressure of the Tait equation (0 by default).
    gamma
        Exponent of the Tait equation (7 by default).

    Notes
    -----
    Command-line options: ``--alpha``, ``--tdamp``, ``--gamma``.
    """

    def __init__(self, fluids: Sequence[str], solids: Sequence[str], dim: int,
                 rho0: float, c0: float | None, nu: float | None, h0: float | None,
                 gx: float = 0.0, gy: float = 0.0, gz: float = 0.0, p0: float = 0.0,
                 gamma: float = 7.0, tdamp: float = 0.0, alpha: float = 0.0) -> None:
        self.gamma = gamma
        self.B: float | None = None
        super().__init__(fluids, solids, dim, rho0=rho0, c0=c0, nu=nu, p0=p0, pb=0.0, h0=h0,
                         gx=gx, gy=gy, gz=gz, alpha=alpha, tdamp=tdamp)

    def attributes_changed(self) -> None:
        """Check the parameters and compute :math:`B = \\rho_0 c_0^2/\\gamma`
        (once ``c0`` is set)."""
        super().attributes_changed()
        self._check_numbers(positive=("gamma",), any_sign=("p0",))
        if self.c0 is not None and self.rho0 is not None and self.gamma is not None:
            self.B = float(self.c0) ** 2 * float(self.rho0) / float(self.gamma)

    def add_user_options(self, group: argparse._ArgumentGroup) -> None:
        """``--alpha``, ``--tdamp`` and ``--gamma``."""
        super().add_user_options(group)
        group.add_argument("--gamma", action="store", type=float, dest="gamma",
                           default=None, help="gamma of the Tait equation of state")

    def consume_user_options(self, options: argparse.Namespace) -> None:
        self._configure_from_options(options, ("alpha", "tdamp", "gamma"))

    def _fluid_stepper(self) -> Any:
        return WCSPHStep()

    def get_equations(self) -> list[Group]:
        """The three groups listed in the class docstring."""
        from .wc.transport_velocity import (
            ContinuityEquation as TVFContinuityEquation,
        )
        from .wc.transport_velocity import (
            ContinuitySolid,
            MomentumEquationPressureGradient,
            SetWallVelocity,
            SolidWallPressureBC,
            VolumeSummation,
        )

        self.attributes_changed()
        everything = self.fluids + self.solids
        rho0 = self._value("rho0")
        c0 = self._value("c0")
        gravity = self._gravity()
        first: list[Any] = []
        for fluid in self.fluids:
            first.append(VolumeSummation(dest=fluid, sources=everything))
            first.append(TaitEOS(dest=fluid, sources=None, rho0=rho0, c0=c0,
                                 gamma=self._value("gamma"), p0=self._value("p0", 0.0)))
        for solid in self.solids:
            first.append(VolumeSummation(dest=solid, sources=everything))
            first.append(SetWallVelocity(dest=solid, sources=self.fluids))
        equations = [Group(first, real=False)]
        B = c0 * c0 * rho0 / self._value("gamma")
        if self.solids:
            equations.append(Group([SolidWallPressureBC(dest=s, sources=self.fluids, b=1.0,
                                                        rho0=rho0, p0=B, **gravity)
                                    for s in self.solids], real=False))
        rates: list[Any] = []
        for fluid in self.fluids:
            rates.append(TVFContinuityEquation(dest=fluid, sources=self.fluids))
            if self.solids:
                rates.append(ContinuitySolid(dest=fluid, sources=self.solids))
            rates.append(MomentumEquationPressureGradient(
                dest=fluid, sources=everything, pb=0.0, tdamp=self._value("tdamp", 0.0),
                **gravity))
            rates += self._viscous_terms(fluid)
            rates.append(XSPHCorrection(dest=fluid, sources=[fluid]))
        equations.append(Group(rates))
        return equations

    def scheme_properties(self, name: str) -> list[PropertySpec]:
        """Those of :class:`TVFScheme`, and for fluids also ``cs, arho,
        rho0``, the WCSPH step's ``x0 ... w0`` and ``ax, ay, az``."""
        props = super().scheme_properties(name)
        if name in self.fluids:
            props += AHA_FLUID_PROPS
        return props


def wall_viscous_terms(fluid: str, fluids: Sequence[str], solids: Sequence[str],
                       alpha: float, c0: float, nu: float) -> list[Any]:
    """The viscous terms of ``fluid`` as PySPH's TVF, Adami-Hu-Adams and EDAC
    schemes add them: ``MomentumEquationArtificialViscosity`` (fluids and
    solids) with ``alpha > 0``; ``MomentumEquationViscosity`` (fluids) and,
    with solids, ``SolidWallNoSlipBC`` with ``nu > 0``."""
    from .wc.transport_velocity import (
        MomentumEquationArtificialViscosity,
        MomentumEquationViscosity,
        SolidWallNoSlipBC,
    )

    out: list[Any] = []
    if alpha > 0.0:
        out.append(MomentumEquationArtificialViscosity(
            dest=fluid, sources=list(fluids) + list(solids), c0=c0, alpha=alpha))
    if nu > 0.0:
        out.append(MomentumEquationViscosity(dest=fluid, sources=list(fluids), nu=nu))
        if solids:
            out.append(SolidWallNoSlipBC(dest=fluid, sources=list(solids), nu=nu))
    return out
