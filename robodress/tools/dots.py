"""``robodress dots``: where to put the coloured dots on a real garment, as a plot and a table.

A task whose camera has ``markers`` matches the dots the colour image shows to template
vertices (:mod:`robodress.perception.markers`); on a real rig the dots must be on the
garment where the layout says. This writes the layout of a task's template:

- ``dots.png``: the garment's rest shape from both sides, each dot in its colour with
  its number, in the table's coordinates, its openings (the armhole end) drawn and named;
- ``dots.csv``: per dot its number, template vertex, colour name and RGB, its rest
  position [m] in the garment's frame, and its distance from the garment's first
  feature's loop (the armhole of a sleeve) [m], which is where one measures from.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from robodress.cloth import Garment
from robodress.perception.markers import MarkerLayout

COLOUR_NAMES = ("red", "green", "blue", "yellow", "magenta", "cyan")


def layout_rows(garment: Garment, layout: MarkerLayout) -> list[dict[str, object]]:
    """One row per dot: number, vertex, colour, RGB, rest position, distance from the loop."""
    rest = garment.vertices
    loop_name = "armhole" if "armhole" in garment.features else next(iter(garment.features), None)
    loop = rest[garment.feature(loop_name).loop] if loop_name else rest[:1]
    rows = []
    for k, (v, c) in enumerate(zip(layout.vertex_ids, layout.colours, strict=True)):
        p = rest[v]
        rows.append(
            {
                "dot": k + 1,
                "vertex": int(v),
                "colour": COLOUR_NAMES[int(c)],
                "rgb": "#" + "".join(f"{int(x):02x}" for x in layout.palette[c]),
                "x_m": round(float(p[0]), 4),
                "y_m": round(float(p[1]), 4),
                "z_m": round(float(p[2]), 4),
                f"from_{loop_name or 'vertex0'}_m": round(
                    float(np.min(np.linalg.norm(loop - p, axis=1))), 4
                ),
            }
        )
    return rows


def view_axes(rest: np.ndarray) -> tuple[int, int, int]:
    """The plot's axes, as columns of the table: (along, across, depth) indices into xyz.

    "Along" is the garment frame's longest axis (z for a sleeve: 0 at the armhole, down
    to minus its length), "depth" its thinnest (the views look along it, from either
    side), so the plot reads the same numbers as ``dots.csv``.
    """
    extent = np.ptp(np.asarray(rest), axis=0)
    along = int(np.argmax(extent))
    depth = int(np.argmin(np.where(np.arange(3) == along, np.inf, extent)))
    return along, 3 - along - depth, depth


def write_layout(garment: Garment, layout: MarkerLayout, out: Path) -> tuple[Path, Path]:
    """Write ``dots.csv`` and ``dots.png`` into ``out`` (created); returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    rows = layout_rows(garment, layout)
    table = out / "dots.csv"
    with table.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    rest = garment.vertices
    along, across, depth = view_axes(rest)
    names = "xyz"
    fig, panels = plt.subplots(1, 2, figsize=(10, 7), sharey=True)
    for panel, side, title in zip(panels, (1.0, -1.0), ("front", "back"), strict=True):
        a = rest[:, along]
        b = side * rest[:, across]
        d = side * rest[:, depth]
        panel.triplot(b, a, garment.faces, color="0.85", lw=0.4)
        for name, feature in garment.features.items():
            if feature.kind != "boundary":
                continue
            loop = np.append(feature.loop, feature.loop[0])
            panel.plot(b[loop], a[loop], color="0.3", lw=2.0)
            panel.annotate(
                f"{name} ({names[along]} = {a[feature.loop].mean():+.2f} m)",
                (b[loop].max(), a[feature.loop].mean()),
                xytext=(6, 0), textcoords="offset points", va="center", fontsize=8,
            )  # fmt: skip
        ids = layout.vertex_ids
        near = d[ids] >= np.median(d)  # the half of the dots that face this view
        for k in np.flatnonzero(near):
            v, c = ids[k], layout.colours[k]
            panel.scatter(b[v], a[v], s=120, color=layout.palette[c] / 255.0, edgecolor="k")
            panel.annotate(str(k + 1), (b[v], a[v]), xytext=(6, 4), textcoords="offset points")
        panel.set_title(f"{title} (dots {layout.radius * 100:.1f} cm in radius)")
        panel.set_aspect("equal")
        sign = "" if side > 0 else "minus "
        panel.set_xlabel(f"across: {sign}{names[across]}_m [m]")
    panels[0].set_ylabel(f"along: {names[along]}_m [m] (as in dots.csv)")
    fig.suptitle(
        f"{layout.n_markers} dots on the {garment.name} template "
        f"(numbers as in dots.csv; same colours at least {layout.separation * 100:.0f} cm apart)"
    )
    picture = out / "dots.png"
    fig.savefig(picture, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return table, picture


def task_layout(task_ref: str) -> tuple[Garment, MarkerLayout, bool]:
    """A task's template and dot layout (the default layout if its camera has none).

    Returns:
        (garment, layout, whether the task itself asks for dots).
    """
    from robodress.control.cloth_feed import garment_markers
    from robodress.control.session import TrialVariation, pose_vector, scene_params
    from robodress.control.tasks import load_task, resolve_task_path, with_markers
    from robodress.hal.sim.params import SceneParams
    from robodress.hal.sim.scene import scene_garment
    from robodress.model import load_rig

    task = load_task(resolve_task_path(task_ref))
    rig = load_rig(task.rig)
    q0 = pose_vector(rig, rig.home, task.poses[task.start_pose])
    garment = scene_garment(SceneParams.from_mapping(scene_params(task, TrialVariation(), q0)))
    layout = garment_markers(with_markers(task, True).camera, garment)
    assert layout is not None
    return garment, layout, task.camera.markers is not None
