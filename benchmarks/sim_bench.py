"""Twin speed: HAL overhead per tick and real-time factor with the arm in the sleeve.

    python benchmarks/sim_bench.py [--quick] [--json]

``hal_overhead_ratio``: median over ticks (sim-time mode) of (tick wall - wall of that
tick's mj_step calls) / (wall of those mj_step calls); a tick = state read + command
write + cloth observation + two-layer mesh update + its mj_steps (no rendering).
Baseline: the mj_step calls of the same ticks. ``rtf_500`` / ``rtf_1000``: simulated
seconds per wall second over the ticks of the scripted run in which the cloth touches
the arm (the ``sleeve`` scene, the right arm raised, brought above-outside the opening,
into it and 30 cm down the sleeve, then the clamp drags the armhole 15 cm up the arm
toward the shoulder), at about 500 and 1000 garment vertices; ``*_whole_run``
counts every tick. Baseline physics in the same run: MuJoCo's default pyramidal friction
cones instead of the twin's elliptic ones (``rtf_500_pyramidal``). The last stdout line
is JSON.
"""

from __future__ import annotations

import argparse
import json
import time

import mujoco
import numpy as np
from scipy.optimize import least_squares

from robodress.cloth.two_layer import TwoLayerMesh
from robodress.hal.sim import SceneParams, SimBackend, build_scene
from robodress.model import MujocoKinematics

RIGHT = np.arange(7, 13)  # r_shoulder_pitch ... r_wrist_roll
LEFT = np.arange(0, 6)  # l_shoulder_pitch ... l_wrist_roll
SHOULDER = np.array([0.0, -0.18, 1.25])  # the right shoulder joint [m]
#: Right arm raised forward and out, clear of the sleeve, before the approach [rad].
RAISED = np.array([1.4, 0.6, -1.2, 0.6, 1.0, -1.3])


