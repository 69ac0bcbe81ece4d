"""What ``psph plot`` draws of an output file: the axes, the particles in
view and the order they are drawn in.

A 2D file is drawn whole in its x-y plane. A 3D file is cut: only the
particles in a slab across the third axis (a *section*, one or two particle
layers thick) are drawn, in the plane of the two others (x horizontal and z
vertical by default: psph's 3D scenes have z up). Drawn whole, a 3D scene's
walls lie over its fluid in any projection (a tank's floor covers the water
seen from above, its side walls cover it seen from the side). In every view
the arrays that move (or are called ``fluid``) are drawn over those that do
not (walls), and in a projection the walls are faint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

AXES = ("x", "y", "z")


class PlotViewError(ValueError):
    """The requested view is not possible (bad axes, an empty section)."""


@dataclass
class ArrayView:
    """One array's particles in view."""

    name: str
    mask: np.ndarray  # which of the array's particles are drawn
    horizontal: np.ndarray  # their coordinates along the plot's axes
    vertical: np.ndarray
    behind: bool  # a wall: drawn under the moving arrays


@dataclass
class PlotView:
    """The axes, the section and every array's particles in view."""

    axes: tuple[str, str]
    normal: str | None  # the axis across the section (None: 2D or a projection)
    section: float | None
    thickness: float | None
    arrays: list[ArrayView]

    def describe(self) -> str:
        """What the plot shows, for its title."""
        if self.normal is None or self.section is None or self.thickness is None:
            if self.normal is not None:
                return f"all particles projected along {self.normal}"
            return ""
        return (f"section {self.normal} = {self.section:.4g} "
                f"(+-{self.thickness / 2:.3g})")


def dimension(arrays: Mapping[str, Any], parameters: Mapping[str, Any]) -> int:
    """The file's dimension: its run's ``dim``, else 3 if any z varies."""
    dim = parameters.get("dim") if parameters else None
    if isinstance(dim, (int, np.integer)) and int(dim) in (1, 2, 3):
        return int(dim)
    for pa in arrays.values():
        if pa.get_number_of_particles() and "z" in pa.properties:
            z = pa.z
            if np.ptp(z) > 0:
                return 3
    return 2


def _moves(pa: Any) -> bool:
    if "fluid" in pa.name.lower():
        return True
    for v in ("u", "v", "w"):
        if v in pa.properties and pa.get_number_of_particles() and np.any(pa.get(v) != 0):
            return True
    return False


def parse_axes(text: str) -> tuple[str, str]:
    """``"xz"`` -> ``("x", "z")``: the horizontal and vertical axes."""
    t = text.strip().lower()
    if len(t) != 2 or t[0] not in AXES or t[1] not in AXES or t[0] == t[1]:
        raise PlotViewError(f"--axes {text!r}: two different axes of x, y, z "
                            "(horizontal first), e.g. xz")
    return t[0], t[1]


def plot_view(arrays: Mapping[str, Any], parameters: Mapping[str, Any],
              axes: str | None = None, section: float | None = None,
              thickness: float | None = None) -> PlotView:
    """Choose what to draw of ``arrays`` (name -> particle array).

    Parameters
    ----------
    axes
        The plot's horizontal and vertical axes (``"xz"``); default ``"xy"``
        in 2D, ``"xz"`` in 3D.
    section
        3D: where the section crosses the third axis (default the middle of
        the particles' extent along it); not with ``thickness=inf``.
    thickness
        3D: the slab's width (default the largest smoothing length ``h`` of
        the particles, one or two layers); ``inf`` draws every particle (a
        projection, walls faint and behind).
    """
    dim = dimension(arrays, parameters)
    ax = parse_axes(axes) if axes else (("x", "z") if dim == 3 else ("x", "y"))
    live = {n: pa for n, pa in arrays.items() if pa.get_number_of_particles()}
    normal = None
    if dim == 3:
        normal = next(a for a in AXES if a not in ax)
    elif axes and "z" in ax:
        raise PlotViewError(f"--axes {axes!r}: the file is {dim}D (no z)")
    if dim != 3 and (section is not None or thickness is not None):
        raise PlotViewError(f"--section and --thickness cut a 3D file; this one is {dim}D")
    if thickness is not None and not (thickness > 0):
        raise PlotViewError(f"--thickness {thickness}: a width > 0 (inf: every particle)")
    projection = normal is None or (thickness is not None and math.isinf(thickness))
    if normal is not None and projection and section is not None:
        # (an infinite slab is everywhere: the place asked for would be
        # silently dropped from the plot and its title)
        raise PlotViewError(f"--section {section:g} with --thickness inf: the projection "
                            "draws every particle, at no section; give a finite "
                            "--thickness for a section there, or leave --section out")
    if not projection and live:
        assert normal is not None
        coords = np.concatenate([pa.get(normal) for pa in live.values()])
        lo, hi = float(coords.min()), float(coords.max())
        if section is None:
            section = 0.5 * (lo + hi)
        if thickness is None:
            hs = [float(pa.h.max()) for pa in live.values() if "h" in pa.properties]
            thickness = max(hs) if hs and max(hs) > 0 else 0.02 * (hi - lo or 1.0)
    views = []
    for name, pa in live.items():
        mask = np.ones(pa.get_number_of_particles(), dtype=bool)
        if not projection:
            assert normal is not None and section is not None and thickness is not None
            mask = np.abs(pa.get(normal) - section) <= 0.5 * thickness
        views.append(ArrayView(name, mask, pa.get(ax[0])[mask], pa.get(ax[1])[mask],
                               behind=not _moves(pa)))
    if not projection and live and not any(v.mask.any() for v in views):
        assert section is not None and thickness is not None
        raise PlotViewError(
            f"the section {normal} = {section:.4g} (+-{thickness / 2:.3g}) holds no particle "
            f"(they lie from {lo:.4g} to {hi:.4g}): --section VALUE inside, or a larger "
            "--thickness")
    views.sort(key=lambda v: not v.behind)  # walls first: under the moving arrays
    return PlotView(ax, normal, None if projection else section,
                    None if projection else thickness, views)
