"""Hardware-in-the-loop sessions (``robodress run --hw X --task T``): a task on the servos.

:func:`run_session` validates the config and the task, reads the servos once with
torque off (models, hardware errors, the pose inside its limits), prints the plan
and asks before anything moves. Then it connects the Dynamixel backend and runs the
lead's :class:`~robodress.control.controller.Controller` on it: first a planned move
to the task's start pose, then the task's actions.

:class:`HilBackend` is the Dynamixel backend with three additions:

- a kinematic shadow (:class:`ShadowCheck`) checks every pose before it is written
  against the rig's own collision spheres and the body's obstacle spheres, and
  refuses it with a :class:`~robodress.errors.SafetyError` (the filter goes back to
  the last pose written, so the safe stop holds a pose that was checked);
- a keep-alive thread: while the controller computes (an action planning its path,
  the twin stepping) it rewrites the last goal each period, so the servos' Bus
  Watchdog does not trip;
- a lock around every bus access, shared by the controller's thread and the keep-alive.

Enter or space (at a terminal) and Ctrl-C stop the session at the next tick, in the
backend's safe stop; a second Ctrl-C interrupts at once (the backend's exit still
stops the rig).

With ``cloth_source: camera`` the hw_config's OAK is opened before anything moves (no
camera, no motion); after the move to the start pose the actions see the cloth as the
perception layer estimates it from the camera, fitted on a worker thread
(:class:`~robodress.control.cloth_feed.ThreadedCameraClothFeed`), starting from the
twin's settled garment in the task's initial pose. The session runs in real time.

When an action needs a cloth observation (approach, align, a drag with ``offset_from``;
any action type other than track, idle, grip, release, stretch and drag) and the
task says ``cloth_source: sim``, the twin runs in lockstep after the move to the start
pose (:meth:`HilBackend.attach_twin`): the task's scene is built at the start pose, the
twin gets every command written to the servos and steps one control period per tick,
and its cloth is the observation. The session then runs at the twin's pace: ticks
take as long as the twin needs (slower than real time), each still moves at most one
period's worth of the speed limits, so no servo exceeds them, and state stamps follow
the twin's clock so action timeouts mean what they mean in the twin. The controller
runs this phase without overrun checks; the keep-alive feeds the servos while the twin
steps. The twin's verdict (dressed or not, the ratios) goes into the summary.

The session is recorded in a run folder: ``ticks.jsonl`` (the controller's tick log,
its ticks numbered across both phases), ``bus.jsonl`` (per-tick servo telemetry and
bus events), ``failed_reads.jsonl`` (the transactions of every state read that failed
at its first attempt), ``session.log`` and ``summary.json``.
"""

from robodress.control.hil.backend import HilBackend
from robodress.control.hil.keys import OperatorStop, StopKeys
from robodress.control.hil.prepare import (
    BLIND_ACTIONS,
    EXIT_FAULT,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_OPERATOR,
    EXIT_USAGE,
    cloth_needs,
    min_time,
    plan_lines,
    precheck,
    previous_sessions,
)
from robodress.control.hil.session import FIRST_SESSION_SPEED, main_run, run_session
from robodress.control.hil.shadow import SHADOW_TOLERANCE, ShadowCheck
from robodress.control.hil_options import add_run_arguments

__all__ = [
    "BLIND_ACTIONS",
    "EXIT_FAULT",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_OPERATOR",
    "EXIT_USAGE",
    "FIRST_SESSION_SPEED",
    "SHADOW_TOLERANCE",
    "HilBackend",
    "OperatorStop",
    "ShadowCheck",
    "StopKeys",
    "add_run_arguments",
    "cloth_needs",
    "main_run",
    "min_time",
    "plan_lines",
    "precheck",
    "previous_sessions",
    "run_session",
]
