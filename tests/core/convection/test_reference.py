"""Tests of the spectral reference solution of kinematic thermal convection
(mmsph_core.convection.reference, eqs. 39-43).

The solution is checked against the PDE pointwise (steady and transient), an independent
finite-difference solver, the exact half-turn symmetry and self-convergence between two
truncations; the reversing flow's reference between two accuracies and truncations."""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mmsph_core.convection import initial_points
from mmsph_core.convection.flow import velocity, velocity_gradient
from mmsph_core.convection.galerkin import auto_modes
from mmsph_core.convection.reference import ConvectionReference, FIELDS

from support.flow import _midpoint, _project, _vel


PI = np.pi


def _interior(rng, n, margin=0.02):
    return rng.uniform(margin, 1 - margin, size=(n, 2))


def _relative(a, b):
    return np.abs(np.asarray(a) - np.asarray(b)) / np.abs(np.asarray(b))


def test_pure_diffusion_keeps_linear_profile():
    ref = ConvectionReference(0.0)
    assert np.all(ref.coefficients(np.array([0.0, 0.1, 2.0, np.inf])) == 0.0)
    p = np.random.default_rng(2).uniform(0, 1, (40, 2))
    f = ref.evaluate(p, 0.3, FIELDS)
    np.testing.assert_array_equal(f["T"], 1 - p[:, 1])
    np.testing.assert_array_equal(f["Tz"], -1.0)
    for k in ("Tx", "lapT", "lapT_x", "lapT_z"):
        np.testing.assert_array_equal(f[k], 0.0)
    assert ref.nusselt(0.5) == (1.0, 1.0) and ref.nusselt(np.inf) == (1.0, 1.0)


# --------------------------------------------------------------------------- time integration
def test_transient_matches_dense_expm_and_is_order_independent():
    ref = ConvectionReference(30.0, (10, 9))
    L = ref.operator.toarray()
    times = np.array([0.05, 0.001, 0.02, 0.0, 0.3])          # unsorted on purpose
    got = ref.coefficients(times)
    for k, t in enumerate(times):
        a = ref.steady + scipy.linalg.expm(L * t) @ (-ref.steady)
        full = np.zeros(ref.modes)
        full[ref.mode_m, ref.mode_n - 1] = a
        np.testing.assert_allclose(got[k], full, rtol=0, atol=1e-13)
    assert np.all(got[3] == 0.0)                              # a(0) = 0, T = 1 - z
    # a later call from a fresh object, scalar times, same answers
    fresh = ConvectionReference(30.0, (10, 9))
    np.testing.assert_allclose(fresh.coefficients(0.02), got[2], rtol=0, atol=1e-15)
    # t -> inf: the transient settles to the steady state (energy decays >= exp(-pi^2 t))
    np.testing.assert_allclose(ref.coefficients(50.0), ref.coefficients(np.inf), rtol=0, atol=1e-17)


def test_many_output_times_and_checkpoint_reuse():
    ref = ConvectionReference(30.0, (10, 9))
    L = ref.operator.toarray()
    times = np.linspace(0.0, 0.4, 201)                        # more than the checkpoint cap
    got = ref.coefficients(times)
    again = ref.coefficients(times[[150, 7, 60]])             # served from thinned checkpoints
    for k, t in zip([7, 60, 150, 200], times[[7, 60, 150, 200]]):
        a = ref.steady + scipy.linalg.expm(L * t) @ (-ref.steady)
        np.testing.assert_allclose(got[k][ref.mode_m, ref.mode_n - 1], a, rtol=0, atol=1e-13)
    np.testing.assert_allclose(again, got[[150, 7, 60]], rtol=0, atol=1e-14)


