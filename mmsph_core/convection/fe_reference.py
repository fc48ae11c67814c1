"""A reference for the convection problem with a conductivity jump: quadratic finite
elements in the Lagrangian frame.

Problem: ``DT/Dt = ∇·(κ∇T)`` in the unit square under the prescribed flow of
:class:`~.flow.Flow`, ``κ = k`` inside a :class:`~.materials.Material` carried by the flow
and 1 outside, ``T = 1`` at z = 0, ``T = 0`` at z = 1, no flux through x = 0, 1, and
``T = 1 − z`` at t = 0.

Route: in the material coordinates X (the positions at t = 0) the material does not
move. With ``x = Φ(X, t)`` the flow map and ``F = ∂x/∂X`` (``det F = 1``: the flow keeps
areas) the field ``θ(X, t) = T(Φ(X, t), t)`` obeys

    ∂θ/∂t = ∇_X·(κ F⁻¹F⁻ᵀ ∇_X θ),

a diffusion with a time-dependent, anisotropic, discontinuous coefficient on a fixed
domain (the walls map to themselves). It is solved with isoparametric P2 elements on a
mesh fitted to the interface (:func:`~.fe_mesh.fitted_mesh`; κ is constant on every
element), a 7-point quadrature of degree 5, and ESDIRK4 (:class:`~mmsph_core.integrators.ESDIRK4`'s
tableau, in its mass-matrix form) with a fixed number of equal steps between output times.
``x`` and ``F`` at the quadrature points follow from ``dx/ds = u(x)``, ``dF/ds = ∇u(x) F``
in the flow's pseudo-time ``s`` (classic RK4 substeps, ``π U |Δs| ≤ 0.01``).

Heat through the walls (the Nusselt numbers) is the consistent flux of the weak form: with
``v`` the sum of the basis functions of one wall's nodes (1 on that wall),
``∫_wall κ ∂T/∂n ds = ∫ v θ_t dX + ∫ ∇_X v · K ∇_X θ dX``, which converges faster than the
derivative of the field. ``Nu = −mean ∂T/∂z`` on each plate where the plate lies in the
outer material (κ = 1); where the material reaches a plate this is its heat flux.

Checks (tests/core/test_fe_reference.py): at k = 1 it agrees with the spectral reference
(:class:`~.reference.ConvectionReference`); two meshes and two step counts agree.
"""
from __future__ import annotations

from numbers import Real

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..integrators import ESDIRK4
from .fe_mesh import P2Mesh, fitted_mesh
from .flow import Flow, velocity_derivative
from .materials import Material

__all__ = ["FEReference"]

# Dunavant's degree-5 rule on the reference triangle: barycentric points and weights (sum 1)
_A1, _B1, _W1 = 0.059715871789770, 0.470142064105115, 0.132394152788506
_A2, _B2, _W2 = 0.797426985353087, 0.101286507323456, 0.125939180544827
_BARY = np.array([[1 / 3, 1 / 3, 1 / 3], [_A1, _B1, _B1], [_B1, _A1, _B1], [_B1, _B1, _A1],
                  [_A2, _B2, _B2], [_B2, _A2, _B2], [_B2, _B2, _A2]])
_WQ = np.array([0.225, _W1, _W1, _W1, _W2, _W2, _W2]) * 0.5  # times the reference area ½
_MAX_DS = 0.01  # π U |Δs| per RK4 substep of the flow map (error per substep ~ 1e-12)


def _shape(l1, l2, l3):
    """P2 basis at barycentric (λ1, λ2, λ3) with ξ = λ2, η = λ3: values (…, 6) and the
    derivatives by ξ and η (…, 6, 2)."""
    N = np.stack([l1 * (2 * l1 - 1), l2 * (2 * l2 - 1), l3 * (2 * l3 - 1), 4 * l1 * l2, 4 * l2 * l3, 4 * l3 * l1], -1)
    z = np.zeros_like(l1)
    dxi = np.stack([1 - 4 * l1, 4 * l2 - 1, z, 4 * (l1 - l2), 4 * l3, -4 * l3], -1)
    deta = np.stack([1 - 4 * l1, z, 4 * l3 - 1, -4 * l2, 4 * l2, 4 * (l1 - l3)], -1)
    return N, np.stack([dxi, deta], -1)


