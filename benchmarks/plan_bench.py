"""Traversal planning benchmark: our RRT-Connect + smoothing vs OMPL RRTConnect + simplifier.

Both planners get the same checkers: the batched sphere checker for states and
the certified edge check (as an ``ob.MotionValidator`` subclass for OMPL). The
query set (benchmarks/data/plan_queries.json, regenerated with --regenerate)
holds seeded 6-D (left arm, right arm held) and 12-D (both arms) queries whose
straight line collides, labelled by what it hits (torso, the other arm, self).

    python benchmarks/plan_bench.py [--quick] [--json] [--regenerate]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from robodress.errors import PlanningError
from robodress.model import load_rig
from robodress.planning.planner import PlannerSettings, make_checker, plan_path, smooth_path
from robodress.planning.rrt_connect import rrt_connect
from robodress.planning.smoothing import path_length
from robodress.planning.timing import time_parameterize
from robodress.safety import JointLimits

QUERIES = Path(__file__).parent / "data" / "plan_queries.json"
RECHECK_STEP = 0.005  # [rad]
N_PER_DIM = 40
QUICK_PER_DIM = 12


def _kind(rig, checker, motion, a, b) -> str | None:
    """What the straight line a -> b hits first ('torso', 'arm', 'self'), None if it is free."""
    pts = motion.valid_prefix(a, b, 0.05)
    if len(pts) and np.array_equal(pts[-1], b):
        return None
    n = int(np.ceil(np.abs(b - a).max() / 0.005))
    Q = a + np.linspace(0, 1, n + 1)[:, None] * (b - a)
    c = checker.clearances(Q)
    bad = np.flatnonzero((c < 0).any(axis=0))
    if len(bad) == 0:
        return "graze"
    names = [rig.mj_model.body(int(x)).name for x in rig.spheres.body_ids]
    kinds = set()
    for p in bad:
        i, j = checker.pairs[p]
        bi, bj = names[i][:2], names[j][:2]
        if names[i] == "torso" or names[j] == "torso":
            kinds.add("torso")
        elif bi != bj:
            kinds.add("arm")
        else:
            kinds.add("self")
    for k in ("arm", "torso", "self"):
        if k in kinds:
            return k
    return "self"


def _pool(rig, arm: str, rng, n: int = 1500) -> tuple[np.ndarray, np.ndarray]:
    """Collision-free configurations of one arm (the other at home) and its hand positions."""
    from robodress.model import MujocoKinematics

    joints = np.arange(6) if arm == "l" else np.arange(7, 13)
    site = "l_clamp" if arm == "l" else "r_hand"
    checker, _ = make_checker(rig, rig.home, joints)
    Q = rng.uniform(checker.lower, checker.upper, size=(n, 6))
    Q = Q[checker.is_valid(Q)]
    kin = MujocoKinematics(rig)
    hands = np.array([kin.site_pose(checker.full(q)[0], site).p_world for q in Q])
    return Q, hands


def generate(rig) -> list[dict]:
    """Seeded queries whose straight line collides, built around narrow passages.

    Per dimension: a third pass around the torso (hands from in front of the chest to
    behind the body), a third around the other arm (which crosses in front of the
    chest), the rest random pairs whose straight line collides.
    """
    rng = np.random.default_rng(2024)
    left, lh = _pool(rig, "l", rng)
    right, rh = _pool(rig, "r", rng)
    front_l = np.flatnonzero((lh[:, 0] > 0.12) & (lh[:, 1] < 0.15))
    back_l = np.flatnonzero(lh[:, 0] < -0.08)
    front_r = np.flatnonzero((rh[:, 0] > 0.12) & (rh[:, 1] > -0.15))
    back_r = np.flatnonzero(rh[:, 0] < -0.08)
    arms = rig.arm_joint_indices
    out: list[dict] = []

    def pick(idx):
        return int(rng.choice(idx))

    def make(dim, want_kind, draw):
        tries = 0
        while tries < 4000:
            tries += 1
            qs, qg = draw()
            joints = np.arange(6) if dim == 6 else arms
            checker, motion = make_checker(rig, qs, joints)
            a, b = qs[joints], qg[joints]
            if checker.fixed_clearance < 0 or not checker.is_valid(np.stack([a, b])).all():
                continue
            kind = _kind(rig, checker, motion, a, b)
            if kind is None or kind == "graze" or (want_kind and kind != want_kind):
                continue
            return {
                "dim": dim,
                "joints": joints.tolist(),
                "kind": kind,
                "q_start": qs.tolist(),
                "q_goal": qg.tolist(),
            }
        raise RuntimeError(f"no {want_kind} query for {dim}-D")

    def full(lq, rq):
        q = rig.home.copy()
        q[:6], q[7:13] = lq, rq
        return q

    def torso6():
        r = right[pick(back_r)]
        return full(left[pick(front_l)], r), full(left[pick(back_l)], r)

    def arm6():
        r = right[pick(front_r)]
        return full(left[pick(front_l)], r), full(left[pick(front_l)], r)

    def any6():
        r = right[rng.integers(len(right))]
        return full(left[rng.integers(len(left))], r), full(left[rng.integers(len(left))], r)

    def torso12():
        return (
            full(left[pick(front_l)], right[pick(front_r)]),
            full(left[pick(back_l)], right[pick(back_r)]),
        )

    def arm12():
        return (
            full(left[pick(front_l)], right[pick(front_r)]),
            full(left[pick(front_l)], right[pick(front_r)]),
        )

    def any12():
        return (
            full(left[rng.integers(len(left))], right[rng.integers(len(right))]),
            full(left[rng.integers(len(left))], right[rng.integers(len(right))]),
        )

    third = N_PER_DIM // 3
    for dim, kinds in ((6, (torso6, arm6, any6)), (12, (torso12, arm12, any12))):
        batch = []
        for i in range(N_PER_DIM):
            which = i % 3  # interleave so --quick (the first queries) keeps the mix
            want = ("torso", "arm", None)[which] if i < 3 * third else None
            batch.append(make(dim, want, kinds[which] if want else kinds[2]))
        out.extend(batch)
    return out


def recheck(checker, path: np.ndarray) -> bool:
    """Every state at most RECHECK_STEP apart per joint along the path is collision-free."""
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.abs(b - a).max() / RECHECK_STEP)))
        Q = a + np.linspace(0, 1, n + 1)[:, None] * (b - a)
        Q[-1] = b
        if not checker.is_valid(Q).all():
            return False
    return True


def run_ompl(checker, motion, a, b, seed: int) -> tuple[float, np.ndarray | None]:
    """OMPL RRTConnect + PathSimplifier.simplifyMax with our checkers; (seconds, path)."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(seed + 1)
    d = checker.dim
    space = ob.RealVectorStateSpace(d)
    bounds = ob.RealVectorBounds(d)
    for i in range(d):
        bounds.setLow(i, float(checker.lower[i]))
        bounds.setHigh(i, float(checker.upper[i]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)

    def valid(s) -> bool:
        return bool(motion.is_valid(np.array(s[0:d])[None])[0])

    class Motion(ob.MotionValidator):
        def checkMotion(self, s1, s2) -> bool:  # noqa: N802 - OMPL's name
            p, q = np.array(s1[0:d]), np.array(s2[0:d])
            return bool(motion.segments_valid(p[None], q[None])[0])

    si.setStateValidityChecker(valid)
    mv = Motion(si)
    si.setMotionValidator(mv)
    si.setup()
    start, goal = space.allocState(), space.allocState()
    for i in range(d):
        start[i], goal[i] = float(a[i]), float(b[i])
    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(start, goal)
    planner = og.RRTConnect(si)
    planner.setProblemDefinition(pdef)
    planner.setup()
    t0 = time.perf_counter()
    status = planner.solve(10.0)
    if not pdef.hasExactSolution():
        return time.perf_counter() - t0, None
    path = pdef.getSolutionPath()
    og.PathSimplifier(si).simplifyMax(path)
    dt = time.perf_counter() - t0
    del status
    return dt, np.array([path.getState(i)[0:d] for i in range(path.getStateCount())])


def timed_duration(rig, checker, path: np.ndarray) -> float:
    """Duration of the path timed at the rig's limits and control rate [s]."""
    traj = time_parameterize(checker.full(path), JointLimits.from_rig(rig), rig.control_dt)
    return traj.duration


def split_times(rig, qs, qg, joints, settings, seed) -> dict:
    """The same query again, RRT-Connect and smoothing timed apart [ms]."""
    checker, motion = make_checker(rig, qs, joints, settings=settings)
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    res = rrt_connect(
        qs[joints], qg[joints], lambda g: g.uniform(checker.lower, checker.upper),
        motion.is_valid, motion.valid_prefix, rng, settings.step,
        max_iterations=settings.max_iterations, max_nodes=settings.max_nodes,
    )  # fmt: skip
    t1 = time.perf_counter()
    smooth_path(res.path, motion, rng, settings)
    t2 = time.perf_counter()
    return {"rrt_ms": 1e3 * (t1 - t0), "smooth_ms": 1e3 * (t2 - t1), "rrt_nodes": res.nodes}


def fk_speed(rig) -> dict:
    """Per-state cost of sphere FK + pair clearances: numpy batch vs CasADi map [us]."""
    import casadi as ca

    from robodress.model.casadi_fk import forward_expressions

    checker, _ = make_checker(rig, rig.home)
    qa = ca.SX.sym("q", checker.dim)
    qfull = [ca.SX(float(v)) for v in rig.home]
    for c, i in enumerate(checker.joints):
        qfull[i] = qa[c]
    expr = forward_expressions(rig, ca.vertcat(*qfull))
    sph = rig.spheres
    cen = [expr.geom_position(int(g)) for g in sph.geom_ids]
    clr = [ca.norm_2(cen[i] - cen[j]) - sph.radii[i] - sph.radii[j] for i, j in sph.pairs]
    f = ca.Function("clearance", [qa], [ca.vertcat(*clr)])
    rng = np.random.default_rng(0)
    out = {}
    for n in (1, 64):
        Q = rng.uniform(checker.lower, checker.upper, size=(n, checker.dim))
        fm = f.map(n)
        for name, fn in (
            ("numpy", lambda Q=Q: checker.clearances(Q)),
            ("casadi_map", lambda Q=Q, fm=fm: np.asarray(fm(Q.T))),
        ):
            t0 = time.perf_counter()
            for _ in range(50):
                fn()
            out[f"{name}_us_per_state_n{n}"] = (time.perf_counter() - t0) / 50 / n * 1e6
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=f"{QUICK_PER_DIM} queries per dimension")
    ap.add_argument("--json", action="store_true", help="print one JSON object last")
    ap.add_argument("--regenerate", action="store_true", help="rewrite the shipped query set")
    ap.add_argument("--no-ompl", action="store_true", help="skip the OMPL baseline")
    args = ap.parse_args()
    rig = load_rig()
    if args.regenerate or not QUERIES.exists():
        QUERIES.write_text(json.dumps(generate(rig), indent=1) + "\n")
    queries = json.loads(QUERIES.read_text())
    settings = PlannerSettings()
    rows = []
    for dim in (6, 12):
        qs = [q for q in queries if q["dim"] == dim]
        if args.quick:
            qs = qs[:QUICK_PER_DIM]
        for k, q in enumerate(qs):
            joints = np.array(q["joints"])
            qs_, qg = np.array(q["q_start"]), np.array(q["q_goal"])
            checker, motion = make_checker(rig, qs_, joints, settings=settings)
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                path = plan_path(
                    rig, qs_, qg, joints=joints, rng=np.random.default_rng(k), settings=settings
                )
                ours = path.q[:, joints]
            except PlanningError as exc:
                print(f"  ours failed on {dim}-D #{k}: {exc}", file=sys.stderr)
                ours = None
            t_ours, c_ours = time.perf_counter() - t0, time.process_time() - c0
            row = {
                "dim": dim,
                "kind": q["kind"],
                "ms": 1e3 * t_ours,
                "cpu_ms": 1e3 * c_ours,
                "ok": ours is not None,
            }
            if ours is not None:
                row.update(split_times(rig, qs_, qg, joints, settings, k))
            if ours is not None:
                row["duration_s"] = timed_duration(rig, checker, ours)
                row["valid"] = recheck(checker, ours)
                row["length"] = path_length(ours)
                row["start_exact"] = bool(np.array_equal(path.q[0], qs_))
            if not args.no_ompl:
                c0 = time.process_time()
                t_o, p_o = run_ompl(checker, motion, qs_[joints], qg[joints], k)
                row["ompl_ms"] = 1e3 * t_o
                row["ompl_cpu_ms"] = 1e3 * (time.process_time() - c0)
                if p_o is not None:
                    row["ompl_length"] = path_length(p_o)
                    row["ompl_valid"] = recheck(checker, p_o)
                    row["ompl_duration_s"] = timed_duration(rig, checker, p_o)
            rows.append(row)
            print(
                f"{dim:2d}-D {k:2d} {q['kind']:6s} ours {row['ms']:7.1f} ms "
                f"len {row.get('length', float('nan')):5.2f} valid {row.get('valid')} | "
                f"ompl {row.get('ompl_ms', float('nan')):7.1f} ms "
                f"len {row.get('ompl_length', float('nan')):5.2f}"
            )
    summary = summarize(rows, args.no_ompl)
    summary.update(fk_speed(rig))
    for key, val in summary.items():
        print(f"{key:32s} {val:.4g}" if isinstance(val, float) else f"{key:32s} {val}")
    if args.json:
        print(json.dumps(summary))


