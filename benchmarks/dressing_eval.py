"""Dressing evaluation: N randomised trials of a task in the MuJoCo twin.

Each trial varies the garment's initial pose (the holding clamp moved up to 2 cm,
the held rim tilted up to 10 degrees), the cloth's friction and stiffness (+-20 %)
and its resolution (about 500 or about 1000 vertices), seeded per trial. Prints a
table of outcomes and, with --json, one JSON object as the last line.

    python benchmarks/dressing_eval.py --task sleeve --trials 20 --seed 0 --json

With ``--save-states DIR`` each trial writes ``DIR/<task>-seed<N>/``: ``ticks.jsonl``
(the run-folder format), ``summary.json`` (the trial's metrics, its variation and
``feature``, the opening its success test uses) and ``final.npz`` (the end state: see
:mod:`robodress.control.end_state`).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def _trial(args: tuple) -> dict:
    """One trial: (task, seed, cloth source[, markers[, save-states folder]]) -> its metrics."""
    import logging
    from dataclasses import asdict

    import numpy as np

    from robodress.control import runfolder
    from robodress.control.session import TrialVariation, pose_vector, run_trial
    from robodress.control.tasks import load_task, resolve_task_path, with_markers
    from robodress.model import MujocoKinematics, load_rig

    logging.disable(logging.WARNING)
    task_name, seed, cloth_source = args[:3]
    markers = args[3] if len(args) > 3 else None
    save_root = args[4] if len(args) > 4 else None
    path = resolve_task_path(task_name)
    task = with_markers(load_task(path), markers)
    if cloth_source != task.cloth_source:
        task = task.model_copy(update={"cloth_source": cloth_source})
    rig = load_rig(task.rig)
    kin = MujocoKinematics(rig)
    rng = np.random.default_rng(1000 + seed)
    q0 = pose_vector(rig, rig.home, task.poses[task.start_pose])
    holder = task.grips[0].effector if task.grips else "l_clamp"
    variation = TrialVariation.sample(rng, rig, kin, q0, holder)
    run_dir = Path(save_root) / f"{task.name}-seed{seed}" if save_root else None
    if run_dir is not None:
        run_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    metrics, _ = run_trial(
        task,
        path,
        variation,
        seed=seed,
        rig=rig,
        run_dir=run_dir,
        state_path=run_dir / "final.npz" if run_dir else None,
    )
    out = metrics.to_json()
    actions = out.pop("actions")
    out.update(seed=seed, n_vertices=variation.n_vertices, trial_wall=time.perf_counter() - t0)
    if run_dir is not None:
        summary = {
            "task": task.name,
            "task_file": str(path),
            "feature": task.success.feature,
            **out,
            "variation": asdict(variation),
            "actions": actions,
            "files": {"ticks": "ticks.jsonl", "final": "final.npz"},
        }
        runfolder.write_summary(run_dir, summary)
    return out


def main(argv: list[str] | None = None) -> int:
    from robodress.control.hil.shadow import SHADOW_TOLERANCE

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="sleeve")
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0, help="first seed; trials use seed..seed+N-1")
    parser.add_argument("--cloth-source", choices=["sim", "camera"], default="sim")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--quick", action="store_true", help="3 trials")
    parser.add_argument(
        "--markers",
        choices=["task", "on", "off"],
        default="task",
        help="with --cloth-source camera: garment dots as the task says, or forced",
    )
    parser.add_argument("--json", action="store_true")
    parser.add_argument(
        "--save-states",
        metavar="DIR",
        help="write each trial's ticks.jsonl, summary.json and final.npz to DIR/<task>-seed<N>/",
    )
    args = parser.parse_args(argv)
    trials = 3 if args.quick else args.trials
    markers = {"task": None, "on": True, "off": False}[args.markers]
    save = str(Path(args.save_states).resolve()) if args.save_states else None
    jobs = [(args.task, args.seed + k, args.cloth_source, markers, save) for k in range(trials)]
    t0 = time.perf_counter()
    results = []
    with ProcessPoolExecutor(max_workers=min(args.workers, trials)) as pool:
        for r in pool.map(_trial, jobs):
            results.append(r)
            verdict = "ok " if r["success"] else f"{r['failure']} ({r['reason']})"
            print(
                f"seed {r['seed']:3d}  {r['n_vertices']:5d} v  {verdict:<40} whole-arm "
                f"{r['whole_arm_ratio']:.2f}  upper {r['upper_arm_ratio']:.2f}  "
                f"speed violations {r['safety_violations']}  {r['trial_wall']:.0f} s",
                flush=True,
            )
    success = [r["success"] for r in results]
    failures = Counter(r["failure"] for r in results if not r["success"])
    summary = {
        "task": args.task,
        "cloth_source": args.cloth_source,
        "trials": trials,
        "first_seed": args.seed,
        "success_rate": sum(success) / trials,
        "median_whole_arm_ratio": statistics.median(r["whole_arm_ratio"] for r in results),
        "median_upper_arm_ratio": statistics.median(r["upper_arm_ratio"] for r in results),
        "safety_violations": sum(r["safety_violations"] for r in results),
        "max_speed_ratio": max(r["max_speed_ratio"] for r in results),
        "max_accel_ratio": max(r["max_accel_ratio"] for r in results),
        "give_ways": sum(r["give_ways"] for r in results),
        "pierced_trials": sum(r["pierced"] for r in results),
        # Robot-robot and robot-body clearance of the commanded poses (< 0: overlap).
        "min_command_clearance_mm": 1e3 * min(r["min_command_clearance_m"] for r in results),
        "command_overlap_trials": sum(
            r["min_command_clearance_m"] < -SHADOW_TOLERANCE for r in results
        ),
        "failures": dict(failures),
        "median_peak_contact_force_n": statistics.median(
            r["peak_contact_force_n"] for r in results
        ),
        "median_peak_stretch_ratio": statistics.median(r["peak_stretch_ratio"] for r in results),
        "median_trial_wall_s": statistics.median(r["trial_wall"] for r in results),
        "wall_seconds": time.perf_counter() - t0,
    }
    print(
        f"\n{args.task}: {sum(success)}/{trials} dressed ({summary['success_rate']:.0%}), "
        f"median whole-arm ratio {summary['median_whole_arm_ratio']:.2f}, "
        f"safety violations {summary['safety_violations']}, failures {dict(failures) or 'none'}"
        f"\nmax commanded acceleration {summary['max_accel_ratio']:.3f} of the limit, "
        f"{summary['give_ways']} give-ways"
        f"\nmin commanded clearance {summary['min_command_clearance_mm']:.2f} mm "
        f"({summary['command_overlap_trials']} trials overlap more than "
        f"{SHADOW_TOLERANCE * 1e3:g} mm)"
    )
    if args.json:
        print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
