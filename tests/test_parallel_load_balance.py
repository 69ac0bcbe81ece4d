"""Tests of psph.parallel.load_balance: the one load balancer and its policy.

The MPI tests run under ``mpiexec -n 2`` (and 3) with ``--with-mpi``.
"""

import os
import sys
import time

import numpy as np
import pytest

from psph.parallel.communicator import SerialCommunicator, get_communicator
from psph.parallel.load_balance import LoadBalancer, calibrate
from psph.parallel.testing import assert_all_ranks, gather_particles, shared_tempdir

EXAMPLES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                        "examples")


def test_calibrate_scales_each_array_to_its_seconds():
    costs = {"a": np.array([1.0, 3.0]), "b": np.array([2.0, 2.0, 4.0]), "c": np.ones(2)}
    out = calibrate(costs, {"a": 2.0, "b": 0.8}, SerialCommunicator())
    np.testing.assert_allclose(out["a"], [0.5, 1.5])
    np.testing.assert_allclose(out["b"], [0.2, 0.2, 0.4])
    # An array without measured time costs the mean rate, not nothing.
    np.testing.assert_allclose(out["c"], np.ones(2) * 2.8 / 12.0)
    assert calibrate({"a": np.zeros(0)}, {}, SerialCommunicator())["a"].size == 0


def test_balancer_settings_are_checked():
    with pytest.raises(ValueError, match="interval must be >= 0"):
        LoadBalancer(SerialCommunicator(), interval=-1)
    with pytest.raises(ValueError, match="persistence must be >= 1"):
        LoadBalancer(SerialCommunicator(), persistence=0)
    with pytest.raises(ValueError, match="fine_threshold must be >= 0"):
        LoadBalancer(SerialCommunicator(), fine_threshold=-0.1)
    with pytest.raises(ValueError, match="payback_checks must be >= 0"):
        LoadBalancer(SerialCommunicator(), payback_checks=-1)


def test_balancer_by_cost_needs_a_model_and_an_interval():
    lb = LoadBalancer(SerialCommunicator(), interval=5)
    assert not lb.by_cost
    calls = []
    lb.use_cost_model(lambda: calls.append("model") or {"a": np.ones(3)},
                      lambda w: calls.append("rebalance"))
    assert lb.by_cost
    for _ in range(12):
        lb.after_step({"a": 1.0})
    assert calls == []  # one rank: nothing to balance, the model is not even asked
    lb.configure(interval=0)
    assert not lb.by_cost


def _dam_break(out, deterministic, slow_rank0=1.0):
    sys.path.insert(0, EXAMPLES)
    from dam_break import DamBreak2D

    app = DamBreak2D(fname="dam_break")
    args = ["-q", "--no-plot", "-d", out, "--dx", "0.04", "--max-steps", "12",
            "--disable-output"]
    app.setup(args + (["--deterministic"] if deterministic else []))
    # Load checks after the first step and then every third: several chances
    # for a (model) rebalance within a short run.
    app.solver.load_balancer.configure(interval=3, initial_tolerance=0.0)
    # A run on a machine where rank 0's core is busy with another job: its
    # passes take longer (what a measuring balancer would act on).
    ae = app.solver.integrator.acceleration_eval
    take = ae.take_pass_seconds
    factor = slow_rank0 if app.comm.rank == 0 else 1.0
    ae.take_pass_seconds = lambda: {k: factor * v for k, v in take().items()}
    app.run()
    return app


def _state(app):
    """Every real particle's properties, ordered by gid, on rank 0."""
    gathered = gather_particles(app.solver.parallel_manager)
    if gathered is None:
        return None
    return {name: {p: pa.properties[p].copy() for p in sorted(pa.properties)}
            for name, pa in gathered.items()}


@pytest.mark.mpi(min_size=2)
def test_deterministic_runs_are_bitwise_equal():
    """Two runs with --deterministic on the same ranks, the second with rank 0
    three times slower: equal bit for bit, although the model rebalanced
    them; measured times do not move particles."""
    comm = get_communicator()
    base = shared_tempdir(comm, "psph-mpi-test-")
    runs = [_dam_break(os.path.join(base, f"run{k}"), True, slow_rank0=1.0 + 2.0 * k)
            for k in range(2)]
    problems = []
    lbs = [app.solver.load_balancer for app in runs]
    if not all(lb.deterministic and lb.by_cost for lb in lbs):
        problems.append("--deterministic did not reach the balancer")
    if lbs[0].n_rebalances < 1:
        problems.append("no rebalance happened: the test shows nothing")
    if lbs[0].n_rebalances != lbs[1].n_rebalances:
        problems.append(f"rebalances {lbs[0].n_rebalances} and {lbs[1].n_rebalances}")
    states = [_state(app) for app in runs]
    if comm.rank == 0:
        a, b = states
        for name in a:
            for prop in a[name]:
                if not np.array_equal(a[name][prop], b[name][prop]):
                    problems.append(f"array {name!r} property {prop!r} differs")
    # Rank 0 claims to be three times slower: a measuring balancer would move
    # its particles (tests/test_parallel_solver.py); a deterministic one not.
    app = runs[1]
    before = sum(pa.num_real_particles for pa in app.particles)
    lb = lbs[1]
    lb.configure(interval=1, persistence=1)
    n0 = lb.n_rebalances
    for _ in range(2):
        lb.after_step({pa.name: 3.0 if comm.rank == 0 else 1.0 for pa in app.particles})
    after = sum(pa.num_real_particles for pa in app.particles)
    if lb.n_rebalances != n0 or comm.allreduce(abs(after - before), "max"):
        problems.append("measured times moved particles in deterministic mode")
    assert_all_ranks(comm, problems, "deterministic")


