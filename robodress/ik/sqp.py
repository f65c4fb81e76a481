"""Trust-region sequential QP on an :class:`~robodress.ik.problem.IKProblem`, solved with DAQP.

Each iteration linearises every residual and sphere gap at the current iterate
(one buffered CasADi call), builds the Gauss-Newton QP

    min_dx 0.5 dx^T H dx + f^T dx   s.t.  lo - x <= dx <= hi - x,  |dx| <= radius,
                                          g_k + G_k dx >= 0 for pairs near contact,
                                          a_k + A_k dx == 0 for the anchor,

and takes the step when it lowers the l1 merit
``cost + mu * (sum(max(0, -g)) + sum(|a|))``.
The box is kept exactly (every iterate is clipped into it), so only the sphere
rows are linearised; rows that cannot be met become DAQP soft constraints.

The position penalty is heavy (it stands for the seed's equality constraint), so a
good step can raise the merit through the second-order error of the position
alone (the Maratos effect), and the trust region would shrink until the
orientation or stretch terms stall. A rejected step therefore gets a second-order
correction first: the least-norm joint change that puts the trial point back on
the linearised position and anchor targets, and the corrected point is kept when
it lowers the merit enough.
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
_DAQP_EQUALITY = 5
_SOC_DAMPING = 1e-8  # [m^2]: keeps the correction finite near singular arm poses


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


class _QP:
    """Builds and solves the QP at one linearisation; preallocated bound arrays."""

    def __init__(self, na: int, ng: int, n_anchor: int, margin: float) -> None:
        self.na = na
        self.n_anchor = n_anchor
        self.margin = margin
        size = na + n_anchor + ng
        self.bl = np.empty(size)
        self.bu = np.full(size, _INF)
        self.sense = np.zeros(size, dtype=np.int32)
        self.sense[na : na + n_anchor] = _DAQP_EQUALITY
        self.mu = 1e3

    def step(
        self, lin: Linearizer, x: np.ndarray, lo: np.ndarray, hi: np.ndarray, radius: float
    ) -> tuple[np.ndarray, float] | None:
        """The step (na,) and its predicted merit decrease, or None when DAQP fails."""
        na, out = self.na, lin.out
        g, G = out["gap"], out["J_gap"]
        dlo = np.maximum(lo - x, -radius)
        dhi = np.minimum(hi - x, radius)
        sel = np.flatnonzero(g - np.abs(G) @ np.maximum(dhi, -dlo) < self.margin)
        k = na + self.n_anchor  # rows before the sphere rows
        m = k + len(sel)
        A = np.concatenate([out["J_anchor"], G[sel]]) if self.n_anchor else G[sel]
        bl, bu = self.bl[:m], self.bu[:m]
        bl[:na] = dlo
        bu[:na] = dhi
        bl[na:k] = bu[na:k] = -out["anchor"]
        bl[k:] = -g[sel]
        bu[k:] = _INF
        H, f = out["hess"], out["grad"]
        dx, _, flag, info = daqp.solve(H, f, A, bu, bl, self.sense[:m])
        if flag == _DAQP_INFEASIBLE:
            soft = self.sense[:m].copy()
            soft[na:] += _DAQP_SOFT
            dx, _, flag, info = daqp.solve(H, f, A, bu, bl, soft)
        if flag not in _DAQP_OPTIMAL or not np.isfinite(dx).all():
            return None
        dx = np.minimum(np.maximum(dx, dlo), dhi)
        viol_lin = 0.0
        if m > na:
            self.mu = max(self.mu, 1.5 * float(np.abs(info["lam"][na:]).max()))
            lin_rows = A @ dx
            viol_lin = float(np.abs(bl[na:k] - lin_rows[: k - na]).sum())
            viol_lin += float(np.maximum(bl[k:] - lin_rows[k - na :], 0.0).sum())
        viol = float(out["violation"][0])
        pred = -float(0.5 * dx @ H @ dx + f @ dx) + self.mu * (viol - viol_lin)
        return dx, pred

    def merit(self, lin: Linearizer) -> float:
        return float(lin.out["cost"][0]) + self.mu * float(lin.out["violation"][0])


def run_sqp(
    lins: tuple[Linearizer, Linearizer, Linearizer],
    x0: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    settings: IKSettings,
    radius: float | None = None,
) -> SQPOutcome:
    """Minimise the problem's cost from ``x0`` within the box ``[lo, hi]`` (shape (na,)).

    The three linearisers must already hold the request's parameters (targets,
    ``q_ref``, weights, ...) in ``P``; their ``x`` is overwritten. ``radius`` is the
    initial trust radius [rad]. The iteration stops when an accepted step is shorter
    than ``settings.step_tol`` (ten times shorter while the position error exceeds
    half of ``settings.reach_tol``) with the spheres separated.
    """
    cur, trial, corr = lins
    na = len(x0)
    radius_max = settings.trust_radius
    radius = radius_max if radius is None else min(radius, radius_max)
    reach_tol = 0.5 * settings.reach_tol
    viol_tol = 0.1 * settings.sphere_tol
    x = np.minimum(np.maximum(x0, lo), hi)
    cur.x[:] = x
    cur.evaluate()
    qp = _QP(na, len(cur.out["gap"]), len(cur.out["anchor"]), settings.activation_margin)
    status = "max_iterations"
    it = 0
    while it < settings.max_iterations:
        found = qp.step(cur, x, lo, hi, radius)
        it += 1
        if found is None:
            status = "qp_failed"
            break
        dx, pred = found
        step = float(np.abs(dx).max())
        x_new = np.minimum(np.maximum(x + dx, lo), hi)
        trial.x[:] = x_new
        trial.evaluate()
        merit = qp.merit(cur)
        tiny = 1e-12 * (1.0 + abs(merit))
        ared = merit - qp.merit(trial)
        accepted = ared >= 0.1 * pred or (pred <= tiny and ared >= -tiny)
        if not accepted:
            # Second-order correction: project the trial point back onto the targets.
            e, J = trial.out["eq"], trial.out["J_eq"]
            dc = -J.T @ np.linalg.solve(J @ J.T + _SOC_DAMPING * np.eye(len(e)), e)
            x_corr = np.minimum(np.maximum(x_new + dc, lo), hi)
            corr.x[:] = x_corr
            corr.evaluate()
            ared = merit - qp.merit(corr)
            if ared >= 0.1 * pred:
                accepted = True
                x_new = x_corr
                step = float(np.abs(x_corr - x).max())
                trial, corr = corr, trial
        if accepted:
            cur, trial = trial, cur
            x = x_new
            if ared >= 0.75 * pred and step >= 0.9 * radius:
                radius = min(2.0 * radius, radius_max)
            out = cur.out
            far = float(out["errors"].max(initial=0.0)) > reach_tol
            tol = 0.1 * settings.step_tol if far else settings.step_tol
            short = step < tol and step < 0.5 * radius  # a step cut by the radius is no proof
            if float(out["violation"][0]) <= viol_tol and (short or pred <= tiny):
                status = "converged"
                break
        else:
            radius = 0.25 * step
            if radius < 0.1 * settings.step_tol:
                status = "stalled"
                break
    out = cur.out
    return SQPOutcome(x, it, status, float(out["cost"][0]), float(out["violation"][0]))
