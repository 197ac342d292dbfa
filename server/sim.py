"""The simulated PA10-6C and its task scene in pybullet (DIRECT mode, headless).

:class:`ArmSim` owns one private pybullet client: the PA10-6C URDF of
:mod:`telesdm.kinematics`, the floor, and the scene's fixtures and objects as static bodies.
Joint-position control under the velocity limits (a setpoint moving at most ``v_max * dt`` per
step, tracked by pybullet's position controller); the tool's contacts give the contact force
and the touched object and side. Details: "Simulation" in ``docs/server.md``.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib.util
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

from telesdm.errors import ConfigError
from telesdm.protocol.scene import Scene
from telesdm.server.config import DEFAULT_Q_HOME

__all__ = ["ArmReading", "ArmSim", "default_urdf_path"]

_TOOL_LINKS = ("tool", "tool_tip")


def default_urdf_path() -> Path:
    """Path of the PA10-6C URDF shipped with :mod:`telesdm.kinematics`.

    Found through the package's import spec, without importing it (and Pinocchio with it).
    """
    spec = importlib.util.find_spec("telesdm.kinematics")
    if spec is None or not spec.submodule_search_locations:
        raise ConfigError("urdf", "telesdm.kinematics", "package not found")
    return Path(next(iter(spec.submodule_search_locations))) / "data" / "pa10_6c.urdf"


@contextlib.contextmanager
def _c_stdout_to(target: str | int) -> Iterator[None]:
    """Point file descriptor 1 to ``target`` (a path, or a descriptor to duplicate) for the
    block: pybullet's C code prints on it (``argv[0]=`` on connect, ``b3Error`` lines on a bad
    URDF), which would land in the stdout of ``telesdm demo`` and the other commands."""
    try:
        sys.stdout.flush()
        libc = ctypes.CDLL(None)
        saved = os.dup(1)
    except (OSError, AttributeError, ValueError):  # no fd 1 (or no sys.stdout): nothing to hide
        yield
        return
    fd = os.open(target, os.O_WRONLY) if isinstance(target, str) else os.dup(target)
    try:
        os.dup2(fd, 1)
        try:
            yield
        finally:
            libc.fflush(None)  # C's stdout buffer, still pointing to the target
            os.dup2(saved, 1)
    finally:
        os.close(fd)
        os.close(saved)


def _direct_client() -> BulletClient:
    """A pybullet DIRECT client, without the ``argv[0]=`` line its connect prints."""
    with _c_stdout_to(os.devnull):
        return BulletClient(connection_mode=pybullet.DIRECT)


@dataclass(frozen=True, kw_only=True)
class ArmReading:
    """One reading of the simulated arm (float64 arrays).

    Attributes:
        q, dq, tau: Joint positions (rad), velocities (rad/s), motor torques (N m); shape (6,).
        setpoint: The velocity-limited setpoint the motors track now; shape (6,).
        tool_pos: Tool-tip position in the world frame, metres; shape (3,).
        tool_quat: Tool-tip orientation, quaternion (w, x, y, z); shape (4,).
        force: Total contact force on the tool, world frame, newtons; shape (3,).
        touched: The scene object the tool presses on hardest, or ``""``.
        side: The side of ``touched`` the contact lies on, or ``""``.
    """

    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    setpoint: np.ndarray
    tool_pos: np.ndarray
    tool_quat: np.ndarray
    force: np.ndarray
    touched: str = ""
    side: str = ""


@dataclass
class _Limits:
    names: list[str]
    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    effort: np.ndarray = field(default_factory=lambda: np.zeros(0))


class ArmSim:
    """The PA10-6C in a pybullet world with the task scene.

    Args:
        scene: The task scene to build.
        physics_hz: Physics step rate; one :meth:`step` advances ``1 / physics_hz`` seconds.
        urdf_path: The robot's URDF (default: the PA10-6C of :mod:`telesdm.kinematics`).
        q_home: Start configuration, shape (6,), rad (default: ``DEFAULT_Q_HOME``).
        position_gain: pybullet position-control gain ``Kp`` (0..1, per step).
        velocity_gain: pybullet position-control gain ``Kd``.

    Example:
        >>> sim = ArmSim(Scene.load())
        >>> sim.set_goal(sim.q_home)
        >>> sim.step(10)
        >>> sim.read().q.shape
        (6,)
        >>> sim.close()
    """

    def __init__(
        self,
        scene: Scene,
        *,
        physics_hz: float = 1000.0,
        urdf_path: str | Path | None = None,
        q_home: np.ndarray | tuple[float, ...] | None = None,
        position_gain: float = 0.3,
        velocity_gain: float = 1.0,
    ) -> None:
        if not physics_hz > 0:
            raise ConfigError("physics_hz", physics_hz, "must be > 0")
        self.scene = scene
        self.dt = 1.0 / physics_hz
        self.urdf_path = Path(urdf_path) if urdf_path is not None else default_urdf_path()
        if not self.urdf_path.is_file():
            raise ConfigError("urdf", str(self.urdf_path), "no such file")
        self._p = _direct_client()
        try:
            self._load_robot()
            self.q_home = self._checked_home(DEFAULT_Q_HOME if q_home is None else q_home)
        except BaseException:
            self.close()
            raise
        p = self._p
        self._tip = self._links["tool_tip"]
        self._tool_links = {self._links[n] for n in _TOOL_LINKS if n in self._links}
        self._kp = [position_gain] * self.n_joints
        self._kd = [velocity_gain] * self.n_joints
        self.object_ids: dict[int, str] = {}
        self._build_scene()
        for j, qj in zip(self._joints, self.q_home, strict=True):
            p.resetJointState(self.robot, j, float(qj), 0.0)
            # Disable the default velocity motors so POSITION_CONTROL alone drives the joints.
            p.setJointMotorControl2(self.robot, j, p.VELOCITY_CONTROL, force=0.0)
            p.enableJointForceTorqueSensor(self.robot, j, True)
        self._setpoint = self.q_home.copy()
        self._goal = self.q_home.copy()
        self.steps = 0
        self._reading: ArmReading | None = None  # read() of the current physics state

    # ---------------------------------------------------------------------------------------

    def _load_robot(self) -> None:
        p = self._p
        p.setGravity(0.0, 0.0, -9.81)
        p.setTimeStep(self.dt)
        try:
            with _c_stdout_to(2):  # its warnings and errors (bad XML: which line) to stderr
                self.robot = p.loadURDF(
                    str(self.urdf_path), basePosition=(0, 0, 0), useFixedBase=True, flags=0
                )
        except pybullet.error as exc:  # a missing mesh, bad XML, not a URDF
            raise ConfigError("urdf", str(self.urdf_path), f"cannot load the URDF ({exc})") from exc
        self._joints, self._links, self.limits = self._read_joints()
        self.joint_names = self.limits.names
        self.n_joints = len(self._joints)

    def _checked_home(self, q_home: np.ndarray | tuple[float, ...]) -> np.ndarray:
        """``q_home`` as an array; a home pose outside the joint limits is a configuration
        error (it used to be clipped silently)."""
        q = np.asarray(q_home, dtype=float)
        if q.shape != (self.n_joints,):
            raise ConfigError("q_home", tuple(q_home), f"expected {self.n_joints} joint angles")
        lo, hi = self.limits.q_min, self.limits.q_max
        for name, v, a, b in zip(self.joint_names, q, lo, hi, strict=True):
            if not a - 1e-9 <= v <= b + 1e-9:
                raise ConfigError(
                    "q_home",
                    tuple(float(x) for x in q),
                    f"joint {name} = {v:g} rad outside its limits [{a:.4g}, {b:.4g}]",
                )
        return self.clip(q)

    def _read_joints(self) -> tuple[list[int], dict[str, int], _Limits]:
        p = self._p
        joints, links = [], {}
        names, lo, hi, vmax, effort = [], [], [], [], []
        for j in range(p.getNumJoints(self.robot)):
            info = p.getJointInfo(self.robot, j)
            links[info[12].decode()] = j
            if info[2] == p.JOINT_REVOLUTE:
                joints.append(j)
                names.append(info[1].decode())
                lo.append(info[8])
                hi.append(info[9])
                effort.append(info[10])
                vmax.append(info[11])
        if "tool_tip" not in links:
            raise ConfigError("urdf", str(self.urdf_path), "no link named tool_tip")
        return (
            joints,
            links,
            _Limits(names, np.array(lo), np.array(hi), np.array(vmax), np.array(effort)),
        )

    def _build_scene(self) -> None:
        p = self._p
        floor = p.createCollisionShape(p.GEOM_PLANE)
        p.createMultiBody(0, floor, basePosition=(0, 0, self.scene.floor_z))
        for fx in self.scene.fixtures:
            half = [s / 2 for s in fx.size]
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half)
            p.createMultiBody(0, col, basePosition=fx.center)
        for obj in self.scene.objects:
            col = p.createCollisionShape(p.GEOM_SPHERE, radius=obj.radius)
            body = p.createMultiBody(0, col, basePosition=obj.center)
            self.object_ids[body] = obj.name

    # ---------------------------------------------------------------------------------------

    def clip(self, q: np.ndarray) -> np.ndarray:
        """Clip joint positions, shape (6,), into the joint limits."""
        return np.clip(q, self.limits.q_min, self.limits.q_max)

    @property
    def goal(self) -> np.ndarray:
        """The joint target being approached, shape (6,), rad."""
        return self._goal.copy()

    def set_goal(self, q: np.ndarray) -> None:
        """Set the joint target, shape (6,), rad; clipped into the joint limits."""
        self._goal = self.clip(np.asarray(q, dtype=float))

    def hold(self) -> None:
        """Stop where the setpoint is now: the goal becomes the current setpoint."""
        self._goal = self._setpoint.copy()

    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` steps, moving the setpoint towards the goal at most
        ``v_max * dt`` per step."""
        p = self._p
        max_step = self.limits.v_max * self.dt
        for _ in range(n):
            delta = np.clip(self._goal - self._setpoint, -max_step, max_step)
            self._setpoint = self._setpoint + delta
            p.setJointMotorControlArray(
                self.robot,
                self._joints,
                p.POSITION_CONTROL,
                targetPositions=self._setpoint.tolist(),
                targetVelocities=(delta / self.dt).tolist(),
                forces=self.limits.effort.tolist(),
                positionGains=self._kp,
                velocityGains=self._kd,
            )
            p.stepSimulation()
            self.steps += 1
            self._reading = None

    def read(self) -> ArmReading:
        """The arm's state after the last step.

        Cached until the next :meth:`step` or :meth:`reset`: reading the joints, the tool pose
        and the contacts costs about 15 µs warm and 50 µs after an idle period, so the
        server reads right after stepping, off the command path. The arrays are shared
        between callers; do not modify them.
        """
        if self._reading is None:
            self._reading = self._read()
        return self._reading

    def _read(self) -> ArmReading:
        p = self._p
        states = p.getJointStates(self.robot, self._joints)
        q = np.array([s[0] for s in states])
        dq = np.array([s[1] for s in states])
        tau = np.array([s[3] for s in states])
        link = p.getLinkState(self.robot, self._tip, computeForwardKinematics=True)
        pos = np.array(link[4])
        x, y, z, w = link[5]
        force = np.zeros(3)
        best_name, best_side, best_f = "", "", 0.0
        for c in p.getContactPoints(bodyA=self.robot):
            if c[3] not in self._tool_links or c[8] > 1e-4:
                continue
            # c[7]: contact normal on B pointing towards A; c[9]: normal force (N).
            f = float(c[9])
            force += f * np.asarray(c[7])
            name = self.object_ids.get(c[2], "")
            if name and f >= best_f:
                best_name, best_f = name, f
                best_side = self.scene.classify_side(name, np.asarray(c[6]))
        return ArmReading(
            q=q,
            dq=dq,
            tau=tau,
            setpoint=self._setpoint.copy(),
            tool_pos=pos,
            tool_quat=np.array([w, x, y, z]),
            force=force,
            touched=best_name,
            side=best_side,
        )

    def reset(self, q: np.ndarray | None = None) -> None:
        """Teleport the arm to ``q`` (default: home) at rest; goal and setpoint follow."""
        q = self.q_home if q is None else self.clip(np.asarray(q, dtype=float))
        for j, qj in zip(self._joints, q, strict=True):
            self._p.resetJointState(self.robot, j, float(qj), 0.0)
        self._setpoint = q.copy()
        self._goal = q.copy()
        self._reading = None

    def close(self) -> None:
        """Disconnect the pybullet client."""
        try:
            self._p.disconnect()
        except pybullet.error:
            pass