@pytest.mark.mpi(min_size=2)
def test_small_busy_imbalance_is_corrected_when_worth_it():
    """The ranks' passes take the same time but rank 0 is busy 10 % longer
    (under the 10 % threshold, over the fine one): the balancer rebalances
    after two such checks when the loss over the payback intervals exceeds
    what the last rebalance took, and never when a rebalance costs more or
    when the busiest rank changes from check to check (noise)."""
    comm = get_communicator()
    problems = []
    for rebalance_seconds, alternate, want in ((0.01, False, True), (100.0, False, False),
                                               (0.01, True, False)):
        lb = LoadBalancer(comm, threshold=0.1, interval=1, persistence=2, queue_clock=False,
                          core_probe=False)
        calls: list = []

        def rebalance(weights, calls=calls):
            calls.append(weights)
            time.sleep(0.002 * (comm.rank + 1))

        lb.use_cost_model(lambda: {"a": np.ones(10)}, rebalance)
        lb.after_step({"a": 1.0}, busy=1.0)  # the first check: the model, balanced
        if calls:
            problems.append("the first check rebalanced a balanced model")
        lb.rebalance_seconds = rebalance_seconds
        for check in range(3):
            slow = check % 2 if alternate else 0
            lb.after_step({"a": 1.0}, busy=1.1 if comm.rank == slow else 1.0)
            if check == 0 and calls:
                problems.append("one imbalanced check rebalanced")
        if not 0.02 < lb.last_imbalance < 0.1:
            problems.append(f"imbalance {lb.last_imbalance}")
        if bool(calls) != want:
            problems.append(f"rebalance seconds {rebalance_seconds}, alternating "
                            f"{alternate}: {len(calls)} rebalances")
        if calls:
            w = calls[0]["a"]
            # rank 0 is slower than the model predicts: its particles weigh more
            heavier = comm.allgather(float(w.sum()))
            if not heavier[0] > max(heavier[1:]):
                problems.append(f"weights {heavier} do not make rank 0 the slow one")
            # the slowest rank's time, the same on every rank
            if not lb.rebalance_seconds >= 0.002 * comm.size or \
                    comm.allreduce(lb.rebalance_seconds, "max") != lb.rebalance_seconds:
                problems.append(f"rebalance seconds {lb.rebalance_seconds}")
    assert_all_ranks(comm, problems, "small imbalance")


@pytest.mark.mpi(min_size=2)
def test_balance_interval_option_reaches_the_balancer():
    """``--balance-interval N`` sets how often the running balancer checks
    (the 4 x 10^6-particle 3D run needs checks sooner than every 50 steps);
    zero or a negative value is refused by the command line."""
    comm = get_communicator()
    out = shared_tempdir(comm, "psph-mpi-test-")
    sys.path.insert(0, EXAMPLES)
    from dam_break import DamBreak2D

    from psph.parallel.guard import CollectiveExit

    app = DamBreak2D(fname="dam_break")
    app.setup(["-q", "--no-plot", "-d", out, "--dx", "0.04", "--max-steps", "1",
               "--disable-output", "--balance-interval", "7"])
    problems = []
    if app.solver.load_balancer.interval != 7:
        problems.append(f"interval {app.solver.load_balancer.interval}, not 7")
    for bad in ("0", "-3"):
        try:
            DamBreak2D(fname="dam_break").setup(["-q", "--no-plot", "-d", out, "--dx", "0.04",
                                                 "--balance-interval", bad])
            problems.append(f"--balance-interval {bad} was accepted")
        except CollectiveExit as exc:
            if exc.code == 0:
                problems.append(f"--balance-interval {bad} exited with status 0")
    assert_all_ranks(comm, problems, "balance interval")


