"""Scripted operators: determinism, skill profiles, plans that end on the required side, and
stylus paths that reproduce the plan through the real mapping (with clutching)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from telesdm.client.assisted import FreshTouch
from telesdm.client.devices.operators import STRATEGIES, ScriptedOperator, minimum_jerk
from telesdm.client.devices.scripted import ScriptedConfig, ScriptedDevice
from telesdm.kinematics import MappingConfig, RobotModel, StylusMapping
from telesdm.protocol.scene import DEFAULT_SCENE, Scene

SCENE = Scene.load()
MODEL = RobotModel.pa10()
P0, R0 = MODEL.fk(MODEL.q_home)


def _plan(task: str, skill: str, seed: int, op: str = "A"):  # type: ignore[no-untyped-def]
    return ScriptedOperator(task, skill, seed, SCENE, operator=op).plan(P0, R0)  # type: ignore[arg-type]


def test_minimum_jerk_is_smooth_and_monotone() -> None:
    tau = np.linspace(0, 1, 101)
    s = minimum_jerk(tau)
    assert s[0] == 0 and s[-1] == 1 and np.all(np.diff(s) >= 0)
    v = np.gradient(s, tau)
    assert abs(v[0]) < 1e-2 and abs(v[-1]) < 1e-2 and v[50] == pytest.approx(1.875, rel=1e-2)


@pytest.mark.parametrize("skill", ["skilled", "unskilled"])
def test_same_seed_same_path_other_seed_other_path(skill: str) -> None:
    a, b, c = (
        _plan("top_object", skill, 3, "B"),
        _plan("top_object", skill, 3, "B"),
        _plan("top_object", skill, 4, "B"),
    )
    assert np.array_equal(a.pos, b.pos)
    assert a.pos.shape != c.pos.shape or not np.allclose(a.pos, c.pos)


@pytest.mark.parametrize("task", SCENE.task_names)
def test_plan_starts_at_the_tool_and_ends_past_the_required_side(task: str) -> None:
    point, direction = SCENE.touch_point(task)
    for skill, op in (("skilled", "A"), ("unskilled", "C")):
        path = _plan(task, skill, 1, op)
        assert np.allclose(path.pos[0], P0, atol=1e-9)
        # The final approach runs along the side's normal, into the object.
        end = path.pos[-1]
        assert np.dot(end - point, direction) > 0.0
        assert np.linalg.norm(np.cross(end - point, direction)) < 0.005
        assert path.t_contact < path.t[-1]


def test_skilled_is_consistent_unskilled_varies() -> None:
    """Across runs the skilled operator's paths spread far less than the unskilled ones'."""

    def spread(skill: str, op: str) -> float:
        paths = [_plan("middle_object_1a", skill, s, op) for s in range(8)]
        n = min(len(p.t) for p in paths)
        idx = [np.linspace(0, len(p.t) - 1, 60).astype(int) for p in paths]
        pts = np.stack([p.pos[i] for p, i in zip(paths, idx, strict=True)])  # (runs, 60, 3)
        assert n > 0
        return float(pts.std(axis=0).mean())

    skilled, unskilled = spread("skilled", "A"), spread("unskilled", "B")
    assert skilled < 0.5 * unskilled, (skilled, unskilled)
    durations = {round(_plan("bottom_object", "unskilled", s, "D").t[-1], 1) for s in range(6)}
    assert len(durations) > 3  # uneven speed, pauses


def test_unskilled_operators_use_several_strategies() -> None:
    used = {
        _plan(t, "unskilled", s, op).strategy
        for t in SCENE.task_names
        for s in range(5)
        for op in "BCDE"
    }
    assert used == set(STRATEGIES)


def test_tremor_only_for_unskilled() -> None:
    def high_freq(path) -> float:  # type: ignore[no-untyped-def]
        d2 = np.diff(path.pos, 2, axis=0)
        return float(np.abs(d2).mean())

    assert high_freq(_plan("top_object", "unskilled", 0, "C")) > 3 * high_freq(
        _plan("top_object", "skilled", 0)
    )


@pytest.mark.parametrize(
    "task,skill,op", [("bottom_object", "unskilled", "B"), ("top_object", "skilled", "A")]
)
def test_stylus_path_reproduces_the_plan_through_the_mapping(
    task: str, skill: str, op: str
) -> None:
    """Run the device's stylus samples through a fresh StylusMapping, as the teleop loop does:
    the tool poses equal the plan (clutch strokes hold it), and the stylus stays in its box."""
    dev = ScriptedDevice(ScriptedConfig(task=task, skill=skill, operator=op, seed=2))  # type: ignore[arg-type]
    dev.connect()
    dev.observe(P0, R0)
    first = dev.read()
    assert first is not None
    rec, path = dev.stylus, dev.path
    assert rec is not None and path is not None
    cfg = MappingConfig()
    assert np.all(np.abs(rec.pos) <= 0.5 * np.asarray(cfg.workspace.size_m) + 1e-9)
    assert dev.n_clutches >= 1  # a long move does not fit the PHANToM's box without indexing
    mapping = StylusMapping(cfg)
    mapping.reset(P0, R0, rec.pos[0], rec.quat[0])
    tool = []
    for i in range(len(rec)):
        p, _ = mapping.map(rec.pos[i], rec.quat[i], bool(rec.buttons[i] == 1))
        if rec.buttons[i] == 1 and not (i > 0 and rec.buttons[i - 1] != 1):
            tool.append(p)
    tool_arr = np.asarray(tool)
    assert tool_arr.shape == path.pos.shape
    assert np.abs(tool_arr - path.pos).max() < 1e-6


def _moved_scene(tmp_path: Path) -> tuple[Path, Scene]:
    """The thesis scene with the top object 12 cm to the left."""
    text = DEFAULT_SCENE.read_text()
    old = "center = [0.60, 0.0, 0.85]"
    assert text.count(old) == 1
    path = tmp_path / "moved.toml"
    path.write_text(text.replace(old, "center = [0.60, 0.12, 0.85]"))
    return path, Scene.load(path)


def test_the_scripted_device_plans_in_the_scene_it_is_given(tmp_path: Path) -> None:
    _, moved = _moved_scene(tmp_path)
    dev = ScriptedDevice(ScriptedConfig(task="top_object"), scene=moved)
    with dev:
        dev.observe(P0, R0)
        assert dev.read() is not None
    assert dev.path is not None
    end = dev.path.pos[-1]
    point, direction = moved.touch_point("top_object")
    assert np.linalg.norm(np.cross(end - point, direction)) < 0.005  # at the moved object
    assert abs(end[1] - SCENE.touch_point("top_object")[0][1]) > 0.1  # not at the default


def test_telesdm_operator_plans_in_the_servers_scene(tmp_path: Path) -> None:
    """``telesdm operator`` against ``telesdm server --scene moved.toml`` touches the task."""
    from telesdm.commands.operator import OperatorConfig, main
    from telesdm.protocol.bus import BusConfig
    from tests.support import free_port
    from tests.support.client import robot

    path, _ = _moved_scene(tmp_path)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with robot(lockstep=True, bus=BusConfig(listen=(endpoint,)), scene=path, watchdog_ms=1e6):
        cfg = OperatorConfig(
            bus=BusConfig(connect=(endpoint,)), task="top_object", lockstep=True, timeout_s=60
        )
        assert main(cfg) == 0


def test_telesdm_operator_checks_the_task_before_it_connects(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An unknown task in a replay file: a ConfigError, and the device never connected."""
    from telesdm.commands import operator as operator_cli
    from telesdm.errors import ConfigError
    from telesdm.protocol.bus import BusConfig
    from telesdm.protocol.stylus_file import save_stylus
    from tests.support import free_port
    from tests.support.client import robot, still_recording

    file = tmp_path / "run.npz"
    save_stylus(file, still_recording(5, task="nosuch"))
    made: list[object] = []
    real = operator_cli.make_device

    def spy(*args: object, **kwargs: object) -> object:
        made.append(real(*args, **kwargs))  # type: ignore[arg-type]
        return made[-1]

    monkeypatch.setattr(operator_cli, "make_device", spy)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with robot(lockstep=True, bus=BusConfig(listen=(endpoint,))):
        cfg = operator_cli.OperatorConfig(
            bus=BusConfig(connect=(endpoint,)), device="replay", file=file, lockstep=True
        )
        with pytest.raises(ConfigError, match="nosuch"):
            operator_cli.main(cfg)
    assert not made  # refused before any device was made (none left connected)


def test_a_touch_left_over_from_the_run_before_does_not_count() -> None:
    scene = Scene.load()
    task = scene.task_names[0]
    spec = scene.task(task)
    at = SimpleNamespace(touched=spec.object, side=spec.side)
    away = SimpleNamespace(touched="", side="")
    done = FreshTouch(scene, task)
    assert not done(at) and not done(at)  # the run starts on the object: not done by it
    assert not done(away)
    assert done(at)  # it left and touched again
    fresh = FreshTouch(scene, task)
    assert not fresh(None) and not fresh(away) and fresh(at)
    assert not FreshTouch(scene, "")(at)  # no task: never done
