"""Cloth-mesh estimation from the twin's noisy depth camera, and dressing on the estimate.

Runs ``sleeve`` trials in the twin with ``cloth_source: camera`` (alignment sees only
the estimate of the OAK-like noisy depth camera) and, at every camera frame, compares
the estimated mesh with the flex's ground truth at the frame's time: the mean error on
the vertices the camera sees (by a noiseless render of the same frame, not by the
estimator's confidence), over all vertices, and its 90th percentile, and how far the
seen vertices are from the true surface (the rest of their error is their slide along
it, which depth does not show); and the time from
the raw frame to the mesh (point cloud, segmentation, registration), and with a task's
physics prior (``camera: {prior_vertices: N}``) its time per frame too (its steps since
the last frame and its correction). ``--markers on|off`` forces the garment's dots on or
off (default: as the task says). Then the success rates of ``dressing_eval``-style
trials with the camera and with ground truth.

    python benchmarks/estimation_bench.py --json            # full (about 45 min)
    python benchmarks/estimation_bench.py --quick --json    # approach + align, one trial
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor

os.environ.setdefault("MUJOCO_GL", "egl")

VISIBLE_TOL = 0.01  # [m] a vertex is seen when its depth matches the noiseless render
SURFACE_SAMPLES = 4  # barycentric grid steps per triangle edge for the off-surface distance


def _surface_points(vertices, faces, k: int = SURFACE_SAMPLES):  # noqa: ANN001, ANN202
    """Points on a triangle mesh: a barycentric grid of ``k`` steps per edge on each face."""
    import numpy as np

    tri = vertices[faces]
    grid = [(a, b, k - a - b) for a in range(k + 1) for b in range(k + 1 - a)]
    return np.concatenate([(a * tri[:, 0] + b * tri[:, 1] + c * tri[:, 2]) / k for a, b, c in grid])


def _error_trial(args: tuple[str, int, bool, bool | None]) -> dict:
    """One camera trial; per-frame errors against the ground truth."""
    import logging

    import numpy as np
    from scipy.spatial import cKDTree

    from robodress.control.session import TrialVariation, pose_vector, run_trial
    from robodress.control.tasks import load_task, resolve_task_path, with_markers
    from robodress.model import MujocoKinematics, load_rig
    from robodress.perception.visibility import visible_vertices

    logging.disable(logging.WARNING)
    task_name, seed, quick, markers = args
    path = resolve_task_path(task_name)
    task = with_markers(load_task(path), markers).model_copy(update={"cloth_source": "camera"})
    if quick:  # approach and align only: the part that uses the estimate
        task = task.model_copy(update={"actions": task.actions[:2]})
    rig = load_rig(task.rig)
    variation = TrialVariation()
    if seed:
        q0 = pose_vector(rig, rig.home, task.poses[task.start_pose])
        rng = np.random.default_rng(1000 + seed)
        variation = TrialVariation.sample(rng, rig, MujocoKinematics(rig), q0, "l_clamp")
    frames: list[dict] = []
    clean_cams: dict = {}

    def on_frame(frame, estimate, backend) -> None:
        if not estimate.ok:
            frames.append({"ok": False})
            return
        observed = backend.cloth_observation()
        truth = observed.vertices
        if "cam" not in clean_cams:
            clean_cams["cam"] = backend.depth_camera(mode="cpu")
        clean = clean_cams["cam"].read()
        seen = visible_vertices(truth, frame.K, frame.T_world_camera, clean.depth_m(), VISIBLE_TOL)
        err = np.linalg.norm(estimate.vertices - truth, axis=1)
        # how far the seen vertices are from the true surface (the rest of ``err`` is
        # their slide along it, which depth does not show)
        off, _ = cKDTree(_surface_points(truth, observed.faces)).query(estimate.vertices[seen])
        frames.append(
            {
                "ok": True,
                "err_all": float(err.mean()),
                "err_seen": float(err[seen].mean()) if seen.any() else None,
                "off_surface_seen": float(off.mean()) if seen.any() else None,
                "p90": float(np.percentile(err, 90)),
                "n_seen": int(seen.sum()),
                "ms": estimate.timings["total"],
                "prior_ms": estimate.timings.get("prior", 0.0),
                "markers_ms": estimate.timings.get("markers", 0.0),
                "points": estimate.n_points,
                "stamp": float(frame.stamp),
            }
        )

    metrics, log = run_trial(task, path, variation, seed=seed, rig=rig, on_frame=on_frame)
    # Which action each frame fell in: the first tick at or after the frame's time.
    ticks = [r for r in log.records if "action" in r]
    stamps = np.array([r["t"] for r in ticks])
    for f in frames:
        if f["ok"] and len(stamps):
            i = min(int(np.searchsorted(stamps, f["stamp"])), len(ticks) - 1)
            f["action"] = ticks[i]["action"]
    return {
        "seed": seed,
        "n_vertices": variation.n_vertices or task.garment.n_vertices,
        "success": metrics.success,
        "failure": metrics.failure,
        "frames": frames,
    }


def _errors_by_action(frames: list[dict]) -> dict[str, dict]:
    """Mean errors [cm] per action label (in the order the actions first appear)."""
    groups: dict[str, list[dict]] = {}
    for f in frames:
        groups.setdefault(f.get("action", "?"), []).append(f)
    out = {}
    for label, group in groups.items():
        seen = [f["err_seen"] for f in group if f["err_seen"] is not None]
        out[label] = {
            "frames": len(group),
            "seen_cm": 100 * statistics.fmean(seen) if seen else None,
            "all_cm": 100 * statistics.fmean(f["err_all"] for f in group),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="sleeve")
    parser.add_argument("--error-trials", type=int, default=4, help="camera runs for the errors")
    parser.add_argument(
        "--trials", type=int, default=20, help="trials per success rate (0: errors only)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--quick", action="store_true", help="one approach+align run, no rates")
    parser.add_argument(
        "--markers",
        choices=["task", "on", "off"],
        default="task",
        help="dots on the garment seen in the colour image: as the task says, or forced",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    n_err = 1 if args.quick else args.error_trials
    markers = {"task": None, "on": True, "off": False}[args.markers]
    jobs = [(args.task, args.seed + k, args.quick, markers) for k in range(n_err)]
    with ProcessPoolExecutor(max_workers=min(args.workers, n_err)) as pool:
        runs = list(pool.map(_error_trial, jobs))
    frames = [f for r in runs for f in r["frames"] if f["ok"]]
    rejected = sum(not f["ok"] for r in runs for f in r["frames"])
    if not frames:
        print("no accepted frames", file=sys.stderr)
        return 1
    seen = [f["err_seen"] for f in frames if f["err_seen"] is not None]
    summary: dict = {
        "task": args.task,
        "markers": args.markers,
        "error_trials": n_err,
        "frames": len(frames),
        "rejected_frames": rejected,
        "mean_err_observed_cm": 100 * statistics.fmean(seen),
        "mean_err_all_cm": 100 * statistics.fmean(f["err_all"] for f in frames),
        "mean_off_surface_seen_cm": 100
        * statistics.fmean(f["off_surface_seen"] for f in frames if f["err_seen"] is not None),
        "p90_err_all_cm": 100 * statistics.median(f["p90"] for f in frames),
        "frame_ms_median": statistics.median(f["ms"] for f in frames),
        "frame_ms_p95": sorted(f["ms"] for f in frames)[int(0.95 * (len(frames) - 1))],
        "prior_ms_median": statistics.median(f["prior_ms"] for f in frames),
        "frame_with_prior_ms_median": statistics.median(f["ms"] + f["prior_ms"] for f in frames),
        "markers_ms_median": statistics.median(f["markers_ms"] for f in frames),
        "median_cloth_points": statistics.median(f["points"] for f in frames),
    }
    for r in runs:
        ok = [f for f in r["frames"] if f["ok"]]
        print(
            f"seed {r['seed']:3d}  {r['n_vertices']:5d} v  {len(ok):4d} frames  "
            f"seen {100 * statistics.fmean(f['err_seen'] for f in ok if f['err_seen']):.2f} cm  "
            f"all {100 * statistics.fmean(f['err_all'] for f in ok):.2f} cm  "
            f"{'dressed' if r['success'] else r['failure']}",
            flush=True,
        )
    by_action = _errors_by_action(frames)
    summary["by_action"] = by_action
    print("\nper action (all runs):  frames  seen [cm]  all [cm]")
    for label, row in by_action.items():
        seen = "-" if row["seen_cm"] is None else f"{row['seen_cm']:.2f}"
        print(f"  {label:<22} {row['frames']:6d}  {seen:>8}  {row['all_cm']:8.2f}")
    if not args.quick and args.trials > 0:
        sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
        from dressing_eval import _trial  # noqa: PLC0415

        for source in ("camera", "sim"):
            jobs = [(args.task, args.seed + k, source, markers) for k in range(args.trials)]
            with ProcessPoolExecutor(max_workers=min(args.workers, args.trials)) as pool:
                results = list(pool.map(_trial, jobs))
            rate = sum(r["success"] for r in results) / args.trials
            key = "success_rate_camera" if source == "camera" else "success_rate_truth"
            summary[key] = rate
            fails = [f"{r['seed']}:{r['failure']}" for r in results if not r["success"]]
            print(f"{source}: {rate:.0%} dressed; failures {fails or 'none'}", flush=True)
        summary["camera_to_truth_ratio"] = (
            summary["success_rate_camera"] / summary["success_rate_truth"]
            if summary["success_rate_truth"]
            else None
        )
    summary["wall_seconds"] = time.perf_counter() - t0
    print(
        f"\nseen vertices {summary['mean_off_surface_seen_cm']:.2f} cm off the true surface "
        "on average (the rest of their error is their slide along it)"
    )
    print(
        f"estimate error: seen {summary['mean_err_observed_cm']:.2f} cm, all "
        f"{summary['mean_err_all_cm']:.2f} cm (p90 {summary['p90_err_all_cm']:.2f} cm) over "
        f"{len(frames)} frames; {summary['frame_ms_median']:.1f} ms per frame (median)"
    )
    if summary["prior_ms_median"] > 0:
        print(
            f"physics prior: {summary['prior_ms_median']:.1f} ms per frame (median), "
            f"{summary['frame_with_prior_ms_median']:.1f} ms with the fit"
        )
    if args.json:
        print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
