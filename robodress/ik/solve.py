"""The IK solver: validates a request, runs the sequential QP, re-checks the answer.

Usage, one alignment tick (right hand, right arm active, left arm held)::

    solver = IKSolver(rig, ["r_hand"], active_joints=range(7, 13),
                      terms=IKTerms(orientation_weight=1.0))
    result = solver.solve(IKRequest(targets=p_n + step * d, q_n=q_n, q_ref=q_start,
                                    box=backend.command_box(), direction=d))
    backend.send_positions(result.q)   # inside the box: nothing gets clipped

Every answer passes :class:`~robodress.ik.check.PoseChecker` (MuJoCo FK, not the
solver's own graph). When the optimiser's pose fails it, the solver returns the
last command (clipped into the box) if that is safe, else the nearest safe pose to
it inside the box, and says why in ``IKResult.reason``.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Iterator, Sequence

import numpy as np

from robodress.errors import IKError, SafetyError
from robodress.ik.check import CheckReport, PoseChecker
from robodress.ik.problem import PARKED_OBSTACLE, IKProblem
from robodress.ik.request import Prepared, finite, prepare, unit
from robodress.ik.seeds import SeedLibrary
from robodress.ik.sqp import run_sqp
from robodress.ik.terms import IKRequest, IKResult, IKSettings, IKTerms
from robodress.model.rig import RigModel

logger = logging.getLogger(__name__)


class NoSafePoseError(IKError, SafetyError):
    """Neither the solution, nor ``q_n``, nor any pose found near it in the box is safe."""


class IKSolver:
    """Collision-free IK for one rig, effector set, active joint set and term set.

    The CasADi problem is built once here; :meth:`solve` only writes parameters.

    Args:
        rig: The rig.
        effectors: Effector site names whose positions are targeted, e.g. ``["r_hand"]``.
        active_joints: Joint indices or names to optimise (default: every effector's
            chain); the other joints are held at ``q_n``.
        terms: Cost terms and weights.
        settings: Numerical settings.
        rng: Random source of the seed library for far targets (default: seeded 0).

    Raises:
        UnknownNameError: An effector, joint or site does not exist.
        IKError: An effector is moved by no active joint, or a weight is invalid.
    """

    def __init__(
        self,
        rig: RigModel,
        effectors: Sequence[str],
        active_joints: Iterable[int | str] | None = None,
        terms: IKTerms | None = None,
        settings: IKSettings | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.rig = rig
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self._seeds: SeedLibrary | None = None
        self.terms = terms = terms or IKTerms()
        self.settings = settings = settings or IKSettings()
        if not effectors:
            raise IKError("the IK needs at least one effector")
        self.effectors = [rig.effector(e).name for e in effectors]
        if active_joints is None:
            active = sorted({j for e in self.effectors for j in rig.effector(e).chain})
        else:
            index = rig.joint_index
            active = sorted({index(j) if isinstance(j, str) else int(j) for j in active_joints})
        if not active or active[0] < 0 or active[-1] >= rig.nq:
            raise IKError(f"active joints must be indices in [0, {rig.nq}), got {active}")
        self.active = np.array(active, dtype=int)
        for e in self.effectors:
            if not set(rig.effector(e).chain) & set(active):
                raise IKError(f"effector {e!r} is moved by none of the active joints {active}")
        try:
            w = np.broadcast_to(np.asarray(terms.joint_weight, dtype=float), (len(active),))
        except ValueError:
            raise IKError(f"joint_weight must be one value or {len(active)} values") from None
        if np.any(w <= 0) or terms.position_weight <= 0:
            raise IKError("joint and position weights must be > 0")
        self._joint_weight = w.copy()
        self.problem = IKProblem(rig, self.effectors, self.active, terms, jit=settings.jit)
        pb = self.problem
        self._lins = (pb.buffers(), pb.buffers(), pb.buffers())
        st = settings
        self.checker = PoseChecker(
            rig, self.effectors, pb.pairs, pb.moving_spheres, st.joint_tol, st.sphere_tol,
            terms.anchor_site,
        )  # fmt: skip
        self._term_weights = self.problem.default_weights()

    # ------------------------------------------------------------------ public

    def solve(self, request: IKRequest) -> IKResult:
        """Solve one request; the returned pose is always checked safe.

        Raises:
            IKError: The request is malformed (NaN or infinite target, wrong shape,
                missing direction, too many obstacles).
            NoSafePoseError: No safe pose exists near ``q_n`` in the box (``q_n`` is
                unsafe and the box is too small to leave the collision).
        """
        prep = prepare(
            self.rig, self.effectors, request, self.terms.max_obstacles, self.settings.joint_tol
        )
        self._write_parameters(prep, request)
        lo, hi = prep.lower[self.active], prep.upper[self.active]
        it_total = 0
        failure = ""
        best: tuple[np.ndarray, CheckReport] | None = None
        best_key = (True, np.inf)
        for k, x0 in enumerate(self._starts(prep)):
            if k > 0 and best is not None and self._reached(best[1]):
                break
            out = run_sqp(self._lins, x0, lo, hi, self.settings)
            it_total += out.iterations
            q = self._full(prep, out.x)
            report = self._check(q, prep)
            if not report.ok:
                logger.debug("IK start %d rejected by the re-check: %s", k, report.reason)
                failure = f"solver answer rejected ({out.status}): {report.reason}"
                continue
            # A pose that keeps the anchor beats any that moves it; then the lower cost wins.
            key = (report.anchor_error > self.settings.reach_tol, out.cost)
            if key < best_key:
                best, best_key = (q, report), key
        if best is not None:
            q, report = best
            return self._result(q, report, "solved", "", it_total)
        return self._fallback(prep, failure, it_total)

    def nlp_arguments(self, request: IKRequest) -> dict[str, np.ndarray]:
        """Arguments of a ``casadi.nlpsol`` built on ``self.problem.nlp()`` for ``request``.

        Used to solve the very same problem with another NLP solver (the benchmark's
        ipopt baseline): ``x0`` (the start), ``p``, ``lbx``/``ubx`` (the bounds of the
        active joints) and ``lbg``/``ubg``.
        """
        prep = prepare(
            self.rig, self.effectors, request, self.terms.max_obstacles, self.settings.joint_tol
        )
        self._write_parameters(prep, request)
        a, n_anchor = self.active, int(self.problem.anchor.numel())
        ng = self.problem.n_gaps
        return {
            "x0": prep.q_init[a].copy(),
            "p": self._lins[0].P.copy(),
            "lbx": prep.lower[a].copy(),
            "ubx": prep.upper[a].copy(),
            "lbg": np.zeros(ng + n_anchor),
            "ubg": np.concatenate([np.full(ng, np.inf), np.zeros(n_anchor)]),
        }

    def full_pose(self, x: np.ndarray, request: IKRequest) -> np.ndarray:
        """The full pose (nq,) of active joint values ``x`` (na,), held joints from ``request``."""
        prep = prepare(
            self.rig, self.effectors, request, self.terms.max_obstacles, self.settings.joint_tol
        )
        return self._full(prep, np.asarray(x, dtype=float))

    def _reached(self, report: CheckReport) -> bool:
        tol = self.settings.reach_tol
        return report.residual <= tol and report.anchor_error <= tol

    def _result(
        self, q: np.ndarray, report: CheckReport, status: str, reason: str, iterations: int
    ) -> IKResult:
        reached = self._reached(report)
        if not reached:
            notes = [reason] if reason else []
            if report.residual > self.settings.reach_tol:
                notes.append(f"target not reached: {report.residual * 1e3:.2f} mm away")
            if report.anchor_error > self.settings.reach_tol:
                notes.append(f"anchor moved {report.anchor_error * 1e3:.2f} mm")
            reason = "; ".join(notes)
        return IKResult(
            q, reached, report.residual, status, reason, iterations, report.min_clearance,
            report.anchor_error,
        )  # fmt: skip

    # ----------------------------------------------------------------- helpers

    def _full(self, prep: Prepared, x: np.ndarray) -> np.ndarray:
        q = prep.q_hold.copy()
        q[self.active] = x
        return q

    def _check(self, q: np.ndarray, prep: Prepared) -> CheckReport:
        q_n = prep.q_n if prep.speed else None
        anchor = self._lins[0].P[self.problem.layout.anchor] if self.problem.anchored else None
        return self.checker.check(
            q, prep.lower, prep.upper, q_n, prep.targets, prep.obstacles, anchor
        )

    def _starts(self, prep: Prepared) -> Iterator[np.ndarray]:
        """``q_init``, then (no speed window only) library poses near the targets."""
        a = self.active
        yield prep.q_init[a]
        if prep.speed or self.settings.restarts <= 0:
            return
        chains = {j for e in self.effectors for j in self.rig.effector(e).chain}
        varied = np.array([k for k, j in enumerate(a) if j in chains], dtype=int)
        if self._seeds is None:
            self._seeds = SeedLibrary(
                self.checker, a[varied], self.rig.home, self.settings.seed_library, self._rng
            )
        for pose in self._seeds.nearest(prep.targets, self.settings.restarts):
            x = prep.q_init[a].copy()
            x[varied] = pose
            yield x

    def _fallback(self, prep: Prepared, failure: str, iterations: int) -> IKResult:
        q_hold = prep.q_hold
        report = self._check(q_hold, prep)
        if report.ok:
            logger.warning("IK holds q_n: %s", failure)
            return self._result(q_hold, report, "held", failure, iterations)
        a, lay = self.active, self.problem.layout
        for lin in self._lins:  # nearest safe pose: only ||q - q_n||^2 and the constraints
            lin.P[lay.x_ref] = q_hold[a]
            lin.P[lay.joint_weight] = 1.0
            lin.P[lay.weights] = 0.0
        out = run_sqp(self._lins, q_hold[a], prep.lower[a], prep.upper[a], self.settings)
        q = self._full(prep, out.x)
        rec = self._check(q, prep)
        if rec.ok:
            reason = f"{failure}; q_n is unsafe ({report.reason}): moved to the nearest safe pose"
            logger.warning("IK recovery: %s", reason)
            return self._result(q, rec, "recovered", reason, iterations + out.iterations)
        raise NoSafePoseError(
            f"no safe pose in the box: q_n is unsafe ({report.reason}) and the nearest pose "
            f"found is too ({rec.reason}); solver: {failure}"
        )

    def _write_parameters(self, prep: Prepared, req: IKRequest) -> None:
        """Pack the request into the parameter vector of both linearisers."""
        lay, terms, a = self.problem.layout, self.terms, self.active
        P = self._lins[0].P
        P[lay.q_hold] = prep.q_hold
        P[lay.targets] = prep.targets.ravel()
        P[lay.x_ref] = prep.q_ref[a]
        P[lay.joint_weight] = self._joint_weight
        P[lay.weights] = self._term_weights
        if lay.direction.stop > lay.direction.start:
            if req.direction is None:
                raise IKError("the orientation term needs request.direction")
            P[lay.direction] = unit("direction", req.direction)
        if lay.anchor.stop > lay.anchor.start:
            if req.anchor_position is None:
                P[lay.anchor] = self.checker.site_position(prep.q_n, str(terms.anchor_site))
            else:
                P[lay.anchor] = finite("anchor_position", req.anchor_position, (3,))
        if lay.stretch.stop > lay.stretch.start:
            if req.stretch_direction is not None:
                P[lay.stretch] = unit("stretch_direction", req.stretch_direction)
            elif terms.anchor_site is not None:
                eff = terms.stretch_effector or self.effectors[0]
                d = self.checker.site_position(prep.q_n, eff) - P[lay.anchor]
                P[lay.stretch] = unit("stretch direction (anchor to effector)", d)
            else:
                raise IKError("the stretch term needs request.stretch_direction or an anchor")
        if terms.max_obstacles:
            slots = np.tile(PARKED_OBSTACLE, (terms.max_obstacles, 1))
            slots[: len(prep.obstacles)] = prep.obstacles
            P[lay.obstacles] = slots.ravel()
        for lin in self._lins[1:]:
            lin.P[:] = P
