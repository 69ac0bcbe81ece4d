"""scripts/trace_steps.py: the per-step, per-rank record behind the 2-rank
figures of docs/performance.md (run serially here; under MPI it is the
same record per rank)."""

import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "scripts"))

import trace_steps  # noqa: E402


def test_every_step_is_recorded_and_summarised(tmp_path):
    example = os.path.join(os.path.dirname(HERE), "examples", "dam_break.py")
    record = trace_steps.trace(example, ["-q", "--no-plot", "-d", str(tmp_path), "--dx",
                                         "0.1", "--max-steps", "12", "--disable-output"])
    assert record is not None and record["size"] == 1
    (rank,) = record["ranks"]
    steps = trace_steps.per_step(rank)
    assert len(steps["wall"]) == 12 == rank["nsteps"]
    # one rank: no waits; the passes are part of the busy time
    np.testing.assert_array_equal(steps["wait"], 0.0)
    assert np.all(steps["busy"] > 0) and np.all(steps["passes"] > 0)
    assert np.all(steps["passes"] <= steps["busy"])
    assert np.all(steps["reference"] > 0) and np.all(steps["cpu"] >= 0)
    (window,) = trace_steps.windows(record, window=100)
    assert window["steps"] == (1, 12) and window["busy_imbalance"] == 0.0
    text = trace_steps.summarise(record, window=6)
    assert text.startswith("steps    1-   6:") and "steps    7-  12:" in text


def test_the_cost_models_time_is_no_part_of_any_step(tmp_path, monkeypatch):
    """The cost model, run every few steps between two steps, is taken out
    of both (it fell into the step before it)."""
    import time

    from psph.solver.solver import Solver

    costs = Solver._particle_costs

    # longer than any step of this scene can take on a loaded machine: a
    # step that held the model's time would show it
    pause = 0.5

    def slow(self):
        time.sleep(pause)
        return costs(self)

    monkeypatch.setattr(Solver, "_particle_costs", slow)
    example = os.path.join(os.path.dirname(HERE), "examples", "dam_break.py")
    record = trace_steps.trace(example, ["-q", "--no-plot", "-d", str(tmp_path), "--dx",
                                         "0.1", "--max-steps", "8", "--disable-output"],
                               model_every=4)
    (rank,) = record["ranks"]
    steps = trace_steps.per_step(rank)
    assert len(record["ranks"][0]["model"]) == 3  # before steps 1, 5 and after 8
    assert rank["model_seconds"] >= 3 * pause
    assert steps["wall"].max() < pause and steps["cpu"].max() < pause
