"""Recording runs of scripted operators through the full pipeline, in lockstep.

:func:`record_run` drives one run -- scripted stylus -> :class:`~telesdm.client.teleop.TeleopLoop`
(mapping, gradient-descent IK) -> :class:`~telesdm.protocol.robot_link.RobotLink` -> a lockstep
:class:`~telesdm.server.robot.RobotServer` -- and samples the states at ``rate_hz``;
:func:`generate_dataset` records Table 7.1 (200 runs) on an in-process Zenoh session, or the
runs of one operator population (:mod:`telesdm.client.devices.populations`) in any scene file.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from telesdm.client.devices.populations import POPULATIONS, start_joints
from telesdm.client.devices.scripted import ScriptedConfig, ScriptedDevice
from telesdm.client.homing import move_to
from telesdm.client.teleop import TeleopConfig, TeleopLoop
from telesdm.errors import TelesdmError
from telesdm.progress import ProgressLine
from telesdm.protocol import ArmState
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.dataset import TABLE_7_1, Trajectory, default_dataset_dir
from telesdm.protocol.dataset_writer import DatasetWriter
from telesdm.protocol.robot_link import RobotLink
from telesdm.protocol.scene import Scene
from telesdm.server.config import ServerConfig
from telesdm.server.robot import RobotServer

__all__ = [
    "generate_dataset",
    "move_to",
    "population_table",
    "record_dataset",
    "record_run",
    "run_plan",
]

log = logging.getLogger(__name__)


def record_run(
    loop: TeleopLoop,
    scene: Scene,
    task: str,
    skill: str,
    operator: str,
    seed: int,
    rate_hz: float = 10.0,
    settle_s: float = 0.3,
    max_s: float = 40.0,
    population: str = "",
) -> Trajectory:
    """Record one run of a scripted operator on a lockstep server.

    The run ends ``settle_s`` after the task's object is touched from its required side, when
    the operator's plan is over, or after ``max_s`` of simulated time. With ``population`` (a
    key of :data:`~telesdm.client.devices.populations.POPULATIONS`) a subject of that
    population performs it and ``skill`` is only the label recorded.

    Returns:
        The run sampled at ``rate_hz`` (``success`` tells whether the task was done).
    """
    dt = 1.0 / loop.cfg.rate_hz
    device = ScriptedDevice(
        ScriptedConfig(
            task=task,
            skill="skilled" if population else skill,  # type: ignore[arg-type]
            population=population,
            seed=seed,
            operator=operator,
            dt_s=dt,
        ),
        mapping_factory=loop.mapping_factory,
        scene=scene,
    )
    loop.use_device(device)
    every = max(1, round(loop.cfg.rate_hz / rate_hz))
    rows: list[tuple[float, ArmState, Any]] = []
    success_at: float | None = None
    k = 0
    while k * dt < max_s:
        st = loop.tick(lockstep=True)
        if st is None:
            if device.finished:
                break
            if loop.last_state is None:
                raise TelesdmError("lockstep server gave no state")
            st = loop.last_state
        t = k * dt
        if success_at is None and scene.task_done(task, st.touched, st.side):
            success_at = t
        if k % every == 0:
            rows.append((t, st, loop.last_sample))
        k += 1
        if success_at is not None and t - success_at >= settle_s:
            break
    if not rows:
        raise TelesdmError(f"run {task}/{operator}/{seed} produced no state")
    return _trajectory(rows, task, skill, operator, seed, rate_hz, success_at is not None, device)


def _trajectory(
    rows: list[tuple[float, ArmState, Any]],
    task: str,
    skill: str,
    operator: str,
    seed: int,
    rate_hz: float,
    success: bool,
    device: ScriptedDevice,
) -> Trajectory:
    def col(fn: Callable[[ArmState, Any], Any]) -> np.ndarray:
        return np.asarray([fn(st, s) for _, st, s in rows])

    zeros3, unit = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
    return Trajectory(
        t=np.asarray([r[0] for r in rows]),
        q=col(lambda st, s: st.q),
        dq=col(lambda st, s: st.dq),
        q_cmd=col(lambda st, s: st.q_cmd),
        tool_pos=col(lambda st, s: st.tool_pos),
        tool_quat=col(lambda st, s: st.tool_quat),
        stylus_pos=col(lambda st, s: s.pos if s is not None else zeros3),
        stylus_quat=col(lambda st, s: s.quat if s is not None else unit),
        force=col(lambda st, s: st.force),
        touched=col(lambda st, s: st.touched).astype(str),
        side=col(lambda st, s: st.side).astype(str),
        task=task,
        operator=operator,
        skill=skill,
        success=success,
        rate_hz=rate_hz,
        run=seed,
        strategy=device.path.strategy if device.path is not None else "",
        meta={"clutches": device.n_clutches},
    )


def population_table(
    population: str, subjects: int = 5, runs: int = 5
) -> tuple[tuple[str, str, int], ...]:
    """The subjects of a population's data set, shaped like :data:`TABLE_7_1`:
    ``(name, population, runs per task)``, named by the population's initial (``S1``, ``R1``,
    ``H1``, ...)."""
    if population not in POPULATIONS:
        raise TelesdmError(f"unknown population {population!r}; choose from {sorted(POPULATIONS)}")
    return tuple((f"{population[0].upper()}{i + 1}", population, runs) for i in range(subjects))


def run_plan(
    tasks: Sequence[str], table: Sequence[tuple[str, str, int]] = TABLE_7_1
) -> list[tuple[str, str, str, int]]:
    """The runs of a data set as ``(task, operator, skill, run)``, Table 7.1 order."""
    return [
        (task, name, skill, run)
        for name, skill, n_runs in table
        for task in tasks
        for run in range(n_runs)
    ]


def generate_dataset(
    out_dir: str | Path | None = None,
    *,
    rate_hz: float = 10.0,
    control_hz: float = 100.0,
    table: Sequence[tuple[str, str, int]] = TABLE_7_1,
    tasks: Sequence[str] | None = None,
    seed: int = 0,
    session: Any = None,
    progress: bool = True,
    replace: bool = False,
    population: str = "",
    scene: str | Path | None = None,
) -> list[Trajectory]:
    """Record the thesis' data set (Table 7.1: 200 runs), or a population's, into ``out_dir``.

    Each run is committed as it ends (:class:`~telesdm.protocol.dataset_writer.DatasetWriter`):
    a killed recording loses at most the run under way and resumes where it stopped when called
    again with the same arguments; a complete set already there stays in use until the new one
    is complete.

    Args:
        out_dir: Data set directory (default :func:`default_dataset_dir`).
        rate_hz: Sampling rate of the recording (thesis: 6-10 Hz).
        control_hz: Control rate of the teleop loop and the lockstep server.
        table: Subjects as ``(name, skill, runs per task)``; a skill that names a population
            (:data:`~telesdm.client.devices.populations.POPULATIONS`) records subjects of that
            population. Default: Table 7.1, or :func:`population_table` with ``population``.
        tasks: Task names (default: all of the scene's).
        seed: Base seed; run ``i`` of a subject uses ``seed * 1000 + i``.
        session: A Zenoh session to use (default: an in-process one without endpoints).
        progress: Show one progress line (run k/N, time left) on a terminal, else log one
            every 10 runs.
        replace: Record over a complete data set in ``out_dir``.
        population: Record five subjects of this population (when ``table`` is not given).
        scene: A scene file (default: the thesis' scene), used by the server and the operators.

    Returns:
        The trajectories of the whole set (resumed runs read back from their files).

    Raises:
        DatasetExistsError: ``out_dir`` holds a complete set and ``replace`` is false.
    """
    scene_path = Path(scene) if scene is not None else None
    the_scene = Scene.load(scene_path)
    if population and table is TABLE_7_1:
        table = population_table(population)
    tasks = list(tasks) if tasks else the_scene.task_names
    plan = run_plan(tasks, table)
    out = Path(out_dir) if out_dir is not None else default_dataset_dir()
    what: dict[str, Any] = {"seed": seed, "rate_hz": rate_hz, "control_hz": control_hz}
    what["plan"] = plan
    if scene_path is not None:  # the thesis' scene keeps the plan of sets recorded before
        what["scene"] = the_scene.to_dict()
    t0 = time.perf_counter()
    with DatasetWriter(out, json.loads(json.dumps(what)), replace=replace) as writer:
        done = writer.done
        todo = [p for p in plan if (p[0], p[1], p[2], seed * 1000 + p[3]) not in done]
        if len(todo) < len(plan):
            log.info(
                "resuming the recording in %s: %d of %d runs done",
                out,
                len(plan) - len(todo),
                len(plan),
            )
        if todo:
            _record(
                writer,
                (the_scene, scene_path),
                todo,
                seed,
                rate_hz,
                control_hz,
                session,
                progress,
                len(plan),
            )
        trajs = writer.committed()
        writer.finish()
    log.info(
        "recorded %d trajectories (%d successful) in %.1f s into %s",
        len(trajs),
        sum(t.success for t in trajs),
        time.perf_counter() - t0,
        out,
    )
    return trajs


def _record(
    writer: DatasetWriter,
    scenes: tuple[Scene, Path | None],
    todo: list[tuple[str, str, str, int]],
    seed: int,
    rate_hz: float,
    control_hz: float,
    session: Any,
    progress: bool,
    total: int,
) -> None:
    """Record the runs of ``todo`` through the full pipeline, committing each to ``writer``."""
    scene, scene_path = scenes
    own = session is None
    sess = open_session(BusConfig()) if own else session
    try:
        # In-process and in lockstep: the simulation waits for each command, so neither the
        # watchdog nor a command's wall-clock age means anything here -- and a loaded machine
        # must not change the recorded runs.
        scfg = ServerConfig(
            lockstep=True,
            rate_hz=control_hz,
            watchdog_ms=1e6,
            max_command_age_ms=0.0,
            scene=scene_path,
        )
        with RobotServer(scfg, session=sess) as server:
            server.start()
            with RobotLink(sess, client_id="recorder") as link:
                device = ScriptedDevice(ScriptedConfig())
                # The longest lease the server grants: a lockstep run has no deadline, and a
                # loaded machine may delay renewals by seconds (a killed recorder still loses
                # it at once with its liveliness token).
                tcfg = TeleopConfig(rate_hz=control_hz, lease_ms=scfg.lease_max_ms)
                loop = TeleopLoop(link, device, config=tcfg)
                loop.begin(timeout_s=10.0)
                q_home = np.asarray(link.info().q_home, float)
                n_done, ok = total - len(todo), 0
                tty = None if progress else False  # None: the line on a terminal only
                with ProgressLine(total, n_done, "recording run", tty=tty) as bar:
                    for task, name, skill, run in todo:
                        population = skill if skill in POPULATIONS else ""
                        move_to(loop, q_home)
                        if population:  # some populations start elsewhere: from home, go there
                            q0 = start_joints(
                                population, name, task, seed * 1000 + run, q_home, scene
                            )
                            if np.any(q0 != q_home):
                                move_to(loop, q0, retract_m=0.0)
                        traj = record_run(
                            loop,
                            scene,
                            task,
                            skill,
                            name,
                            seed * 1000 + run,
                            rate_hz,
                            population=population,
                        )
                        writer.add(traj)
                        n_done += 1
                        ok += int(traj.success)
                        bar.update(n_done, f"{task} {name} · {ok} ok")
                loop.stop()
    finally:
        if own:
            sess.close()


def record_dataset(out: Path) -> None:
    """Record Table 7.1's data set into ``out`` (its own session and lockstep server), with a
    progress line on a terminal: what the intention service does when it has nothing to learn
    from (:func:`telesdm.intent.learning.load_or_train`'s ``record``)."""
    generate_dataset(out, progress=sys.stderr.isatty())  # resumes a killed recording
