"""The run report: a plot a person would rather look at than the tick log.

Three panels: joint positions against their limits (one line per arm joint,
limits shaded), the alignment's geodesic distance of the picked goal over time,
and a timeline of the actions coloured by outcome.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

_OUTCOME_COLOURS = {"done": "#4c9f70", "failed": "#d1495b", "running": "#edae49", "stopped": "#888"}


def plot_run(
    ticks: list[dict[str, Any]],
    joint_names: list[str],
    q_min: np.ndarray,
    q_max: np.ndarray,
    outcomes: list[dict[str, Any]],
    path: Path,
    title: str = "",
) -> Path:
    """Write the run's plot as a PNG and return its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array([r["t"] for r in ticks]) if ticks else np.zeros(0)
    q = np.array([r["q"] for r in ticks]) if ticks else np.zeros((0, len(joint_names)))
    fig, axes = plt.subplots(
        3, 1, figsize=(11, 9), sharex=True, gridspec_kw={"height_ratios": [3, 1.4, 0.8]}
    )
    ax = axes[0]
    cmap = plt.get_cmap("tab20")
    for j, name in enumerate(joint_names):
        colour = cmap(j % 20)
        (line,) = ax.plot(t, q[:, j], color=colour, lw=1.3, label=name)
        ax.axhline(q_min[j], color=colour, lw=0.6, ls=":")
        ax.axhline(q_max[j], color=colour, lw=0.6, ls=":")
    ax.set_ylabel("joint position [rad]\n(dotted: limits)")
    ax.legend(ncol=4, fontsize=7, loc="upper left")
    ax.set_title(title)

    ax = axes[1]
    align_t = [r["t"] for r in ticks if "goal_value" in r.get("info", {})]
    align_v = [r["info"]["goal_value"] for r in ticks if "goal_value" in r.get("info", {})]
    if align_t:
        ax.plot(align_t, align_v, color="#30638e", lw=1.5)
    else:
        ax.text(
            0.5, 0.5, "no alignment in this run", ha="center", va="center", transform=ax.transAxes
        )
    ax.set_ylabel("alignment goal:\ngeodesic dist. [m]")

    ax = axes[2]
    for o in outcomes:
        colour = _OUTCOME_COLOURS.get(o["status"], "#888")
        ax.barh(0, o["t_end"] - o["t_start"], left=o["t_start"], color=colour, edgecolor="white")
        ax.text(
            (o["t_start"] + o["t_end"]) / 2,
            0,
            o["label"],
            ha="center",
            va="center",
            fontsize=7,
            rotation=90 if o["t_end"] - o["t_start"] < 0.6 else 0,
        )
    ax.set_yticks([])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("actions")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
