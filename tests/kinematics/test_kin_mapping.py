"""Stylus-to-robot mapping (scale, axes, orientation, clutch) and force feedback."""

from __future__ import annotations

import doctest

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import telesdm.kinematics.dls
import telesdm.kinematics.feedback
import telesdm.kinematics.ik
import telesdm.kinematics.mapping
import telesdm.kinematics.model
import telesdm.kinematics.rotations
from telesdm.errors import ConfigError
from telesdm.kinematics import (
    PHANTOM_TO_ROBOT,
    InvalidInputError,
    MappingConfig,
    RobotModel,
    StylusMapping,
    StylusWorkspace,
    force_feedback,
    matrix_to_quat,
    quat_to_matrix,
)
from telesdm.kinematics.rotations import rotation_angle


def _rot_about(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def test_default_workspace_is_phantom_desktop_like() -> None:
    ws = StylusWorkspace()
    np.testing.assert_allclose(ws.upper - ws.lower, [0.16, 0.12, 0.12])
    assert ws.contains([0.07, -0.05, 0.05]) and not ws.contains([0.09, 0.0, 0.0])
    np.testing.assert_allclose(ws.clamp([1.0, -1.0, 0.0]), [0.08, -0.06, 0.0])


def test_default_tool_offset_is_the_pa10_home_tip() -> None:
    model = RobotModel.pa10()
    pos, rot = model.fk(model.q_home)
    cfg = MappingConfig()
    np.testing.assert_allclose(cfg.tool_offset_m, pos, atol=1e-4)
    np.testing.assert_allclose(np.asarray(cfg.tool_rot), rot, atol=1e-9)


def test_displacement_is_scaled_and_rotated_into_robot_axes() -> None:
    mapping = StylusMapping(MappingConfig(scale=3.0))
    p0, r0 = mapping.map(np.zeros(3), np.eye(3), clutch_engaged=True)
    # PHANToM: pushing the stylus away from the operator (-z) moves the tool forward (+x)
    p1, r1 = mapping.map(np.array([0.0, 0.0, -0.01]), np.eye(3), clutch_engaged=True)
    np.testing.assert_allclose(p1 - p0, [0.03, 0.0, 0.0], atol=1e-12)
    # right (+x) is the robot's -y, up (+y) its +z
    p2, _ = mapping.map(np.array([0.01, 0.02, 0.0]), np.eye(3), clutch_engaged=True)
    np.testing.assert_allclose(p2 - p0, [0.0, -0.03, 0.06], atol=1e-12)
    np.testing.assert_allclose(r1, r0)


def test_orientation_follows_the_stylus_in_robot_axes() -> None:
    mapping = StylusMapping()
    _, r0 = mapping.map(np.zeros(3), np.eye(3), clutch_engaged=True)
    twist = _rot_about([0.0, 1.0, 0.0], 0.3)  # about the device's up axis
    _, r1 = mapping.map(np.zeros(3), twist, clutch_engaged=True)
    np.testing.assert_allclose(r1, _rot_about([0.0, 0.0, 1.0], 0.3) @ r0, atol=1e-12)
    # quaternions are accepted as well
    _, r2 = mapping.map(np.zeros(3), matrix_to_quat(twist), clutch_engaged=True)
    np.testing.assert_allclose(r2, r1, atol=1e-12)
    frozen = StylusMapping(MappingConfig(map_orientation=False))
    _, r3 = frozen.map(np.zeros(3), twist, clutch_engaged=True)
    np.testing.assert_allclose(r3, r0)


def test_clutch_release_move_reengage_gives_no_jump() -> None:
    mapping = StylusMapping()
    mapping.map(np.zeros(3), np.eye(3), True)
    held_pos, held_rot = mapping.map(np.array([0.02, 0.0, 0.0]), np.eye(3), True)
    # released: the stylus wanders and turns, the command stays put
    for p in ([0.05, 0.05, 0.05], [-0.07, 0.0, 0.03]):
        pos, rot = mapping.map(np.array(p), _rot_about([1, 0, 0], 0.5), False)
        np.testing.assert_array_equal(pos, held_pos)
        np.testing.assert_array_equal(rot, held_rot)
        assert not mapping.engaged
    # re-engaged somewhere else: same command, then relative motion from there
    pos, rot = mapping.map(np.array([-0.07, 0.0, 0.03]), _rot_about([1, 0, 0], 0.5), True)
    np.testing.assert_allclose(pos, held_pos, atol=1e-12)
    np.testing.assert_allclose(rot, held_rot, atol=1e-12)
    pos2, _ = mapping.map(np.array([-0.07, 0.0, 0.02]), _rot_about([1, 0, 0], 0.5), True)
    np.testing.assert_allclose(pos2 - held_pos, [0.03, 0.0, 0.0], atol=1e-12)


@settings(max_examples=30, deadline=None, derandomize=True)
@given(
    st.lists(
        st.tuples(st.tuples(*[st.floats(-0.06, 0.06) for _ in range(3)]), st.booleans()),
        min_size=2,
        max_size=30,
    )
)
def test_command_moves_only_while_engaged_and_never_jumps(
    samples: list[tuple[tuple[float, float, float], bool]],
) -> None:
    mapping = StylusMapping()
    prev_cmd, _ = mapping.map(np.zeros(3), np.eye(3), True)
    prev_stylus, prev_engaged = np.zeros(3), True
    for stylus, engaged in samples:
        stylus_arr = np.array(stylus)
        cmd, _ = mapping.map(stylus_arr, np.eye(3), engaged)
        if engaged and prev_engaged:
            expected = prev_cmd + 3.0 * PHANTOM_TO_ROBOT @ (stylus_arr - prev_stylus)
        else:  # released, or the first engaged sample after a release
            expected = prev_cmd
        np.testing.assert_allclose(cmd, expected, atol=1e-12)
        prev_cmd, prev_stylus, prev_engaged = cmd, stylus_arr, engaged


def test_reset_anchors_and_workspace_clamps() -> None:
    mapping = StylusMapping()
    mapping.reset(np.array([0.5, 0.1, 0.4]), np.eye(3), np.array([0.01, 0.0, 0.0]), np.eye(3))
    pos, rot = mapping.map(np.array([0.01, 0.0, 0.0]), np.eye(3), True)
    np.testing.assert_allclose(pos, [0.5, 0.1, 0.4])
    np.testing.assert_allclose(rot, np.eye(3))
    far, _ = mapping.map(np.array([1.0, 0.0, 0.0]), np.eye(3), True)  # clamped at x = 0.08
    np.testing.assert_allclose(far, [0.5, 0.1 - 3.0 * 0.07, 0.4], atol=1e-12)


def test_to_device_inverts_the_axes() -> None:
    mapping = StylusMapping()
    np.testing.assert_allclose(mapping.to_device(np.array([1.0, 0.0, 0.0])), [0.0, 0.0, -1.0])


def test_mapping_rejects_bad_input_and_config() -> None:
    mapping = StylusMapping()
    with pytest.raises(InvalidInputError):
        mapping.map(np.array([np.nan, 0.0, 0.0]), np.eye(3), True)
    with pytest.raises(InvalidInputError):
        mapping.map(np.zeros(2), np.eye(3), True)
    with pytest.raises(InvalidInputError):
        mapping.map(np.zeros(3), np.zeros(4), True)
    with pytest.raises(ConfigError):
        MappingConfig(scale=0.0)
    with pytest.raises(ConfigError):
        MappingConfig(device_to_robot=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0)))
    with pytest.raises(ConfigError):
        StylusWorkspace(size_m=(0.1, 0.0, 0.1))


