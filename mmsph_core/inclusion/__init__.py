"""Steady conduction across a conductivity jump: the circular inclusion, exact and solved.

``∇·(κ∇T) = 0`` in the unit square, ``κ = k`` inside a circle and 1 outside, Dirichlet
walls from the exact 2-D Maxwell (Rayleigh) solution. One steady solver per method family,
each with its interface treatments (``interface=``):

===========  ====================  =====================================================
method       treatments            what
===========  ====================  =====================================================
``fd``       harmonic, none        cell-centred finite volumes, marker-in-cell κ (baseline)
``ido``      one-sided, none       IDO stencils, one-sided multi-moment fits at cut nodes
``lsq``      one-sided, none       value least squares, one-sided stencils + interface nodes
``mado``     one-sided, none       value+gradient least squares, the same treatment
``sph``      harmonic, none        Brookshaw's Laplacian, pairwise harmonic κ (Cleary-Monaghan)
===========  ====================  =====================================================

By role: :mod:`.exact` (the inclusion, its exact solution, level function, wall data and
top-wall heat), :mod:`.walls` (wall nodes of the meshfree methods), :mod:`.options`
(:class:`MaterialPair`, :class:`SteadyOptions`), :mod:`.registry` (:func:`solve_inclusion`),
:mod:`.steady` (:class:`SteadyResult`, the sparse solve, conditioning, errors), and one
module per family: :mod:`.finite_volume`, :mod:`.ido_steady`, :mod:`.meshfree`,
:mod:`.sph_steady`; :mod:`.spectrum` checks the steady operator's eigenvalues.
"""
from . import finite_volume, ido_steady, meshfree, sph_steady  # noqa: F401  (they register their solvers)
from .exact import Inclusion, WallData
from .options import MaterialPair, SteadyOptions
from .registry import SOLVERS, register_solver, solve_inclusion, treatments
from .spectrum import dynamic_operator, max_real_eigenvalue
from .steady import SteadyError, SteadyResult, condest, inclusion_errors, solve_system

__all__ = ["Inclusion", "MaterialPair", "SOLVERS", "SteadyError", "SteadyOptions", "SteadyResult", "WallData", "condest",
           "dynamic_operator", "inclusion_errors", "max_real_eigenvalue", "register_solver", "solve_inclusion",
           "solve_system", "treatments"]
