"""The semi-discrete right-hand side ``d/dt moments = M moments + c`` from fitted operators.

Generic over a method's moments (``f``; ``f, f_x, f_y``; IDO's ``f, f_x, f_y, f_xy``):
the moment ``D^α T`` of ``∂T/∂t + u·∇T = ∇²T`` obeys

* Eulerian form (fixed clouds, grids):
  ``∂(D^α T)/∂t = D^α ∇²T − Σ_{β ≤ α} C(α, β) Σ_j D^β u_j · D^{α−β+e_j} T``;
* Lagrangian form (particles moving with the flow, eqs 40, 44-45): the ``β = 0`` term is
  the motion itself, ``d(D^α T)/dt = D^α ∇²T − Σ_{0 < β ≤ α} C(α, β) Σ_j D^β u_j D^{α−β+e_j} T``
  (for ``α = e_x``: ``dT_x/dt = ∂_x∇²T − (u_x T_x + w_x T_z)``).

``D^α ∇²T`` is the method's diffusion target of the moment (``lap``, ``lap_x``, ...);
``D^γ T`` is the moment itself where the method carries it, else its fitted target. The
terms are subtracted one by one, the ``β ≠ 0`` terms first, with the
:class:`~mmsph_core.operator.Affine` algebra.
"""
from __future__ import annotations

from math import comb

import numpy as np

from ..basis import parse_target
from ..methods import Method, diffusion_target
from ..operator import Affine, Operator
from .flow import Flow

__all__ = ["rhs_targets", "semi_discrete"]

_AXES = "xy"


def _alpha(name: str) -> tuple[int, int]:
    ((alpha, _),) = parse_target(name, 2).items()
    return tuple(int(a) for a in alpha)


def _name(gamma) -> str:
    return "f" + "".join(_AXES[k] * int(g) for k, g in enumerate(gamma))


def _terms(alpha, moving: bool):
    """``(β, C(α, β), j, γ = α − β + e_j)`` of the advection of ``D^α T``, ``β ≠ 0`` first."""
    betas = [(bx, bz) for bx in range(alpha[0] + 1) for bz in range(alpha[1] + 1)]
    betas = [b for b in betas if any(b)] + ([] if moving else [(0, 0)])
    out = []
    for beta in betas:
        c = comb(alpha[0], beta[0]) * comb(alpha[1], beta[1])
        for j in range(2):
            gamma = [alpha[0] - beta[0], alpha[1] - beta[1]]
            gamma[j] += 1
            out.append((beta, c, j, tuple(gamma)))
    return out


def rhs_targets(method: Method, moving: bool, diffusion: bool = True) -> list[str]:
    """The targets :func:`semi_discrete` needs of ``method``: every moment's diffusion target
    (with ``diffusion``), then the derivatives the advection terms need that are not moments."""
    moments = method.moments(2)
    carried = {_alpha(m) for m in moments}
    out = list(method.diffusion_targets(2)) if diffusion else []
    for m in moments:
        for _, _, _, gamma in _terms(_alpha(m), moving):
            if gamma not in carried and _name(gamma) not in out:
                out.append(_name(gamma))
    return out


def semi_discrete(op: Operator, method: Method, points: np.ndarray, flow: Flow, t: float, moving: bool,
                  diffusion: bool = True) -> Affine:
    """``(M, c)`` at time t as one :class:`Affine` map of the stacked moments (see the module
    docstring); without ``diffusion`` the pure advection (a material indicator)."""
    moments = method.moments(2)
    index = {_alpha(m): k for k, m in enumerate(moments)}
    velocity = {}

    def vel(beta):
        if beta not in velocity:
            velocity[beta] = flow.derivative(points, beta, t)
        return velocity[beta]

    N = len(points)
    rows = []
    for m in moments:
        alpha = _alpha(m)
        row = op[diffusion_target(m, 2)] if diffusion else Affine.zeros(N, len(moments) * N)
        for beta, c, j, gamma in _terms(alpha, moving):
            field = vel(beta)[j] if c == 1 else c * vel(beta)[j]
            D = op.moment(index[gamma]) if gamma in index else op[_name(gamma)]
            row = row - D.scaled(field)
        rows.append(row)
    return rows[0] if len(rows) == 1 else Affine.vstack(rows)