def test_transient_satisfies_pde_pointwise():
    """dT/dt (4th-order central difference in time) = lapT - u Tx - w Tz at t = 0.01."""
    U, t, h = 100.0, 0.01, 2e-4
    ref = ConvectionReference(U)
    p = _interior(np.random.default_rng(3), 60)
    T = {s: ref.evaluate(p, t + s * h)["T"] for s in (-2, -1, 1, 2)}
    dTdt = (8 * (T[1] - T[-1]) - (T[2] - T[-2])) / (12 * h)
    f = ref.evaluate(p, t, ("Tx", "Tz", "lapT"))
    u, w = velocity(p, U)
    rhs = f["lapT"] - u * f["Tx"] - w * f["Tz"]
    scale = np.abs(rhs).max()
    # truncation h^4 |d^5T/dt^5| / 30 with rates |lambda| <~ 1e3 at this time, plus rounding eps / h
    assert np.abs(dTdt - rhs).max() < 1e-6 * scale
    assert scale > 10.0                                     # the transient is not trivial


# --------------------------------------------------------------------------- fields
def test_evaluate_derivatives_match_finite_differences():
    ref = ConvectionReference(100.0)
    p = _interior(np.random.default_rng(4), 30, margin=0.05)
    h = 1e-4
    for t in (0.01, np.inf):
        f = ref.evaluate(p, t, FIELDS)
        for k, (d, dlap) in enumerate([("Tx", "lapT_x"), ("Tz", "lapT_z")]):
            e = np.zeros(2)
            e[k] = h
            fp, fm = ref.evaluate(p + e, t, ("T", "lapT")), ref.evaluate(p - e, t, ("T", "lapT"))
            np.testing.assert_allclose(f[d], (fp["T"] - fm["T"]) / (2 * h),
                                       atol=1e-5 * np.abs(f[d]).max())
            np.testing.assert_allclose(f[dlap], (fp["lapT"] - fm["lapT"]) / (2 * h),
                                       atol=1e-5 * np.abs(f[dlap]).max())
        # lapT against the 5-point Laplacian of T
        g = 2e-3
        lap = -4 * f["T"]
        for e in ([g, 0], [-g, 0], [0, g], [0, -g]):
            lap = lap + ref.evaluate(p + np.array(e), t)["T"]
        np.testing.assert_allclose(f["lapT"], lap / g ** 2, atol=1e-3 * np.abs(f["lapT"]).max())


def test_boundary_conditions_hold():
    ref = ConvectionReference(100.0)
    s = np.linspace(0, 1, 23)
    for t in (0.01, np.inf):
        bot = ref.evaluate(np.c_[s, np.zeros_like(s)], t)["T"]
        top = ref.evaluate(np.c_[s, np.ones_like(s)], t)["T"]
        side = ref.evaluate(np.r_[np.c_[np.zeros_like(s), s], np.c_[np.ones_like(s), s]], t, ("Tx",))
        np.testing.assert_allclose(bot, 1.0, atol=1e-13)
        np.testing.assert_allclose(top, 0.0, atol=1e-13)
        np.testing.assert_allclose(side["Tx"], 0.0, atol=1e-12)


def test_steady_state_pde_residual_is_the_truncation_tail():
    """R = u.grad T - lap T of the truncated steady solution is a trig polynomial in modes
    m <= M, n <= N + 1. Galerkin: its retained part vanishes; the dropped part (the
    truncation error) bounds |R| pointwise and must be tiny."""
    U = 100.0
    ref = ConvectionReference(U)
    M, N = ref.modes
    q = 2 * (max(M, N) + 2)
    x, wx = _midpoint(q)
    X, Z = np.meshgrid(x, x, indexing="ij")
    grid = np.c_[X.ravel(), Z.ravel()]

    def residual(pts):
        f = ref.evaluate(pts, np.inf, ("Tx", "Tz", "lapT"))
        u, w = velocity(pts, U)
        return u * f["Tx"] + w * f["Tz"] - f["lapT"], np.abs(u * f["Tx"]) + np.abs(w * f["Tz"])

    R, size = residual(grid)
    c = _project(R.reshape(q, q), x, wx, x, wx, M + 1, N + 1)
    scale = size.max()
    retained = np.zeros_like(c, dtype=bool)
    retained[:M, :N] = True
    assert np.abs(c[retained]).max() < 1e-11 * scale         # Galerkin orthogonality
    tail = np.abs(c[~retained]).sum()
    assert tail < 1e-10 * scale                              # truncation is adequate
    p = _interior(np.random.default_rng(5), 400, margin=0.0)
    Rp, _ = residual(p)
    assert np.abs(Rp).max() <= tail + 1e-11 * scale          # pointwise bound
    # the check has teeth: an under-resolved truncation leaves a large residual
    coarse = ConvectionReference(U, 16)
    f = coarse.evaluate(p, np.inf, ("Tx", "Tz", "lapT"))
    u, w = velocity(p, U)
    assert np.abs(u * f["Tx"] + w * f["Tz"] - f["lapT"]).max() > 1e-4 * scale


