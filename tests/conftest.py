"""Splitting the serial suite into groups that run at once.

``--shard K/N`` keeps the test modules of group ``K`` (0-based) of ``N``.
Whole modules stay together, so a module's compiled equation sets are built
by one process. The groups are balanced by each module's recorded run time
(``tests/module_times.json``, seconds; a module not in it counts as the
median), greedily: the longest module first, into the lightest group. Every
group sees the same collection, so the groups partition the suite exactly.

``PSPH_RECORD_MODULE_TIMES=<file>`` writes the run's time per module to that
file (JSON; serial runs only, groups in turn), to refresh ``module_times.json``
after the suite has changed.
"""

from __future__ import annotations

import fcntl
import json
import os
import statistics
from collections import defaultdict
from pathlib import Path

import pytest

TIMES_FILE = Path(__file__).with_name("module_times.json")


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--shard", default=None, metavar="K/N",
                     help="run only group K (0-based) of N groups of test modules, "
                          "balanced by tests/module_times.json")


def parse_shard(spec: str) -> tuple[int, int]:
    try:
        k, n = (int(part) for part in spec.split("/"))
    except ValueError:
        raise pytest.UsageError(f"--shard {spec!r}: expected K/N, for example 0/2") from None
    if n < 1 or not 0 <= k < n:
        raise pytest.UsageError(f"--shard {spec!r}: need 0 <= K < N")
    return k, n


def module_key(item: pytest.Item) -> str:
    return Path(str(item.path)).name


def balanced_groups(modules: list[str], weights: dict[str, float], n: int) -> dict[str, int]:
    """Module -> group, longest processing time first into the lightest group."""
    known = [weights[m] for m in modules if m in weights]
    default = statistics.median(known) if known else 1.0
    load = [0.0] * n
    group = {}
    for module in sorted(modules, key=lambda m: (-weights.get(m, default), m)):
        lightest = min(range(n), key=lambda g: (load[g], g))
        group[module] = lightest
        load[lightest] += weights.get(module, default)
    return group


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    spec = config.getoption("--shard")
    if not spec:
        return
    k, n = parse_shard(spec)
    weights = json.loads(TIMES_FILE.read_text()) if TIMES_FILE.exists() else {}
    group = balanced_groups(sorted({module_key(i) for i in items}), weights, n)
    keep = [i for i in items if group[module_key(i)] == k]
    dropped = [i for i in items if group[module_key(i)] != k]
    if dropped:
        config.hook.pytest_deselected(items=dropped)
    items[:] = keep


_times: dict[str, float] = defaultdict(float)


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if os.environ.get("PSPH_RECORD_MODULE_TIMES"):
        _times[Path(report.fspath).name] += report.duration


def pytest_sessionfinish(session: pytest.Session) -> None:
    out = os.environ.get("PSPH_RECORD_MODULE_TIMES")
    # The serial groups' times only: an MPI run's would overwrite a module's
    # serial time with that of its MPI tests.
    if session.config.getoption("with_mpi", default=False):
        return
    if out and _times:
        # Groups (and MPI ranks) end at their own times and update one file:
        # one at a time.
        with open(f"{out}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            previous = json.loads(Path(out).read_text()) if Path(out).exists() else {}
            previous.update({m: round(t, 1) for m, t in _times.items()})
            Path(out).write_text(json.dumps(dict(sorted(previous.items())), indent=1) + "\n")


@pytest.fixture(autouse=True)
def _psph_log_reaches_the_capture(monkeypatch: pytest.MonkeyPatch) -> None:
    """A run turns the ``psph`` logger's propagation off (its own handlers
    print its records); pytest 8 (the last for Python 3.9) captures at the
    root logger only, so a later test's ``caplog`` saw nothing of psph's
    messages. Every test starts with propagation on."""
    import logging
    monkeypatch.setattr(logging.getLogger("psph"), "propagate", True)
