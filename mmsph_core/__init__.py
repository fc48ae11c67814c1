"""mmsph_core: meshfree and grid derivative operators of the multi-moment particle method.

numpy/scipy only (numba, when installed, compiles the least-squares kernels; set
MMX_NUMBA=0 to use the numpy path); no I/O. See the paper restatement (PAPER.md) for the equation numbers
quoted in the docstrings.
"""
from .basis import multi_indices, parse_target, target_names
from .lsq import FitDiagnostics, FitError, Operator, fit
from .neighbors import Box, Neighborhood, Parity, find_neighbors
from .points import jitter, lattice, spacing
from .weights import KERNELS, WEIGHTS, kernel, weight

__version__ = "0.1.0"

__all__ = [
    "Box", "FitDiagnostics", "FitError", "KERNELS", "Neighborhood", "Operator", "Parity", "WEIGHTS",
    "find_neighbors", "fit", "jitter", "kernel", "lattice", "multi_indices", "parse_target", "spacing",
    "target_names", "weight",
]
