"""Dam-break geometries, with the names PySPH's examples import from
``pysph.examples._db_geometry``.

Axes as in PySPH's 3D dam breaks: x along the tank, y across it (centred on
0), z up. Lattice points are ``start + i * dx`` (as ``numpy.mgrid`` makes
them, so that points meant to lie on a wall are exactly on it).

PySPH's ``DamBreak2DGeometry`` (hexagonally packed 2D walls) is not here: no
in-scope PySPH example uses it; :mod:`psph.tools.geometry` has the 2D tank
and block helpers.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..base.particle_array import ParticleArray
from ..base.utils import get_particle_array_wcsph
from ..tools.geometry import check_point_count, check_spacing

__all__ = ["create_2D_tank", "create_2D_filled_region", "create_obstacle",
           "DamBreak3DGeometry"]


def _steps(lo: float, hi: float, dx: float) -> float:
    """``len(np.arange(lo, hi, dx))`` without making it (inf if not finite)."""
    n = (hi - lo) / dx
    return float(max(0, math.ceil(n))) if math.isfinite(n) else math.inf


def _axis(lo: float, hi: float, dx: float) -> np.ndarray:
    """``lo, lo + dx, ...`` below ``hi`` (each ``lo + i*dx``, as mgrid)."""
    return lo + dx * np.arange(len(np.arange(lo, hi, dx)))


def create_2D_tank(x1: float, y1: float, x2: float, y2: float, dx: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """One layer of an open rectangular tank: the left wall at ``x1`` and
    the right wall at ``x2`` from ``y1`` to ``y2``, and the bottom at ``y1``
    between them (points in that order: left, bottom, right)."""
    check_spacing("create_2D_tank", dx)
    check_point_count("create_2D_tank", dx, 2.0 * _steps(y1, y2 + dx / 2, dx) +
                      _steps(x1 + dx, x2 - dx + dx / 2, dx))
    ys = np.arange(y1, y2 + dx / 2, dx)
    xb = np.arange(x1 + dx, x2 - dx + dx / 2, dx)
    x = np.concatenate([np.full(ys.size, x1), xb, np.full(ys.size, x2)])
    y = np.concatenate([ys, np.full(xb.size, y1), ys])
    return x, y


def create_2D_filled_region(x1: float, y1: float, x2: float, y2: float, dx: float
                            ) -> tuple[np.ndarray, np.ndarray]:
    """The lattice points of the rectangle ``[x1, x2] x [y1, y2]`` (x
    outer, y inner), flattened."""
    check_spacing("create_2D_filled_region", dx)
    check_point_count("create_2D_filled_region", dx, _steps(x1, x2 + dx / 2, dx) *
                      _steps(y1, y2 + dx / 2, dx))
    xs = _axis(x1, x2 + dx / 2, dx)
    ys = _axis(y1, y2 + dx / 2, dx)
    x, y = np.meshgrid(xs, ys, indexing="ij")
    return x.ravel(), y.ravel()


def create_obstacle(x1: float, x2: float, height: float, dx: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Two staggered columns of an obstacle wall of ``height`` at ``x1``:
    one at ``x1`` from ``dx/2``, one at ``x1 - dx/2`` from ``dx`` (``x2`` is
    accepted for PySPH's signature; PySPH leaves the right side out too)."""
    eps = 1e-6
    check_spacing("create_obstacle", dx)
    check_point_count("create_obstacle", dx, _steps(dx / 2.0, height + eps, dx) +
                      _steps(dx, height + dx / 2.0 + eps, dx))
    y_in = np.arange(dx / 2.0, height + eps, dx)
    y_out = np.arange(dx, height + dx / 2.0 + eps, dx)
    x = np.concatenate([np.full(y_in.size, x1), np.full(y_out.size, x1 - dx / 2.0)])
    return x, np.concatenate([y_in, y_out])


