"""Test helpers: random polynomials (from mmsph_core.fields) and the eq 38 error."""
from __future__ import annotations

import numpy as np

from mmsph_core.fields import Polynomial as RandomPolynomial  # noqa: F401


def rel_l2(got, exact):
    """Relative L2 error, paper eq 38."""
    return float(np.sqrt(np.sum((got - exact) ** 2) / np.sum(exact**2)))
