"""LIZARD's testbed (Sect. 6.2, Fig. 6.2): a small tank robot inside a panoramic picture.

:class:`Arena` is a rectangular floor walled by one mesh that carries a mountain panorama
(drawn procedurally, seeded, written as a TGA texture) in a private pybullet client. The robot
is a 12 cm tank whose camera grabs 80 x 64 grey images (Sect. 6.2: JPEG to 8-bit grey, then a
brightness equalisation); :meth:`Arena.move` performs one motion with the slip of a tracked
base. Motions are single characters (Eq. 6.1): ``F`` forward, ``L`` / ``R`` turn, ``S`` stop.
"""

from __future__ import annotations

import itertools
import struct
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from telesdm.errors import ConfigError
from telesdm.mobile.world import Pose, direct_client

__all__ = ["MOTIONS", "Arena", "equalise", "panorama_texture"]

MOTIONS = {"F": (0.05, 0.0), "L": (0.0, 15.0), "R": (0.0, -15.0), "S": (0.0, 0.0)}
"""Each motion's forward distance (m) and turn (deg, counter-clockwise)."""


def panorama_texture(
    width_px: int = 2048, height_px: int = 256, seed: int = 7
) -> NDArray[np.uint8]:
    """A mountain panorama (sky, two ridges, trees, a village), RGB of shape (h, w, 3).

    It wraps around: column 0 continues column ``width_px - 1``.
    """
    rng = np.random.default_rng(seed)
    x = np.arange(width_px) / width_px * 2 * np.pi
    img = np.zeros((height_px, width_px, 3))
    rows = np.arange(height_px)[:, None] / height_px
    img[:] = (
        np.array([0.55, 0.7, 0.95]) * (1 - rows[..., None])
        + np.array([0.92, 0.94, 0.98]) * rows[..., None]
    )

    def ridge(base: float, amp: float, harmonics: int) -> NDArray[np.float64]:
        h = np.full(width_px, base)
        for k in range(1, harmonics + 1):
            h += amp / k * np.sin(k * x + rng.uniform(0, 2 * np.pi))
        return (h * height_px).astype(int)

    far, near = ridge(0.45, 0.12, 9), ridge(0.62, 0.08, 14)
    shade = rng.uniform(0.85, 1.15, width_px)
    for c in range(width_px):
        img[far[c] :, c] = np.array([0.45, 0.5, 0.6]) * shade[c]
        img[near[c] :, c] = np.array([0.3, 0.45, 0.25]) * shade[c]
    img[int(0.85 * height_px) :] = np.array([0.45, 0.38, 0.3])
    for _ in range(40):  # trees: dark vertical strokes on the near ridge
        c, w = int(rng.integers(width_px)), int(rng.integers(3, 9))
        top = near[c] - int(rng.integers(10, 40))
        img[max(0, top) : near[c] + 5, c : c + w] = (0.12, 0.25, 0.1)
    for _ in range(12):  # houses: white walls, red roofs
        c, w = int(rng.integers(width_px - 40)), int(rng.integers(15, 35))
        base = near[c] + int(rng.integers(5, 25))
        img[base - 18 : base, c : c + w] = (0.95, 0.93, 0.88)
        img[base - 26 : base - 18, c - 2 : c + w + 2] = (0.7, 0.2, 0.15)
    img += rng.normal(0.0, 0.03, img.shape)
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def floor_texture(width_px: int = 512, height_px: int = 384, seed: int = 8) -> NDArray[np.uint8]:
    """Wooden planks of random shades, RGB of shape (h, w, 3)."""
    rng = np.random.default_rng(seed)
    img = np.zeros((height_px, width_px, 3))
    plank_h = 16
    for r in range(0, height_px, plank_h):
        c = 0
        while c < width_px:
            w = int(rng.integers(60, 160))
            img[r : r + plank_h, c : c + w] = np.array([0.62, 0.46, 0.3]) * rng.uniform(0.7, 1.15)
            img[r : r + plank_h, c : c + 1] = (0.25, 0.18, 0.12)
            c += w
        img[r : r + 1] = (0.25, 0.18, 0.12)
    img *= rng.uniform(0.92, 1.08, (height_px, width_px, 1))
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def _textured(client: Any, mesh: dict[str, list], texture: NDArray[np.uint8]) -> int:
    """A static body of one textured mesh (vertices, indices, uvs, normals)."""
    vis = client.createVisualShape(client.GEOM_MESH, **mesh)
    body = client.createMultiBody(0, -1, vis)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "texture.tga"
        _write_tga(path, texture)
        tex = client.loadTexture(str(path))
    client.changeVisualShape(body, -1, textureUniqueId=tex)
    return int(body)


