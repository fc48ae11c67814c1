"""Weighted least-squares derivative operators: LSQ-FD / LSQ-SPH and multi-moment (MADO).

One machinery, two samplings (Table 1, columns B and C):

* ``sampling="value"`` — plain least squares, the diffuse approximation through ``f_i``
  (eqs 7-14). For target ``i`` and neighbours ``j`` with offsets ``Δ = x_j − x_i``::

      R_j = −f_j + f_i + Σ_{1≤|α|≤p} D^α f_i Δ^α/α!,    J = ½ Σ_j w_j R_j²      (7), (8)

* ``sampling="value+gradient"`` (alias ``"mado"``; ``"lsq"`` is an alias of ``"value"``) — the multi-moment least squares of the paper (MADO,
  eqs 21-33): ``f`` and ``∇f`` are data at every neighbour, ``f_i`` and ``∇f_i`` are
  known, the unknowns are the derivatives of order 2..p. Value residuals (21) and gradient
  residuals (22)-(23), where the gradient's series is the derivative of the value's::

      R_j   = −f_j   + f_i   + Σ_k f_k,i Δ_k + Σ_{2≤|α|≤p} D^α f_i Δ^α/α!
      R_k,j = −f_k,j + f_k,i +                Σ_{2≤|α|≤p} D^α f_i ∂_k(Δ^α/α!)
      J = ½ Σ_j w_j (R_j² + re² Σ_k R_k,j²)                                      (24)

  **Scaling of the gradient residuals.** Offsets are scaled by the support radius
  ``re`` (``s = Δ/re``) and the unknowns become ``u_α = re^{|α|} D^α f``. The value
  residual is then in units of ``f``; the gradient residual is multiplied by ``re`` so it
  is in units of ``f`` too (its rows are exactly ``∂/∂s_k`` of the value rows). One weight
  ``w_j`` serves all ``1 + d`` residuals of a neighbour (the paper's choice). So the
  functional minimised is eq 24 with the gradient terms weighted by ``re²``, which makes
  J independent of the length unit.

Anchoring. When targets are the source points (the default) the fit passes through the
known moments of the target (``f_i``; for MADO also ``∇f_i``). For target points that
are not sources (``target_points=...``), nothing is known there and all derivatives of
order 0..p are unknowns (moving least squares evaluated off the cloud).

Solve. Each target's weighted design matrix ``B = W^{1/2} P`` (rows: scaled monomials of
every sample, eq 13 and its gradient) is factorised by a batched Householder QR (LAPACK
``geqrf`` through numpy, in place), ``B = Q R``; the stencil of a target operator ``c`` (a
combination of derivatives) is ``a = W^{1/2} Q R^{−T} c``: ``Rᵀ y = c`` by substitution, then
``Q [y; 0]`` by the Householder reflectors, so a derivative is the sparse product
``A @ moments``. Only the requested targets are solved for (the cost after the QR scales
with their number). Without numba the stencils come from the corrected semi-normal
equations (``a = B R⁻¹R⁻ᵀ c`` plus one refinement step) where ``κ₂ ≤ CSNE_COND`` (1e5: as
accurate as applying Q there) and from the reflectors elsewhere. The condition number
reported is ``κ₂(B) = ‖R‖₂ ‖R⁻¹‖₂``, estimated by three power iterations on R and on R⁻¹
(from their rows of largest norm; a lower bound, within a few per cent); where an estimate
has not settled, or lies within a factor 4 below the limit, the singular values of R are
computed, so accepting or rejecting a target is decided exactly. QR loses ``κ₂(B)·ε``
digits where the normal equations (``FitOptions(solver="cholesky")``, a Jacobi-scaled Cholesky
factorisation of ``BᵀB``) lose ``κ₂(B)²·ε``.

Speed. Targets are solved in chunks (``FitOptions.chunk``; by default about
``FitOptions.chunk_rows`` sample rows per chunk, see :func:`.driver._chunk_size`) in order of
their neighbour count (``sort_by_count``: little zero padding), on
:func:`mmsph_core.threads.workers` threads (``FitOptions.workers``; numpy's LAPACK, matmul and
the compiled kernels release the GIL; the result does not depend on the thread count); while
they run, the BLAS library's own threads are held at one (:func:`mmsph_core.threads.single_blas`),
so there is one thread pool per process. With numba installed (optional; ``MMX_NUMBA=0`` or
``FitOptions(compiled=False)`` turns it off), compiled kernels build the design matrices and
do all the work after the QR; systems of at most ``FitOptions.lanes_max_rows`` sample rows
skip LAPACK altogether: one kernel (``lanes``) takes 8 targets side by side, one per SIMD lane,
from design through Householder QR (the same reflectors as LAPACK's ``geqr2``), condition
estimate and stencils, all in cache. numba, lane and numpy paths agree to rounding (tests).
:func:`compile_kernels` compiles (or loads from numba's cache) every kernel before anything is
timed. With ``Nearest(k)`` (and no mirror boundary, no given lists) the search runs inside the
chunk loop too (:class:`~mmsph_core.neighbors.KNearest`): each thread searches the targets of
its chunk, so the lists of all targets never exist at once.

Bad neighbourhoods. A target whose system is rank deficient or has ``κ₂(B) > cond_max``
(too few neighbours, points on a line, duplicates) never yields a stencil silently:
``Fallback(policy="error")`` raises :class:`FitError`; ``Fallback(policy="enlarge")`` (the
default) grows the radius of just those targets by ``grow`` until their system is well
conditioned, at most ``max_grow`` times, then raises.

There is no module-level configuration: a fit depends on its arguments only
(:class:`FitOptions`, :class:`Fallback`, :class:`Radius` / :class:`Nearest`).

The package, by role:

* :mod:`.options` — the grouped arguments (frozen, validated dataclasses)
* :mod:`.sampling` — samplings and their aliases, target table, design matrices, stencil entries
* :mod:`.dense` — batched Householder QR, triangular helpers, condition estimates, CSNE, one chunk's solve
* :mod:`.kernels` — the numba kernels (module level, ``cache=True``)
* :mod:`.compiled` — loading the kernels, :func:`use_compiled`
* :mod:`.warmup` — :func:`compile_kernels`, every kernel compiled before anything is timed
* :mod:`.assemble` — stencils to sparse matrices (mirror images folded)
* :mod:`.driver` — :func:`fit`
"""
from __future__ import annotations

from ..operator import FitDiagnostics, FitError, Operator
from .compiled import use_compiled
from .driver import fit
from .options import FALLBACKS, SOLVERS, Fallback, FitOptions, LeastSquaresSettings, Nearest, Radius
from .sampling import SAMPLINGS
from .warmup import compile_kernels

__all__ = ["fit", "compile_kernels", "use_compiled", "FitOptions", "Radius", "Nearest", "Fallback", "FitError",
           "FitDiagnostics", "Operator", "SAMPLINGS", "FALLBACKS", "SOLVERS", "LeastSquaresSettings"]
