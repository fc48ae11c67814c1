"""The sector test of mmsph_core.stabilise: on blocks and operators built by hand, where the
right answer is known (the scores against the eigenvalues, the pair test, which stencils a
failing pair refits), and on the mado diffusion block of clouds strained by the reversing
flow (exact on polynomials, the lattice left alone, no growing mode, one fit with the grown
radii)."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mmsph_core.convection import initial_points
from mmsph_core.convection.flow import Flow
from mmsph_core.convection.problem import MIRROR_T
from mmsph_core.lsq import Radius
from mmsph_core.methods import get_method
from mmsph_core.operator import Operator
from mmsph_core.stabilise import own_blocks, sector_scores, stabilised

from support.convection_models import settings


def _exact_scores(blocks: np.ndarray) -> np.ndarray:
    """``max (Re μ + |Im μ|)`` over the eigenvalues μ of each block: > 0 outside the left 45° sector."""
    mu = np.linalg.eigvals(blocks)
    return np.max(mu.real + np.abs(mu.imag), axis=1)


def _rotation(size: int, shift: float = -1.0, spin: float = 1.0) -> np.ndarray:
    """``shift·I + spin·C`` with C the cyclic permutation: eigenvalues shift + spin·e^(2πik/size),
    Gershgorin discs of centre ``shift`` and radius ``spin``."""
    return shift * np.eye(size) + spin * np.roll(np.eye(size), 1, axis=1)


def test_sector_scores_are_the_eigenvalues_distance_outside_the_45_degree_sector():
    """Eigenvalues −1 ± 2i lie outside the sector |arg(−μ)| ≤ 45° (score Re μ + |Im μ| = +1),
    −1 ± 0.5i inside (−0.5), a real −3 inside; a block that passes may get a bound of its
    score instead (negative, at least the score)."""
    blocks = np.array([[[-1.0, 2.0], [-2.0, -1.0]],
                       [[-1.0, 0.5], [-0.5, -1.0]],
                       [[-3.0, 0.0], [0.0, -5.0]]])
    got = sector_scores(blocks)
    assert got[0] == pytest.approx(1.0, abs=1e-12)
    assert -0.5 - 1e-12 <= got[1] <= 0.0 and got[2] == -3.0


def test_the_gershgorin_shortcut_never_passes_a_block_with_an_eigenvalue_outside_the_sector():
    """The discs bound Re μ + |Im μ| by D_jj + 2 R_j, not D_jj + R_j: a rotation of 8 with
    discs of centre −1 and radius 1 (D + R = 0) has the eigenvalue −1 + e^(iπ/4), whose
    score is √2 − 1 > 0. On random blocks with large imaginary parts the score has the sign
    of the eigenvalues' and equals it wherever it is positive."""
    np.testing.assert_allclose(sector_scores(_rotation(8)[None]), [np.sqrt(2) - 1], rtol=1e-12)
    rng = np.random.default_rng(0)
    blocks = np.concatenate([
        _rotation(8, shift, spin)[None] + 0.05 * rng.normal(size=(1, 8, 8))
        for shift, spin in zip(rng.uniform(-3, -0.2, 200), rng.uniform(0.1, 3, 200))])
    got, want = sector_scores(blocks), _exact_scores(blocks)
    assert (want > 0).sum() > 20 and (want < 0).sum() > 20  # both kinds are there
    np.testing.assert_array_equal(got > 0, want > 0)
    np.testing.assert_allclose(got[want > 0], want[want > 0], rtol=1e-10)
    assert np.all(got[want <= 0] >= want[want <= 0] - 1e-12)  # an upper bound where it is negative


def _line_operator(A: np.ndarray) -> Operator:
    A = sp.csr_matrix(A)
    return Operator("mado", 1, 1, {"lap": A}, {"lap": np.zeros(A.shape[0])})


def _refit_to_stable(calls: list):
    """A refit that records the rows it was asked for and gives them the stable row −1 on the diagonal."""
    def refit(radii, rows):
        calls.append((np.array(rows), np.array(radii)))
        N = len(radii)
        D = sp.csr_matrix((-np.ones(len(rows)), (rows, rows)), shape=(N, N))
        return _line_operator(D)
    return refit


