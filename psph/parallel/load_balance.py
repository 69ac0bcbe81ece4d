"""Load balance: the one home of the policy that decides when particles move.

The imbalance of a load spread over ranks is ``max(load) / mean(load) - 1``
(0 when perfectly even, 1 when the busiest rank has twice the average). A
rebalance (new decomposition, then migration) is worth it when the imbalance
passes a threshold, not on a fixed clock.

:class:`LoadBalancer` holds every rule of that decision. The solver hands it
the seconds each array's compiled passes took in a step
(:meth:`LoadBalancer.after_step`) and nothing else; the balancer asks the
cost model it was given (:meth:`LoadBalancer.use_cost_model`) for the
per-particle costs when it needs them and tells the parallel manager to
rebalance with those weights.

The policy, in the order it applies:

1. The first check (after the first step) trusts the cost model alone (one
   step is too short to time a rank) and rebalances when the modelled
   imbalance passes :attr:`LoadBalancer.initial_tolerance`: the initial
   decomposition balances particle counts, not costs.
2. Every :attr:`LoadBalancer.interval` steps the measured seconds are
   checked: the seconds each rank was busy in its steps (its own work, the
   waits in collectives left out) when the solver hands them over, else
   the seconds of its compiled passes. The busy seconds are scaled by the
   share of the window the rank had its core (:class:`RunQueueClock`: the
   rest it waited while another process time-shared it); a core slowed by
   the host still counts, its work takes longer. An imbalance over
   :attr:`LoadBalancer.fine_threshold` is corrected only when it is worth
   it (:meth:`LoadBalancer.check_measured`). The busiest rank's excess a
   rebalance would remove is taken as the imbalance less twice its noise
   (the spread of the steps' busy seconds over the window). A rebalance is
   due when the excess already lost since the imbalance appeared (summed
   over the checks in a row that found it, with the same rank the busiest)
   has reached what a rebalance costs (the slowest rank's seconds of the
   last one, its cost model included), and when the excess per step over
   the next :attr:`LoadBalancer.payback_checks` intervals, or the steps
   left in the run when fewer, would repay it. The first is the rule of
   the ski-rental problem (Karlin, Manasse, Rudolph & Sleator 1988,
   "Competitive snoopy caching"): whatever the imbalance's life, the
   seconds lost to it and to its correction are at most twice the least
   possible. A core slowed by the host for a spell shorter than a
   rebalance's payback (measured: 10-100 steps at dx = 0.01 on 2 ranks,
   docs/performance.md) is then waited out, not chased twice (once when
   it slows, once when it recovers); a large imbalance is corrected after
   a few steps, a small steady one once it has cost a rebalance, and
   noise, however large, not at all. It must also be found in
   :attr:`LoadBalancer.persistence` checks in a row with the same rank the
   busiest (a noisy spell on a shared machine picks one at random; a slow
   core stays slow). The weights are then the model's costs, scaled per
   array to the seconds measured on all ranks (:func:`calibrate`), and by
   this rank's speed.
3. A rebalance that could not bring the imbalance under the threshold is
   not repeated at once: the next waits until the imbalance has grown by
   half the threshold over the lowest seen since (the *floor*).
4. The measured checks come sooner at the start and after a rebalance:
   the :attr:`LoadBalancer.early_checks` checks that follow the first
   check and every rebalance come every :attr:`LoadBalancer.early_interval`
   steps (when that is shorter than the interval), then the checks go back
   to every :attr:`LoadBalancer.interval` steps (at multiples of it). So an
   imbalance the cost model misses is corrected after ``persistence``
   early checks (step 21 with the defaults) rather than after
   ``persistence`` intervals (step 100), and a rebalance that overshot is
   seen as soon. A check that finds an imbalance not yet confirmed
   (fewer than ``persistence`` checks in a row) is also followed by an
   early one, so an imbalance that appears mid-run (a core slowed by
   another tenant of the machine) is corrected ``early_interval`` steps
   after the check that first saw it, not an interval later. A small
   imbalance's cost over the payback intervals is reckoned per step,
   whatever the window it was measured over. ``early_interval=0`` keeps
   every check on the interval.

5. The step's *phases* (its work between two collectives, which the solver
   hands over with the passes each ran in) are weighed apart: every rank
   waits at each collective for the slowest rank of the phase before it,
   so a step whose totals are balanced still loses the phases' imbalances
   when they lie in opposite directions (with Adami walls on 2 ranks, the
   fluid's stages and the walls' pressure against the fluid's pair work).
   The measured imbalance is then the phases' (the sum over the phases of
   their slowest rank's seconds, over the sum of their means, less 1:
   :func:`psph.parallel.decomposition.phase_imbalance`, never less than the
   totals'), and a rebalance's weights are the cost model's per phase,
   each phase scaled to its measured seconds (:func:`scale_phases`), for a
   cut that minimises the sum of the phases' maxima. The steps of the most
   common number of phases count (a step with a halo rebuild has more).

6. Optionally (``core_probe``, off by default: ``--balance-cut-error``), a
   steady imbalance that the *cut* causes (the cost model's error on a
   rank's subdomain, which lasts until the cut moves) is told apart from a
   slowed core (the host's, which passes on its own) by a probe of each
   rank's core speed: a fixed computation, the same on every rank
   (:func:`core_probe_seconds`), timed at each measured check in the
   check's own allreduce. When every core's probe reads within
   :attr:`LoadBalancer.core_tolerance` of the fastest (:func:`core_speeds`),
   the whole steps' measured imbalance (what the phases leave where they
   lie apart is rule 5's: a new cut would leave it too), less what the cut
   was predicted to leave, is the cut's error. When that exceeds 1 % and
   twice its noise at :attr:`LoadBalancer.persistence` checks in a row
   with the same rank the busiest, it does not pass on its own, so no
   ski-rental wait applies: the rebalance is due once the excess per step
   over the payback intervals (or the steps left) repays what a rebalance
   costs. Its weights are the model's corrected by each rank's measured
   over predicted seconds (the feedback on the model's error that the
   next cut uses). An imbalance at a check that finds a core slowed keeps
   rule 2.

In *deterministic* mode the measured seconds are ignored: every check and
every weight comes from the cost model, so repeated runs on the same rank
count decompose identically and give bitwise equal results; a rank slowed
by another job then keeps its share (see docs/parallel.md).
"""

