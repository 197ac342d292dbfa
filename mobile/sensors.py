"""The base's two senses (Sect. 8.2.1, 8.2.2): a 360 deg laser and an omnidirectional camera.

:class:`Laser360` is two 180 deg scanners of 361 beams at 0.5 deg (722 ranges, one
``rayTestBatch`` from outside the robot's body); :class:`OmniCamera` stitches TinyRenderer
views into a cylindrical panorama (1 px per degree), and :func:`edge_slices` blurs it, takes the
Sobel magnitude and counts edge pixels in tau = 10 deg slices (Eq. 8.2, 8.3). Both read in the
robot's frame; :func:`align_scan` and :func:`edge_slices` start at the compass direction 0 using
the heading eta, so a turn on the spot leaves the vectors unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from telesdm.errors import ConfigError
from telesdm.mobile.world import Lighting, Pose

__all__ = ["Laser360", "OmniCamera", "align_scan", "edge_image", "edge_slices"]


@dataclass(frozen=True, kw_only=True)
class Laser360:
    """Two SICK-like scanners, front and back, 0.5 deg apart (722 beams).

    Attributes:
        mount_m: Distance of each scanner from the robot's centre along its axis.
        height_m: Height of the scan plane above the floor.
        max_range_m: Range reported when nothing is hit.
        noise_m: Standard deviation of the range noise.
        resolution_deg: Angle between beams.
    """

    mount_m: float = 0.32
    height_m: float = 0.3
    max_range_m: float = 30.0
    noise_m: float = 0.01
    resolution_deg: float = 0.5

    def __post_init__(self) -> None:
        if not 0 < self.resolution_deg <= 10:
            raise ConfigError("resolution_deg", self.resolution_deg, "must be in (0, 10]")
        if self.max_range_m <= self.mount_m:
            raise ConfigError("max_range_m", self.max_range_m, "must exceed mount_m")

    @property
    def angles_deg(self) -> NDArray[np.float64]:
        """Beam angles in the robot frame, shape (n_beams,): front -90..90, back 90..270."""
        half = np.arange(0.0, 180.0 + 1e-9, self.resolution_deg)
        return np.concatenate([half - 90.0, half + 90.0])

    @property
    def n_beams(self) -> int:
        return len(self.angles_deg)

    def rays(self, pose: Pose) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Start and end points of every beam in the world, two arrays of shape (n_beams, 3)."""
        a = np.radians(self.angles_deg)
        n_half = self.n_beams // 2
        side = np.where(np.arange(self.n_beams) < n_half, 1.0, -1.0)  # front, back scanner
        h = np.radians(pose.heading_deg)
        ch, sh = np.cos(h), np.sin(h)
        start = np.empty((self.n_beams, 3))
        start[:, 0] = pose.x_m + side * self.mount_m * ch
        start[:, 1] = pose.y_m + side * self.mount_m * sh
        start[:, 2] = self.height_m
        direction = np.stack([np.cos(a + h), np.sin(a + h), np.zeros_like(a)], axis=1)
        return start, start + direction * self.max_range_m

    def scan(
        self, client: Any, pose: Pose, rng: np.random.Generator | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """One 360 deg scan.

        Args:
            client: The world's pybullet client.
            pose: The robot's true pose.
            rng: Noise generator (None: no noise).

        Returns:
            ``(ranges, hit_ids)``: ranges in metres from each scanner, shape (n_beams,), in
            the robot frame (:attr:`angles_deg`); the body each beam hit (-1: none).
        """
        start, end = self.rays(pose)
        hits = client.rayTestBatch(start.tolist(), end.tolist())
        frac = np.array([h[2] for h in hits])  # (n_beams,) hit fraction, 1.0 = no hit
        ids = np.array([h[0] for h in hits], dtype=np.int64)
        ranges = np.where(ids >= 0, frac * self.max_range_m, self.max_range_m)
        if rng is not None and self.noise_m > 0:
            ranges = ranges + rng.normal(0.0, self.noise_m, ranges.shape) * (ids >= 0)
        return np.clip(ranges, 0.0, self.max_range_m), ids


def align_scan(
    ranges: NDArray[np.float64], angles_deg: NDArray[np.float64], heading_deg: float
) -> NDArray[np.float64]:
    """The scan as the SDM vector of Eq. 8.1: it starts at the beam pointing to the compass
    direction 0 and runs on in beam order, wrapping around.

    Args:
        ranges: Shape (n_beams,), robot frame.
        angles_deg: Beam angles in the robot frame, shape (n_beams,).
        heading_deg: The robot's heading eta (from its compass or navigation system).

    Returns:
        Array of shape (n_beams,).
    """
    world = np.mod(angles_deg + heading_deg + 180.0, 360.0) - 180.0  # in [-180, 180)
    first = int(np.argmin(np.abs(world)))
    return np.roll(ranges, -first)


@dataclass(frozen=True, kw_only=True)
class OmniCamera:
    """An omnidirectional camera from ``n_views`` pinhole renders (see the module docstring).

    Attributes:
        height_m: Camera height above the floor.
        n_views: Views around the circle (each ``360 / n_views`` deg wide).
        view_width_px: Width of each rendered view.
        elevation_deg: The panorama covers elevations -elevation_deg..+elevation_deg.
        noise_gray: Standard deviation of the pixel noise, grey levels.
    """

    height_m: float = 1.4
    n_views: int = 6
    view_width_px: int = 64
    elevation_deg: float = 32.0
    noise_gray: float = 2.0
    _maps: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.n_views < 3:
            raise ConfigError("n_views", self.n_views, "must be >= 3")
        if not 5 <= self.elevation_deg <= 60:
            raise ConfigError("elevation_deg", self.elevation_deg, "must be in [5, 60]")

    @property
    def hfov_deg(self) -> float:
        return 360.0 / self.n_views

    @property
    def vfov_deg(self) -> float:
        """Vertical field of view that covers the elevation range at a view's edge columns."""
        e, hh = np.radians(self.elevation_deg), np.radians(self.hfov_deg / 2)
        return float(2 * np.degrees(np.arctan(np.tan(e) / np.cos(hh))))

    @property
    def view_height_px(self) -> int:
        ratio = np.tan(np.radians(self.vfov_deg / 2)) / np.tan(np.radians(self.hfov_deg / 2))
        return int(np.ceil(self.view_width_px * ratio))

    @property
    def shape(self) -> tuple[int, int]:
        """Panorama shape (rows, columns): 1 px per degree of elevation and azimuth."""
        return round(2 * self.elevation_deg), 360

    def _map(self) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
        """Source (view, row, column) of every panorama pixel, each of shape (rows, 360)."""
        if "map" not in self._maps:
            rows, cols = self.shape
            az = (np.arange(cols) + 0.5).astype(np.float64)  # robot-frame azimuth, CCW
            el = self.elevation_deg - (np.arange(rows) + 0.5) * (2 * self.elevation_deg / rows)
            view = np.rint(az / self.hfov_deg).astype(np.int64) % self.n_views
            off = np.radians(az - view * self.hfov_deg)
            off = np.mod(off + np.pi, 2 * np.pi) - np.pi  # in [-hfov/2, hfov/2]
            w, h = self.view_width_px, self.view_height_px
            x_ndc = np.tan(off) / np.tan(np.radians(self.hfov_deg / 2))  # +: left in the image
            col = np.clip(((1 - x_ndc) / 2 * w).astype(np.int64), 0, w - 1)
            y_ndc = np.tan(np.radians(el))[:, None] / (
                np.cos(off)[None, :] * np.tan(np.radians(self.vfov_deg / 2))
            )
            row = np.clip(((1 - y_ndc) / 2 * h).astype(np.int64), 0, h - 1)
            self._maps["map"] = (
                np.broadcast_to(view, (rows, cols)),
                row,
                np.broadcast_to(col, (rows, cols)),
            )
        return self._maps["map"]

    def views(self, client: Any, pose: Pose, lighting: Lighting) -> NDArray[np.uint8]:
        """The raw renders, array of shape (n_views, view_height_px, view_width_px, 3)."""
        w, h = self.view_width_px, self.view_height_px
        proj = client.computeProjectionMatrixFOV(self.vfov_deg, w / h, 0.05, 40.0)
        eye = [pose.x_m, pose.y_m, self.height_m]
        out = np.empty((self.n_views, h, w, 3), dtype=np.uint8)
        for k in range(self.n_views):
            a = np.radians(pose.heading_deg + k * self.hfov_deg)
            target = [pose.x_m + np.cos(a), pose.y_m + np.sin(a), self.height_m]
            view = client.computeViewMatrix(eye, target, [0, 0, 1])
            img = client.getCameraImage(
                w,
                h,
                view,
                proj,
                lightDirection=list(lighting.direction),
                lightColor=list(lighting.color),
                lightAmbientCoeff=lighting.ambient,
                lightDiffuseCoeff=lighting.diffuse,
                lightSpecularCoeff=0.05,
                shadow=0,
                renderer=client.ER_TINY_RENDERER,
            )[2]
            out[k] = np.reshape(np.asarray(img, dtype=np.uint8), (h, w, 4))[..., :3]
        return out

    def panorama(
        self,
        client: Any,
        pose: Pose,
        lighting: Lighting,
        rng: np.random.Generator | None = None,
    ) -> NDArray[np.float64]:
        """The grey panorama in the robot frame, shape (rows, 360), values 0..255.

        Column ``j`` looks ``j + 0.5`` deg counter-clockwise of the robot's heading; row 0 is
        the top (``+elevation_deg``).
        """
        views = self.views(client, pose, lighting).astype(np.float64)
        grey = views @ np.array([0.299, 0.587, 0.114])  # (n_views, h, w)
        v, r, c = self._map()
        pano = grey[v, r, c]
        if rng is not None and self.noise_gray > 0:
            pano = pano + rng.normal(0.0, self.noise_gray, pano.shape)
        return np.clip(pano, 0.0, 255.0)


def _blur(img: NDArray[np.float64], sigma: float) -> NDArray[np.float64]:
    """Separable Gaussian blur; wraps around in azimuth (columns), clamps in elevation."""
    radius = max(1, int(np.ceil(3 * sigma)))
    k = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    k /= k.sum()
    padded = np.pad(img, ((radius, radius), (0, 0)), mode="edge")
    out = sum(k[i] * padded[i : i + img.shape[0]] for i in range(len(k)))
    return sum(k[i] * np.roll(out, radius - i, axis=1) for i in range(len(k)))  # type: ignore[return-value]


def edge_image(pano: NDArray[np.float64], sigma: float = 1.0) -> NDArray[np.float64]:
    """Sobel gradient magnitude of the blurred panorama (Fig. 8.4, 8.5), same shape."""
    b = np.pad(_blur(pano, sigma), ((1, 1), (0, 0)), mode="edge")
    left, right = np.roll(b, 1, axis=1), np.roll(b, -1, axis=1)
    gx = (right - left)[:-2] + 2 * (right - left)[1:-1] + (right - left)[2:]
    gy = b[2:] - b[:-2]
    gy = np.roll(gy, 1, axis=1) + 2 * gy + np.roll(gy, -1, axis=1)
    return np.hypot(gx, gy)


def edge_slices(
    pano: NDArray[np.float64],
    heading_deg: float | None,
    *,
    tau_deg: float = 10.0,
    threshold: float = 40.0,
    sigma: float = 1.0,
) -> NDArray[np.float64]:
    """Edge pixels per slice (Eq. 8.2), the vision vector of Eq. 8.3.

    Args:
        pano: Grey panorama, shape (rows, 360), robot frame (:meth:`OmniCamera.panorama`).
        heading_deg: The heading eta: slice 1 then starts at the compass direction 0. None
            gives the raw slices of the robot frame (slice 1 starts at the heading).
        tau_deg: Slice width; 360 / tau_deg slices.
        threshold: Sobel magnitude above which a pixel is an edge pixel.
        sigma: Gaussian blur, pixels.

    Returns:
        Counts as floats (the thesis' doubles), shape (360 / tau_deg,).
    """
    n = round(360.0 / tau_deg)
    if not np.isclose(n * tau_deg, 360.0):
        raise ConfigError("tau_deg", tau_deg, "must divide 360")
    edges = edge_image(pano, sigma) > threshold  # (rows, cols)
    cols = pano.shape[1]
    az = (np.arange(cols) + 0.5) * 360.0 / cols + (heading_deg or 0.0)
    slot = (np.mod(az, 360.0) // tau_deg).astype(np.int64)
    return np.bincount(slot, weights=edges.sum(axis=0), minlength=n).astype(np.float64)
