"""mmsph_core: meshfree and grid derivative operators of the multi-moment particle method.

numpy/scipy only (numba, when installed, compiles the least-squares kernels; set
MMX_NUMBA=0 to use the numpy path); no I/O. See the paper restatement (PAPER.md) for the equation numbers
quoted in the docstrings.
"""
from .basis import multi_indices, parse_target, target_names
from .lsq import Fallback, FitOptions, Nearest, Radius, fit
from .neighbors import Neighborhood, find_neighbors
from .operator import FitDiagnostics, FitError, Operator
from .walls import Box, Mirror, Parity
from .points import jitter, lattice, spacing
from .weights import KERNELS, WEIGHTS, kernel, weight

__version__ = "0.1.0"

__all__ = [
    "Box", "Fallback", "FitDiagnostics", "FitError", "FitOptions", "KERNELS", "Mirror", "Nearest", "Neighborhood",
    "Operator", "Parity", "Radius", "WEIGHTS", "find_neighbors", "fit", "jitter", "kernel", "lattice", "multi_indices", "parse_target", "spacing",
    "target_names", "weight",
]
