"""Perception: the camera interface (depth frames, sources) and, later, cloth estimation.

:class:`~robodress.perception.camera.DepthFrame` and the
:class:`~robodress.perception.camera.CameraSource` protocol are what every camera gives,
the twin's simulated one included (:mod:`robodress.hal.sim.camera`).
"""

from robodress.perception.camera import CameraSource, DepthFrame, intrinsics_from_fovy

__all__ = ["CameraSource", "DepthFrame", "intrinsics_from_fovy"]
