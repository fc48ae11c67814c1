"""Accurate reference solution of the kinematic thermal-convection problem (paper section 6).

Problem (nondimensional, diffusivity 1, box ``0 <= x <= 1``, ``0 <= z <= 1``):

* prescribed steady, divergence-free, clockwise velocity (eq. 39)
  ``u = -U sin(pi x) cos(pi z)``, ``w = U cos(pi x) sin(pi z)``, with ``U`` the Peclet number;
* advection-diffusion, Lagrangian form ``DT/Dt = lap T`` (eq. 40), Eulerian form (eq. 1)
  ``dT/dt + u dT/dx + w dT/dz = lap T``;
* boundary conditions (eq. 42) ``T = 1`` at ``z = 0``, ``T = 0`` at ``z = 1``,
  ``dT/dx = 0`` at ``x = 0, 1``;
* initial condition (eq. 43, corrected to be linear) ``T = 1 - z``.

Method: the spectral Galerkin system ``da/dt = L a + b`` of :mod:`.galerkin` (its basis,
the triad form of the advection, the matrix exponential, and the rule that picks the
truncation), marched exactly from checkpoint to checkpoint; this module evaluates the
solution and its derivatives at points, the Nusselt numbers and the mean temperature.

Exact properties used
---------------------
* Symmetry: the flow is invariant under the half-turn ``(x, z) -> (1 - x, 1 - z)`` and so
  is the problem under ``T -> 1 - T`` of the rotated field. Hence ``a_mn = 0`` whenever
  ``m + n`` is odd, for all t (the triads conserve the parity of ``m + n``; the forcing
  is at ``(1, 1)``). The solver works in the even subspace by default (half the unknowns);
  consequently the mean temperature is exactly ``1/2`` and the two Nusselt numbers are
  equal at every time, not only at steady state.
* Energy: the Galerkin advection matrix is skew in the ``L2`` inner product (``u.n = 0``
  on the walls, ``div u = 0``), so ``||a(t) - a_s||_2`` (weighted) never grows and
  decays at least like ``exp(-pi^2 t)``. Once it is below ``1e-18`` the transient is
  dropped and every later time returns the steady state.
"""
from __future__ import annotations

from numbers import Integral, Real

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.integrate import solve_ivp

from .flow import Flow, check_peclet, check_points, velocity, velocity_gradient
from .galerkin import auto_modes, expm_march, galerkin_system

__all__ = ["ConvectionReference", "velocity", "velocity_gradient", "galerkin_system",
           "auto_modes", "FIELDS"]

#: Field names accepted by :meth:`ConvectionReference.evaluate`.
FIELDS = ("T", "Tx", "Tz", "lapT", "lapT_x", "lapT_z")

_TAIL_OK = 1e-13      # a-posteriori acceptance of the automatic truncation
_SETTLED = 1e-18      # weighted L2 norm of a(t) - a_s below which the transient is dropped
_CHUNK = 0.05         # marching interval when looking for the settling time
_MAX_CHECKPOINTS = 64
_EVAL_BLOCK = 8192    # points per block in evaluate (bounds memory to block * max(M, N))


# ----------------------------------------------------------------------------- validation
def _check_times(t) -> tuple[np.ndarray, bool]:
    arr = np.asarray(t, dtype=float)
    if arr.ndim > 1:
        raise ValueError(f"t must be a scalar or a 1-D array of times, got shape {arr.shape}")
    flat = np.atleast_1d(arr)
    bad = np.isnan(flat) | (flat < 0)
    if np.any(bad):
        raise ValueError(f"times must be >= 0 (np.inf = steady state), got t = {flat[bad][0]!r}")
    return flat, arr.ndim == 0


def _check_fields(fields) -> tuple[str, ...]:
    if isinstance(fields, str):
        fields = (fields,)
    fields = tuple(fields)
    for f in fields:
        if f not in FIELDS:
            raise ValueError(f"unknown field {f!r}; allowed fields are {FIELDS}")
    return fields


