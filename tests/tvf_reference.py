"""Brute-force NumPy evaluations of the transport-velocity and EDAC equations.

For tests of :mod:`psph.sph.wc.transport_velocity` and :mod:`psph.sph.wc.edac`:
all pairs of particles in O(N^2), with psph's neighbour criterion
``r_ij < radius_scale * max(h_i, h_j)`` and, for a periodic box, the minimum
image of ``x_i - x_j``; the quintic spline written out from its formula; and
each equation's formula written again from its docstring, independently of
the compiled code.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def quintic_w_dwdq(r: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 2D quintic spline W(r, h) and dW/dq (both include 7 / (478 pi h^2))."""
    q = r / h
    fac = 7.0 / (478.0 * np.pi) / (h * h)
    t3 = np.where(q < 3.0, 3.0 - q, 0.0)
    t2 = np.where(q < 2.0, 2.0 - q, 0.0)
    t1 = np.where(q < 1.0, 1.0 - q, 0.0)
    w = fac * (t3 ** 5 - 6.0 * t2 ** 5 + 15.0 * t1 ** 5)
    dw = fac * (-5.0 * t3 ** 4 + 30.0 * t2 ** 4 - 75.0 * t1 ** 4)
    return w, dw


@dataclass
class Pairs:
    """All neighbour pairs (i, j) of the destination particles, with psph's
    precomputed symbols (2D: the z components are zero)."""

    i: np.ndarray
    j: np.ndarray
    XIJ: np.ndarray  # (npairs, 3)
    R2IJ: np.ndarray
    HIJ: np.ndarray
    EPS: np.ndarray
    WIJ: np.ndarray
    DWIJ: np.ndarray  # (npairs, 3)
    VIJ: np.ndarray  # (npairs, 3)

    def sum(self, values: np.ndarray, n: int) -> np.ndarray:
        """Sum per destination particle of per-pair values (npairs,) or (npairs, k)."""
        shape = (n,) + values.shape[1:]
        out = np.zeros(shape)
        np.add.at(out, self.i, values)
        return out


def make_pairs(p: dict, radius_scale: float = 3.0, box: float | None = None,
               source: dict | None = None) -> Pairs:
    """The pairs of the particles in ``p`` (dict of 1-d arrays: x, y, h, u, v)
    among themselves, or with the particles of ``source`` (i in ``p``, j in
    ``source``); ``box`` is the side of a square periodic in x and y."""
    s = p if source is None else source
    x, y, h = p["x"], p["y"], p["h"]
    dx = x[:, None] - s["x"][None, :]
    dy = y[:, None] - s["y"][None, :]
    if box is not None:
        dx -= box * np.round(dx / box)
        dy -= box * np.round(dy / box)
    r2 = dx * dx + dy * dy
    hmax = np.maximum(h[:, None], s["h"][None, :])
    i, j = np.nonzero(r2 < (radius_scale * hmax) ** 2)
    xij = np.column_stack([dx[i, j], dy[i, j], np.zeros(i.size)])
    r2ij = r2[i, j]
    rij = np.sqrt(r2ij)
    hij = 0.5 * (h[i] + s["h"][j])
    w, dwdq = quintic_w_dwdq(rij, hij)
    with np.errstate(invalid="ignore", divide="ignore"):
        g = np.where(rij > 1e-12, dwdq / (hij * rij), 0.0)
    dwij = g[:, None] * xij
    vij = np.column_stack([p["u"][i] - s["u"][j], p["v"][i] - s["v"][j], np.zeros(i.size)])
    return Pairs(i, j, xij, r2ij, hij, 0.01 * hij * hij, w, dwij, vij)


def vol(p: dict, idx: np.ndarray) -> np.ndarray:
    """Particle volume 1 / V (V is the number density)."""
    return 1.0 / p["V"][idx]


# -- transport velocity -------------------------------------------------------------
def ref_summation_density(p: dict, pr: Pairs) -> dict:
    n = len(p["x"])
    nd = pr.sum(pr.WIJ, n)
    return {"V": nd, "rho": p["m"] * nd}


def ref_state_equation(p: dict, p0: float, rho0: float, b: float) -> dict:
    return {"p": p0 * ((p["rho"] / rho0) ** b - 1.0)}


def ref_pressure_gradient(p: dict, pr: Pairs, pb: float, g=(0.0, 0.0, 0.0),
                          pavg: np.ndarray | None = None) -> dict:
    """TVF pressure gradient (EDAC's with the destination's ``pavg``) and
    background pressure."""
    n = len(p["x"])
    i, j = pr.i, pr.j
    rhoi, rhoj = p["rho"][i], p["rho"][j]
    off = np.zeros(i.size) if pavg is None else pavg[i]
    pij = (rhoj * (p["p"][i] - off) + rhoi * (p["p"][j] - off)) / (rhoi + rhoj)
    fac = (vol(p, i) ** 2 + vol(p, j) ** 2) / p["m"][i]
    a = pr.sum(-(pij * fac)[:, None] * pr.DWIJ, n) + np.asarray(g)
    ahat = pr.sum(-(pb * fac)[:, None] * pr.DWIJ, n)
    return {"au": a[:, 0], "av": a[:, 1], "aw": a[:, 2],
            "auhat": ahat[:, 0], "avhat": ahat[:, 1], "awhat": ahat[:, 2]}


