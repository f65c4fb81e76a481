"""Check saved end states' verdicts with a second instrument: the solid-angle linking number.

`robodress.cloth.limb_link` counts signed crossings of the limb's axis through a fan
spanning the opening's loop. This script measures the same linking number another way,
from Gauss's formula as a solid angle: a point moving along the axis (run on 2 m past
the hand tip and the shoulder, as the success test does) sees the loop under a solid
angle Omega; the linking number is the total continuous change of Omega over 4 pi. It
shares no code with the success test (Van Oosterom and Strackee's triangle formula on a
fan from the loop's centroid, densely sampled along the axis).

Usage:
    python benchmarks/verify_topology.py DIR [DIR ...] [--json]

Each DIR is a `dressing_eval.py --save-states` folder (one sub-folder per trial with
`final.npz` and `summary.json`). Prints, per trial, the verdict's `linked` and the
solid-angle linking number, and the count of disagreements (0 expected).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

EXTENSION = 2.0  # [m] the axis runs on this far past both ends, as in the success test
STEP = 0.002  # [m] spacing of the sample points along the axis


def solid_angle(loop: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Signed solid angle of a closed polygon seen from each point [sr], shape (p,).

    Fan of triangles (c, l_i, l_i+1) from the loop's centroid; each triangle's solid angle
    by Van Oosterom and Strackee (1983): tan(Omega/2) = a.(b x c) / (abc + (a.b)c + ...).
    """
    c = loop.mean(axis=0)
    nxt = np.roll(loop, -1, axis=0)
    total = np.zeros(len(points))
    for a0, b0 in zip(loop, nxt):
        a, b, cc = a0 - points, b0 - points, c - points
        la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, cc))
        num = np.einsum("ij,ij->i", cc, np.cross(a, b))
        den = (
            la * lb * lc
            + np.einsum("ij,ij->i", a, b) * lc
            + np.einsum("ij,ij->i", a, cc) * lb
            + np.einsum("ij,ij->i", b, cc) * la
        )
        total += 2.0 * np.arctan2(num, den)
    return total


def axis_samples(limb: np.ndarray) -> np.ndarray:
    """Points every STEP along hand tip - ... - shoulder, run on EXTENSION past both ends."""
    tip_dir = limb[0] - limb[1]
    end_dir = limb[-1] - limb[-2]
    line = np.vstack(
        [
            limb[0] + EXTENSION * tip_dir / np.linalg.norm(tip_dir),
            limb,
            limb[-1] + EXTENSION * end_dir / np.linalg.norm(end_dir),
        ]
    )
    out = []
    for p, q in zip(line[:-1], line[1:]):
        n = max(int(np.ceil(np.linalg.norm(q - p) / STEP)), 1)
        out.append(p + np.linspace(0.0, 1.0, n, endpoint=False)[:, None] * (q - p))
    out.append(line[-1:])
    return np.vstack(out)


def linking_number(loop: np.ndarray, limb: np.ndarray) -> float:
    """Continuous change of the loop's solid angle along the limb's axis, over 4 pi."""
    omega = solid_angle(loop, axis_samples(limb))
    steps = np.diff(omega)
    steps = (steps + 2 * np.pi) % (4 * np.pi) - 2 * np.pi  # the 4 pi jumps at the surface
    return float(steps.sum() / (4 * np.pi))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+", type=Path)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rows = []
    for d in args.dirs:
        for trial in sorted(p.parent for p in d.glob("*/final.npz")):
            z = np.load(trial / "final.npz")
            summary = json.loads((trial / "summary.json").read_text())
            loop = z["cloth_vertices"][z[f"loop_{summary['feature']}"]]
            lk = linking_number(loop, z["limb"])
            rows.append(
                {
                    "trial": str(trial),
                    "linked": bool(summary["linked"]),
                    "success": bool(summary["success"]),
                    "solid_angle_linking": round(lk, 3),
                    "agrees": (abs(round(lk)) == 1) == bool(summary["linked"]),
                }
            )
    for r in rows:
        flag = "" if r["agrees"] else "   <- DISAGREES"
        print(f"{r['trial']}: linked {r['linked']}, solid-angle linking "
              f"{r['solid_angle_linking']:+.3f}{flag}")  # fmt: skip
    result = {
        "trials": len(rows),
        "disagreements": sum(not r["agrees"] for r in rows),
        "linked": sum(r["linked"] for r in rows),
        "max_fraction_off_integer": max(
            (abs(r["solid_angle_linking"] - round(r["solid_angle_linking"])) for r in rows),
            default=0.0,
        ),
    }
    print(json.dumps(result) if args.json else result)
    return 0 if result["disagreements"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