def summarize(rows: list[dict], no_ompl: bool) -> dict:
    def ms(dim, key="ms"):
        return np.array([r[key] for r in rows if r["dim"] == dim and key in r])

    ok = [r for r in rows if r["ok"]]
    out = {
        "queries": len(rows),
        "solved_fraction": len(ok) / len(rows),
        "plan_median_ms_6d": float(np.median(ms(6))),
        "plan_p95_ms_6d": float(np.percentile(ms(6), 95)),
        "plan_median_ms_12d": float(np.median(ms(12))),
        "plan_p95_ms_12d": float(np.percentile(ms(12), 95)),
        "plan_cpu_median_ms_12d": float(np.median(ms(12, "cpu_ms"))),
        "plan_cpu_p95_ms_12d": float(np.percentile(ms(12, "cpu_ms"), 95)),
        "rrt_median_ms_12d": float(np.median(ms(12, "rrt_ms"))),
        "smooth_median_ms_12d": float(np.median(ms(12, "smooth_ms"))),
        "rrt_nodes_median_12d": float(np.median(ms(12, "rrt_nodes"))),
        "valid_fraction": sum(bool(r.get("valid")) for r in rows) / len(rows),
        "start_exact_fraction": sum(bool(r.get("start_exact")) for r in rows) / len(rows),
    }
    if not no_ompl:
        both = [r for r in ok if "ompl_length" in r]
        out.update(
            {
                "ompl_median_ms_6d": float(np.median(ms(6, "ompl_ms"))),
                "ompl_median_ms_12d": float(np.median(ms(12, "ompl_ms"))),
                "ompl_p95_ms_12d": float(np.percentile(ms(12, "ompl_ms"), 95)),
                "ompl_cpu_median_ms_12d": float(np.median(ms(12, "ompl_cpu_ms"))),
                "median_ratio_vs_ompl_12d": float(np.median(ms(12)) / np.median(ms(12, "ompl_ms"))),
                "median_ratio_vs_ompl_6d": float(np.median(ms(6)) / np.median(ms(6, "ompl_ms"))),
                "length_ratio_vs_ompl": float(
                    np.median([r["length"] / r["ompl_length"] for r in both])
                ),
                "duration_median_s_12d": float(np.median(ms(12, "duration_s"))),
                "duration_ratio_vs_ompl": float(
                    np.median([r["duration_s"] / r["ompl_duration_s"] for r in both])
                ),
                "ompl_solved_fraction": sum("ompl_length" in r for r in rows) / len(rows),
                "ompl_valid_fraction": sum(bool(r.get("ompl_valid")) for r in rows) / len(rows),
            }
        )
    return out


if __name__ == "__main__":
    main()