def ref_viscosity(p: dict, pr: Pairs, nu: float, eps: float = 0.01) -> np.ndarray:
    """The TVF laminar viscosity acceleration (n, 3)."""
    n = len(p["x"])
    i, j = pr.i, pr.j
    etai, etaj = nu * p["rho"][i], nu * p["rho"][j]
    etaij = 2 * etai * etaj / (etai + etaj)
    xdw = np.einsum("ka,ka->k", pr.XIJ, pr.DWIJ)
    tmp = (vol(p, i) ** 2 + vol(p, j) ** 2) * etaij * xdw / \
        ((pr.R2IJ + eps * pr.HIJ ** 2) * p["m"][i])
    return pr.sum(tmp[:, None] * pr.VIJ, n)


def ref_artificial_stress(p: dict, pr: Pairs) -> np.ndarray:
    """(1/m_i) sum_j (V_i^2 + V_j^2) (A_i + A_j)/2 . grad W, A = rho u (uhat - u)^T."""
    n = len(p["x"])
    i, j = pr.i, pr.j
    uvec = np.column_stack([p["u"], p["v"], np.zeros(n)])
    uhat = np.column_stack([p["uhat"], p["vhat"], np.zeros(n)])
    A = p["rho"][:, None, None] * uvec[:, :, None] * (uhat - uvec)[:, None, :]
    Aij = 0.5 * (A[i] + A[j])
    adw = np.einsum("kab,kb->ka", Aij, pr.DWIJ)
    fac = (vol(p, i) ** 2 + vol(p, j) ** 2) / p["m"][i]
    return pr.sum(fac[:, None] * adw, n)


def ref_tvf_continuity(p: dict, pr: Pairs, s: dict | None = None,
                       ghost: bool = False) -> np.ndarray:
    """d rho_i/dt = rho_i sum_j m_j / rho_j (u_i - u_j) . grad W (u_j the
    source's ghost velocity ug, vg with ``ghost``)."""
    s = p if s is None else s
    n = len(p["x"])
    i, j = pr.i, pr.j
    cu, cv = ("ug", "vg") if ghost else ("u", "v")
    du = np.column_stack([p["u"][i] - s[cu][j], p["v"][i] - s[cv][j], np.zeros(i.size)])
    return pr.sum(p["rho"][i] * s["m"][j] / s["rho"][j] *
                  np.einsum("ka,ka->k", du, pr.DWIJ), n)


def ref_tvf_artificial_viscosity(p: dict, pr: Pairs, c0: float, alpha: float) -> np.ndarray:
    """sum_j m_j alpha c0 mu_ij / rho_ij grad W for approaching pairs (n, 3)."""
    n = len(p["x"])
    i, j = pr.i, pr.j
    vx = np.einsum("ka,ka->k", pr.VIJ, pr.XIJ)
    mu = pr.HIJ * vx / (pr.R2IJ + pr.EPS)
    rhoij = 0.5 * (p["rho"][i] + p["rho"][j])
    fac = np.where(vx < 0.0, p["m"][j] * alpha * c0 * mu / rhoij, 0.0)
    return pr.sum(fac[:, None] * pr.DWIJ, n)


# -- solid walls (Adami, Hu & Adams 2012) ---------------------------------------------
def ref_wall_pressure(w: dict, f: dict, pr: Pairs, rho0: float, p0: float, b: float,
                      g=(0.0, 0.0, 0.0)) -> dict:
    """SolidWallPressureBC: p_w (Shepard extrapolation plus the hydrostatic
    term with the wall's acceleration au, av) and rho_w from the state equation."""
    n = len(w["x"])
    i, j = pr.i, pr.j
    acc = np.column_stack([np.asarray(g[0]) - w["au"][i], np.asarray(g[1]) - w["av"][i]])
    gdotx = np.einsum("ka,ka->k", acc, pr.XIJ[:, :2])
    num = pr.sum((f["p"][j] + f["rho"][j] * gdotx) * pr.WIJ, n)
    den = pr.sum(pr.WIJ, n)
    p = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
    rho = rho0 * np.maximum(p / p0 + 1.0, 1e-6) ** (1.0 / b)
    return {"p": p, "rho": rho, "wij": den}


