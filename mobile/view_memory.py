"""The SDM of view-sequence navigation (Sect. 6.2, 6.4): Eq. 6.1 records in three modes.

``x_i = <im_i, seq_id, i, timestamp, motion>`` is stored as reals (``"arithmetic"``, Euclidean),
as 8-bit natural binary per pixel (``"bitwise"``, Hamming, 41064 bits) or as 17 grey levels in
a 16-bit sum code per pixel (``"sum"``, 82024 bits); the 13 bytes after the image are natural
binary. Reads address the memory with the image alone (a partial cue). The access radius is
20 % above the noise level, the mean distance between three images of one place; ``copies`` is
F, the hard locations each record is written to (Tables 6.1 and 6.2: 1 and 5).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from telesdm.errors import ConfigError
from telesdm.memory.encoders import Encoder, Field
from telesdm.memory.sdm import SDM
from telesdm.memory.spaces import BinarySpace, RealSpace

__all__ = ["MODES", "Recall", "Record", "ViewSequenceMemory"]

Mode = Literal["arithmetic", "bitwise", "sum"]
MODES: tuple[Mode, ...] = ("arithmetic", "bitwise", "sum")
U32 = 2**32 - 1
OVERHEAD = Encoder(
    [
        Field("seq_id", 0, U32, levels=2**32),
        Field("i", 0, U32, levels=2**32),
        Field("timestamp", 0, U32, levels=2**32),
        Field("motion", 0, 255, levels=256),
    ],
    code="binary",
)
"""The 13 bytes of Eq. 6.1 after the image."""


@dataclass(frozen=True)
class Record:
    """One Eq. 6.1 vector: the image, its sequence and index, when, and the motion that
    followed. ``image`` is grey, shape (rows, cols) uint8."""

    image: NDArray[np.uint8]
    seq_id: int
    i: int
    timestamp: int
    motion: str


@dataclass(frozen=True)
class Recall:
    """What a read returned: the record's index and motion, its image (for the alignment),
    and the distances from the cue to the closest, second-closest and all hard locations."""

    i: int
    motion: str
    image: NDArray[np.float64]
    closest: float
    second: float
    mean: float


class ViewSequenceMemory:
    """Eq. 6.1 records in an SDM (see the module docstring).

    Args:
        image_shape: (rows, cols) of the images.
        mode: ``"arithmetic"``, ``"bitwise"`` or ``"sum"``.
        copies: F: hard locations per record.
        motions: The motion characters a read may return.
        seed: Seed of the memory.
    """

    def __init__(
        self,
        image_shape: tuple[int, int],
        *,
        mode: Mode = "arithmetic",
        copies: int = 1,
        motions: str = "FLRS",
        seed: int = 0,
    ) -> None:
        if mode not in MODES:
            raise ConfigError("mode", mode, f"expected one of {list(MODES)}")
        if copies < 1:
            raise ConfigError("copies", copies, "must be >= 1")
        self.image_shape = tuple(image_shape)
        self.mode: Mode = mode
        self.copies = int(copies)
        self.motions = motions
        self.seed = int(seed)
        self.n_pixels = int(np.prod(image_shape))
        levels = 17 if mode == "sum" else 256
        self.pixels = Encoder(
            [Field("pixel", 0, 255, levels=levels)], code="sum" if mode == "sum" else "binary"
        )
        self.pixel_bits = self.pixels.n_bits  # per pixel: 8 or 16
        self.sdm: SDM | None = None
        self.noise_level_: float | None = None

    # -- vectors ------------------------------------------------------------------------------
    @property
    def n_bits(self) -> int:
        """Length of a record in bits (the thesis' 'vector bits': pixels as bytes in the
        arithmetic mode)."""
        return self.n_pixels * self.pixel_bits + OVERHEAD.n_bits

    @property
    def width(self) -> int:
        """Width of an address: reals in the arithmetic mode, bits otherwise."""
        return self.n_pixels + OVERHEAD.n_fields if self.mode == "arithmetic" else self.n_bits

    def vector(
        self, image: NDArray, seq_id: int = 0, i: int = 0, timestamp: int = 0, motion: str = "S"
    ) -> NDArray:
        """The Eq. 6.1 vector of an image and its fields (reals or bits)."""
        img = np.asarray(image)
        if img.shape != self.image_shape:
            raise ConfigError("image", img.shape, f"expected shape {self.image_shape}")
        fields = np.array([seq_id, i, timestamp, ord(motion)], dtype=np.float64)
        if self.mode == "arithmetic":
            return np.concatenate([img.ravel().astype(np.float64), fields])
        bits = self.pixels.encode_many(img.reshape(-1, 1).astype(np.float64)).ravel()
        return np.concatenate([bits, OVERHEAD.encode(fields)])

    def cue_weights(self) -> NDArray[np.float64]:
        """1 on the image, 0 on seq_id, i, timestamp and motion (addressing by image only)."""
        w = np.zeros(self.width)
        w[: self.width - (OVERHEAD.n_fields if self.mode == "arithmetic" else OVERHEAD.n_bits)] = (
            1.0
        )
        return w

    def _decode(self, content: NDArray) -> tuple[int, str, NDArray[np.float64]]:
        if self.mode == "arithmetic":
            image = content[: self.n_pixels]
            i, code = content[self.n_pixels + 1], content[self.n_pixels + 3]
        else:
            pix = content[: self.n_pixels * self.pixel_bits].reshape(self.n_pixels, self.pixel_bits)
            step = 255.0 / (self.pixels.fields[0].levels - 1)
            if self.mode == "sum":
                image = pix.sum(axis=1) * step  # the number of ones is the level
            else:
                image = pix.astype(np.float64) @ (2.0 ** np.arange(self.pixel_bits - 1, -1, -1))
            _, i, _, code = OVERHEAD.decode(content[self.n_pixels * self.pixel_bits :])
        motion = min(self.motions, key=lambda m: abs(ord(m) - float(code)))
        return (
            round(float(i)),
            motion,
            np.asarray(image, dtype=np.float64).reshape(self.image_shape),
        )

    # -- the noise level and the memory ---------------------------------------------------------
    def noise_level(self, images: Sequence[NDArray]) -> float:
        """Mean distance between the images' vectors (three grabs at one place, Sect. 6.2)."""
        if len(images) < 2:
            raise ConfigError("images", len(images), "need at least two images of one place")
        w = self.cue_weights()
        vecs = [self.vector(im) for im in images]
        d = []
        for a, b in itertools.combinations(vecs, 2):
            diff = np.abs(a.astype(np.float64) - b)
            d.append(
                float(np.sqrt(np.dot(w, diff**2)) if self.mode == "arithmetic" else np.dot(w, diff))
            )
        return float(np.mean(d))

    def fit(
        self, records: Sequence[Record], noise_images: Sequence[NDArray], *, margin: float = 0.2
    ) -> ViewSequenceMemory:
        """Set the radius to ``(1 + margin)`` times the noise level and store ``records``."""
        self.noise_level_ = self.noise_level(noise_images)
        self.radius_ = (1.0 + margin) * self.noise_level_
        space = RealSpace(self.width) if self.mode == "arithmetic" else BinarySpace(self.width)
        self.sdm = SDM(
            space,
            storage="real" if self.mode == "arithmetic" else "bit",
            radius=self.radius_,
            k_active=self.copies,
            min_active=self.copies,
            max_locations=100_000,
            weights=self.cue_weights(),
            seed=self.seed,
        )
        for r in records:
            x = self.vector(r.image, r.seq_id, r.i, r.timestamp, r.motion)
            self.sdm.write(x, x)
        self.n_records_ = len(records)
        return self

    def recall(self, image: NDArray) -> Recall:
        """Address the memory with ``image`` alone; decode the record it returns."""
        if self.sdm is None:
            raise ConfigError("memory", "empty", "call fit(records, noise_images) first")
        x = self.vector(image)
        w = self.cue_weights()
        content = self.sdm.read(x, weights=w)
        closest, second, mean = self.sdm.distance_profile(x, weights=w)
        assert content is not None  # fallback="nearest": a non-empty memory always answers
        i, motion, stored = self._decode(np.asarray(content))
        return Recall(i, motion, stored, closest, second, mean)