class DamBreak3DGeometry:
    """A 3D dam break: a column of fluid at one end of a tank whose floor and
    four walls are ``nboundary_layers`` of particles, with an optional box
    obstacle on the floor (PySPH's test case of Kleefsman et al. 2005 by
    default).

    All particles come from one lattice of spacing ``dx`` over the tank and
    its walls: fluid where ``0 < x <= fluid_column_length``, ``|y| <
    width/2`` and ``0 < z <= fluid_column_height``; obstacle where ``|x -
    obstacle_center_x| <= obstacle_length/2``, ``|y - obstacle_center_y| <=
    obstacle_width/2`` and ``0 < z <= obstacle_height``; walls where ``|y| >=
    width/2``, ``x >= container_length``, ``x <= 0`` or ``z <= 0``. Every
    array gets the WCSPH properties, ``m = rho0 dx^3``, ``h = hdx dx`` and
    ``rho = rho0``.
    """

    def __init__(self, container_height: float = 1.0, container_width: float = 1.0,
                 container_length: float = 3.22, fluid_column_height: float = 0.55,
                 fluid_column_width: float = 1.0, fluid_column_length: float = 1.228,
                 obstacle_center_x: float = 2.5, obstacle_center_y: float = 0.0,
                 obstacle_length: float = 0.16, obstacle_height: float = 0.161,
                 obstacle_width: float = 0.4, nboundary_layers: int = 5,
                 with_obstacle: bool = True, dx: float = 0.02, hdx: float = 1.2,
                 rho0: float = 1000.0) -> None:
        self.container_height = container_height
        self.container_width = container_width
        self.container_length = container_length
        self.fluid_column_height = fluid_column_height
        self.fluid_column_width = fluid_column_width
        self.fluid_column_length = fluid_column_length
        self.obstacle_center_x = obstacle_center_x
        self.obstacle_center_y = obstacle_center_y
        self.obstacle_length = obstacle_length
        self.obstacle_height = obstacle_height
        self.obstacle_width = obstacle_width
        self.nboundary_layers = nboundary_layers
        self.with_obstacle = with_obstacle
        self.dx = dx
        self.hdx = hdx
        self.rho0 = rho0

    def get_max_speed(self, g: float = 9.81) -> float:
        """The free-fall speed from the column's height, :math:`\\sqrt{2 g H}`."""
        return float(np.sqrt(2.0 * g * self.fluid_column_height))

    def create_particles(self, **kwargs: Any) -> list[ParticleArray]:
        """``[fluid, boundary, obstacle]`` (``[fluid, boundary]`` without the
        obstacle)."""
        dx = self.dx
        func = "DamBreak3DGeometry.create_particles"
        check_spacing(func, dx)
        ghost = self.nboundary_layers * dx
        half = 0.5 * self.container_width
        eps = 0.1 * dx
        spans = [(-ghost, self.container_length + ghost + eps),
                 (-half - ghost, half + ghost + eps),
                 (-ghost, self.container_height + ghost + eps)]
        check_point_count(func, dx, float(np.prod([_steps(lo, hi, dx) for lo, hi in spans])))
        axes = [_axis(lo, hi, dx) for lo, hi in spans]
        x, y, z = (a.ravel() for a in np.meshgrid(*axes, indexing="ij"))
        fluid = ((0 < x) & (x <= self.fluid_column_length) & (-half < y) & (y < half) &
                 (0 < z) & (z <= self.fluid_column_height))
        ocx, ocy = self.obstacle_center_x, self.obstacle_center_y
        obl2, obw2 = 0.5 * self.obstacle_length, 0.5 * self.obstacle_width
        obstacle = ((ocx - obl2 <= x) & (x <= ocx + obl2) & (ocy - obw2 <= y) &
                    (y <= ocy + obw2) & (0 < z) & (z <= self.obstacle_height))
        wall = (y <= -half) | (y >= half) | (x >= self.container_length) | (x <= 0) | (z <= 0)
        masks = [("fluid", fluid), ("boundary", wall)]
        if self.with_obstacle:
            masks.append(("obstacle", obstacle))
        particles = []
        for name, keep in masks:
            pa = get_particle_array_wcsph(name=name, x=x[keep], y=y[keep], z=z[keep],
                                          m=self.rho0 * dx ** 3, h=self.hdx * dx,
                                          rho=self.rho0)
            if name != "fluid":
                pa.set_output_arrays(["x", "y", "z", "rho", "m", "h", "p", "tag", "pid",
                                      "gid"])
            particles.append(pa)
        counts = ", ".join(f"{pa.get_number_of_particles()} {pa.name}" for pa in particles)
        print(f"3D dam break with {counts} particles")
        return particles