# ----------------------------------------------------------------------------- the class
class ConvectionReference:
    """Spectral-Galerkin reference solution of kinematic thermal convection (eqs. 39-43).

    ``T(x, z, t) = 1 - z + sum_{m<M, 1<=n<=N} a_mn(t) cos(m pi x) sin(n pi z)`` solves
    ``dT/dt + u . grad T = lap T`` (eq. 1/40) with the velocity of eq. 39, ``T = 1`` at
    ``z = 0``, ``T = 0`` at ``z = 1``, ``dT/dx = 0`` at ``x = 0, 1`` (eq. 42) and
    ``T(t=0) = 1 - z`` (eq. 43). The coefficients are ``a(t) = a_s + expm(t L)(-a_s)``,
    ``a_s = -L^{-1} b`` (see :mod:`.galerkin` for ``L``, ``b``, the method, the
    symmetry and the mode rule).

    Parameters
    ----------
    peclet : float
        Velocity amplitude ``U >= 0`` (finite).
    modes : int or (int, int) or None, optional
        Truncation ``K`` (``M = N = K``) or ``(M, N)`` (cosine modes ``m = 0..M-1`` in x,
        sine modes ``n = 1..N`` in z), ``M >= 2``, ``N >= 1``. ``None`` (default):
        :func:`auto_modes`, ``M = ceil(3.7 sqrt(U)) + 6``, ``N = ceil(4.0 sqrt(U)) + 6``,
        enlarged by 20 % steps while the steady tail exceeds ``1e-13`` (Nusselt numbers
        then converged to ~1e-14, see :mod:`.galerkin`).
    reduce_symmetry : bool, optional
        Solve in the exactly invariant subspace ``m + n`` even (default, half the cost).
        ``False`` solves the full system (for checking the symmetry).
    period : float, optional
        0 (default): the steady velocity. ``P > 0``: the reversing velocity
        ``u cos(πt/P)`` (:class:`~.flow.Flow`); the Galerkin system stays linear, with a
        time-dependent advection, and is integrated numerically (:meth:`_march`); there is
        no steady state (``t = inf`` is refused).
    rtol : float, optional
        Relative tolerance of that integration (reversing flow only).

    Attributes
    ----------
    peclet : float
    modes : (int, int)
        ``(M, N)``.
    operator : scipy.sparse.csc_matrix
        ``L``. Unknown ``i`` is the mode ``(mode_m[i], mode_n[i])``.
    forcing : ndarray
        ``b``.
    mode_m, mode_n : ndarray of int
    steady : ndarray
        ``a_s`` on the unknowns.

    Raises
    ------
    ValueError
        Negative or non-finite ``peclet``; invalid ``modes``.
    """

    def __init__(self, peclet: float, modes: int | tuple[int, int] | None = None,
                 reduce_symmetry: bool = True, period: float = 0.0, rtol: float = 1e-12):
        self.peclet = check_peclet(peclet)
        self.flow = Flow(self.peclet, period)
        if not (isinstance(rtol, Real) and 0 < rtol < 1e-6):
            raise ValueError(f"rtol must be a number in (0, 1e-6), got {rtol!r}")
        self.rtol = float(rtol)
        auto = modes is None
        if auto:
            M, N = auto_modes(self.peclet)
        elif isinstance(modes, Integral) and not isinstance(modes, bool):
            M = N = int(modes)
        elif (isinstance(modes, (tuple, list)) and len(modes) == 2
              and all(isinstance(v, Integral) and not isinstance(v, bool) for v in modes)):
            M, N = int(modes[0]), int(modes[1])
        else:
            raise ValueError(f"modes must be None, an int K or a pair (M, N) of ints, got {modes!r}")
        self.reduce_symmetry = bool(reduce_symmetry)
        while True:
            self._build(M, N)
            # the rule's safety net, on the steady state of the steady flow of amplitude U (a
            # reversing flow, whose amplitude never exceeds U, has none of its own; its
            # integrated coefficients carry the integrator's error, which a tail test would
            # chase)
            if not auto or self._tail(self._steady_flow_state) <= _TAIL_OK:
                break
            M, N = int(np.ceil(1.2 * M)), int(np.ceil(1.2 * N))

    def _build(self, M: int, N: int) -> None:
        self.modes = (M, N)
        L, b, m, n = galerkin_system(self.peclet, M, N, self.reduce_symmetry)
        self.operator, self.forcing, self.mode_m, self.mode_n = L, b, m, n
        self._trace = float(L.diagonal().sum())
        # L2 weights <phi, phi> of the basis functions: 1/2 for m = 0, 1/4 otherwise
        self._w = np.where(m == 0, 0.5, 0.25)
        # the diffusion (diagonal) and the advection apart: a reversing flow scales the latter
        self._diffusion = -np.pi**2 * (m**2 + n**2).astype(float)
        self._advection = (L - sp.diags(self._diffusion)).tocsr()
        if self.peclet == 0.0:
            a_s = np.zeros_like(b)
        else:
            lu = spla.splu(L)
            a_s = lu.solve(-b)
            a_s += lu.solve(-b - L @ a_s)          # one step of iterative refinement
        self._steady_flow_state = a_s
        if not self.flow.steady:
            # no steady state: the checkpoints hold a(t) itself, from a(0) = 0
            self.steady = np.zeros_like(b)
            self._checkpoints = [(0.0, np.zeros_like(b))]
            self._t_settled = np.inf
            return
        self.steady = a_s
        e0 = -a_s                                   # a(0) = 0
        self._checkpoints: list[tuple[float, np.ndarray]] = [(0.0, e0)]
        self._t_settled = 0.0 if self._norm(e0) <= _SETTLED else np.inf

    # -- helpers ---------------------------------------------------------------------
    def _norm(self, e: np.ndarray) -> float:
        """L2 norm over the box of the field with coefficients ``e``."""
        return float(np.sqrt(np.sum(self._w * e * e)))

    def _store(self, t: float, e: np.ndarray) -> None:
        ts = [c[0] for c in self._checkpoints]
        i = int(np.searchsorted(ts, t))
        if i < len(ts) and ts[i] == t:
            return
        self._checkpoints.insert(i, (t, e))
        if len(self._checkpoints) > _MAX_CHECKPOINTS:       # thin, keep t = 0 and the latest
            keep = self._checkpoints[1:-1][1::2]
            self._checkpoints = [self._checkpoints[0], *keep, self._checkpoints[-1]]
        if self._norm(e) <= _SETTLED:
            self._t_settled = min(self._t_settled, t)

    def _transient(self, t: float) -> np.ndarray | None:
        """``a(t) - a_s`` on the unknowns, or None once the transient has decayed."""
        if t >= self._t_settled or t == np.inf:
            return None
        ts = [c[0] for c in self._checkpoints]
        i = int(np.searchsorted(ts, t, side="right")) - 1
        t0, e = self._checkpoints[i]
        if t == t0:
            return e
        beyond = i == len(ts) - 1           # past the last checkpoint
        while True:
            if beyond and t - t0 > _CHUNK:
                # march in chunks so that the settling time is detected on the way
                step, t1 = _CHUNK, t0 + _CHUNK
            else:
                step, t1 = t - t0, t
            e = self._march(e, t0, t1, step)
            t0 = t1
            self._store(t0, e)
            if t0 >= self._t_settled:
                return None
            if t0 >= t:
                return e

    def _march(self, e: np.ndarray, t0: float, t1: float, step: float) -> np.ndarray:
        """``a − a_s`` (steady flow: ``expm``) or ``a`` (reversing flow) at t1 from t0.

        The reversing flow's ``da/dt = D a + cos(πt/P) (A a + b)`` (D the diffusion, A the
        advection at amplitude U, b its forcing) is integrated by the 8th-order Dormand-Prince
        method (``scipy.integrate.solve_ivp``, DOP853) to relative tolerance ``rtol`` (absolute
        ``1e-3 rtol``); the steps are bounded by the stability of the diffusion, about
        ``6 / (π² (M² + N²))``. Measured at U = 100, P = 0.04: Nu at t = P/2 and P agree to
        2e-14 between ``rtol`` 1e-10, 1e-12 and 1e-13 (about 4000 evaluations of the
        right-hand side to t = P); the truncation of the steady flow's rule, (43, 46), against
        (53, 56): Nu to 1.5e-14, T to 2.4e-12 and ∇²T to 9e-8 (absolute, |∇²T| ~ 1e2) at P/2,
        where the last retained coefficients are 5e-12 of the largest. ``step`` is
        ``t1 − t0`` as the caller computed it."""
        if self.flow.steady:
            return expm_march(self.operator, self._trace, e, step)
        P, d, A, b = self.flow.period, self._diffusion, self._advection, self.forcing

        def rhs(t, a):
            return d * a + np.cos(np.pi * t / P) * (A @ a + b)

        sol = solve_ivp(rhs, (t0, t1), e, method="DOP853", rtol=self.rtol, atol=1e-3 * self.rtol, t_eval=[t1])
        if not sol.success:  # pragma: no cover - DOP853 on a linear system does not fail
            raise RuntimeError(f"reference integration failed: {sol.message}")
        return sol.y[:, -1]

    def _vectors(self, t) -> tuple[np.ndarray, bool]:
        """Coefficient vectors on the unknowns, shape (len(t), K), and scalar flag."""
        times, scalar = _check_times(t)
        if not self.flow.steady and np.any(np.isinf(times)):
            raise ValueError(f"a reversing flow (period {self.flow.period:g}) has no steady state: t must be finite")
        out = np.empty((times.size, self.steady.size))
        order = np.argsort(times, kind="stable")
        for j in order:
            e = self._transient(float(times[j]))
            out[j] = self.steady if e is None else self.steady + e
        return out, scalar

    # -- public API ------------------------------------------------------------------
    def coefficients(self, t: float | np.ndarray) -> np.ndarray:
        """Galerkin coefficients ``a_mn(t) = [a_s + expm(t L)(-a_s)]_mn`` of eqs. 40-43.

        Parameters
        ----------
        t : float or 1-D ndarray
            Time(s) ``>= 0``; ``np.inf`` gives the steady state ``a_s = -L^{-1} b``.
            Several times are computed incrementally (sorted, each marched from the
            previous one), and results are cached as checkpoints for later calls.

        Returns
        -------
        ndarray, shape (M, N) or (len(t), M, N)
            ``a[..., m, n - 1]`` multiplies ``cos(m pi x) sin(n pi z)``; entries with
            ``m + n`` odd are zero (symmetry).

        Raises
        ------
        ValueError
            Negative or NaN times, or ``t`` with more than one dimension.
        """
        vecs, scalar = self._vectors(t)
        out = np.zeros((vecs.shape[0], *self.modes))
        out[:, self.mode_m, self.mode_n - 1] = vecs
        return out[0] if scalar else out

    def evaluate(self, points: np.ndarray, t: float, fields=("T",)) -> dict[str, np.ndarray]:
        """Temperature and derivatives at points, from the truncated series.

        With ``phi_mn = cos(m pi x) sin(n pi z)`` and ``k2 = pi^2 (m^2 + n^2)``:
        ``T = 1 - z + sum a phi``, ``Tx = sum a d(phi)/dx``, ``Tz = -1 + sum a d(phi)/dz``,
        ``lapT = -sum k2 a phi``, ``lapT_x = -sum k2 a d(phi)/dx``,
        ``lapT_z = -sum k2 a d(phi)/dz`` (the Eulerian PDE eq. 1 / eq. 40 then reads
        ``dT/dt = lapT - u Tx - w Tz``).

        Parameters
        ----------
        points : ndarray, shape (N, 2)
            Columns ``(x, z)`` inside the closed box ``[0, 1]^2``.
        t : float
            Time ``>= 0``; ``np.inf`` for the steady state.
        fields : str or sequence of str
            Any of ``"T", "Tx", "Tz", "lapT", "lapT_x", "lapT_z"``.

        Returns
        -------
        dict
            Field name -> ndarray of shape (N,).

        Raises
        ------
        ValueError
            Unknown field, bad points (shape, non-finite, outside the box), bad or
            non-scalar ``t``.
        """
        fields = _check_fields(fields)
        pts = check_points(points)
        if np.ndim(t) != 0:
            raise ValueError(f"t must be a scalar time for evaluate, got shape {np.shape(t)}")
        a = self.coefficients(t)                                  # (M, N)
        M, N = self.modes
        km = np.pi * np.arange(M)
        kn = np.pi * np.arange(1, N + 1)
        lap = -(km[:, None] ** 2 + kn[None, :] ** 2) * a
        # field -> (x-function, z-function, coefficient matrix)
        spec = {
            "T": ("c", "s", a),
            "Tx": ("s", "s", -km[:, None] * a),
            "Tz": ("c", "c", kn[None, :] * a),
            "lapT": ("c", "s", lap),
            "lapT_x": ("s", "s", -km[:, None] * lap),
            "lapT_z": ("c", "c", kn[None, :] * lap),
        }
        offset = {"T": lambda z: 1.0 - z, "Tz": lambda z: -np.ones_like(z)}
        out = {f: np.empty(pts.shape[0]) for f in fields}
        for lo in range(0, pts.shape[0], _EVAL_BLOCK):
            x = pts[lo:lo + _EVAL_BLOCK, 0]
            z = pts[lo:lo + _EVAL_BLOCK, 1]
            fx = {"c": np.cos(np.outer(x, km)), "s": np.sin(np.outer(x, km))}
            fz = {"s": np.sin(np.outer(z, kn)), "c": np.cos(np.outer(z, kn))}
            for f in fields:
                bx, bz, coef = spec[f]
                val = np.einsum("pn,pn->p", fx[bx] @ coef, fz[bz])
                if f in offset:
                    val = offset[f](z) + val
                out[f][lo:lo + _EVAL_BLOCK] = val
        return out

    def nusselt(self, t):
        """Nusselt numbers at the plates (eq. 42), ``nu = -mean_x dT/dz`` (closed form, m = 0 modes).

        ``nu_bot = 1 - pi sum_n n a_0n``, ``nu_top = 1 - pi sum_n (-1)^n n a_0n``
        (only ``cos(0 pi x)`` survives the x-average). ``nu = 1`` for pure conduction
        (the initial state, eq. 43); by the half-turn symmetry ``nu_top = nu_bot`` at
        every time. At steady state also ``nu = 1 + int w T dx dz = 1 + U a_11 / 4``.

        Parameters
        ----------
        t : float or 1-D ndarray
            Time(s) ``>= 0``; ``np.inf`` for the steady state.

        Returns
        -------
        nu_top, nu_bot : float or ndarray
            At ``z = 1`` and ``z = 0``.
        """
        vecs, scalar = self._vectors(t)
        s = self.mode_m == 0
        n = self.mode_n[s].astype(float)
        a0 = vecs[:, s]
        nu_bot = 1.0 - np.pi * (a0 @ n)
        nu_top = 1.0 - np.pi * (a0 @ (n * (-1.0) ** n))
        if scalar:
            return float(nu_top[0]), float(nu_bot[0])
        return nu_top, nu_bot

    def mean_T(self, t):
        """Mean temperature over the box, ``1/2 + sum_{n odd} 2 a_0n / (n pi)`` (solution of eqs. 40-43).

        Exactly ``1/2`` by the half-turn symmetry (odd ``n`` with ``m = 0`` has ``m + n``
        odd, hence ``a_0n = 0``); with ``reduce_symmetry=False`` it is computed from the
        full system.

        Parameters
        ----------
        t : float or 1-D ndarray
            Time(s) ``>= 0``; ``np.inf`` for the steady state.

        Returns
        -------
        float or ndarray
        """
        vecs, scalar = self._vectors(t)
        s = self.mode_m == 0
        n = self.mode_n[s].astype(float)
        wgt = np.where(n % 2 == 1, 2.0 / (n * np.pi), 0.0)
        val = 0.5 + vecs[:, s] @ wgt
        return float(val[0]) if scalar else val

    def truncation_tail(self, t) -> float | np.ndarray:
        """Size of the last retained coefficients, a measure of the truncation error.

        ``max(max_n |a_{M-1,n}|, max_m |a_{m,N}|) / max_mn |a_mn|`` (0 when ``a = 0``).
        The coefficients decay faster than exponentially, so the first dropped ones are
        smaller still; pointwise errors of ``T`` are of this order, those of ``lapT``
        larger by about ``pi^2 (M^2 + N^2)``.

        Parameters
        ----------
        t : float or 1-D ndarray
            Time(s) ``>= 0``; ``np.inf`` for the steady state.

        Returns
        -------
        float or ndarray
        """
        a = self.coefficients(t)
        a = np.abs(a[None] if a.ndim == 2 else a)
        edge = np.maximum(a[:, -1, :].max(axis=1), a[:, :, -1].max(axis=1))
        top = a.max(axis=(1, 2))
        val = np.where(top > 0, edge / np.where(top > 0, top, 1.0), 0.0)
        return float(val[0]) if np.ndim(t) == 0 else val

    def _tail(self, vec: np.ndarray) -> float:
        """:meth:`truncation_tail` of one coefficient vector on the unknowns."""
        a = np.zeros(self.modes)
        a[self.mode_m, self.mode_n - 1] = np.abs(vec)
        top = a.max()
        return float(max(a[-1, :].max(), a[:, -1].max()) / top) if top > 0 else 0.0
