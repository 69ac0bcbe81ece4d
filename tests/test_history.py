"""Tests of psph.solver.history: a scene's time history in bounded memory."""

import numpy as np
import pytest

from psph.solver.history import History


def test_below_the_bound_it_is_the_list_of_rows():
    h = History(max_rows=64)
    assert not h and len(h) == 0 and np.array(h).size == 0
    rows = [(0.1 * k, k * k, -k) for k in range(40)]
    for r in rows:
        h.append(r)
    assert h and len(h) == 40
    assert np.array_equal(np.array(h), np.array(rows, dtype=float))


def test_thinning_keeps_memory_bounded_and_rows_evenly_spread():
    h = History(max_rows=64)
    n = 10_001
    spike = 4321                       # one row with a transient
    for k in range(n):
        h.append((float(k), 100.0 if k == spike else 0.0, -float(k)))
        assert h._rows.shape[0] <= 64  # never more than max_rows rows held
    a = np.array(h)
    assert a.shape[1] == 3 and 32 <= len(a) <= 65
    t = a[:, 0]
    assert t[0] == 0 and t[-1] == n - 1          # the first and the latest row
    steps = np.diff(t[:-1])
    assert np.all(steps == steps[0]) and steps[0] == h.stride
    assert h.stride > 1 and h.appended == n
    # the spike was thinned out of the rows, but the extremes are exact
    assert spike % h.stride != 0 and a[:, 1].max() == 0.0
    assert h.maximum(1) == 100.0 and h.minimum(2) == -(n - 1)


def test_latest_row_is_kept_when_it_falls_between_kept_rows():
    h = History(max_rows=4)
    for k in range(7):
        h.append((k,))
    # full at row 4: rows 0, 2 kept, then every second one: 4, 6
    assert list(np.array(h)[:, 0]) == [0, 2, 4, 6] and len(h) == 4
    h.append((7,))                     # not one of the kept, shown as the latest
    assert list(np.array(h)[:, 0]) == [0, 2, 4, 6, 7] and len(h) == 5
    h.append((8,))                     # full again: 0, 4, then 8
    assert list(np.array(h)[:, 0]) == [0, 4, 8] and h.stride == 4


def test_bad_rows_and_bounds_are_named():
    h = History()
    h.append((1.0, 2.0))
    with pytest.raises(ValueError, match="3 values.*2 columns"):
        h.append((1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="max_rows"):
        History(max_rows=5)
    with pytest.raises(ValueError, match="nothing was recorded"):
        History().maximum(0)


@pytest.mark.parametrize("split", [0, 1, 5, 8, 9, 17, 40])
def test_a_history_restored_from_its_state_goes_on_as_the_uninterrupted_one(split):
    """(a restart continues a scene's history from its output file)"""
    rng = np.random.default_rng(split)
    rows = rng.normal(size=(57, 3))
    whole = History(max_rows=8)
    for row in rows:
        whole.append(row)
    part = History(max_rows=8)
    for row in rows[:split]:
        part.append(row)
    again = History.from_state(part.state().copy())
    for row in rows[split:]:
        again.append(row)
    assert np.array_equal(np.array(again), np.array(whole))
    assert repr(again) == repr(whole)
    for c in range(3):
        assert again.minimum(c) == whole.minimum(c) and again.maximum(c) == whole.maximum(c)
    with pytest.raises(ValueError, match="do not hold"):
        History.from_state(whole.state()[:-1])
