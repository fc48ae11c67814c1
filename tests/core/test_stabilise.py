"""The sector test of mmsph_core.stabilise on blocks and operators built by hand, where the
right answer is known: the scores against the eigenvalues, the pair test, and which
stencils a failing pair refits."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from mmsph_core.operator import Operator
from mmsph_core.stabilise import sector_scores, stabilised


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