from __future__ import annotations

import logging
import math
import os
import time
from typing import Callable, Mapping, Sequence

import numpy as np

from .communicator import Communicator
from .decomposition import phase_imbalance

logger = logging.getLogger("psph.parallel")

#: the most steps' busy seconds a window keeps for its noise (the latest)
BUSY_STEPS_KEPT = 1024

#: per-particle costs of every array (name -> one value per real particle)
Weights = Mapping[str, np.ndarray]


def imbalance(comm: Communicator, load: float) -> float:
    """``max(load)/mean(load) - 1`` over all ranks (collective; 0 if no load)."""
    return imbalance_and_mean(comm, load)[0]


def imbalance_and_mean(comm: Communicator, load: float) -> tuple[float, float]:
    """The :func:`imbalance` of ``load`` and its mean over all ranks (collective)."""
    total = comm.allreduce(float(load), "sum")
    peak = comm.allreduce(float(load), "max")
    if total <= 0:
        return 0.0, 0.0
    mean = total / comm.size
    return peak / mean - 1.0, mean


class RunQueueClock:
    """The seconds the calling thread has waited for a core so far.

    Linux counts, per thread, the time it was ready to run but another
    task held its core (the second field of ``/proc/thread-self/schedstat``,
    in nanoseconds). A rank that time-shares its core with another process
    spends that time in its step's wall clock without working; a rank on a
    core slowed by the host (the VM's other tenants) does not wait in the
    queue, it runs longer. The file is opened once, by the thread whose
    clock it is; reading it costs a few microseconds (once per load check).
    """

    PATH = "/proc/thread-self/schedstat"

    def __init__(self) -> None:
        self._fd = os.open(self.PATH, os.O_RDONLY)
        try:
            self()
        except (OSError, IndexError, ValueError):
            self.close()
            raise

    def __call__(self) -> float:
        return int(os.pread(self._fd, 128, 0).split()[1]) * 1e-9

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __del__(self) -> None:
        self.close()


def run_queue_clock() -> Callable[[], float] | None:
    """A :class:`RunQueueClock` of the calling thread, or None where the
    system does not count the time (not Linux, no ``/proc``)."""
    try:
        return RunQueueClock()
    except (OSError, IndexError, ValueError):
        return None


def calibrate(costs: Weights, seconds: Mapping[str, float],
              comm: Communicator) -> dict[str, np.ndarray]:
    """Scale each array's model costs to its measured seconds.

    Parameters
    ----------
    costs
        The cost model's per-particle costs on this rank.
    seconds
        Measured seconds per array on this rank (over any common interval).
    comm
        The communicator: the scale is taken from the sums over all ranks
        (collective).

    Returns
    -------
    dict
        Array name -> per-particle cost in seconds (an array with no
        measured time keeps its model units scaled by the mean scale, so it
        is not free).
    """
    names = sorted(costs)
    local = np.array([float(costs[n].sum()) for n in names] +
                     [float(seconds.get(n, 0.0)) for n in names])
    total = np.asarray(comm.allreduce(local, "sum"), dtype=float)
    k = len(names)
    units, secs = total[:k], total[k:]
    measured = (units > 0) & (secs > 0)
    fallback = float(secs[measured].sum() / units[measured].sum()) if measured.any() else 1.0
    out = {}
    for i, n in enumerate(names):
        scale = secs[i] / units[i] if measured[i] else fallback
        out[n] = costs[n] * scale
    return out


