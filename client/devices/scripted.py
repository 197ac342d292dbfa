"""The scripted operator as a device: a :class:`ScriptedOperator`'s plan as stylus samples.

On the first read after the loop has shown it the arm's tool pose (:meth:`observe`), the device
plans from that pose and turns the tool path into stylus poses through the inverse of the loop's
mapping (:class:`~.inverse_mapping.MappingInverse`). Where the stylus would leave the device's
workspace it clutches, brings the stylus back towards the centre and re-engages. It plays one
sample per read (lockstep) or against the wall clock, and stops at the end unless ``hold_end``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np

from telesdm.client.devices.base import (
    BUTTON_CLUTCH,
    BUTTON_ENABLE,
    DeviceConfig,
    StylusDevice,
    StylusSample,
    matrix_to_quat,
    quat_to_matrix,
)
from telesdm.client.devices.inverse_mapping import MappingInverse
from telesdm.client.devices.operators import ScriptedOperator, ToolPath, minimum_jerk
from telesdm.client.devices.populations import PopulationOperator, profile_of
from telesdm.errors import ConfigError
from telesdm.kinematics import MappingConfig, StylusMapping
from telesdm.protocol.stylus_file import StylusRecording

if TYPE_CHECKING:
    from telesdm.protocol.scene import Scene

__all__ = [
    "MAX_STEP_S",
    "PROGRESS_M",
    "ScriptedConfig",
    "ScriptedDevice",
    "default_mapping_factory",
]

MAX_STEP_S = 0.05
"""Against the clock, one read advances the script by at most this much, seconds (a read that
comes late does not skip a stretch of the motion: the arm would cut it short)."""

PROGRESS_M = 0.001
"""A state whose tool is this much closer to the script's pose than any before is progress."""


@dataclass(frozen=True, kw_only=True)
class ScriptedConfig(DeviceConfig):
    """Settings of the scripted-operator device."""

    name: ClassVar[str] = "scripted"
    task: str = field(default="top_object", metadata={"help": "task to perform"})
    skill: Literal["skilled", "unskilled"] = field(
        default="skilled", metadata={"help": "skill profile"}
    )
    seed: int = field(default=0, metadata={"help": "run seed"})
    operator: str = field(default="A", metadata={"help": "subject name (personal style)"})
    population: str = field(
        default="",
        metadata={
            "help": "operator population of client/devices/populations.py (submovements,"
            " random_start, hesitant); empty: the scripted operators of --skill"
        },
    )
    realtime: bool = field(default=False, metadata={"help": "pace by the wall clock"})
    dt_s: float = field(default=0.01, metadata={"help": "time per sample (= per read)"})
    workspace_half_m: tuple[float, ...] = field(
        default=(0.08, 0.06, 0.06),
        metadata={"help": "half extents of the stylus workspace box, m (PHANToM Desktop)"},
    )
    clutch_margin_m: float = field(
        default=0.005, metadata={"help": "clutch this close to the workspace boundary"}
    )
    clutch_s: float = field(default=0.4, metadata={"help": "duration of one clutch stroke"})
    hold_end: bool = field(default=False, metadata={"help": "keep the last pose at the end"})
    follow_m: float = field(
        default=0.015,
        metadata={
            "help": "realtime: the script waits while the arm's tool is farther than this from"
            " the pose the script commands (0: the wall clock alone)"
        },
    )
    follow_states: int = field(
        default=100,
        metadata={"help": "... but no longer than this many states without the arm coming closer"},
    )

    def __post_init__(self) -> None:
        if self.follow_m < 0:
            raise ConfigError("follow_m", self.follow_m, "must be >= 0")
        if self.follow_states < 1:
            raise ConfigError("follow_states", self.follow_states, "must be >= 1")
        if self.population:
            profile_of(self.population)  # refuses an unknown one, naming the known ones


def default_mapping_factory() -> Any:
    """A fresh :class:`~telesdm.kinematics.StylusMapping` with its default configuration."""

    return StylusMapping(MappingConfig())


