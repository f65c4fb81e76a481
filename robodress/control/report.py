"""The run report: a plot a person would rather look at than the tick log.

One panel of joint positions per arm and one for the grippers (a limit is drawn, in
the joint's colour, only where the joint comes near it, and the time a joint sits on a
limit is marked by a band and named in the legend), the alignment's geodesic distance of the
picked goal over time, and a timeline of the actions coloured by outcome.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from robodress.model import RigModel

_OUTCOME_COLOURS = {"done": "#4c9f70", "failed": "#d1495b", "running": "#edae49", "stopped": "#888"}
NEAR_LIMIT = 0.15  # [rad] a limit is drawn where its joint comes this close
AT_LIMIT = 0.01  # [rad] a joint this close to a limit sits on it


@dataclass(frozen=True)
class JointPanel:
    """One plot panel: a title and the joints (indices into q) it shows."""

    title: str
    joints: tuple[int, ...]


def joint_panels(rig: RigModel) -> list[JointPanel]:
    """One panel per effector's arm (its chain), then one for the gripper joints."""
    panels, seen = [], set()
    grippers = []
    for name in rig.effectors:
        eff = rig.effector(name)
        chain = tuple(j for j in eff.chain if j not in seen)
        seen.update(chain)
        if chain:
            panels.append(JointPanel(f"arm of {name}", chain))
        if eff.gripper_joint is not None and eff.gripper_joint not in grippers:
            grippers.append(eff.gripper_joint)
    rest = tuple(j for j in range(rig.nq) if j not in seen and j not in grippers)
    if rest:
        panels.append(JointPanel("other joints", rest))
    if grippers:
        panels.append(JointPanel("gripper" + ("s" if len(grippers) > 1 else ""), tuple(grippers)))
    return panels


def limit_spans(t: np.ndarray, q: np.ndarray, limit: float, margin: float) -> list[tuple]:
    """Time intervals (start, end) [s] over which ``|q - limit| <= margin``."""
    near = np.abs(q - limit) <= margin
    if not near.any():
        return []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], near.astype(int), [0]])))
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    return [(float(t[a]), float(t[b - 1]) + dt) for a, b in zip(edges[::2], edges[1::2])]


def plot_run(
    ticks: list[dict[str, Any]],
    joint_names: list[str],
    q_min: np.ndarray,
    q_max: np.ndarray,
    outcomes: list[dict[str, Any]],
    path: Path,
    title: str = "",
    panels: list[JointPanel] | None = None,
) -> Path:
    """Write the run's plot as a PNG and return its path.

    Args:
        ticks: Tick records (``t`` [s], ``q`` [rad], ``info``).
        joint_names: Names of q's entries.
        q_min: Lower joint limits [rad], shape (nq,).
        q_max: Upper joint limits [rad], shape (nq,).
        outcomes: The actions' outcomes (label, status, t_start, t_end).
        path: Output PNG.
        title: The plot's title.
        panels: Joint panels (see :func:`joint_panels`); one panel of all joints if None.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array([r["t"] for r in ticks]) if ticks else np.zeros(0)
    q = np.array([r["q"] for r in ticks]) if ticks else np.zeros((0, len(joint_names)))
    panels = panels or [JointPanel("joints", tuple(range(len(joint_names))))]
    heights = [2.2 if len(p.joints) > 1 else 1.0 for p in panels] + [1.2, 0.7]
    fig, axes = plt.subplots(
        len(panels) + 2,
        1,
        figsize=(13, 2.4 * sum(heights) / 2 + 1),
        sharex=True,
        gridspec_kw={"height_ratios": heights},
    )
    cmap = plt.get_cmap("tab10")
    for ax, panel in zip(axes, panels):
        for k, j in enumerate(panel.joints):
            colour = cmap(k % 10)
            label = joint_names[j]
            held = 0.0
            for limit in (q_min[j], q_max[j]):
                for a, b in limit_spans(t, q[:, j], limit, NEAR_LIMIT):
                    ax.plot([a, b], [limit, limit], color=colour, lw=1.6, ls="--")
                for a, b in limit_spans(t, q[:, j], limit, AT_LIMIT):
                    ax.plot([a, b], [limit, limit], color=colour, lw=7, alpha=0.3,
                            solid_capstyle="butt")  # fmt: skip
                    held += b - a
            if held > 0.0:
                label += f" (on its limit {held:.1f} s)"
            ax.plot(t, q[:, j], color=colour, lw=1.3, label=label)
        if len(panel.joints) == 1:  # a gripper: its whole range, open to closed
            j = panel.joints[0]
            pad = 0.05 * (q_max[j] - q_min[j])
            ax.set_ylim(q_min[j] - pad, q_max[j] + pad)
        ax.set_ylabel(f"{panel.title}\n[rad]")
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.005, 1.0))
    axes[0].set_title(
        (title + "\n" if title else "") + "dashed: a joint limit, where the joint comes within "
        f"{NEAR_LIMIT:g} rad of it; thick band: on the limit (within {AT_LIMIT:g} rad)",
        fontsize=9,
    )

    ax = axes[-2]
    align_t = [r["t"] for r in ticks if "goal_value" in r.get("info", {})]
    align_v = [r["info"]["goal_value"] for r in ticks if "goal_value" in r.get("info", {})]
    if align_t:
        ax.plot(align_t, align_v, color="#30638e", lw=1.5)
    else:
        ax.text(
            0.5, 0.5, "no alignment in this run", ha="center", va="center", transform=ax.transAxes
        )
    ax.set_ylabel("alignment goal:\ngeodesic dist. [m]")

    ax = axes[-1]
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
