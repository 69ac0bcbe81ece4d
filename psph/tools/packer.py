r"""Pack particles in a periodic box to a uniform number density.

The method is the particle packing of Negi & Ramachandran [Negi2021]_,
without a body: particles start on a lattice jittered by up to half a
spacing and move, as a damped fluid driven by a constant background
pressure, towards uniform number density, with a short-range repulsion that
keeps pairs from closing up. The box is periodic in every direction, so the
packed particles continue across each face as they do inside the box.

Each particle :math:`i` (mass :math:`m_i`, number density
:math:`n_i = \sum_j W_{ij}`, volume :math:`V_i = 1/n_i`) accelerates by

.. math::

    \frac{d\mathbf{u}_i}{dt} = -\frac{p_b}{m_i} \sum_j V_i V_j \nabla_i W_{ij}
      + \sum_j F(\tilde r_{ij}) \frac{\mathbf{x}_{ij}}{r_{ij}}
      - \nu \mathbf{u}_i,
    \qquad F(r) = 12 k r \left(\frac{3 c^2}{r^5} - \frac{2 c}{r^4}\right)^+,

with :math:`\tilde r_{ij} = \max(r_{ij}, h/2)`, :math:`c = \tfrac23 r_c`
(the repulsion acts below :math:`r_c = 0.95\,\Delta x`), the background
pressure :math:`p_b`, the damping :math:`\nu` and the repulsion constant
:math:`k`; the defaults of those three and the convergence test are PySPH
1.0b2's (:func:`pack_periodic`). The velocities and then the positions
advance by semi-implicit Euler steps of
:math:`\Delta t = \min(0.1\, h/\sqrt{p_b},\ 0.25 \sqrt{h/|\mathbf{a}|_{max}})`
until the largest displacement of a step is below ``tol`` per cent of
:math:`h`.

PySPH's :func:`psph.tools.geometry.get_packed_periodic_packed_particles`
(the name PySPH gives it) caches its result in PySPH's file
(:func:`get_packing_folders`), so a scene packed once, by PySPH or psph,
is read back the next time.

.. [Negi2021] P. Negi and P. Ramachandran, "Algorithms for uniform particle
   initialization in domains with complex boundaries", Computer Physics
   Communications 265 (2021) 108008.
"""

from __future__ import annotations

import logging
import math
import os
from typing import Any

import numpy as np

from ..base.kernels import QuinticSpline
from ..base.nnps import DomainManager
from ..base.utils import get_particle_array
from ..sph.equation import Equation, Group
from ..sph.iisph import NumberDensity
from .geometry import check_point_count
from .sph_evaluator import SPHEvaluator

__all__ = ["PackingForce", "pack_periodic", "get_packing_folders", "readdata",
           "save_packing"]

logger = logging.getLogger(__name__)

Points = tuple[np.ndarray, np.ndarray, np.ndarray]


class PackingForce(Equation):
    r"""The packing acceleration of [Negi2021]_ (see the module docstring):
    the background pressure acting on the number density, the short-range
    repulsion and the damping,

    .. math::

        \mathbf{a}_i = -\frac{p_b}{m_i} \sum_j \frac{1}{n_i n_j} \nabla_i W_{ij}
          + \sum_j F(\tilde r_{ij}) \frac{\mathbf{x}_{ij}}{r_{ij}} - \nu \mathbf{u}_i.

    Needs the number density ``V`` (:math:`n = \sum_j W_{ij}`) of the
    destination and the sources.

    Parameters
    ----------
    pb
        Background pressure :math:`p_b`.
    nu
        Damping rate :math:`\nu` (1/time).
    k
        Repulsion constant :math:`k`.
    rc
        Distance below which particles repel (:math:`c = 2 r_c/3`).
    rmin
        The repulsion is that of :math:`\max(r_{ij}, r_{min})`.
    """

    def __init__(self, dest: str, sources: list[str], pb: float, nu: float, k: float,
                 rc: float, rmin: float) -> None:
        self.pb = pb
        self.nu = nu
        self.k = k
        self.c = 2.0 * rc / 3.0
        self.rmin = rmin
        super().__init__(dest, sources)

    def initialize(self, d_idx, d_au, d_av, d_aw):
        d_au[d_idx] = 0.0
        d_av[d_idx] = 0.0
        d_aw[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_m, d_V, s_V, d_au, d_av, d_aw, DWIJ, XIJ, RIJ):
        tmp = -self.pb / (d_V[d_idx] * s_V[s_idx] * d_m[d_idx])
        fx = tmp * DWIJ[0]
        fy = tmp * DWIJ[1]
        fz = tmp * DWIJ[2]
        if RIJ > 1e-14:
            r = max(RIJ, self.rmin)
            c = self.c
            f = 12.0 * self.k * r * (3.0 * c * c / (r ** 5) - 2.0 * c / (r ** 4))
            if f > 0.0:
                fx += f * XIJ[0] / RIJ
                fy += f * XIJ[1] / RIJ
                fz += f * XIJ[2] / RIJ
        d_au[d_idx] += fx
        d_av[d_idx] += fy
        d_aw[d_idx] += fz

    def post_loop(self, d_idx, d_u, d_v, d_w, d_au, d_av, d_aw):
        d_au[d_idx] -= self.nu * d_u[d_idx]
        d_av[d_idx] -= self.nu * d_v[d_idx]
        d_aw[d_idx] -= self.nu * d_w[d_idx]


