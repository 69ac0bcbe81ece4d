"""Helper modules PySPH's example scripts import from ``pysph.examples``,
and the user's ported PySPH examples.

psph's own example scripts are in the repository's ``examples/`` folder; this
package holds what a ported PySPH example needs from ``psph.examples``:
reference data (:mod:`~psph.examples.ghia_cavity_data`, ...) and geometry
helpers. PySPH's example scripts themselves are not part of psph.

Some PySPH examples import other examples (``from pysph.examples.dam_break_2d
import DamBreak2D``, ``pysph.examples.sphysics.beach_geometry``). After the
prefix change they import ``psph.examples.dam_break_2d``: the user ports those
examples too and names the folders that hold them in the environment variable
``PSPH_EXAMPLES_PATH`` (separated by ``os.pathsep``, as ``PYTHONPATH``). Each
folder is searched as part of this package, after psph's own modules, so
``<folder>/dam_break_2d.py`` is ``psph.examples.dam_break_2d`` and
``<folder>/sphysics/beach_geometry.py`` is
``psph.examples.sphysics.beach_geometry``. A name found nowhere is an import
error that says so (docs/porting.md).
"""

from __future__ import annotations

import importlib.abc
import os
import sys
from typing import Any

#: The environment variable naming the folders of the user's ported examples.
EXAMPLES_PATH_VARIABLE = "PSPH_EXAMPLES_PATH"


def _user_folders() -> list[str]:
    entries = os.environ.get(EXAMPLES_PATH_VARIABLE, "").split(os.pathsep)
    return [os.path.abspath(e) for e in entries if e]


for _folder in _user_folders():
    if os.path.isdir(_folder) and _folder not in __path__:
        __path__.append(_folder)


class _MissingExample(importlib.abc.MetaPathFinder):
    """Last on ``sys.meta_path``: a ``psph.examples`` module that no finder
    found is an error that tells how to make the user's ported examples
    importable."""

    def find_spec(self, fullname: str, path: Any, target: Any = None) -> None:
        if not fullname.startswith(__name__ + "."):
            return None
        where = os.environ.get(EXAMPLES_PATH_VARIABLE)
        now = f"it is {where!r}" if where else "it is not set"
        raise ModuleNotFoundError(
            f"No module named {fullname!r}: it is not a psph module and no folder on "
            f"{EXAMPLES_PATH_VARIABLE} holds it ({now}). PySPH's example scripts are not "
            f"part of psph: port the PySPH example it names (change the prefix pysph -> "
            f"psph, e.g. with scripts/port_pysph.py) and put the folder of the ported "
            f"examples on {EXAMPLES_PATH_VARIABLE} (docs/porting.md)", name=fullname)


if not any(isinstance(f, _MissingExample) for f in sys.meta_path):
    sys.meta_path.append(_MissingExample())