def _write_tga(path: Path, rgb: NDArray[np.uint8]) -> None:
    """An uncompressed 24-bit TGA (pybullet's loader reads it; it has no PPM reader)."""
    h, w, _ = rgb.shape
    header = struct.pack("<BBBHHBHHHHBB", 0, 0, 2, 0, 0, 0, 0, 0, w, h, 24, 0x20)
    path.write_bytes(header + np.ascontiguousarray(rgb[..., ::-1]).tobytes())


def equalise(grey: NDArray[np.float64]) -> NDArray[np.uint8]:
    """Histogram (brightness) equalisation to 0..255, as LIZARD's preprocessing (Sect. 6.2)."""
    flat = np.clip(grey, 0, 255).astype(np.uint8).ravel()
    cdf = np.cumsum(np.bincount(flat, minlength=256)).astype(np.float64)
    lo = cdf[cdf > 0][0]
    lut = np.clip(np.rint((cdf - lo) / max(cdf[-1] - lo, 1.0) * 255), 0, 255).astype(np.uint8)
    return lut[flat].reshape(grey.shape)


@dataclass(frozen=True, kw_only=True)
class Slip:
    """Actuation noise of the tracked base: relative standard deviations and drift."""

    forward: float = 0.06
    turn: float = 0.06
    drift_deg: float = 1.0


