"""A scene's time history in bounded memory.

A validation scene records a row of diagnostics after every step. Kept as a
Python list of tuples, that costs about 100 bytes per step for ever: a
long run's memory grows with its step count. :class:`History` keeps the
rows in one float64 block of at most ``max_rows`` rows; when the block is
full it drops every second row it holds and from then on keeps one row in
two of those appended (then one in four, ...), so the kept rows stay evenly
spread over the whole run. The latest row is always kept, and each
column's smallest and largest value over *every* row appended (kept or
not) is tracked exactly, so a transient (a particle leaving the domain for
one step) is never lost to the thinning.

``numpy.array(history)`` gives the kept rows as an ``(n, columns)`` array,
so code written for a list of tuples keeps working.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np


class History:
    """Rows of numbers appended during a run, thinned to stay bounded.

    Parameters
    ----------
    max_rows
        The most rows held (an even number, at least 4). Memory is at most
        ``8 * max_rows * columns`` bytes.
    """

    def __init__(self, max_rows: int = 65536) -> None:
        if int(max_rows) != max_rows or max_rows < 4 or max_rows % 2:
            raise ValueError(f"History: max_rows must be an even integer >= 4, got {max_rows!r}")
        self.max_rows = int(max_rows)
        #: rows appended in all (kept or not)
        self.appended = 0
        #: one row in ``stride`` of those appended is kept
        self.stride = 1
        self._rows: np.ndarray | None = None
        self._kept = 0
        self._since_kept = 0
        self._last: np.ndarray | None = None
        self._min: np.ndarray | None = None
        self._max: np.ndarray | None = None

    # -- recording ---------------------------------------------------------------------
    def append(self, row: Sequence[float]) -> None:
        """Record one row (the same number of values every time)."""
        values = np.asarray(row, dtype=np.float64).reshape(-1)
        if self._rows is None:
            self._rows = np.empty((min(1024, self.max_rows), values.size))
            self._min = values.copy()
            self._max = values.copy()
        elif values.size != self._rows.shape[1]:
            raise ValueError(f"History.append: a row of {values.size} values, the history "
                             f"has {self._rows.shape[1]} columns")
        assert self._min is not None and self._max is not None
        np.fmin(self._min, values, out=self._min)
        np.fmax(self._max, values, out=self._max)
        self.appended += 1
        self._last = values
        if self._since_kept % self.stride == 0:
            self._keep(values)
        self._since_kept += 1

    def _keep(self, values: np.ndarray) -> None:
        assert self._rows is not None
        if self._kept == self._rows.shape[0]:
            if self._kept < self.max_rows:
                grown = np.empty((min(2 * self._kept, self.max_rows), self._rows.shape[1]))
                grown[:self._kept] = self._rows[:self._kept]
                self._rows = grown
            else:
                # full: keep rows 0, 2, 4, ... and halve the rate from now on
                half = self._kept // 2
                self._rows[:half] = self._rows[0:self._kept:2]
                self._kept = half
                self.stride *= 2
                self._since_kept = 0
        self._rows[self._kept] = values
        self._kept += 1

    # -- reading -----------------------------------------------------------------------
    def __len__(self) -> int:
        return self._kept + (0 if self._last_is_kept() else 1)

    def __bool__(self) -> bool:
        return self.appended > 0

    def _last_is_kept(self) -> bool:
        return self._last is None or (self._since_kept - 1) % self.stride == 0

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        if self._rows is None:
            out = np.empty((0, 0))
        else:
            out = self._rows[:self._kept]
            if not self._last_is_kept():
                assert self._last is not None
                out = np.vstack([out, self._last[None, :]])
            else:
                out = out.copy()
        return out if dtype is None else out.astype(dtype)

    def minimum(self, column: int) -> float:
        """The smallest value ever appended in ``column`` (NaNs ignored)."""
        if self._min is None:
            raise ValueError("History.minimum: nothing was recorded")
        return float(self._min[column])

    def maximum(self, column: int) -> float:
        """The largest value ever appended in ``column`` (NaNs ignored)."""
        if self._max is None:
            raise ValueError("History.maximum: nothing was recorded")
        return float(self._max[column])

    # -- a restart continues the history -------------------------------------------------
    #: the number of header values of :meth:`state`
    _HEADER = 7

    def state(self) -> np.ndarray:
        """The whole history as one float64 array (for an output file: a
        restart continues it with :meth:`from_state` exactly as the run
        would have gone on, thinning included)."""
        header = [self.max_rows, self.appended, self.stride, self._kept, self._since_kept,
                  0 if self._rows is None else self._rows.shape[1],
                  0 if self._last is None else 1]
        parts = [np.asarray(header, dtype=np.float64)]
        if self._rows is not None:
            assert self._min is not None and self._max is not None and self._last is not None
            parts += [self._min, self._max, self._last, self._rows[:self._kept].ravel()]
        return np.concatenate(parts)

    @classmethod
    def from_state(cls, state: Any) -> "History":
        """The history that :meth:`state` gave."""
        values = np.asarray(state, dtype=np.float64).reshape(-1)
        if values.size < cls._HEADER:
            raise ValueError(f"History.from_state: {values.size} values are not a history's "
                             "state")
        max_rows, appended, stride, kept, since_kept, columns, has_last = \
            (int(v) for v in values[:cls._HEADER])
        history = cls(max_rows)
        if not columns:
            return history
        body = values[cls._HEADER:]
        if body.size != (3 + kept) * columns or kept > max_rows or not has_last:
            raise ValueError(f"History.from_state: {values.size} values do not hold "
                             f"{kept} rows of {columns} columns")
        history.appended, history.stride = appended, stride
        history._kept, history._since_kept = kept, since_kept
        history._min = body[:columns].copy()
        history._max = body[columns:2 * columns].copy()
        history._last = body[2 * columns:3 * columns].copy()
        history._rows = np.empty((min(max_rows, max(1024, kept)), columns))
        history._rows[:kept] = body[3 * columns:].reshape(kept, columns)
        return history

    def __repr__(self) -> str:
        return (f"History({len(self)} rows kept of {self.appended} appended, "
                f"stride {self.stride}, max_rows {self.max_rows})")
