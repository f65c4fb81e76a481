"""Settle the hanging garment once per configuration and cache the state.

A garment built in a rigid pose must first hang: a short idle is not enough (measured),
so the scene is stepped ``settle_time`` seconds with heavy vertex damping while the rig
holds its start pose. The resulting state is cached in memory and, unless disabled, on
disk under the user's cache directory (``$ROBODRESS_CACHE``, else
``$XDG_CACHE_HOME/robodress/sim``, else ``~/.cache/robodress/sim``), keyed by a hash of
everything that determines it; never inside the repository.
"""

from __future__ import annotations

import hashlib
import logging
import os
from pathlib import Path

import mujoco
import numpy as np

from robodress.errors import SimulationError
from robodress.hal.sim.health import HealthMonitor

log = logging.getLogger(__name__)

STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
_MEMORY: dict[str, np.ndarray] = {}


def cache_dir() -> Path:
    """Directory of the on-disk settle cache."""
    env = os.environ.get("ROBODRESS_CACHE")
    if env:
        return Path(env) / "sim"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "robodress" / "sim"


def settle_key(*parts: bytes | str | np.ndarray | float) -> str:
    """A hash of everything that determines a settled state (plus MuJoCo's version)."""
    h = hashlib.sha256(mujoco.__version__.encode())
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(np.ascontiguousarray(p, dtype=np.float64).tobytes())
        elif isinstance(p, bytes):
            h.update(p)
        else:
            h.update(repr(p).encode())
        h.update(b"|")
    return h.hexdigest()[:32]


def run_settle(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    q_start: np.ndarray,
    duration: float,
    damping: float,
    flex_dofs: np.ndarray,
    vertex_qadr: np.ndarray,
) -> None:
    """Hold the rig at ``q_start`` and let the cloth hang for ``duration`` seconds [s].

    The flex vertex damping is raised to ``damping`` [N s/m] while settling and
    restored after; cloth velocities are zeroed at the end.

    Raises:
        SimulationError: If the settle diverges.
    """
    nq = len(q_start)
    data.qpos[:nq] = q_start
    data.qvel[:] = 0.0
    data.ctrl[:nq] = q_start
    mujoco.mj_forward(model, data)
    monitor = HealthMonitor(model, data, vertex_qadr)
    saved = model.dof_damping[flex_dofs].copy()
    model.dof_damping[flex_dofs] = np.maximum(saved, damping)
    try:
        steps = int(round(duration / model.opt.timestep))
        for k in range(steps):
            mujoco.mj_step(model, data)
            if k % 50 == 49:
                monitor.check()
        monitor.check()
    except SimulationError as exc:
        raise SimulationError(f"settling the garment failed: {exc}") from None
    finally:
        model.dof_damping[flex_dofs] = saved
    data.qvel[flex_dofs] = 0.0
    data.time = 0.0
    mujoco.mj_forward(model, data)


def settled_state(
    model: mujoco.MjModel,
    key: str,
    q_start: np.ndarray,
    duration: float,
    damping: float,
    flex_dofs: np.ndarray,
    vertex_qadr: np.ndarray,
    use_disk: bool = True,
) -> np.ndarray:
    """The settled state for ``key``, from memory, disk, or by settling now.

    Returns:
        A MuJoCo state vector (``mjSTATE_INTEGRATION``) to load with ``mj_setState``.
    """
    if key in _MEMORY:
        return _MEMORY[key].copy()
    path = cache_dir() / f"settle-{key}.npy"
    size = mujoco.mj_stateSize(model, STATE_SPEC)
    if use_disk and path.is_file():
        try:
            state = np.load(path)
        except (OSError, ValueError) as exc:
            log.warning("ignoring unreadable settle cache %s: %s", path, exc)
        else:
            if state.shape == (size,) and np.all(np.isfinite(state)):
                _MEMORY[key] = state
                log.debug("settled state from %s", path)
                return state.copy()
    data = mujoco.MjData(model)
    log.info("settling the garment for %.1f s of sim time (cached afterwards)", duration)
    run_settle(model, data, q_start, duration, damping, flex_dofs, vertex_qadr)
    state = np.empty(size)
    mujoco.mj_getState(model, data, state, STATE_SPEC)
    _MEMORY[key] = state
    if use_disk:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp.npy")
            np.save(tmp, state)
            tmp.replace(path)
        except OSError as exc:
            log.warning("cannot write the settle cache %s: %s", path, exc)
    return state.copy()
