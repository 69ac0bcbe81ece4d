"""Exception types that scenes and every layer of psph raise.

:class:`OptionError` is a bad value of a command-line option, found by a
scene's (or a scheme's) own check in ``consume_user_options``: the run says
it as argparse says a bad option, ``PROG: error: MESSAGE``, once, with no
traceback and exit status 2 (on every rank under MPI). Any other exception
there (a scene's programming error, a numpy broadcast error) keeps its
traceback, as everywhere else.
"""

from __future__ import annotations


class OptionError(ValueError):
    """A command-line option has a value the scene cannot run with.

    Raise it in ``consume_user_options`` with a message that names the
    option, its allowed values and the value given (a :class:`ValueError`,
    so code that catches those still does).

    Examples
    --------
    >>> from psph.base.errors import OptionError
    >>> dx = -0.1
    >>> try:
    ...     if not 0 < dx <= 0.25:
    ...         raise OptionError(f"--dx must be in (0, 0.25], got {dx}")
    ... except ValueError as exc:
    ...     print(exc)
    --dx must be in (0, 0.25], got -0.1
    """