def ref_wall_velocity(w: dict, f: dict, pr: Pairs, free_slip: bool = False) -> dict:
    """SetWallVelocity (no-slip ghost 2 u_w - uf) or SetFreeSlipWallVelocity
    (uf with its normal part relative to the wall mirrored)."""
    n = len(w["x"])
    den = pr.sum(pr.WIJ, n)
    uw = np.column_stack([w["u"], w["v"], np.zeros(n)])
    uf = np.column_stack([pr.sum(f[c][pr.j] * pr.WIJ, n) for c in ("u", "v")] +
                         [np.zeros(n)])
    has = den > 0
    uf[has] /= den[has, None]
    uf[~has] = uw[~has]
    if free_slip:
        nrm = w["normal"].reshape(-1, 3)
        un = np.einsum("ka,ka->k", uf - uw, nrm)
        ug = uf - 2.0 * un[:, None] * nrm
    else:
        ug = 2.0 * uw - uf
    return {"uf": uf[:, 0], "vf": uf[:, 1], "ug": ug[:, 0], "vg": ug[:, 1], "wij": den}


def ref_wall_no_slip(f: dict, w: dict, pr: Pairs, nu: float, eps: float = 0.01) -> np.ndarray:
    """SolidWallNoSlipBC: the TVF viscosity with the wall's ghost velocity (n, 3)."""
    n = len(f["x"])
    i, j = pr.i, pr.j
    etai, etaj = nu * f["rho"][i], nu * w["rho"][j]
    etaij = 2 * etai * etaj / (etai + etaj)
    xdw = np.einsum("ka,ka->k", pr.XIJ, pr.DWIJ)
    tmp = (1.0 / f["V"][i] ** 2 + 1.0 / w["V"][j] ** 2) * etaij * xdw / \
        ((pr.R2IJ + eps * pr.HIJ ** 2) * f["m"][i])
    dv = np.column_stack([f["u"][i] - w["ug"][j], f["v"][i] - w["vg"][j], np.zeros(i.size)])
    return pr.sum(tmp[:, None] * dv, n)


def ref_wall_artificial_viscosity(f: dict, w: dict, pr: Pairs, alpha: float) -> np.ndarray:
    """SolidWallArtificialViscosity: Monaghan's Pi against the ghost velocity (n, 3)."""
    n = len(f["x"])
    i, j = pr.i, pr.j
    dv = np.column_stack([f["u"][i] - w["ug"][j], f["v"][i] - w["vg"][j]])
    vx = np.einsum("ka,ka->k", dv, pr.XIJ[:, :2])
    mu = pr.HIJ * vx / (pr.R2IJ + pr.EPS)
    cij = 0.5 * (f["cs"][i] + w["cs"][j])
    rhoij = 0.5 * (f["rho"][i] + w["rho"][j])
    pi = np.where(vx < 0.0, -alpha * cij * mu / rhoij, 0.0)
    return pr.sum(-(w["m"][j] * pi)[:, None] * pr.DWIJ, n)


# -- EDAC -------------------------------------------------------------------------
def ref_average_pressure(p: dict, pr: Pairs) -> dict:
    n = len(p["x"])
    cnt = pr.sum(np.ones(pr.i.size), n)
    return {"pavg": pr.sum(p["p"][pr.j], n) / cnt, "nnbr": cnt}


def ref_edac(p: dict, pr: Pairs, cs: float, nu: float, transport: bool = True) -> np.ndarray:
    """dp/dt of the EDAC equation, with the transport-velocity term unless
    ``transport`` is False (PySPH's form)."""
    n = len(p["x"])
    i, j = pr.i, pr.j
    rhoi, rhoj = p["rho"][i], p["rho"][j]
    mj = p["m"][j]
    div = rhoi / rhoj * mj * cs * cs * np.einsum("ka,ka->k", pr.VIJ, pr.DWIJ)
    etai, etaj = nu * rhoi, nu * rhoj
    etaij = 2 * etai * etaj / (etai + etaj)
    xdw = np.einsum("ka,ka->k", pr.XIJ, pr.DWIJ)
    pij = p["p"][i] - p["p"][j]
    damp = (vol(p, i) ** 2 + vol(p, j) ** 2) * etaij * xdw * pij / \
        ((pr.R2IJ + pr.EPS) * p["m"][i])
    if not transport:
        return pr.sum(div + damp, n)
    du = np.column_stack([p["uhat"] - p["u"], p["vhat"] - p["v"], np.zeros(n)])
    conv = -mj / rhoj * pij * np.einsum("ka,ka->k", du[i], pr.DWIJ)
    return pr.sum(div + damp + conv, n)


def relative_error(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| / max |b| (0 if both vanish)."""
    scale = float(np.max(np.abs(b)))
    diff = float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
    return diff / scale if scale > 0 else diff


def ref_wall_repulsion(f: dict, w: dict, pr: Pairs, stiffness: float,
                       phi0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """SolidWallRepulsion: the wall fraction phi, its gradient (n, 3) and the
    acceleration -stiffness max(0, phi - phi0) grad phi (n, 3)."""
    n = len(f["x"])
    vol = w["m"][pr.j] / w["rho"][pr.j]
    phi = pr.sum(vol * pr.WIJ, n)
    grad = pr.sum(vol[:, None] * pr.DWIJ, n)
    return phi, grad, -stiffness * np.maximum(phi - phi0, 0.0)[:, None] * grad
