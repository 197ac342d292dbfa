"""Device plugins: registry, interface rules, replay, stylus files, the fake haptic stylus."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from telesdm.client.devices import (
    BUTTON_CLUTCH,
    BUTTON_ENABLE,
    DeviceNotConnectedError,
    StylusSample,
    available_devices,
    device_class,
    device_config_class,
    make_device,
    matrix_to_quat,
    quat_to_matrix,
    register_device,
)
from telesdm.client.devices.haptic import FakeHapticBackend, HapticDevice
from telesdm.client.devices.replay import ReplayDevice
from telesdm.errors import ConfigError
from telesdm.protocol.stylus_file import StylusFileError, StylusRecording, load_stylus, save_stylus


def _recording(n: int = 50) -> StylusRecording:
    t = np.arange(n) * 0.01
    pos = np.column_stack([np.sin(t), np.cos(t), t]) * 0.05
    return StylusRecording(
        t=t,
        pos=pos,
        quat=np.tile([1.0, 0, 0, 0], (n, 1)),
        buttons=np.ones(n, int),
        meta={"task": "top_object", "operator": "A", "skill": "skilled"},
    )


def test_registry_names_lazy_classes_and_configs() -> None:
    assert {"browser", "scripted", "replay", "haptic", "fake-haptic"} <= set(available_devices())
    assert device_class("replay") is ReplayDevice
    assert device_config_class("scripted").__name__ == "ScriptedConfig"
    with pytest.raises(ConfigError, match="unknown device"):
        make_device("no-such-device")
    register_device("replay-alias", "telesdm.client.devices.replay:ReplayDevice")
    assert isinstance(make_device("replay-alias", file=Path("x.npz")), ReplayDevice)


def test_read_before_connect_raises() -> None:
    dev = make_device("fake-haptic")
    with pytest.raises(DeviceNotConnectedError):
        dev.read()
    with pytest.raises(DeviceNotConnectedError):
        dev.send_feedback(np.zeros(3))


def test_sample_validation_names_the_problem() -> None:
    good = StylusSample(t=0.0, pos=np.zeros(3), quat=np.array([1.0, 0, 0, 0]))
    assert good.invalid_reason() == "" and good.engaged
    assert "pos" in StylusSample(t=0, pos=np.array([np.nan, 0, 0]), quat=good.quat).invalid_reason()
    assert "quat" in StylusSample(t=0, pos=np.zeros(3), quat=np.zeros(4)).invalid_reason()
    assert "shape" in StylusSample(t=0, pos=np.zeros(2), quat=good.quat).invalid_reason()
    clutched = StylusSample(
        t=0, pos=np.zeros(3), quat=good.quat, buttons=BUTTON_ENABLE | BUTTON_CLUTCH
    )
    assert clutched.enabled and clutched.clutched and not clutched.engaged


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1))
def test_quaternion_round_trip(q: list[float]) -> None:
    quat = np.asarray(q) / np.linalg.norm(q)
    back = matrix_to_quat(quat_to_matrix(quat))
    assert np.allclose(quat_to_matrix(back), quat_to_matrix(quat), atol=1e-9)


def test_stylus_file_round_trip_and_errors(tmp_path: Path) -> None:
    rec = _recording()
    path = save_stylus(tmp_path / "s.npz", rec)
    back = load_stylus(path)
    assert np.array_equal(back.pos, rec.pos) and back.meta == rec.meta
    with pytest.raises(StylusFileError, match="not found"):
        load_stylus(tmp_path / "missing.npz")
    np.savez(
        tmp_path / "bad.npz",
        t=np.arange(3.0),
        pos=np.zeros((2, 3)),
        quat=np.zeros((3, 4)),
        buttons=np.ones(3),
    )
    with pytest.raises(StylusFileError, match="pos has shape"):
        load_stylus(tmp_path / "bad.npz")
    (tmp_path / "junk.npz").write_bytes(os.urandom(64))
    with pytest.raises(StylusFileError):
        load_stylus(tmp_path / "junk.npz")


def test_replay_steps_through_the_file_then_stops(tmp_path: Path) -> None:
    rec = _recording(20)
    save_stylus(tmp_path / "r.npz", rec)
    with make_device("replay", file=tmp_path / "r.npz", realtime=False, step_s=0.01) as dev:
        got = []
        while (s := dev.read()) is not None:
            got.append(s.pos)
        assert len(got) == 20
        assert np.allclose(np.asarray(got), rec.pos)
        dev.send_feedback(np.array([0.0, 0.0, 100.0]))
        assert np.isclose(np.linalg.norm(dev.last_force), dev.config.max_force_n)


def test_fake_haptic_feels_the_force() -> None:
    """A constant force pushes the simulated stylus off the hand's path, in its direction."""
    free, pushed = (
        HapticDevice(backend=FakeHapticBackend()),
        HapticDevice(backend=FakeHapticBackend()),
    )
    with free, pushed:
        for _ in range(100):
            a = free.read()
            pushed.send_feedback(np.array([0.0, 3.0, 0.0]))
            b = pushed.read()
    assert a is not None and b is not None
    dy = b.pos[1] - a.pos[1]
    assert dy == pytest.approx(3.0 / 300.0, rel=0.2)  # F / k: 1 cm
    assert pushed.last_force[1] == 3.0
    assert pushed.backend is not None and not pushed.backend.force.any()  # type: ignore[attr-defined]


