"""Equations for the plan, Cython writer and AccelerationEval tests.

The translator reads method source with :mod:`inspect`, so test equations
must be defined in a real file. :class:`Everything` uses every feature of the
equation language at once; ``tests/test_acceleration_eval.py`` checks it
against a NumPy brute-force computation of the same formulas.
"""

import math
from math import cos, exp, sqrt

from psph.base.reduce_array import parallel_reduce_array, serial_reduce_array
from psph.sph.equation import Equation, declare

#: A module-level constant read by compiled code.
SHIFT = 0.125
#: Compiled code reads C's M_PI; defined so that the module also imports cleanly.
M_PI = math.pi


class Everything(Equation):
    """Every construct of the language in one equation.

    Writes ``sa``, ``sb``, ``sc``, ``cnt`` (int), ``mat`` (stride 9) and
    ``vmag``; ``reduce`` stores the largest speed in the constant ``vmax_c``
    and in ``self.vmax``.
    """

    def __init__(self, dest, sources, alpha=0.5, coeffs=(1.0, -2.0, 0.5), nterms=3):
        self.alpha = alpha
        self.coeffs = list(coeffs)
        self.nterms = nterms
        self.vmax = 0.0
        super().__init__(dest, sources)

    def initialize(self, d_idx, d_sa, d_sb, d_sc, d_cnt, d_mat, t):
        k = declare("long")
        d_sa[d_idx] = 0.0
        d_sb[d_idx] = 0.0
        d_sc[d_idx] = t
        d_cnt[d_idx] = 0
        for k in range(9):
            d_mat[9 * d_idx + k] = 0.0

    def loop(self, d_idx, s_idx, d_sa, d_sb, d_sc, d_cnt, d_mat, s_m, s_rho, HIJ, XIJ,
             R2IJ, RIJ, WIJ, WI, WJ, RHOIJ, RHOIJ1, DWIJ, DWI, DWJ, VIJ, EPS, t, dt):
        m = declare("matrix((3,3))")
        p = declare("cPoint")
        k = declare("long")
        n = declare("long")
        j = 0
        p.x = XIJ[0]
        p.y = XIJ[1]
        p.z = XIJ[2]
        for k in range(3):
            for j in range(3):
                m[k][j] = VIJ[k] * DWIJ[j]
        vol = s_m[s_idx] / s_rho[s_idx]
        for k in range(9):
            d_mat[9 * d_idx + k] += vol * m[k // 3][k % 3]
        # A polynomial in q = r/h with the coefficients of the list attribute.
        q = RIJ / HIJ
        poly = 0.0
        qk = 1.0
        for n in range(self.nterms):
            poly += self.coeffs[n] * qk
            qk *= q
        d_sa[d_idx] += s_m[s_idx] * WIJ * poly * RHOIJ1
        vdotw = VIJ[0] * DWIJ[0] + VIJ[1] * DWIJ[1] + VIJ[2] * DWIJ[2]
        gij = DWI[0] * DWJ[0] + DWI[1] * DWJ[1] + DWI[2] * DWJ[2]
        d_sb[d_idx] += self.alpha * s_m[s_idx] * vdotw / (RHOIJ * RHOIJ) + (WI - WJ) * gij
        if R2IJ > 0.25 * HIJ * HIJ:
            d_sc[d_idx] += exp(-R2IJ / (HIJ * HIJ + EPS)) * cos(M_PI * t) * \
                sqrt(p.x * p.x + p.y * p.y + p.z * p.z)
        else:
            d_sc[d_idx] -= math.sin(dt * RIJ) + abs(p.z) * max(WI, WJ) + SHIFT
        d_cnt[d_idx] += 1

    def post_loop(self, d_idx, d_sa, d_cnt, d_vmag, d_u, d_v, d_w, dt):
        if d_cnt[d_idx] > 0:
            d_sa[d_idx] = d_sa[d_idx] / d_cnt[d_idx] + dt
        d_vmag[d_idx] = sqrt(d_u[d_idx] ** 2 + d_v[d_idx] ** 2 + d_w[d_idx] ** 2)

    def reduce(self, dst, t, dt):
        n = dst.num_real_particles
        local = serial_reduce_array(dst.vmag[:n], "max")
        self.vmax = float(parallel_reduce_array(local, "max"))
        dst.vmax_c[0] = self.vmax


class ScaleByConstant(Equation):
    """No neighbours; reads the constant that :class:`Everything` reduced into."""

    def loop(self, d_idx, d_sd, d_vmag, d_vmax_c):
        d_sd[d_idx] = d_vmag[d_idx] / d_vmax_c[0]


# -- small equations for the plan, writer and AccelerationEval tests -------------------

class SummationDensity(Equation):
    def initialize(self, d_idx, d_rho):
        d_rho[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_rho, s_m, WIJ):
        d_rho[d_idx] += s_m[s_idx] * WIJ


class SumWA(Equation):
    """sum_j m_j W_ij into ``sa``."""

    def initialize(self, d_idx, d_sa):
        d_sa[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_sa, s_m, WIJ):
        d_sa[d_idx] += s_m[s_idx] * WIJ


class SumWB(Equation):
    """sum_j m_j W_ij into ``sb``."""

    def initialize(self, d_idx, d_sb):
        d_sb[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_sb, s_m, WIJ):
        d_sb[d_idx] += s_m[s_idx] * WIJ


class DistanceOnly(Equation):
    """Asks for RIJ only."""

    def loop(self, d_idx, s_idx, d_sa, RIJ):
        d_sa[d_idx] += RIJ


class GradientOnly(Equation):
    """Asks for DWIJ only."""

    def loop(self, d_idx, s_idx, d_sb, DWIJ):
        d_sb[d_idx] += DWIJ[0]


class WiOnly(Equation):
    def loop(self, d_idx, s_idx, d_sa, WI):
        d_sa[d_idx] += WI


class EpsOnly(Equation):
    def loop(self, d_idx, s_idx, d_sa, EPS):
        d_sa[d_idx] += EPS


class VelocityDivergence(Equation):
    """Asks for VIJ and DWIJ (needs the velocities of both arrays)."""

    def loop(self, d_idx, s_idx, d_sa, s_m, VIJ, DWIJ):
        d_sa[d_idx] += s_m[s_idx] * (VIJ[0] * DWIJ[0] + VIJ[1] * DWIJ[1])


class InverseDensity(Equation):
    """Asks for RHOIJ1 (needs rho on both arrays)."""

    def loop(self, d_idx, s_idx, d_sa, RHOIJ1):
        d_sa[d_idx] += RHOIJ1


class TaitLike(Equation):
    """sources=None and a loop without s_idx: no neighbour loop."""

    def __init__(self, dest, sources=None, rho0=1.0, c0=10.0):
        self.rho0 = rho0
        self.c0 = c0
        super().__init__(dest, sources)

    def loop(self, d_idx, d_rho, d_p):
        d_p[d_idx] = self.c0 * self.c0 * (d_rho[d_idx] - self.rho0)


class PostOnly(Equation):
    def post_loop(self, d_idx, d_sa, d_sb):
        d_sb[d_idx] = 2.0 * d_sa[d_idx]


class Params(Equation):
    """Numeric attributes of every kind, for the parameter structs."""

    def __init__(self, dest, sources=None):
        self.alpha = 0.5
        self.count = 3
        self.flag = True
        self.coeffs = [1.0, 2.0, 3.0]
        self.label = "not a number"
        super().__init__(dest, sources)

    def loop(self, d_idx, d_sa):
        k = declare("long")
        for k in range(self.count):
            d_sa[d_idx] += self.alpha * self.coeffs[k]


class UsesMissingProperty(Equation):
    def loop(self, d_idx, s_idx, d_nothere, s_m, WIJ):
        d_nothere[d_idx] += s_m[s_idx] * WIJ


class UsesMissingSourceProperty(Equation):
    def loop(self, d_idx, s_idx, d_sa, s_only_fluid, WIJ):
        d_sa[d_idx] += s_only_fluid[s_idx] * WIJ


class NeedsSources(Equation):
    def loop(self, d_idx, s_idx, d_sa, s_m):
        d_sa[d_idx] += s_m[s_idx]


class PairSymbolInInitialize(Equation):
    def initialize(self, d_idx, d_sa, RIJ):
        d_sa[d_idx] = RIJ


class UnknownArgument(Equation):
    def loop(self, d_idx, d_sa, something):
        d_sa[d_idx] = 1.0


class CountsNeighbours(Equation):
    """Integer property written in a neighbour loop."""

    def initialize(self, d_idx, d_cnt):
        d_cnt[d_idx] = 0

    def loop(self, d_idx, s_idx, d_cnt):
        d_cnt[d_idx] += 1


class UsesConstant(Equation):
    def loop(self, d_idx, d_sa, d_vmax_c):
        d_sa[d_idx] = d_vmax_c[0]


# -- groups that iterate, have conditions, pre and post -------------------------------

class CountIterations(Equation):
    """Adds 1 to ``k`` each time it runs; converged after ``target`` runs."""

    def __init__(self, dest, sources=None, target=1):
        self.target = target
        self.count = 0
        super().__init__(dest, sources)

    def loop(self, d_idx, d_k):
        d_k[d_idx] += 1.0

    def reduce(self, dst, t, dt):
        self.count += 1

    def converged(self):
        return 1.0 if self.count >= self.target else -1.0


# -- halo refresh planning -------------------------------------------------------------

class WriteP(Equation):
    def loop(self, d_idx, d_p, d_rho):
        d_p[d_idx] = 2.0 * d_rho[d_idx]


class WriteQ(Equation):
    def loop(self, d_idx, d_q, d_rho):
        d_q[d_idx] = 3.0 * d_rho[d_idx]


class ReadPQ(Equation):
    def initialize(self, d_idx, d_s):
        d_s[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_s, s_p, s_q, RIJ):
        d_s[d_idx] += (s_p[s_idx] + s_q[s_idx]) * RIJ


class IterateRead(Equation):
    """Reads ``s_r`` in the loop and writes ``d_r`` in post_loop (iterated)."""

    def initialize(self, d_idx, d_acc):
        d_acc[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_acc, s_r, WIJ):
        d_acc[d_idx] += s_r[s_idx] * WIJ

    def post_loop(self, d_idx, d_r, d_acc):
        d_r[d_idx] = d_acc[d_idx]


class ScaleH(Equation):
    def __init__(self, dest, sources=None, factor=1.0):
        self.factor = factor
        super().__init__(dest, sources)

    def loop(self, d_idx, d_h):
        d_h[d_idx] = d_h[d_idx] * self.factor


class SumW(Equation):
    def initialize(self, d_idx, d_sw):
        d_sw[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_sw, s_m, WIJ):
        d_sw[d_idx] += s_m[s_idx] * WIJ


class FromSW(Equation):
    """Reads ``d_sw`` (also on remote copies when in a real=False group)."""

    def loop(self, d_idx, d_sw, d_t):
        d_t[d_idx] = 2.0 * d_sw[d_idx]


class ScaleByMatrix(Equation):
    """q = mat[1][1] x + mat[1][2] y with ``mat`` a 3x3 matrix attribute."""

    def __init__(self, dest, sources, mat):
        self.mat = mat
        super().__init__(dest, sources)

    def loop(self, d_idx, d_x, d_y, d_q):
        d_q[d_idx] = self.mat[4] * d_x[d_idx] + self.mat[5] * d_y[d_idx]


class FullDot(Equation):
    """v_ij . grad W over all three components (z is zero in 2D)."""

    def loop(self, d_idx, s_idx, d_sa, d_sb, s_m, VIJ, DWIJ):
        d_sa[d_idx] += s_m[s_idx] * (VIJ[0] * DWIJ[0] + VIJ[1] * DWIJ[1] + VIJ[2] * DWIJ[2])
        d_sb[d_idx] += s_m[s_idx] * DWIJ[2]


# -- pair methods (loop_pair) for the plan's checks -----------------------------------
class PairSum(Equation):
    """sum_j m_j W_ij into ``sa``, with a correct ``loop_pair``."""

    def initialize(self, d_idx, d_sa):
        d_sa[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_sa, s_m, WIJ):
        d_sa[d_idx] += s_m[s_idx] * WIJ

    def loop_pair(self, d_idx, s_idx, d_sa, s_sa, d_m, s_m, WIJ):
        d_sa[d_idx] += s_m[s_idx] * WIJ
        s_sa[s_idx] += d_m[d_idx] * WIJ


class PairReadsSa(Equation):
    """Reads its own ``sa`` (which :class:`PairSum` adds to) and writes ``sb``."""

    def loop(self, d_idx, s_idx, d_sb, d_sa, WIJ):
        d_sb[d_idx] += d_sa[d_idx] * WIJ

    def loop_pair(self, d_idx, s_idx, d_sb, s_sb, d_sa, s_sa, WIJ):
        d_sb[d_idx] += d_sa[d_idx] * WIJ
        s_sb[s_idx] += s_sa[s_idx] * WIJ


class PairReadsNeighbourSa(Equation):
    """Reads the neighbour's ``sa`` (which :class:`PairSum` adds to)."""

    def loop(self, d_idx, s_idx, d_sb, s_sa, WIJ):
        d_sb[d_idx] += s_sa[s_idx] * WIJ

    def loop_pair(self, d_idx, s_idx, d_sb, s_sb, d_sa, s_sa, WIJ):
        d_sb[d_idx] += s_sa[s_idx] * WIJ
        s_sb[s_idx] += d_sa[d_idx] * WIJ


class PairOneSided(Equation):
    """A wrong ``loop_pair``: it adds to the destination particle only."""

    def loop(self, d_idx, s_idx, d_sa, s_m, WIJ):
        d_sa[d_idx] += s_m[s_idx] * WIJ

    def loop_pair(self, d_idx, s_idx, d_sa, s_m, WIJ):
        d_sa[d_idx] += s_m[s_idx] * WIJ


class PairWritesOther(Equation):
    """A wrong ``loop_pair``: it writes ``sb`` where ``loop`` writes ``sa``."""

    def loop(self, d_idx, s_idx, d_sa, s_m, WIJ):
        d_sa[d_idx] += s_m[s_idx] * WIJ

    def loop_pair(self, d_idx, s_idx, d_sb, s_sb, WIJ):
        d_sb[d_idx] += WIJ
        s_sb[s_idx] += WIJ


class PairWithoutLoop(Equation):
    """A ``loop_pair`` with no ``loop`` to fall back on."""

    def loop_pair(self, d_idx, s_idx, d_sa, s_sa, WIJ):
        d_sa[d_idx] += WIJ
        s_sa[s_idx] += WIJ


class PairUsesNbrs(Equation):
    """A ``loop_pair`` that names the neighbour list of ``loop_all``."""

    def loop(self, d_idx, s_idx, d_sa, WIJ):
        d_sa[d_idx] += WIJ

    def loop_pair(self, d_idx, s_idx, d_sa, s_sa, NBRS, N_NBRS):
        d_sa[d_idx] += N_NBRS
        s_sa[s_idx] += N_NBRS


# -- an equation in the wrong group (psph.codegen.group_order) ------------------------
class MomentumLike(Equation):
    """Reads the neighbours' density and pressure (as a momentum equation does)."""

    def initialize(self, d_idx, d_sb):
        d_sb[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_sb, d_rho, s_rho, s_m, s_p, WIJ):
        d_sb[d_idx] += s_m[s_idx] * (s_p[s_idx] / (s_rho[s_idx] * s_rho[s_idx])
                                     + 1.0 / d_rho[d_idx]) * WIJ


class SmoothsItsOwnSa(Equation):
    """Writes ``sa`` from the neighbours' ``sa`` in the same loop (Jacobi done wrong)."""

    def loop(self, d_idx, s_idx, d_sa, s_sa, WIJ):
        d_sa[d_idx] = 0.5 * d_sa[d_idx] + s_sa[s_idx] * WIJ


class NamesSaButNeverReadsIt(Equation):
    """Takes ``s_sa`` among its arguments without reading it."""

    def loop(self, d_idx, s_idx, d_sb, s_sa, s_m, WIJ):
        d_sb[d_idx] += s_m[s_idx] * WIJ
