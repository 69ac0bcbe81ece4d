"""The same scene on 1 and N ranks gives the same answer; restart across rank counts.

Run under ``mpiexec -n 2`` (and 3) with ``--with-mpi``. The serial reference
runs in a subprocess without MPI (``PSPH_NO_MPI=1``) on rank 0.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from example_helpers import load_example

from psph.base.read_only import CallbackWriteError, reads_only, writes_only
from psph.parallel.communicator import get_communicator
from psph.parallel.testing import assert_all_ranks, shared_tempdir
from psph.solver import io
from psph.sph.equation import Equation, Group

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLES = os.path.join(ROOT, "examples")
DAM_BREAK = os.path.join(EXAMPLES, "dam_break.py")


def serial_env():
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("PMI_", "MPI", "HYDRA", "MPIR", "OMPI_", "PMIX"))}
    env["PSPH_NO_MPI"] = "1"
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    return env


def shared_dir(comm):
    return shared_tempdir(comm, "psph-mpi-test-")


def run_serial(script, args):
    """Run ``script`` without MPI; return a list of problems (empty if it ran)."""
    proc = subprocess.run([sys.executable, script, "-q", *args],
                          env=serial_env(), capture_output=True, text=True, timeout=600)
    return [] if proc.returncode == 0 else [proc.stderr[-3000:]]


def on_root(comm, work):
    """Run ``work()`` (returning problems) on rank 0 only; fail on every rank if
    it reports any or raises, so that no rank is left waiting."""
    problems = []
    if comm.rank == 0:
        try:
            problems = list(work())
        except Exception as exc:  # reported on every rank below
            problems = [f"{type(exc).__name__}: {exc}"]
    assert_all_ranks(comm, problems, "rank 0")


def run_parallel(app_cls, args):
    app = app_cls(fname="dam_break")
    app.run(["-q", "--no-plot", *args])
    return app


def compare_by_gid(file_a, file_b, props=("x", "y", "u", "v", "rho"), rtol=1e-10):
    a = io.load(file_a)["arrays"]
    b = io.load(file_b)["arrays"]
    problems = []
    for name in a:
        pa, pb = a[name], b[name]
        if pa.get_number_of_particles() != pb.get_number_of_particles():
            problems.append(f"{name}: {pa.get_number_of_particles()} vs "
                            f"{pb.get_number_of_particles()} particles")
            continue
        ia, ib = np.argsort(pa.gid), np.argsort(pb.gid)
        if not np.array_equal(pa.gid[ia], pb.gid[ib]):
            problems.append(f"{name}: different gids")
            continue
        for p in props:
            va, vb = pa.get(p)[ia], pb.get(p)[ib]
            scale = max(np.abs(va).max(initial=0.0), 1e-300)
            err = np.abs(va - vb).max(initial=0.0) / scale
            if err > rtol:
                problems.append(f"{name}.{p}: max relative difference {err:.3e}")
    return problems


def dam_break_app():
    sys.path.insert(0, EXAMPLES)
    from dam_break import DamBreak2D
    return DamBreak2D


@pytest.mark.mpi
def test_dam_break_serial_equals_parallel():
    comm = get_communicator()
    base = shared_dir(comm)
    args = ["--max-steps", "50", "--pfreq", "25"]
    on_root(comm, lambda: run_serial(DAM_BREAK, ["--no-plot", "-d",
                                                 os.path.join(base, "serial"), *args]))
    run_parallel(dam_break_app(), ["-d", os.path.join(base, "parallel"), *args])

    def check():
        files_s = io.get_files(os.path.join(base, "serial"), "dam_break")
        files_p = io.get_files(os.path.join(base, "parallel"), "dam_break")
        names_s = [os.path.basename(f) for f in files_s]
        names_p = [os.path.basename(f) for f in files_p]
        if names_s != names_p:
            return [f"output files differ: {names_s} vs {names_p}"]
        return compare_by_gid(files_s[-1], files_p[-1])

    on_root(comm, check)


@pytest.mark.mpi
def test_dam_break_pairwise_serial_equals_parallel_to_round_off():
    """The fluid's pairs are evaluated once (loop_pair) among local particles
    and from the local side (loop) with halo copies: after 3 steps the ranks
    agree with the serial run to 1e-12 (the sums of the two runs differ in
    order where the split cuts them)."""
    comm = get_communicator()
    base = shared_dir(comm)
    args = ["--max-steps", "3", "--pfreq", "3"]
    on_root(comm, lambda: run_serial(DAM_BREAK, ["--no-plot", "-d",
                                                 os.path.join(base, "serial"), *args]))
    app = run_parallel(dam_break_app(), ["-d", os.path.join(base, "parallel"), *args])
    plan = app.solver.integrator.acceleration_eval.plan
    pairwise = [(p.dest, sl.source) for p in plan.passes for sl in p.sources if sl.symmetric]
    assert_all_ranks(comm, [] if ("fluid", "fluid") in pairwise else
                     [f"the fluid's pairs are not pairwise: {pairwise}"], "plan")

    def check():
        last = [io.get_files(os.path.join(base, d), "dam_break")[-1]
                for d in ("serial", "parallel")]
        return compare_by_gid(*last, props=("x", "y", "u", "v", "rho", "p"), rtol=1e-12)

    on_root(comm, check)


@pytest.mark.mpi
def test_restart_across_rank_counts():
    """Serial run -> restart on N ranks, and N-rank run -> restart serially;
    both end where the uninterrupted run ends."""
    comm = get_communicator()
    base = shared_dir(comm)
    args = ["--max-steps", "40", "--pfreq", "20"]
    full = os.path.join(base, "full")
    on_root(comm, lambda: run_serial(DAM_BREAK, ["--no-plot", "-d", full, *args]))
    middle = comm.bcast(io.get_files(full, "dam_break")[1] if comm.rank == 0 else None)
    # 1 rank wrote it, N ranks continue.
    run_parallel(dam_break_app(), ["-d", os.path.join(base, "restart_n"), *args,
                                   "--restart", middle])
    # N ranks write, 1 rank continues.
    run_parallel(dam_break_app(), ["-d", os.path.join(base, "parallel"), "--max-steps", "20",
                                   "--pfreq", "20"])

    def check():
        par_middle = io.get_files(os.path.join(base, "parallel"), "dam_break")[-1]
        problems = run_serial(DAM_BREAK, ["--no-plot", "-d", os.path.join(base, "restart_1"),
                                          *args, "--restart", par_middle])
        final = io.get_files(full, "dam_break")[-1]
        for d in ("restart_n", "restart_1"):
            last = io.get_files(os.path.join(base, d), "dam_break")[-1]
            if os.path.basename(last) != os.path.basename(final):
                problems.append(f"{d}: last output {last}, expected {final}")
            problems += [f"{d}: {p}" for p in compare_by_gid(final, last)]
        return problems

    on_root(comm, check)


@pytest.mark.mpi
def test_periodic_scene_serial_equals_parallel():
    """Periodic ghosts across ranks: a doubly periodic shear wave, 50 steps."""
    comm = get_communicator()
    base = shared_dir(comm)
    script = os.path.join(ROOT, "tests", "periodic_app.py")
    args = ["--max-steps", "50", "--pfreq", "50"]
    on_root(comm, lambda: run_serial(script, ["-d", os.path.join(base, "serial"), *args]))
    sys.path.insert(0, os.path.join(ROOT, "tests"))
    from periodic_app import PeriodicShear

    app = PeriodicShear(fname="periodic")
    app.run(["-q", "-d", os.path.join(base, "parallel"), *args])

    def check():
        a = io.get_files(os.path.join(base, "serial"), "periodic")[-1]
        b = io.get_files(os.path.join(base, "parallel"), "periodic")[-1]
        if not os.path.basename(a) == os.path.basename(b) == "periodic_50.hdf5":
            return [f"last outputs {a} and {b}"]
        return compare_by_gid(a, b)

    on_root(comm, check)


@pytest.mark.mpi
def test_particles_leaving_the_domain_are_removed_as_in_the_serial_run():
    """``out_of_bounds="remove"`` on N ranks: the same particles leave at
    the same steps as serially (each on its owner rank, the halos built
    anew), the rest run on equal by gid, and the counts in the output and
    the .info file are the ranks' sum. The N-rank run has a post-stage
    callback, so the removal comes after the step's domain update and the
    ranks agree on the next one only when some rank removed particles."""
    comm = get_communicator()
    base = shared_dir(comm)
    script = os.path.join(ROOT, "tests", "leaving_app.py")
    args = ["--max-steps", "60"]
    on_root(comm, lambda: run_serial(script, ["-d", os.path.join(base, "serial"), *args]))
    sys.path.insert(0, os.path.join(ROOT, "tests"))
    from leaving_app import NX, NY, LeavingBlockWithPostStage

    app = LeavingBlockWithPostStage(fname="leaving")
    app.run(["-q", "-d", os.path.join(base, "parallel"), *args])

    def check():
        problems = []
        removed = []
        for d in ("serial", "parallel"):
            files = io.get_files(os.path.join(base, d), "leaving")
            with open(os.path.join(base, d, "leaving.info")) as fh:
                info = json.load(fh)
            last = io.load(files[-1])
            n = last["arrays"]["fluid"].get_number_of_particles()
            removed.append((info.get("removed"), last["solver_data"].get("removed_fluid"), n))
        (info_s, file_s, n_s), (info_p, file_p, n_p) = removed
        if not (info_s == info_p == {"fluid": file_s} and file_s == file_p
                and 0 < file_s and n_s == n_p == NX * NY - file_s):
            problems.append(f"removed (info, file, particles left): serial {removed[0]}, "
                            f"parallel {removed[1]}")
        a, b = (io.get_files(os.path.join(base, d), "leaving")[-1]
                for d in ("serial", "parallel"))
        return problems + compare_by_gid(a, b)

    on_root(comm, check)


@pytest.mark.mpi(min_size=2)
def test_a_removal_on_one_rank_leaves_every_rank_the_same_domain_update():
    """After a post-stage callback ran the domain update, the check of
    ``out_of_bounds="remove"`` costs no second update when no rank removed
    a particle (it cost one per check), whether the ranks agree on that at
    the next flush or in the adaptive step's reduction; a particle that
    leaves on one rank only gives every rank the (collective) update
    (without that the removing rank alone ran it at the next output while
    the others wrote the file, and the run hung)."""
    comm = get_communicator()
    sys.path.insert(0, os.path.join(ROOT, "tests"))
    from leaving_app import LeavingBlockWithPostStage

    app = LeavingBlockWithPostStage(fname="leaving")
    app.run(["-q", "--disable-output", "--max-steps", "1"])
    solver = app.solver
    integ = solver._integ
    updates = []
    updater = integ.domain_updater
    integ.domain_updater = lambda: (updates.append(1), updater())
    integ.flush_domain()  # (as a post-stage callback leaves it)
    counts = {}
    solver.check_health(remove_leaving=True)
    integ.flush_domain()
    counts["no removal, flush"] = len(updates)
    solver.check_health(remove_leaving=True)
    integ.compute_time_step(solver.dt, 0.25)
    counts["agreed in the time step"] = int(not integ._agreement_due)
    integ.flush_domain()
    counts["no removal, time step, flush"] = len(updates)
    pa = solver.particles[0]
    if comm.rank == 0:
        pa.x[0] = 1.5  # out of the bounds, on this rank only
    solver.check_health(remove_leaving=True)
    integ.flush_domain()
    counts["one removal, flush"] = len(updates)
    want = {"no removal, flush": 0, "agreed in the time step": 1,
            "no removal, time step, flush": 0, "one removal, flush": 1}
    assert_all_ranks(comm, [] if counts == want else [f"domain updates {counts}"])
    assert solver.removed_totals() == {"fluid": 1}


@pytest.mark.mpi(min_size=2)
def test_solver_balances_by_model_then_by_rank_speed():
    """The first load check rebalances by the cost model (counts are not
    costs in the dam break); later, a rank that measures itself slower than
    the model predicts gets fewer particles."""
    comm = get_communicator()
    base = shared_dir(comm)
    app = dam_break_app()(fname="dam_break")
    app.setup(["-q", "--no-plot", "-d", os.path.join(base, "balance"), "--dx", "0.04",
               "--max-steps", "1", "--disable-output"])
    app.run()
    solver, pm = app.solver, app.solver.parallel_manager
    problems = []
    if pm.stats["n_rebalances"] < 1:
        problems.append("the first check did not rebalance by the model")
    ae = solver.integrator.acceleration_eval
    if any(v != 0.0 for v in ae.pass_seconds.values()):
        problems.append("the solver did not hand the step's pass times to the balancer")
    solver.integrator.flush_domain()
    ae.update_nnps()
    ae.compute(solver.t, solver.dt)
    costs = ae.particle_costs()
    model = np.array(comm.allgather(sum(float(c.sum()) for c in costs.values())))
    if model.max() / model.mean() - 1 > 0.1:
        problems.append(f"modelled loads {model} not balanced")
    # Rank 0 claims its passes took three times as long as the others'. One
    # such check is not enough (it could be a noisy spell); two in a row are.
    before = sum(pa.num_real_particles for pa in solver.particles)
    balancer = solver.load_balancer
    if balancer is not pm.balancer or not balancer.by_cost:
        problems.append("the solver does not hand its times to the manager's balancer")
    balancer.configure(interval=1)  # check at each of the next steps
    # (the run goes on: with no steps left no rebalance could repay itself)
    solver.set_max_steps(100)
    for check in range(2):
        seconds = {name: (3.0 if comm.rank == 0 else 1.0) * float(costs[name].sum())
                   for name in costs}
        balancer.after_step(seconds)
        if check == 0:
            n0 = sum(pa.num_real_particles for pa in solver.particles)
            if comm.allreduce(abs(n0 - before), "max") != 0:
                problems.append("one imbalanced check moved particles")
    after = sum(pa.num_real_particles for pa in solver.particles)
    counts = comm.allgather((before, after))
    # One rebalance moves the cut part of the way (the particles that move
    # still weigh as rank 0's): rank 0 keeps about 2/3 of its cost here.
    if not counts[0][1] < 0.9 * counts[0][0]:
        problems.append(f"the slow rank 0 kept its particles: {counts}")
    total = comm.allreduce(after, "sum")
    if total != comm.allreduce(before, "sum"):
        problems.append("particles lost or duplicated")
    assert_all_ranks(comm, problems, "solver balance")


@pytest.mark.mpi
@pytest.mark.parametrize("wall, refreshes", [("adami", 1), ("dynamic", 0)])
def test_halo_exchanges_per_step(wall, refreshes):
    """Each step of the dam break has one domain update (the halo skin's test
    and the copies' new positions in one exchange) and, with Adami walls,
    one refresh inside the evaluation: the walls' ghost velocities travel
    with their pressure and density (SetWallVelocity on local walls, the
    refresh of its velocities joined to the next, see
    psph.codegen.plan.refresh_schedule); it was two."""
    comm = get_communicator()
    base = shared_dir(comm)
    app = dam_break_app()(fname="dam_break")
    app.setup(["-q", "--no-plot", "-d", os.path.join(base, wall), "--dx", "0.04",
               "--max-steps", "2", "--disable-output", "--wall", wall])
    app.run()
    solver, pm = app.solver, app.solver.parallel_manager
    ae = solver.integrator.acceleration_eval
    calls, evaluations = [], []
    refresh_all, compute = pm.refresh_all, ae.compute
    post_refresh_all = pm.post_refresh_all
    pm.refresh_all = lambda props: (calls.append(sorted(props)), refresh_all(props))
    # (the walls' refresh is posted and completed later: see below)
    pm.post_refresh_all = lambda props: (calls.append(sorted(props)),
                                         post_refresh_all(props))[1]
    ae.compute = lambda t, dt: (evaluations.append(t), compute(t, dt))
    solver.max_steps = solver.iteration + 3
    solver.solve()
    assert_all_ranks(comm, [] if len(ae.plan.refreshes) == refreshes and evaluations and
                     len(calls) == len(evaluations) * refreshes else
                     [f"{len(calls)} refreshes in {len(evaluations)} evaluations, planned "
                      f"{ae.plan.refreshes}"])


class _RecordingRunner:
    """Stands in for the compiled Runner and records the calls of its
    methods named in ``names`` into ``events``."""

    def __init__(self, runner, names, events):
        self._runner, self._names, self._events = runner, set(names), events

    def __getattr__(self, name):
        method = getattr(self._runner, name)
        if name not in self._names:
            return method

        def recorded(*args):
            self._events.append(name)
            return method(*args)
        return recorded


def _recorded(call, name, events):
    def recorded(*args):
        events.append(name)
        return call(*args)
    return recorded


def _adami_run(base, overlap, events=None, steps=12, later=False):
    """The dam break with Adami walls on the ranks, its cut fixed by the cost
    model (--deterministic), the walls' refresh overlapped or not; with
    ``events``, the posts and waits of refreshes and the passes of the
    evaluation in order; ``later``: the overlap turned on after set-up, in a
    module compiled without it (without the split passes). Returns each
    local particle's values by gid."""
    comm = get_communicator()
    app = dam_break_app()(fname="dam_break")
    app.setup(["-q", "--no-plot", "-d", os.path.join(base, f"adami-{overlap}-{later}"),
               "--dx", "0.04", "--max-steps", str(steps), "--disable-output",
               "--deterministic", *(["--overlap-halo"] if overlap and not later else [])])
    ae = app.solver.integrator.acceleration_eval
    assert ae.overlap_refreshes is (overlap and not later)
    assert ae.split_passes is (overlap and not later)
    if later:
        ae.overlap_refreshes = overlap
    if events is not None:
        names = [p.name for gp in ae.plan.groups for p in gp.passes]
        names += [f"{n}_{part}" for n in names for part in ("pairs", "rest")]
        ae.runner = _RecordingRunner(ae.runner, names, events)
        for name in ("alltoallv_bytes", "ialltoallv_bytes", "wait_exchange"):
            setattr(comm, name, _recorded(getattr(comm, name), name, events))
    try:
        app.run()
    finally:
        for name in ("alltoallv_bytes", "ialltoallv_bytes", "wait_exchange"):
            comm.__dict__.pop(name, None)
    out = {}
    for pa in app.solver.particles:
        n = pa.num_real_particles
        order = np.argsort(pa.gid[:n])
        out[pa.name] = {p: np.asarray(pa.properties[p][:n]).reshape(n, -1)[order]
                        for p in pa.properties}
    return app, out


@pytest.mark.mpi
def test_the_walls_refresh_travels_while_the_fluids_pairs_run_bit_for_bit():
    """With Adami walls the walls' pressure, density and ghost velocities are
    refreshed on their copies inside the evaluation, after the walls' passes
    and before the fluid's rates read them. The refresh is posted there and
    completed only between the fluid's pairwise loop over itself (which reads
    no wall) and its loop over the walls: the plan's overlaps, with
    ``--overlap-halo``. Every rank's
    particles come out bit for bit those of the refresh made where it is
    posted (each particle's sums in the same order), on 2 and 3 ranks."""
    comm = get_communicator()
    base = shared_dir(comm)
    events = []
    app, overlapped = _adami_run(base, True, events)
    _, blocking = _adami_run(base, False)
    plan = app.solver.integrator.acceleration_eval.plan
    problems = []
    if len(plan.overlaps) != 1 or not list(plan.overlaps.values())[0][1]:
        problems.append(f"the plan overlaps {plan.overlaps}")
    (posted_after, (split, _)), = plan.overlaps.items()
    # per evaluation: the refresh posted after the walls' last pass, the
    # fluid's pairs, the wait, the fluid's loop over the walls
    want = [f"pass_{posted_after}", "ialltoallv_bytes", f"pass_{split}_pairs",
            "wait_exchange", f"pass_{split}_rest"]
    found = [e for e in events if e in want or e == f"pass_{split}"]
    evaluations = found.count(f"pass_{posted_after}")
    if evaluations < 12 or found != want * evaluations:
        problems.append(f"{evaluations} evaluations, calls {found[:12]}")
    for name, props in blocking.items():
        for prop, values in props.items():
            if not np.array_equal(values, overlapped[name][prop]):
                problems.append(f"{name}.{prop} differs from the refresh made where posted")
    assert_all_ranks(comm, problems, "overlapped refresh")


@pytest.mark.mpi
def test_an_overlap_turned_on_without_the_split_passes_completes_before_the_pass():
    """A module compiled without --overlap-halo has no split passes (they
    are compiled only for it); the overlap turned on later completes the
    walls' refresh before the fluid's whole pass instead, bit for bit."""
    comm = get_communicator()
    base = shared_dir(comm)
    events = []
    app, late = _adami_run(base, True, events, later=True)
    _, blocking = _adami_run(base, False)
    plan = app.solver.integrator.acceleration_eval.plan
    (posted_after, (split, _)), = plan.overlaps.items()
    problems = []
    if hasattr(app.solver.integrator.acceleration_eval.runner._runner, f"pass_{split}_pairs"):
        problems.append("the module has the split passes")
    want = [f"pass_{posted_after}", "ialltoallv_bytes", "wait_exchange", f"pass_{split}"]
    found = [e for e in events if e in want]
    evaluations = found.count(f"pass_{posted_after}")
    if evaluations < 12 or found != want * evaluations:
        problems.append(f"{evaluations} evaluations, calls {found[:12]}")
    for name, props in blocking.items():
        for prop, values in props.items():
            if not np.array_equal(values, late[name][prop]):
                problems.append(f"{name}.{prop} differs from the refresh made where posted")
    assert_all_ranks(comm, problems, "overlap without the split passes")


@pytest.mark.mpi
def test_a_rank_failing_while_the_walls_refresh_travels_ends_the_job():
    """A rank that raises between posting the walls' refresh and waiting for
    it (in the fluid's pairwise loop) ends the whole job with its message;
    the other ranks do not hang in their wait."""
    comm = get_communicator()
    base = shared_dir(comm)
    script = os.path.join(base, "fails_in_pairs.py")
    if comm.rank == 0:
        with open(script, "w") as fh:
            fh.write(
                "import sys\n"
                f"sys.path.insert(0, {EXAMPLES!r})\n"
                "from dam_break import DamBreak2D\n"
                "from psph.parallel import get_communicator\n"
                "class Broken:\n"
                "    def __init__(self, runner, name):\n"
                "        self._runner, self._name = runner, name\n"
                "    def __getattr__(self, name):\n"
                "        if name != self._name:\n"
                "            return getattr(self._runner, name)\n"
                "        def broken(t, dt):\n"
                "            raise RuntimeError('broken pairs on purpose')\n"
                "        return broken\n"
                "class Fails(DamBreak2D):\n"
                "    def pre_step(self, solver):\n"
                "        ae = solver.integrator.acceleration_eval\n"
                "        if get_communicator().rank == 1 and solver.iteration == 3:\n"
                "            (_, (split, _)), = ae.plan.overlaps.items()\n"
                "            ae.runner = Broken(ae.runner, f'pass_{split}_pairs')\n"
                f"Fails(fname='fails').run(['-q', '--no-plot', '-d', {base!r}, '--dx', "
                "'0.05', '--max-steps', '10', '--disable-output', '--overlap-halo'])\n")
    comm.barrier()
    problems = []
    if comm.rank == 0:
        env = serial_env()
        env.pop("PSPH_NO_MPI")
        mpiexec = os.path.join(os.path.dirname(sys.executable), "mpiexec")
        try:
            proc = subprocess.run([mpiexec, "-n", "2", sys.executable, script],
                                  capture_output=True, text=True, timeout=240, env=env)
            out = proc.stdout + proc.stderr
            if proc.returncode == 0 or "psph: rank 1 of 2 failed: RuntimeError: broken " \
                    "pairs on purpose" not in out:
                problems.append(f"exit {proc.returncode}: {out[-3000:]}")
        except subprocess.TimeoutExpired:
            problems.append("the job hung")
    assert_all_ranks(comm, problems, "a failure while the refresh travels")


def _copies_after_each_update(wall, steps=6, callback=None, app=None, post_step=None):
    """Run the dam break (or ``app``, set up) on the ranks and, after each
    domain update that kept the halos, compare every copy's halo properties
    with what a refresh of every one of them gives: problems, and the
    properties the updates carried per array."""
    comm = get_communicator()
    base = shared_dir(comm)
    if app is None:
        app = dam_break_app()(fname="dam_break")
        app.setup(["-q", "--no-plot", "-d", os.path.join(base, wall), "--dx", "0.04",
                   "--max-steps", "2", "--disable-output", "--wall", wall])
    app.run()
    solver, pm = app.solver, app.solver.parallel_manager
    if callback is not None:
        solver.add_pre_step_callback(callback)
    if post_step is not None:
        solver.add_post_step_callback(post_step)
    problems, carried, still = [], {}, set()
    update = pm.update

    def checked_update():
        rebuilds, first = pm.n_rebuilds, pm._refresh_everything
        items = pm._update_items()
        if pm._built is not None:
            # the skin's flags with the arrays no step moves taken once after
            # the build: those of a scan of every array
            flags, _ = pm._skin_flags()
            changing, pm._changing = pm._changing, None
            every, _ = pm._skin_flags()
            pm._changing = changing
            if not np.array_equal(flags, every):
                problems.append(f"skin flags {flags} against {every}")
            still.update(pa.name for pa in solver.particles if not pm._moves(pa))
        update()
        if pm.n_rebuilds != rebuilds:
            return
        if not first:  # (the first after the run's start carries everything)
            for pa, props in items:
                carried.setdefault(pa.name, set()).update(props)
        full = pm._refresh_items()
        before = {pa.name: {p: pa.properties[p][pa.num_real_particles:].copy()
                            for p in props} for pa, props in full}
        pm.halo.refresh_many(full)
        for pa, props in full:
            for p in props:
                now = pa.properties[p][pa.num_real_particles:]
                if not np.array_equal(now, before[pa.name][p]):
                    problems.append(f"{pa.name}.{p} on the copies after update "
                                    f"{pm.n_updates}")

    pm.update = checked_update
    solver.integrator.domain_updater = checked_update
    solver.max_steps = solver.iteration + steps
    solver.solve()
    return problems, carried, still


@pytest.mark.mpi
@pytest.mark.parametrize("wall, carried", [
    ("dynamic", {"fluid": {"rho", "u", "v", "x", "y"}, "boundary": {"rho"}}),
    ("adami", {"fluid": {"rho", "u", "v", "w", "x", "y"},
               "boundary": {"p", "rho", "ug", "vg", "wg"}})])
def test_a_domain_update_carries_what_a_step_left_stale_and_the_copies_equal_their_originals(
        wall, carried):
    """The update's refresh carries only the halo properties a step can leave
    stale on the copies (not h, m, which no pass writes, nor p and cs, which
    the equation of state computes on the copies too); after it every copy
    holds, bit for bit, what a refresh of every halo property gives. The
    skin test scans the arrays a step moves (not the walls) and gives the
    flags of a scan of every array."""
    problems, seen, still = _copies_after_each_update(wall)
    comm = get_communicator()
    if still != {"boundary"}:
        problems.append(f"the skin test skipped {still}, expected the walls")
    if not seen:
        problems.append("no update kept the halos")
    elif seen != carried:
        problems.append(f"the updates carried {seen}, expected {carried}")
    assert_all_ranks(comm, problems)


@pytest.mark.mpi
def test_a_users_callback_makes_every_domain_update_refresh_everything():
    """A pre-step callback may change what no pass writes (here the fluid's
    m): every update then carries every halo property, and the copies get
    it (a cut update would leave their m stale); the skin test scans every
    array."""
    def heavier(solver):
        for pa in solver.particles:
            if pa.name == "fluid":
                pa.properties["m"][:pa.num_real_particles] *= 1.0 + 1e-9
    problems, seen, still = _copies_after_each_update("dynamic", callback=heavier)
    if still:
        problems.append(f"the skin test skipped {still}")
    if "m" not in seen.get("fluid", set()) or "h" not in seen.get("fluid", set()):
        problems.append(f"the updates carried {seen}")
    assert_all_ranks(get_communicator(), problems)


def _max_density(solver):
    """A history recorder's read: the largest fluid density over the ranks."""
    fluid = next(pa for pa in solver.particles if pa.name == "fluid")
    n = fluid.num_real_particles
    return get_communicator().allreduce(float(np.max(fluid.rho[:n], initial=0.0)), "max")


@pytest.mark.mpi
@pytest.mark.parametrize("where", ["pre", "post"])
def test_a_callback_declared_read_only_keeps_the_cut_refresh_and_the_copies_equal_their_originals(
        where):
    """A history recorder declared read-only (@reads_only), before or after
    the step, leaves the domain updates cut to what a step leaves stale
    (the carried sets of a run without callbacks), and after every update
    the copies equal a refresh of every halo property bit for bit."""
    history = []

    @reads_only
    def recorder(solver):
        history.append((solver.t, _max_density(solver)))

    problems, seen, still = _copies_after_each_update(
        "dynamic", **({"callback": recorder} if where == "pre" else {"post_step": recorder}))
    expected = {"fluid": {"rho", "u", "v", "x", "y"}, "boundary": {"rho"}}
    if seen != expected:
        problems.append(f"the updates carried {seen}, expected {expected}")
    if still != {"boundary"}:
        problems.append(f"the skin test skipped {still}, expected the walls")
    if len(history) != 6:
        problems.append(f"the recorder ran {len(history)} times in 6 steps")
    assert_all_ranks(get_communicator(), problems)


@pytest.mark.mpi
def test_a_callback_declaring_what_it_writes_has_those_properties_refreshed():
    """A post-step callback declared to write the fluid's m (and nothing
    else, @writes_only) makes every update carry m too (not h: nothing
    writes it), and the copies get it: they equal a full refresh after
    every update."""
    @writes_only(fluid=["m"])
    def heavier(solver):
        for pa in solver.particles:
            if pa.name == "fluid":
                pa.properties["m"][:pa.num_real_particles] *= 1.0 + 1e-9

    problems, seen, still = _copies_after_each_update("dynamic", post_step=heavier)
    expected = {"fluid": {"m", "rho", "u", "v", "x", "y"}, "boundary": {"rho"}}
    if seen != expected:
        problems.append(f"the updates carried {seen}, expected {expected}")
    assert_all_ranks(get_communicator(), problems)


@pytest.mark.mpi
def test_ranks_whose_callbacks_declare_different_writes_all_refresh_everything():
    """Rank 0's post-step callback declares it writes the fluid's m, the
    others' that they only read: the ranks agree on refreshing every halo
    property (a cut that differed between ranks would mismatch the
    messages), and the copies equal a full refresh."""
    def heavier(solver):
        if get_communicator().rank == 0:
            for pa in solver.particles:
                if pa.name == "fluid":
                    pa.properties["m"][:pa.num_real_particles] *= 1.0 + 1e-9

    declared = writes_only(fluid=["m"])(heavier) if get_communicator().rank == 0 else \
        reads_only(lambda solver: None)
    problems, seen, still = _copies_after_each_update("dynamic", post_step=declared)
    if still or "h" not in seen.get("fluid", set()):
        problems.append(f"the updates carried {seen}, the skin test skipped {still}")
    assert_all_ranks(get_communicator(), problems)


@pytest.mark.mpi
def test_a_scenes_recorder_and_probes_keep_the_cut_refresh():
    """The Lobovsky dam break records its history every step (its
    ``record``, @reads_only) and samples pressure probes (psph's
    ProbeRecorder): its domain updates stay cut, and the copies equal a
    full refresh after every update."""
    comm = get_communicator()
    base = shared_dir(comm)
    app = load_example("dam_break_lobovsky").DamBreakLobovsky(fname="lobovsky")
    app.setup(["-q", "--no-plot", "-d", os.path.join(base, "lobovsky"), "--dx", "0.03",
               "--max-steps", "2", "--disable-output"])
    problems, seen, _ = _copies_after_each_update("dynamic", app=app)
    solver = app.solver
    names = [getattr(cb, "__qualname__", repr(cb)) for cb in solver.post_step_callbacks]
    if not any("record" in n for n in names) or not any("after_step" in n for n in names):
        problems.append(f"post-step callbacks {names}: the recorder or the probes missing")
    if solver.parallel_manager._stale is None:
        problems.append("the domain updates were not cut")
    if not seen or any({"h", "m"} & props for props in seen.values()):
        problems.append(f"the updates carried {seen}")
    if len(app.history) < 8:
        problems.append(f"{len(app.history)} history rows after 8 steps")
    assert_all_ranks(comm, problems)


@pytest.mark.mpi
def test_a_callback_declared_read_only_that_writes_is_refused_naming_it_and_the_array():
    """A post-step callback declared read-only that writes the fluid's u
    stops the run on every rank with an error naming the callback, the
    array and the property; the particles are writable again afterwards."""
    comm = get_communicator()
    base = shared_dir(comm)
    app = dam_break_app()(fname="dam_break")
    app.setup(["-q", "--no-plot", "-d", os.path.join(base, "refused"), "--dx", "0.04",
               "--max-steps", "2", "--disable-output"])

    @reads_only
    def sneaky_damping(solver):
        fluid = solver.particles[0]
        fluid.u[:] *= 0.5

    app.solver.add_post_step_callback(sneaky_damping)
    problems = []
    try:
        app.run()
        problems.append("the run was not stopped")
    except CallbackWriteError as exc:
        text = str(exc)
        for part in ("sneaky_damping", "property 'u' of particle array 'fluid'",
                     "@reads_only", "fluid.u[:] *= 0.5"):
            if part not in text:
                problems.append(f"{part!r} not in the message: {text}")
    locked = [f"{pa.name}.{p}" for pa in app.solver.particles
              for p, a in list(pa.properties.items()) + list(pa.constants.items())
              if not a.flags.writeable]
    if locked:
        problems.append(f"left read-only: {locked}")
    assert_all_ranks(comm, problems)


class ReadsQ2(Equation):
    """A neighbour sum of ``s_q2``, before ``q2`` is computed again."""

    def initialize(self, d_idx, d_s):
        d_s[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_s, s_q2, WIJ):
        d_s[d_idx] += s_q2[s_idx] * WIJ


class RFromY(Equation):
    def loop(self, d_idx, d_r, d_y):
        d_r[d_idx] = d_y[d_idx]


class Q2FromR(Equation):
    def loop(self, d_idx, d_q2, d_r):
        d_q2[d_idx] = 2.0 * d_r[d_idx]


@pytest.mark.mpi
def test_what_a_copy_computes_from_its_shifted_coordinates_reaches_the_next_step_right():
    """Doubly periodic: r = y on every particle (real=False: a periodic copy's
    r is its shifted y), then q2 = 2 r (real=False), read by a neighbour sum
    at the start of the next evaluation. q2 differs on a periodic copy as r
    does, so the update must carry it: it was left out (only r, read from y,
    counted) and the copies' q2 after an update were not their originals'."""
    sys.path.insert(0, os.path.join(ROOT, "tests"))
    from periodic_app import PeriodicShear

    class Chained(PeriodicShear):
        def create_particles(self):
            arrays = super().create_particles()
            for name in ("r", "q2", "s"):
                arrays[0].add_property(name)
            return arrays

        def create_equations(self):
            return [Group([ReadsQ2("fluid", ["fluid"])]), *super().create_equations(),
                    Group([RFromY("fluid", None)], real=False),
                    Group([Q2FromR("fluid", None)], real=False)]

    comm = get_communicator()
    app = Chained(fname="chained")
    app.setup(["-q", "-d", os.path.join(shared_dir(comm), "chained"), "--nx", "12",
               "--max-steps", "2", "--disable-output"])
    problems, seen, _ = _copies_after_each_update("periodic", app=app)
    if not seen:
        problems.append("no update kept the halos")
    elif not {"r", "q2"} <= seen.get("fluid", set()):
        problems.append(f"the updates carried {seen}")
    assert_all_ranks(comm, problems)


class AddsToNeighbours(Equation):
    """A loop that adds to its neighbours' ``arho`` (a scatter: right in one
    serial thread only)."""

    def loop(self, d_idx, s_idx, s_arho, d_m, WIJ):
        s_arho[s_idx] += d_m[d_idx] * WIJ


@pytest.mark.mpi(min_size=2)
def test_a_loop_that_writes_its_neighbours_is_an_error_on_several_ranks(tmp_path_factory,
                                                                       capsys):
    """On several ranks a loop's write to a neighbour lands on another
    rank's particle's copy and is lost: the run would differ from a serial
    one, so it stops at set-up, on every rank, naming the equation, the file
    and the line (serially it is a warning); said once, by rank 0 (the
    ranks agree on the solver's set-up errors), every rank leaving with
    status 1."""
    import contextlib

    sys.path.insert(0, os.path.join(ROOT, "tests"))
    from periodic_app import PeriodicShear

    from psph.codegen.plan import NeighbourWriteWarning
    from psph.parallel.guard import CollectiveExit

    class Scattering(PeriodicShear):
        def create_equations(self):
            return [*super().create_equations(),
                    Group([AddsToNeighbours("fluid", ["fluid"])])]

    comm = get_communicator()
    out = comm.bcast(str(tmp_path_factory.mktemp("scatter")) if comm.rank == 0 else None)
    line = AddsToNeighbours.loop.__code__.co_firstlineno + 1
    with pytest.warns(NeighbourWriteWarning) if comm.rank == 0 else \
            contextlib.nullcontext():
        with pytest.raises(CollectiveExit) as err:
            Scattering(fname="scatter").run(["--nx", "12", "--max-steps", "2", "-q",
                                             "--disable-output", "-d", out])
    assert err.value.code == 1
    said = capsys.readouterr().err
    if comm.rank == 0:
        assert (f"psph: the run could not start on all {comm.size} ranks: "
                f"CodeGenerationError: on {comm.size} MPI ranks: AddsToNeighbours.loop "
                f"({__file__}, line {line}): writes s_arho[s_idx], a property of the "
                "neighbour") in said, said
    else:
        assert "CodeGenerationError" not in said, said


@pytest.mark.mpi
def test_dam_break_with_the_cut_error_rule_equals_serial():
    """``--balance-cut-error`` reaches the balancer (its core probe on; off
    without the option) and a run that balances with it, checks every 5
    steps so that its checks and any rebalance fall inside the run, gives
    the serial run's particles by gid."""
    comm = get_communicator()
    base = shared_dir(comm)
    args = ["--max-steps", "40", "--pfreq", "40"]
    on_root(comm, lambda: run_serial(DAM_BREAK, ["--no-plot", "-d",
                                                 os.path.join(base, "serial"), *args]))
    app = run_parallel(dam_break_app(), ["-d", os.path.join(base, "parallel"), *args,
                                         "--balance-cut-error", "--balance-interval", "5"])
    lb = app.solver.load_balancer
    problems = []
    if lb.core_probe is None or lb.last_probes is None or lb.last_probes.size != comm.size:
        problems.append(f"the probe did not run: {lb.core_probe}, {lb.last_probes}")
    plain = dam_break_app()(fname="dam_break")
    plain.setup(["-q", "--no-plot", "-d", os.path.join(base, "plain"), "--max-steps", "1",
                 "--disable-output"])
    if plain.solver.load_balancer.core_probe is not None:
        problems.append("the probe is on without the option")
    assert_all_ranks(comm, problems, "the option")

    def check():
        last = [io.get_files(os.path.join(base, d), "dam_break")[-1]
                for d in ("serial", "parallel")]
        return compare_by_gid(*last)

    on_root(comm, check)
