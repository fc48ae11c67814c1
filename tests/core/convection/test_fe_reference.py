"""The finite-element reference of a conductivity jump, checked against what it must equal:
the spectral reference at k = 1, itself on a finer mesh and with more steps, the exact
linear field at t = 0, and the material's area on its mesh."""
import numpy as np
import pytest

from mmsph_core.convection import Flow
from mmsph_core.convection.fe_mesh import fitted_mesh
from mmsph_core.convection.fe_reference import FEReference
from mmsph_core.convection.materials import Material
from mmsph_core.convection.reference import ConvectionReference

FLOW = Flow(10.0, 0.04)
P = FLOW.period


def _areas(mesh):
    from mmsph_core.convection.fe_reference import _DNQ, _WQ
    xe = mesh.nodes[mesh.elements]
    J = np.einsum("eai,qaj->eqij", xe, _DNQ)
    det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
    return (det * _WQ).sum(axis=1)


@pytest.mark.parametrize("shape, area", [("disk", np.pi * 0.15**2), ("layer", 0.5)])
def test_mesh_fits_the_interface(shape, area):
    mesh = fitted_mesh(Material(shape), 0.04)
    a = _areas(mesh)
    assert a.min() > 0
    assert abs(a.sum() - 1.0) < 1e-12
    # curved (isoparametric) edges on the interface: the material's area to O(h^4)
    # (measured 1.0e-5 relative for the disk), where the straight chords of its 24-gon
    # miss 1.1e-2 of it
    inside = a[mesh.material == 1].sum()
    assert abs(inside - area) < 2e-5 * area


def test_linear_start_is_exact():
    fe = FEReference(FLOW, Material("disk"), 10.0, h=0.08)
    pts = np.random.default_rng(0).random((300, 2))
    np.testing.assert_allclose(fe.evaluate(pts, 0.0), 1.0 - pts[:, 1], atol=1e-13)


@pytest.fixture(scope="module")
def unit_jump():
    """k = 1 on a disk-fitted mesh: the problem of the spectral reference."""
    fe = FEReference(FLOW, Material("disk"), 1.0, h=0.04, steps=1000)
    fe.solve([P / 2, P])
    return fe


def test_unit_conductivity_matches_the_spectral_reference(unit_jump):
    ref = ConvectionReference(FLOW.peclet, period=P)
    pts = np.random.default_rng(1).random((400, 2))
    for t in (P / 2, P):
        top, bot = unit_jump.nusselt(t)
        nu = ref.nusselt(t)[0]
        # measured 8e-8 at h = 0.04 (4.6e-9 at h = 0.02)
        assert abs(top - nu) < 2e-7 and abs(bot - nu) < 2e-7
        err = np.abs(unit_jump.evaluate(pts, t) - ref.evaluate(pts, t, ("T",))["T"]).max()
        assert err < 2e-5


def test_jump_converges_in_space_and_time():
    out = {}
    for h, steps in ((0.08, 1000), (0.04, 1000), (0.04, 2000)):
        fe = FEReference(FLOW, Material("disk"), 10.0, h=h, steps=steps)
        fe.solve([P / 2])
        out[h, steps] = fe.nusselt(P / 2)[0]
    # the jump raises the top wall's heat by a quarter at P/2 (1.049 at k = 1)
    assert 1.30 < out[0.04, 1000] < 1.32
    assert abs(out[0.04, 1000] - out[0.04, 2000]) < 1e-7        # time: measured 2.8e-8
    assert abs(out[0.08, 1000] - out[0.04, 1000]) < 1e-3        # space: measured 4e-4


@pytest.mark.parametrize("kappa", [0.0, -1.0, float("inf"), float("nan"), True])
def test_bad_conductivity(kappa):
    with pytest.raises(ValueError, match="kappa must be a finite number > 0"):
        FEReference(FLOW, Material("disk"), kappa, h=0.08)


def test_cannot_march_back(unit_jump):
    with pytest.raises(ValueError, match="cannot go back"):
        unit_jump.solve([P / 4])


def test_the_wall_fluxes_are_kept_and_do_not_depend_on_the_order_asked(unit_jump):
    """The Nusselt numbers at a time are computed once (the flow map marched there from
    wherever it last was) and kept: asked again after another time, the same numbers."""
    first = unit_jump.nusselt(P / 2)
    later = unit_jump.nusselt(P)
    s = unit_jump._s
    assert unit_jump.nusselt(P / 2) == first and unit_jump._s == s  # not marched again
    fresh = FEReference(FLOW, Material("disk"), 1.0, h=0.04, steps=1000)
    fresh.solve([P / 2, P])
    np.testing.assert_allclose(fresh.nusselt(P), later, rtol=1e-12)
    np.testing.assert_allclose(fresh.nusselt(P / 2), first, rtol=1e-12)