def scale_phases(weights: Weights, seconds: np.ndarray, comm: Communicator
                 ) -> dict[str, np.ndarray]:
    """Scale each phase's column of the per-phase weights (seconds,
    calibrated per array) to the phase's measured seconds, so that work
    outside the compiled passes (the skin test, the packing, the Python
    between the passes) weighs in the phase it falls in, spread as the
    phase's compiled work is.

    Parameters
    ----------
    weights
        Array name -> ``(n, K)`` weights of this rank's particles.
    seconds
        ``(K,)`` this rank's measured seconds of each phase, over the same
        steps as the weights.
    comm
        The communicator (the scales come from the sums over all ranks;
        collective).

    Returns
    -------
    dict
        The weights with column ``k`` scaled by the phase's measured seconds
        over its weights (summed over the ranks); a phase without weight or
        measured seconds keeps its column.
    """
    seconds = np.asarray(seconds, dtype=float)
    k = seconds.size
    local = np.zeros(2 * k)
    for w in weights.values():
        if w.size:
            local[:k] += w.sum(axis=0)
    local[k:] = seconds
    total = np.asarray(comm.allreduce(local, "sum"), dtype=float)
    model, measured = total[:k], total[k:]
    scale = np.where((model > 0) & (measured > 0), measured / np.where(model > 0, model, 1.0),
                     1.0)
    return {name: w * scale for name, w in weights.items()}


#: the fixed operands of the core-speed probe (the same on every rank)
_PROBE_VALUES = np.linspace(1.0, 2.0, 4096)


def core_probe_seconds(repeats: int = 5) -> float:
    """The seconds of a fixed computation on this rank's core: the least of
    ``repeats`` timings of a few vector operations on 4,096 doubles that
    stay in the first-level cache (about 18 us a timing, some 100 us a
    call with its 5 timings, in-process on the 2-core VM, loaded), so
    that an interruption lengthens one timing, not the least, and the
    result is the core's speed, whatever the rank's particles. The same
    work on every rank: ranks whose probes differ run on cores of
    different speed (the host's other tenants)."""
    a = _PROBE_VALUES
    b = np.empty_like(a)
    best = math.inf
    clock = time.perf_counter
    for _ in range(max(int(repeats), 1)):
        t0 = clock()
        np.multiply(a, a, out=b)
        np.add(b, a, out=b)
        np.sqrt(b, out=b)
        np.multiply(b, a, out=b)
        np.add(b, a, out=b)
        np.sqrt(b, out=b)
        best = min(best, clock() - t0)
    return best


def core_speeds(probes: np.ndarray, tolerance: float) -> np.ndarray:
    """Each rank's core slowness relative to the fastest rank's, from the
    probes' seconds: 1 for a core within ``tolerance`` of the fastest, or
    when a probe is missing (the probe's own noise is no slowdown)."""
    probes = np.asarray(probes, dtype=float)
    if probes.size == 0 or not np.all(probes > 0):
        return np.ones(probes.size)
    ratio = probes / float(probes.min())
    return np.where(np.abs(ratio - 1.0) > tolerance, ratio, 1.0)