def opening_frame(scene, data) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre, outward normal and sleeve axis of the settled armhole."""
    v = scene.vertices(data)
    rim = v[scene.garment.feature("armhole").loop]
    c = rim.mean(axis=0)
    n = np.linalg.svd(rim - c)[2][2]
    deeper = v[scene.garment.feature("armhole_target").loop].mean(axis=0)
    if n @ (deeper - c) > 0:
        n = -n
    axis = v[scene.garment.feature("cuff").loop].mean(axis=0) - c
    return c, n, axis / np.linalg.norm(axis)


def ik_path(
    scene,
    points: np.ndarray,
    dirs: np.ndarray | None,
    q0: np.ndarray,
    site: str = "r_hand_tip",
    joints: np.ndarray = RIGHT,
) -> list[np.ndarray]:
    """Arm poses putting ``site`` on each point (and its tip axis along each direction)."""
    kin = MujocoKinematics(scene.rig)
    lo, hi = scene.rig.q_min[joints], scene.rig.q_max[joints]
    q, out = q0.copy(), []
    for k, p in enumerate(points):
        d = None if dirs is None else dirs[k]
        base = q.copy()

        def res(x, p=p, d=d, base=base):
            qq = base.copy()
            qq[joints] = x
            f = kin.site_pose(qq, site)
            # the small pull toward the last pose keeps the path continuous (wrist roll)
            terms = [(f.p_world - p) * 10.0, 0.06 * (x - base[joints])]
            if d is not None:
                terms.append(0.15 * (-f.R_world_site[:, 2] - d))
            return np.concatenate(terms)

        q = base.copy()
        q[joints] = least_squares(res, np.clip(base[joints], lo, hi), bounds=(lo, hi)).x
        out.append(q)
    return out


def scripted_targets(scene, data, seg_s: float, dt: float) -> list[np.ndarray]:
    """Joint targets tick by tick: raise the arm, come above-outside the opening, enter it,
    go down the sleeve, then drag the armhole up the arm (Cartesian lines, IK per tick,
    computed before timing)."""
    c, n, axis = opening_frame(scene, data)
    steps = max(2, int(round(seg_s / dt)))
    q = scene.q_start.copy()
    raised = q.copy()
    raised[RIGHT] = RAISED
    targets = [q + (raised - q) * k / steps for k in range(1, steps + 1)]
    above = c + 0.2 * n
    path = [np.linspace(above, c, steps), np.linspace(c, c + 0.3 * axis, 2 * steps)]
    # the hand turns gradually from the opening's normal to the sleeve's axis
    turn = np.linspace(0.0, 1.0, 3 * steps)[:, None]
    dirs = -n * (1 - turn) + axis * turn
    dirs = [dirs[:steps], dirs[steps:]]
    approach = ik_path(scene, path[0][:1], dirs[0][:1], raised)[0]
    targets += [raised + (approach - raised) * k / steps for k in range(1, steps + 1)]
    targets += ik_path(scene, np.concatenate(path), np.concatenate(dirs), approach)
    # drag: the clamp pulls the armhole 15 cm up the arm toward the right shoulder
    q = targets[-1]
    clamp = MujocoKinematics(scene.rig).site_pose(q, "l_clamp").p_world
    to_shoulder = SHOULDER - c
    goal = clamp + 0.15 * to_shoulder / np.linalg.norm(to_shoulder)
    line = np.linspace(clamp, goal, 3 * steps)
    targets += ik_path(scene, line, None, q, site="l_clamp", joints=LEFT)
    targets += [targets[-1]] * int(0.5 / dt)
    return targets


def run(n_vertices: int, seg_s: float, pyramidal: bool = False) -> dict[str, float]:
    scene = build_scene(SceneParams(scene="sleeve", n_vertices=n_vertices))
    if pyramidal:  # the baseline physics choice: MuJoCo's default friction cones
        scene.model.opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    layers = TwoLayerMesh.from_garment(scene.garment)
    ticks, steps, contacts = [], [], []
    targets = scripted_targets(scene, scene.make_data(), seg_s, scene.rig.control_dt)
    with SimBackend(scene) as robot:
        t_wall0 = time.perf_counter()
        sim0 = robot.read_state().stamp
        for q in targets:
            t0 = time.perf_counter()
            robot.read_state()
            robot.send_positions(q)
            obs = robot.cloth_observation()
            layers.update(obs.vertices)
            robot.wait_for_tick()
            ticks.append(time.perf_counter() - t0)
            steps.append(robot.step_wall)
            d = robot.data
            contacts.append(int(np.count_nonzero(d.contact.flex[: d.ncon] == scene.flex_id)))
        wall = time.perf_counter() - t_wall0
        sim = robot.read_state().stamp - sim0
        tip = robot.data.site("r_hand_tip").xpos.copy()
    ticks, steps, contacts = np.array(ticks), np.array(steps), np.array(contacts)
    touching = contacts > 0
    dt = scene.rig.control_dt
    verts = scene.vertices(robot.data)
    arm = verts[scene.garment.feature("armhole").loop].mean(axis=0)
    return {
        "n_vertices": scene.garment.n_vertices,
        "rtf_contact": float(touching.sum() * dt / ticks[touching].sum()),
        "rtf_run": sim / wall,
        "overhead": float(np.median((ticks - steps) / steps)),
        "sim_s": sim,
        "wall_s": wall,
        "contact_s": float(touching.sum() * dt),
        "median_contacts": float(np.median(contacts[touching])),
        "max_contacts": float(contacts.max()),
        "tip_below_armhole_m": float(arm[2] - tip[2]),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short motion (< 60 s in all)")
    ap.add_argument("--json", action="store_true", help="print only the JSON line")
    args = ap.parse_args()
    seg = 0.8 if args.quick else 2.0
    r500 = run(500, seg)
    r1000 = run(1000, seg)
    r500p = run(500, seg, pyramidal=True)
    out = {
        "hal_overhead_ratio": r500["overhead"],
        "rtf_500": r500["rtf_contact"],
        "rtf_1000": r1000["rtf_contact"],
        "rtf_500_whole_run": r500["rtf_run"],
        "rtf_1000_whole_run": r1000["rtf_run"],
        "hal_overhead_ratio_1000": r1000["overhead"],
        "rtf_500_pyramidal": r500p["rtf_contact"],
        "elliptic_over_pyramidal_500": r500["rtf_contact"] / r500p["rtf_contact"],
        "n_vertices_500": r500["n_vertices"],
        "n_vertices_1000": r1000["n_vertices"],
        "cloth_contacts_median_500": r500["median_contacts"],
        "cloth_contacts_median_1000": r1000["median_contacts"],
        "contact_s_500": r500["contact_s"],
        "tip_below_armhole_500_m": r500["tip_below_armhole_m"],
        "quick": args.quick,
    }
    if not args.json:
        for name, r in (("~500", r500), ("~1000", r1000), ("~500 pyramidal", r500p)):
            print(
                f"{name} vertices ({r['n_vertices']}): rtf in cloth contact "
                f"{r['rtf_contact']:.3f} ({r['contact_s']:.1f} s, median "
                f"{r['median_contacts']:.0f} cloth contacts), whole run {r['rtf_run']:.3f}, "
                f"hal overhead {r['overhead']:.4f}"
            )
    print(json.dumps(out))


if __name__ == "__main__":
    main()
