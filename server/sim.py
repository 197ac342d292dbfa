"""The simulated PA10-6C and its task scene in pybullet (DIRECT mode, headless).

:class:`ArmSim` owns one private pybullet client: the PA10-6C URDF of
:mod:`telesdm.kinematics`, the floor, and the scene's fixtures and objects as static bodies.
Joint-position control that keeps the arm's own speed within ``v_max`` and its angles within the
limits: a setpoint that accelerates and brakes at most ``ACCEL_MAX``, tracked by pybullet's
position controller, whose velocity is capped at ``v_max``. The tool's contacts give the contact
force and the touched object and side. Details: "Simulation" in ``docs/server.md``.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib.util
import math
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

__all__ = ["ACCEL_MAX", "LIMIT_MARGIN_RAD", "ArmReading", "ArmSim", "default_urdf_path"]

_TOOL_LINKS = ("tool", "tool_tip")

ACCEL_MAX = (30.0, 10.0, 12.0, 300.0, 300.0, 300.0)
"""How fast the setpoint of each joint (S1 .. W2) may speed up and brake, rad/s^2: about half of
what the PA10-6C's motors reach from the home pose (S1 68, S2 36 against gravity, E1 44, E2 665,
W1 877 rad/s^2), so that the arm can brake as its setpoint does, also stretched out with every
joint moving. Table 4.1 of the thesis gives no acceleration."""

LIMIT_MARGIN_RAD = 1e-4
"""The setpoint stays this far inside the joint limits (0.1 mrad; the arm tracks it to a few
µrad), so that the arm itself never passes one."""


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
        accel_max: Acceleration limit of each joint's setpoint, rad/s^2 (default
            :data:`ACCEL_MAX`).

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
        accel_max: tuple[float, ...] = ACCEL_MAX,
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
        self.accel_max = self._checked_accel(accel_max)
        self.object_ids: dict[int, str] = {}
        self._build_scene()
        for k, (j, qj) in enumerate(zip(self._joints, self.q_home, strict=True)):
            p.resetJointState(self.robot, j, float(qj), 0.0)
            # The position motor's velocity is capped at v_max: pybullet keeps the cap for the
            # joint through later setJointMotorControlArray calls (which cannot set it).
            p.setJointMotorControl2(
                self.robot,
                j,
                p.POSITION_CONTROL,
                targetPosition=float(qj),
                force=float(self.limits.effort[k]),
                maxVelocity=float(self.limits.v_max[k]),
            )
            p.enableJointForceTorqueSensor(self.robot, j, True)
        self._lo = self.limits.q_min + LIMIT_MARGIN_RAD  # where the setpoint may go
        self._hi = self.limits.q_max - LIMIT_MARGIN_RAD
        # The setpoint's kernel runs on lists of floats (six joints: 6x faster than numpy).
        self._setpoint = self.q_home.tolist()
        self._velocity = [0.0] * self.n_joints  # of the setpoint, rad/s
        self._goal = self.q_home.copy()
        self._target = self.q_home.tolist()  # the goal, LIMIT_MARGIN_RAD inside the limits
        self._effort = self.limits.effort.tolist()
        self._motors_set = False  # whether the motors already hold the setpoint at rest
        self._joint_consts = [  # per joint: a (rad/s^2), a dt (rad/s), (a dt / 2)^2, v_max
            (a, a * self.dt, (0.5 * a * self.dt) ** 2, v)
            for a, v in zip(self.accel_max.tolist(), self.limits.v_max.tolist(), strict=True)
        ]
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

    def _checked_accel(self, accel_max: tuple[float, ...]) -> np.ndarray:
        a = np.asarray(accel_max, dtype=float)
        if a.shape != (self.n_joints,) or not np.all(a > 0):
            raise ConfigError("accel_max", tuple(accel_max), f"expected {self.n_joints} values > 0")
        return a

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
        self._target = np.clip(self._goal, self._lo, self._hi).tolist()

    def hold(self) -> None:
        """Stop where the setpoint is now: the goal becomes the current setpoint, which stops
        at once (the arm brakes as hard as its motors allow, within the limits)."""
        self._goal = np.array(self._setpoint)
        self._target = list(self._setpoint)
        self._velocity = [0.0] * self.n_joints

    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` steps, the setpoint moving towards the goal within the
        velocity and acceleration limits and braking in time to stop at it."""
        p, dt = self._p, self.dt
        for _ in range(n):
            start = self._setpoint
            velocity = self._setpoint_velocity()  # rad/s, over this step
            self._setpoint = [x + v * dt for x, v in zip(start, velocity, strict=True)]
            resting = start == self._setpoint
            if not (resting and self._motors_set):
                self._set_motors(start, velocity)
            self._motors_set = resting
            p.stepSimulation()
            self.steps += 1
            self._reading = None

    def _set_motors(self, start: list[float], velocity: list[float]) -> None:
        # The motor tracks the setpoint at the start of the step moving at `velocity`: with the
        # position at the end of the step it would run one step ahead of it (and past a limit).
        p = self._p
        p.setJointMotorControlArray(
            self.robot,
            self._joints,
            p.POSITION_CONTROL,
            targetPositions=start,
            targetVelocities=velocity,
            forces=self._effort,
            positionGains=self._kp,
            velocityGains=self._kd,
        )

    def _setpoint_velocity(self) -> list[float]:
        """The setpoint's velocity over the next step, rad/s, one per joint.

        Per joint: towards the goal (kept ``LIMIT_MARGIN_RAD`` inside the limits), at most
        ``v_max``, changing by at most ``accel_max * dt`` per step, and no faster than a stop
        within the remaining distance allows (``v^2 / 2a + v dt / 2 <= d``). Braking for a goal
        that came closer may carry the setpoint past it (it then comes back), never past a
        joint limit: it stops within the distance it was braking for.
        """
        if self._target == self._setpoint and not any(self._velocity):
            return self._velocity  # at rest on the goal (the common case)
        dt = self.dt
        out = []
        for goal, x, v, (a, a_dt, half_sq, v_max) in zip(
            self._target, self._setpoint, self._velocity, self._joint_consts, strict=True
        ):
            sign = 1.0 if goal >= x else -1.0
            dist = (goal - x) * sign  # rad, >= 0
            toward = v * sign  # speed towards the goal; < 0: moving away from it
            stoppable = math.sqrt(half_sq + 2.0 * a * dist) - 0.5 * a_dt  # fastest to stop in dist
            speed = max(min(stoppable, v_max, toward + a_dt), toward - a_dt)
            if speed * dt >= dist and speed <= stoppable:  # the last step of an approach
                speed = dist / dt
            out.append(speed * sign)
        self._velocity = out
        return out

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
            setpoint=np.array(self._setpoint),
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
        self._setpoint = q.tolist()
        self._velocity = [0.0] * self.n_joints
        self._goal = q.copy()
        self._target = q.tolist()
        self._motors_set = False
        self._reading = None

    def close(self) -> None:
        """Disconnect the pybullet client."""
        try:
            self._p.disconnect()
        except pybullet.error:
            pass
