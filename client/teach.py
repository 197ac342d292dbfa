"""Teaching from the viewer: record a demonstration, label it, save it for the intention service.

:class:`DemoRecorder` samples the arm state (and the driving stylus) at ``rate_hz`` while
recording; :meth:`DemoRecorder.save` turns the samples into a
:class:`~telesdm.protocol.dataset.Trajectory` labelled with a task -- one of the scene's, or the
name of a new task ("teach a new task") -- and appends it to the demonstrations data set
(:func:`~telesdm.protocol.dataset.default_demo_dir`, ``<cache>/demonstrations``; same format as
``telesdm record``'s). That directory is the hand-over to the intention service: it learns
every trajectory listed in its ``index.json`` that it has not learnt yet (``operator`` is
``"viewer"``, ``meta.source`` is ``"viewer"``).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from telesdm.protocol import ArmState
from telesdm.protocol.dataset import Trajectory, default_demo_dir, save_demonstration

__all__ = ["DemoRecorder"]


class DemoRecorder:
    """Collects states while recording; saves labelled demonstrations.

    Args:
        directory: Demonstrations data set directory (default :func:`default_demo_dir`).
        rate_hz: Sampling rate, Hz (the thesis recorded at 6-10 Hz).
    """

    def __init__(self, directory: str | Path | None = None, rate_hz: float = 10.0) -> None:
        self.directory = Path(directory) if directory is not None else default_demo_dir()
        self.rate_hz = rate_hz
        self._lock = threading.Lock()
        self._rows: list[tuple[float, ArmState, tuple[np.ndarray, np.ndarray] | None]] = []
        self._t0 = 0.0
        self._last = -1.0
        self.recording = False
        self.saved: list[Path] = []

    def start(self) -> None:
        """Start a new recording (drops an unsaved one)."""
        with self._lock:
            self._rows, self._t0, self._last = [], time.monotonic(), -1.0
            self.recording = True

    def stop(self) -> int:
        """Stop recording; returns the number of samples."""
        with self._lock:
            self.recording = False
            return len(self._rows)

    def add(self, state: ArmState, stylus: tuple[np.ndarray, np.ndarray] | None) -> None:
        """Offer a state (called by the viewer at its refresh rate; sampled at ``rate_hz``).

        Args:
            state: The latest arm state; one the recording already has (same ``seq``) is
                skipped.
            stylus: The driving device's stylus pose ``(pos (3,), quat (4,))``, or ``None``
                (recorded as the origin and the identity).
        """
        if not self.recording:
            return
        t = time.monotonic() - self._t0
        with self._lock:
            if self._last >= 0 and t - self._last < 1.0 / self.rate_hz:
                return
            if self._rows and self._rows[-1][1].seq == state.seq:
                return  # no new state (a paused server): no frozen copy of the last one
            self._last = t
            self._rows.append((t, state, stylus))

    @property
    def n_samples(self) -> int:
        """Samples recorded so far."""
        return len(self._rows)

    def trajectory(self, label: str, success: bool | None = None) -> Trajectory:
        """The recording as a :class:`Trajectory` labelled ``label``.

        Raises:
            ValueError: If fewer than two samples were recorded.
        """
        with self._lock:
            rows = list(self._rows)
        if len(rows) < 2:
            raise ValueError(f"a demonstration needs >= 2 samples, have {len(rows)}")
        sts = [r[1] for r in rows]
        pose = [r[2] if r[2] is not None else (np.zeros(3), np.array([1.0, 0, 0, 0])) for r in rows]
        touched = np.asarray([s.touched for s in sts]).astype(str)
        side = np.asarray([s.side for s in sts]).astype(str)
        return Trajectory(
            t=np.asarray([r[0] for r in rows]),
            q=np.asarray([s.q for s in sts]),
            dq=np.asarray([s.dq for s in sts]),
            q_cmd=np.asarray([s.q_cmd for s in sts]),
            tool_pos=np.asarray([s.tool_pos for s in sts]),
            tool_quat=np.asarray([s.tool_quat for s in sts]),
            stylus_pos=np.asarray([p[0] for p in pose]),
            stylus_quat=np.asarray([p[1] for p in pose]),
            force=np.asarray([s.force for s in sts]),
            touched=touched,
            side=side,
            task=label,
            operator="viewer",
            skill="",
            success=bool(success) if success is not None else bool((touched != "").any()),
            rate_hz=self.rate_hz,
            meta={"source": "viewer"},
        )

    def save(self, label: str, success: bool | None = None) -> Path:
        """Save the recording labelled ``label`` into the demonstrations data set."""
        traj = self.trajectory(label, success)
        path = save_demonstration(traj, self.directory)
        self.saved.append(path)
        return path
