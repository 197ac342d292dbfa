"""RobotModel: the PA10-6C URDF, FK against pybullet, Jacobians against finite differences,
the compiled chain against Pinocchio, other arms from example-robot-data."""

from __future__ import annotations

import sysconfig
from pathlib import Path

import numpy as np
import pybullet
import pytest

from telesdm.kinematics import GradientDescentIK, InvalidInputError, ModelError, RobotModel
from telesdm.kinematics.rotations import rotation_angle

ERD = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix/share/example-robot-data/robots"
UR5 = ERD / "ur_description/urdf/ur5_robot.urdf"
PANDA = ERD / "panda_description/urdf/panda.urdf"
needs_erd = pytest.mark.skipif(not UR5.is_file(), reason="example-robot-data not installed")


@pytest.fixture(scope="module")
def pa10() -> RobotModel:
    return RobotModel.pa10()


def test_pa10_joints_limits_and_lengths_follow_the_thesis(pa10: RobotModel) -> None:
    assert pa10.joint_names == ("S1", "S2", "E1", "E2", "W1", "W2")
    np.testing.assert_allclose(
        np.rad2deg(pa10.q_min), [-177, -64, -107, -255, -165, -255], atol=1e-4
    )
    np.testing.assert_allclose(np.rad2deg(pa10.q_max), [177, 124, 158, 255, 165, 255], atol=1e-4)
    np.testing.assert_allclose(pa10.v_max, [1, 1, 2, 2 * np.pi, 2 * np.pi, 2 * np.pi], atol=1e-5)
    pos, rot = pa10.fk(np.zeros(6))  # straight up: 1.317 m arm + 0.10 m tool
    np.testing.assert_allclose(pos, [0.0, 0.0, 1.417], atol=1e-12)
    np.testing.assert_allclose(rot, np.eye(3), atol=1e-12)
    assert pa10.urdf_path.is_file() and pa10.tip_frame == "tool_tip"


def test_q_home_is_within_limits_and_far_from_singular(pa10: RobotModel) -> None:
    assert pa10.within_limits(pa10.q_home)
    sigma_home = np.linalg.svd(pa10.jacobian(pa10.q_home), compute_uv=False)
    sigma_zero = np.linalg.svd(pa10.jacobian(np.zeros(6)), compute_uv=False)
    assert sigma_home.min() > 0.05
    assert sigma_zero.min() < 1e-9  # the zero pose really is singular
    pos, rot = pa10.fk(pa10.q_home)
    assert rot[2, 2] < -0.99  # tool points down
    assert pos[0] > 0.4  # in front of the base


def test_fk_agrees_with_pybullet(pa10: RobotModel) -> None:
    client = pybullet.connect(pybullet.DIRECT)
    try:
        body = pybullet.loadURDF(str(pa10.urdf_path), useFixedBase=True, physicsClientId=client)
        names = {}
        for j in range(pybullet.getNumJoints(body, physicsClientId=client)):
            info = pybullet.getJointInfo(body, j, physicsClientId=client)
            names[info[1].decode()] = j
            names["link:" + info[12].decode()] = j
        joints = [names[n] for n in pa10.joint_names]
        tip = names["link:tool_tip"]
        rng = np.random.default_rng(0)
        for q in pa10.random_configurations(rng, 200):
            for idx, angle in zip(joints, q, strict=True):
                pybullet.resetJointState(body, idx, angle, physicsClientId=client)
            state = pybullet.getLinkState(
                body, tip, computeForwardKinematics=True, physicsClientId=client
            )
            pos, rot = pa10.fk(q)
            np.testing.assert_allclose(pos, state[4], atol=1e-6)
            rot_pb = np.array(pybullet.getMatrixFromQuaternion(state[5])).reshape(3, 3)
            assert rotation_angle(rot, rot_pb) < 1e-6
    finally:
        pybullet.disconnect(client)


def test_urdf_loads_in_yourdfpy(pa10: RobotModel) -> None:
    yourdfpy = pytest.importorskip("yourdfpy")
    urdf = yourdfpy.URDF.load(str(pa10.urdf_path))
    assert [j for j in urdf.actuated_joint_names] == list(pa10.joint_names)
    urdf.update_cfg(pa10.q_home)
    pose = urdf.get_transform("tool_tip", urdf.base_link)
    np.testing.assert_allclose(pose, pa10.fk_pose(pa10.q_home), atol=1e-9)


