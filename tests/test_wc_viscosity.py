"""psph.sph.wc.viscosity and psph.sph.wc.kernel_correction against
brute-force NumPy references (2D and 3D), on the scene of tests/sph_reference.py."""

import numpy as np
import pytest
from sph_reference import _pair_sum, assert_close, make_scene, ndest, pairs, state

from psph.base.kernels import CubicSpline, QuinticSpline, WendlandQuintic
from psph.sph.equation import Group
from psph.sph.wc.basic import ContinuityEquationDeltaSPHPreStep
from psph.sph.wc.kernel_correction import (
    GradientCorrection,
    GradientCorrectionPreStep,
    KernelCorrection,
)
from psph.sph.wc.viscosity import (
    ClearyArtificialViscosity,
    LaminarViscosity,
    LaminarViscosityDeltaSPH,
    MonaghanSignalViscosityFluids,
)
from psph.tools.sph_evaluator import SPHEvaluator

CASES = [(2, CubicSpline), (2, QuinticSpline), (3, WendlandQuintic)]
IDS = [f"{d}d-{k.__name__}" for d, k in CASES]


def run(arrays, groups, dim, kernel):
    SPHEvaluator(arrays, groups, dim=dim, kernel=kernel).evaluate()


def accel(pa):
    n = pa.num_real_particles
    return np.column_stack([pa.au[:n], pa.av[:n], pa.aw[:n]])


def zero_accel(*arrays):
    for pa in arrays:
        for c in ("au", "av", "aw"):
            pa.properties[c][:] = 0.0


# -- viscosity ---------------------------------------------------------------------------
def ref_laminar(d, sources, kernel, dim, nu, eta=0.01):
    def term(d, s, p):
        return (s["m"][p.j] * 4.0 * nu * np.dot(p.DWIJ, p.XIJ) /
                ((d["rho"][p.i] + s["rho"][p.j]) * (p.R2IJ + eta * p.HIJ ** 2)) * p.VIJ)
    return _pair_sum(d, sources, kernel, dim, True, term, 3)


def ref_laminar_delta(d, sources, kernel, dim, rho0, nu):
    def term(d, s, p):
        return (2.0 * (dim + 2) * nu * rho0 * np.dot(p.VIJ, p.XIJ) / (p.R2IJ + p.EPS) *
                s["m"][p.j] / s["rho"][p.j] / d["rho"][p.i] * p.DWIJ)
    return _pair_sum(d, sources, kernel, dim, True, term, 3)


def ref_monaghan_signal(d, sources, kernel, dim, alpha, h):
    def term(d, s, p):
        nui, nuj = 0.125 * alpha * h * d["cs"][p.i], 0.125 * alpha * h * s["cs"][p.j]
        eta = nui * nuj / (nui * d["rho"][p.i] + nuj * s["rho"][p.j])
        force = -16.0 * eta * np.dot(p.VIJ, p.XIJ) / (p.HIJ * (p.RIJ + 0.01 * p.HIJ ** 2))
        return -s["m"][p.j] * force * p.DWIJ
    return _pair_sum(d, sources, kernel, dim, True, term, 3)


def ref_cleary(d, sources, kernel, dim, alpha):
    factor = 20.0 if dim == 3 else 16.0

    def term(d, s, p):
        mui = 0.125 * alpha * d["h"][p.i] * d["cs"][p.i] * d["rho"][p.i]
        muj = 0.125 * alpha * s["h"][p.j] * s["cs"][p.j] * s["rho"][p.j]
        eta = mui * muj / (d["rho"][p.i] * s["rho"][p.j] * (mui + muj))
        return -s["m"][p.j] * factor * eta * np.dot(p.VIJ, p.XIJ) / (p.R2IJ + p.EPS) * p.DWIJ
    return _pair_sum(d, sources, kernel, dim, True, term, 3)


@pytest.mark.parametrize("dim,kernel_cls", CASES, ids=IDS)
@pytest.mark.parametrize("which", ["laminar", "laminar_delta", "signal", "cleary"])
def test_viscosity_matches_reference(dim, kernel_cls, which):
    fluid, boundary = make_scene(dim, seed=40 + dim)
    kernel = kernel_cls(dim=dim)
    src = ["fluid", "boundary"]
    eq, ref = {
        "laminar": (LaminarViscosity("fluid", src, nu=1e-3),
                    lambda f, b: ref_laminar(f, [f, b], kernel, dim, 1e-3)),
        "laminar_delta": (LaminarViscosityDeltaSPH("fluid", src, dim=dim, rho0=1000.0,
                                                   nu=2e-3),
                          lambda f, b: ref_laminar_delta(f, [f, b], kernel, dim, 1000.0,
                                                         2e-3)),
        "signal": (MonaghanSignalViscosityFluids("fluid", src, alpha=0.2, h=0.13),
                   lambda f, b: ref_monaghan_signal(f, [f, b], kernel, dim, 0.2, 0.13)),
        "cleary": (ClearyArtificialViscosity("fluid", src, dim=dim, alpha=0.5),
                   lambda f, b: ref_cleary(f, [f, b], kernel, dim, 0.5)),
    }[which]
    zero_accel(fluid)
    f0, b0 = state(fluid), state(boundary)
    run([fluid, boundary], [Group([eq])], dim, kernel)
    expect = ref(f0, b0)
    assert np.abs(expect).max() > 0
    assert_close(accel(fluid), expect, which)


