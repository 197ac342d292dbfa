"""``telesdm demo``: the robot server, the intention service and the viewer in one command.

Usage::

    telesdm demo                                   # open the printed URL in a browser
    telesdm demo --headless --task bottom_object   # a scripted operator; exit 0 on completion
    telesdm demo --list-tasks

One process on loopback. The intention service starts from the memory shipped for the default
scene; what it learns goes into the cache ($TELESDM_CACHE, default ~/.cache/telesdm).
"""

from __future__ import annotations

import logging
import threading
import time

from telesdm.client.assisted import accept_and_wait, drive_until_offer
from telesdm.client.devices import make_device
from telesdm.client.devices.scripted import ScriptedDevice
from telesdm.client.teleop import TeleopConfig, TeleopLoop
from telesdm.client.viewer import Viewer, ViewerConfig
from telesdm.commands.demo_config import DemoConfig
from telesdm.commands.watch import EstimatePrinter
from telesdm.intent.config import IntentConfig
from telesdm.intent.learning import shipped_memory_path
from telesdm.intent.service import IntentService
from telesdm.protocol.bus import DEFAULT_ENDPOINT, BusConfig, new_client_id, open_session, zenoh
from telesdm.protocol.dataset import default_dataset_dir
from telesdm.protocol.intent_link import IntentClient
from telesdm.protocol.robot_link import RobotLink
from telesdm.protocol.scene import Scene
from telesdm.recording import record_dataset
from telesdm.server.config import ServerConfig
from telesdm.server.robot import RobotServer

__all__ = ["DemoConfig", "main"]

log = logging.getLogger(__name__)


def main(cfg: DemoConfig) -> int:
    """Run the demo until interrupted, or headless until the offered task is completed.

    The memory is loaded (the cache's, else the one shipped for the default scene; recorded
    and trained only when neither serves) before the embedded real-time server starts. Headless, a scripted operator drives, the live
    estimates are printed as they change, and the operator accepts the service's offer.

    Returns:
        0 when the offered task was the operator's and the completion touched the task's object
        from its required side; 1 otherwise; 0 after ``--list-tasks``.
    """
    scene = Scene.load(cfg.scene)
    if cfg.list_tasks:
        print("\n".join(scene.task_names))
        return 0

    bus = cfg.bus.or_default(listen=(DEFAULT_ENDPOINT,))
    with open_session(bus) as session:
        server = RobotServer(ServerConfig(bus=bus, scene=cfg.scene), session)
        server.check_bus()  # refuse a bus that has a server for this robot, before recording
        service = IntentService(
            IntentConfig(bus=bus, memory=cfg.memory), session, record=record_dataset
        )
        if not (
            service.store.path.exists()
            or shipped_memory_path().is_file()
            or (default_dataset_dir() / "index.json").is_file()
        ):
            print(
                f"no memory to start from: recording demonstrations (a few minutes), training"
                f" {service.store.path}",
                flush=True,
            )
        # Before the real-time server starts: the first run's recording (its own lockstep
        # server) and training then have the cores to themselves.
        service.clf = service.load_memory()
        server.start()
        try:
            with service:
                if cfg.headless:
                    return _headless(cfg, session, bus, scene)
                return _interactive(cfg, session, bus)
        finally:
            server.stop()


def _interactive(cfg: DemoConfig, session: zenoh.Session, bus: BusConfig) -> int:

    with Viewer(session, ViewerConfig(robot=bus.robot, host=cfg.host, port=cfg.port)) as viewer:
        print(f"viewer: {viewer.url}", flush=True)
        print("drag the gizmo at the tool tip; accept the offer when it lights up (Ctrl-C quits)")
        threading.Event().wait(cfg.duration_s if cfg.duration_s > 0 else None)
    return 0


def _headless(cfg: DemoConfig, session: zenoh.Session, bus: BusConfig, scene: Scene) -> int:

    t0 = time.monotonic()
    deadline = t0 + cfg.timeout_s
    with (
        RobotLink(session, robot=bus.robot, client_id=new_client_id("operator")) as link,
        IntentClient(session, robot=bus.robot) as intent,
    ):
        if not link.wait_for_server(10.0):
            print("no robot server")
            return 1
        intent.on_estimate(EstimatePrinter(t0))
        device = make_device(
            "scripted",
            task=cfg.task,
            skill=cfg.skill,
            operator="demo",
            seed=cfg.seed,
            realtime=True,
            scene=scene,  # plan in the server's scene (--scene), not the default one
        )
        loop = TeleopLoop(link, device, config=TeleopConfig())
        if isinstance(device, ScriptedDevice):
            device.mapping_factory = loop.mapping_factory
        loop.begin(timeout_s=10.0)
        offered, why = drive_until_offer(loop, intent, scene, cfg.task, deadline)
        if not offered:
            print(f"{why} ({time.monotonic() - t0:.1f} s)")
            return 1
        print(f"offer: complete {offered!r}; accepting", flush=True)
        outcome = accept_and_wait(intent, link, offered, cfg.task, deadline)
        print(outcome.message)
        print("RESULT:", "recognised and completed" if outcome.ok else "FAILED", flush=True)
        return 0 if outcome.ok else 1
