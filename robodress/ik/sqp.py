"""Trust-region sequential QP on an :class:`~robodress.ik.problem.IKProblem`, solved with DAQP.

Each iteration linearises every residual and sphere gap at the current iterate
(one buffered CasADi call), builds the Gauss-Newton QP

    min_dx 0.5 dx^T H dx + f^T dx   s.t.  lo - x <= dx <= hi - x,  |dx| <= radius,
                                          g_k + G_k dx >= 0 for pairs near contact,

and takes the step when it lowers the l1 merit ``cost + mu * sum(max(0, -g))``.
The box is kept exactly (every iterate is clipped into it), so only the sphere
rows are linearised; rows that cannot be met become DAQP soft constraints.
"""

from __future__ import annotations

from dataclasses import dataclass

import daqp
import numpy as np

from robodress.ik.problem import Linearizer
from robodress.ik.terms import IKSettings

_INF = 1e30
_DAQP_OPTIMAL = (1, 2)  # optimal, soft-optimal
_DAQP_INFEASIBLE = -1
_DAQP_SOFT = 8  # a row DAQP may violate at a price


@dataclass(frozen=True)
class SQPOutcome:
    """Where the iteration stopped.

    Attributes:
        x: Final active joint values [rad], shape (na,), inside ``[lo, hi]``.
        iterations: QP solves.
        status: ``converged``, ``max_iterations``, ``stalled`` or ``qp_failed``.
        cost: Objective at ``x``.
        violation: Sum of sphere penetrations at ``x`` by the linearised model's gaps [m].
    """

    x: np.ndarray
    iterations: int
    status: str
    cost: float
    violation: float


def run_sqp(
    lins: tuple[Linearizer, Linearizer],
    x0: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    settings: IKSettings,
    radius: float | None = None,
) -> SQPOutcome:
    """Minimise the problem's cost from ``x0`` within the box ``[lo, hi]`` (shape (na,)).

    Both linearisers must already hold the request's parameters (targets, ``q_ref``,
    weights, ...) in ``P``; their ``x`` is overwritten. ``radius`` is the initial
    trust radius [rad]. The iteration stops when an accepted step is shorter than
    ``settings.step_tol`` (ten times shorter while the position error exceeds half
    of ``settings.reach_tol``) with the spheres separated.
    """
    cur, trial = lins
    na = len(x0)
    radius_max = settings.trust_radius
    radius = radius_max if radius is None else min(radius, radius_max)
    reach_tol = 0.5 * settings.reach_tol
    viol_tol = 0.1 * settings.sphere_tol
    margin = settings.activation_margin
    x = np.minimum(np.maximum(x0, lo), hi)
    cur.x[:] = x
    cur.evaluate()
    mu = 1e3
    status = "max_iterations"
    it = 0
    ng = len(cur.out["gap"])
    bl = np.empty(na + ng)
    bu = np.full(na + ng, _INF)
    sense = np.zeros(na + ng, dtype=np.int32)
    while it < settings.max_iterations:
        out = cur.out
        g, G = out["gap"], out["J_gap"]
        viol = float(out["violation"][0])
        dlo = np.maximum(lo - x, -radius)
        dhi = np.minimum(hi - x, radius)
        sel = np.flatnonzero(g - np.abs(G) @ np.maximum(dhi, -dlo) < margin)
        m = na + len(sel)
        A = G[sel]
        bl[:na] = dlo
        bu[:na] = dhi
        bl[na:m] = -g[sel]
        H, f = out["hess"], out["grad"]
        dx, _, flag, info = daqp.solve(H, f, A, bu[:m], bl[:m], sense[:m])
        if flag == _DAQP_INFEASIBLE:
            soft = sense[:m].copy()
            soft[na:] = _DAQP_SOFT
            dx, _, flag, info = daqp.solve(H, f, A, bu[:m], bl[:m], soft)
        it += 1
        if flag not in _DAQP_OPTIMAL or not np.all(np.isfinite(dx)):
            status = "qp_failed"
            break
        dx = np.minimum(np.maximum(dx, dlo), dhi)
        if m > na:
            mu = max(mu, 1.5 * float(np.abs(info["lam"][na:]).max()))
        step = float(np.abs(dx).max())
        viol_lin = float(np.maximum(bl[na:m] - A @ dx, 0.0).sum()) if m > na else 0.0
        pred = -float(0.5 * dx @ H @ dx + f @ dx) + mu * (viol - viol_lin)
        x_new = np.minimum(np.maximum(x + dx, lo), hi)
        trial.x[:] = x_new
        trial.evaluate()
        tout = trial.out
        viol_new = float(tout["violation"][0])
        cost = float(out["cost"][0])
        ared = (cost + mu * viol) - (float(tout["cost"][0]) + mu * viol_new)
        tiny = 1e-12 * (1.0 + abs(cost))
        if ared >= 0.1 * pred or (pred <= tiny and ared >= -tiny):
            cur, trial = trial, cur
            x = x_new
            if ared >= 0.75 * pred and step >= 0.9 * radius:
                radius = min(2.0 * radius, radius_max)
            far = float(tout["errors"].max(initial=0.0)) > reach_tol
            tol = 0.1 * settings.step_tol if far else settings.step_tol
            if viol_new <= viol_tol and (step < tol or pred <= tiny):
                status = "converged"
                break
        else:
            radius = 0.25 * step
            if radius < 0.1 * settings.step_tol:
                status = "stalled"
                break
    out = cur.out
    return SQPOutcome(x, it, status, float(out["cost"][0]), float(out["violation"][0]))
