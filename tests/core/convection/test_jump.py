"""Moving least squares across a conductivity jump: the operator keeps a linear field where
it must, is stable on the start and on the strained cloud, and carries its interface
nodes with the material."""
import numpy as np
import pytest

from mmsph_core.convection import Flow, initial_points
from mmsph_core.convection.cloud import Cloud
from mmsph_core.convection.fe_mesh import project
from mmsph_core.convection.jump import JumpModel, JumpOptions, one_sided_jump, plate_nodes
from mmsph_core.convection.materials import Material
from mmsph_core.methods import get_method
from pipeline.params import Resolution

MAT = Material("disk")


def _model(method, n, kappa, flow):
    res = Resolution(order=5 if method == "mado" else 4, dx=1 / n, h=1.0 if method == "mado" else 1.3, support=3.0,
                     weight="quadratic", kernel="cubic", cond_max=1e6, exact_cond=False, n=n, fd_order=4)
    m = get_method(method)
    return JumpModel(m, flow, res.settings(m), res.least_squares(), kappa=kappa, dx=1 / n, stabilise=True,
                     options=JumpOptions(project=lambda p: project(MAT, p)))


def _cloud(n):
    p0 = initial_points(n, 0.0, 0)
    return Cloud.initial(p0, {"label": MAT.initial(p0), "level": MAT.level(p0)["d"]})


@pytest.mark.parametrize("method", ["mado", "lsq"])
def test_a_linear_field_is_steady_without_flow(method):
    """k = 1 and no flow: T = 1 − z (and its gradient, and T = 1 − z at the nodes) is a
    steady state of the marched system, through the interface treatment."""
    n = 16
    model = _model(method, n, 1.0, Flow(0.0))
    cloud = _cloud(n)
    y = model.initial_state(cloud)
    M, c = model.operator(cloud)
    full = model.complete(cloud, y)
    rate = M @ full + c
    assert np.abs(rate).max() < 1e-8, np.abs(rate).max()


def test_stable_on_the_start_and_the_strained_cloud():
    n, flow = 16, Flow(10.0, 0.04)
    model = _model("mado", n, 10.0, flow)
    p0 = initial_points(n, 0.0, 0)
    start = _cloud(n)
    model.initial_state(start)
    for t in (0.0, 0.02):
        cloud = start.moved(flow.advect(p0, 0.0, t)[0], t) if t else start
        M, _ = model.operator(cloud)
        ev = np.linalg.eigvals(M.toarray())
        # the slaved particles' frozen rows give exact zeros; nothing grows
        assert ev.real.max() <= 1e-9 * np.abs(ev).max(), ev.real.max()
        # the nodes stay on the interface: the level function there is ~0
        X, _ = flow.advect(model.node_positions(t), t, 0.0, max_cfl=0.002)
        assert np.abs(np.hypot(X[:, 0] - 0.5, X[:, 1] - 0.75) - 0.15).max() < 1e-6


def test_only_least_squares_take_the_treatment():
    assert one_sided_jump(get_method("mado")) and one_sided_jump(get_method("lsq"))
    assert not one_sided_jump(get_method("sph")) and not one_sided_jump(get_method("fd"))
    w = plate_nodes(8, 1)
    assert len(w) == 16 and set(w.value) == {0.0, 1.0} and np.all(w.material == 1)
