"""Materials in a reversing flow: the flow and its reference, the material shapes, the
Eulerian indicator transport of grids and fixed clouds, the sector-stabilised Lagrangian
operator, and the spec's refusals."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from convection_models import grid_model, particle_model, settings
from mmsph_core.convection import initial_points
from mmsph_core.convection.flow import Flow
from mmsph_core.convection.materials import Material
from mmsph_core.convection.problem import MIRROR_T
from mmsph_core.convection.reference import ConvectionReference
from mmsph_core.convection.transport import EulerianOperator
from mmsph_core.methods import get_method
from mmsph_core.stabilise import own_blocks, sector_scores, stabilised
from mmsph_core.lsq import Radius
from test_convection import _case, _spec


# ------------------------------------------------------------------ the flow
def test_particles_return_to_their_start_at_one_period():
    """Steps of the reversing flow, uneven and many: every particle is back at t = P to the
    trajectory tolerance (RK4 substeps with π U |Δs| ≤ 0.02: ~1e-11), and at P/2 the cloud
    is strained (a particle moved by more than 0.1)."""
    flow = Flow(100.0, 0.04)
    x0 = initial_points(16, 0.2, 3)
    x, t = x0.copy(), 0.0
    for dt in np.diff(np.sort(np.r_[0.0, np.random.default_rng(1).uniform(0, 0.04, 37), 0.04])):
        x, out = flow.advect(x, t, t + dt)
        t += dt
        assert out == 0
        if abs(t - 0.02) < 1e-3:
            assert np.abs(x - x0).max() > 0.1
    assert abs(t - 0.04) < 1e-15
    assert np.abs(x - x0).max() < 1e-9, np.abs(x - x0).max()
    with pytest.raises(ValueError, match="period must be a finite number >= 0"):
        Flow(100.0, -1.0)


def _paths(x0, t0, t1, flow: Flow):
    """The particles' positions at t1, integrated independently of mmx's RK4 substeps: scipy's
    DOP853 on dx/dt = u(x) a(t) to rtol 1e-12 (a = cos(πt/P), or 1 for the steady flow)."""
    from scipy.integrate import solve_ivp

    from mmsph_core.convection.flow import velocity

    def rhs(t, y):
        u, w = velocity(y.reshape(-1, 2), flow.peclet, allow_outside=True)
        return flow.amplitude(t) * np.stack([u, w], axis=1).ravel()

    sol = solve_ivp(rhs, (t0, t1), x0.ravel(), method="DOP853", rtol=1e-12, atol=1e-14)
    return sol.y[:, -1].reshape(-1, 2)


def test_steady_flow_moves_particles_along_the_exact_paths():
    """The steady flow's advection (RK4 substeps with π U Δt ≤ 0.02: ~1e-11 per unit
    strain) against an independent integration of the paths: 1e-8 after 0.02 time units (6
    strain times, measured 1.8e-9); a wrong RK4 weight is off by far more."""
    x0 = initial_points(8, 0.1, 0)
    got, out = Flow(100.0).advect(x0, 0.01, 0.03)
    assert out == 0
    np.testing.assert_allclose(got, _paths(x0, 0.01, 0.03, Flow(100.0)), rtol=0, atol=1e-8)


def test_reversing_reference_converges_between_two_accuracies_and_truncations():
    """The Galerkin system with the amplitude cos(πt/P), integrated to rtol 1e-9 and 1e-12:
    Nu agrees to 1e-10 and T pointwise to 1e-10 at P/2 and P; the steady rule's truncation
    against 1.25 times as many modes, to 1e-10 too (U = 20: (23, 24) modes)."""
    a = ConvectionReference(20.0, period=0.05)
    b = ConvectionReference(20.0, period=0.05, rtol=1e-9)
    c = ConvectionReference(20.0, modes=(29, 30), period=0.05)
    assert a.modes == b.modes == (23, 24)
    pts = initial_points(8, 0.2, 0)
    for t in (0.025, 0.05):
        nu_a = np.array(a.nusselt(t))
        for other in (b, c):
            nu_o = np.array(other.nusselt(t))
            assert np.all(np.abs(nu_a - nu_o) <= 1e-10 * np.abs(nu_a)), (t, nu_a, nu_o)
            np.testing.assert_allclose(a.evaluate(pts, t)["T"], other.evaluate(pts, t)["T"], rtol=0, atol=1e-10)
    assert a.nusselt(0.025)[0] > 1.2  # convection happened (measured 1.26; conduction alone keeps 1)
    with pytest.raises(ValueError, match="no steady state"):
        a.nusselt(np.inf)


def test_reversing_reference_is_the_steady_one_for_a_long_period_at_small_times():
    """For t ≪ P the amplitude is 1 to O((t/P)²): the mean amplitude up to t is short of 1 by
    (πt/P)²/6 = 6.6e-8 at t = 0.01, P = 50, and the Nusselt numbers differ by less (measured
    2.0e-8), not by the 1e-3 of a wrong amplitude or sign."""
    steady, slow = ConvectionReference(20.0), ConvectionReference(20.0, period=50.0)
    t = 0.01
    rel = abs(slow.nusselt(t)[0] - steady.nusselt(t)[0]) / steady.nusselt(t)[0]
    assert 1e-9 < rel < (np.pi * t / 50.0) ** 2 / 6, rel


# ------------------------------------------------------------------ the materials
def test_material_shapes_and_their_exact_positions():
    disk = Material("disk")
    pts = initial_points(200, 0.0, 0)
    assert abs(disk.initial(pts).mean() - disk.area) < 2e-3 and abs(disk.area - np.pi * 0.0225) < 1e-15
    assert abs(Material("layer").initial(pts).mean() - 0.5) < 3e-3
    flow = Flow(100.0, 0.04)
    # at t = P the exact material is the initial one; at P/2 it has moved but kept its area
    np.testing.assert_array_equal(disk.exact(pts, 0.04, flow), disk.initial(pts))
    half = disk.exact(pts, 0.02, flow)
    assert np.mean(half != disk.initial(pts)) > 0.02 and abs(half.mean() - disk.area) < 3e-3
    with pytest.raises(ValueError, match="unknown material 'cube'; allowed: layer, disk"):
        Material("cube")


# ------------------------------------------------------------------ Eulerian transport
def _transport_error(method, n, dt=2e-4, t_end=0.01):
    """Advect a smooth indicator C0 = cos(πx) cos(πz) (even at every wall) with the grid
    method's own operators (ESDIRK4, the T block frozen), against the exact value at the
    foot of the backward trajectory: RMS error at t_end."""
    from mmsph_core.integrators import integrator

    # the material block exists; its initial field is replaced below
    run = grid_model(method, n, Flow(20.0, 0.04), radius=3.9 / n, material=Material("layer"))
    model, start = run.model, run.start
    N = n * n
    nT = model.n_moments * N
    pts = start.x
    x, z = np.pi * pts[:, 0], np.pi * pts[:, 1]
    moments = {"f": np.cos(x) * np.cos(z), "fx": -np.pi * np.sin(x) * np.cos(z),
               "fy": -np.pi * np.cos(x) * np.sin(z), "fxy": np.pi**2 * np.sin(x) * np.sin(z)}
    y = np.concatenate([model.initial_state(start)[:nT]] + [moments[m] for m in model.method.moments(2)])

    class Material_only:
        def operator(self, t):
            M, c = model.operator(start.moved(start.x, t))
            return M[nT:, nT:], c[nT:]

    st = integrator("esdirk4")
    yc, t = y[nT:], 0.0
    while t < t_end - 1e-15:
        yc = st.step(Material_only(), t, dt, yc)
        t += dt
    back, _ = model.flow.advect(pts, t_end, 0.0, 0.002)
    exact = np.cos(np.pi * back[:, 0]) * np.cos(np.pi * back[:, 1])
    return float(np.sqrt(np.mean((yc[:N] - exact) ** 2)))


@pytest.mark.parametrize("method,order", [("fd", 4), ("ido", 4)])
def test_grid_indicator_transport_converges_at_its_order(method, order):
    e = [_transport_error(method, n) for n in (16, 32)]
    assert np.log2(e[0] / e[1]) > order - 0.5, e


@pytest.mark.parametrize("method", ["fd", "ido", "mado"])
def test_transport_keeps_a_constant_exactly(method):
    """The advection of a constant indicator is zero, to rounding, on the grids and on a
    fixed cloud (all walls even)."""
    n = 12
    flow = Flow(100.0, 0.04)
    if get_method(method).lattice:
        run = grid_model(method, n, flow, radius=3.9 / n, material=Material("disk"))
    else:
        run = particle_model(method, initial_points(n, 0.2, 0), flow, radius=3 * 0.7 / n, h=0.7 / n, moving=False,
                             material=Material("disk"))
    model = run.model
    M, c = model.operator(run.start.moved(run.start.x, 0.013))
    nT = model.n_moments * n * n
    ones = EulerianOperator.material_state(np.ones(n * n), model.n_moments)
    rate = M[nT:, nT:] @ ones + c[nT:]
    assert np.abs(rate).max() < 1e-9 * abs(flow.amplitude(0.013)) * 100 * n, np.abs(rate).max()


# ------------------------------------------------------------------ the sector test
def _strained(n, P, t, noise=0.0):
    return Flow(100.0, P).advect(initial_points(n, noise, 0), 0.0, t)[0]


def _mado_block(pts, h, stabilise):
    n = int(round(np.sqrt(len(pts))))
    re = 3 * h / n
    m = get_method("mado")
    s = settings(re, cond_max=1e6).with_(boundary=MIRROR_T)
    T = m.diffusion_targets(2)
    op = m.build(pts, T, s)
    if stabilise:
        op, report = stabilised(op, lambda r, rows: m.build(pts, T, s.with_(neighbors=Radius(r), only=rows)), re, T,
                                pts)
    return op, T


@pytest.mark.parametrize("noise", [0.0, 0.2])
def test_the_stabilised_operator_is_exact_on_polynomials_of_its_degree(noise):
    """A strained cloud (P = 0.04, t = P/2): the sector-stabilised block still reproduces
    ∇² and ∂∇² of every monomial of degree ≤ 5 (targets whose support has no wall image)."""
    pts = _strained(16, 0.04, 0.02, noise)
    op, T = _mado_block(pts, 1.0, stabilise=True)
    far = np.all((pts > 3 * 1.6 / 16) & (pts < 1 - 3 * 1.6 / 16), axis=1)
    assert far.sum() > 10
    x, z = pts[:, 0] - 0.5, pts[:, 1] - 0.5
    for a in range(6):
        for b in range(6 - a):
            def d(p, q):  # ∂x^p ∂z^q of x^a z^b
                if p > a or q > b:
                    return np.zeros_like(x)
                return (np.prod(range(a - p + 1, a + 1)) * np.prod(range(b - q + 1, b + 1))
                        * x ** (a - p) * z ** (b - q))
            moments = np.array([d(0, 0), d(1, 0), d(0, 1)])
            lap = d(2, 0) + d(0, 2)
            want = {"lap": lap, "lap_x": d(3, 0) + d(1, 2), "lap_y": d(2, 1) + d(0, 3)}
            for t in T:
                got = op.matrices[t] @ moments.ravel()  # the linear part: the offsets carry the wall values
                np.testing.assert_allclose(got[far], want[t][far], rtol=0, atol=1e-8 * max(1, np.abs(want[t]).max()))


def test_the_sector_test_leaves_the_lattice_alone():
    pts = initial_points(16, 0.0, 0)
    op, T = _mado_block(pts, 1.3, stabilise=False)
    assert np.all(sector_scores(own_blocks(op, T)) < 0)


def test_on_the_most_strained_cloud_the_stabilised_operator_has_no_growing_mode():
    """n = 32, h = 1.3, the cloud at P/2 of P = 0.04: the plain block has an eigenvalue with
    real part +2.3e2 (measured), the stabilised one none above 1e-6 |λ|max (its largest
    real part is the slowest physical decay, −π²)."""
    pts = _strained(32, 0.04, 0.02)
    largest = {}
    for stab in (False, True):
        op, T = _mado_block(pts, 1.3, stab)
        B = op.block(T).A
        lam_max = abs(spla.eigs(B, k=1, which="LM", return_eigenvectors=False, maxiter=20000, tol=1e-6)[0])
        ev = spla.eigs(B, k=6, which="LR", return_eigenvectors=False, maxiter=20000, tol=1e-9)
        largest[stab] = (float(ev.real.max()), lam_max)
    assert largest[False][0] > 10, largest
    assert largest[True][0] <= 1e-6 * largest[True][1], largest


# ------------------------------------------------------------------ the spec
def test_bad_material_inputs_are_refused_or_warned():
    from pipeline.registry import SCENES
    from pipeline.spec import SpecError

    with pytest.raises(SpecError, match="params.period.*>= 0"):
        _spec("period = -0.01")
    with pytest.raises(SpecError, match="params.label.*'disk'"):
        _spec('label = "cube"')
    spec = _spec('method = "ido"\nregularise = "shift"')
    assert any("regularise applies to moving particles only" in w for w in SCENES["convection"].warnings(spec))
    spec = _spec('method = "ido"\nmoving = true')
    assert any("moving = true does not apply" in w and "mado" in w for w in SCENES["convection"].warnings(spec))
    assert not any("moving = true" in w for w in SCENES["convection"].warnings(_spec('method = "ido"')))


def test_the_stabilised_operator_is_a_fit_with_the_grown_radii():
    """What ``stabilised`` returns (the flagged rows refitted, round by round, and put back
    once) is, to rounding, one fit of every point with the radii it ended with."""
    pts = _strained(16, 0.04, 0.02)
    re = 3 * 1.0 / 16
    m = get_method("mado")
    s = settings(re, cond_max=1e6).with_(boundary=MIRROR_T)
    T = m.diffusion_targets(2)
    op = m.build(pts, T, s)
    grown = {}

    def refit(r, rows):
        grown["r"] = r
        return m.build(pts, T, s.with_(neighbors=Radius(r), only=rows))

    stab, report = stabilised(op, refit, re, T, pts)
    assert report.n_flagged > 0 and report.n_left == 0
    once = m.build(pts, T, s.with_(neighbors=Radius(grown["r"])))
    for t in T:
        diff = abs(stab.matrices[t] - once.matrices[t]).max()
        assert diff <= 1e-12 * abs(once.matrices[t]).max(), (t, diff)
        np.testing.assert_allclose(stab.offsets[t], once.offsets[t], rtol=0, atol=1e-12 * np.abs(once.offsets[t]).max())
    np.testing.assert_allclose(stab.diagnostics.radius, grown["r"], rtol=1e-12)


# ------------------------------------------------------------------ the indicator's start
@pytest.mark.parametrize("shape", ["disk", "layer"])
def test_a_materials_level_function_is_its_shape_and_its_derivatives_are_exact(shape):
    """``level`` is negative exactly inside the shape (``initial``), the disk's is the
    signed distance (−0.15 at the centre (0.5, 0.75), unit gradient), and d_x, d_z, d_xz are
    the derivatives of d (central differences agree to 1e-6)."""
    m = Material(shape)
    pts = initial_points(64, 0.3, 1)
    lv = m.level(pts)
    np.testing.assert_array_equal(lv["d"] < 0, m.initial(pts) == 1)
    h = 1e-5
    shifted = {(a, b): m.level(pts + np.array([a * h, b * h]))["d"] for a in (-1, 0, 1) for b in (-1, 0, 1)}
    np.testing.assert_allclose(lv["dx"], (shifted[1, 0] - shifted[-1, 0]) / (2 * h), rtol=0, atol=1e-6)
    np.testing.assert_allclose(lv["dz"], (shifted[0, 1] - shifted[0, -1]) / (2 * h), rtol=0, atol=1e-6)
    dxz = (shifted[1, 1] - shifted[1, -1] - shifted[-1, 1] + shifted[-1, -1]) / (4 * h * h)
    np.testing.assert_allclose(lv["dxz"], dxz, rtol=1e-4, atol=1e-3)
    if shape == "disk":
        assert m.level(np.array([[0.5, 0.75]]) + 1e-12)["d"][0] == pytest.approx(-0.15)
        np.testing.assert_allclose(np.hypot(lv["dx"], lv["dz"]), 1.0, rtol=1e-12)


@pytest.mark.parametrize("method", ["fd", "ido"])
def test_a_grid_method_starts_from_the_material_smoothed_over_one_spacing_and_classifies_at_one_half(method):
    """The Eulerian indicator starts smoothed over one spacing with its exact derivative
    moments (Material.smooth), so that classified at ½ it is the material exactly; a value
    just below ½ is outside, ½ and above inside."""
    n = 24
    run = grid_model(method, n, Flow(100.0, 0.04), radius=3.9 / n, material=Material("disk"))
    model, start = run.model, run.start
    pts = start.x
    N = n * n
    y = model.initial_state(start)
    nT = model.n_moments * N
    smooth = Material("disk").smooth(pts, 1.0 / n)
    for k, moment in enumerate(model.method.moments(2)):
        np.testing.assert_array_equal(y[nT + k * N: nT + (k + 1) * N], smooth[moment])
    indicator = y[nT:nT + N]
    assert np.any((indicator > 0.05) & (indicator < 0.95))  # smooth across the interface, not a step
    np.testing.assert_array_equal(model.material_label(start, y), Material("disk").initial(pts))
    probe = y.copy()
    probe[nT:nT + 4] = [0.45, 0.4999, 0.5, 0.55]
    np.testing.assert_array_equal(model.material_label(start, probe)[:4], [0.0, 0.0, 1.0, 1.0])


def test_the_reversing_reference_is_what_an_independent_solver_gives():
    """The Galerkin reference of the reversing flow against IDO on the grid (n = 16, the
    automatic step), which knows nothing of the Galerkin system: err_T at P/2 and at P is
    IDO's spatial error (measured 1.4e-4 and 1.6e-4, table materials), far below what a
    flow that does not reverse would give."""
    from pipeline.cases import run_case

    ds = run_case("convection", _case(method="ido", n=16, peclet=100.0, period=0.04, time_unit="period",
                                      output_times=[0.5, 1.0]))
    assert int(ds.blew_up) == 0
    assert np.all(ds["err_T"].values < 1e-3), ds["err_T"].values