class Arena:
    """The testbed in a private pybullet client.

    Args:
        half_x_m, half_y_m: Half sizes of the walled floor.
        wall_height_m: Height of the panorama walls.
        camera_height_m: Height of LIZARD's camera.
        hfov_deg: Horizontal field of view of the camera.
        image_px: Image size (width, height); Sect. 6.2: 80 x 64.
        noise_gray: Pixel noise (grey levels) of each grab.
    """

    def __init__(
        self,
        *,
        half_x_m: float = 1.5,
        half_y_m: float = 1.1,
        wall_height_m: float = 0.8,
        camera_height_m: float = 0.08,
        hfov_deg: float = 60.0,
        image_px: tuple[int, int] = (80, 64),
        noise_gray: float = 2.0,
        seed: int = 7,
    ) -> None:
        if half_x_m <= 0.2 or half_y_m <= 0.2:
            raise ConfigError(
                "half_x_m", (half_x_m, half_y_m), "the arena must be larger than 0.4 m"
            )
        self.half = (float(half_x_m), float(half_y_m))
        self.camera_height_m = camera_height_m
        self.hfov_deg = hfov_deg
        self.image_px = image_px
        self.noise_gray = noise_gray
        self.client = direct_client()
        try:
            self._build(wall_height_m, seed)
        except BaseException:
            self.close()
            raise

    def _build(self, wall_height: float, seed: int) -> None:
        c = self.client
        hx, hy = self.half
        floor: dict[str, list[Any]] = {
            "vertices": [[-hx, -hy, 0.0], [hx, -hy, 0.0], [-hx, hy, 0.0], [hx, hy, 0.0]],
            "indices": [0, 1, 2, 1, 3, 2],
            "uvs": [[0, 1], [1, 1], [0, 0], [1, 0]],
            "normals": [[0, 0, 1]] * 4,
        }
        _textured(c, floor, floor_texture(seed=seed + 1))
        corners = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy), (-hx, -hy)]
        lengths = [np.hypot(b[0] - a[0], b[1] - a[1]) for a, b in itertools.pairwise(corners)]
        u = np.concatenate([[0.0], np.cumsum(lengths)]) / sum(lengths)
        walls: dict[str, list] = {"vertices": [], "indices": [], "uvs": [], "normals": []}
        for k, (a, b) in enumerate(itertools.pairwise(corners)):
            n = [-(b[1] - a[1]) / lengths[k], (b[0] - a[0]) / lengths[k], 0.0]  # inward
            base = len(walls["vertices"])
            for (px, py), uu in ((a, u[k]), (b, u[k + 1])):
                walls["vertices"] += [[px, py, 0.0], [px, py, wall_height]]
                walls["uvs"] += [[uu, 0.0], [uu, 1.0]]
                walls["normals"] += [n, n]
            walls["indices"] += [base, base + 1, base + 2, base + 1, base + 3, base + 2]
        self.walls = _textured(c, walls, panorama_texture(seed=seed))
        w, h = self.image_px
        vfov = 2 * np.degrees(np.arctan(np.tan(np.radians(self.hfov_deg / 2)) * h / w))
        self._proj = c.computeProjectionMatrixFOV(vfov, w / h, 0.01, 10.0)

    def inside(self, pose: Pose, margin_m: float = 0.06) -> bool:
        """Whether the robot (radius ``margin_m``) is within the walls."""
        hx, hy = self.half
        return abs(pose.x_m) <= hx - margin_m and abs(pose.y_m) <= hy - margin_m

    def grab(
        self, pose: Pose, rng: np.random.Generator | None = None, ambient: float = 0.7
    ) -> NDArray[np.uint8]:
        """One equalised grey image, shape (64, 80) uint8 (row 0 at the top)."""
        c = self.client
        a = np.radians(pose.heading_deg)
        eye = [pose.x_m + 0.06 * np.cos(a), pose.y_m + 0.06 * np.sin(a), self.camera_height_m]
        target = [eye[0] + np.cos(a), eye[1] + np.sin(a), self.camera_height_m]
        view = c.computeViewMatrix(eye, target, [0, 0, 1])
        w, h = self.image_px
        img = c.getCameraImage(
            w,
            h,
            view,
            self._proj,
            lightAmbientCoeff=ambient,
            lightDiffuseCoeff=0.35,
            shadow=0,
            renderer=c.ER_TINY_RENDERER,
        )[2]
        rgb = np.reshape(np.asarray(img, dtype=np.float64), (h, w, 4))[..., :3]
        grey = rgb @ np.array([0.299, 0.587, 0.114])
        if rng is not None and self.noise_gray > 0:
            grey = grey + rng.normal(0.0, self.noise_gray, grey.shape)
        return equalise(grey)

    @staticmethod
    def move(
        pose: Pose, motion: str, rng: np.random.Generator | None = None, slip: Slip | None = None
    ) -> Pose:
        """The pose after ``motion`` (``F``, ``L``, ``R``, ``S``), with slip when ``rng`` is given."""
        if motion not in MOTIONS:
            raise ConfigError("motion", motion, f"expected one of {sorted(MOTIONS)}")
        forward, turn = MOTIONS[motion]
        if rng is not None:
            s = slip or Slip()
            forward *= 1 + rng.normal(0.0, s.forward)
            turn = turn * (1 + rng.normal(0.0, s.turn)) + (
                rng.normal(0.0, s.drift_deg) if motion != "S" else 0.0
            )
        heading = pose.heading_deg + turn
        a = np.radians(heading)
        return Pose(pose.x_m + forward * np.cos(a), pose.y_m + forward * np.sin(a), heading)

    def close(self) -> None:
        """Disconnect the private client (idempotent)."""
        self.client.disconnect()

    def __enter__(self) -> Arena:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