# --------------------------------------------------------------------------- symmetry
def test_half_turn_symmetry_mean_temperature_and_equal_nusselt():
    """(x, z) -> (1 - x, 1 - z), T -> 1 - T maps the problem to itself, so a_mn = 0 for
    m + n odd, the mean of T is 1/2 and nu_top = nu_bot at every time (checked on the
    full, unreduced system)."""
    full = ConvectionReference(100.0, (44, 47), reduce_symmetry=False)
    red = ConvectionReference(100.0, (44, 47))
    times = np.array([0.003, 0.01, np.inf])
    a = full.coefficients(times)
    mm, nn = np.meshgrid(np.arange(44), np.arange(1, 48), indexing="ij")
    assert np.abs(a[:, (mm + nn) % 2 == 1]).max() < 1e-15
    np.testing.assert_allclose(a, red.coefficients(times), rtol=0, atol=1e-13)
    top, bot = full.nusselt(times)
    np.testing.assert_allclose(top, bot, rtol=1e-10)
    np.testing.assert_allclose(full.mean_T(times), 0.5, rtol=0, atol=1e-15)
    p = np.random.default_rng(6).uniform(0, 1, (50, 2))
    T1 = full.evaluate(p, 0.01)["T"]
    T2 = full.evaluate(1 - p, 0.01)["T"]
    np.testing.assert_allclose(T1 + T2, 1.0, atol=1e-13)


def test_closed_forms_of_nusselt_and_mean_on_a_general_state():
    """The m = 0 closed forms against quadrature of evaluate(), on random coefficients
    without the symmetry (so that nu_top != nu_bot and mean T != 1/2 are possible)."""
    ref = ConvectionReference(0.0, (5, 6), reduce_symmetry=False)
    ref.steady = np.random.default_rng(8).normal(size=ref.steady.size)   # U = 0: a(t) = steady
    x, wx = _midpoint(16)
    top = ref.evaluate(np.c_[x, np.ones_like(x)], np.inf, ("Tz",))["Tz"]
    bot = ref.evaluate(np.c_[x, np.zeros_like(x)], np.inf, ("Tz",))["Tz"]
    nu_top, nu_bot = ref.nusselt(np.inf)
    assert abs(nu_top - (-wx @ top)) < 1e-12 and abs(nu_bot - (-wx @ bot)) < 1e-12
    assert abs(nu_top - nu_bot) > 1e-3
    # midpoint rule: exact for the cosines in x; Gauss-Legendre for 1 - z and sin(n pi z)
    g, wg = np.polynomial.legendre.leggauss(40)
    zq, wq = (g + 1) / 2, wg / 2
    Xq, Zq = np.meshgrid(x, zq, indexing="ij")
    Tq = ref.evaluate(np.c_[Xq.ravel(), Zq.ravel()], np.inf)["T"].reshape(16, -1)
    mean = wx @ Tq @ wq
    assert abs(ref.mean_T(np.inf) - mean) < 1e-13 and abs(mean - 0.5) > 1e-3


# --------------------------------------------------------------------------- convergence
def _finer(modes):
    return tuple(int(math.ceil(1.5 * k)) for k in modes)


