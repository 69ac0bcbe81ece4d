r"""The time loop: steps, adaptive time step, output schedule, restart, health.

:class:`Solver` follows PySPH's: ``Solver(dim, integrator, kernel, dt, tf,
adaptive_timestep, cfl, pfreq, output_at_times, ...)``, then
``setup(particles, equations, nnps)`` and ``solve()``.

Every output file holds every property of every array (so any output file
restarts the run), the solver state (t, dt, the step count ``count``, the
output count) and the run's parameters.

The time step follows PySPH's rules: after the initial accelerations the
first step is the adaptive one (when ``adaptive_timestep``), and for the
first ``n_damp`` steps the step is damped by

.. math::

    \frac{1}{2}\left(\sin\left(\pi\left(\frac{c + 1}{n_{damp}}
    - \frac{1}{2}\right)\right) + 1\right),

where :math:`c` is the number of steps taken (``solver.count``).

A run that blows up stops with a :class:`SimulationError` naming what went
wrong, where and when; the last good output stays.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import sys
import time
import zlib
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np

from ..base._scan import finite_range
from ..base.kernels import CubicSpline
from ..base.nnps import LinkedListNNPS
from ..base.particle_array import ParticleArray
from ..base.protocols import HaloRefresher, Kernel, NeighbourSearch
from ..base.read_only import run_callbacks, union_of_writes
from ..base.reduce_array import reducing_with
from ..parallel.communicator import Communicator, SerialCommunicator
from ..parallel.guard import settle_start_outcome
from ..parallel.load_balance import LoadBalancer
from . import io
from .memory import release_free_memory

if TYPE_CHECKING:
    from ..parallel.manager import ParallelManager
    from ..sph.acceleration_eval import AccelerationEval
    from ..sph.integrator import Integrator

logger = logging.getLogger("psph")

#: the properties the health check looks at (those a step writes, see
#: :meth:`Solver.check_health`), upstream first: within one step a bad value
#: flows from what the equations read (mass, smoothing length, density,
#: pressure) to the velocities integrated from them and then to the
#: positions, so when several went bad at once the first of them in this
#: order is the one named.
HEALTH_PROPS = ("m", "h", "rho", "p", "u", "v", "w", "x", "y", "z")

#: what a step may do with a particle that left the solver's ``bounds``
OUT_OF_BOUNDS = ("stop", "remove")

#: the removed particles named one by one per check (the rest are counted)
REMOVED_NAMED = 5


def _median(values: np.ndarray) -> float:
    """The median, as ``np.median`` gives it, without ``np.median``'s first call
    importing ``numpy.ma`` (some 12 ms of every start)."""
    n = len(values)
    half = n // 2
    # The last place is partitioned too: a NaN sorts last, and gives NaN.
    part = np.partition(values, ([half - 1, half] if n % 2 == 0 else [half]) + [n - 1])
    if np.isnan(part[-1]):
        return float("nan")
    if n % 2:
        return float(part[half])
    return float((part[half - 1] + part[half]) / 2.0)


#: the particle properties :func:`input_errors` checks: (name, what it is,
#: whether zero is allowed)
_CHECKED_INPUTS = (("m", "mass", True), ("h", "smoothing length", False))


def input_errors(particles: Sequence[ParticleArray]) -> list[tuple[str, str, str, float, int]]:
    """The wrong masses and smoothing lengths of ``particles`` (each
    array's real ones), one entry ``(array, property, first wrong
    particle, its value, how many are wrong)`` per array and property, in
    the arrays' order, mass before smoothing length: a negative or
    non-finite mass, a non-positive or non-finite smoothing length. Under
    MPI each rank finds its own share's; :func:`merge_input_errors` sums
    them."""
    found = []
    for pa in particles:
        n = pa.num_real_particles
        if n == 0:
            continue
        props = pa.properties
        name = Solver._particle_name(pa)
        for prop, _, zero_ok in _CHECKED_INPUTS:
            if prop not in props:
                continue
            values = props[prop][:n]
            bad = ~np.isfinite(values) | ((values < 0) if zero_ok else (values <= 0))
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                found.append((pa.name, prop, name(i), float(values[i]), int(bad.sum())))
    return found


def merge_input_errors(per_rank: Sequence[Sequence[tuple[str, str, str, float, int]]],
                       arrays: Sequence[str]) -> list[tuple[str, str, str, float, int]]:
    """The ranks' :func:`input_errors` (in rank order) as one run's: each
    array's and property's first wrong particle is the lowest rank's (the
    one of lowest gid), its count the sum of the ranks'; in the order of
    ``arrays`` (the names of the arrays, alike on every rank), mass before
    smoothing length, as :func:`input_errors` of the whole scene."""
    merged: dict[tuple[str, str], list[Any]] = {}
    for errors in per_rank:
        for array, prop, first, value, count in errors:
            if (array, prop) in merged:
                merged[(array, prop)][4] += count
            else:
                merged[(array, prop)] = [array, prop, first, value, count]
    props = [p for p, _, _ in _CHECKED_INPUTS]
    order = sorted(merged, key=lambda key: (list(arrays).index(key[0]), props.index(key[1])))
    return [tuple(merged[key]) for key in order]


def raise_input_error(errors: Sequence[tuple[str, str, str, float, int]]) -> None:
    """Raise the :class:`ValueError` of the first of :func:`input_errors`
    (nothing when there are none)."""
    if not errors:
        return
    array, prop, first, value, count = errors[0]
    what = dict((p, w) for p, w, _ in _CHECKED_INPUTS)[prop]
    rule = "a mass must be positive and finite" if prop == "m" else \
        "it must be positive and finite"
    raise ValueError(f"array {array!r}: particle {first} has {what} {prop} = {value!r}; "
                     f"{rule} ({count} particles are wrong)")


class SimulationError(RuntimeError):
    """A run stopped because its state became invalid (a blow-up)."""



#: Why PySPH's output settings change nothing in psph: the one text of each,
#: said by the Solver's setters and by the command-line options that ask for
#: the same (:data:`psph.solver.application.ACCEPTED_OPTIONS`).
OUTPUT_SETTINGS_WITHOUT_EFFECT = {
    "detailed_output": "psph's output files always hold every property (every file "
                       "restarts)",
    "output_dump_remote": "every psph output file is a restart file: it holds each real "
                          "particle once, written by the rank that owns it (other ranks' "
                          "copies and periodic ghosts are made again when the run continues)",
    "parallel_output_mode": "psph writes one file per output time whatever the rank count "
                            "(each rank writes its own rows into it)",
}


def _say_no_effect(call: str, setting: str) -> None:
    """Say that PySPH's ``call`` changes nothing, and why
    (:data:`OUTPUT_SETTINGS_WITHOUT_EFFECT`)."""
    logger.info("psph: %s changes nothing: %s", call, OUTPUT_SETTINGS_WITHOUT_EFFECT[setting])


def _writes_key(stale: dict[str, set[str]]) -> int:
    """A number that is the same on two ranks when their ``stale`` sets are
    (CRC-32 of their sorted listing)."""
    listing = ";".join(f"{k}:{','.join(sorted(v))}" for k, v in sorted(stale.items()))
    return zlib.crc32(listing.encode())


class SolverSettingsError(ValueError):
    """A time step, final time, CFL number or output frequency that cannot run."""


def _finite_positive(value: Any) -> bool:
    try:
        return math.isfinite(value) and value > 0
    except TypeError:
        return False


class Solver:
    """Advance particle arrays in time with an integrator.

    Parameters
    ----------
    dim
        Space dimension.
    integrator
        An :class:`~psph.sph.integrator.Integrator` with its steppers.
    kernel
        The kernel (default ``CubicSpline(dim)``).
    dt
        The time step (the first one when adaptive).
    tf
        Final time.
    adaptive_timestep
        Recompute the step after every step from the ``dt_cfl``, ``dt_force``
        and ``dt_visc`` properties the equations record.
    cfl
        Courant number for the adaptive step.
    pfreq
        Output every ``pfreq`` iterations (besides the first and last).
    output_at_times
        Times at which to write output (steps are shortened to hit them).
    max_steps
        Stop after this many steps (None: run to ``tf``).
    fixed_h
        Accepted for PySPH compatibility (psph's equations do not change h).
    density_band
        ``(low, high)``: a run stops when a particle's density leaves
        ``[low, high]`` times its array's initial median density (a blow-up
        in a weakly compressible flow); None disables the check.
    bounds
        Optional ``(xmin, xmax, ymin, ymax, zmin, zmax)``: a run stops when a
        real particle of an array in ``bounded_arrays`` leaves this box (but
        see ``out_of_bounds``).
    bounded_arrays
        Names of the arrays the ``bounds`` check applies to (default: all).
    out_of_bounds
        What a step does with a particle that left ``bounds``: ``"stop"``
        (the default) stops the run with a :class:`SimulationError`;
        ``"remove"`` takes the particle out of the run with a warning that
        names it, its position and velocity, and counts it
        (:attr:`removed`, in every output file's solver data and the
        ``.info`` file): for a scene whose fluid may leave it for good, such
        as spray thrown over the wall of an open tank, which then falls
        beside the tank until it leaves the domain. A particle whose
        position or velocity is not finite, or that is out of bounds in the
        initial state or a restart's, still stops the run.
    min_dt_fraction
        A run stops when the adaptive step falls below this fraction of the
        first step (a collapsing time step).
    n_damp
        Damp the first ``n_damp`` steps, as PySPH does (see the module
        docstring); 0 (the default) does not damp.
    """

    def __init__(self, dim: int = 2, integrator: Integrator | None = None,
                 kernel: Kernel | None = None,
                 dt: float = 1e-3, tf: float = 1.0, adaptive_timestep: bool = False,
                 cfl: float = 0.3, pfreq: int = 100, output_at_times: Sequence[float] = (),
                 max_steps: int | None = None, fixed_h: bool = True,
                 density_band: tuple[float, float] | None = (0.1, 10.0),
                 bounds: Sequence[float] | None = None,
                 bounded_arrays: Sequence[str] | None = None,
                 min_dt_fraction: float = 1e-6, n_damp: int = 0,
                 out_of_bounds: str = "stop", **kwargs: Any) -> None:
        self.dim = dim
        self.integrator = integrator
        self.kernel: Kernel = kernel if kernel is not None else CubicSpline(dim=dim)
        self.dt = float(dt)
        self.dt_user = float(dt)
        self.tf = float(tf)
        self.adaptive_timestep = adaptive_timestep
        self.cfl = cfl
        self.pfreq = int(pfreq)
        self.output_at_times = sorted(float(t) for t in output_at_times)
        self.max_steps = max_steps
        self.fixed_h = fixed_h
        self.density_band = density_band
        self.bounds = None if bounds is None else list(bounds)
        self.bounded_arrays = None if bounded_arrays is None else list(bounded_arrays)
        if out_of_bounds not in OUT_OF_BOUNDS:
            raise ValueError(f"Solver: out_of_bounds must be one of {OUT_OF_BOUNDS}, got "
                             f"{out_of_bounds!r}")
        self.out_of_bounds = out_of_bounds
        #: the particles this rank took out of the run, per array, because
        #: they left ``bounds`` (``out_of_bounds="remove"``; a restart gives
        #: the file's counts to rank 0); :meth:`removed_totals` sums the ranks
        self.removed: dict[str, int] = {}
        self.min_dt_fraction = min_dt_fraction
        for key in kwargs:
            if key not in ("output_only_real", "reorder_freq", "balance_interval",
                           "deterministic", "balance_cut_error"):
                raise TypeError(f"Solver: unknown argument {key!r}")
        #: every this many steps, MPI runs check the load by cost (see
        #: :class:`psph.parallel.load_balance.LoadBalancer`; 0: by count)
        self.balance_interval = int(kwargs.get("balance_interval", 50))
        #: balance by the cost model only, so that repeated runs on the same
        #: rank count are bitwise equal (see docs/parallel.md)
        self.deterministic = bool(kwargs.get("deterministic", False))
        #: MPI runs tell the cut's own error from a slowed core by a probe of
        #: each core's speed and correct it without the ski-rental wait (off
        #: by default: measured no gain on the 2-core VM; docs/parallel.md)
        self.balance_cut_error = bool(kwargs.get("balance_cut_error", False))
        # Output holds the real particles only (PySPH's default): every psph
        # output file restarts the run, and a restart file has no copies.
        if not kwargs.get("output_only_real", True):
            _say_no_effect("Solver(output_only_real=False)", "output_dump_remote")
        self.output_only_real = True
        #: every this many steps, reorder particles in space-filling order
        #: (serial runs; 0 never)
        self.reorder_freq = int(kwargs.get("reorder_freq", 0))
        #: every this many steps, give the allocator's free memory back to
        #: the system, which bounds the resident size of long runs (see
        #: :mod:`psph.solver.memory`; 0 never)
        self.memory_trim_interval = 500
        self.n_damp = int(n_damp)
        self.t = 0.0
        #: steps taken (PySPH's ``solver.count``; ``iteration`` is the same)
        self.iteration = 0
        #: output files written
        self.output_count = 0
        #: the factor of the current step's damping (see ``n_damp``)
        self._damping_factor = 1.0
        #: the step before damping (the adaptive step or the user's)
        self._dt_undamped = float(dt)
        self.output_directory = "output"
        self.fname = "psph"
        self.disable_output = False
        #: gzip the output files' datasets (``set_compress_output``, ``-z``)
        self.compress_output = False
        self.show_progress = True
        self.parameters: dict[str, Any] = {}
        self.particles: list[ParticleArray] = []
        self.nnps: NeighbourSearch | None = None
        self.parallel_manager: ParallelManager | None = None
        #: the communicator (serial runs hold a one-rank one)
        self.comm: Communicator = SerialCommunicator()
        #: the load balancer the solver hands each step's pass times (a
        #: parallel manager's, or one that never acts on one rank)
        self.load_balancer: LoadBalancer = LoadBalancer(self.comm, interval=0)
        self.restarted = False
        self.last_output: str | None = None
        self.pre_step_callbacks: list[Callable[[Any], None]] = []
        self.post_step_callbacks: list[Callable[[Any], None]] = []
        #: callables returning extra entries for the solver data of output
        #: files (e.g. the number of probe samples taken)
        self.state_hooks: list[Callable[[], dict[str, Any]]] = []
        #: callables called on every rank with each output file's name once
        #: the file is complete (the application's info file follows them)
        self.output_hooks: list[Callable[[str], None]] = []
        self.timing: dict[str, float] = {"setup": 0.0, "compile": 0.0, "steps": 0.0,
                                         "output": 0.0, "nsteps": 0}
        self._rho_ref: dict[str, float] = {}
        self._health_props: dict[str, list[str]] = {}
        self._first_dt = float(dt)
        self._xdmf_cache: dict = {}
        #: the largest piece of particle data a rank moves to a file at once
        self.io_buffer_bytes = io.DEFAULT_BUFFER_BYTES

    # -- configuration (PySPH names) -----------------------------------------------
    def set_output_directory(self, path: str) -> None:
        self.output_directory = path

    def set_output_fname(self, fname: str) -> None:
        self.fname = fname

    def set_print_freq(self, n: int) -> None:
        self.pfreq = int(n)

    def set_final_time(self, tf: float) -> None:
        self.tf = float(tf)

    def set_time_step(self, dt: float) -> None:
        self.dt = self.dt_user = self._first_dt = self._dt_undamped = float(dt)

    def set_max_steps(self, n: int | None) -> None:
        self.max_steps = n

    def set_disable_output(self, value: bool) -> None:
        self.disable_output = bool(value)

    def set_output_at_times(self, times: Sequence[float]) -> None:
        self.output_at_times = sorted(float(t) for t in times)

    def set_adaptive_timestep(self, value: bool) -> None:
        self.adaptive_timestep = bool(value)

    def set_cfl(self, cfl: float) -> None:
        self.cfl = float(cfl)

    def set_io_buffer(self, nbytes: int) -> None:
        """Bound the pieces in which output moves to the file (bytes)."""
        from .io.slabs import check_buffer_bytes
        self.io_buffer_bytes = check_buffer_bytes(nbytes, "Solver.set_io_buffer")

    def set_parallel_manager(self, pm: Any) -> None:
        """Run over MPI ranks through a :class:`psph.parallel.manager.ParallelManager`."""
        self.parallel_manager = pm
        self.comm = pm.comm

    def add_post_step_callback(self, cb: Callable[[Any], None]) -> None:
        """``cb(solver)`` runs after every step."""
        self.post_step_callbacks.append(cb)

    def add_pre_step_callback(self, cb: Callable[[Any], None]) -> None:
        self.pre_step_callbacks.append(cb)

    def add_post_stage_callback(self, cb: Callable[[float, float, int], None]) -> None:
        """``cb(current_time, dt, stage)`` runs after every stage of the
        integrator (PySPH's call; the integrator holds the callbacks)."""
        self._integ.set_post_stage_callback(cb)

    def set_reorder_freq(self, freq: int) -> None:
        """Every ``freq`` steps, reorder the particles in space (0 never)."""
        self.reorder_freq = int(freq)

    def set_output_only_real(self, output_only_real: bool) -> None:
        """PySPH's switch for writing copies and ghosts: psph's output is
        always the real particles (every file restarts the run)."""
        if not output_only_real:
            _say_no_effect("Solver.set_output_only_real(False)", "output_dump_remote")

    def set_compress_output(self, compress: bool) -> None:
        """Gzip the datasets of the output files (PySPH's; also ``-z``)."""
        self.compress_output = bool(compress)

    def set_parallel_output_mode(self, mode: str = "collected") -> None:
        """PySPH's ``'collected'`` (one file per output) is psph's only mode;
        ``'distributed'`` (a file per rank) is not in psph."""
        if mode not in ("collected", "distributed"):
            raise ValueError(f"Solver.set_parallel_output_mode: mode is 'collected' or "
                             f"'distributed', got {mode!r}")
        if mode == "distributed":
            _say_no_effect("Solver.set_parallel_output_mode('distributed')",
                           "parallel_output_mode")

    def set_output_printing_level(self, detailed_output: bool) -> None:
        """PySPH's detailed output (every property): psph's files hold every
        property a restart needs and those the arrays' output lists name."""
        if detailed_output:
            _say_no_effect("Solver.set_output_printing_level(True)", "detailed_output")

    def set_arrays_to_print(self, array_names: Sequence[str] | None = None) -> None:
        """PySPH's choice of the arrays written: psph's output files are
        restart files and hold every array. Names are checked (an unknown one
        is an error, as in PySPH); a choice of some arrays is reported and
        changes nothing."""
        if not array_names:
            return
        names = [pa.name for pa in self.particles]
        if names:
            unknown = [n for n in array_names if n not in names]
            if unknown:
                raise ValueError(f"Solver.set_arrays_to_print: no particle array named "
                                 f"{', '.join(map(repr, unknown))} (the arrays are "
                                 f"{', '.join(map(repr, names))})")
        logger.info("psph: Solver.set_arrays_to_print(%s): psph's output files are restart "
                    "files and hold every array", list(array_names))

    def set_command_handler(self, callable: Callable[[Any], None],
                            command_interval: int = 1) -> None:
        """``callable(solver)`` after every ``command_interval`` steps (PySPH's)."""
        interval = int(command_interval)
        if interval < 1:
            raise ValueError(f"Solver.set_command_handler: command_interval must be at "
                             f"least 1, got {command_interval!r}")

        def handler(solver: Any) -> None:
            if solver.iteration % interval == 0:
                callable(solver)

        self.post_step_callbacks.append(handler)

    def update_particle_time(self) -> None:
        """Set every array's time to the solver's (``pa.get_time()``)."""
        for pa in self.particles:
            pa.set_time(self.t)

    def append_particle_arrrays(self, arrays: Sequence[ParticleArray]) -> None:
        """Not in psph (PySPH's, spelt so): adding particles to a set-up run."""
        raise NotImplementedError(
            "Solver.append_particle_arrrays is not in psph: the compiled equations and the "
            "MPI decomposition are set up for the arrays the run started with; add the "
            "particles to the arrays before the run (pa.append_parray or "
            "pa.add_particles in create_particles)")

    def load_output(self, count: Any) -> None:
        """Not in psph: PySPH's reload of an output file into the arrays."""
        raise NotImplementedError(
            "Solver.load_output is not in psph: restart a run from an output file with "
            "the option --restart FILE, or read a file with psph.solver.utils.load(FILE)")

    def barrier(self) -> None:
        """Wait for every MPI rank (nothing in a serial run)."""
        self.comm.barrier()

    def set_deterministic(self, value: bool) -> None:
        """Balance MPI runs by the cost model only (bitwise repeatable)."""
        self.deterministic = bool(value)

    @property
    def rank(self) -> int:
        return self.comm.rank

    @property
    def _integ(self) -> Integrator:
        if self.integrator is None:
            raise ValueError("Solver: no integrator given")
        return self.integrator

    @property
    def _ae(self) -> AccelerationEval:
        ae = self._integ.acceleration_eval
        if ae is None:
            raise RuntimeError("Solver: call setup() first")
        return ae

    # -- set-up ---------------------------------------------------------------------
    @staticmethod
    def _refuse_neighbour_writes(ae: AccelerationEval, pm: Any, domain: Any,
                                 openmp: bool) -> None:
        """A loop that adds to its neighbours (``s_<prop>``, warned of at code
        generation) is right in one thread without copies only: on several
        ranks a neighbour may be another rank's particle, in a periodic
        domain a ghost (the write goes to the copy and is lost), and OpenMP
        threads race on it. There it is an error."""
        if not ae.plan.neighbour_writes:
            return
        where = []
        if pm is not None and pm.comm.size > 1:
            where.append(f"on {pm.comm.size} MPI ranks")
        if pm is None and getattr(domain, "is_periodic", False):
            where.append("in a periodic domain")
        if openmp:
            where.append("with OpenMP threads")
        if where:
            from ..codegen.translator import CodeGenerationError
            raise CodeGenerationError(
                f"{' and '.join(where)}: {ae.plan.neighbour_writes[0]} (the run would "
                "differ from a serial one in one thread; such a run is allowed, with the "
                "warning)")

    def setup(self, particles: Sequence[ParticleArray], equations: Sequence[Any],
              nnps: NeighbourSearch | None = None, kernel: Kernel | None = None,
              fixed_h: bool = True,
              domain: Any = None, openmp: bool = False, add_properties: bool = False,
              symmetric: bool = True, overlap_halo: bool = False) -> None:
        """Compile the equations and stages and prepare the neighbour search.

        ``domain`` is a periodic :class:`psph.base.nnps.DomainManager` (serial
        runs; under MPI the parallel manager handles periodicity).
        ``symmetric``: evaluate pairs of one array once where the equations
        have ``loop_pair`` (see :class:`psph.sph.acceleration_eval.AccelerationEval`).
        ``overlap_halo``: complete the halo refreshes the plan can overlap
        where it says (``AccelerationEval``'s ``overlap_refreshes``; the
        application's ``--overlap-halo``).
        """
        start = time.perf_counter()
        if kernel is not None:
            self.kernel = kernel
        if self.integrator is None:
            raise ValueError("Solver: no integrator given")
        self._check_kernel()
        self.particles = list(particles)
        self.check_inputs()
        pm = self.parallel_manager
        if nnps is None:
            nnps = LinkedListNNPS(self.dim, self.particles,
                                  radius_scale=self.kernel.radius_scale,
                                  domain=None if pm is not None else domain)
        self.nnps = nnps
        halo: HaloRefresher | None = None
        updater: Callable[[], None] | None = None
        if pm is not None:
            halo, updater = pm, pm.update
        elif getattr(nnps, "domain", None) is not None:
            halo, updater = nnps.domain, nnps.update_domain
        # Under MPI every rank plans and translates the equations alike, so
        # an error there (a missing property, an equation psph cannot
        # translate) is every rank's: the ranks agree on it before the
        # compile (the compile hook's first collective), and on what fails
        # after it up to the next collective, and it is said once
        # (psph.parallel.guard.settle_start_outcome).
        def compile_hook(compile_fn: Callable[[], Any]) -> Any:
            if self.comm.is_parallel:
                settle_start_outcome(self.comm, None)  # (the planning's, on every rank)
            try:
                return self._compile_hook(compile_fn)
            except Exception as exc:
                # (one rank's, while the others wait in the compile's
                # barrier: it ends the job through the abort hook, as before)
                exc.psph_in_compile = True  # type: ignore[attr-defined]
                raise

        try:
            ae = self._integ.setup(self.particles, equations, self.kernel, self.dim, nnps,
                                   halo=halo, domain_updater=updater, openmp=openmp,
                                   add_properties=add_properties,
                                   compile_hook=compile_hook, symmetric=symmetric,
                                   overlap_refreshes=overlap_halo)
            domain = getattr(nnps, "domain", None)
            self._refuse_neighbour_writes(ae, pm, domain, openmp)
        except Exception as exc:
            if not self.comm.is_parallel or getattr(exc, "psph_in_compile", False):
                raise
            # (one allgather, which meets the others' where they are: in the
            # compile hook's, or in the one below; it raises CollectiveExit)
            settle_start_outcome(self.comm, exc)
            raise
        if self.comm.is_parallel:
            settle_start_outcome(self.comm, None)
        if pm is None and hasattr(domain, "set_ghost_props"):
            # Kept periodic ghosts are refreshed with what the passes read.
            domain.set_ghost_props(ae.plan.copy_properties)
        if pm is not None:
            # Halo copies carry only what the compiled passes read from them.
            pm.set_halo_props(ae.plan.copy_properties)
            pm.balancer.configure(interval=self.balance_interval,
                                  deterministic=self.deterministic,
                                  core_probe=self.balance_cut_error)
            pm.use_cost_model(self._particle_costs)
            pm.balancer.steps_left = self.steps_left
            self.load_balancer = pm.balancer
        for name, props in ae.unused_properties().items():
            if self.rank == 0:
                logger.info("psph: array %r carries properties that no equation, stepper "
                            "or output uses: %s", name, ", ".join(props))
        # The health check looks at what a step can change: the properties
        # that compiled passes and stages write, and the coordinates always
        # (callbacks move walls).
        written = ae.plan.written
        self._health_props = {pa.name: [p for p in HEALTH_PROPS if p in pa.properties
                                        and (p in written.get(pa.name, ())
                                             or p in ("x", "y", "z")[:self.dim])]
                              for pa in self.particles}
        info = ae.build_info
        assert info is not None  # (built by the integrator's setup)
        self.timing["compile"] = info.seconds
        self.timing["compiled"] = float(info.compiled)
        self._integ.update_domain()
        self._integ.flush_domain()
        for pa in self.particles:
            if "rho" in pa.properties and pa.num_real_particles:
                self._rho_ref[pa.name] = _median(pa.properties["rho"][:pa.num_real_particles])
        if self.comm.size > 1:
            for pa in self.particles:
                ref = self._rho_ref.get(pa.name, -1.0)
                self._rho_ref[pa.name] = float(self.comm.allreduce(ref, "max"))
        self.timing["setup"] = time.perf_counter() - start

    # -- checks of what the run is given ----------------------------------------------------
    def check_settings(self) -> None:
        """Raise :class:`SolverSettingsError` for settings that cannot run: a
        time step, final time or CFL number that is not positive and finite
        (they would loop forever or never end), a negative output frequency
        or step limit, a current (restart) time that is not finite, or a final
        time before it."""
        def bad(what: str) -> None:
            raise SolverSettingsError(f"Solver: {what}")
        if not _finite_positive(self.dt_user):
            bad(f"the time step dt = {self.dt_user!r} must be a positive finite number")
        if not _finite_positive(self.dt):
            bad(f"the current time step dt = {self.dt!r} must be a positive finite number")
        if not (isinstance(self.tf, (int, float)) and math.isfinite(self.tf)):
            bad(f"the final time tf = {self.tf!r} must be a finite number")
        if self.adaptive_timestep and not _finite_positive(self.cfl):
            bad(f"the CFL number cfl = {self.cfl!r} must be a positive finite number")
        if self.pfreq < 0:
            bad(f"the output frequency pfreq = {self.pfreq} must be >= 0 (0: write only "
                "the first and last output)")
        if self.max_steps is not None and self.max_steps < 0:
            bad(f"max_steps = {self.max_steps} must be >= 0")
        bad_times = [t for t in self.output_at_times if not math.isfinite(t)]
        if bad_times:
            bad(f"output_at_times holds {bad_times[0]!r}; every time must be finite")
        where = " (the restart time)" if self.restarted else ""
        if not (isinstance(self.t, (int, float)) and math.isfinite(self.t)):
            # (a NaN time passes every comparison below and the run stepped on at t = nan)
            bad(f"the current time t = {self.t!r}{where} must be a finite number")
        if self.tf < self.t - 1e-12 * max(1.0, abs(self.t)):
            bad(f"the final time tf = {self.tf:.6g} is before the current time t = "
                f"{self.t:.6g}{where}: there is nothing to run; give a later final time")
        if self.restarted and self.max_steps is not None and \
                0 <= self.max_steps < self.iteration:
            # (it ran no step and said only "0 steps")
            bad(f"max_steps = {self.max_steps} is below the iteration {self.iteration} of "
                "the restart file: there is nothing to run; max_steps (--max-steps) "
                "counts the iterations from the run's start, not from the restart: give "
                f"more than {self.iteration}")

    def _check_kernel(self) -> None:
        """The kernel must be an instance (not its class) made for the
        solver's dimension: a 3D kernel's normalisation in a 2D run gives
        wrong densities and forces without any other sign."""
        kernel: Any = self.kernel
        if isinstance(kernel, type):
            raise TypeError(f"Solver: kernel={kernel.__name__} is a class; pass an instance, "
                            f"for example {kernel.__name__}(dim={self.dim})")
        if not hasattr(kernel, "radius_scale"):
            raise TypeError(f"Solver: kernel {kernel!r} is not an SPH kernel (it has no "
                            "radius_scale); use one of psph.base.kernels")
        kdim = getattr(kernel, "dim", None)
        if kdim is not None and kdim != self.dim:
            raise ValueError(f"Solver(dim={self.dim}): the kernel {kernel!r} is made for "
                             f"{kdim} dimensions; make it with dim={self.dim}")

    def check_inputs(self, particles: Sequence[ParticleArray] | None = None,
                     warn: bool = True) -> None:
        """Check the particles before the run: a negative or non-finite mass
        or a non-positive or non-finite smoothing length is an error (naming
        the array, the particle's gid and the value); a zero mass, and z
        coordinates that are not zero in a 1D or 2D run (where z is ignored),
        are warnings (``warn``). ``particles``: these instead of the
        solver's (the application checks each rank's before they move)."""
        particles = self.particles if particles is None else particles
        raise_input_error(input_errors(particles))
        if not warn:
            return
        for pa in particles:
            n = pa.num_real_particles
            if n == 0:
                continue
            props = pa.properties
            name = self._particle_name(pa)
            if "m" in props:
                zero = props["m"][:n] == 0
                if zero.any():
                    i = int(np.flatnonzero(zero)[0])
                    logger.warning("psph: array %r: %d particles have zero mass (first "
                                   "%s); they carry no density or momentum",
                                   pa.name, int(zero.sum()), name(i))
            if self.dim < 3 and "z" in props:
                z = props["z"][:n]
                off = z != 0
                if off.any():
                    i = int(np.flatnonzero(off)[0])
                    logger.warning("psph: array %r: %d particles have z != 0 in a %dD run "
                                   "(first %s, z = %g); a %dD run ignores z",
                                   pa.name, int(off.sum()), self.dim, name(i),
                                   float(z[i]), self.dim)

    @staticmethod
    def _particle_name(pa: ParticleArray) -> Callable[[int], str]:
        gid = pa.properties.get("gid")
        return lambda i: f"gid {int(gid[i])}" if gid is not None else f"index {i}"

    def _compile_hook(self, compile_fn: Callable[[], Any]) -> Any:
        """Rank 0 compiles first; the others then load the cached module."""
        comm = self.comm
        if comm.size == 1:
            return compile_fn()
        # A compile may take minutes: the collective watchdog's timeout does
        # not apply to this wait.
        wd = getattr(comm, "watchdog", None)
        with wd.no_timeout() if wd is not None else contextlib.nullcontext():
            if comm.rank == 0:
                result = compile_fn()
                comm.barrier()
            else:
                comm.barrier()
                result = compile_fn()
        return result

    # -- restart -------------------------------------------------------------------------
    def load_restart_state(self, solver_data: dict[str, Any]) -> None:
        """Continue from the state saved in an output file."""
        self.t = float(solver_data["t"])
        self.dt = float(solver_data["dt"])
        self.iteration = int(solver_data["iteration"])
        self.output_count = int(solver_data.get("output_count", 0))
        self._dt_undamped = float(solver_data.get("dt_undamped", self.dt))
        if "dt_first" in solver_data:
            self._first_dt = float(solver_data["dt_first"])
        for key, value in solver_data.items():
            if key.startswith("rho_ref_"):
                self._rho_ref[key[len("rho_ref_"):]] = float(value)
            elif key.startswith("removed_") and self.comm.rank == 0:
                # (on rank 0 only: the ranks' counts are summed)
                self.removed[key[len("removed_"):]] = int(value)
        self.restarted = True

    # -- output ----------------------------------------------------------------------------
    def removed_totals(self) -> dict[str, int]:
        """The particles taken out of the run because they left ``bounds``,
        per array, summed over the ranks (collective under MPI; arrays with
        none are left out)."""
        if self.out_of_bounds != "remove":
            return {}
        names = sorted(pa.name for pa in self.particles)  # the same on every rank
        mine = np.array([self.removed.get(name, 0) for name in names], dtype=np.int64)
        total = mine if self.comm.size == 1 else np.asarray(self.comm.allreduce(mine, "sum"))
        return {name: int(k) for name, k in zip(names, total) if k}

    def solver_data(self) -> dict[str, Any]:
        """The solver state of an output file (collective under MPI)."""
        data = {"t": self.t, "dt": self.dt, "iteration": self.iteration,
                "count": self.iteration, "output_count": self.output_count,
                "dt_undamped": self._dt_undamped, "dt_first": self._first_dt, "tf": self.tf}
        for name, ref in self._rho_ref.items():
            data[f"rho_ref_{name}"] = ref
        for name, count in self.removed_totals().items():
            data[f"removed_{name}"] = count
        for hook in self.state_hooks:
            data.update(hook())
        return data

    def dump_output(self) -> str | None:
        """Write the current state (all ranks call this and write their own
        particles into the one file, in turn; see :func:`psph.solver.io.dump`)."""
        if self.disable_output:
            return None
        start = time.perf_counter()
        # Positions wrapped into a periodic box, particles on their owner rank.
        self._integ.flush_domain()
        domain = getattr(self.nnps, "domain", None) if self.parallel_manager is None else None
        if domain is not None and getattr(domain, "skin", 0.0) > 0:
            # Kept periodic ghosts (and unwrapped positions) are made anew from
            # this state, as a restart from this file makes them: restarts
            # stay bitwise.
            domain.update(rebuild=True)
        fname = io.output_filename(self.output_directory, self.fname, self.iteration)
        comm, pm = self.comm, self.parallel_manager
        # Every rank lists the arrays in the manager's agreed order.
        arrays = list(pm.arrays.values()) if pm is not None and comm.size > 1 \
            else self.particles
        written = None
        # Where a write error came from: io.dump's errors are raised on
        # every rank alike (it agrees on them), and so are the XDMF update's
        # (rank 0's, broadcast below); the directory is rank 0's alone.
        every_rank = False
        try:
            if comm.rank == 0:
                os.makedirs(self.output_directory, exist_ok=True)
            every_rank = True
            # Collective: a failure on any rank raises on every rank.
            written = io.dump(fname, arrays, self.solver_data(), for_restart=True,
                              parameters=self.parameters, compress=self.compress_output,
                              mpi_comm=comm if comm.size > 1 else None,
                              buffer_bytes=self.io_buffer_bytes)
            # Complete and renamed on every rank's return: a Ctrl-C or SIGTERM
            # from here on (the XDMF update reads the file back) names it as
            # the last complete output, not the one before.
            self.last_output = written
            xdmf_failure = None
            if comm.rank == 0:
                try:
                    io.update_xdmf(self.output_directory, self.fname, cache=self._xdmf_cache,
                                   buffer_bytes=self.io_buffer_bytes)
                except (io.OutputWriteError, OSError) as exc:
                    xdmf_failure = f"{exc}" if isinstance(exc, io.OutputWriteError) else \
                        (f"could not update the XDMF series "
                         f"{os.path.join(self.output_directory, self.fname + '.xdmf')!r}: "
                         f"{type(exc).__name__}: {exc}")
            if comm.size > 1:
                # (in place of a barrier: no rank goes on before the XDMF
                # file is complete, and every rank learns of its failure)
                xdmf_failure = comm.bcast(xdmf_failure, 0)
            if xdmf_failure is not None:
                raise io.OutputWriteError(xdmf_failure)
        except (io.OutputWriteError, OSError) as exc:
            # A full disk, say: stop here, nothing half-written is left.
            last = written or self.last_output
            error = io.OutputWriteError(
                f"{exc}\npsph: the run stopped at iteration {self.iteration}, t = "
                f"{self.t:.6g}, because its output could not be written; "
                + (f"the last good output is {last}" if last else
                   "no output was written") + (" (the XDMF series was not updated)"
                                               if written else ""))
            # (said once for all ranks, by rank 0, when every rank has it:
            # psph.solver.application's report of a failed output)
            error.psph_every_rank = every_rank or comm.size == 1  # type: ignore[attr-defined]
            error.psph_output_file = fname  # type: ignore[attr-defined]
            error.psph_last_output = last  # type: ignore[attr-defined]
            raise error from exc
        self.output_count += 1
        self.last_output = fname
        for hook in self.output_hooks:
            hook(fname)
        self.timing["output"] += time.perf_counter() - start
        return fname

    # -- the loop ---------------------------------------------------------------------------
    def _next_output_time(self) -> float | None:
        for t_out in self.output_at_times:
            if t_out > self.t + 1e-12 * max(1.0, abs(self.t)):
                return t_out
        return None

    @property
    def count(self) -> int:
        """The number of steps taken (PySPH's name; the same as ``iteration``)."""
        return self.iteration

    @count.setter
    def count(self, value: int) -> None:
        self.iteration = int(value)

    def set_n_damp(self, n_damp: int) -> None:
        """Damp the first ``n_damp`` steps (see the module docstring)."""
        self.n_damp = int(n_damp)

    def _damp(self, dt: float) -> float:
        """``dt`` damped for the next step, as PySPH's ``_damp_timestep``."""
        if 0 < self.n_damp and self.iteration < self.n_damp:
            frac = (self.iteration + 1) / float(self.n_damp)
            self._damping_factor = 0.5 * (math.sin(math.pi * (frac - 0.5)) + 1.0)
        else:
            self._damping_factor = 1.0
        return dt * self._damping_factor

    def _step_size(self) -> float:
        if self.adaptive_timestep:
            # From the accelerations of the current state: the initial ones
            # before the first step, as PySPH does.
            undamped = self._dt_undamped
            new = self._integ.compute_time_step(undamped, self.cfl)
            if new is not None:
                undamped = new
                if not _finite_positive(undamped):
                    raise SimulationError(
                        f"the adaptive time step computed after iteration {self.iteration}"
                        f", t = {self.t:.6g}, is {undamped!r} (cfl = {self.cfl}, from the "
                        "dt_cfl/dt_force/dt_visc the equations recorded and the smallest "
                        f"h){self._last_good()}")
                if undamped < self.min_dt_fraction * self._first_dt:
                    raise SimulationError(
                        f"the time step collapsed to {undamped:.3e} (from "
                        f"{self._first_dt:.3e}) at iteration {self.iteration}, "
                        f"t = {self.t:.6g}")
        else:
            undamped = self.dt_user
        self._dt_undamped = undamped
        dt = self._damp(undamped)
        if not _finite_positive(dt):
            raise SimulationError(f"the time step for iteration {self.iteration + 1}, t = "
                                  f"{self.t:.6g}, is {dt!r}{self._last_good()}")
        t_out = self._next_output_time()
        if t_out is not None and self.t + dt > t_out:
            dt = t_out - self.t
        if self.t + dt > self.tf:
            dt = self.tf - self.t
        return dt

    def steps_left(self) -> int | None:
        """The steps left in the run: to ``max_steps``, or to ``tf`` at the
        last step's size (before a cut to an output time) when fewer; an
        estimate when the step adapts, the same on every rank (the step size
        is reduced over them). None when neither bounds the run."""
        left = None if self.max_steps is None else max(self.max_steps - self.iteration, 0)
        dt = self._dt_undamped if self._dt_undamped > 0 else self.dt
        if math.isfinite(self.tf) and dt > 0:
            by_time = max(math.ceil((self.tf - self.t) / dt - 1e-9), 0)
            left = by_time if left is None else min(left, by_time)
        return left

    def _warn_restart_at_its_end(self) -> None:
        """A restart whose state is exactly at the run's end (its iteration
        is ``max_steps``, or its time ``tf``) runs no step; it said only "0
        steps" (``max_steps`` counts the iterations from the run's start, not
        from the restart, as PySPH's)."""
        if self.max_steps is not None and self.iteration >= self.max_steps:
            why = (f"max_steps = {self.max_steps} (--max-steps counts the iterations from the "
                   "run's start, not from the restart)")
        else:
            why = f"tf = {self.tf:g}"
        logger.warning("psph: the restart file's state (iteration %d, t = %.6g) is already at "
                       "the end of the run, %s: no step is run; raise it to go on",
                       self.iteration, self.t, why)

    def _done(self) -> bool:
        if self.max_steps is not None and self.iteration >= self.max_steps:
            return True
        return self.t >= self.tf - 1e-12 * max(1.0, self.tf)

    def _output_due(self, previous_t: float) -> bool:
        if self.pfreq > 0 and self.iteration % self.pfreq == 0:
            return True
        return any(previous_t < t_out <= self.t + 1e-12 * max(1.0, abs(self.t))
                   for t_out in self.output_at_times)

    def solve(self, show_progress: bool | None = None) -> None:
        """Run from the current time to ``tf`` (or ``max_steps``)."""
        if self.integrator is None or self.integrator.acceleration_eval is None:
            raise RuntimeError("Solver.solve: call setup() first")
        # Reductions (parallel_reduce_array in equations and the integrator)
        # span this run's ranks, whatever another run in the process installed.
        comm = self.comm
        reducer = None if comm.size == 1 else (lambda value, op: comm.allreduce(value, op))
        with reducing_with(reducer):
            self._solve(show_progress)

    def _solve(self, show_progress: bool | None) -> None:
        assert self.integrator is not None  # (checked by solve)
        if show_progress is not None:
            self.show_progress = show_progress
        self.check_settings()
        self._narrow_domain_updates()
        progress = _Progress(self) if self.show_progress and self.rank == 0 else None
        if not self.restarted:
            self.check_health(all_props=True, when="in the initial state")
            # The accelerations of the initial state, always, as PySPH: the
            # predictor-corrector's first step and the adaptive first step
            # use them, and equations that keep state between evaluations
            # (IISPH's pressure, the warm start of its solve) start from them.
            self.integrator.initial_acceleration(self.t, self.dt)
            self.check_health()
            self.dump_output()
        else:
            # What was read from the file, before a step spreads a bad value.
            self.check_health(all_props=True, when="in the state loaded for the restart")
            if self._done() and self.rank == 0:
                self._warn_restart_at_its_end()
        self.update_particle_time()
        just_wrote = True
        start = time.perf_counter()
        nsteps = 0
        ae = self._ae
        # the initial evaluation's passes (and any run between solves) are
        # no step's: the balancer's first step would have counted them
        ae.take_pass_seconds()
        comm = self.comm
        # The balancer weighs the step's phases (its work between two
        # collectives) apart when it measures: each rank waits at each
        # collective for the slowest of that phase.
        phased = self._balances_phases()
        lb = self.load_balancer
        if phased:
            comm.start_phases()
        ae.take_pass_phases()
        while not self._done():
            if self.pre_step_callbacks:
                run_callbacks(self.pre_step_callbacks, self.particles, self)
            # The step's own work, waits in collectives left out, is the
            # load the balancer measures.
            noting = False
            if phased:
                comm.start_phases()
                # (the passes' phases only while the balancer lacks them)
                noting = lb.wants_pass_phases
                ae.phase_counter = comm.phase if noting else None
            step_start, comm_start = time.perf_counter(), comm.comm_time
            dt = self._step_size()
            previous_t = self.t
            self.integrator.step(self.t, dt)
            self.dt = dt
            self.t = previous_t + dt
            self.iteration += 1
            nsteps += 1
            self.update_particle_time()
            self.check_health(remove_leaving=True)
            end = time.perf_counter()
            busy = end - step_start - (comm.comm_time - comm_start)
            if phased:
                lb.after_step(ae.take_pass_seconds(), busy, comm.take_phases(step_start, end),
                              ae.take_pass_phases() if noting else None)
            else:
                lb.after_step(ae.take_pass_seconds(), busy)
            if self.memory_trim_interval > 0 and \
                    self.iteration % self.memory_trim_interval == 0:
                release_free_memory()
            if self.reorder_freq > 0 and self.iteration % self.reorder_freq == 0:
                self.reorder_particles()
            if self.post_step_callbacks:
                run_callbacks(self.post_step_callbacks, self.particles, self)
                self.check_health(when="after the post-step callbacks", remove_leaving=True)
            just_wrote = False
            if self._output_due(previous_t):
                self.dump_output()
                just_wrote = True
            if progress is not None:
                progress.update()
        if phased:
            comm.phase_marks = None
            ae.phase_counter = None
        if not just_wrote:
            self.dump_output()
        self._integ.flush_domain()
        self.timing["steps"] += time.perf_counter() - start
        self.timing["nsteps"] += nsteps
        if progress is not None:
            progress.close()

    def _step_writes(self) -> tuple[dict[str, set[str]], dict[str, set[str]]] | None:
        """What every step can leave stale on the MPI copies and what it can
        write, per array, when every step writes only what the compiled plan
        (:attr:`~psph.codegen.plan.ModulePlan.stale_at_update`,
        :attr:`~psph.codegen.plan.ModulePlan.written`) and the callbacks'
        declarations (:func:`psph.base.read_only.reads_only`,
        :func:`~psph.base.read_only.writes_only`: enforced) say; None when
        something may write anything: Python among the groups, a user's
        integrator class (its ``one_timestep``) or a callback that declares
        nothing, or a stepper's Python stage (``py_stage1``)."""
        plan = self._ae.plan
        if plan.stale_at_update is None:
            return None
        if not type(self._integ).__module__.startswith("psph."):
            return None
        if getattr(self._integ, "python_stages", dict)():
            return None  # (a stepper's py_<stage> may write anything)
        callbacks = list(self.pre_step_callbacks) + list(self.post_step_callbacks) + \
            list(getattr(self._integ, "post_stage_callbacks", []))
        declared = union_of_writes(callbacks)
        if declared is None:
            return None
        stale = {k: set(v) for k, v in plan.stale_at_update.items()}
        written = {k: set(v) for k, v in plan.written.items()}
        for name, props in declared.items():
            stale.setdefault(name, set()).update(props)
            written.setdefault(name, set()).update(props)
        return stale, written

    def _narrow_domain_updates(self) -> None:
        """Let the MPI halos' domain update refresh only what a step can leave
        stale on the copies, and test only the arrays a step can move
        (:meth:`psph.parallel.manager.ParallelManager.set_step_writes`), when
        every step writes only what the plan and the callbacks' declarations
        say (:meth:`_step_writes`); else everything, as before. The ranks
        agree (one allreduce per run): a callback added on some ranks only,
        or declared differently, must not give them different refreshes."""
        pm = self.parallel_manager
        if pm is None:
            return
        writes = self._step_writes()
        # [narrow, key, -key] reduced by min: all narrow, and the same key
        # (min key == max key) on every rank
        key = _writes_key(writes[0]) if writes is not None else 0
        agreed = np.asarray(self.comm.allreduce(
            np.array([int(writes is not None), key, -key], dtype=np.int64), "min"))
        if writes is not None and agreed[0] == 1 and agreed[1] == -agreed[2]:
            pm.set_step_writes(*writes)
        else:
            pm.set_step_writes(None, None)

    def reorder_particles(self) -> None:
        """Put each array's particles in the neighbour grid's space-filling
        order (locals first), so neighbour loops walk nearby memory.

        Serial runs only: under MPI the halo pattern refers to particle
        indices, and particles are reordered by migration anyway.
        """
        if self.parallel_manager is not None or self.nnps is None:
            return
        self._integ.flush_domain()
        self.nnps.update()
        for i in range(len(self.particles)):
            self.nnps.spatially_order_particles(i)

    def _balances_phases(self) -> bool:
        """Whether the steps hand the balancer their phases (see
        :meth:`psph.parallel.load_balance.LoadBalancer.after_step`): under
        MPI when it balances by measured cost."""
        lb = self.load_balancer
        return self.parallel_manager is not None and \
            self.comm.size > 1 and lb.by_cost and not lb.deterministic and \
            hasattr(self.comm, "start_phases")

    def _particle_costs(self, phases: Mapping[int, Sequence[int]] | None = None,
                        nphases: int = 1) -> dict[str, np.ndarray]:
        """The cost model's per-particle costs of the particles as they are,
        for the load balancer (per phase with ``phases``: see
        :meth:`psph.sph.acceleration_eval.AccelerationEval.particle_costs`).
        The neighbour search is binned anew only when
        the arrays changed since its last binning (a removal, a callback);
        else the step's own binning is counted (the particles have moved
        since by one stage: a model needs no more)."""
        ae = self._ae
        if not ae.nnps_is_current():
            ae.update_nnps()
        return ae.particle_costs(phases, nphases)

    # -- health ------------------------------------------------------------------------------
    def check_health(self, all_props: bool = False, when: str = "",
                     remove_leaving: bool = False) -> None:
        """Stop the run with a clear message if the state is invalid.

        Non-finite values are looked for in the coordinates and in the
        properties of :data:`HEALTH_PROPS` that the compiled passes and
        stages write (what a step can change; all of them with
        ``all_props``, before set-up, and in a state loaded for a restart);
        the density band and the domain bounds are checked as configured.
        The property named is the first that is bad in :data:`HEALTH_PROPS`
        order (upstream first), the particle by its gid; ``when`` says
        at which point of the run the check failed. With ``remove_leaving``
        (after a step) and ``out_of_bounds="remove"``, particles outside the
        bounds are removed instead (:meth:`_remove_leaving`).
        """
        removed = False
        for pa in self.particles:
            n = pa.num_real_particles
            if n == 0:
                continue
            props = pa.properties
            names = HEALTH_PROPS if all_props else self._health_props.get(pa.name,
                                                                          HEALTH_PROPS)
            ref = self._rho_ref.get(pa.name)
            banded = self.density_band is not None and ref is not None and ref > 0 and \
                "rho" in props
            bounded = self.bounds is not None and (self.bounded_arrays is None or
                                                   pa.name in self.bounded_arrays)
            # One compiled pass per property gives finiteness and range for
            # every check (the search for the culprit only on failure).
            scanned = [prop for prop in names if prop in props]
            if banded and "rho" not in scanned:
                scanned.append("rho")
            coords = ("x", "y", "z")[:self.dim] if bounded else ()
            scanned += [c for c in coords if c not in scanned]
            finite, lows, highs = finite_range([props[q] for q in scanned], n)
            at = {q: i for i, q in enumerate(scanned)}
            bad_props = [prop for prop in names if prop in at and not finite[at[prop]]]
            if bad_props:
                prop = bad_props[0]
                arr = props[prop][:n]
                bad = ~np.isfinite(arr)
                i = int(np.flatnonzero(bad)[0])
                others = ", ".join(f"{q} ({int((~np.isfinite(props[q][:n])).sum())})"
                                   for q in bad_props[1:])
                also = f"; also not finite: {others}" if others else ""
                self._fail(pa, i, f"property {prop!r} is {arr[i]} ({int(bad.sum())} "
                           f"particles){also}", when)
            if banded:
                assert self.density_band is not None and ref is not None
                lo, hi = self.density_band
                k = at["rho"]
                if lows[k] < lo * ref or highs[k] > hi * ref:
                    rho = props["rho"][:n]
                    bad = (rho < lo * ref) | (rho > hi * ref)
                    i = int(np.flatnonzero(bad)[0])
                    self._fail(pa, i, f"density {rho[i]:.6g} is outside the sane band "
                               f"[{lo * ref:.6g}, {hi * ref:.6g}] ({lo}x to {hi}x the "
                               f"initial median {ref:.6g})", when)
            if bounded:
                assert self.bounds is not None
                outside = [axis for axis in range(len(coords))
                           if lows[at[coords[axis]]] < self.bounds[2 * axis]
                           or highs[at[coords[axis]]] > self.bounds[2 * axis + 1]]
                if outside and remove_leaving and self.out_of_bounds == "remove":
                    removed = self._remove_leaving(pa, coords) or removed
                    continue
                for axis in outside:
                    prop = coords[axis]
                    lo, hi = self.bounds[2 * axis], self.bounds[2 * axis + 1]
                    c = props[prop][:n]
                    bad = (c < lo) | (c > hi)
                    i = int(np.flatnonzero(bad)[0])
                    self._fail(pa, i, f"the particle left the domain: {prop} = "
                               f"{c[i]:.6g} outside [{lo}, {hi}]", when)
        if remove_leaving and self.out_of_bounds == "remove" and self.bounds is not None:
            # The halos, periodic ghosts and neighbour cells are built anew if
            # any rank removed particles. On every rank alike: the update is
            # collective, and a rank that alone had it pending ran it alone
            # at the next output while the others wrote the file (a hang).
            # The ranks agree on it in a reduction that comes anyway when
            # there is one (see Integrator.update_domain_if_changed), not in
            # a domain update of every check.
            self._integ.update_domain_if_changed(removed)

    def _remove_leaving(self, pa: ParticleArray, coords: tuple[str, ...]) -> bool:
        """Take the real particles of ``pa`` that are outside ``bounds`` out of
        the run (``out_of_bounds="remove"``), each named in a warning, and
        count them; a leaving particle whose position or velocity is not
        finite stops the run instead (a blow-up, not water lost). Returns
        whether any was removed."""
        assert self.bounds is not None
        props = pa.properties
        n = pa.num_real_particles
        out = np.zeros(n, dtype=bool)
        for axis, prop in enumerate(coords):
            c = props[prop][:n]
            out |= (c < self.bounds[2 * axis]) | (c > self.bounds[2 * axis + 1])
        idx = np.flatnonzero(out)
        motion = [q for q in (*coords, "u", "v", "w")[:2 * self.dim] if q in props]
        for q in motion:
            bad = ~np.isfinite(props[q][idx])
            if bad.any():
                self._fail(pa, int(idx[np.flatnonzero(bad)[0]]), f"the particle left the "
                           f"domain with {q} = {props[q][idx[bad][0]]}")
        total = self.removed.get(pa.name, 0) + idx.size
        box = " x ".join(f"[{self.bounds[2 * a]:.6g}, {self.bounds[2 * a + 1]:.6g}]"
                         for a in range(len(coords)))
        for i in idx[:REMOVED_NAMED]:
            where = ", ".join(f"{c}={props[c][i]:.6g}" for c in coords)
            vel = ", ".join(f"{c}={props[c][i]:.4g}" for c in ("u", "v", "w")[:self.dim]
                            if c in props)
            logger.warning("psph: iteration %d, t = %.6g: array %r, particle gid %d (%s; "
                           "%s) left the domain %s and was removed from the run "
                           "(out_of_bounds='remove')", self.iteration, self.t, pa.name,
                           int(props["gid"][i]), where, vel, box)
        if idx.size > REMOVED_NAMED:
            logger.warning("psph: iteration %d, t = %.6g: array %r: %d more particles left "
                           "the domain and were removed", self.iteration, self.t, pa.name,
                           idx.size - REMOVED_NAMED)
        pa.remove_particles(idx)
        self.removed[pa.name] = total
        return bool(idx.size)

    def _last_good(self) -> str:
        return f"; the last good output is {self.last_output}" if self.last_output else ""

    def _fail(self, pa: ParticleArray, i: int, what: str, when: str = "") -> None:
        gid = int(pa.properties["gid"][i])
        pos = ", ".join(f"{c}={pa.properties[c][i]:.6g}" for c in ("x", "y", "z")[:self.dim])
        when = f" ({when})" if when else ""
        raise SimulationError(
            f"run stopped at iteration {self.iteration}, t = {self.t:.6g}, dt = "
            f"{self.dt:.3e}{when}: array {pa.name!r}, particle gid {gid} ({pos}): "
            f"{what}{self._last_good()}")


class _Progress:
    """A one-line progress report on stderr, refreshed at most twice a second."""

    def __init__(self, solver: Solver) -> None:
        self.solver = solver
        self.start = time.perf_counter()
        self.last = 0.0
        self.tty = sys.stderr.isatty()
        self.t0 = solver.t
        self.interval = 0.5 if self.tty else 30.0

    def update(self) -> None:
        now = time.perf_counter()
        if now - self.last < self.interval:
            return
        self.last = now
        s = self.solver
        frac = (s.t - self.t0) / max(s.tf - self.t0, 1e-300)
        elapsed = now - self.start
        eta = elapsed * (1 - frac) / frac if frac > 0 else math.inf
        eta_s = "?" if not math.isfinite(eta) else time.strftime("%H:%M:%S", time.gmtime(eta))
        line = (f"t = {s.t:.4g} / {s.tf:.4g} ({100 * frac:5.1f}%)  iteration {s.iteration}"
                f"  dt {s.dt:.3e}  elapsed {elapsed:.0f} s  ETA {eta_s}")
        if self.tty:
            sys.stderr.write("\r" + line)
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()

    def close(self) -> None:
        if self.tty:
            sys.stderr.write("\n")
            sys.stderr.flush()