def _box(L: float, B: float, H: float, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """The box ``[-L/2, L/2] x [-B/2, B/2] (x [-H/2, H/2])`` (PySPH's packer
    centres its box on the origin)."""
    sizes = np.array([L, B, H if dim == 3 else 0.0], dtype=float)
    for name, s in zip("LBH", sizes[:dim]):
        if not s > 0.0:
            raise ValueError(f"pack_periodic: the box size {name} must be positive, got {s}")
    return -0.5 * sizes, 0.5 * sizes


def _periodic_box(lo: np.ndarray, hi: np.ndarray, dim: int) -> DomainManager:
    return DomainManager(xmin=lo[0], xmax=hi[0], ymin=lo[1], ymax=hi[1],
                         zmin=lo[2] if dim == 3 else -1.0, zmax=hi[2] if dim == 3 else 1.0,
                         periodic_in_x=True, periodic_in_y=True, periodic_in_z=dim == 3)


def _jittered_lattice(dx: float, lo: np.ndarray, hi: np.ndarray, dim: int,
                      seed: int) -> tuple[list[np.ndarray], float]:
    """A lattice of ``round(size/dx)`` points per side (the spacing adjusted
    so that it repeats across the faces), each point moved by up to half a
    spacing along every axis."""
    counts = [max(1, int(round((hi[d] - lo[d]) / dx))) for d in range(dim)]
    axes = [lo[d] + (np.arange(n) + 0.5) * (hi[d] - lo[d]) / n for d, n in enumerate(counts)]
    grid = [g.ravel() for g in np.meshgrid(*axes, indexing="ij")]
    rng = np.random.default_rng(seed)
    spacing = [(hi[d] - lo[d]) / counts[d] for d in range(dim)]
    coords = [g + (rng.random(g.size) - 0.5) * spacing[d] for d, g in enumerate(grid)]
    while len(coords) < 3:
        coords.append(np.zeros_like(coords[0]))
    return coords, float(np.prod(spacing)) ** (1.0 / dim)


def pack_periodic(dx: float, L: float, B: float, H: float = 0.0, dim: int = 2,
                  pb: float | None = None, nu: float | None = None, k: float | None = None,
                  tol: float = 1e-2, hdx: float = 1.2, seed: int = 10,
                  max_iterations: int = 20000, min_iterations: int = 50) -> Points:
    """Particles of spacing about ``dx`` packed in the periodic box
    ``[-L/2, L/2] x [-B/2, B/2]`` (``x [-H/2, H/2]`` with ``dim=3``).

    Parameters
    ----------
    dx
        Particle spacing; each side holds ``round(size/dx)`` particles, so the
        mean spacing is ``size/round(size/dx)``.
    L, B, H
        The box's sizes along x, y and z (``H`` only for ``dim=3``).
    dim
        2 or 3.
    pb, nu, k
        Background pressure (default 1), damping rate (default ``0.2/dx``
        in 2D, ``0.5/dx`` in 3D) and repulsion constant (default
        ``0.004 dx`` in 2D, ``0.006 dx`` in 3D): PySPH 1.0b2's defaults.
    tol
        Stop when a step moves no particle by more than ``tol`` per cent of
        ``h`` (PySPH's test), after at least ``min_iterations`` steps.
    hdx
        ``h/dx`` of the quintic spline kernel used for the number density.
    seed
        Seed of the initial jitter (the result is the same for the same
        arguments).
    max_iterations
        Give up after this many steps (with a warning giving the last
        displacement).

    Returns
    -------
    x, y, z
        The packed positions, inside the box (``z`` zeros in 2D).
    """
    if dim not in (2, 3):
        raise ValueError(f"pack_periodic: dim must be 2 or 3, got {dim}")
    if not dx > 0.0:
        raise ValueError(f"pack_periodic: dx must be positive, got {dx}")
    lo, hi = _box(L, B, H, dim)
    check_point_count("pack_periodic", dx,
                      float(np.prod([max(1.0, round((hi[d] - lo[d]) / dx))
                                     if math.isfinite((hi[d] - lo[d]) / dx) else math.inf
                                     for d in range(dim)])))
    pb = 1.0 if pb is None else pb
    nu = (0.2 if dim == 2 else 0.5) / dx if nu is None else nu
    k = (0.004 if dim == 2 else 0.006) * dx if k is None else k
    (x, y, z), spacing = _jittered_lattice(dx, lo, hi, dim, seed)
    h = hdx * spacing
    pa = get_particle_array(name="free", x=x, y=y, z=z, h=h, m=spacing ** dim, rho=1.0,
                            additional_props=["V"])
    eqs = [Group([NumberDensity("free", ["free"])]),
           Group([PackingForce("free", ["free"], pb=pb, nu=nu, k=k, rc=0.95 * spacing,
                               rmin=0.5 * h)])]
    ev = SPHEvaluator([pa], eqs, dim=dim, kernel=QuinticSpline(dim=dim),
                      domain_manager=_periodic_box(lo, hi, dim))
    n = x.size
    dt_pb = 0.1 * h / math.sqrt(pb)
    moved = math.inf
    for it in range(max_iterations):
        ev.evaluate()
        acc = np.sqrt(pa.au[:n] ** 2 + pa.av[:n] ** 2 + pa.aw[:n] ** 2).max()
        dt = min(dt_pb, 0.25 * math.sqrt(h / acc)) if acc > 0.0 else dt_pb
        for vel, a, pos in (("u", "au", "x"), ("v", "av", "y"), ("w", "aw", "z"))[:dim]:
            getattr(pa, vel)[:n] += dt * getattr(pa, a)[:n]
            getattr(pa, pos)[:n] += dt * getattr(pa, vel)[:n]
        speed = np.sqrt(pa.u[:n] ** 2 + pa.v[:n] ** 2 + pa.w[:n] ** 2).max()
        moved = 100.0 * speed * dt / h
        if it + 1 >= min_iterations and moved < tol:
            break
    else:
        logger.warning("pack_periodic: not converged after %d steps (the last step moved a "
                       "particle by %.3g %% of h, tol %.3g %%)", max_iterations, moved, tol)
    out = []
    for d, pos in enumerate(("x", "y", "z")):
        p = np.array(getattr(pa, pos)[:n], dtype=float)
        if d < dim:
            p = lo[d] + np.mod(p - lo[d], hi[d] - lo[d])
        out.append(p)
    return out[0], out[1], out[2]


def get_packing_folders(folder: str, dx: float) -> tuple[str, str, str]:
    """PySPH's folders and file of a packing made for the output folder
    ``folder`` (its ``pysph.tools.packer.get_packing_folders``): the packing's
    output folder, the layer folder (PySPH's packing around bodies) and the
    result file ``<parent>/preprocess/<basename>_<dx>.npz`` (created folder)."""
    parent = os.path.dirname(os.path.abspath(folder))
    base = os.path.basename(os.path.normpath(folder))
    res_dir = os.path.join(parent, "preprocess")
    os.makedirs(res_dir, exist_ok=True)
    return (os.path.join(parent, "packing_%.4f" % dx), os.path.join(parent, "layer_%.4f" % dx),
            os.path.join(res_dir, base + "_%.4f.npz" % dx))


def readdata(resfile: str) -> tuple[np.ndarray, ...]:
    """``xs, ys, zs, xf, yf, zf`` (solid, then free points) from a packing file."""
    with np.load(resfile) as data:
        missing = [k for k in ("xs", "ys", "zs", "xf", "yf", "zf") if k not in data.files]
        if missing:
            raise ValueError(f"readdata: {resfile} is not a packing file: it has no "
                             f"{', '.join(missing)}")
        return tuple(np.array(data[k], dtype=float) for k in ("xs", "ys", "zs", "xf", "yf",
                                                              "zf"))


def save_packing(resfile: str, xs: Any, ys: Any, zs: Any, xf: Any, yf: Any, zf: Any) -> None:
    """Write a packing file that :func:`readdata` (and PySPH's) reads; written
    to a temporary name and renamed, so that ranks packing the same scene at
    once never leave a half-written file."""
    tmp = f"{resfile}.{os.getpid()}.tmp.npz"
    np.savez(tmp, xs=np.asarray(xs, float), ys=np.asarray(ys, float),
             zs=np.asarray(zs, float), xf=xf, yf=yf, zf=zf)
    os.replace(tmp, resfile)
