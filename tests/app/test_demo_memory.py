"""The memory shipped for the default scene: it loads, and it recognises the scene's tasks.

New scripted runs (seeds the training never saw) go through the full pipeline in lockstep --
scripted stylus -> teleop loop (mapping, IK) -> robot server -- at the server's 100 Hz, and
their states are fed to the live path (:class:`~telesdm.intent.live.LiveIntent`) as the
service feeds them. Every task must be offered before its object is touched, and no other task
offered on the way. How the file is built: ``intent/data/README.md``.
"""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from telesdm.intent.config import IntentConfig
from telesdm.intent.learning import SHIPPED_MODALITIES, load_or_train, load_shipped
from telesdm.intent.live import LiveIntent
from telesdm.intent.store import MemoryStore
from telesdm.protocol import ArmState
from telesdm.protocol.dataset import Trajectory
from telesdm.protocol.scene import Scene
from telesdm.recording import generate_dataset

SEED = 9  # the shipped memory was trained on seed 0's runs (intent/data/README.md)


class _NoRunner:
    busy = False
    task = ""

    def claim(self, task: str) -> bool:
        return False

    def cancel(self, reason: str) -> bool:
        return False

    def observe(self, st: object) -> bool:
        return False


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Trajectory]]:
    """One skilled and one unskilled run of every task, every state kept (100 Hz): the data
    set's folder and its runs."""
    out = tmp_path_factory.mktemp("runs")
    table = [("A", "skilled", 1), ("C", "unskilled", 1)]
    return out, generate_dataset(out, rate_hz=100.0, table=table, seed=SEED, progress=False)


def test_the_shipped_memory_is_used_without_a_memory_or_data(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("TELESDM_CACHE", str(tmp_path / "empty-cache"))

    def never(out: Path) -> None:
        raise AssertionError(f"recorded into {out}")

    cfg = IntentConfig(memory=tmp_path / "m.tsdm")
    clf = load_or_train(cfg, MemoryStore(cfg.memory), record=never)
    assert list(clf.classes_) == Scene.load().task_names
    assert not cfg.memory.exists()  # nothing saved until it learns (then into the cache)
    with pytest.raises(AssertionError, match="recorded into"):  # unless it is turned off
        load_or_train(IntentConfig(memory=tmp_path / "m.tsdm", shipped_memory=False), MemoryStore(tmp_path / "m.tsdm"), record=never)  # fmt: skip


def _replay(live: LiveIntent, traj: Trajectory, scene: Scene) -> tuple[list[str], int | None]:
    """Feed a run's states; the tasks offered (in order, once each) before the touch, and the
    index of the first state touching the task's object from its side."""
    offered: list[str] = []
    touch = None
    for i in range(len(traj.t)):
        st = ArmState(
            robot="pa10",
            seq=i,
            stamp_ns=round(traj.t[i] * 1e9),  # the service samples at the memory's rate
            q=traj.q[i],
            dq=traj.dq[i],
            q_cmd=traj.q_cmd[i],
            tool_pos=traj.tool_pos[i],
            tool_quat=traj.tool_quat[i],
            tau=np.zeros(6),
            force=traj.force[i],
            touched=str(traj.touched[i]),
            side=str(traj.side[i]),
        )
        if scene.task_done(traj.task, st.touched, st.side):
            touch = i
            break
        live.observe(st)
        label = live.offered()
        if label is not None and (not offered or offered[-1] != label):
            offered.append(label)
    return offered, touch


def test_the_shipped_memory_offers_each_task_before_its_touch(
    recorded: tuple[Path, list[Trajectory]],
) -> None:
    runs = recorded[1]
    clf = load_shipped(SHIPPED_MODALITIES)
    assert clf is not None, "intent/data/memory.tsdm is missing or unreadable"
    scene = Scene.load()
    assert {t.task for t in runs} == set(scene.task_names) == set(clf.classes_)
    outcome = {}
    for traj in runs:
        assert traj.success, (traj.task, traj.operator)
        live = LiveIntent(clf, _NoRunner(), modalities=SHIPPED_MODALITIES)
        live.set_home(traj.q[0])
        offered, touch = _replay(live, traj, scene)
        outcome[(traj.task, traj.operator)] = offered
        assert touch is not None, (traj.task, traj.operator)
    wrong = {k: v for k, v in outcome.items() if any(t != k[0] for t in v)}
    missed = {k: v for k, v in outcome.items() if k[0] not in v}
    assert not wrong, f"wrong offers: {wrong}"
    assert not missed, f"no offer before the touch: {missed}"


def test_the_train_step_is_deterministic(
    recorded: tuple[Path, list[Trajectory]], tmp_path: Path
) -> None:
    """``telesdm intent --train-only`` (the shipped memory's build step) twice on the same
    demonstrations gives the same file, byte for byte."""
    digests = []
    for name in ("a.tsdm", "b.tsdm"):
        out = tmp_path / name
        argv = [
            sys.executable,
            "-m",
            "telesdm",
            "intent",
            "--train-only",
            "--data",
            str(recorded[0]),
        ]
        proc = subprocess.run(
            [*argv, "--memory", str(out)], capture_output=True, text=True, timeout=300
        )
        assert proc.returncode == 0, proc.stderr[-2000:]
        digests.append(hashlib.sha256(out.read_bytes()).hexdigest())
    assert digests[0] == digests[1]
    assert not (tmp_path / "a.tsdm.good").exists()  # only the file asked for
