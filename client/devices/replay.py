"""Replay a stylus file (:mod:`telesdm.protocol.stylus_file`) as if an operator moved the stylus.

``realtime=True`` plays the file against the wall clock from the first
:meth:`~ReplayDevice.read` on (the time spent connecting, waiting for the server and the lease
is not skipped); ``realtime=False`` advances ``step_s`` per read (the lockstep recording, the
tests). After the last sample the device returns ``None`` -- it has stopped, so the loop stops
commanding and the watchdog holds the arm -- unless ``loop=True``.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np

from telesdm.client.devices.base import DeviceConfig, StylusDevice, StylusSample
from telesdm.errors import ConfigError
from telesdm.protocol.stylus_file import StylusRecording, load_stylus

__all__ = ["ReplayConfig", "ReplayDevice"]


@dataclass(frozen=True, kw_only=True)
class ReplayConfig(DeviceConfig):
    """Settings of the replay device."""

    name: ClassVar[str] = "replay"
    file: Path | None = field(default=None, metadata={"help": "stylus .npz file to replay"})
    realtime: bool = field(default=True, metadata={"help": "pace by the wall clock"})
    step_s: float = field(default=0.01, metadata={"help": "file time per read when not realtime"})
    speed: float = field(default=1.0, metadata={"help": "playback speed factor"})
    loop: bool = field(default=False, metadata={"help": "start again at the end"})

    def __post_init__(self) -> None:
        if self.step_s <= 0 or self.speed <= 0:
            raise ConfigError("replay", (self.step_s, self.speed), "step_s and speed must be > 0")


class ReplayDevice(StylusDevice):
    """A :class:`StylusDevice` that plays back a :class:`StylusRecording`.

    Args:
        config: Replay settings; ``config.file`` is loaded on :meth:`connect`.
        recording: A recording to play instead of a file.
    """

    name: ClassVar[str] = "replay"
    config_class: ClassVar[type[DeviceConfig]] = ReplayConfig

    def __init__(
        self, config: DeviceConfig | None = None, recording: StylusRecording | None = None
    ) -> None:
        super().__init__(config)
        self.cfg: ReplayConfig = self.config  # type: ignore[assignment]
        self.recording = recording
        self._t0: float | None = None
        self._n_reads = 0
        self.feedback: deque[np.ndarray] = deque(maxlen=10_000)
        """The most recent forces sent back (a file cannot render them; tests inspect them)."""

    def _connect(self) -> None:
        if self.recording is None:
            if self.cfg.file is None:
                raise ConfigError("replay.file", None, "give a stylus .npz file")
            self.recording = load_stylus(self.cfg.file)
        self._t0 = None  # the clock starts at the first read, not at connect
        self._n_reads = 0

    def _now(self) -> float:
        assert self.recording is not None
        if self.cfg.realtime:
            if self._t0 is None:
                self._t0 = time.monotonic()
            return float(self.recording.t[0]) + (time.monotonic() - self._t0) * self.cfg.speed
        now = float(self.recording.t[0]) + self._n_reads * self.cfg.step_s * self.cfg.speed
        self._n_reads += 1
        return now

    def _read(self) -> StylusSample | None:
        rec = self.recording
        assert rec is not None
        now = self._now()
        t_end = float(rec.t[-1])
        if now > t_end + 1e-9:
            if not self.cfg.loop:
                return None
            span = t_end - float(rec.t[0]) or 1.0
            now = float(rec.t[0]) + (now - float(rec.t[0])) % span
        i = int(np.searchsorted(rec.t, now + 1e-9, side="right")) - 1
        i = max(0, min(i, len(rec) - 1))
        return StylusSample(
            t=now, pos=rec.pos[i].copy(), quat=rec.quat[i].copy(), buttons=int(rec.buttons[i])
        )

    def _send_feedback(self, force: np.ndarray) -> None:
        self.feedback.append(force)

    def _disconnect(self) -> None:
        self._n_reads = 0
        self._t0 = None