def _fed_balancer(comm, busy_of_step, steps, rebalance_seconds=1e-3, queue_of_step=None,
                  core_of_step=None, **settings):
    """A balancer with a balanced model, fed ``busy_of_step(step, rank)``
    busy seconds (pass seconds equal on every rank) for ``steps`` steps,
    each of which waited ``queue_of_step(step, rank)`` seconds for a core
    (none when not given) and took the largest busy seconds of all ranks in
    wall time; returns it and the steps at which it rebalanced. The core's
    speed probe reads ``core_of_step(step, rank)`` times a fixed time; by
    default the busy seconds' (a rank busy longer is on a slower core: the
    imbalance is no error of the cut's)."""
    waited, wall = [0.0], [0.0]
    left = settings.pop("steps_left", None)
    core = core_of_step if core_of_step is not None else busy_of_step
    lb = LoadBalancer(comm, threshold=0.1, interval=50, persistence=2,
                      queue_clock=lambda: waited[0], wall_clock=lambda: wall[0],
                      core_probe=lambda: 1e-4 * core(step[0], comm.rank), **settings)
    if left is not None:
        lb.steps_left = lambda: left
    at: list[int] = []
    step = [0]
    lb.use_cost_model(lambda: {"a": np.ones(10)}, lambda weights: at.append(step[0]))
    for step[0] in range(1, steps + 1):
        if queue_of_step is not None:
            waited[0] += queue_of_step(step[0], comm.rank)
        busy = busy_of_step(step[0], comm.rank)
        # (the step's wall time: the busiest rank's busy seconds, others wait)
        wall[0] += comm.allreduce(busy, "max")
        lb.after_step({"a": 1.0}, busy=busy)
        if step[0] == 1:  # (what a rebalance is taken to cost, after the first check)
            lb.rebalance_seconds = rebalance_seconds
    return lb, at


