"""One exception tree for robodress.

Every error a user can cause (a bad file, an impossible request) is a
:class:`RobodressError`. Messages name the file, the field and, where there is a
finite set, the valid choices, so a user can fix the input without reading code.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path


class RobodressError(Exception):
    """Base class of every error robodress raises on purpose."""


class ConfigError(RobodressError):
    """A file (rig, hw_config, calibration, task, mesh) is missing or invalid.

    Args:
        path: The file at fault (or None for in-memory input).
        field: Dotted path of the offending field, e.g. ``joints[3].limits``.
        message: What is wrong.
        choices: Valid values, listed in the message when given.
    """

    def __init__(
        self,
        path: str | Path | None,
        field: str | None,
        message: str,
        choices: Iterable[str] | None = None,
    ) -> None:
        self.path = None if path is None else Path(path)
        self.field = field
        self.choices = None if choices is None else sorted(choices)
        where = str(self.path) if self.path is not None else "<input>"
        if field:
            where += f": {field}"
        text = f"{where}: {message}"
        if self.choices is not None:
            text += f" (valid: {', '.join(self.choices)})"
        super().__init__(text)


class OptionError(ConfigError):
    """A command-line option has a value robodress refuses; the message names the option.

    Args:
        option: The option as typed, e.g. ``--vertices``.
        message: What is wrong.
    """

    def __init__(self, option: str, message: str) -> None:
        super().__init__(None, option, message)
        self.args = (f"{option}: {message}",)


class ModelError(ConfigError):
    """A rig MJCF cannot be loaded or breaks robodress's conventions."""


class UnknownNameError(RobodressError, KeyError):
    """A joint, effector, body, feature or task name does not exist."""

    def __init__(self, kind: str, name: str, available: Iterable[str]) -> None:
        self.kind = kind
        self.name = name
        self.available = sorted(available)
        super().__init__(f"{kind} {name!r} does not exist. Available: {self.available}")

    def __str__(self) -> str:  # KeyError would quote the whole message
        return str(self.args[0])


class SafetyError(RobodressError):
    """A command or state breaks a safety rule and nothing was sent."""


class IKError(RobodressError):
    """The IK was given input it cannot work with (NaN target, unknown effector)."""


class PlanningError(RobodressError):
    """No collision-free path was found; carries the status and tree sizes."""

    def __init__(self, status: str, message: str, nodes: int = 0) -> None:
        self.status = status
        self.nodes = nodes
        super().__init__(f"planning failed ({status}, {nodes} nodes): {message}")


class HardwareError(RobodressError):
    """A servo, the bus or a camera failed; the rig was brought to a safe stop."""


class SimulationError(RobodressError):
    """The twin diverged (NaN, MuJoCo warning) or cannot be built."""


class DependencyError(RobodressError):
    """An optional dependency is missing; the message names the extra to install."""