@pytest.mark.parametrize("U, times", [
    (10.0, [0.01, 0.05, np.inf]),
    (100.0, [0.01, 0.05, np.inf]),
    (400.0, [0.01, 0.05, np.inf]),
])
def test_self_convergence_of_nusselt(U, times):
    times = np.array(times)
    ref = ConvectionReference(U)
    assert ref.modes == auto_modes(U)                        # rule needed no enlargement
    fine = ConvectionReference(U, _finer(ref.modes))
    top, bot = ref.nusselt(times)
    ftop, fbot = fine.nusselt(times)
    assert np.all(_relative(top, ftop) < 1e-11) and np.all(_relative(bot, fbot) < 1e-11)
    assert np.all(ref.truncation_tail(times) < 1e-13)


@pytest.mark.slow
@pytest.mark.parametrize("U", [1000.0, 2000.0])
def test_self_convergence_of_nusselt_high_peclet(U):
    times = np.array([0.002, 0.01, np.inf])
    ref = ConvectionReference(U)
    fine = ConvectionReference(U, _finer(ref.modes))
    assert np.all(_relative(ref.nusselt(times)[0], fine.nusselt(times)[0]) < 1e-11)


def test_under_resolved_truncation_is_detected():
    good = ConvectionReference(400.0)
    bad = ConvectionReference(400.0, 40)
    assert _relative(bad.nusselt(np.inf)[0], good.nusselt(np.inf)[0]) > 1e-8
    assert bad.truncation_tail(np.inf) > 1e-8


def test_pointwise_fields_converge():
    U = 400.0
    ref = ConvectionReference(U)
    fine = ConvectionReference(U, _finer(ref.modes))
    p = np.random.default_rng(7).uniform(0, 1, (300, 2))
    for t in (0.01, np.inf):
        a, b = ref.evaluate(p, t, FIELDS), fine.evaluate(p, t, FIELDS)
        assert np.abs(a["T"] - b["T"]).max() < 1e-12
        for k in ("Tx", "Tz", "lapT", "lapT_x", "lapT_z"):
            assert np.abs(a[k] - b[k]).max() < 1e-10 * np.abs(b[k]).max(), k


# --------------------------------------------------------------------------- known values
def test_known_nusselt_values_and_flux_identity():
    nu = {U: ConvectionReference(U).nusselt(np.inf)[0] for U in (10.0, 100.0, 400.0)}
    # pinned values (converged to ~1e-14, see the self-convergence test)
    assert abs(nu[10.0] - 1.80430790531392) < 1e-12
    assert abs(nu[100.0] - 6.05650174669897) < 1e-12
    assert abs(nu[400.0] - 12.0594619453428) < 1e-11
    assert 3 < nu[100.0] < 10
    assert 1.8 < nu[400.0] / nu[100.0] < 2.2                 # boundary-layer scaling Nu ~ U^1/2
    # steady flux identity Nu = 1 + integral of w T over the box = 1 + U a_11 / 4
    for U, v in nu.items():
        a = ConvectionReference(U).coefficients(np.inf)
        assert abs(v - (1 + U * a[1, 0] / 4)) < 1e-12 * v