_NQ, _DNQ = _shape(*_BARY.T)  # (7, 6), (7, 6, 2)


def _spd_solve(A, b):
    """Solve with a sparse LU that keeps the symmetric ordering and the diagonal pivots
    of a symmetric positive definite matrix."""
    lu = spla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    return lu.solve(b)


class FEReference:
    """The Lagrangian-frame P2 solution (module docstring).

    Parameters
    ----------
    flow : the prescribed :class:`~.flow.Flow` (or a number U: the steady flow)
    material : the :class:`~.materials.Material` with conductivity ``kappa``, or None
    kappa : the material's conductivity (> 0, finite); the rest has 1
    h : the mesh's background spacing
    wall_h : the spacing at the walls (None: uniform)
    steps : equal ESDIRK4 steps per unit time (at least one per output interval)
    """

    def __init__(self, flow: Flow | float, material: Material | None = None, kappa: float = 1.0, h: float = 0.04,
                 wall_h: float | None = None, steps: float = 2000.0):
        self.flow = flow if isinstance(flow, Flow) else Flow(flow)
        if isinstance(kappa, bool) or not isinstance(kappa, Real) or not np.isfinite(kappa) or kappa <= 0:
            raise ValueError(f"kappa must be a finite number > 0, got {kappa!r}")
        if not (isinstance(steps, Real) and steps > 0):
            raise ValueError(f"steps per unit time must be > 0, got {steps!r}")
        self.material, self.kappa, self.steps = material, float(kappa), float(steps)
        self.mesh: P2Mesh = fitted_mesh(material, h, wall_h)
        m = self.mesh
        xe = m.nodes[m.elements]                                  # (E, 6, 2)
        J = np.einsum("eai,qaj->eqij", xe, _DNQ)                  # dX/dξ at the quadrature points
        det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
        if det.min() <= 0:
            raise ValueError("an element of the mesh is inverted")
        Jinv = np.stack([np.stack([J[..., 1, 1], -J[..., 0, 1]], -1),
                         np.stack([-J[..., 1, 0], J[..., 0, 0]], -1)], -2) / det[..., None, None]
        self._grad = np.einsum("qak,eqkj->eqaj", _DNQ, Jinv)      # ∇_X φ_a: (E, 7, 6, 2)
        self._wdet = det * _WQ                                     # (E, 7)
        self._Xq = np.einsum("qa,eai->eqi", _NQ, xe).reshape(-1, 2)
        self._kap = np.where(m.material == 1, self.kappa, 1.0)
        rows = np.repeat(m.elements, 6, axis=1).ravel()
        cols = np.tile(m.elements, (1, 6)).ravel()
        self._rc = (rows, cols)
        n = m.n_nodes
        mass = np.einsum("eq,qa,qb->eab", self._wdet, _NQ, _NQ).ravel()
        M = sp.csr_matrix((mass, self._rc), shape=(n, n))
        z = m.nodes[:, 1]
        self.bottom, self.top = np.flatnonzero(z == 0.0), np.flatnonzero(z == 1.0)
        fixed = np.zeros(n, bool)
        fixed[self.bottom] = fixed[self.top] = True
        self._free = np.flatnonzero(~fixed)
        self._fixed = np.flatnonzero(fixed)
        self._theta_fixed = np.where(z[self._fixed] == 0.0, 1.0, 0.0)
        self._M = M
        self._Mff = M[self._free][:, self._free].tocsc()
        # the flow map at the quadrature points, advanced from s = 0
        self._s = 0.0
        self._x = self._Xq.copy()
        self._F = np.tile(np.eye(2), (len(self._Xq), 1, 1))
        self._states: dict[float, np.ndarray] = {}
        self._nusselt: dict[float, tuple[float, float]] = {}
        self._t, self._theta = 0.0, 1.0 - z
        self._k_last = None
        self.n_stages = 0

    # ------------------------------------------------------------ flow map
    def _rates(self, x, F):
        U = self.flow.peclet
        u, w = velocity_derivative(x, U, (0, 0), allow_outside=True)
        ux, wx = velocity_derivative(x, U, (1, 0), allow_outside=True)
        uz, wz = velocity_derivative(x, U, (0, 1), allow_outside=True)
        G = np.stack([np.stack([ux, uz], -1), np.stack([wx, wz], -1)], -2)
        return np.c_[u, w], G @ F

    def _map_to(self, s: float) -> None:
        ds = s - self._s
        if ds == 0 or self.flow.peclet == 0:
            self._s = s
            return
        n = max(1, int(np.ceil(np.pi * self.flow.peclet * abs(ds) / _MAX_DS)))
        d = ds / n
        x, F = self._x, self._F
        for _ in range(n):
            k1 = self._rates(x, F)
            k2 = self._rates(x + 0.5 * d * k1[0], F + 0.5 * d * k1[1])
            k3 = self._rates(x + 0.5 * d * k2[0], F + 0.5 * d * k2[1])
            k4 = self._rates(x + d * k3[0], F + d * k3[1])
            x = x + d / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            F = F + d / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        self._x, self._F, self._s = x, F, s

    # ------------------------------------------------------------ operators
    def stiffness(self, t: float) -> sp.csr_matrix:
        """``A(t)``: ``∫ ∇_X φ_a · κ F⁻¹F⁻ᵀ ∇_X φ_b dX`` on every node."""
        self._map_to(self.flow.pseudo_time(t))
        F = self._F
        # F⁻¹ (det F = 1 exactly for the flow; its numerical value is used)
        det = F[:, 0, 0] * F[:, 1, 1] - F[:, 0, 1] * F[:, 1, 0]
        Finv = np.stack([np.stack([F[:, 1, 1], -F[:, 0, 1]], -1), np.stack([-F[:, 1, 0], F[:, 0, 0]], -1)], -2)
        Finv /= det[:, None, None]
        K = np.einsum("pij,pkj->pik", Finv, Finv).reshape(self._wdet.shape + (2, 2))
        K *= (self._kap[:, None] * self._wdet)[..., None, None]
        KG = np.einsum("eqij,eqbj->eqbi", K, self._grad, optimize=True)
        a = np.einsum("eqai,eqbi->eab", self._grad, KG, optimize=True).ravel()
        n = self.mesh.n_nodes
        return sp.csr_matrix((a, self._rc), shape=(n, n))

    def _rhs(self, A, theta_f):
        """``−(A θ)_free`` with the wall values in place."""
        full = np.empty(self.mesh.n_nodes)
        full[self._free] = theta_f
        full[self._fixed] = self._theta_fixed
        return -(A @ full)[self._free]

    def _advance(self, t1: float) -> None:
        t0 = self._t
        if t1 <= t0:
            return
        n = max(1, int(np.ceil((t1 - t0) * self.steps - 1e-9)))
        dt = (t1 - t0) / n
        tab = ESDIRK4
        g = tab.gamma
        y = self._theta[self._free]
        Mff = self._Mff
        for step in range(n):
            t = t0 + step * dt
            k = np.empty((len(tab.c), len(y)))
            if self._k_last is not None and self._k_last[0] == t:
                k[0] = self._k_last[1]
            else:
                k[0] = spla.spsolve(Mff, self._rhs(self.stiffness(t), y))
            for i in range(1, len(tab.c)):
                z = y + dt * (tab.A[i, :i] @ k[:i])
                ti = t + tab.c[i] * dt if i < len(tab.c) - 1 else t + dt
                A = self.stiffness(ti)
                Aff = A[self._free][:, self._free]
                # (M + γΔt A) k_i = −A z (+ the walls)
                k[i] = _spd_solve(Mff + (g * dt) * Aff, self._rhs(A, z))
                self.n_stages += 1
            y = y + dt * (tab.b @ k)
            self._k_last = (t + dt, k[-1])
        self._t = t1
        self._theta = self._theta.copy()
        self._theta[self._free] = y

    def solve(self, times) -> None:
        """March to each of ``times`` (increasing) and keep the field there."""
        for t in sorted(float(t) for t in np.atleast_1d(times)):
            if t < self._t:
                raise ValueError(f"the reference has marched to t = {self._t}; it cannot go back to {t}")
            self._advance(t)
            self._states[t] = self._theta.copy()

    def _state(self, t: float) -> np.ndarray:
        t = float(t)
        if t not in self._states:
            self.solve([t])
        return self._states[t]

    # ------------------------------------------------------------ measures
    def nusselt(self, t: float) -> tuple[float, float]:
        """``(nu_top, nu_bot)`` at time t: the consistent wall fluxes (module docstring),
        kept (the flow map is marched to t anew for each: seconds on a fine mesh)."""
        t = float(t)
        if t not in self._nusselt:
            self._nusselt[t] = self._wall_fluxes(t)
        return self._nusselt[t]

    def _wall_fluxes(self, t: float) -> tuple[float, float]:
        theta = self._state(t)
        A = self.stiffness(t)
        rate = np.zeros_like(theta)
        rate[self._free] = spla.spsolve(self._Mff, self._rhs(A, theta[self._free]))
        r = self._M @ rate + A @ theta
        return float(-r[self.top].sum()), float(r[self.bottom].sum())

    def locate(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The element and barycentric coordinates (λ2, λ3) of material points X, inverting
        each element's quadratic map by Newton steps (the element of the straight-sided
        triangulation first, then its neighbours if the point lies in a curved part)."""
        m = self.mesh
        tri = m.triangulation
        X = np.clip(np.asarray(X, float), 0.0, 1.0)
        e = tri.find_simplex(X)
        if np.any(e < 0):
            raise ValueError("a point lies outside the mesh")
        xi = self._newton(e, X)
        bad = (xi.min(axis=1) < -1e-10) | (xi.sum(axis=1) > 1 + 1e-10)
        for j in range(3):
            if not bad.any():
                break
            ids = np.flatnonzero(bad)
            nb = tri.neighbors[e[ids], j]
            ok = nb >= 0
            ids, nb = ids[ok], nb[ok]
            cand = self._newton(nb, X[ids])
            inside = (cand.min(axis=1) >= -1e-10) & (cand.sum(axis=1) <= 1 + 1e-10)
            e[ids[inside]], xi[ids[inside]] = nb[inside], cand[inside]
            bad[ids[inside]] = False
        return e, xi

    def _newton(self, e, X):
        xe = self.mesh.nodes[self.mesh.elements[e]]  # (P, 6, 2)
        v = xe[:, :3]
        # the straight triangle's coordinates first
        T = np.stack([v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]], -1)
        xi = np.linalg.solve(T, (X - v[:, 0])[..., None])[..., 0]
        for _ in range(8):
            N, dN = _shape(1 - xi[:, 0] - xi[:, 1], xi[:, 0], xi[:, 1])
            r = np.einsum("pa,pai->pi", N, xe) - X
            J = np.einsum("pai,paj->pij", xe, dN)
            xi = xi - np.linalg.solve(J, r[..., None])[..., 0]
            if np.abs(r).max() < 1e-14:
                break
        return xi

    def evaluate(self, points: np.ndarray, t: float) -> np.ndarray:
        """T at spatial points at time t: each point traced back to its material point
        (:meth:`~.flow.Flow.advect`), the P2 field evaluated there."""
        theta = self._state(t)
        X, _ = self.flow.advect(np.asarray(points, float), t, 0.0, max_cfl=_MAX_DS)
        e, xi = self.locate(X)
        N, _ = _shape(1 - xi[:, 0] - xi[:, 1], xi[:, 0], xi[:, 1])
        return np.einsum("pa,pa->p", N, theta[self.mesh.elements[e]])
