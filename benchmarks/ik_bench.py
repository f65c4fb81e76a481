"""Benchmark of the collision-free IK against CasADi + ipopt and mink on the same targets.

Tick problems (an alignment step): the right arm's 6 joints active, the left arm
held, effector position + orientation term + speed window + every sphere pair
involving the right arm. Targets are the FK of random collision-free poses q_true
inside the speed window of a random collision-free q_n (so each is reachable this
tick). On even targets q_ref = q_true and d = the hand axis at q_true (the optimum
is q_true, inside the window); on odd targets q_ref lies 0.5-1 rad outside the
window, so the speed bound is active at the optimum.

Keyframe problems: far targets from random collision-free poses, no speed window.

Baselines, in the same run on the same targets:
- ipopt: CasADi nlpsol on the very same NLP (IKProblem.nlp()), warm-started at
  q_n, default tolerances; timed on the tick problems.
- mink: differential IK on the same MJCF (FrameTask position + AxisAlignTask,
  VelocityLimit, ConfigurationLimit, CollisionAvoidanceLimit on the sphere geoms,
  left arm frozen, daqp), stepped until within 0.1 mm; timed with all its steps, on
  the targets where the speed bound is not active (its velocity limit applies per
  step, not relative to q_n).

Times are wall-clock per call (the whole ``IKSolver.solve``: validation, packing,
SQP, MuJoCo re-check) with the garbage collector paused; CPU time per call is
reported too, since on a shared 2-core machine the wall-clock tail also holds
scheduler preemptions (about 4 ms each).

Usage: python benchmarks/ik_bench.py [--quick] [--json] [--n N] [--seed S]
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import time

import casadi as ca
import numpy as np

from robodress.ik import IKRequest, IKSettings, IKSolver, IKTerms
from robodress.model import MujocoKinematics, load_rig
from robodress.safety import JointLimits, command_box

ARM = np.arange(7, 13)
REACH_TOL = 1e-4


def make_tick_targets(rig, checker, kin, rng, n):  # noqa: ANN001, ANN201
    limits = JointLimits.from_rig(rig)
    out = []
    while len(out) < n:
        q_n = rig.random_configuration(rng)
        if checker.clearances(q_n, None).min() < 0.005:
            continue
        box = command_box(limits, q_n, np.zeros(rig.nq), rig.control_dt, use_acceleration=False)
        q_true = q_n.copy()
        q_true[ARM] = rng.uniform(box.lower[ARM], box.upper[ARM])
        if checker.clearances(q_true, None).min() < 0.0:
            continue
        target = kin.site_pose(q_true, "r_hand").p_world
        axis = kin.site_pose(q_true, "r_hand_tip").p_world - target
        axis /= np.linalg.norm(axis)
        active = len(out) % 2 == 1
        q_ref = q_true.copy()
        if active:
            q_ref[ARM] += rng.choice([-1.0, 1.0], 6) * rng.uniform(0.5, 1.0, 6)
        req = IKRequest(targets=target, q_n=q_n, q_ref=q_ref, box=box, direction=axis)
        out.append((req, active))
    return out


def make_keyframe_targets(rig, checker, kin, rng, n):  # noqa: ANN001, ANN201
    out = []
    while len(out) < n:
        q_n = rig.random_configuration(rng)
        q_true = q_n.copy()
        q_true[ARM] = rig.random_configuration(rng)[ARM]
        if min(checker.clearances(q, None).min() for q in (q_n, q_true)) < 0.005:
            continue
        out.append(IKRequest(targets=kin.site_pose(q_true, "r_hand").p_world, q_n=q_n))
    return out


def violation(rig, checker, q, req) -> float:  # noqa: ANN001
    """Largest breach of limits / box / speed window [rad] or sphere overlap [m] (0 if none)."""
    worst = max(0.0, float(np.max(rig.q_min - q)), float(np.max(q - rig.q_max)))
    if req.box is not None:
        worst = max(worst, float(np.max(req.box.lower - q)), float(np.max(q - req.box.upper)))
        step = np.abs(q - np.clip(req.q_n, rig.q_min, rig.q_max))
        worst = max(worst, float(np.max(step - rig.v_max * rig.control_dt)))
    return max(worst, -float(checker.clearances(q, None).min()))


def breaks_tolerance(rig, checker, q, req) -> bool:  # noqa: ANN001
    """The answer breaks a rule by more than the tolerances (1e-6 rad, 1e-4 m)."""
    lo = rig.q_min if req.box is None else np.maximum(req.box.lower, rig.q_min)
    hi = rig.q_max if req.box is None else np.minimum(req.box.upper, rig.q_max)
    if np.any(q < lo - 1e-6) or np.any(q > hi + 1e-6) or not np.isfinite(q).all():
        return True
    if req.box is not None:
        step = np.abs(q - np.clip(req.q_n, rig.q_min, rig.q_max))
        if np.any(step > rig.v_max * rig.control_dt + 1e-6):
            return True
    return bool(checker.clearances(q, None).min() < -1e-4)


def speed_bound_active(rig, q, req) -> bool:  # noqa: ANN001
    """An active joint sits on a box face that is the speed window, not a joint limit."""
    lo, hi = req.box.lower[ARM], req.box.upper[ARM]
    x = q[ARM]
    on_lo = (np.abs(x - lo) < 1e-7) & (lo > rig.q_min[ARM] + 1e-9)
    on_hi = (np.abs(x - hi) < 1e-7) & (hi < rig.q_max[ARM] - 1e-9)
    return bool((on_lo | on_hi).any())


CPU_MS: list[float] = []  # CPU time of the last timed() calls (excludes preemption)


def timed(fn, *args):  # noqa: ANN001, ANN201
    """Call ``fn`` with the garbage collector paused; returns (result, wall milliseconds)."""
    gc.disable()
    try:
        c0 = time.thread_time()
        t0 = time.perf_counter()
        out = fn(*args)
        wall = (time.perf_counter() - t0) * 1e3
        CPU_MS.append((time.thread_time() - c0) * 1e3)
        return out, wall
    finally:
        gc.enable()


def run_ours(solver, requests):  # noqa: ANN001, ANN201
    for req in requests[:5]:  # warm-up (first calls allocate)
        solver.solve(req)
    results, times = [], []
    CPU_MS.clear()
    for req in requests:
        res, ms = timed(solver.solve, req)
        results.append(res)
        times.append(ms)
    return results, np.array(times), np.array(CPU_MS)


def run_ipopt(solver, requests):  # noqa: ANN001, ANN201
    nlp = ca.nlpsol(
        "ipopt_ik", "ipopt", solver.problem.nlp(),
        {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"},
    )  # fmt: skip
    times, poses, ok, iters = [], [], [], []
    for k, req in enumerate(requests):
        args = solver.nlp_arguments(req)
        sol, ms = timed(lambda a=args: nlp(**a))
        if k >= 3:
            times.append(ms)
        q = solver.full_pose(np.array(sol["x"]).ravel(), req)
        poses.append(q)
        stats = nlp.stats()
        ok.append(stats["success"])
        iters.append(stats["iter_count"])
    return poses, np.array(times), np.array(ok), np.array(iters)


def run_mink(rig, requests, max_steps=20):  # noqa: ANN001, ANN201
    import mink

    model = rig.mj_model
    config = mink.Configuration(model)
    frame = mink.FrameTask("r_hand", "site", position_cost=1.0, orientation_cost=0.0)
    axis = mink.AxisAlignTask("r_hand", "site", axis=(0.0, 0.0, -1.0), cost=0.1)
    names = rig.joint_names
    limits = [
        mink.ConfigurationLimit(model),
        mink.VelocityLimit(model, {names[j]: rig.v_max[j] for j in range(rig.nq)}),
    ]
    body_of = rig.spheres.body_ids
    right = [
        int(g) for g, b in zip(rig.spheres.geom_ids, body_of) if model.body(b).name[:2] == "r_"
    ]
    others = [int(g) for g in rig.spheres.geom_ids if int(g) not in right]
    limits.append(mink.CollisionAvoidanceLimit(model, [(right, others), (right, right)]))
    freeze = mink.DofFreezingTask(model, [j for j in range(rig.nq) if j not in ARM])
    dt = rig.control_dt
    times, steps_used, reached = [], [], []
    gc.disable()
    for req in requests:
        t0 = time.perf_counter()
        config.update(req.q_n.copy())
        frame.set_target(mink.SE3.from_translation(np.asarray(req.targets, float).ravel()))
        axis.set_target(req.direction)
        done = False
        steps = 0
        while steps < max_steps:
            steps += 1
            v = mink.solve_ik(
                config, [frame, axis], dt, "daqp", 1e-3, limits=limits, constraints=[freeze]
            )
            config.integrate_inplace(v, dt)
            err = np.linalg.norm(config.get_transform_frame_to_world("r_hand", "site").translation()
                                 - np.asarray(req.targets).ravel())  # fmt: skip
            if err < REACH_TOL:
                done = True
                break
        times.append((time.perf_counter() - t0) * 1e3)
        steps_used.append(steps)
        reached.append(done)
    gc.enable()
    return np.array(times), np.array(steps_used), np.array(reached)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer keyframes, no JIT variant")
    ap.add_argument("--json", action="store_true", help="print one JSON object last")
    ap.add_argument("--n", type=int, default=None, help="tick targets (default 200, 600 full)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    n_tick = args.n or (200 if args.quick else 600)
    n_key = 100 if args.quick else 300
    rng = np.random.default_rng(args.seed)
    rig = load_rig()
    kin = MujocoKinematics(rig)

    tick = IKSolver(rig, ["r_hand"], ARM, IKTerms(orientation_weight=1.0))
    checker = tick.checker
    ticks = make_tick_targets(rig, checker, kin, rng, n_tick)
    reqs = [r for r, _ in ticks]
    results, t_ours, cpu_ours = run_ours(tick, reqs)
    viol = max(violation(rig, checker, r.q, q) for r, q in zip(results, reqs))
    n_bad = sum(breaks_tolerance(rig, checker, r.q, q) for r, q in zip(results, reqs))
    reached = np.array([r.reached for r in results])
    active = np.array([speed_bound_active(rig, r.q, q) for r, q in zip(results, reqs)])
    its = np.array([r.iterations for r in results])

    ip_poses, t_ipopt, ip_ok, ip_iters = run_ipopt(tick, reqs)
    ip_viol = max(violation(rig, checker, q, r) for q, r in zip(ip_poses, reqs))
    ip_res = np.array(
        [
            np.linalg.norm(kin.site_pose(q, "r_hand").p_world - r.targets)
            for q, r in zip(ip_poses, reqs)
        ]
    )
    agree = np.array([np.abs(a.q - b).max() for a, b in zip(results, ip_poses)])

    inactive = [r for r, a in zip(reqs, active) if not a]
    t_mink, mink_steps, mink_reached = run_mink(rig, inactive)
    ours_inactive = t_ours[~active]

    key_solver = IKSolver(rig, ["r_hand"], ARM)
    keys = make_keyframe_targets(rig, key_solver.checker, kin, rng, n_key)
    key_results, t_key, cpu_key = run_ours(key_solver, keys)
    key_viol = max(violation(rig, key_solver.checker, r.q, q) for r, q in zip(key_results, keys))
    n_bad += sum(
        breaks_tolerance(rig, key_solver.checker, r.q, q) for r, q in zip(key_results, keys)
    )
    key_reached = np.array([r.reached for r in key_results])

    jit = {}
    if not args.quick:
        t0 = time.perf_counter()
        tick_jit = IKSolver(
            rig, ["r_hand"], ARM, IKTerms(orientation_weight=1.0), IKSettings(jit=True)
        )
        jit["jit_build_s"] = time.perf_counter() - t0
        _, t_jit, _ = run_ours(tick_jit, reqs)
        jit["tick_jit_median_ms"] = float(np.median(t_jit))
        jit["tick_jit_p99_ms"] = float(np.percentile(t_jit, 99))

    summary = {
        "tick_targets": len(reqs),
        "tick_median_ms": float(np.median(t_ours)),
        "tick_p99_ms": float(np.percentile(t_ours, 99)),
        "tick_max_ms": float(np.max(t_ours)),
        "tick_cpu_median_ms": float(np.median(cpu_ours)),
        "tick_cpu_p99_ms": float(np.percentile(cpu_ours, 99)),
        "tick_reached": float(reached.mean()),
        "tick_iterations_median": float(np.median(its)),
        "speed_bound_active_fraction": float(active.mean()),
        "keyframe_targets": len(keys),
        "keyframe_median_ms": float(np.median(t_key)),
        "keyframe_p99_ms": float(np.percentile(t_key, 99)),
        "keyframe_cpu_median_ms": float(np.median(cpu_key)),
        "keyframe_reached": float(key_reached.mean()),
        "max_violation": float(max(viol, key_viol)),
        "answers_beyond_tolerance": int(n_bad),
        "ipopt_median_ms": float(np.median(t_ipopt)),
        "ipopt_success": float(ip_ok.mean()),
        "ipopt_iterations_median": float(np.median(ip_iters)),
        "ipopt_reached": float((ip_res <= REACH_TOL).mean()),
        "ipopt_max_violation": float(ip_viol),
        "ours_vs_ipopt_max_joint_diff_median_rad": float(np.median(agree)),
        "speedup_vs_ipopt": float(np.median(t_ipopt) / np.median(t_ours)),
        "mink_targets": len(inactive),
        "mink_median_ms": float(np.median(t_mink)),
        "mink_steps_median": float(np.median(mink_steps)),
        "mink_reached": float(mink_reached.mean()),
        "ours_median_ms_on_mink_targets": float(np.median(ours_inactive)),
        "ratio_ours_to_mink": float(np.median(ours_inactive) / np.median(t_mink)),
        **jit,
    }
    width = max(len(k) for k in summary)
    for key, value in summary.items():
        print(
            f"{key:<{width}}  {value:.4g}"
            if isinstance(value, float)
            else f"{key:<{width}}  {value}"
        )
    if args.json:
        print(json.dumps(summary))


if __name__ == "__main__":
    main()