def _numeric_jacobian(model: RobotModel, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    jac = np.empty((6, model.n_joints))
    for i in range(model.n_joints):
        dq = np.zeros(model.n_joints)
        dq[i] = h
        p_plus, r_plus = model.fk(q + dq)
        p_minus, r_minus = model.fk(q - dq)
        jac[:3, i] = (p_plus - p_minus) / (2 * h)
        rel = r_plus @ r_minus.T  # world-frame rotation over 2h
        jac[3:, i] = (
            0.5
            * np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]])
            / (2 * h)
        )
    return jac


@pytest.mark.parametrize("seed", range(5))
def test_jacobian_agrees_with_finite_differences(pa10: RobotModel, seed: int) -> None:
    q = pa10.random_configurations(np.random.default_rng(seed), 1)[0]
    np.testing.assert_allclose(pa10.jacobian(q), _numeric_jacobian(pa10, q), atol=1e-7)


def _models() -> list[RobotModel]:
    models = [RobotModel.pa10()]
    if UR5.is_file():
        models.append(RobotModel.from_urdf(UR5, tip_frame="tool0"))
        models.append(RobotModel.from_urdf(PANDA, tip_frame="panda_hand_tcp"))
    return models


@pytest.mark.parametrize("model", _models(), ids=lambda m: m.urdf_path.stem)
def test_compiled_chain_matches_pinocchio(model: RobotModel) -> None:
    qs = model.random_configurations(np.random.default_rng(1), 100)
    batch_pos, batch_rot = model.fk_batch(qs)
    for k, q in enumerate(qs):
        pos, rot, jac = model.fk_fast(q)
        ref_pos, ref_rot = model.fk(q)
        np.testing.assert_allclose(pos, ref_pos, atol=1e-12)
        np.testing.assert_allclose(rot, ref_rot, atol=1e-12)
        np.testing.assert_allclose(jac, model.jacobian(q), atol=1e-12)
        np.testing.assert_allclose(batch_pos[k], ref_pos, atol=1e-12)
        np.testing.assert_allclose(batch_rot[k], ref_rot, atol=1e-12)


@needs_erd
def test_other_arms_load_and_solve() -> None:
    ur5 = RobotModel.from_urdf(UR5, tip_frame="tool0")
    panda = RobotModel.from_urdf(PANDA, tip_frame="panda_hand_tcp")
    assert ur5.n_joints == 6 and ur5.joint_names[0] == "shoulder_pan_joint"
    assert panda.n_joints == 7  # the finger joints do not move the tip: locked
    for model in (ur5, panda):
        assert model.within_limits(model.q_home)
        ik = GradientDescentIK(model, seed=0)
        rng = np.random.default_rng(3)
        for q in model.random_configurations(rng, 20):
            pos, rot = model.fk(q)
            res = ik.solve(pos, rot)
            assert res.converged, (model, q, res)
            assert model.within_limits(res.q)
            reached, reached_rot = model.fk(res.q)
            assert np.linalg.norm(reached - pos) <= 1e-4
            assert rotation_angle(reached_rot, rot) <= 1e-3


def test_from_urdf_rejects_missing_file_and_frame(tmp_path: Path, pa10: RobotModel) -> None:
    with pytest.raises(ModelError, match="no such file"):
        RobotModel.from_urdf(tmp_path / "nope.urdf", tip_frame="tool_tip")
    with pytest.raises(ModelError, match="no frame 'flange'") as info:
        RobotModel.from_urdf(pa10.urdf_path, tip_frame="flange")
    assert info.value.path == pa10.urdf_path


@pytest.mark.parametrize(
    "q", [np.zeros(5), np.zeros((6, 1)), np.array([0, 0, np.nan, 0, 0, 0]), np.full(6, np.inf)]
)
def test_bad_configurations_raise_clear_errors(pa10: RobotModel, q: np.ndarray) -> None:
    with pytest.raises(InvalidInputError) as info:
        pa10.fk(q)
    assert info.value.name == "q" and info.value.expected == (6,)
    with pytest.raises(InvalidInputError):
        pa10.jacobian(q)


def test_clip_and_within_limits(pa10: RobotModel) -> None:
    q = pa10.q_max + 1.0
    assert not pa10.within_limits(q)
    np.testing.assert_array_equal(pa10.clip(q), pa10.q_max)
    np.testing.assert_allclose(pa10.fk_pose(pa10.q_home)[:3, 3], pa10.fk(pa10.q_home)[0])


def test_kinematics_imports_neither_zenoh_nor_msgpack() -> None:
    import subprocess
    import sys

    code = (
        "import sys, telesdm.kinematics; "
        "bad = [m for m in ('zenoh', 'msgpack') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
