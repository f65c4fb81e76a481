"""Divergence checks: any MuJoCo warning or non-finite state ends the run with a reason.

MuJoCo resets the data silently after a bad acceleration (it only counts a warning),
so a run that is not checked can go on from the reset state as if nothing happened.
"""

from __future__ import annotations

import mujoco
import numpy as np

from robodress.errors import SimulationError

#: A cloth vertex or rig joint faster than this has diverged [m/s or rad/s].
MAX_SPEED = 100.0
#: Anything farther than this from the origin has left the scene [m].
MAX_DISTANCE = 50.0


def warning_counts(data: mujoco.MjData) -> np.ndarray:
    """How often each MuJoCo warning has fired, shape (mjNWARNING,)."""
    return np.array(data.warning.number, dtype=np.int64)


class HealthMonitor:
    """Raises :class:`SimulationError` when the simulation has gone wrong.

    Args:
        model: The compiled scene.
        data: Its data; the warning counts at construction are the baseline.
        vertex_qadr: qpos addresses of the cloth vertex displacements, shape (n, 3), or None.
    """

    def __init__(
        self, model: mujoco.MjModel, data: mujoco.MjData, vertex_qadr: np.ndarray | None = None
    ) -> None:
        self.model = model
        self.data = data
        self.vertex_qadr = vertex_qadr
        self.reset_baseline()

    def reset_baseline(self) -> None:
        """Accept the warnings counted so far (after a deliberate reset)."""
        self._baseline = warning_counts(self.data)

    def check(self) -> None:
        """Raise if a warning fired since the baseline or the state is not finite or too fast.

        Raises:
            SimulationError: With the warning's name, the sim time and what to try.
        """
        d = self.data
        counts = warning_counts(d)
        new = np.flatnonzero(counts > self._baseline)
        if len(new):
            names = [mujoco.mjtWarning(int(i)).name for i in new]
            info = [int(d.warning[int(i)].lastinfo) for i in new]
            self._baseline = counts
            raise SimulationError(
                f"MuJoCo warning {', '.join(names)} (info {info}) at t = {d.time:.3f} s: "
                "the simulation diverged; try a smaller timestep, softer contacts or "
                "fewer garment vertices"
            )
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            raise SimulationError(f"non-finite state at t = {d.time:.3f} s")
        speed = float(np.max(np.abs(d.qvel))) if self.model.nv else 0.0
        if speed > MAX_SPEED:
            raise SimulationError(
                f"a degree of freedom moves at {speed:.0f} (m or rad)/s at t = {d.time:.3f} s: "
                "the simulation diverged"
            )
        if self.vertex_qadr is not None and len(self.vertex_qadr):
            far = float(np.max(np.abs(d.qpos[self.vertex_qadr])))
            if far > MAX_DISTANCE:
                raise SimulationError(
                    f"a cloth vertex moved {far:.0f} m at t = {d.time:.3f} s: the cloth diverged"
                )