def test_force_feedback_pulls_towards_the_actual_position_and_is_clamped() -> None:
    cmd = np.array([0.6, 0.0, 0.3])
    force = force_feedback(cmd, cmd + np.array([0.0, 0.0, -0.01]), gain_n_per_m=300.0)
    np.testing.assert_allclose(force, [0.0, 0.0, -3.0])
    big = force_feedback(cmd, cmd + np.array([0.3, 0.4, 0.0]), gain_n_per_m=300.0)
    assert np.linalg.norm(big) == pytest.approx(7.9)
    np.testing.assert_allclose(big / np.linalg.norm(big), [0.6, 0.8, 0.0])
    np.testing.assert_array_equal(force_feedback(cmd, cmd + 0.001, deadband_m=0.01), np.zeros(3))
    assert np.linalg.norm(
        force_feedback(cmd, cmd + np.array([0.0, 0.02, 0.0]), deadband_m=0.01)
    ) == pytest.approx(2.0)
    with pytest.raises(InvalidInputError):
        force_feedback(cmd, np.array([np.inf, 0.0, 0.0]))
    with pytest.raises(InvalidInputError):
        force_feedback(cmd, cmd, gain_n_per_m=-1.0)


def test_quaternion_round_trip() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[0] >= 0 else -q
        r = quat_to_matrix(q)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(matrix_to_quat(r), q, atol=1e-12)
    assert rotation_angle(_rot_about([0, 0, 1], 3.1), np.eye(3)) == pytest.approx(3.1)
    assert rotation_angle(_rot_about([1, 1, 0], np.pi), np.eye(3)) == pytest.approx(np.pi)


@pytest.mark.parametrize(
    "module",
    [
        telesdm.kinematics.model,
        telesdm.kinematics.ik,
        telesdm.kinematics.dls,
        telesdm.kinematics.mapping,
        telesdm.kinematics.feedback,
        telesdm.kinematics.rotations,
    ],
    ids=lambda m: m.__name__,
)
def test_docstring_examples_run(module: object) -> None:
    failures, tests = doctest.testmod(module, extraglobs={"np": np})  # type: ignore[arg-type]
    assert tests > 0 and failures == 0
