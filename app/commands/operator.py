"""``telesdm operator``: drive the arm headless, with a scripted operator or a stylus file.

Usage::

    telesdm operator --task bottom_object --skill unskilled --connect tcp/127.0.0.1:7447
    telesdm operator --device replay --file run.npz --connect tcp/127.0.0.1:7447
    telesdm operator --task top_object --accept-offer          # let `telesdm intent` finish it

Exit 0 once the task's object is touched from its required side, else 1 (docs/client.md).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from telesdm.client.assisted import FreshTouch, accept_and_wait, drive_until_offer
from telesdm.client.devices import make_device
from telesdm.client.devices.scripted import ScriptedDevice
from telesdm.client.homing import go_home
from telesdm.client.teleop import TeleopConfig, TeleopLoop
from telesdm.errors import ConfigError
from telesdm.protocol.bus import DEFAULT_ENDPOINT, BusConfig, new_client_id, open_session
from telesdm.protocol.intent_link import IntentClient
from telesdm.protocol.robot_link import RobotLink
from telesdm.protocol.scene import Scene
from telesdm.protocol.stylus_file import load_stylus, save_stylus

if TYPE_CHECKING:
    from telesdm.protocol.robot_link import RobotLink

__all__ = ["OperatorConfig", "main"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class OperatorConfig:
    """Settings of ``telesdm operator``."""

    bus: BusConfig = field(default_factory=BusConfig)
    device: Literal["scripted", "replay", "fake-haptic", "haptic"] = field(
        default="scripted", metadata={"help": "input device"}
    )
    task: str = field(default="", metadata={"help": "task (scripted: required; replay: meta)"})
    skill: Literal["skilled", "unskilled"] = field(default="skilled", metadata={"help": "skill"})
    operator: str = field(default="A", metadata={"help": "scripted subject name (A-E)"})
    seed: int = field(default=0, metadata={"help": "run seed"})
    file: Path | None = field(default=None, metadata={"help": "stylus .npz file (replay)"})
    rate_hz: float = field(default=100.0, metadata={"help": "control rate"})
    lockstep: bool = field(default=False, metadata={"help": "the server runs in lockstep"})
    timeout_s: float = field(default=60.0, metadata={"help": "give up after this long"})
    save_stylus: Path | None = field(default=None, metadata={"help": "write the stylus motion"})
    accept_offer: bool = field(
        default=False,
        metadata={"help": "accept the intention service's offer and let it complete the task"},
    )
    home: bool = field(
        default=True,
        metadata={
            "help": "first bring the arm home and to rest, where the demonstrations start "
            "(skipped while another client holds the lease)"
        },
    )

    def __post_init__(self) -> None:
        for name in ("timeout_s", "rate_hz"):
            if not getattr(self, name) > 0:
                raise ConfigError(name, getattr(self, name), "must be > 0")
        if self.device == "replay" and self.file is None:
            raise ConfigError("file", None, "--device replay needs --file F.npz")
        if self.device == "scripted" and not self.task:
            raise ConfigError(
                "task", "", "--device scripted needs --task (see telesdm demo --list-tasks)"
            )


def main(cfg: OperatorConfig) -> int:
    """Run the operator until the task is done (0), or the device stops / time runs out (1)."""

    bus = cfg.bus.or_default(connect=(DEFAULT_ENDPOINT,))
    tcfg = TeleopConfig(rate_hz=cfg.rate_hz)
    with (
        open_session(bus) as session,
        RobotLink(session, robot=bus.robot, client_id=new_client_id("operator")) as link,
    ):
        if not link.wait_for_server(10.0):
            log.error("no robot server at %s", list(bus.connect) or list(bus.listen))
            return 1
        info = link.info()  # one query: each reply carries the URDF
        # The server's scene: the scripted operator plans in it and the task is checked in it.
        scene = Scene.from_dict(info.scene) if info.scene else Scene.load()
        recording = load_stylus(cfg.file) if cfg.device == "replay" and cfg.file else None
        task = cfg.task
        if not task and recording is not None:
            task = str(recording.meta.get("task", ""))
        if task:
            scene.task(task)  # unknown task -> ConfigError naming the known ones, before begin
        if cfg.device == "scripted":
            device = make_device(
                "scripted",
                task=cfg.task,
                skill=cfg.skill,
                operator=cfg.operator,
                seed=cfg.seed,
                realtime=not cfg.lockstep,
                dt_s=1.0 / cfg.rate_hz,
                scene=scene,
            )
        elif cfg.device == "replay":
            device = make_device(
                "replay",
                file=cfg.file,
                realtime=not cfg.lockstep,
                step_s=1.0 / cfg.rate_hz,
                recording=recording,
            )
        else:
            device = make_device(cfg.device)
        loop = TeleopLoop(link, device, config=tcfg)
        if isinstance(device, ScriptedDevice):
            device.mapping_factory = loop.mapping_factory
        if cfg.home:
            go_home(loop, info.q_home, lockstep=cfg.lockstep)
        if cfg.accept_offer:
            return _assisted(cfg, link, loop, scene, task)
        done = False
        st = None
        done_here = FreshTouch(scene, task)
        try:
            loop.begin(timeout_s=10.0)  # connects the device: stopped in finally, whatever
            t_end = time.monotonic() + cfg.timeout_s
            period = 1.0 / cfg.rate_hz
            while time.monotonic() < t_end:
                t0 = time.monotonic()
                st = loop.tick(lockstep=cfg.lockstep) or link.state()
                if done_here(st):
                    done = True
                    break
                if loop.device_stopped:
                    log.info("the device stopped before the task was done")
                    break
                if not cfg.lockstep:
                    time.sleep(max(0.0, period - (time.monotonic() - t0)))
        finally:
            loop.stop()
        if isinstance(device, ScriptedDevice) and cfg.save_stylus and device.stylus is not None:
            save_stylus(cfg.save_stylus, device.stylus)
            log.info("stylus motion written to %s", cfg.save_stylus)
        lat = loop.stats.latency_p50_ms()
        load = _overload(loop, device)
        if done and st is not None:
            print(
                f"task {task} done: touched {st.touched} from {st.side}; "
                f"latency p50 {lat:.2f} ms{load}"
            )
            return 0
        print(f"task {task or '?'} not done; counters {loop.stats.counters}{load}")
        return 1


def _overload(loop: TeleopLoop, device: object) -> str:
    """``"; overloaded: ..."`` when the loop was late or overran (:meth:`TeleopStats.overload`),
    with how long a scripted operator waited for the arm and how the renewals fared, else
    ``""`` (or only the wait, when it was half a second or more)."""
    line = loop.stats.overload()
    if isinstance(device, ScriptedDevice) and (line or device.waited_s >= 0.5):
        waited = f"the operator waited {device.waited_s:.1f} s for the arm"
        line = f"{line}; {waited}" if line else waited
    lease = loop.link.lease_stats
    if line and lease.get("renewals"):
        line += (
            f"; lease renewals {lease['renewals']}, slowest answered in "
            f"{lease.get('slowest_ms', 0)} ms, {lease.get('unanswered', 0)} unanswered, "
            f"{lease.get('ran_out_here', 0)} after it ran out here"
        )
    return f"; {line}" if line else ""


def _assisted(
    cfg: OperatorConfig, link: RobotLink, loop: TeleopLoop, scene: Scene, task: str
) -> int:
    """Drive until the intention service offers, accept, wait for its completion."""

    deadline = time.monotonic() + cfg.timeout_s
    with IntentClient(link.session, robot=link.robot, client_id=link.client_id) as intent:
        try:
            loop.begin(timeout_s=10.0)
        except BaseException:
            loop.stop()
            raise
        offered, why = drive_until_offer(loop, intent, scene, task, deadline, cfg.lockstep)
        if not offered:
            print(f"no completion: {why}")
            return 1
        print(f"offer: complete {offered!r}; accepting", flush=True)
        outcome = accept_and_wait(intent, link, offered, task, deadline)
        print(outcome.message)
        return 0 if outcome.ok else 1
