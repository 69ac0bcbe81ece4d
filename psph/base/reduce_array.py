"""Reductions over particle properties, for use inside ``Equation.reduce``.

``serial_reduce_array`` reduces this process's values; ``parallel_reduce_array``
combines a value over all MPI ranks. psph.base knows nothing of MPI: the
parallel layer installs the combining function with :func:`set_parallel_reducer`
when a run has more than one rank; otherwise ``parallel_reduce_array`` returns
its argument (the serial case).
"""

from __future__ import annotations

import contextlib
from typing import Any, Callable, Iterator

import numpy as np

_OPS: dict[str, Callable[[Any], Any]] = {
    "sum": np.sum,
    "prod": np.prod,
    "max": np.max,
    "min": np.min,
}

_parallel_reducer: Callable[[Any, str], Any] | None = None


def _check_op(op: str) -> None:
    if op not in _OPS:
        raise ValueError(f"reduce_array: unknown operation {op!r}; use one of {sorted(_OPS)}")


def serial_reduce_array(array: Any, op: str = "sum") -> float:
    """Reduce an array of values on this process with ``op``.

    Parameters
    ----------
    array
        The values, usually the real-particle part of a property
        (``dst.u[:dst.num_real_particles]``; inside ``reduce`` psph passes
        arrays whose real particles come first).
    op
        ``'sum'``, ``'prod'``, ``'max'`` or ``'min'``.

    Returns
    -------
    The reduced value; for an empty array the identity of ``op`` (0, 1,
    -inf, +inf).
    """
    _check_op(op)
    a = np.asarray(array)
    if a.size == 0:
        return {"sum": 0.0, "prod": 1.0, "max": -np.inf, "min": np.inf}[op]
    return _OPS[op](a)


def parallel_reduce_array(value: Any, op: str = "sum") -> Any:
    """Combine ``value`` (a scalar or an array, elementwise) over all ranks.

    In a serial run this returns ``value`` unchanged.
    """
    _check_op(op)
    if _parallel_reducer is None:
        return value
    return _parallel_reducer(value, op)


def set_parallel_reducer(reducer: Callable[[Any, str], Any] | None) -> None:
    """Install (or with None remove) the function that combines values over ranks.

    Called by :mod:`psph.parallel`; ``reducer(value, op)`` must be an allreduce.
    """
    global _parallel_reducer
    _parallel_reducer = reducer


@contextlib.contextmanager
def reducing_with(reducer: Callable[[Any, str], Any] | None) -> Iterator[None]:
    """Combine with ``reducer`` (None: this process's values only) inside
    the block, and with the function installed before it afterwards.

    The combining function is one per process; a solver steps with its own
    run's, so that two runs on different communicators in one process (a
    serial copy beside a 2-rank run) each reduce over their own ranks.
    """
    global _parallel_reducer
    previous = _parallel_reducer
    _parallel_reducer = reducer
    try:
        yield
    finally:
        _parallel_reducer = previous