def test_viscosity_rejects_negative_nu():
    with pytest.raises(ValueError, match="LaminarViscosity: nu must not be negative"):
        LaminarViscosity("fluid", ["fluid"], nu=-1.0)


# -- kernel correction ---------------------------------------------------------------
def ref_m_mat(d, sources, kernel, dim):
    n = ndest(d, False)
    out = np.zeros((len(d["x"]), 9))
    for i in range(n):
        for s in sources:
            for p in pairs(d, s, i, kernel, dim):
                if p.RIJ > 1e-12:
                    vol = s["m"][p.j] / s["rho"][p.j]
                    for a in range(dim):
                        for b in range(dim):
                            out[i, 3 * a + b] -= vol * p.DWIJ[a] * p.XIJ[b]
    return out


@pytest.mark.parametrize("dim,kernel_cls", CASES, ids=IDS)
def test_gradient_correction_matrix_and_corrected_gradient(dim, kernel_cls):
    fluid, boundary = make_scene(dim, seed=50 + dim)
    fluid.add_property("m_mat", stride=9)
    kernel = kernel_cls(dim=dim)
    # A linear density: the corrected gradient gives its gradient exactly.
    grad = np.array([3.0, -2.0, 1.5])[:dim]
    coords = [fluid.properties["x"], fluid.properties["y"], fluid.properties["z"]][:dim]
    fluid.properties["rho"][:] = 1000.0 + sum(g * c for g, c in zip(grad, coords))
    f0 = state(fluid)
    run([fluid], [Group([GradientCorrectionPreStep("fluid", ["fluid"], dim=dim)],
                        real=False),
                  Group([GradientCorrection("fluid", ["fluid"], dim=dim, tol=1e9),
                         ContinuityEquationDeltaSPHPreStep("fluid", ["fluid"])])],
        dim, kernel)
    want = ref_m_mat(f0, [f0], kernel, dim)
    assert_close(fluid.properties["m_mat"].reshape(-1, 9), want, "m_mat")
    n = fluid.num_real_particles
    got = fluid.properties["gradrho"].reshape(-1, 3)[:n, :dim]
    np.testing.assert_allclose(got, np.broadcast_to(grad, got.shape), rtol=1e-9, atol=1e-9)


def test_gradient_correction_tolerance_keeps_the_plain_gradient():
    """With tol = 0 every corrected gradient is refused: DWIJ is unchanged."""
    fluid, _ = make_scene(2, seed=60)
    fluid.add_property("m_mat", stride=9)
    kernel = CubicSpline(dim=2)
    run([fluid], [Group([ContinuityEquationDeltaSPHPreStep("fluid", ["fluid"])])], 2, kernel)
    plain = fluid.properties["gradrho"].copy()
    run([fluid], [Group([GradientCorrectionPreStep("fluid", ["fluid"])], real=False),
                  Group([GradientCorrection("fluid", ["fluid"], tol=0.0),
                         ContinuityEquationDeltaSPHPreStep("fluid", ["fluid"])])], 2, kernel)
    # (to round-off: the two modules' loops differ, and the compiler may
    # fuse their multiply-adds differently; a correction would move the
    # gradient by far more)
    np.testing.assert_allclose(fluid.properties["gradrho"], plain, rtol=1e-12, atol=1e-12)


def test_kernel_correction_shepard_sum():
    fluid, boundary = make_scene(2, seed=61)
    fluid.add_property("cwij")
    kernel = QuinticSpline(dim=2)
    f0, b0 = state(fluid), state(boundary)
    run([fluid, boundary], [Group([KernelCorrection("fluid", ["fluid", "boundary"])])], 2,
        kernel)

    def term(d, s, p):
        return np.array([s["m"][p.j] / s["rho"][p.j] * p.WIJ])
    expect = _pair_sum(f0, [f0, b0], kernel, 2, True, term, 1)[:, 0]
    assert_close(fluid.properties["cwij"][:fluid.num_real_particles], expect, "cwij")
