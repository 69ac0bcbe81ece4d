#!/usr/bin/env bash
# Set up the environment (if needed) and run the whole test suite: ruff and
# mypy, the serial tests, then the MPI tests on 2 and on 3 ranks.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# PSPH_PYTHON=/path/to/python3.X: the suite with that Python, in a virtual
# environment of its own (.venv-3.X unless PSPH_VENV names one); see README.
if [ -n "${PSPH_PYTHON:-}" ]; then
    PSPH_PY_VERSION="$("$PSPH_PYTHON" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
    export PYTHON="$PSPH_PYTHON"
    export PSPH_VENV="${PSPH_VENV:-$ROOT/.venv-$PSPH_PY_VERSION}"
fi
source "$ROOT/scripts/env.sh"
cd "$ROOT"
source "$ROOT/scripts/pytest_step.sh"
# A per-run compile cache keeps the suite independent of the user's cache.
export PSPH_CACHE_DIR="${PSPH_CACHE_DIR:-$ROOT/build/test-cache}"
# Python's bytecode cache on, as by default (some environments turn it off):
# the suite starts hundreds of Python processes (examples, MPI ranks), each of
# which would otherwise compile psph's modules again (0.15-0.35 s each).
unset PYTHONDONTWRITEBYTECODE

if [ -z "${PSPH_PYTHON:-}" ]; then
    echo "== lint (ruff) and type check (mypy) of psph"
    ruff check psph tests examples scripts
    mypy psph
else
    echo "== Python $PSPH_PY_VERSION ($PSPH_PYTHON): lint and type check left to CI's Python"
fi
# The serial tests run in PSPH_TEST_GROUPS groups of modules at once (default:
# one per core, at most 4), balanced by tests/module_times.json. Given
# arguments (a file, -k, -x, ...), they run as one pytest command instead.
TEST_GROUPS="${PSPH_TEST_GROUPS:-$(python -c 'import os; print(min(4, len(os.sched_getaffinity(0))))')}"
if [ "$#" -gt 0 ] || [ "$TEST_GROUPS" -le 1 ]; then
    echo "== serial tests"
    run_step serial python -m pytest -q -m "not mpi" "$@"
else
    echo "== serial tests, in $TEST_GROUPS groups at once (each group's log is shown when all end)"
    LOGDIR="$(mktemp -d "${TMPDIR:-/tmp}/psph-test-logs-XXXXXX")"
    pids=()
    # Interrupted: stop every group, not only this script.
    trap 'kill "${pids[@]}" 2>/dev/null; exit 130' INT TERM
    trap 'rm -rf "$LOGDIR"' EXIT
    for ((k = 0; k < TEST_GROUPS; k++)); do
        python -m pytest -q -m "not mpi" -p no:cacheprovider --shard "$k/$TEST_GROUPS" \
            >"$LOGDIR/group$k.log" 2>&1 &
        pids+=("$!")
    done
    failed=0
    for ((k = 0; k < TEST_GROUPS; k++)); do
        status=0
        wait "${pids[$k]}" || status=$?
        echo "-- serial group $((k + 1)) of $TEST_GROUPS (exit status $status)"
        cat "$LOGDIR/group$k.log"
        # 5: this group had no tests (more groups than modules); not a failure.
        if [ "$status" -ne 0 ] && [ "$status" -ne 5 ]; then failed=1; fi
    done
    if [ "$failed" -ne 0 ]; then
        echo "psph: serial tests failed (see the groups above)" >&2
        exit 1
    fi
fi
echo "== MPI tests on 2 ranks"
run_step "MPI (2 ranks)" mpiexec -n 2 python -m pytest -q --with-mpi -m mpi -p no:cacheprovider "$@"
echo "== MPI tests on 3 ranks"
run_step "MPI (3 ranks)" mpiexec -n 3 python -m pytest -q --with-mpi -m mpi -p no:cacheprovider "$@"