@pytest.mark.mpi(min_size=2)
def test_measured_imbalance_is_corrected_from_the_first_steps():
    """Rank 0 busy 10 % longer than the others from the start, the model
    balanced: the early checks (every 10 steps after the first check)
    rebalance at step 21, two checks in; with ``early_interval=0`` the
    checks stay on the interval and the rebalance waits for step 100. A
    rebalance that overshoots (rank 1 the slow one after it) is corrected
    20 steps later, and then none follows; a rank slowed mid-run is
    corrected 10 steps after the check that first sees it (an interval
    later without early checks); balanced or noisy ranks (the busiest
    changing from window to window) never move particles."""
    comm = get_communicator()
    problems = []

    def rank0_slow(step, rank):
        return 1.1 if rank == 0 else 1.0

    _, at = _fed_balancer(comm, rank0_slow, 120)
    if at[:1] != [21]:
        problems.append(f"early checks: rebalanced at steps {at}, expected first at 21")
    _, at = _fed_balancer(comm, rank0_slow, 120, early_interval=0)
    if at[:1] != [100]:
        problems.append(f"checks on the interval: rebalanced at {at}, expected first at 100")

    def overshoot(step, rank):
        if step > 41:
            return 1.0  # the second rebalance got it right
        slow = 0 if step <= 21 else 1
        return 1.1 if rank == slow else 1.0

    # (the cut's doing, on cores at speed)
    _, at = _fed_balancer(comm, overshoot, 200, core_of_step=lambda step, rank: 1.0)
    if at != [21, 41]:
        problems.append(f"an overshoot: rebalanced at {at}, expected [21, 41]")

    def balanced(step, rank):
        return 1.0 + 1e-3 * rank * ((step // 10) % 2)

    def noisy(step, rank):
        return 1.1 if rank == (step // 10) % 2 else 1.0

    def slowed_mid_run(step, rank):
        return 1.1 if rank == 0 and step > 61 else 1.0

    # (the check at 100 sees it, the early one at 110 confirms it)
    for early, want in ((10, 110), (0, 150)):
        _, at = _fed_balancer(comm, slowed_mid_run, 160, early_interval=early)
        if at[:1] != [want]:
            problems.append(f"a core slowed at step 61, early_interval {early}: "
                            f"rebalanced at {at}, expected first at {want}")

    for name, feed in (("balanced", balanced), ("noisy", noisy)):
        _, at = _fed_balancer(comm, feed, 300)
        if at:
            problems.append(f"{name} ranks: rebalanced at {at}")
    assert_all_ranks(comm, problems, "early checks")


def test_early_check_settings_are_checked():
    with pytest.raises(ValueError, match="early_interval must be >= 0"):
        LoadBalancer(SerialCommunicator(), early_interval=-1)
    with pytest.raises(ValueError, match="early_checks must be >= 0"):
        LoadBalancer(SerialCommunicator(), early_checks=-2)


@pytest.mark.mpi(min_size=2)
def test_noise_is_no_imbalance_to_correct():
    """Rank 0 busy 6 % longer than the others on average: steadily, it is
    corrected (at step 21, two early checks in); when its steps alternate
    0.5 s above and below that mean (the windows' sums exactly as
    imbalanced, the steps' spread far larger), the imbalance is within its
    noise and no particle moves in 300 steps. So is a 15 % imbalance whose
    correction would cost more than it saves over the payback intervals;
    a cheap one is corrected at once."""
    comm = get_communicator()
    problems = []

    def steady(step, rank):
        return 1.06 if rank == 0 else 1.0

    def noisy(step, rank):
        return 1.06 + 0.5 * (-1) ** step if rank == 0 else 1.0

    lb, at = _fed_balancer(comm, steady, 120)
    if at[:1] != [21]:
        problems.append(f"a steady 6 % imbalance: rebalanced at {at}, expected first at 21")
    lb, at = _fed_balancer(comm, noisy, 300)
    if at:
        problems.append(f"a 6 % imbalance in noise: rebalanced at {at}")
    if not lb.last_noise > lb.last_imbalance > 0.02:
        problems.append(f"noise {lb.last_noise}, imbalance {lb.last_imbalance}")

    def large(step, rank):
        return 1.3 if rank == 0 else 1.0

    lb, at = _fed_balancer(comm, large, 120, rebalance_seconds=1e6)
    if at:
        problems.append(f"a 15 % imbalance that a rebalance does not pay: rebalanced at {at}")
    if not lb.last_imbalance > lb.threshold:
        problems.append(f"imbalance {lb.last_imbalance} not over the threshold")
    _, at = _fed_balancer(comm, large, 120)
    if at[:1] != [21]:
        problems.append(f"a 15 % imbalance, cheap to correct: rebalanced at {at}")
    assert_all_ranks(comm, problems, "noise")


@pytest.mark.mpi(min_size=2)
def test_a_slowdown_that_passes_before_a_rebalance_pays_is_waited_out():
    """Rank 0's core slowed by a tenth from step 31 (its busy seconds 1.1
    against 1.0), a rebalance costing 2.5 s: the excess lost per step is
    the busiest rank's over the mean, 0.1 (P - 1) / P s. A slowdown that
    ends at step 60 has cost less than a rebalance by then (1.45 s on 2
    ranks, 1.93 on 3) and no particle moves (the old rule, the excess
    projected over 200 steps, rebalanced at step 60 for it); one that lasts
    is corrected at the first check at which the excess lost since step 31
    has reached the rebalance's cost (step 90 on 2 ranks, 70 on 3)."""
    comm = get_communicator()
    problems = []
    cost = 2.5
    excess = 0.1 * (comm.size - 1) / comm.size

    def spell(step, rank):
        return 1.1 if rank == 0 and 31 <= step <= 60 else 1.0

    def lasting(step, rank):
        return 1.1 if rank == 0 and step >= 31 else 1.0

    lb, at = _fed_balancer(comm, spell, 200, rebalance_seconds=cost)
    if at:
        problems.append(f"a slowdown over steps 31-60: rebalanced at {at}")
    lb, at = _fed_balancer(comm, lasting, 200, rebalance_seconds=cost)
    # (the checks come every 10 steps from step 50, the first to see it;
    # its window counts from step 32: step 31 fell in the one before)
    want = next(s for s in range(50, 200, 10) if excess * (s - 31) >= cost)
    if at[:1] != [want]:
        problems.append(f"a lasting slowdown: rebalanced at {at}, expected first at {want}")
    assert_all_ranks(comm, problems, "a passing slowdown")


@pytest.mark.mpi(min_size=2)
def test_a_rebalance_the_steps_left_cannot_repay_is_not_made():
    """Rank 0 busy 10 % longer from the start, a rebalance costing 0.8 s:
    corrected at step 21 (two early checks in, 1.0-1.3 s lost by then)
    when the run's end is unknown or 100 steps away; with 5 steps left (at
    most 0.35 s to save) never. The solver hands its balancer the steps
    left to ``max_steps``."""
    comm = get_communicator()
    problems = []

    def rank0_slow(step, rank):
        return 1.1 if rank == 0 else 1.0

    for left, want in ((None, [21]), (100, [21]), (5, [])):
        lb = None

        def fed(**settings):
            return _fed_balancer(comm, rank0_slow, 60, rebalance_seconds=0.8, **settings)

        lb, at = fed(steps_left=left)
        if at[:1] != want:
            problems.append(f"{left} steps left: rebalanced at {at}, expected {want}")
    sys.path.insert(0, EXAMPLES)
    from dam_break import DamBreak2D

    out = shared_tempdir(comm, "psph-mpi-test-")
    app = DamBreak2D(fname="dam_break")
    app.setup(["-q", "--no-plot", "-d", out, "--dx", "0.04", "--max-steps", "7",
               "--disable-output"])
    app.run()
    steps_left = app.solver.load_balancer.steps_left
    if steps_left is None or steps_left() != 0:
        problems.append(f"after the last of 7 steps the balancer counts "
                        f"{steps_left() if steps_left else None} steps left")
    app.solver.set_max_steps(12)
    if steps_left is None or steps_left() != 5:
        problems.append("with 12 steps the balancer does not count 5 left")
    assert_all_ranks(comm, problems, "steps left")


@pytest.mark.mpi(min_size=2)
def test_time_sharing_a_core_is_no_work():
    """Rank 0 busy 20 % longer than the others: when it spent the extra
    seconds waiting for its core (another process shared it: its run-queue
    clock advanced by them, a sixth of the wall time) nothing moves; when it
    did not (a core slowed by the host: the same work takes longer) it is
    corrected at step 21. A run queue that every rank waits in alike (all
    ranks share their cores) hides no imbalance."""
    comm = get_communicator()
    problems = []

    def slow(step, rank):
        return 1.2 if rank == 0 else 1.0

    def shared(step, rank):
        return 0.2 if rank == 0 else 0.0

    # (time-sharing does not slow the core: its probe reads at speed)
    lb, at = _fed_balancer(comm, slow, 150, queue_of_step=shared,
                           core_of_step=lambda step, rank: 1.0)
    if at:
        problems.append(f"time-sharing rank 0's core: rebalanced at {at}")
    if comm.rank == 0 and not lb.last_queue_seconds > 1.0:
        problems.append(f"waited {lb.last_queue_seconds} s for a core in the last window")
    _, at = _fed_balancer(comm, slow, 150)
    if at[:1] != [21]:
        problems.append(f"a slowed core: rebalanced at {at}, expected first at 21")

    # Every core shared half and half with another process: each rank's
    # busy seconds double and so does the wall time, and each waits in the
    # run queue half the wall time, in its waits for the others too (a
    # waiting rank yields its core). The imbalance measured is the 20 %
    # of the work (taking the queue's seconds off the busy ones made it 50 %).
    def shared_slow(step, rank):
        return 2.4 if rank == 0 else 2.0

    def half(step, rank):
        return 1.2

    lb, at = _fed_balancer(comm, shared_slow, 11, queue_of_step=half)
    work = np.array([1.2] + [1.0] * (comm.size - 1))
    want = work.max() / work.mean() - 1.0
    if abs(lb.last_imbalance - want) > 1e-9:
        problems.append(f"every core half shared: imbalance {lb.last_imbalance}, the "
                        f"work's {want}")
    _, at = _fed_balancer(comm, shared_slow, 150, queue_of_step=half)
    if at[:1] != [21]:
        problems.append(f"a slowed core, every rank time-shared: rebalanced at {at}")
    assert_all_ranks(comm, problems, "time-sharing")


def _spin(seconds):
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def test_run_queue_clock_counts_the_wait_for_a_shared_core():
    """The run-queue clock of a thread that shares its core with a spinning
    process advances by a good part of the wall time (Linux); a balancer
    set up by this thread uses it."""
    import subprocess

    from psph.parallel.load_balance import run_queue_clock

    clock = run_queue_clock()
    if not sys.platform.startswith("linux"):
        assert clock is None or clock() >= 0
        return
    assert clock is not None, "no run-queue clock on Linux"
    lb = LoadBalancer(SerialCommunicator())
    lb.use_cost_model(lambda: {"a": np.ones(1)}, lambda weights: None)
    assert lb.queue_clock is not None
    core = min(os.sched_getaffinity(0))
    before_mask = os.sched_getaffinity(0)
    rival = subprocess.Popen([sys.executable, "-c",
                              "import os, time\n"
                              f"os.sched_setaffinity(0, {{{core}}})\n"
                              "end = time.time() + 3\n"
                              "while time.time() < end: pass\n"])
    try:
        os.sched_setaffinity(0, {core})
        time.sleep(0.3)  # (the rival pinned and spinning)
        start_wall, start_queue = time.perf_counter(), clock()
        _spin(0.6)
        wall, waited = time.perf_counter() - start_wall, clock() - start_queue
    finally:
        os.sched_setaffinity(0, before_mask)
        rival.kill()
        rival.wait()
    assert waited > 0.1 * wall, f"waited {waited:.3f} s for the core in {wall:.3f} s"


@pytest.mark.mpi(min_size=2)
def test_a_long_window_keeps_a_bounded_record_of_its_steps():
    """A window of 3000 steps (a long balance interval) keeps the busy
    seconds of its latest 1024 steps for the noise, not all of them, and
    reckons the noise of the whole window's sum from them."""
    from psph.parallel.load_balance import BUSY_STEPS_KEPT

    comm = get_communicator()
    lb = LoadBalancer(comm, interval=3000, early_interval=0, queue_clock=False)
    lb.use_cost_model(lambda: {"a": np.ones(10)}, lambda weights: None)
    problems = []
    for step in range(1, 3001):
        lb.after_step({"a": 1.0}, busy=1.0 + 0.5 * (-1) ** step)
        if step == 2999 and len(lb._busy_each) > BUSY_STEPS_KEPT:
            problems.append(f"{len(lb._busy_each)} steps kept")
    want = 1.4826 * 0.5 * np.sqrt(3000) / 3000
    if abs(lb.last_noise - want) > 1e-9:
        problems.append(f"noise {lb.last_noise}, expected {want}")
    assert_all_ranks(comm, problems, "long window")



@pytest.mark.mpi(min_size=2)
def test_a_long_window_keeps_exactly_its_latest_steps():
    """Past BUSY_STEPS_KEPT steps, each step's busy seconds take the place of
    the oldest kept: the record is the latest steps, no older one left in
    it (the first step after the check stayed while its successors went)."""
    from psph.parallel.load_balance import BUSY_STEPS_KEPT

    comm = get_communicator()
    lb = LoadBalancer(comm, interval=5000, early_interval=0, queue_clock=False)
    lb.use_cost_model(lambda: {"a": np.ones(10)}, lambda weights: None)
    last = BUSY_STEPS_KEPT + 3
    for step in range(1, last + 1):  # (the check after step 1 starts the window)
        lb.after_step({"a": 1.0}, busy=float(step))
    kept = sorted(lb._busy_each)
    want = [float(s) for s in range(last - BUSY_STEPS_KEPT + 1, last + 1)]
    assert_all_ranks(comm, [] if kept == want else [f"kept {kept[:4]} ... {kept[-2:]}"],
                     "latest steps")


def test_phase_imbalance_is_what_the_sync_points_lose():
    from psph.parallel.decomposition import phase_imbalance
    # two ranks, two phases in opposite directions: the totals (3.0 each)
    # are balanced, every sync point waits for its own slower rank
    loads = np.array([[1.0, 2.0], [2.0, 1.0]])
    assert phase_imbalance(loads) == pytest.approx(4.0 / 3.0 - 1.0)
    assert phase_imbalance(loads.sum(axis=1)) == 0.0
    assert phase_imbalance(np.array([1.0, 3.0])) == pytest.approx(0.5)
    assert phase_imbalance(np.zeros((2, 3))) == 0.0


def test_scale_phases_gives_each_phase_its_measured_seconds():
    from psph.parallel.load_balance import scale_phases
    w = {"fluid": np.array([[1.0, 2.0], [1.0, 2.0]]), "wall": np.array([[0.0, 4.0]])}
    out = scale_phases(w, np.array([4.0, 0.0]), SerialCommunicator())
    # phase 0: 2 units measured as 4 s; phase 1: no seconds, kept as it was
    np.testing.assert_allclose(out["fluid"], [[2.0, 2.0], [2.0, 2.0]])
    np.testing.assert_allclose(out["wall"], [[0.0, 4.0]])


@pytest.mark.mpi(min_size=2)
def test_opposite_phase_imbalances_are_corrected_with_phase_weights():
    """Every rank busy the same seconds a step, but rank 0 slower in the
    first phase and faster in the second by as much (the traces' case with
    Adami walls): without the phases the balancer sees nothing; with them
    it sees the phases' imbalance, rebalances with one weight column per
    phase (the model asked for the phases the passes ran in), and its
    imbalance is the phases'."""
    comm = get_communicator()
    problems = []
    for with_phases in (False, True):
        lb = LoadBalancer(comm, threshold=0.1, interval=50, persistence=2, queue_clock=False)
        asked, weights = [], []

        def model(phases=None, nphases=1, asked=asked):
            asked.append((phases, nphases))
            return {"a": np.ones((10, nphases)) if phases is not None else np.ones(10)}

        lb.use_cost_model(model, weights.append)
        for step in range(1, 40):
            first = 0.3 if comm.rank == 0 else 0.2
            phases = [first, 1.0 - first] if with_phases else None
            lb.after_step({"a": 0.9}, busy=1.0, phases=phases,
                          pass_phases={0: (0,), 1: (1,)} if with_phases else None)
            if step == 1:
                lb.rebalance_seconds = 1e-3
        if not with_phases and weights:
            problems.append(f"balanced totals rebalanced {len(weights)} times")
        if with_phases:
            if not weights:
                problems.append("opposite phases never rebalanced")
            elif weights[0]["a"].shape != (10, 2):
                problems.append(f"weights of shape {weights[0]['a'].shape}")
            if ({0: (0,), 1: (1,)}, 2) not in asked:
                problems.append(f"the model was asked {asked}")
            if not lb.last_imbalance == pytest.approx(0.1 / 1.0, rel=1e-6):
                problems.append(f"imbalance {lb.last_imbalance}")
            if lb.last_phase_loads is None or lb.last_phase_loads.shape != (comm.size, 2):
                problems.append(f"phase loads {lb.last_phase_loads}")
    assert_all_ranks(comm, problems, "phase imbalance")


@pytest.mark.mpi(min_size=2)
def test_the_communicator_times_the_work_between_collectives():
    comm = get_communicator()
    comm.start_phases()
    start = time.perf_counter()
    _spin(0.002)
    assert comm.phase() == 0
    comm.allreduce(1.0, "sum")
    assert comm.phase() == 1
    _spin(0.004)
    comm.barrier()
    end = time.perf_counter()
    phases = comm.take_phases(start, end)
    comm.phase_marks = None
    problems = []
    if len(phases) != 3 or not (phases[0] >= 0.002 and phases[1] >= 0.004 and phases[2] >= 0):
        problems.append(f"phases {phases}")
    if sum(phases) > end - start:
        problems.append(f"phases {phases} longer than the {end - start} s")
    assert_all_ranks(comm, problems, "phases")


@pytest.mark.mpi(min_size=2)
def test_a_solver_hands_the_balancer_its_phases():
    """The dam break on the ranks (Adami walls: three collectives a step)
    hands the balancer each step's phases and the passes' phases; its
    measured checks weigh them (results equal to serial: the other tests)."""
    comm = get_communicator()
    out = shared_tempdir(comm, "psph-mpi-test-")
    app = _dam_break(out, deterministic=False)
    lb = app.solver.load_balancer
    problems = []
    loads = lb.last_phase_loads
    if loads is None or loads.shape[0] != comm.size or loads.shape[1] < 3:
        problems.append(f"phase loads {loads}")
    if app.comm.phase_marks is not None:
        problems.append("the phases are still recorded after the run")
    assert_all_ranks(comm, problems, "solver phases")


def test_a_core_is_slowed_when_its_probe_is_beyond_the_tolerance():
    from psph.parallel.load_balance import core_speeds

    # a probe within the tolerance of the fastest is its own noise
    np.testing.assert_array_equal(core_speeds(np.array([1.02, 1.0, 1.01]), 0.03), 1.0)
    np.testing.assert_allclose(core_speeds(np.array([1.5, 1.0, 1.0]), 0.03), [1.5, 1, 1])
    np.testing.assert_allclose(core_speeds(np.array([2.0, 2.2]), 0.03), [1.0, 1.1])
    # a missing probe (0) slows nothing
    np.testing.assert_array_equal(core_speeds(np.array([0.0, 1.0]), 0.03), 1.0)


def test_the_core_probe_times_a_fixed_computation():
    from psph.parallel.load_balance import core_probe_seconds
    seconds = [core_probe_seconds(repeats=3) for _ in range(3)]
    assert all(0 < s < 0.05 for s in seconds)
    with pytest.raises(ValueError, match="core_tolerance must be >= 0"):
        LoadBalancer(SerialCommunicator(), core_tolerance=-0.1)
    # off by default (measured no gain); configure turns it on and off
    lb = LoadBalancer(SerialCommunicator())
    assert lb.core_probe is None
    lb.configure(core_probe=True)
    assert lb.core_probe is core_probe_seconds
    lb.configure(core_probe=False)
    assert lb.core_probe is None


@pytest.mark.mpi(min_size=2)
def test_the_cut_error_is_corrected_without_waiting_and_a_slowed_core_is_not():
    """Rank 0 busy 6 % longer than the others from the start, a rebalance
    costing 2.5 s (a quarter of a step's 10 s of window). When its core
    probe reads at speed, the imbalance is the cut's (its subdomain costs
    more than the model said: it lasts until the cut moves) and it is
    corrected at step 21, two early checks in, as soon as it repays the
    rebalance over the payback intervals. When the probe reads rank 0's
    core 6 % slower, it is a slowed core: the ski-rental rule waits until
    the excess lost has reached the rebalance's cost (step 90 or later),
    and a spell of the core's over steps 31-60 is waited out. With the
    probe of the cut's case but the cut's error under 1 % nothing moves."""
    comm = get_communicator()
    problems = []
    cost = 2.5

    def heavy(step, rank):
        return 1.06 if rank == 0 else 1.0

    def at_speed(step, rank):
        return 1.0

    lb, at = _fed_balancer(comm, heavy, 200, rebalance_seconds=cost, core_of_step=at_speed)
    if at[:1] != [21] or lb.n_cut_rebalances < 1:
        problems.append(f"the cut's error: rebalanced at {at} "
                        f"({lb.n_cut_rebalances} for the cut), expected first at 21")
    if lb.last_probes is None or not np.all(lb.last_probes == 1e-4):
        problems.append(f"probes {lb.last_probes}")
    lb, at = _fed_balancer(comm, heavy, 200, rebalance_seconds=cost)
    excess = 0.06 * (comm.size - 1) / comm.size
    if not at or at[0] < 1 + cost / excess or lb.n_cut_rebalances:
        problems.append(f"a slowed core: rebalanced at {at} ({lb.n_cut_rebalances} for "
                        f"the cut), expected the ski-rental wait (lost {excess} s a step)")

    def spell(step, rank):
        return 1.1 if rank == 0 and 31 <= step <= 60 else 1.0

    _, at = _fed_balancer(comm, spell, 200, rebalance_seconds=cost)
    if at:
        problems.append(f"a core slowed over steps 31-60: rebalanced at {at}")

    def slight(step, rank):
        return 1.015 if rank == 0 else 1.0

    _, at = _fed_balancer(comm, slight, 200, rebalance_seconds=1e-6, core_of_step=at_speed)
    if at:
        problems.append(f"a cut error under 1 %: rebalanced at {at}")
    assert_all_ranks(comm, problems, "the cut's error")


def _region_run(comm, steps, cost_of, core_of_step, interval=50, pause=0.3):
    """A real ParallelManager over a 120 x 10 lattice of fluid in [0, 2] x
    [0, 1], balanced by a model that counts particles, fed busy seconds of
    ``cost_of(x)`` per local particle (1e-4 s each) times
    ``core_of_step(step, rank)`` (the core's slowness; its probe reads the
    same), each rebalance lasting ``pause`` seconds more than it takes:
    returns the balancer, the steps it rebalanced at, the measured
    imbalances of its checks and the manager."""
    from psph.base.utils import get_particle_array
    from psph.parallel.manager import ParallelManager

    nx, ny = 120, 10
    gx, gy = np.meshgrid((np.arange(nx) + 0.5) * 2.0 / nx, (np.arange(ny) + 0.5) / ny,
                         indexing="ij")
    gid = np.arange(nx * ny)
    mine = gid % comm.size == comm.rank
    fluid = get_particle_array(name="fluid", x=gx.ravel()[mine], y=gy.ravel()[mine],
                               h=0.05, m=1.0, gid=gid[mine])
    pm = ParallelManager([fluid], dim=2, comm=comm)
    pm.distribute()
    lb = pm.balancer
    lb.configure(interval=interval)
    lb._queue_clock_setting, lb.queue_clock = False, None  # (synthetic seconds: no core shared)
    step = [0]
    lb.core_probe = lambda: 1e-4 * core_of_step(step[0], comm.rank)
    at: list[int] = []

    def rebalance(weights):
        at.append(step[0])
        time.sleep(pause)  # (what a rebalance of a large run would cost)
        pm.rebalance(weights)

    lb.use_cost_model(lambda: {"fluid": np.ones(fluid.num_real_particles)}, rebalance)
    seen = []
    for step[0] in range(1, steps + 1):
        x = fluid.x[:fluid.num_real_particles]
        busy = 1e-4 * float(np.sum(cost_of(x))) * core_of_step(step[0], comm.rank)
        checked = lb._checked_at
        lb.after_step({"fluid": busy}, busy=busy)
        if step[0] == 1 and not at:  # (what a rebalance costs, known from the start)
            lb.rebalance_seconds = pause
        if lb._checked_at != checked and step[0] > 1:
            seen.append((step[0], lb.last_imbalance))
    return lb, at, seen, pm


@pytest.mark.mpi(min_size=2)
def test_a_region_that_costs_more_is_balanced_by_feedback_and_stays_so():
    """Particles beyond x = 1.4 cost 1.5 times what the model (a count)
    says, on cores at speed: the cut's error follows the region, not a
    rank. The balancer corrects it by each rank's measured over predicted
    seconds within two early checks (a rebalance costs 0.3 s against the
    8 ms a step lost: the ski-rental rule alone would wait until step 41),
    which brings the imbalance from 13 % (2 ranks; 26 % on 3) under 5 %
    (the 3-4 % the first cut leaves is about what a rebalance costs over
    the payback intervals: a second one may or may not repay it, from
    either rule), and then it stays put: at most three rebalances in 400
    steps (no oscillation), every particle on one rank once. A rank's
    core slowed by a fifth over steps 31-60 (its probe slowed as much),
    uniform costs, is waited out: no particle moves."""
    comm = get_communicator()
    problems = []

    def region(x):
        return np.where(x > 1.4, 1.5, 1.0)

    def at_speed(step, rank):
        return 1.0

    lb, at, seen, pm = _region_run(comm, 400, region, at_speed)
    if not at or at[0] > 21 or lb.n_cut_rebalances < 1:
        problems.append(f"the region's cost: rebalanced at {at} ({lb.n_cut_rebalances} "
                        f"for the cut), expected first by step 21")
    if len(at) > 3:
        problems.append(f"rebalanced at {at}: not settled")
    late = [v for s, v in seen[-3:]]
    if max(late) > 0.05:
        problems.append(f"imbalance at the last checks: {late} (rebalanced at {at})")
    gathered = gather_particles(pm)
    if comm.rank == 0 and not np.array_equal(np.sort(gathered["fluid"].gid),
                                             np.arange(120 * 10)):
        problems.append("particles lost or doubled")

    def spell(step, rank):
        return 1.2 if rank == 0 and 31 <= step <= 60 else 1.0

    lb, at, seen, _ = _region_run(comm, 200, lambda x: np.ones_like(x), spell)
    # (the spell costs 6 ms a step: the probe keeps it from being taken as
    # the cut's error, and the ski-rental rule waits it out)
    if at:
        problems.append(f"a slowed core's spell: rebalanced at {at} "
                        f"({lb.n_cut_rebalances} for the cut)")
    assert_all_ranks(comm, problems, "a costly region")
