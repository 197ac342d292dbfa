"""The task scene: fixtures, touchable objects, the five touch tasks and their approach sides.

The scene is data (``protocol/data/scene.toml``, or any file of that layout as ``--scene``),
served in the ``info`` reply as :meth:`Scene.to_dict`. World = robot base frame: x forward,
y left, z up, metres.

Example:
    >>> Scene.load().task("bottom_object").side
    'top'
"""

from __future__ import annotations

import importlib.resources
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from telesdm.config import load_toml
from telesdm.errors import ConfigError

__all__ = ["DEFAULT_SCENE", "Fixture", "Scene", "SceneObject", "Task"]

DEFAULT_SCENE = importlib.resources.files("telesdm.protocol") / "data" / "scene.toml"


@dataclass(frozen=True, kw_only=True)
class Fixture:
    """A static box (a table): centre and full size in metres."""

    name: str
    shape: str
    center: tuple[float, float, float]
    size: tuple[float, float, float]
    rgba: tuple[float, float, float, float] = (0.5, 0.5, 0.5, 1.0)


@dataclass(frozen=True, kw_only=True)
class SceneObject:
    """A touchable sphere: centre and radius in metres."""

    name: str
    shape: str
    center: tuple[float, float, float]
    radius: float
    rgba: tuple[float, float, float, float] = (0.8, 0.2, 0.2, 1.0)


@dataclass(frozen=True, kw_only=True)
class Task:
    """Touch ``object`` from ``side`` (a key of :attr:`Scene.sides`)."""

    name: str
    object: str
    side: str
    description: str = ""


@dataclass(frozen=True, kw_only=True)
class Scene:
    """The whole task scene. Build with :meth:`load` or :meth:`from_dict`."""

    name: str
    floor_z: float
    sides: dict[str, tuple[float, float, float]]
    fixtures: tuple[Fixture, ...]
    objects: tuple[SceneObject, ...]
    tasks: tuple[Task, ...]
    side_tolerance_deg: float = field(default=50.0)

    def __post_init__(self) -> None:
        names = {o.name for o in self.objects}
        for task in self.tasks:
            if task.object not in names:
                raise ConfigError(
                    f"tasks.{task.name}.object",
                    task.object,
                    f"no such object; have {sorted(names)}",
                )
            if task.side not in self.sides:
                raise ConfigError(
                    f"tasks.{task.name}.side", task.side, f"unknown side; have {sorted(self.sides)}"
                )
        if len({t.name for t in self.tasks}) != len(self.tasks):
            raise ConfigError("tasks", [t.name for t in self.tasks], "task names must be unique")

    @classmethod
    def load(cls, path: str | Path | None = None) -> Scene:
        """Load a scene TOML file (default: the thesis' scene shipped with the package)."""
        if path is None:
            with importlib.resources.as_file(DEFAULT_SCENE) as p:
                return cls.from_dict(load_toml(p))
        try:
            return cls.from_dict(load_toml(path))
        except ConfigError as exc:  # load_toml names the field "config": here it is the scene
            if exc.field == "config":
                raise ConfigError("scene", exc.value, exc.reason) from exc
            if exc.field == "scene":  # from_dict: name the file, then what is wrong in it
                raise ConfigError("scene", str(path), f"{exc.reason}: {exc.value!r}") from exc
            raise

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scene:
        """Build from the mapping layout of ``scene.toml`` (also :meth:`to_dict`'s output)."""
        try:
            sides = {k: _unit(k, v) for k, v in data["sides"].items()}
            return cls(
                name=str(data.get("name", "scene")),
                floor_z=float(data["floor_z"]),
                sides=sides,
                fixtures=tuple(Fixture(**_tuples(f)) for f in data.get("fixtures", [])),
                objects=tuple(SceneObject(**_tuples(o)) for o in data["objects"]),
                tasks=tuple(Task(**t) for t in data["tasks"]),
                side_tolerance_deg=float(data.get("side_tolerance_deg", 50.0)),
            )
        except KeyError as exc:
            raise ConfigError("scene", exc.args[0], "missing key") from exc
        except TypeError as exc:
            raise ConfigError("scene", data.get("name"), str(exc)) from exc

    def to_dict(self) -> dict[str, Any]:
        """The mapping layout of ``scene.toml``; what the ``info`` queryable serves."""
        out = asdict(self)
        out["sides"] = {k: list(v) for k, v in self.sides.items()}
        return out

    @property
    def task_names(self) -> list[str]:
        """Task names in file order."""
        return [t.name for t in self.tasks]

    def task(self, name: str) -> Task:
        """The task called ``name``; raises ``ConfigError`` naming the known tasks."""
        for t in self.tasks:
            if t.name == name:
                return t
        raise ConfigError("task", name, f"unknown task; choose from {self.task_names}")

    def object(self, name: str) -> SceneObject:
        """The object called ``name``."""
        for o in self.objects:
            if o.name == name:
                return o
        raise ConfigError("object", name, f"unknown object; have {[o.name for o in self.objects]}")

    def side_direction(self, side: str) -> np.ndarray:
        """Unit vector from an object's centre towards a tool approaching from ``side``."""
        return np.asarray(self.sides[side], dtype=float)

    def touch_point(self, task: str | Task) -> tuple[np.ndarray, np.ndarray]:
        """Where the tool tip touches for ``task``, and the approach direction (tool pointing).

        Returns:
            ``(point, direction)``: the point on the object's surface (3,), metres, and the unit
            vector the tool points along when touching (into the object), (3,).
        """
        t = self.task(task) if isinstance(task, str) else task
        obj = self.object(t.object)
        n = self.side_direction(t.side)
        return np.asarray(obj.center) + obj.radius * n, -n

    def classify_side(self, obj: str, point: np.ndarray) -> str:
        """Name the side of ``obj`` that a contact at world ``point`` lies on, or ``""``.

        The side is the one whose direction is closest to the contact's direction from the
        object's centre, if within :attr:`side_tolerance_deg`.
        """
        o = self.object(obj)
        v = np.asarray(point, dtype=float) - np.asarray(o.center)
        norm = float(np.linalg.norm(v))
        if norm < 1e-9:
            return ""
        v /= norm
        best, best_cos = "", np.cos(np.radians(self.side_tolerance_deg))
        for name, d in self.sides.items():
            c = float(np.dot(v, d))
            if c >= best_cos:
                best, best_cos = name, c
        return best

    def task_done(self, task: str, touched: str, side: str) -> bool:
        """Whether a contact with ``touched`` from ``side`` completes ``task``."""
        t = self.task(task)
        return touched == t.object and side == t.side


def _unit(name: str, v: Any) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.isfinite(a).all() or np.linalg.norm(a) < 1e-9:
        raise ConfigError(f"sides.{name}", v, "expected a non-zero 3-vector")
    a = a / np.linalg.norm(a)
    return (float(a[0]), float(a[1]), float(a[2]))


def _tuples(d: dict[str, Any]) -> dict[str, Any]:
    return {k: tuple(float(x) for x in v) if isinstance(v, list) else v for k, v in d.items()}
