"""Material interfaces as the methods see them, and the treatments of a conductivity jump.

A material is a level function sampled at the points (``φ < 0``: material 0). Nothing here
knows the exact shape of the interface, so the same code serves a moving material.

By role:

* :mod:`.level` — interface nodes, normals and tangents from the sampled level values
  (local least-squares fit of φ, Newton projection onto its zero set, thinning);
* :mod:`.localfit` — the stencil engine: constrained local least squares with general
  linear data (values, directional derivatives), batched;
* :mod:`.nodes` — points, interface nodes and wall nodes: unknowns, materials, the data
  each offers (the jump conditions ``[T] = 0``, ``[κ∂T/∂n] = 0`` are built into the data);
* :mod:`.fits` — fitting the stencils of a node set: who sees whom, the fallback;
* :mod:`.onesided` — the one-sided treatment of the least-squares methods (equations at
  the points, at the interface nodes and at the wall nodes that carry an unknown), and the
  sector refit of stencils near walls;
* :mod:`.tangential` — the tangential derivatives of the interface nodes, the slope of
  ``T`` along the interface;
* :mod:`.slaving` — the points next to the interface, slaved to its stencils;
* :mod:`.product` — the plain operator with κ pointwise (the product rule), no treatment;
* :mod:`.means` — harmonic and arithmetic means, marker-in-cell conductivities (the grid
  baseline and classic SPH).
"""
from .fits import AnchorFits, FitSpec, fit_anchors
from .level import InterfaceNodes, locate_interface, material_of, project_to_interface, tangent_basis
from .localfit import Functionals, StencilRows, solve_stencils
from .means import arithmetic_mean, harmonic_mean, marker_conductivity
from .nodes import Layout, NodeSet, Pairs, WallNodes
from .onesided import Equations, interface_equations, point_equations, sector_refit, wall_equations
from .product import kappa_derivatives, product_rule_equations
from .slaving import slaved_moments, slaved_points
from .tangential import tangential_equations

__all__ = ["AnchorFits", "Equations", "FitSpec", "Functionals", "InterfaceNodes", "Layout", "NodeSet", "Pairs",
           "StencilRows", "WallNodes", "arithmetic_mean", "fit_anchors", "harmonic_mean", "interface_equations",
           "kappa_derivatives", "locate_interface", "marker_conductivity", "material_of", "point_equations",
           "product_rule_equations", "project_to_interface", "sector_refit", "slaved_moments", "slaved_points",
           "solve_stencils", "tangent_basis", "tangential_equations", "wall_equations"]
