"""Cloth geometry benchmark: cube-map goal pick vs embree ray casting, and geodesics.

Frames come from a deterministic generator of deformed sleeves (bent, squashed,
twisted, rippled, tilted) with the effector approaching the armhole from above and
outside and then inside the opening. Each timed step runs from the single-layer
vertex positions to the picked direction: two-layer update, colouring (precomputed
geodesic), rendering, pick. The baseline builds a trimesh + embree BVH from the same
two-layer mesh every step and casts the same 6 x res x res pixel-centre rays.

    python benchmarks/cloth_bench.py [--quick] [--json] [--frames N] [--seed S]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass

import numpy as np
import trimesh
from trimesh.ray.ray_pyembree import RayMeshIntersector

from robodress.cloth import AlignmentGoal, Garment, make_sleeve, mesh_distance, pixel_directions
from robodress.cloth.geodesic import feature_distance

TIE = 1e-5  # [m] picks whose values differ less than this are ties, not disagreements


@dataclass
class Frame:
    vertices: np.ndarray  # (n, 3) single-layer world positions
    eye: np.ndarray  # (3,)
    rotation: np.ndarray  # (3, 3) R_world_eff
    inside: bool


def _rot_to(z_axis: np.ndarray, roll: float) -> np.ndarray:
    """A rotation whose third column is z_axis, rolled about it by ``roll`` [rad]."""
    z = z_axis / np.linalg.norm(z_axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = np.cos(roll), np.sin(roll)
    return np.stack([c * x + s * y, -s * x + c * y, z], axis=1)


def deform_sleeve(garment: Garment, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """A smoothly deformed copy of a sleeve (armhole at the origin, axis -z).

    Returns the deformed vertices in the sleeve's frame and the centreline at depth
    ``s`` as a function (for placing the effector in the channel).
    """
    v = np.asarray(garment.vertices)
    s = -v[:, 2]  # depth along the sleeve [m]
    theta = np.arctan2(v[:, 1], v[:, 0])
    r = np.linalg.norm(v[:, :2], axis=1)
    length = s.max()
    bend = rng.uniform(0.0, np.radians(100.0))
    kappa = max(bend / length, 1e-6)
    phi = rng.uniform(0.0, 2.0 * np.pi)
    d_bend = np.array([np.cos(phi), np.sin(phi), 0.0])
    binormal = np.array([-np.sin(phi), np.cos(phi), 0.0])

    def centre(depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        depth = np.atleast_1d(depth)
        c = np.outer((1.0 - np.cos(kappa * depth)) / kappa, d_bend)
        c[:, 2] = -np.sin(kappa * depth) / kappa
        normal = np.outer(np.cos(kappa * depth), d_bend)
        normal[:, 2] = np.sin(kappa * depth)  # in-plane normal to the centreline
        return c, normal

    c, normal = centre(s)
    squash = 1.0 - rng.uniform(0.0, 0.45) * (
        0.5 + 0.5 * np.sin(rng.uniform(2, 9) * s + rng.uniform(0, 6))
    )
    twist = rng.uniform(-1.0, 1.0) * s / length + rng.uniform(0, np.pi)
    ripple = sum(
        rng.uniform(0.0, 0.004)
        * np.sin(k * theta + rng.uniform(0, 6))
        * np.sin(rng.uniform(4, 20) * s)
        for k in (2, 3, 5)
    )
    rr = r + ripple
    a = theta - twist
    # elliptical section: squash one axis, keep the other
    px, py = rr * np.cos(a), rr * np.sin(a) * squash
    cos_t, sin_t = np.cos(twist), np.sin(twist)
    ex, ey = px * cos_t - py * sin_t, px * sin_t + py * cos_t
    out = c + ex[:, None] * normal + ey[:, None] * binormal
    return out, {"centre": centre}


def make_frames(garment: Garment, count: int, seed: int) -> list[Frame]:
    """Deformed sleeves with the effector approaching (half) and inside (half)."""
    rng = np.random.default_rng(seed)
    frames = []
    radius = float(
        np.linalg.norm(garment.vertices[garment.features["armhole"].loop, :2], axis=1).mean()
    )
    for i in range(count):
        local, info = deform_sleeve(garment, rng)
        tilt = _rot_to(
            np.array([rng.normal(0, 0.35), rng.normal(0, 0.35), 1.0]), rng.uniform(0, 2 * np.pi)
        )
        world = local @ tilt.T + [0.4, 0.0, 0.9]
        inside = i % 2 == 1
        if inside:  # in the channel, up to 8 cm deep, off the centreline
            depth = rng.uniform(0.005, 0.08)
            c, n = info["centre"](np.array([depth]))
            ahead, _ = info["centre"](np.array([depth + 0.02]))
            eye_local = c[0] + rng.uniform(-0.4, 0.4) * radius * n[0]
            direction = ahead[0] - c[0] + rng.normal(0, 0.005, 3)
        else:  # above and outside the opening, heading for it
            eye_local = np.array(
                [rng.normal(0, 0.05), rng.normal(0, 0.05), rng.uniform(0.02, 0.25)]
            ) + [0.08 * np.cos(a := rng.uniform(0, 2 * np.pi)), 0.08 * np.sin(a), 0.0]
            direction = -eye_local + rng.normal(0, 0.02, 3)
        eye = tilt @ eye_local + [0.4, 0.0, 0.9]
        rot = _rot_to(tilt @ direction, rng.uniform(0, 2 * np.pi))
        frames.append(Frame(world, eye, rot, inside))
    return frames


def embree_pick(
    positions: np.ndarray, faces: np.ndarray, values: np.ndarray, frame: Frame, res: int
):
    """Baseline: BVH built from scratch, every pixel-centre ray cast, first hits coloured."""
    mesh = trimesh.Trimesh(positions, faces, process=False)
    caster = RayMeshIntersector(mesh)
    dirs = pixel_directions(frame.rotation, res).reshape(-1, 3)
    origins = np.broadcast_to(frame.eye, dirs.shape)
    loc, ray, tri = caster.intersects_location(origins, dirs, multiple_hits=False)
    if len(ray) == 0:
        return None
    bary = trimesh.triangles.points_to_barycentric(mesh.triangles[tri], loc)
    value = np.einsum("ij,ij->i", bary, values[faces[tri]])
    best = int(np.argmin(value))
    return int(ray[best]), float(value[best])


def time_steps(goal: AlignmentGoal, frames: list[Frame], repeats: int, res: int) -> dict:
    faces = np.asarray(goal.two_layer.faces)
    ours, ours_cpu, base, same_pixel, agree = [], [], [], 0, 0
    for frame in frames:
        for _ in range(repeats):
            c0 = time.thread_time()
            t0 = time.perf_counter()
            pick = goal.pick(frame.vertices, frame.eye, frame.rotation)
            ours.append(time.perf_counter() - t0)
            ours_cpu.append(time.thread_time() - c0)
        for _ in range(max(1, repeats // 2)):
            t0 = time.perf_counter()
            positions = goal.two_layer.update(frame.vertices)
            ref = embree_pick(positions, faces, goal.distance, frame, res)
            base.append(time.perf_counter() - t0)
        if pick is None or ref is None:
            agree += pick is None and ref is None
            same_pixel += pick is None and ref is None
            continue
        ray, value = ref
        flat = (pick.face * res + pick.pixel[1]) * res + pick.pixel[0]
        same_pixel += flat == ray
        agree += flat == ray or abs(value - pick.value) < TIE
    n = len(frames)
    return {
        "ours_ms": 1e3 * float(np.median(ours)),
        "ours_p90_ms": 1e3 * float(np.percentile(ours, 90)),
        "ours_cpu_ms": 1e3 * float(np.median(ours_cpu)),
        "embree_ms": 1e3 * float(np.median(base)),
        "agreement": agree / n,
        "same_pixel": same_pixel / n,
        "triangles": len(faces),
    }


def geodesic_figures(repeats: int) -> dict:
    """Precompute time on ~6000-vertex two-layer meshes; error on a tube vs exact."""
    out: dict[str, float] = {}
    for label, n_vertices in (("6k", 3000), ("12k", 6000)):
        g = make_sleeve(n_vertices=n_vertices)
        goal_two_layer = AlignmentGoal(g, "armhole_target").two_layer
        ts = []
        for _ in range(repeats):
            goal_two_layer.cache.clear()
            t0 = time.perf_counter()
            feature_distance(g, goal_two_layer, "armhole_target", "inner")
            ts.append(time.perf_counter() - t0)
        out[f"geodesic_ms_{label}"] = 1e3 * float(np.median(ts))
        out[f"geodesic_vertices_{label}"] = len(goal_two_layer.source)
    g = make_sleeve(n_vertices=3000)
    v = np.asarray(g.vertices)
    radius = 0.06
    errors: dict[str, list[float]] = {m: [] for m in ("fmm", "heat", "dijkstra", "bfs")}
    for src in np.linspace(0, len(v) - 1, 5).astype(int):
        theta = np.arctan2(v[:, 1], v[:, 0]) - np.arctan2(v[src, 1], v[src, 0])
        theta = np.abs((theta + np.pi) % (2 * np.pi) - np.pi)
        exact = np.hypot(radius * theta, v[:, 2] - v[src, 2])
        off_axis = (exact > 0.05) & (theta > 0.3)
        for method in errors:
            d = mesh_distance(v, g.faces, [src], method)
            errors[method].append(
                float(np.mean(np.abs(d[off_axis] - exact[off_axis]) / exact[off_axis]))
            )
    for method, e in errors.items():
        out[f"geodesic_rel_error_{method}"] = float(np.mean(e))
    out["geodesic_rel_error"] = out["geodesic_rel_error_fmm"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats (< 60 s)")
    parser.add_argument("--json", action="store_true", help="one JSON object as the last line")
    parser.add_argument("--frames", type=int, default=None, help="frames per mesh (>= 200)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--res", type=int, default=32)
    args = parser.parse_args()
    n_frames = args.frames or (200 if args.quick else 400)
    repeats = 2 if args.quick else 5
    t_start = time.perf_counter()
    result: dict[str, float | int] = {"frames": n_frames, "res": args.res}
    for label, n_vertices in (("2k", 500), ("6k", 1500)):
        g = make_sleeve(n_vertices=n_vertices)
        goal = AlignmentGoal(g, "armhole_target", res=args.res)
        frames = make_frames(g, n_frames, args.seed)
        goal.pick(frames[0].vertices, frames[0].eye, frames[0].rotation)  # warm up
        r = time_steps(goal, frames, repeats, args.res)
        result[f"cubemap_median_ms_{label}"] = r["ours_ms"]
        result[f"cubemap_p90_ms_{label}"] = r["ours_p90_ms"]
        result[f"cubemap_cpu_median_ms_{label}"] = r["ours_cpu_ms"]
        result[f"embree_median_ms_{label}"] = r["embree_ms"]
        result[f"speedup_vs_embree_{label}"] = r["embree_ms"] / r["ours_ms"]
        result[f"pick_agreement_{label}"] = r["agreement"]
        result[f"pick_same_pixel_{label}"] = r["same_pixel"]
        result[f"triangles_{label}"] = r["triangles"]
        print(
            f"{label}: {r['triangles']} two-layer triangles, {n_frames} frames: step median "
            f"{r['ours_ms']:.3f} ms (p90 {r['ours_p90_ms']:.3f}, CPU {r['ours_cpu_ms']:.3f}), "
            f"embree {r['embree_ms']:.3f} ms "
            f"(x{r['embree_ms'] / r['ours_ms']:.1f}); same pick {100 * r['agreement']:.1f} % "
            f"(same pixel {100 * r['same_pixel']:.1f} %)"
        )
    result["pick_agreement"] = min(result["pick_agreement_2k"], result["pick_agreement_6k"])
    geo = geodesic_figures(3 if args.quick else 10)
    result.update(geo)
    print(
        f"geodesic precompute: {geo['geodesic_ms_6k']:.1f} ms at {geo['geodesic_vertices_6k']} "
        f"two-layer vertices, {geo['geodesic_ms_12k']:.1f} ms at {geo['geodesic_vertices_12k']}"
    )
    print(
        "geodesic mean relative error, off-axis point sources on a tube: "
        + ", ".join(
            f"{m} {100 * geo[f'geodesic_rel_error_{m}']:.2f} %"
            for m in ("fmm", "heat", "dijkstra", "bfs")
        )
    )
    result["wall_s"] = time.perf_counter() - t_start
    print(f"total {result['wall_s']:.1f} s")
    if args.json:
        print(json.dumps(result))


if __name__ == "__main__":
    sys.exit(main())
