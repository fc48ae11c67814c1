"""The kinematic thermal-convection problem of the paper's section 6, apart from any
experiment around it.

* :mod:`.problem` — the box, the walls of T, the start (``T = 1 − z``), the methods that run;
* :mod:`.flow` — the prescribed velocity (eq 39), steady or reversing, its derivatives,
  particle paths;
* :mod:`.materials` — materials (the layer, the disk) and their exact positions;
* :mod:`.transport` — the Eulerian operator of fixed points, a material's indicator beside T;
* :mod:`.rhs` — the semi-discrete right-hand side (Eulerian and Lagrangian forms) from
  fitted operators, generic over a method's moments;
* :mod:`.base`, :mod:`.particles`, :mod:`.grid_model` — the models (:class:`ParticleModel`:
  lsq, mado = IDO-SPH and classic SPH on fixed or moving particles; :class:`GridModel`:
  fd and ido on the lattice), marched by :func:`mmsph_core.march.simulate`;
* :mod:`.regularise`, :mod:`.shifting` — keeping a moving cloud usable (reset, shift);
* :mod:`.galerkin`, :mod:`.reference` — the Galerkin reference solution.
"""
from .flow import Flow
from .grid_model import GridModel
from .materials import Material
from .particles import ParticleModel
from .problem import convection_methods, initial_points
from .reference import ConvectionReference
from .regularise import Reset, Shift

__all__ = ["Flow", "GridModel", "Material", "ParticleModel", "ConvectionReference", "Reset", "Shift",
           "convection_methods", "initial_points"]
