"""Perception: depth cameras and the cloth-mesh estimate alignment runs on.

From a depth frame to a mesh in the garment template's vertex order:

- :mod:`.camera`: :class:`DepthFrame` (depth, intrinsics, pose, stamp) and the
  :class:`CameraSource` protocol every camera follows (the twin's, with
  :mod:`.noise`'s OAK-like stereo noise, and :mod:`.depthai_source`'s OAK);
- :mod:`.pointcloud`: frame checks (a bad frame is rejected with a reason) and points;
- :mod:`.segmentation`: the garment's points only (robot and body capsules cut out);
- :mod:`.registration`: the template fitted to the cloud (coarse node fit, then edge
  lengths, smoothness, pins and limb push-out at full resolution), warm-started;
- :mod:`.estimator`: :class:`ClothEstimator`, the state between frames (grips, last
  estimate, staleness);
- :mod:`.cloth_prior`: :class:`ClothPrior`, a coarse flex of the garment moved by the
  joint state, whose motion starts each fit (the slide depth cannot see);
- :mod:`.visibility`: which vertices a camera sees (the benchmark's ground truth);
- :mod:`.extrinsics`: the camera's pose from a marker held at known FK poses.

depthai and OpenCV (the ``camera`` extra) are imported only by the modules that use them.
"""

from robodress.perception.camera import CameraSource, DepthFrame, intrinsics_from_fovy
from robodress.perception.cloth_prior import ClothPrior
from robodress.perception.estimator import (
    ClothEstimator,
    Estimate,
    EstimatorSettings,
    StaleEstimateError,
)
from robodress.perception.pointcloud import check_frame, frame_points
from robodress.perception.registration import RegistrationSettings, TemplateRegistration
from robodress.perception.segmentation import segment_cloth
from robodress.perception.visibility import visible_vertices

__all__ = [
    "CameraSource",
    "ClothEstimator",
    "ClothPrior",
    "DepthFrame",
    "Estimate",
    "EstimatorSettings",
    "RegistrationSettings",
    "StaleEstimateError",
    "TemplateRegistration",
    "check_frame",
    "frame_points",
    "intrinsics_from_fovy",
    "segment_cloth",
    "visible_vertices",
]
