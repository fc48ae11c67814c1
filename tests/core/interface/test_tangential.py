"""The slope of T along the interface (the tangential derivative τ of an interface node):
exact for a linear field with equal conductivities on a curved interface, convergent on a
smooth field, and only convergent, not exact, when the normal derivative is not q/κ̄."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core import lattice
from mmsph_core.interface import Layout, NodeSet, WallNodes, locate_interface, tangential_equations

NO_WALLS = WallNodes(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)), np.zeros(0, bool),
                     np.zeros(0, np.int8))


def _residual(n, kappa, T, grad, side_grad=None):
    """max |row · U| with ``U`` the exact T, q = κ ∂T/∂n (from ``side_grad``, default ``grad``)
    and τ = ∂T/∂t at the interface nodes of a circle (a = 0.3) found on the n × n lattice."""
    P = lattice(n, 2)
    phi = np.linalg.norm(P - 0.5, axis=1) - 0.3
    iface = locate_interface(P, phi, 1 / n)
    M = len(iface)
    lay = Layout(len(P), ("f",), M, ("T", "q", "tau1"))
    nodes = NodeSet(P, (phi >= 0).astype(np.int8), iface, NO_WALLS, kappa, lay)
    eq = tangential_equations(nodes, 1 / n)
    X = iface.points
    U = np.zeros(lay.size)
    U[lay.iface("T", np.arange(M))] = T(X)
    g = (side_grad or grad)(X)
    U[lay.iface("q", np.arange(M))] = kappa[1] * np.sum(g * iface.normals, axis=1)
    U[lay.iface("tau1", np.arange(M))] = np.sum(grad(X) * iface.tangents[:, 0], axis=1)
    assert eq.A.shape == (M, lay.size)
    return np.max(np.abs(eq.A @ U + eq.c))


def test_exact_for_a_linear_field_with_equal_conductivities():
    g = np.array([0.7, -0.4])
    r = _residual(32, (1.0, 1.0), lambda X: 0.3 + X @ g, lambda X: np.tile(g, (len(X), 1)))
    assert r < 1e-13


def test_converges_on_a_smooth_field():
    """T = x² − y² + xy about the centre: the residual (a slope error times dx) falls at order
    > 4 from n = 32 to 64 (measured 3.3e-6 → 1.0e-7; the fit is of order 4)."""
    T = lambda X: (X[:, 0] - 0.5) ** 2 - (X[:, 1] - 0.5) ** 2 + (X[:, 0] - 0.5) * (X[:, 1] - 0.5)
    G = lambda X: np.c_[2 * (X[:, 0] - 0.5) + (X[:, 1] - 0.5), -2 * (X[:, 1] - 0.5) + (X[:, 0] - 0.5)]
    r = [_residual(n, (1.0, 1.0), T, G) for n in (32, 64)]
    assert r[1] < 1e-6 and np.log2(r[0] / r[1]) > 4.0


@pytest.mark.parametrize("kappa", [(10.0, 1.0), (0.1, 1.0)])
def test_the_mean_normal_derivative_only_makes_equal_conductivities_exact(kappa):
    """A linear field whose normal derivative is q/κ_1, not q/κ̄, on a curved interface: the
    difference (q/κ_1 − q/κ̄) h_J is a smooth O(s²) function along the interface, so the slope
    is not exact but still converges with the fit (measured 2.3e-7 / 2.3e-6 at n = 32, order 5.3)."""
    g = np.array([0.7, -0.4])
    r = [_residual(n, kappa, lambda X: 0.3 + X @ g, lambda X: np.tile(g, (len(X), 1))) for n in (16, 32)]
    assert r[1] > 1e-9 and np.log2(r[0] / r[1]) > 4.0
