"""Tests of psph.sph.cost_model: per-particle costs for load balancing."""

import numpy as np
import pytest

from psph.base.kernels import CubicSpline
from psph.base.nnps import LinkedListNNPS
from psph.base.utils import get_particle_array
from psph.sph import cost_model
from psph.sph.acceleration_eval import AccelerationEval
from psph.sph.basic_equations import BodyForce, ContinuityEquation
from psph.sph.equation import Group


def setup_eval(tmp_path, monkeypatch):
    monkeypatch.setenv("PSPH_CACHE_DIR", str(tmp_path))
    x, y = np.mgrid[0:1:0.05, 0:1:0.05]
    fluid = get_particle_array(name="fluid", x=x.ravel(), y=y.ravel(), h=0.06, m=1.0,
                               rho=1.0, additional_props=["arho", "au", "av", "aw"])
    xw = np.arange(-0.6, 1.1, 0.05)
    wall = get_particle_array(name="wall", x=xw, y=np.full(xw.size, -0.05), h=0.06, m=1.0,
                              rho=1.0, additional_props=["arho"])
    eqs = [Group(equations=[ContinuityEquation(dest="fluid", sources=["fluid", "wall"]),
                            BodyForce(dest="fluid", sources=None, fy=-1.0),
                            ContinuityEquation(dest="wall", sources=["fluid"])])]
    ae = AccelerationEval([fluid, wall], eqs, CubicSpline(dim=2))
    nnps = LinkedListNNPS(2, [fluid, wall], radius_scale=2.0)
    ae.set_nnps(nnps)
    ae.compute(0.0, 0.1)
    return ae, nnps, fluid, wall


def test_costs_count_the_candidates_each_loop_visits(tmp_path, monkeypatch):
    ae, nnps, fluid, wall = setup_eval(tmp_path, monkeypatch)
    costs = ae.particle_costs()
    assert set(costs) == {"fluid", "wall"}
    assert costs["fluid"].shape == (fluid.num_real_particles,)
    # Written out by hand from the plan: one neighbour pass per array plus
    # its particle passes.
    npart = {name: sum(1 for p in ae.plan.passes if p.dest == name and p.kind != "neighbours")
             for name in ("fluid", "wall")}
    cc = cost_model.CANDIDATE_COST

    def loop(s, d):
        return nnps.count_neighbors(s, d) + cc * nnps.count_candidates(s, d)

    want_fluid = (cost_model.STENCIL_COST * 2 + loop(0, 0) + loop(1, 0)
                  + cost_model.PARTICLE_COST * npart["fluid"])
    want_wall = cost_model.STENCIL_COST + loop(0, 1) + cost_model.PARTICLE_COST * npart["wall"]
    np.testing.assert_allclose(costs["fluid"], want_fluid)
    np.testing.assert_allclose(costs["wall"], want_wall)
    # A particle inside the fluid has more neighbours than one at a corner.
    inner = np.argmin((fluid.x - 0.5) ** 2 + (fluid.y - 0.5) ** 2)
    corner = np.argmin(fluid.x ** 2 + (fluid.y - 1.0) ** 2)
    assert costs["fluid"][inner] > 2.0 * costs["fluid"][corner]
    # Wall particles beyond the fluid's reach cost only their loop set-up.
    far = wall.x < -0.3
    assert far.any() and np.all(costs["wall"][far] == want_wall[far])
    assert np.all(nnps.count_candidates(0, 1)[far] == 0)


def test_costs_without_neighbour_passes(tmp_path, monkeypatch):
    monkeypatch.setenv("PSPH_CACHE_DIR", str(tmp_path))
    pa = get_particle_array(name="fluid", x=np.arange(5.0), h=1.0, m=1.0,
                            additional_props=["au", "av", "aw"])
    ae = AccelerationEval([pa], [BodyForce(dest="fluid", sources=None, fx=1.0)], CubicSpline(dim=1))
    ae.compute(0.0, 0.1)
    costs = ae.particle_costs()
    assert costs["fluid"] == pytest.approx(np.full(5, cost_model.PARTICLE_COST))


def test_costs_per_phase_put_each_pass_in_the_phases_it_ran_in(tmp_path, monkeypatch):
    """With the phases each pass ran in (as the passes note them while a
    phase counter is set), the costs are one column per phase: a pass in
    one phase adds to its column only, a pass in two adds to both, a pass
    that did not run adds nothing; with every pass in one phase the columns
    add up to the costs without phases."""
    ae, nnps, fluid, wall = setup_eval(tmp_path, monkeypatch)
    plain = ae.particle_costs()
    ae.phase_counter = lambda: 1
    ae.compute(0.0, 0.1)
    noted = ae.take_pass_phases()
    assert noted and all(v == (1,) for v in noted.values()), noted
    assert ae.take_pass_phases() == {}  # (taken: the record starts again)
    one = ae.particle_costs(noted, 2)
    assert one["fluid"].shape == (fluid.num_real_particles, 2)
    np.testing.assert_allclose(one["fluid"][:, 1], plain["fluid"])
    np.testing.assert_allclose(one["wall"][:, 1], plain["wall"])
    assert not one["fluid"][:, 0].any() and not one["wall"][:, 0].any()
    # The fluid's neighbour pass in phases 0 and 2, every other pass not run.
    nbr = next(p.index for p in ae.plan.passes if p.dest == "fluid" and p.kind == "neighbours")
    split = ae.particle_costs({nbr: (0, 2)}, 3)
    np.testing.assert_allclose(split["fluid"][:, 0], split["fluid"][:, 2])
    assert not split["fluid"][:, 1].any() and not split["wall"].any()
    cc = cost_model.CANDIDATE_COST
    want = cost_model.STENCIL_COST * 2 + sum(
        nnps.count_neighbors(s, 0) + cc * nnps.count_candidates(s, 0) for s in (0, 1))
    np.testing.assert_allclose(split["fluid"][:, 0], want)
    with pytest.raises(ValueError, match="phases"):
        ae.particle_costs({nbr: (3,)}, 3)
