"""Operator populations (client/devices/populations.py): they touch their object from the required
side through the real pipeline, and they differ in kind from the scripted operators of
client/devices/operators.py in properties one can measure on their paths."""

from __future__ import annotations

import doctest
from pathlib import Path

import numpy as np
import pytest

import telesdm.client.devices.populations as populations_module
from telesdm.client.devices.operators import ScriptedOperator
from telesdm.client.devices.populations import (
    POPULATIONS,
    PopulationOperator,
    start_joints,
    sub_movement_count,
)
from telesdm.client.devices.scripted import ScriptedConfig
from telesdm.errors import ConfigError
from telesdm.kinematics import RobotModel
from telesdm.protocol.scene import Scene
from telesdm.recording import generate_dataset

SCENE = Scene.load()
MODEL = RobotModel.pa10()
P0, R0 = MODEL.fk(MODEL.q_home)


def _peak_speed(path, until_s: float) -> float:  # type: ignore[no-untyped-def]
    speed = np.linalg.norm(np.gradient(path.pos, path.dt_s, axis=0), axis=1)
    return float(speed[path.t < until_s].max())


def _heading_deg(path, task: str) -> float:  # type: ignore[no-untyped-def]
    """Angle between where the tool has gone after a quarter of the way and the target."""
    point, direction = SCENE.touch_point(task)
    target = point - 0.13 * direction
    walked = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path.pos, axis=0), axis=1))])
    k = int(np.searchsorted(walked, 0.25 * np.linalg.norm(target - path.pos[0])))
    a, b = path.pos[k] - path.pos[0], target - path.pos[0]
    return float(np.degrees(np.arccos(a @ b / np.linalg.norm(a) / np.linalg.norm(b))))


def test_docstring_examples_run() -> None:
    failures, tests = doctest.testmod(populations_module, extraglobs={"np": np})
    assert tests > 0 and failures == 0


@pytest.mark.parametrize("population", sorted(POPULATIONS))
def test_plans_are_seeded_and_end_past_the_required_side(population: str) -> None:
    for task in SCENE.task_names:
        a = PopulationOperator(task, population, 2, SCENE, operator="X1").plan(P0, R0)
        b = PopulationOperator(task, population, 2, SCENE, operator="X1").plan(P0, R0)
        c = PopulationOperator(task, population, 3, SCENE, operator="X1").plan(P0, R0)
        assert np.array_equal(a.pos, b.pos)
        assert a.pos.shape != c.pos.shape or not np.allclose(a.pos, c.pos)
        point, direction = SCENE.touch_point(task)
        assert np.allclose(a.pos[0], P0, atol=1e-9)
        end = a.pos[-1]
        assert np.dot(end - point, direction) > 0.0  # past the surface, along the approach
        assert np.linalg.norm(np.cross(end - point, direction)) < 1e-6
        assert a.t_contact < a.t[-1]


def test_an_unknown_population_is_refused_with_the_known_ones() -> None:
    with pytest.raises(ConfigError, match=r"population.*hesitant"):
        ScriptedConfig(population="lazy")
    with pytest.raises(ConfigError, match="population"):
        PopulationOperator("top_object", "lazy")


def test_sub_movement_durations_follow_fitts_law_unlike_the_scripted_operators() -> None:
    """Fitts' law: a longer reach takes longer, but less than in proportion, so its peak speed
    is higher. The scripted operators move at one speed whatever the distance."""
    near, far = np.array([0.45, -0.28, 0.15]), np.array([0.45, 0.5, 0.7])

    def ratio(make) -> float:  # type: ignore[no-untyped-def]
        peaks = {
            name: np.mean([_peak_speed(make(s).plan(start, R0), 3.0) for s in range(6)])
            for name, start in (("near", near), ("far", far))
        }
        return float(peaks["far"] / peaks["near"])

    pop = ratio(lambda s: PopulationOperator("middle_object_2", "submovements", s, SCENE))
    skilled = ratio(lambda s: ScriptedOperator("middle_object_2", "skilled", s, SCENE))
    unskilled = ratio(
        lambda s: ScriptedOperator("middle_object_2", "unskilled", s, SCENE, operator="B")
    )
    assert pop > 2.0, pop
    assert skilled < 1.5 and unskilled < 1.5, (skilled, unskilled)


def test_the_hesitant_heads_for_another_object_first() -> None:
    """After a quarter of the way a hesitant subject is mostly heading elsewhere (for another
    object), a scripted operator hardly ever."""
    runs = [(t, s) for t in SCENE.task_names for s in range(6)]
    hes = [
        _heading_deg(PopulationOperator(t, "hesitant", s, SCENE, operator="H1").plan(P0, R0), t)
        for t, s in runs
    ]
    ops = [
        _heading_deg(ScriptedOperator(t, skill, s, SCENE, operator="C").plan(P0, R0), t)  # type: ignore[arg-type]
        for t, s in runs
        for skill in ("skilled", "unskilled")
    ]
    assert np.mean(np.array(hes) > 45) > 0.5
    assert np.mean(np.array(ops) > 45) < 0.15


def test_sub_movements_are_counted_from_the_speed_profile() -> None:
    """The transfer of a sub-movement plan has as many speed peaks as sub-movements that do
    not overlap completely; the hesitant's double steps and stops add peaks."""
    counts = {
        pop: np.mean(
            [
                sub_movement_count(
                    np.linalg.norm(
                        np.gradient(
                            PopulationOperator(t, pop, s, SCENE, operator="Y1").plan(P0, R0).pos,
                            0.01,
                            axis=0,
                        ),
                        axis=1,
                    )
                )
                for t in SCENE.task_names
                for s in range(4)
            ]
        )
        for pop in ("submovements", "hesitant")
    }
    assert counts["submovements"] >= 2.0  # transfer (one or more), stand-off, approach
    assert counts["hesitant"] > counts["submovements"] + 0.5


def test_random_starts_spread_and_others_start_at_home() -> None:
    home = MODEL.q_home
    starts = [
        start_joints("random_start", "R1", t, s, home, SCENE)
        for t in SCENE.task_names
        for s in range(4)
    ]
    tips = np.array([MODEL.fk(q)[0] for q in starts])
    assert tips.std(axis=0).max() > 0.08  # metres: not one start pose
    centres = np.array([o.center for o in SCENE.objects])
    assert min(np.linalg.norm(centres - p, axis=1).min() for p in tips) > 0.15
    assert np.array_equal(start_joints("hesitant", "H1", "top_object", 0, home, SCENE), home)


def test_every_population_touches_its_objects_through_the_pipeline(tmp_path: Path) -> None:
    """Stylus path -> ScriptedDevice -> mapping -> IK -> lockstep server -> recorded state: two
    tasks per population, every run touches its object from the required side."""
    table = tuple((f"{p[0].upper()}1", p, 1) for p in sorted(POPULATIONS))
    trajs = generate_dataset(
        tmp_path / "set", table=table, tasks=["middle_object_1b", "bottom_object"], progress=False
    )
    assert len(trajs) == 2 * len(POPULATIONS)
    assert all(t.success for t in trajs), [(t.task, t.skill) for t in trajs if not t.success]
    assert {t.skill for t in trajs} == set(POPULATIONS)
    home_tip = P0
    for t in trajs:
        moved = float(np.linalg.norm(t.tool_pos[0] - home_tip))
        assert (moved > 0.05) == (t.skill == "random_start"), (t.skill, moved)
        obj = SCENE.task(t.task).object
        assert (obj, SCENE.task(t.task).side) in set(zip(t.touched, t.side, strict=True))
