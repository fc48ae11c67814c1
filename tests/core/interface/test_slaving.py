"""Points slaved to the interface take the moments of the nearest interface node's
one-sided stencil of their own material: exact on a field the stencils reproduce, for
interface nodes of either material's block, with more nodes than an int8 can count."""
from __future__ import annotations

import numpy as np

from mmsph_core import lattice
from mmsph_core.interface import (FitSpec, Layout, NodeSet, WallNodes, interface_equations, locate_interface,
                                  slaved_moments, slaved_points)

NO_WALLS = WallNodes(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)), np.zeros(0, bool),
                     np.zeros(0, np.int8))


def test_slaved_moments_are_exact_on_a_linear_field_with_many_interface_nodes():
    n = 96
    P = lattice(n, 2)
    phi = np.linalg.norm(P - 0.5, axis=1) - 0.3
    iface = locate_interface(P, phi, 1 / n)
    assert len(iface) > 127                                    # the anchor index overflowed int8 materials
    ids = slaved_points(phi, 1 / n, 0.3)
    hidden = np.zeros(len(P), bool)
    hidden[ids] = True
    lay = Layout(len(P), ("f",), len(iface), ("T", "q"))
    nodes = NodeSet(P, (phi >= 0).astype(np.int8), iface, NO_WALLS, (1.0, 1.0), lay, hidden)
    spec = FitSpec(order=4, radius=2.55 / n, one_sided=1.25)
    fits = interface_equations(nodes, spec).fits["interface"]
    R, r = slaved_moments(nodes, fits, ids, spec.order)
    g = np.array([0.7, -0.4])
    U = np.zeros(lay.size)
    U[:len(P)] = 0.3 + P @ g
    U[lay.iface("T", np.arange(len(iface)))] = 0.3 + iface.points @ g
    U[lay.iface("q", np.arange(len(iface)))] = iface.normals @ g
    assert len(ids) > 0 and (phi[ids] < 0).any() and (phi[ids] >= 0).any()
    assert np.max(np.abs(R @ U + r - (0.3 + P[ids] @ g))) < 1e-11
