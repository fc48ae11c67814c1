"""mmsph_core: meshfree and grid derivative operators of the multi-moment particle method.

numpy/scipy only (numba, when installed, compiles the least-squares kernels; set
MMX_NUMBA=0 to use the numpy path); no I/O. The equation numbers quoted in the
docstrings are those of ``docs/method.md`` (numbered as in the paper).

Two ways in:

* by method: ``mado = get_method("mado"); mado.build(points, ["lap"], mado.settings(order=5,
  neighbors=Radius(re)))`` — every method of the paper's Table 1 (``METHODS``: fd, ido, lsq,
  mado, sph) builds an :class:`Operator` from the settings of its family
  (:class:`LeastSquaresSettings`, :class:`SPHSettings`, :class:`GridSettings`), and says
  what it takes (``moments``), what it can give (``why_not``) and how fast it converges
  (``expected_order``);
* by builder: :func:`fit` (least squares, ``sampling="lsq"`` or ``"mado"``),
  :func:`sph_operators`, :func:`fd_operators`, :func:`ido_operators`.
"""
from .basis import multi_indices, parse_target, target_names
from .fields import Polynomial, SinSin, make_field
from .grid import fd_operators, ido_operators
from .lsq import Fallback, FitOptions, Nearest, Radius, compile_kernels, fit
from .methods import METHODS, GridSettings, LeastSquaresSettings, Method, SPHSettings, get_method, register_method
from .neighbors import Neighborhood, find_neighbors
from .operator import Affine, FitDiagnostics, FitError, Operator
from .points import jitter, lattice, spacing
from .sph import sph_operators
from .walls import Box, Mirror, Parity
from .weights import KERNELS, WEIGHTS, kernel, weight

__version__ = "0.1.0"

__all__ = [
    "Affine", "Box", "GridSettings", "LeastSquaresSettings", "SPHSettings", "register_method", "Fallback", "FitDiagnostics", "FitError", "FitOptions", "KERNELS",
    "METHODS", "Method", "Mirror", "Nearest", "Neighborhood", "Operator", "Parity", "Polynomial", "Radius",
    "SinSin", "WEIGHTS", "compile_kernels", "fd_operators", "find_neighbors", "fit", "get_method",
    "ido_operators", "jitter", "kernel", "lattice", "make_field", "multi_indices", "parse_target", "spacing",
    "sph_operators", "target_names", "weight",
]