def test_a_pair_whose_own_blocks_pass_but_whose_pair_block_fails_is_refitted():
    """Points 0, 1 and 2, 3 are nearest pairs; every own block is −1 (stable), but the pair
    block of 0 and 1, [[−1, 3], [3, −1]], has the eigenvalue +2: both its stencils are
    refitted with a larger radius, the stable pair 2, 3 is left alone."""
    points = np.array([[0.0], [0.1], [1.0], [1.1]])
    A = np.array([[-1.0, 3.0, 0.0, 0.0], [3.0, -1.0, 0.0, 0.0],
                  [0.0, 0.0, -1.0, 0.5], [0.0, 0.0, 0.5, -1.0]])
    calls = []
    op, report = stabilised(_line_operator(A), _refit_to_stable(calls), 0.2, ["lap"], points)
    assert [list(rows) for rows, _ in calls] == [[0, 1]]
    np.testing.assert_allclose(calls[0][1], [0.25, 0.25, 0.2, 0.2])  # grown by 1.25
    assert report.n_flagged == 2 and report.n_left == 0 and report.max_factor == 1.25
    np.testing.assert_array_equal(op.matrices["lap"].toarray()[2:], A[2:])


def test_a_failing_pair_refits_the_partner_too():
    """Point 0's nearest particle is 1, but 1's nearest is 2: only row 0 fails (its pair with
    1), and its partner 1 is refitted with it, or the pair stays as it was on one side."""
    points = np.array([[0.0], [0.3], [0.5]])
    A = np.array([[-1.0, 3.0, 0.0], [3.0, -1.0, 0.2], [0.0, 0.2, -1.0]])
    calls = []
    op, report = stabilised(_line_operator(A), _refit_to_stable(calls), 0.2, ["lap"], points)
    assert [list(rows) for rows, _ in calls] == [[0, 1]]
    np.testing.assert_allclose(calls[0][1], [0.25, 0.25, 0.2])
    assert report.n_flagged == 2 and report.n_left == 0


@pytest.mark.parametrize("size", [1, 2, 3])
def test_blocks_on_the_lattice_like_the_diffusion_blocks_pass(size):
    """Symmetric negative definite blocks (a diffusion operator's on the lattice) never fail."""
    rng = np.random.default_rng(size)
    M = rng.normal(size=(50, size, size))
    blocks = -np.einsum("kij,klj->kil", M, M) - 0.1 * np.eye(size)
    assert np.all(sector_scores(blocks) < 0)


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


def _strained_mado_fit():
    """The cloud of n = 16 at P/2 of P = 0.04, mado's diffusion targets fitted at h = 1.0:
    ``(points, radius, method, settings, targets, operator)``."""
    pts = _strained(16, 0.04, 0.02)
    re = 3 * 1.0 / 16
    m = get_method("mado")
    s = settings(re, cond_max=1e6).with_(boundary=MIRROR_T)
    T = m.diffusion_targets(2)
    return pts, re, m, s, T, m.build(pts, T, s)


def test_the_stabilised_operator_is_a_fit_with_the_grown_radii():
    """What ``stabilised`` returns (the flagged rows refitted, round by round, and put back
    once) is, to rounding, one fit of every point with the radii it ended with."""
    pts, re, m, s, T, op = _strained_mado_fit()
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


def test_replace_rows_is_the_masked_sum_entry_for_entry():
    """Rows put back from two overlapping refits (the later one winning) give the matrix
    ``keep·A + Σ mask_r·sub_r``: in canonical form (indices sorted) the same pointers and
    indices, so the sparsity an LU orders by is the same, and the same values to rounding
    (a fit's repeated entries, from wall images, may be summed in another order)."""
    from mmsph_core.stabilise import replace_rows

    pts, re, m, s, T, op = _strained_mado_fit()
    first, second = np.arange(10, 60, 3), np.arange(40, 90, 5)  # 40 … 58 in both: the second wins
    subs = [(rows, m.build(pts, T, s.with_(neighbors=Radius(np.full(len(pts), re * f)), only=rows)))
            for rows, f in ((first, 1.25), (second, 1.5))]
    got = replace_rows(op, subs)
    owner = np.full(op.matrices[T[0]].shape[0], -1)
    for r, (rows, _) in enumerate(subs):
        owner[rows] = r
    for t in T:
        want = sp.diags((owner < 0).astype(float)) @ op.matrices[t]
        c = (owner < 0) * op.offsets[t]
        for r, (_, sub) in enumerate(subs):
            want = want + sp.diags((owner == r).astype(float)) @ sub.matrices[t]
            c = c + (owner == r) * sub.offsets[t]
        want = want.tocsr()
        want.sort_indices()
        A = got.matrices[t].copy()
        A.sort_indices()
        np.testing.assert_array_equal(A.indptr, want.indptr)
        np.testing.assert_array_equal(A.indices, want.indices)
        np.testing.assert_allclose(A.data, want.data, rtol=0, atol=1e-15 * np.abs(want.data).max())
        np.testing.assert_array_equal(got.offsets[t], c)
        assert abs(A[45] - subs[1][1].matrices[t][45]).max() == 0 and abs(A[19] - subs[0][1].matrices[t][19]).max() == 0
    np.testing.assert_array_equal(got.diagnostics.radius[45], re * 1.5)