class LoadBalancer:
    """Decides when and by what weights particles are rebalanced.

    Parameters
    ----------
    comm
        The communicator.
    threshold
        Rebalance when the imbalance exceeds this (0.10: the busiest rank has
        10 % more than the mean).
    interval
        Steps between load checks by cost (0: never check by cost; the
        manager's :meth:`~psph.parallel.manager.ParallelManager.update` then
        balances particle counts).
    initial_tolerance
        The modelled imbalance that the first check corrects.
    persistence
        Consecutive checks whose measured imbalance must pass the threshold
        before particles move.
    deterministic
        Balance by the cost model only (see the module docstring).
    fine_threshold
        A measured imbalance over this (and under ``threshold``) is
        corrected when the time it costs over ``payback_checks`` intervals
        exceeds what the last rebalance took (see the module docstring).
    payback_checks
        The intervals over which an imbalance's cost is weighed against a
        rebalance (0: none; then only imbalances over ``threshold`` are
        corrected, when they exceed twice their noise).
    early_interval
        Steps between the measured checks that follow the first check and
        every rebalance (0: none sooner than ``interval``).
    early_checks
        How many checks come every ``early_interval`` steps after the first
        check and after every rebalance.
    queue_clock
        The clock of the seconds this rank's thread waited for a core: its
        busy seconds are scaled by the share of a window's wall time it had
        its core. True for the :class:`RunQueueClock` of the thread that
        sets the cost model (none where the system has none), False for
        none, or a callable returning seconds.
    wall_clock
        The clock of a window's wall seconds (for that share).
    core_probe
        The probe of this rank's core speed timed at each measured check
        (see the module docstring, rule 6): True for
        :func:`core_probe_seconds`, False for none (the default: then no
        imbalance is taken as the cut's error; measured on the 2-core VM,
        the rule did not gain: docs/performance.md), or a callable
        returning seconds.
    core_tolerance
        A core whose probe is within this fraction of the fastest rank's
        counts as at speed.

    Attributes
    ----------
    steps_left
        None, or a callable returning the steps left in the run (None when
        not known), the same on every rank: a rebalance that the steps left
        cannot repay is not made (the solver sets it).
    """

    def __init__(self, comm: Communicator, threshold: float = 0.1, *, interval: int = 50,
                 initial_tolerance: float = 0.02, persistence: int = 2,
                 deterministic: bool = False, fine_threshold: float = 0.02,
                 payback_checks: int = 4, early_interval: int = 10,
                 early_checks: int = 3,
                 queue_clock: Callable[[], float] | bool = True,
                 wall_clock: Callable[[], float] = time.perf_counter,
                 core_probe: Callable[[], float] | bool = False,
                 core_tolerance: float = 0.03) -> None:
        if not threshold >= 0:
            raise ValueError(f"load balance: threshold must be >= 0, got {threshold!r}")
        self.comm = comm
        self.threshold = float(threshold)
        self.last_imbalance = 0.0
        #: the mean load of the last check, and this rank's
        self.last_mean = self.last_load = 0.0
        self.floor = 0.0
        #: the imbalance of the ranks' whole steps the last rebalance's cut
        #: was predicted to leave
        self.predicted_imbalance = 0.0
        self.n_rebalances = 0
        #: seconds the last rebalance took on the slowest rank, its cost model
        #: and calibration included (0: none yet)
        self.rebalance_seconds = 0.0
        #: the steps left in the run, when known (see the class docstring)
        self.steps_left: Callable[[], int | None] | None = None
        self.configure(interval=interval, initial_tolerance=initial_tolerance,
                       persistence=persistence, deterministic=deterministic,
                       fine_threshold=fine_threshold, payback_checks=payback_checks,
                       early_interval=early_interval, early_checks=early_checks)
        self._cost_model: Callable[..., Weights] | None = None
        self._rebalance: Callable[[Weights], None] | None = None
        self._seconds: dict[str, float] = {}
        self._busy = 0.0
        self._busy_steps = 0
        #: the busy seconds of each step since the last check (their spread
        #: is the noise of the window's load)
        self._busy_each: list[float] = []
        #: the phases' seconds of the window's steps, by their number of
        #: phases: [per-phase sums, steps, the passes' phases of the latest]
        self._phase_windows: dict[int, list] = {}
        #: the phases' seconds of the last measured check (ranks x phases), or None
        self.last_phase_loads: np.ndarray | None = None
        #: the clock of this thread's seconds waiting for a core (True: the
        #: run-queue clock, opened by the thread that sets the cost model)
        self._queue_clock_setting = queue_clock
        self.queue_clock: Callable[[], float] | None = \
            queue_clock if callable(queue_clock) else None
        self.wall_clock = wall_clock
        self._queue_at = self._wall_at = 0.0
        #: the probe of this rank's core speed (None: none)
        self.core_probe: Callable[[], float] | None = \
            (core_probe_seconds if core_probe is True else
             core_probe if callable(core_probe) else None)
        if not core_tolerance >= 0:
            raise ValueError(f"load balance: core_tolerance must be >= 0, got "
                             f"{core_tolerance!r}")
        self.core_tolerance = float(core_tolerance)
        #: the last measured check's probes (seconds, one per rank; None
        #: without), its cut error (the whole steps' imbalance when every
        #: core is at speed, else 0) and the checks in a row that found one
        self.last_probes: np.ndarray | None = None
        self.last_cut_error = 0.0
        self._cut_checks = 0
        self._cut_busiest = self._heaviest = -1
        #: the rebalances made for the cut's error (rule 6), of all made
        self.n_cut_rebalances = 0
        #: the relative noise of the last measured check's imbalance, the
        #: busy seconds this rank waited for a core in its window, the
        #: seconds a rebalance was reckoned to save over the payback intervals
        #: (or the steps left), and the excess seconds lost to the imbalance
        #: since it appeared (the checks in a row that found it)
        self.last_noise = self.last_queue_seconds = self.last_gain = 0.0
        self.excess_paid = 0.0
        self._busiest = -1
        self._last_busiest = -1
        self._steps = 0
        self._imbalanced_checks = 0
        #: the step of the last check, the early checks left, the rebalances asked for
        self._checked_at = self._early_left = self._rebalance_calls = 0

    def configure(self, *, interval: int | None = None, initial_tolerance: float | None = None,
                  persistence: int | None = None, deterministic: bool | None = None,
                  fine_threshold: float | None = None, payback_checks: int | None = None,
                  early_interval: int | None = None, early_checks: int | None = None,
                  core_probe: bool | None = None) -> None:
        """Change the policy's settings (those given; ``core_probe`` True
        for :func:`core_probe_seconds`, False for none)."""
        if core_probe is not None:
            self.core_probe = core_probe_seconds if core_probe else None
        if early_interval is not None:
            self.early_interval = self._count("early_interval", early_interval)
        if early_checks is not None:
            self.early_checks = self._count("early_checks", early_checks)
        if fine_threshold is not None:
            if not fine_threshold >= 0:
                raise ValueError(f"load balance: fine_threshold must be >= 0, got "
                                 f"{fine_threshold!r}")
            self.fine_threshold = float(fine_threshold)
        if payback_checks is not None:
            if int(payback_checks) < 0:
                raise ValueError(f"load balance: payback_checks must be >= 0, got "
                                 f"{payback_checks!r}")
            self.payback_checks = int(payback_checks)
        if interval is not None:
            if int(interval) < 0:
                raise ValueError(f"load balance: interval must be >= 0, got {interval!r}")
            self.interval = int(interval)
        if initial_tolerance is not None:
            self.initial_tolerance = float(initial_tolerance)
        if persistence is not None:
            if int(persistence) < 1:
                raise ValueError(f"load balance: persistence must be >= 1, got {persistence!r}")
            self.persistence = int(persistence)
        if deterministic is not None:
            self.deterministic = bool(deterministic)

    @staticmethod
    def _count(name: str, value: int) -> int:
        if int(value) < 0:
            raise ValueError(f"load balance: {name} must be >= 0, got {value!r}")
        return int(value)

    # -- the decision on one load ---------------------------------------------
    def check(self, load: float, threshold: float | None = None) -> bool:
        """Measure the imbalance of ``load`` (collective); True if a rebalance is
        due (``threshold`` overrides the balancer's for this check)."""
        limit = self.threshold if threshold is None else float(threshold)
        value, self.last_mean = imbalance_and_mean(self.comm, load)
        self.last_load = float(load)
        self.last_imbalance = value
        self.floor = min(self.floor, value)
        due = value > limit and value > self.floor + 0.5 * limit
        if self.comm.rank == 0:
            logger.debug("load imbalance %.4f (threshold %.4f)%s", value, limit,
                         ": rebalancing" if due else "")
        return due

    def rebalanced(self, before: float, after: float, after_total: float | None = None
                   ) -> None:
        """Record a rebalance that took the imbalance from ``before`` to
        ``after`` (the new cut's prediction; ``after_total``: of the ranks'
        whole steps, when the cut weighed phases)."""
        self.n_rebalances += 1
        self.last_imbalance = after
        self.floor = after
        self.predicted_imbalance = max(float(after if after_total is None else after_total),
                                       0.0)
        if self.comm.rank == 0:
            logger.info("rebalanced: load imbalance %.4f -> %.4f (threshold %.4f)",
                        before, after, self.threshold)

    # -- balancing by cost ------------------------------------------------------
    def use_cost_model(self, cost_model: Callable[..., Weights],
                       rebalance: Callable[[Weights], None]) -> None:
        """Balance by cost: ``cost_model()`` returns this rank's per-particle
        costs as the particles are now (``cost_model(phases=..., nphases=K)``
        their ``(n, K)`` costs per phase, when the solver hands the phases
        over: :meth:`after_step`), ``rebalance(weights)`` decomposes by
        them (collective)."""
        self._cost_model = cost_model
        self._rebalance = rebalance
        self._steps = 0
        self._imbalanced_checks = self._cut_checks = 0
        self.excess_paid = 0.0
        self._checked_at = self._early_left = 0
        self._seconds = {}
        self._busy, self._busy_steps = 0.0, 0
        self._busy_each = []
        self._phase_windows = {}
        if self._queue_clock_setting is True and self.queue_clock is None:
            self.queue_clock = run_queue_clock()
        self._queue_at, self._wall_at = self._queue_now(), self.wall_clock()

    def _queue_now(self) -> float:
        clock = self.queue_clock
        return float(clock()) if clock is not None else 0.0

    @property
    def by_cost(self) -> bool:
        """True when the balancer checks by cost (a cost model is in use and
        the interval is positive): counts are then no measure of load."""
        return self._cost_model is not None and self.interval > 0

    def after_step(self, seconds: Mapping[str, float], busy: float | None = None,
                   phases: Sequence[float] | None = None,
                   pass_phases: Mapping[int, Sequence[int]] | None = None) -> None:
        """Take the seconds each array's compiled passes took in one step and,
        optionally, the seconds this rank was busy in it (the whole step
        without the waits in collectives: the load the checks then measure),
        the busy seconds of each of its phases (the work between two
        collectives, in order) and the phases each compiled pass ran in
        (pass index -> phases): the checks and weights are then the
        phases' (see the module docstring).

        Collective at a check (every rank's step count is the same). A no-op
        on one rank or without a cost model.
        """
        if not self.by_cost or self.comm.size == 1:
            return
        if phases is not None and len(phases) > 1:
            entry = self._phase_windows.get(len(phases))
            if entry is None:
                entry = self._phase_windows[len(phases)] = [[0.0] * len(phases), 0, {}]
            sums = entry[0]
            for k, value in enumerate(phases):  # (a few phases: no numpy)
                sums[k] += value
            entry[1] += 1
            if pass_phases:
                entry[2] = dict(pass_phases)
        for name, value in seconds.items():
            self._seconds[name] = self._seconds.get(name, 0.0) + float(value)
        if busy is not None:
            self._busy += float(busy)
            self._busy_steps += 1
            each = self._busy_each
            if len(each) < BUSY_STEPS_KEPT:
                each.append(float(busy))
            else:  # (a long window: the noise from its latest steps)
                each[(self._busy_steps - 1) % BUSY_STEPS_KEPT] = float(busy)
        self._steps += 1
        before = self._rebalance_calls
        if self._steps == 1:
            self._first_check()
            self._early_left = self.early_checks
        elif self._check_due():
            early = self._early()
            self._check_by_cost()
            if self._rebalance_calls != before:
                self._early_left = self.early_checks
            else:
                if early:
                    self._early_left -= 1
                if self._imbalanced_checks > 0:
                    # An imbalance seen, not yet confirmed: the next check
                    # comes early too (a core that slowed mid-run is then
                    # corrected within early_interval steps of the check).
                    self._early_left = max(self._early_left, 1)
        else:
            return
        self._checked_at = self._steps
        self._seconds = {name: 0.0 for name in self._seconds}
        self._busy, self._busy_steps = 0.0, 0
        self._busy_each = []
        self._phase_windows = {}
        self._queue_at, self._wall_at = self._queue_now(), self.wall_clock()

    @property
    def wants_pass_phases(self) -> bool:
        """Whether the next step should note the phases its passes run in
        (:meth:`after_step`'s ``pass_phases``): until the window holds them
        for every number of phases its steps had (they are the same from
        step to step; noting them costs some microseconds a step)."""
        windows = self._phase_windows
        return not windows or any(not entry[2] for entry in windows.values())

    def _plain_phases(self) -> tuple[np.ndarray, int, dict[int, Sequence[int]]] | None:
        """The window's steps of the most common number of phases (two or
        more, with the passes' phases known): their per-phase seconds, their
        count and the phases of the passes; None when there are none. The
        same choice on every rank (every rank makes the same collectives)."""
        best = None
        for _, (sums, steps, passes) in sorted(self._phase_windows.items()):
            if passes and (best is None or steps > best[1]):
                best = (np.asarray(sums, dtype=float), steps, passes)
        return best

    def _early(self) -> bool:
        """Whether the next check is an early one (not in deterministic
        mode: the model does not change in a few steps)."""
        return self._early_left > 0 and min(self.early_interval, self.interval) > 0 \
            and not self.deterministic

    def _check_due(self) -> bool:
        """Whether this step ends with a check: ``early_interval`` steps
        after the last while early checks are left, else at the multiples
        of the interval."""
        if self._early():
            return self._steps - self._checked_at >= min(self.early_interval, self.interval)
        return self._steps % self.interval == 0

    def _costs(self) -> Weights:
        assert self._cost_model is not None
        return self._cost_model()

    def _first_check(self) -> None:
        start = time.perf_counter()
        costs = self._costs()
        weights = costs if self.deterministic else calibrate(costs, self._seconds, self.comm)
        self._rebalance_if(weights, self.initial_tolerance, start)

    def _rebalance_if(self, weights: Weights, threshold: float, start: float) -> None:
        load = float(sum(float(w.sum()) for w in weights.values()))
        if self.check(load, threshold):
            self._do_rebalance(weights, start)

    def _do_rebalance(self, weights: Weights, start: float) -> None:
        """Rebalance by ``weights``; ``start``: the clock when their cost
        model began (a rebalance's cost includes it)."""
        assert self._rebalance is not None
        self._imbalanced_checks = 0
        self._cut_checks = 0
        self.excess_paid = 0.0
        self._rebalance_calls += 1
        self._rebalance(weights)
        # (the slowest rank's: every rank then weighs the same cost)
        self.rebalance_seconds = float(self.comm.allreduce(time.perf_counter() - start,
                                                           "max"))

    def check_measured(self, load: float, spread: float, window: int,
                       phase_loads: np.ndarray | None = None,
                       probe: float | None = None) -> bool:
        """Weigh a measured imbalance against what a rebalance costs
        (collective: one allreduce); True when a rebalance is due.

        ``load`` is this rank's busy seconds over the last ``window`` steps,
        ``spread`` the noise of that sum (its standard error, from the
        spread of the steps' busy seconds). The imbalance is
        ``max(load) / mean(load) - 1`` and its noise ``max(spread) /
        mean(load)``. A rebalance would save the busiest rank's excess over
        the mean at every step; as a conservative estimate of the excess it
        removes, the imbalance less twice its noise. The check finds an
        imbalance when that is positive and the imbalance passes
        :attr:`fine_threshold` and the floor (see the module docstring);
        the checks in a row that find one with the same rank the busiest
        add up the excess it cost (:attr:`excess_paid`, seconds). A
        rebalance is due after :attr:`persistence` such checks when the
        excess paid has reached what the last rebalance took
        (:attr:`rebalance_seconds`) and the excess per step over the next
        :attr:`payback_checks` intervals (or the :attr:`steps_left`, when
        fewer) would repay it. With ``payback_checks=0`` no cost is
        weighed: an imbalance over the threshold and beyond its noise is
        due after ``persistence`` checks, a smaller one never.

        ``phase_loads`` (the same length on every rank) are this rank's
        seconds in each phase of the window's plain steps: the imbalance is
        then the phases' (:func:`~psph.parallel.decomposition.phase_imbalance`,
        at least the totals'), and the busiest rank the slowest of the
        phase that loses the most (in the same allreduce).

        ``probe`` (given on every rank or on none) is this rank's core-speed
        probe in seconds: with every core at speed the imbalance is the
        cut's error (rule 6 of the module docstring), due without the
        ski-rental wait.
        """
        size, rank = self.comm.size, self.comm.rank
        nk = 0 if phase_loads is None else len(phase_loads)
        npr = 0 if probe is None else 1
        mine = np.zeros((2 + npr + nk) * size)
        mine[rank], mine[size + rank] = float(load), float(spread)
        if npr:
            mine[2 * size + rank] = float(probe)  # type: ignore[arg-type]
        if nk:
            at = (2 + npr) * size
            mine[at + rank * nk:at + (rank + 1) * nk] = phase_loads
        both = np.asarray(self.comm.allreduce(mine, "sum"), dtype=float)
        loads, spreads = both[:size], both[size:2 * size]
        self.last_probes = both[2 * size:3 * size].copy() if npr else None
        mean = float(loads.sum()) / size
        self.last_load, self.last_mean = float(load), mean
        self.last_phase_loads = both[(2 + npr) * size:].reshape(size, nk) if nk else None
        if mean <= 0:
            value = noise = 0.0
            busiest = size - 1
        else:
            peak = float(loads.max())
            value, noise = peak / mean - 1.0, float(spreads.max()) / mean
            # (the highest of equals: every rank finds the same one)
            busiest = int(np.flatnonzero(loads >= peak * (1.0 - 1e-12))[-1])
            phased = self.last_phase_loads
            if phased is not None and phased.sum() > 0:
                value = max(value, phase_imbalance(phased))
                excess = phased.max(axis=0) - phased.mean(axis=0)
                worst = phased[:, int(np.argmax(excess))]
                busiest = int(np.flatnonzero(worst >= worst.max() * (1.0 - 1e-12))[-1])
        self._busiest = busiest
        self.last_imbalance, self.last_noise = value, noise
        self.floor = min(self.floor, value)
        limit = min(self.threshold, self.fine_threshold)
        removable = max(value - 2.0 * noise, 0.0)
        found = value > limit and value > self.floor + 0.5 * limit and removable > 0
        if self.payback_checks == 0:
            found = found and value > self.threshold
        # The checks in a row must find the same rank the busiest (noise on
        # a shared machine picks one at random; a slow core stays slow).
        if not found:
            self._imbalanced_checks, self.excess_paid = 0, 0.0
        elif busiest != self._last_busiest or self._imbalanced_checks == 0:
            self._imbalanced_checks, self.excess_paid = 1, removable * mean
        else:
            self._imbalanced_checks += 1
            self.excess_paid += removable * mean
        self._last_busiest = busiest
        horizon = self.payback_checks * self.interval
        left = self.steps_left() if self.steps_left is not None else None
        if left is not None:
            horizon = min(horizon, max(int(left), 0))
        self.last_gain = horizon * removable * mean / max(int(window), 1)
        due = found and self._imbalanced_checks >= self.persistence
        if due and self.payback_checks > 0:
            cost = self.rebalance_seconds
            due = self.excess_paid >= cost and self.last_gain > cost
        cut_due = False
        if self.last_probes is not None and mean > 0:
            total = float(loads.max()) / mean - 1.0
            self._heaviest = int(np.flatnonzero(loads >= loads.max() * (1.0 - 1e-12))[-1])
            cut_due = self._cut_error_due(total, noise, mean, horizon, window) and not due
        if rank == 0:
            probes = self.last_probes
            cut = "" if probes is None or not np.all(probes > 0) else \
                f", the cut's error {self.last_cut_error:.4f} (cores' probes " + \
                "/".join(f"{v:.3f}" for v in probes / probes.min()) + ")"
            logger.debug("measured load imbalance %.4f, noise %.4f over %d steps%s: lost "
                         "%.3g s so far, a rebalance would save %.3g s against %.3g s%s",
                         value, noise, window, cut, self.excess_paid, self.last_gain,
                         self.rebalance_seconds, ": due" if due else
                         ": due (the cut's error)" if cut_due else "")
        if cut_due:
            self.n_cut_rebalances += 1
        return due or cut_due

    def _cut_error_due(self, measured: float, noise: float, mean: float, horizon: int,
                       window: int) -> bool:
        """Rule 6 of the module docstring: whether the whole steps' measured
        imbalance, every core at speed by its probe, is the cut's error due
        for a rebalance, with no ski-rental wait (it lasts until the cut
        moves)."""
        assert self.last_probes is not None
        at_speed = bool(np.all(core_speeds(self.last_probes, self.core_tolerance) == 1.0))
        value = measured if at_speed else 0.0
        self.last_cut_error = value
        # (what the cut was predicted to leave is no error of the model's)
        removable = max(value - self.predicted_imbalance - 2.0 * noise, 0.0)
        # (a few per cent: less is the cut's granularity, a lattice column)
        found = removable > 0 and \
            value - self.predicted_imbalance > 0.5 * min(self.threshold, self.fine_threshold)
        busiest = self._heaviest
        if not found:
            self._cut_checks = 0
        elif busiest != self._cut_busiest or self._cut_checks == 0:
            self._cut_checks = 1
        else:
            self._cut_checks += 1
        self._cut_busiest = busiest
        if self._cut_checks < self.persistence:
            return False
        if self.payback_checks == 0:
            return value > self.threshold
        gain = horizon * removable * mean / max(int(window), 1)
        return gain > self.rebalance_seconds

    def _window_spread(self) -> float:
        """The noise of this rank's busy seconds over the window: the
        standard error of their sum, from the spread of the steps (the
        median absolute deviation, so that a rare long step, a halo rebuild
        every rank pays, does not make every imbalance look like noise)."""
        each = self._busy_each
        if len(each) < 2:
            return 0.0
        values = np.asarray(each)
        mad = float(np.median(np.abs(values - np.median(values))))
        return 1.4826 * mad * math.sqrt(self._busy_steps)

    def _check_by_cost(self) -> None:
        window = self._steps - self._checked_at
        if self.comm.rank == 0:
            logger.debug("load check: %s over the last %d steps", "busy seconds"
                         if self._busy_steps else "seconds in compiled passes", window)
        if self.deterministic:
            self._rebalance_if(self._costs(), self.threshold, time.perf_counter())
            return
        # Every rank hands busy seconds over, or none does (the solver's choice).
        if self._busy_steps:
            # The seconds this rank waited for a core are no work of its own
            # (another process shared the core); a slowed core's are.
            # The run queue's seconds fall in the waits in collectives too
            # (a waiting rank yields its core and queues for it again), and
            # between the steps: the busy seconds are scaled by the share
            # of the window's wall time the rank had its core.
            self.last_queue_seconds = max(self._queue_now() - self._queue_at, 0.0)
            wall = self.wall_clock() - self._wall_at
            share = 1.0 - min(self.last_queue_seconds / wall, 1.0) if wall > 0 else 1.0
            mine = self._busy * share
            spread = self._window_spread()
        else:
            mine, spread, share = sum(self._seconds.values()), 0.0, 1.0
        plain = self._plain_phases()
        phase_loads = plain[0] * share if plain is not None else None
        probe = float(self.core_probe()) if self.core_probe is not None else None
        if not self.check_measured(mine, spread, window, phase_loads, probe):
            return
        start = time.perf_counter()
        if plain is not None and self._cost_model is not None:
            costs = self._cost_model(phases=plain[2], nphases=len(plain[0]))
            weights = calibrate(costs, self._seconds, self.comm)
            # (the phases' seconds per step, to the window's steps)
            per_window = plain[0] * share * (window / max(plain[1], 1))
            weights = scale_phases(weights, per_window, self.comm)
        else:
            weights = calibrate(self._costs(), self._seconds, self.comm)
        predicted = sum(float(w.sum()) for w in weights.values())
        if predicted > 0 and mine > 0:
            # This rank's speed: its measured seconds over the model's
            # prediction for it (a rank on a core slowed by another job
            # gets fewer particles).
            speed = min(max(mine / predicted, 0.5), 2.0)
            weights = {n: w * speed for n, w in weights.items()}
        self._do_rebalance(weights, start)