class ScriptedDevice(StylusDevice):
    """A :class:`StylusDevice` driven by a :class:`ScriptedOperator` (or, with
    ``config.population``, a :class:`~.populations.PopulationOperator`).

    Args:
        config: Device settings (task, skill or population, seed, operator name, clock).
        operator: An operator to use instead of one built from ``config``.
        mapping_factory: Builds a mapping configured like the teleop loop's (default:
            :func:`default_mapping_factory`); the teleop loop passes its own.
        scene: The scene the operator plans in: give the server's
            (``Scene.from_dict(link.info().scene)``); default :meth:`Scene.load`, the
            thesis scene. Ignored with ``operator``.
        clock_s: The clock a real-time device plays against, seconds (monotonic).

    Attributes:
        n_clutches: Clutch strokes in the current plan.
        waited_s: Against the clock: how long the script has waited for the arm, seconds.
        waits: Reads at which the script waited for the arm.
    """

    name: ClassVar[str] = "scripted"
    config_class: ClassVar[type[DeviceConfig]] = ScriptedConfig

    def __init__(
        self,
        config: DeviceConfig | None = None,
        operator: ScriptedOperator | PopulationOperator | None = None,
        mapping_factory: Callable[[], Any] | None = None,
        scene: Scene | None = None,
        clock_s: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(config)
        self._clock_s = clock_s
        self.cfg: ScriptedConfig = self.config  # type: ignore[assignment]
        self.operator = operator
        self.scene = scene
        self.mapping_factory = mapping_factory or default_mapping_factory
        self.path: ToolPath | None = None
        self.stylus: StylusRecording | None = None
        self.n_clutches = 0
        self.waited_s = 0.0
        self.waits = 0
        self._tool: tuple[np.ndarray, np.ndarray] | None = None
        self._tool_at: np.ndarray | None = None  # (n_samples, 3) the tool pose each commands, m
        self._i = 0
        self._t_script_s = 0.0  # against the clock: how far the script has played, s
        self._last_read_s: float | None = None
        self._closest_m = float("inf")  # the closest it came since it last followed, m
        self._no_progress = 0  # states since it last came closer (or followed)

    def observe(self, tool_pos: np.ndarray, tool_rot: np.ndarray) -> None:
        """Remember the arm's tool pose (every new state); the plan starts from the first one
        seen, and against the clock the script follows it."""
        self._tool = (np.asarray(tool_pos, float).copy(), np.asarray(tool_rot, float).copy())
        lag_m = self.lag_m
        if lag_m <= self.cfg.follow_m or lag_m < self._closest_m - PROGRESS_M:
            self._closest_m, self._no_progress = lag_m, 0
        else:
            self._no_progress += 1

    @property
    def tool_target(self) -> np.ndarray | None:
        """Where the script leads the arm's tool now: the tool position of the sample played
        last, world frame, shape (3,), m (``None`` before the plan or after its end)."""
        if self._tool_at is None or self._i >= len(self._tool_at):
            return None
        return self._tool_at[self._i]

    @property
    def lag_m(self) -> float:
        """How far the arm's tool (as last observed) is from :attr:`tool_target`, metres (0
        before the plan or after its end)."""
        target = self.tool_target
        if self._tool is None or target is None:
            return 0.0
        return float(np.linalg.norm(self._tool[0] - target))

    @property
    def waiting(self) -> bool:
        """Against the clock: whether the script waits for the arm now (it lags by more than
        ``follow_m`` and has come closer within the last ``follow_states`` states)."""
        cfg = self.cfg
        return (
            cfg.realtime
            and cfg.follow_m > 0
            and self.lag_m > cfg.follow_m
            and self._no_progress < cfg.follow_states
        )

    @property
    def finished(self) -> bool:
        """Whether the plan has been played to its end (``read`` returns ``None`` from now on,
        unless ``hold_end``)."""
        return self.stylus is not None and self._i >= len(self.stylus)

    def _connect(self) -> None:
        if self.operator is None and self.cfg.population:
            self.operator = PopulationOperator(
                self.cfg.task,
                self.cfg.population,
                self.cfg.seed,
                operator=self.cfg.operator,
                scene=self.scene,
            )
        elif self.operator is None:
            self.operator = ScriptedOperator(
                self.cfg.task,
                self.cfg.skill,
                self.cfg.seed,
                operator=self.cfg.operator,
                scene=self.scene,
            )
        self.path, self.stylus, self._i, self.n_clutches = None, None, 0, 0
        self._tool_at, self._closest_m, self._no_progress = None, np.inf, 0
        self.waited_s, self.waits = 0.0, 0

    def _read(self) -> StylusSample | None:
        if self.stylus is None:
            if self._tool is None:
                return None  # not seen the arm yet: nothing to plan from
            self.plan(*self._tool)
            self._t_script_s, self._last_read_s = 0.0, None
        rec = self.stylus
        assert rec is not None
        if self.cfg.realtime:
            elapsed = float(rec.t[0]) + self._advance(self._clock_s())
            self._i = max(int(np.searchsorted(rec.t, elapsed, side="right")) - 1, 0)
            if elapsed > float(rec.t[-1]) + self.cfg.dt_s:
                self._i = len(rec)
        i = self._i
        if i >= len(rec):
            if not self.cfg.hold_end:
                return None
            i = len(rec) - 1
        self._i += 0 if self.cfg.realtime else 1
        return StylusSample(
            t=float(rec.t[i]),
            pos=rec.pos[i].copy(),
            quat=rec.quat[i].copy(),
            buttons=int(rec.buttons[i]),
        )

    def _advance(self, now_s: float) -> float:
        """Against the clock: the script's time after a read at ``now_s`` (monotonic, s). It
        moves on by the time since the last read (at most :data:`MAX_STEP_S`) unless the
        script :attr:`waiting` for the arm."""
        step_s = 0.0 if self._last_read_s is None else min(now_s - self._last_read_s, MAX_STEP_S)
        self._last_read_s = now_s
        if self.waiting:
            self.waited_s += step_s
            self.waits += 1
        else:
            self._t_script_s += step_s
        return self._t_script_s

    def _send_feedback(self, force: np.ndarray) -> None:
        # A scripted hand is stiff: it does not yield to the force (the force is logged by
        # the teleop loop and the recording).
        self.last_force = force

    def _disconnect(self) -> None:
        self._i = 0

    def _workspace_half(self) -> np.ndarray:
        """Half extents of the stylus box: the mapping's workspace, else ``workspace_half_m``."""
        ws = getattr(getattr(self.mapping_factory(), "config", None), "workspace", None)
        if ws is not None and hasattr(ws, "size_m"):
            return 0.5 * np.asarray(ws.size_m, float)
        return np.asarray(self.cfg.workspace_half_m, float)

    # ---------------------------------------------------------------------------------------
    def plan(self, tool_pos: np.ndarray, tool_rot: np.ndarray) -> StylusRecording:
        """Plan from the tool pose and convert the tool path to stylus samples (with clutching)."""
        assert self.operator is not None
        cfg = self.cfg
        self.n_clutches = 0
        path = self.operator.plan(tool_pos, tool_rot, dt_s=cfg.dt_s)
        half = self._workspace_half() - cfg.clutch_margin_m
        s_rot0 = np.eye(3)
        inv = MappingInverse(
            self.mapping_factory, path.pos[0], quat_to_matrix(path.quat[0]), np.zeros(3), s_rot0
        )
        ts: list[float] = []
        tools: list[np.ndarray] = []  # the tool pose each sample commands (held while clutched)
        ps: list[np.ndarray] = []
        qs: list[np.ndarray] = []
        bs: list[int] = []
        shift = 0.0
        n_stroke = max(2, round(cfg.clutch_s / cfg.dt_s))
        for k in range(len(path.t)):
            sp = inv.stylus_pos_for(path.pos[k])
            if k > 0 and np.any(np.abs(sp) > half):
                # Clutch stroke: stylus back towards the centre, opposite to the motion so the
                # coming motion has room; the arm holds.
                last_p, last_q = ps[-1], qs[-1]
                ahead = inv.stylus_pos_for(path.pos[min(k + 50, len(path.t) - 1)]) - last_p
                goal = np.clip(-0.6 * half * np.sign(ahead) * (np.abs(ahead) > 1e-3), -half, half)
                goal = np.where(np.abs(ahead) > 1e-3, goal, last_p)
                # An idle axis that the stroke would leave outside (the slow tail of a motion
                # ending at the edge) clutches again at every sample, possibly to the end of
                # the plan: with a population it goes back to 0.6 of the way too. (The
                # scripted operators keep their strokes, so their recordings stay the same.)
                edge = (np.abs(ahead) <= 1e-3) & (np.abs(goal + sp - last_p) > half)
                edge &= bool(cfg.population)
                goal = np.where(edge, 0.6 * half * np.sign(last_p), goal)
                s = minimum_jerk(np.linspace(0.0, 1.0, n_stroke))
                for j in range(n_stroke):
                    shift += cfg.dt_s
                    ts.append(path.t[k - 1] + shift)
                    ps.append(last_p + s[j] * (goal - last_p))
                    qs.append(last_q)
                    bs.append(BUTTON_ENABLE | BUTTON_CLUTCH)
                    tools.append(path.pos[k - 1])
                # Re-engage where the stroke ended: that sample maps to the frozen tool pose.
                shift += cfg.dt_s
                ts.append(path.t[k - 1] + shift)
                ps.append(ps[-1])
                qs.append(last_q)
                bs.append(BUTTON_ENABLE)
                tools.append(path.pos[k - 1])
                inv = inv.reanchored(path.pos[k - 1], ps[-1])
                self.n_clutches += 1
                sp = inv.stylus_pos_for(path.pos[k])
            ts.append(float(path.t[k]) + shift)
            ps.append(sp)
            qs.append(matrix_to_quat(inv.stylus_rot_for(quat_to_matrix(path.quat[k]))))
            bs.append(BUTTON_ENABLE)
            tools.append(path.pos[k])
        self.path = path
        self._tool_at = np.asarray(tools)
        self._closest_m, self._no_progress = np.inf, 0
        self.stylus = StylusRecording(
            t=np.asarray(ts),
            pos=np.asarray(ps),
            quat=np.asarray(qs),
            buttons=np.asarray(bs),
            meta={**path.meta, "strategy": path.strategy, "seed": self.operator.seed},
        )
        return self.stylus
