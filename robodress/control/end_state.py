"""A trial's end state as arrays, so its verdict can be checked again by other means.

``final.npz`` holds:

- ``cloth_vertices`` (N, 3): the simulator's cloth at the end, world [m];
- ``faces`` (M, 3): the garment's triangles (vertex indices);
- ``rest_vertices`` (N, 3): the garment as built for the scene, world [m];
- ``loop_<feature>`` (k,): vertex indices of each garment feature's loop in order
  (openings and target rings alike);
- ``limb`` (K, 3): hand tip, wrist, elbow, shoulder of the dressed limb, world [m];
- ``limb_radii`` (K - 1,): the limb's radius on each of its segments [m].
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robodress.cloth import Garment, limb_radii


@dataclass
class EndState:
    """The arrays of ``final.npz`` (see the module docstring)."""

    cloth_vertices: np.ndarray
    faces: np.ndarray
    rest_vertices: np.ndarray
    loops: dict[str, np.ndarray]
    limb: np.ndarray
    limb_radii: np.ndarray

    def save(self, path: Path) -> Path:
        """Write ``final.npz`` (compressed) and return its path."""
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            path,
            cloth_vertices=self.cloth_vertices,
            faces=self.faces,
            rest_vertices=self.rest_vertices,
            limb=self.limb,
            limb_radii=self.limb_radii,
            **{f"loop_{name}": loop for name, loop in self.loops.items()},
        )
        return path

    @classmethod
    def load(cls, path: Path) -> EndState:
        """Read a ``final.npz``."""
        with np.load(path) as z:
            loops = {k.removeprefix("loop_"): z[k] for k in z.files if k.startswith("loop_")}
            return cls(
                z["cloth_vertices"], z["faces"], z["rest_vertices"], loops, z["limb"],
                z["limb_radii"],
            )  # fmt: skip


def capture(
    vertices: np.ndarray,
    garment: Garment,
    limb: np.ndarray,
    capsules: list[tuple[np.ndarray, np.ndarray, float]],
) -> EndState:
    """The end state from the live cloth, the scene's garment and the limb's polyline.

    Args:
        vertices: The simulator's cloth now, world [m]. Shape (N, 3).
        garment: The scene's garment (faces, rest vertices, features).
        limb: Hand tip, wrist, elbow, shoulder, world [m]. Shape (K, 3).
        capsules: The limbs' capsules now (p0, p1, radius), for the limb's radii.
    """
    return EndState(
        cloth_vertices=np.array(vertices, dtype=np.float64),
        faces=np.asarray(garment.faces, dtype=np.int32),
        rest_vertices=np.asarray(garment.vertices, dtype=np.float64),
        loops={name: np.asarray(f.loop, dtype=np.int32) for name, f in garment.features.items()},
        limb=np.asarray(limb, dtype=np.float64),
        limb_radii=limb_radii(limb, capsules),
    )
