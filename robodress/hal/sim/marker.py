"""A textured calibration marker (OpenCV ArUco) fixed to a rig body of a twin scene.

:func:`add_marker` returns a copy of a built :class:`~robodress.hal.sim.scene.SimScene`
whose model also has a thin textured quad (a mesh with texture coordinates, no contact,
no mass) on a gripper body, so the scene's camera sees the marker as a real camera sees
a printed one: the extrinsics calibration (``robodress-camera-extrinsics --sim``) runs in
the twin with the same detection and math as on hardware. The marker's true pose on the
body is known (:attr:`MarkerScene.T_body_marker`), and so is the camera's. The copy draws
no collision capsules or planning spheres (a real camera does not see them).

Marker frame (OpenCV's ArUco convention): origin at the centre of the black square, x to
the right and y up in the marker image, z out of the printed face. The marker image needs
OpenCV (the ``camera`` extra).
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import mujoco
import numpy as np

from robodress.errors import DependencyError, SimulationError, UnknownNameError
from robodress.hal.sim import mjcf
from robodress.hal.sim.scene import SimScene

CAMERA_EXTRA = 'pip install "robodress[camera]"'
MARKER_TEXTURE = "marker.png"
MARKER_NAME = "calibration_marker"
#: Geom groups drawn half-transparent in the twin that a real camera does not see
#: (the rig's collision capsules and planning spheres): invisible in the marker scene.
HIDDEN_GROUPS = (1, 3)


def _fmt(values: np.ndarray) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.asarray(values, dtype=float).reshape(-1))


def require_cv2():  # noqa: ANN201 - the cv2 module
    """OpenCV with its ArUco module, or a :class:`DependencyError` naming the extra."""
    try:
        import cv2
        import cv2.aruco  # noqa: F401
    except ImportError as exc:
        raise DependencyError(
            f"the marker needs OpenCV with ArUco (opencv-python-headless): {CAMERA_EXTRA} "
            f"({exc})"
        ) from None
    return cv2


def _default_T_body_marker() -> np.ndarray:
    # On the reference rig's right paddle: the plate 4 cm off the paddle's +x face (outside
    # its 3.5 cm collision capsule), marker x along the body's y, y along the body's z.
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    T[:3, 3] = [0.04, 0.0, -0.06]
    return T


@dataclass(frozen=True)
class MarkerSpec:
    """Which marker, how big, and where on the rig.

    Attributes:
        dictionary: OpenCV ArUco dictionary name (``cv2.aruco.DICT_*``).
        marker_id: The marker's id in the dictionary.
        size_m: Side of the black square [m] (what the pose estimate needs).
        margin_cells: White margin around the black square [marker cells].
        px_per_cell: Texture resolution [px per marker cell].
        body: The rig body carrying the marker.
        T_body_marker: The marker's pose in the body's frame, shape (4, 4).
    """

    dictionary: str = "DICT_4X4_50"
    marker_id: int = 7
    size_m: float = 0.07
    margin_cells: int = 1
    px_per_cell: int = 32
    body: str = "r_hand"
    T_body_marker: np.ndarray = field(default_factory=_default_T_body_marker)

    def corners(self) -> np.ndarray:
        """The black square's corners in the marker frame, ArUco order [m]. Shape (4, 3)."""
        h = self.size_m / 2.0
        return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


@dataclass
class MarkerScene:
    """A twin scene with a marker, and where the marker truly is.

    Attributes:
        scene: The scene (its model and MJCF include the marker; everything else as built).
        marker: The marker.
        image: The printed marker image (white margin included), shape (s, s) uint8.
    """

    scene: SimScene
    marker: MarkerSpec
    image: np.ndarray

    @property
    def T_body_marker(self) -> np.ndarray:
        """The marker's pose in its body's frame, shape (4, 4)."""
        return self.marker.T_body_marker.copy()

    def T_world_marker(self, data: mujoco.MjData) -> np.ndarray:
        """The marker's pose in the world for the state in ``data``, shape (4, 4)."""
        bid = self.scene.body_id(self.marker.body)
        T = np.eye(4)
        T[:3, :3] = data.xmat[bid].reshape(3, 3)
        T[:3, 3] = data.xpos[bid]
        return T @ self.marker.T_body_marker


