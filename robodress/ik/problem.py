"""The seed's collision-free IK as CasADi expressions, built once per rig and term set.

The decision variable is the vector of active joints ``x`` (shape (na,)); every
per-call quantity is a CasADi parameter packed into one vector ``P`` (held joints,
targets, directions, anchor, obstacle spheres), so a control tick only writes
numbers into preallocated buffers. Each objective term is a residual ``e(x)``
(the cost is a weighted sum of squares, which gives the QP its Gauss-Newton
Hessian), and each sphere pair a gap ``g(x) = ||c_i - c_j|| - r_i - r_j >= 0``.
One generated Function returns the cost, its gradient, the Gauss-Newton Hessian,
every gap and the gaps' Jacobian in a single call; weights and ``q_ref`` are
parameters too, so the same graph serves the recovery solve and the NLP baseline.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import mujoco
import numpy as np

from robodress.errors import DependencyError, IKError, UnknownNameError
from robodress.ik.terms import IKTerms
from robodress.model.casadi_fk import forward_expressions
from robodress.model.rig import RigModel

# Unused obstacle slots are parked this far away [m] so their gaps never activate.
PARKED_OBSTACLE = np.array([1e3, 1e3, 1e3, 0.0])
_EPS_NORM = 1e-12


@dataclass(frozen=True)
class ParamLayout:
    """Slices of the parameter vector ``P``.

    Attributes:
        q_hold: Full joint vector whose held entries are used [rad], (nq,).
        targets: Effector targets [m], (3 * ne,).
        x_ref: Reference of the active joints [rad], (na,).
        joint_weight: ``W`` of the active joints [1/rad^2], (na,).
        weights: Cost factor ``c`` of each residual block ``c * ||e||^2``, in
            :attr:`IKProblem.residual_names` order.
        direction: Orientation direction (unit), (3,) or empty.
        stretch: Stretch direction (unit), (3,) or empty.
        anchor: Anchor position [m], (3,) or empty.
        obstacles: Obstacle spheres ``(x, y, z, r)`` row-major, (4 * n_obs,).
        size: Length of ``P``.
    """

    q_hold: slice
    targets: slice
    x_ref: slice
    joint_weight: slice
    weights: slice
    direction: slice
    stretch: slice
    anchor: slice
    obstacles: slice
    size: int


def site_id(rig: RigModel, name: str) -> int:
    """MuJoCo id of a site; raises :class:`UnknownNameError` listing the sites."""
    m = rig.mj_model
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)
    if sid < 0:
        raise UnknownNameError("site", name, [m.site(i).name for i in range(m.nsite)])
    return sid


def moved_bodies(rig: RigModel, joints: np.ndarray) -> np.ndarray:
    """Mask over MuJoCo bodies moved by any joint in ``joints`` (q indices), shape (nbody,)."""
    m = rig.mj_model
    joint_bodies = {int(m.jnt_bodyid[rig.joints[int(j)].qpos_adr]) for j in joints}
    mask = np.zeros(m.nbody, dtype=bool)
    for b in range(1, m.nbody):
        mask[b] = b in joint_bodies or mask[int(m.body_parentid[b])]
    return mask


def limb_axes(rig: RigModel, effector: str, body_mask: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """Longest principal axis of each moved body on an effector's limb.

    Returns:
        ``(body_id, unit axis in the body frame)`` per body, root first. The axis is
        the body's longest capsule, pointing from its end nearer the body origin (the
        joint) to its far end, i.e. down the limb.
    """
    m = rig.mj_model
    chain = []
    b = rig.body_id(rig.effector(effector).body)
    while b > 0:
        chain.append(b)
        b = int(m.body_parentid[b])
    out = []
    for b in reversed(chain):
        caps = [c for c in rig.capsules.get(m.body(b).name, []) if np.linalg.norm(c.p1 - c.p0) > 0]
        if not caps or not body_mask[b]:
            continue
        c = max(caps, key=lambda c: float(np.linalg.norm(c.p1 - c.p0)))
        near, far = (c.p0, c.p1) if np.linalg.norm(c.p0) <= np.linalg.norm(c.p1) else (c.p1, c.p0)
        out.append((b, (far - near) / np.linalg.norm(far - near)))
    return out


class IKProblem:
    """The symbolic IK problem of one rig, effector set, active joint set and term set.

    Attributes:
        active: Indices (into q) of the optimised joints, shape (na,).
        effectors: Effector names, in target order.
        moving_spheres: Indices of the rig spheres moved by active joints, shape (nm,).
        pairs: Rig sphere pairs checked (those involving a moving sphere), shape (np, 2).
        obstacle_rows: ``(moving sphere, obstacle slot)`` of each obstacle gap, shape (no, 2).
        layout: Slices of the parameter vector.
        n_gaps: ``np + no``, the rows of ``g``.
        residual_names: The least-squares cost terms, in weight order.
        residuals: Their expressions ``e(x, P)`` (and ``anchor``), by name.
        cost: The objective ``sum_j W_j (x_j - x_ref_j)^2 + sum_k c_k ||e_k||^2``.
        gap: Sphere surface distances ``g(x, P)`` [m], shape (ng, 1); constraint ``g >= 0``.
        anchor: Anchor displacement ``p_anchor(x) - p_anchor^n`` [m], shape (3, 1) or
            (0, 1); constraint ``anchor == 0`` (the seed's anchor-node equality).
        function: ``(x, P) -> (cost, grad, hess, errors, violation, gap, J_gap,
            anchor, J_anchor, eq, J_eq)``, evaluated through :class:`Linearizer`.
    """

    def __init__(
        self,
        rig: RigModel,
        effectors: list[str],
        active: np.ndarray,
        terms: IKTerms,
        jit: bool = False,
    ) -> None:
        self.rig = rig
        self.terms = terms
        self.effectors = list(effectors)
        self.active = np.asarray(active, dtype=int)
        na, nq = len(self.active), rig.nq
        body_mask = moved_bodies(rig, self.active)
        sph = rig.spheres
        self.moving_spheres = np.flatnonzero(body_mask[sph.body_ids])
        mov_mask = np.zeros(len(sph.radii), dtype=bool)
        mov_mask[self.moving_spheres] = True
        self.pairs = sph.pairs_involving(mov_mask)
        n_obs = int(terms.max_obstacles)
        self.obstacle_rows = np.array(
            [(s, k) for k in range(n_obs) for s in self.moving_spheres], dtype=int
        ).reshape(-1, 2)
        self.n_gaps = len(self.pairs) + len(self.obstacle_rows)

        ne = len(self.effectors)
        names = ["position"]
        names += ["orientation"] if terms.orientation_weight > 0 else []
        names += ["stretch"] if terms.stretch_weight > 0 else []
        self.residual_names = names
        self.anchored = terms.anchor_site is not None
        sizes = {
            "q_hold": nq,
            "targets": 3 * ne,
            "x_ref": na,
            "joint_weight": na,
            "weights": len(names),
            "direction": 3 if "orientation" in names else 0,
            "stretch": 3 if "stretch" in names else 0,
            "anchor": 3 if self.anchored else 0,
            "obstacles": 4 * n_obs,
        }
        slices, start = {}, 0
        for key, size in sizes.items():
            slices[key] = slice(start, start + size)
            start += size
        self.layout = ParamLayout(**slices, size=start)

        self.x = ca.SX.sym("x", na)
        self.P = ca.SX.sym("P", start)
        q_hold = self.P[self.layout.q_hold]
        pos = {int(j): k for k, j in enumerate(self.active)}
        q = ca.vertcat(*[self.x[pos[i]] if i in pos else q_hold[i] for i in range(nq)])
        ex = forward_expressions(rig, q)
        self.residuals = self._residuals(ex, body_mask)
        self.gap = self._gaps(ex)
        anchor = self.residuals.get("anchor", ca.SX(0, 1))
        if self.anchored:
            body = int(rig.mj_model.site_bodyid[site_id(rig, str(terms.anchor_site))])
            if not body_mask[body]:  # no active joint moves it: nothing to constrain
                anchor = ca.SX(0, 1)
        self.anchor = anchor

        lay = self.layout
        w_joint, w_res = self.P[lay.joint_weight], self.P[lay.weights]
        r = self.x - self.P[lay.x_ref]
        cost = ca.dot(w_joint, r * r)
        grad = 2 * w_joint * r
        hess = ca.diag(2 * w_joint)
        for k, name in enumerate(names):
            e = self.residuals[name]
            J = ca.jacobian(e, self.x)
            cost += w_res[k] * ca.dot(e, e)
            grad += 2 * w_res[k] * (J.T @ e)
            hess += 2 * w_res[k] * (J.T @ J)
        self.cost = cost
        e_pos = ca.reshape(self.residuals["position"], 3, ne)
        errors = ca.sqrt(ca.sum1(e_pos * e_pos)).T
        # Constraint violation of the merit: sphere penetration plus anchor displacement [m].
        violation = ca.sum1(ca.fmax(-self.gap, 0)) + ca.sum1(ca.fabs(anchor))
        # The positions and the anchor: the SQP's correction step projects onto them.
        eq = ca.vertcat(self.residuals["position"], anchor)
        # Jacobians are returned transposed: column-major J^T is J row-major, so rows can be
        # sliced for DAQP without a copy of the layout.
        outs = [
            cost, grad, hess, errors, violation, self.gap, ca.jacobian(self.gap, self.x).T,
            anchor, ca.jacobian(anchor, self.x).T, eq, ca.jacobian(eq, self.x).T,
        ]  # fmt: skip
        self.out_names = [
            "cost", "grad", "hess", "errors", "violation", "gap", "J_gap",
            "anchor", "J_anchor", "eq", "J_eq",
        ]  # fmt: skip
        opts: dict = {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"]}}
        opts = opts if jit else {}
        try:
            self.function = ca.Function(
                "ik_qp_data", [self.x, self.P], [ca.densify(o) for o in outs], opts
            )
        except RuntimeError as exc:  # CasADi reports a failed JIT compile as RuntimeError
            raise DependencyError(
                f"IKSettings(jit=True) needs a working C compiler (cc): {exc}"
            ) from None

    def default_weights(self) -> np.ndarray:
        """The cost factors of :attr:`residual_names` from the terms, shape (n_res,).

        ``E_orientation = 1 - d^T r = 0.5 ||r - d||^2`` for unit vectors, hence the 0.5.
        """
        t = self.terms
        factor = {
            "position": t.position_weight,
            "orientation": 0.5 * t.orientation_weight,
            "stretch": 0.5 * t.stretch_weight,
        }
        return np.array([factor[n] for n in self.residual_names])

    def _residuals(self, ex, body_mask: np.ndarray) -> dict[str, ca.SX]:  # noqa: ANN001
        rig, terms, lay, P = self.rig, self.terms, self.layout, self.P
        ne = len(self.effectors)
        targets = ca.reshape(P[lay.targets], 3, ne)
        sites = [site_id(rig, e) for e in self.effectors]
        out = {
            "position": ca.vertcat(
                *[ex.site_position(sid) - targets[:, k] for k, sid in enumerate(sites)]
            )
        }
        if "orientation" in self.residual_names:
            name = terms.orientation_effector or self.effectors[0]
            out["orientation"] = self._axis(ex, name) - P[lay.direction]
        if "stretch" in self.residual_names:
            name = terms.stretch_effector or self.effectors[0]
            axes = limb_axes(rig, name, body_mask)
            if not axes:
                raise IKError(f"effector {name!r} has no limb body moved by the active joints")
            d_s = P[lay.stretch]
            out["stretch"] = ca.vertcat(*[ex.body_R[b] @ ca.DM(axis) - d_s for b, axis in axes])
            self.stretch_bodies = [rig.mj_model.body(b).name for b, _ in axes]
        if terms.anchor_site is not None:
            anchor_id = site_id(rig, str(terms.anchor_site))
            out["anchor"] = ex.site_position(anchor_id) - P[lay.anchor]
        return out

    def _gaps(self, ex) -> ca.SX:  # noqa: ANN001 - KinematicExpressions
        sph = self.rig.spheres
        centers = [ex.point(int(b), c) for b, c in zip(sph.body_ids, sph.local_centers)]
        gaps = [_gap(centers[i], centers[j], sph.radii[i] + sph.radii[j]) for i, j in self.pairs]
        n_obs = int(self.terms.max_obstacles)
        if n_obs:
            obs = ca.reshape(self.P[self.layout.obstacles], 4, n_obs)
            for s, k in self.obstacle_rows:
                gaps.append(_gap(centers[s], obs[:3, k], sph.radii[s] + obs[3, k]))
        return ca.vertcat(*gaps) if gaps else ca.SX(0, 1)

    def _axis(self, ex, effector: str) -> ca.SX:  # noqa: ANN001 - KinematicExpressions
        """Unit centre-to-tip axis of an effector (the site's z axis when it has no tip)."""
        eff = self.rig.effector(effector)
        sid = site_id(self.rig, effector)
        if eff.tip_site is None:
            return ex.site_rotation(sid)[:, 2]
        tid = site_id(self.rig, eff.tip_site)
        m = self.rig.mj_model
        length = float(np.linalg.norm(m.site_pos[tid] - m.site_pos[sid]))
        if m.site_bodyid[tid] != m.site_bodyid[sid] or length <= 0:
            raise IKError(f"effector {effector!r}: its tip site must sit on the same body")
        return (ex.site_position(tid) - ex.site_position(sid)) / length

    def nlp(self) -> dict[str, ca.SX]:
        """The same problem as an NLP for ``casadi.nlpsol``: ``g = [gap; anchor]``.

        Bounds: ``0 <= gap`` and ``anchor == 0`` (see :meth:`IKSolver.nlp_arguments`).
        """
        return {"x": self.x, "p": self.P, "f": self.cost, "g": ca.vertcat(self.gap, self.anchor)}

    def buffers(self) -> Linearizer:
        """A zero-copy evaluator of the linearisation with its own output arrays."""
        return Linearizer(self)


def _gap(c_i: ca.SX, c_j: ca.SX, reach: ca.SX | float) -> ca.SX:
    diff = c_i - c_j
    return ca.sqrt(ca.dot(diff, diff) + _EPS_NORM) - reach


class Linearizer:
    """Evaluates :attr:`IKProblem.function` through a CasADi FunctionBuffer.

    Write the inputs into :attr:`x` and :attr:`P` (in place) and call
    :meth:`evaluate`; the outputs appear in :attr:`out`: ``cost`` (1,), ``grad``
    (na,), ``hess`` (na, na), ``errors`` (ne,) effector position errors [m],
    ``violation`` (1,) summed sphere penetration [m], ``gap`` (ng,) [m], ``J_gap``
    (ng, na) [m/rad], C-contiguous, the anchor displacement ``anchor`` (3,) or (0,) [m]
    with ``J_anchor``, and the position and anchor residuals stacked, ``eq`` (neq,) [m]
    with ``J_eq`` (neq, na). Each instance owns its arrays, so two of them can
    hold the linearisations of two iterates.
    """

    def __init__(self, problem: IKProblem) -> None:
        f = problem.function
        self.x = np.zeros(f.nnz_in(0))
        self.P = np.zeros(f.nnz_in(1))
        self._flat = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        self.out: dict[str, np.ndarray] = dict(zip(problem.out_names, self._flat))
        self.out["hess"] = self.out["hess"].reshape(f.size_out(2), order="F")
        ng, na = problem.n_gaps, f.nnz_in(0)
        self.out["J_gap"] = self.out["J_gap"].reshape(ng, na)
        self.out["J_eq"] = self.out["J_eq"].reshape(-1, na)
        self.out["J_anchor"] = self.out["J_anchor"].reshape(-1, na)
        self._buf, self._eval = f.buffer()
        # The buffers keep pointers into these arrays: they are never reallocated.
        self._buf.set_arg(0, memoryview(self.x))  # type: ignore[call-arg, arg-type]
        self._buf.set_arg(1, memoryview(self.P))  # type: ignore[call-arg, arg-type]
        for i, flat in enumerate(self._flat):
            self._buf.set_res(i, memoryview(flat))  # type: ignore[call-arg, arg-type]

    def evaluate(self) -> None:
        """Fill :attr:`out` at the current :attr:`x` and :attr:`P`."""
        self._eval()
