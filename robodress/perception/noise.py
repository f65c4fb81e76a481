"""An OAK-like stereo depth noise model, applied to clean (simulated) depth frames.

A stereo camera measures disparity ``d = f b / z`` [px] (``f`` the focal length [px] from
``K``, ``b`` the baseline [m]); subpixel matching leaves a disparity error of about
``sigma_d`` px, so the depth error grows with the square of the depth:
``sigma_z ~ z^2 sigma_d / (f b)`` (1.3 mm at 0.5 m, 5.3 mm at 1 m for an OAK-D at 400 px).
The model draws the disparity error and converts back (not the linearised form), then
removes what stereo matching loses:

- **depth edges**: pixels next to a jump of more than ``edge_jump_m`` between valid
  neighbours (occlusion at the silhouette, left-right check failures), widened by
  ``edge_width_px``;
- **grazing surfaces**: where the surface normal (estimated from the depth image)
  makes more than ``grazing_deg`` with the pixel's ray;
- a random **dropout** of single pixels;
- outside the optional ``[min_depth_m, max_depth_m]`` range.

Pure numpy; the random generator is passed in. 0 stays 0 (no measurement).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from robodress.errors import ConfigError
from robodress.perception.camera import MM_PER_M, CameraSource, DepthFrame


@dataclass(frozen=True)
class OakNoise:
    """Parameters of the stereo depth noise (defaults: an OAK-D, 7.5 cm baseline).

    Attributes:
        baseline_m: Stereo baseline [m].
        subpixel_sigma_px: Standard deviation of the disparity error [px].
        disparity_step_px: Disparity quantisation [px] (depthai's 3-bit subpixel gives
            0.125); 0 for none.
        edge_jump_m: A depth jump between neighbouring valid pixels above this [m] is an
            edge (and above what a surface at ``grazing_deg`` gives per pixel, so steep
            but continuous surfaces are left to the grazing test); both sides lose their
            depth.
        edge_width_px: Width of the hole band on each side of an edge [px] (0: no edge holes).
        grazing_deg: Pixels whose surface normal is farther than this from the ray [deg]
            lose their depth (90: none).
        dropout: Probability that a valid pixel loses its depth at random.
        min_depth_m: Nearer measurements are dropped [m] (0: no limit).
        max_depth_m: Farther measurements are dropped [m] (None: no limit).
        image_sigma: Standard deviation of the colour image's pixel noise [0-255 levels]
            (a frame without an image has none to add).
    """

    baseline_m: float = 0.075
    subpixel_sigma_px: float = 0.1
    disparity_step_px: float = 0.0
    edge_jump_m: float = 0.03
    edge_width_px: int = 1
    grazing_deg: float = 78.0
    dropout: float = 0.003
    min_depth_m: float = 0.0
    max_depth_m: float | None = None
    image_sigma: float = 4.0

    def __post_init__(self) -> None:
        checks = {
            "baseline_m": self.baseline_m > 0,
            "subpixel_sigma_px": self.subpixel_sigma_px >= 0,
            "disparity_step_px": self.disparity_step_px >= 0,
            "edge_jump_m": self.edge_jump_m > 0,
            "edge_width_px": self.edge_width_px >= 0,
            "grazing_deg": 0 < self.grazing_deg <= 90,
            "dropout": 0 <= self.dropout < 1,
            "min_depth_m": self.min_depth_m >= 0,
            "max_depth_m": self.max_depth_m is None or self.max_depth_m > self.min_depth_m,
            "image_sigma": self.image_sigma >= 0,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ConfigError(None, f"noise.{bad[0]}", f"out of range: {getattr(self, bad[0])}")

    def depth_sigma(self, z: np.ndarray | float, focal_px: float) -> np.ndarray:
        """Linearised depth standard deviation ``z^2 sigma_d / (f b)`` [m] at depth ``z`` [m]."""
        return np.asarray(z, float) ** 2 * self.subpixel_sigma_px / (focal_px * self.baseline_m)

    def apply(self, frame: DepthFrame, rng: np.random.Generator) -> DepthFrame:
        """A noisy copy of ``frame`` (same dtype, shape, K, pose, stamp and image)."""
        z = frame.depth.astype(np.float32)
        if frame.depth.dtype == np.uint16:
            z *= np.float32(1.0 / MM_PER_M)
        valid = z > 0
        drop = self._edges(z, valid, frame.K) | self._grazing(z, valid, frame.K)
        if self.dropout > 0:
            drop |= rng.random(z.shape, dtype=np.float32) < self.dropout
        fb = np.float32(frame.K[0, 0] * self.baseline_m)
        with np.errstate(divide="ignore", invalid="ignore"):
            noisy = np.divide(fb, z)  # the disparity [px]; inf where there is no depth
            if self.subpixel_sigma_px > 0:
                noise = rng.standard_normal(z.shape, dtype=np.float32)
                noise *= np.float32(self.subpixel_sigma_px)
                noisy += noise
            if self.disparity_step_px > 0:
                step = np.float32(self.disparity_step_px)
                noisy = np.round(noisy / step) * step
            np.divide(fb, noisy, out=noisy)  # back to depth [m]; <= 0 for a negative disparity
        drop |= ~valid
        drop |= noisy < max(self.min_depth_m, 1e-6)
        if self.max_depth_m is not None:
            drop |= noisy > self.max_depth_m
        noisy[drop] = 0.0
        if frame.depth.dtype == np.uint16:
            noisy *= np.float32(MM_PER_M)
            np.clip(noisy, 0, 65535, out=noisy)
            depth = np.rint(noisy, out=noisy).astype(np.uint16)
        else:
            depth = noisy.astype(frame.depth.dtype, copy=False)
        image = frame.image
        if image is not None and self.image_sigma > 0:
            grain = rng.standard_normal(image.shape, dtype=np.float32)
            image = np.clip(image + grain * np.float32(self.image_sigma), 0, 255).astype(np.uint8)
        return dataclasses.replace(frame, depth=depth, image=image)

    def _edges(self, z: np.ndarray, valid: np.ndarray, K: np.ndarray) -> np.ndarray:
        """Pixels within ``edge_width_px`` of a depth jump between valid neighbours."""
        edge = np.zeros(z.shape, dtype=bool)
        if self.edge_width_px == 0:
            return edge
        # per-pixel depth step of a surface at the grazing limit, relative to depth
        slope = np.float32(np.tan(np.radians(min(self.grazing_deg, 89.0))) / min(K[0, 0], K[1, 1]))
        jmp = np.float32(self.edge_jump_m)

        def jumps(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            return np.abs(a - b) > np.maximum(jmp, slope * np.maximum(a, b))

        jump_x = jumps(z[:, 1:], z[:, :-1]) & valid[:, 1:] & valid[:, :-1]
        jump_y = jumps(z[1:, :], z[:-1, :]) & valid[1:, :] & valid[:-1, :]
        edge[:, 1:] |= jump_x
        edge[:, :-1] |= jump_x
        edge[1:, :] |= jump_y
        edge[:-1, :] |= jump_y
        for _ in range(self.edge_width_px - 1):
            grown = edge.copy()
            grown[:, 1:] |= edge[:, :-1]
            grown[:, :-1] |= edge[:, 1:]
            grown[1:, :] |= edge[:-1, :]
            grown[:-1, :] |= edge[1:, :]
            edge = grown
        return edge

    def _grazing(self, z: np.ndarray, valid: np.ndarray, K: np.ndarray) -> np.ndarray:
        """Pixels whose surface normal is more than ``grazing_deg`` from their ray.

        With the ray ``r = (x, y, 1)`` (x, y normalised image coordinates) and the depth
        gradients ``a = fx dz/du``, ``b = fy dz/dv`` (central differences), the normal of
        the back-projected surface is along ``m = (-a, -b, a x + b y + z)`` and
        ``m . r = z``, so ``cos^2 = z^2 / (|m|^2 |r|^2)``. Pixels with an invalid
        neighbour have no normal and are kept.
        """
        out = np.zeros(z.shape, dtype=bool)
        if self.grazing_deg >= 90.0 or min(z.shape) < 3:
            return out
        h, w = z.shape
        fx, fy = np.float32(K[0, 0]), np.float32(K[1, 1])
        x = ((np.arange(1, w - 1, dtype=np.float32) - np.float32(K[0, 2])) / fx)[None, :]
        y = ((np.arange(1, h - 1, dtype=np.float32) - np.float32(K[1, 2])) / fy)[:, None]
        zc = z[1:-1, 1:-1]
        a = z[1:-1, 2:] - z[1:-1, :-2]
        a *= np.float32(0.5) * fx
        b = z[2:, 1:-1] - z[:-2, 1:-1]
        b *= np.float32(0.5) * fy
        m3 = a * x
        m3 += b * y
        m3 += zc
        m2 = np.square(a, out=a)
        m2 += np.square(b, out=b)
        m2 += np.square(m3, out=m3)
        cos_lim = np.float32(np.cos(np.radians(self.grazing_deg)))
        m2 *= (x * x + y * y + np.float32(1.0)) * (cos_lim * cos_lim)  # |m|^2 |r|^2 cos^2
        grazing = zc * zc < m2
        grazing &= valid[1:-1, 2:]
        grazing &= valid[1:-1, :-2]
        grazing &= valid[2:, 1:-1]
        grazing &= valid[:-2, 1:-1]
        out[1:-1, 1:-1] = grazing & (zc > 0)
        return out


class NoisyCamera:
    """A :class:`~robodress.perception.camera.CameraSource` adding :class:`OakNoise` to another.

    Args:
        source: The clean source (e.g. the twin's
            :class:`~robodress.hal.sim.camera.SimDepthCamera`).
        noise: The noise parameters.
        rng: Random generator of the noise.
    """

    def __init__(self, source: CameraSource, noise: OakNoise, rng: np.random.Generator) -> None:
        self.source = source
        self.noise = noise
        self.rng = rng

    @property
    def frame_id(self) -> str:
        """The wrapped source's frame id."""
        return self.source.frame_id

    def read(self) -> DepthFrame:
        """The source's next frame with noise added."""
        return self.noise.apply(self.source.read(), self.rng)

    def close(self) -> None:
        """Close the wrapped source."""
        self.source.close()