def marker_image(marker: MarkerSpec) -> np.ndarray:
    """The marker as printed: the ArUco square and its white margin. Shape (s, s) uint8."""
    cv2 = require_cv2()
    try:
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, marker.dictionary))
    except AttributeError:
        names = [n for n in dir(cv2.aruco) if n.startswith("DICT_")]
        raise UnknownNameError("ArUco dictionary", marker.dictionary, names) from None
    cells = dictionary.markerSize + 2  # the code and its black border
    img = cv2.aruco.generateImageMarker(
        dictionary, marker.marker_id, cells * marker.px_per_cell, borderBits=1
    )
    return np.pad(img, marker.margin_cells * marker.px_per_cell, constant_values=255)


def add_marker(scene: SimScene, marker: MarkerSpec | None = None) -> MarkerScene:
    """A copy of ``scene`` with ``marker`` fixed to its body (the physics is unchanged).

    Raises:
        UnknownNameError: The body is not in the scene.
        SimulationError: The scene does not compile with the marker.
        DependencyError: OpenCV is missing.
    """
    marker = MarkerSpec() if marker is None else marker
    image = marker_image(marker)
    cv2 = require_cv2()
    png = cv2.imencode(".png", image)[1].tobytes()
    root = ET.fromstring(scene.xml)
    body = root.find(f".//body[@name='{marker.body}']")
    if body is None:
        raise UnknownNameError("body", marker.body, [scene.model.body(i).name
                                                     for i in range(scene.model.nbody)])
    asset = root.find("asset")
    if asset is None:
        asset = ET.SubElement(root, "asset")
    cells = image.shape[0] / marker.px_per_cell - 2 * marker.margin_cells
    h = 0.5 * marker.size_m * (cells + 2 * marker.margin_cells) / cells
    quad = np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])
    ET.SubElement(asset, "texture", name=MARKER_NAME, type="2d", file=MARKER_TEXTURE)
    ET.SubElement(asset, "material", name=MARKER_NAME, texture=MARKER_NAME, specular="0")
    # texture row 0 (the image's top) is v = 0: the quad's +y edge
    ET.SubElement(asset, "mesh", name=MARKER_NAME, vertex=_fmt(quad),
                  texcoord="0 1 1 1 1 0 0 0", face="0 1 2 0 2 3", inertia="shell")
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(marker.T_body_marker[:3, :3]).ravel())
    ET.SubElement(body, "geom", name=MARKER_NAME, type="mesh", mesh=MARKER_NAME,
                  material=MARKER_NAME, contype="0", conaffinity="0", group="2", mass="0",
                  pos=_fmt(marker.T_body_marker[:3, 3]), quat=_fmt(quat))
    xml = ET.tostring(root, encoding="unicode")
    try:
        model = mujoco.MjModel.from_xml_string(
            xml, {mjcf.GARMENT_ASSET: scene.obj, MARKER_TEXTURE: png}
        )
    except ValueError as exc:
        raise SimulationError(f"the scene does not compile with the marker: {exc}") from None
    old = scene.model
    if (model.nq, model.nv, model.neq, model.nbody) != (old.nq, old.nv, old.neq, old.nbody):
        raise SimulationError("adding the marker changed the scene's bodies or joints")
    # what build_scene set after compiling: grip anchors and the vertices' damping
    model.eq_data[:] = old.eq_data
    model.dof_damping[:] = old.dof_damping
    # a real camera sees neither the collision capsules nor the planning spheres
    hidden = np.isin(model.geom_group, HIDDEN_GROUPS)
    model.geom_rgba[hidden, 3] = 0.0
    model.vis.global_.offwidth = old.vis.global_.offwidth
    model.vis.global_.offheight = old.vis.global_.offheight
    return MarkerScene(dataclasses.replace(scene, model=model, xml=xml), marker, image)
