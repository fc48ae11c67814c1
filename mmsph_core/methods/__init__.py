"""The methods of the paper's Table 1, registered (see :mod:`.base` for what a method is).

===========  ========================  =======================  =========================
name         Table 1 cell              settings                 module
===========  ========================  =======================  =========================
``fd``       A-a (grid)                :class:`GridSettings`    :mod:`.lattice`
``ido``      A-b (grid)                :class:`GridSettings`    :mod:`.lattice`
``lsq``      B-a / C-a                 :class:`LeastSquaresSettings`  :mod:`.least_squares`
``mado``     B-b / C-b                 :class:`LeastSquaresSettings`  :mod:`.least_squares`
``sph``      (baseline)                :class:`SPHSettings`     :mod:`.kernel_sums`
===========  ========================  =======================  =========================

A new method is a module with its class (and its settings, if no family's fit) and one
:func:`register_method` line, here or anywhere else.
"""
from .base import AXES, METHODS, PAPER_H, Method, canonical_target, diffusion_target, get_method, register_method
from .kernel_sums import ClassicSPH, SPHSettings
from .lattice import IDO, FiniteDifferences, GridSettings, lattice_size
from .least_squares import LeastSquares, LeastSquaresSettings

__all__ = ["Method", "METHODS", "PAPER_H", "AXES", "register_method", "get_method", "canonical_target",
           "diffusion_target", "LeastSquares", "LeastSquaresSettings", "ClassicSPH", "SPHSettings",
           "FiniteDifferences", "IDO", "GridSettings", "lattice_size"]

register_method(FiniteDifferences("fd", "finite differences", "A-a: regular grid, values", step_cost=1e-7))
register_method(IDO("ido", "IDO (interpolated differential operator)", "A-b: regular grid, values and gradients",
                    step_cost=1e-6))
register_method(LeastSquares("lsq", "least squares (LSQ-FD, LSQ-SPH)", "B-a / C-a: least squares, values",
                             min_order=1, sampling="value", step_cost=2e-6))
# mado's small support: U = 100, t = 0.3, order 5 (table support_h): reset IDO-SPH has
# err_T 3.2e-3 / 2.7e-4 at n = 16 / 32 with h = 0.7 against 8.0e-3 / 2.1e-3 at 1.3, in
# 0.45 of the time; 0.6 blew up from a jittered start, so 0.7 keeps a margin. Purely
# Lagrangian with the sector test, reversing flow P = 0.04, err_T at t = P: 9.2e-3 /
# 3.4e-4 at n = 16 / 32 with h = 1.0 against 2.7e-2 / 8.6e-4 at 1.3, in a quarter of the
# time at n = 32 (h = 0.85: 3.6e-3 / 2.4e-4, at 4 times the time of 1.0)
register_method(LeastSquares("mado", "multi-moment least squares (MADO, IDO-SPH)",
                             "B-b / C-b: least squares, values and gradients", min_order=2,
                             sampling="value+gradient", data="values and gradients", lattice_h=0.7,
                             lagrangian_h=1.0, step_cost=4e-6))
register_method(ClassicSPH("sph", "classic SPH", "baseline: kernel sums", consistent=False, step_cost=1e-6))