def _fd_steady_nusselt(U, n):
    """Independent 2nd-order finite-difference steady solver on an (n+1)^2 node grid."""
    h = 1.0 / n
    xs = np.arange(n + 1) * h
    zs = np.arange(1, n) * h                                   # interior z nodes (Dirichlet rows removed)
    X, Z = np.meshgrid(xs, zs, indexing="ij")
    u, w = _vel(X, Z, U)
    nx, nz = n + 1, n - 1
    idx = np.arange(nx * nz).reshape(nx, nz)
    rows, cols, vals = [], [], []
    rhs = np.zeros(nx * nz)

    def add(r, c, v):
        rows.append(r.ravel()); cols.append(c.ravel()); vals.append(np.broadcast_to(v, r.shape).ravel())

    add(idx, idx, np.full(idx.shape, -4.0 / h ** 2))
    # x neighbours with mirror ghosts (dT/dx = 0)
    left = np.r_[1, np.arange(0, nx - 1)]
    right = np.r_[np.arange(1, nx), nx - 2]
    cl = 1 / h ** 2 + u / (2 * h)
    cr = 1 / h ** 2 - u / (2 * h)
    add(idx, idx[left, :], cl)
    add(idx, idx[right, :], cr)
    cd = 1 / h ** 2 + w / (2 * h)                              # neighbour below
    cu = 1 / h ** 2 - w / (2 * h)                              # neighbour above
    add(idx[:, 1:], idx[:, :-1], cd[:, 1:])
    add(idx[:, :-1], idx[:, 1:], cu[:, :-1])
    rhs[idx[:, 0]] -= cd[:, 0] * 1.0                           # T = 1 at z = 0 (T = 0 at top)
    A = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(nx * nz, nx * nz))
    T = spla.spsolve(A, rhs).reshape(nx, nz)
    dTdz = (-3 * 1.0 + 4 * T[:, 0] - T[:, 1]) / (2 * h)
    wts = np.full(nx, h)
    wts[[0, -1]] = h / 2
    return -(wts @ dTdz)


def test_independent_finite_difference_solver_agrees():
    """A 2nd-order FD solver converges to the spectral steady Nu (errors fall by 4 per halving)."""
    U = 100.0
    nu = ConvectionReference(U).nusselt(np.inf)[1]
    n1, n2 = _fd_steady_nusselt(U, 128), _fd_steady_nusselt(U, 256)
    assert 0.24 < (n2 - nu) / (n1 - nu) < 0.26                 # h^2 convergence to *this* limit
    rich = (4 * n2 - n1) / 3                                   # error expansion in h^2
    assert abs(rich - nu) < 3e-5 * nu                          # measured 1.3e-5 (h^4 term)


# --------------------------------------------------------------------------- input checking
@pytest.mark.parametrize("bad", [-1.0, np.nan, np.inf, "100", None])
def test_bad_peclet(bad):
    with pytest.raises(ValueError, match="peclet"):
        ConvectionReference(bad)
    with pytest.raises(ValueError, match="peclet"):
        velocity(np.array([[0.5, 0.5]]), bad)
    with pytest.raises(ValueError, match="peclet"):
        velocity_gradient(np.array([[0.5, 0.5]]), bad)


def test_bad_points_fields_times_modes():
    ref = ConvectionReference(10.0)
    with pytest.raises(ValueError, match=r"1\.5"):
        ref.evaluate(np.array([[0.5, 0.5], [1.5, 0.2]]), 0.1)
    with pytest.raises(ValueError, match="box"):
        ref.evaluate(np.array([[0.5, -1e-9]]), 0.1)
    with pytest.raises(ValueError, match="shape"):
        ref.evaluate(np.zeros((3, 3)), 0.1)
    with pytest.raises(ValueError, match="finite"):
        ref.evaluate(np.array([[np.nan, 0.5]]), 0.1)
    with pytest.raises(ValueError, match="'Txx'.*allowed"):
        ref.evaluate(np.array([[0.5, 0.5]]), 0.1, ("T", "Txx"))
    with pytest.raises(ValueError, match="-0.1"):
        ref.coefficients(-0.1)
    with pytest.raises(ValueError, match=">= 0"):
        ref.nusselt(np.array([0.1, np.nan]))
    with pytest.raises(ValueError, match="modes"):
        ConvectionReference(10.0, (1, 5))
    with pytest.raises(ValueError, match="modes"):
        ConvectionReference(10.0, 2.5)


def test_array_and_scalar_outputs():
    ref = ConvectionReference(10.0)
    times = np.array([0.0, 0.01, np.inf])
    top, bot = ref.nusselt(times)
    assert top.shape == bot.shape == (3,) and top[0] == 1.0
    assert isinstance(ref.nusselt(0.01)[0], float) and isinstance(ref.mean_T(0.01), float)
    assert ref.coefficients(times).shape == (3, *ref.modes)
    assert ref.coefficients(0.01).shape == ref.modes
    assert ref.nusselt(0.01)[0] == top[1]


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