def test_nan_force_is_not_rendered() -> None:
    with make_device("fake-haptic") as dev:
        dev.send_feedback(np.array([np.nan, 0, 0]))
        assert np.array_equal(dev.last_force, np.zeros(3))


@pytest.mark.hardware
@pytest.mark.skipif(
    not os.environ.get("TELESDM_HAPTIC"), reason="set TELESDM_HAPTIC to use a device"
)
def test_physical_haptic_device_reads_a_pose() -> None:  # pragma: no cover - needs hardware
    with make_device("haptic", device_name=os.environ["TELESDM_HAPTIC"]) as dev:
        s = None
        for _ in range(1000):
            s = dev.read()
            if s is not None:
                break
        assert s is not None and s.invalid_reason() == ""


def test_a_stale_browser_pose_is_not_read() -> None:
    from telesdm.client.devices.browser import BrowserConfig, BrowserStylus

    assert BrowserConfig().stale_s == 1.0  # a frozen page stops the commands by default
    with pytest.raises(ConfigError):
        BrowserConfig(stale_s=-1.0)
    dev = BrowserStylus(BrowserConfig(stale_s=0.2))
    dev.connect()
    assert dev.read() is None  # no pose yet
    dev.set_pose(np.array([0.1, 0.2, 0.3]), np.array([1.0, 0.0, 0.0, 0.0]))
    s = dev.read()
    assert s is not None and s.enabled and np.allclose(s.pos, [0.1, 0.2, 0.3])
    time.sleep(0.3)
    assert dev.read() is None  # the gizmo stopped sending: stale
    dev.set_pose(np.array([0.1, 0.2, 0.35]), np.array([1.0, 0.0, 0.0, 0.0]))
    s = dev.read()
    assert s is not None and np.allclose(s.pos, [0.1, 0.2, 0.35])
    never = BrowserStylus(BrowserConfig(stale_s=0.0))
    never.connect()
    never.set_pose(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
    time.sleep(0.05)
    assert never.read() is not None  # stale_s=0: never stale


def test_a_realtime_replay_starts_its_clock_at_the_first_read() -> None:
    """The time spent connecting (server wait, lease) does not skip the start of the file."""
    from telesdm.client.devices.replay import ReplayConfig

    rec = _recording(50)  # 0.49 s of motion
    with ReplayDevice(ReplayConfig(realtime=True), recording=rec) as dev:
        time.sleep(0.3)  # begin(): waiting for the server and the lease
        s = dev.read()
        assert s is not None and s.t < 0.1 and np.allclose(s.pos, rec.pos[0])


def test_scripted_device_reports_the_end_and_counts_clutches_per_plan() -> None:
    from telesdm.client.devices.scripted import ScriptedConfig, ScriptedDevice
    from telesdm.kinematics import RobotModel

    model = RobotModel.pa10()
    p0, r0 = model.fk(model.q_home)
    dev = ScriptedDevice(ScriptedConfig(task="bottom_object", skill="unskilled", seed=2))
    counts = []
    for _ in range(2):  # the same device, reused
        with dev:
            dev.observe(p0, r0)
            assert not dev.finished
            while dev.read() is not None:
                pass
            assert dev.finished
            counts.append(dev.n_clutches)
    assert counts[0] > 0 and counts[1] == counts[0]
