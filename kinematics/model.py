"""Robot models: a serial arm loaded from a URDF, with FK and Jacobians through Pinocchio.

>>> model = RobotModel.pa10()
>>> model.joint_names
('S1', 'S2', 'E1', 'E2', 'W1', 'W2')
>>> pos, rot = model.fk(model.q_home)
>>> bool(np.allclose(rot @ rot.T, np.eye(3)))
True
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin

from telesdm.kinematics import _chain
from telesdm.kinematics.errors import InvalidInputError, ModelError

PA10_URDF = "pa10_6c.urdf"
"""File name of the PA10-6C URDF shipped in ``telesdm/kinematics/data``."""

PA10_TIP_FRAME = "tool_tip"

PA10_Q_HOME = np.deg2rad([0.0, 30.0, 90.0, 0.0, 60.0, 0.0])
"""PA10 neutral pose: upper arm tilted 30° forward, elbow bent 90°, tool pointing straight down
with its tip about 0.64 m in front of the base, 0.30 m above it. Far from the singular
zero pose (arm straight up), from the stretched elbow and from the wrist singularity (W1 = 0)."""

_REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")


def check_vector(name: str, value: object, size: int) -> np.ndarray:
    """Return ``value`` as a finite float64 array of shape (size,), or raise.

    Raises:
        InvalidInputError: on a wrong shape or a NaN/inf entry.
    """
    if isinstance(value, np.ndarray) and value.dtype == np.float64 and value.flags.c_contiguous:
        arr = value  # the common case: no copy, and the caller's object is kept
    else:
        arr = np.ascontiguousarray(value, dtype=np.float64)
    if arr.shape != (size,):
        raise InvalidInputError(name, arr.shape, (size,), "wrong shape")
    if not _chain.all_finite(arr):
        raise InvalidInputError(name, arr.shape, (size,), f"not finite: {arr.tolist()}")
    return arr


def check_rotation(name: str, value: object, atol: float = 1e-6) -> np.ndarray:
    """Return ``value`` as a finite, orthonormal (3, 3) rotation matrix, or raise.

    Raises:
        InvalidInputError: on a wrong shape, NaN/inf, or a matrix that is not a rotation.
    """
    arr = np.ascontiguousarray(value, dtype=np.float64)
    if arr.shape != (3, 3):
        raise InvalidInputError(name, arr.shape, (3, 3), "wrong shape")
    if not _chain.rotation_defect(arr) <= atol:  # inf for NaN/inf entries
        reason = "not finite" if not _chain.all_finite(arr) else "not a rotation matrix"
        raise InvalidInputError(name, arr.shape, (3, 3), reason)
    return arr


class RobotModel:
    """A serial arm of revolute joints from base to a tip frame.

    Pinocchio is the reference implementation of FK and Jacobians (:meth:`fk`,
    :meth:`jacobian`); the IK solvers use a compiled copy of the same chain
    (:attr:`chain`), which the tests check against Pinocchio.

    Use :meth:`pa10` for the shipped PA10-6C or :meth:`from_urdf` for any other arm; joints
    that do not move the tip frame (e.g. gripper fingers) are locked at their neutral value.

    Attributes:
        urdf_path: The URDF file.
        tip_frame: Name of the frame whose pose FK returns.
        joint_names: Names of the n joints from base to tip.
        q_min, q_max: Joint limits, arrays of shape (n,), rad.
        v_max: Joint velocity limits, array of shape (n,), rad/s.
        q_home: A neutral, non-singular start pose within the limits, array of shape (n,), rad.
        pin_model: The (reduced) Pinocchio model.
    """

    def __init__(self, urdf_path: Path, tip_frame: str, q_home: np.ndarray | None = None) -> None:
        self.urdf_path = Path(urdf_path)
        self.tip_frame = tip_frame
        if not self.urdf_path.is_file():
            raise ModelError(self.urdf_path, "no such file")
        try:
            full = pin.buildModelFromUrdf(str(self.urdf_path))
        except (RuntimeError, ValueError) as exc:
            raise ModelError(self.urdf_path, f"Pinocchio cannot load it: {exc}") from exc
        if not full.existFrame(tip_frame):
            names = [f.name for f in full.frames]
            raise ModelError(self.urdf_path, f"no frame {tip_frame!r}; frames: {names}")
        parent = full.frames[full.getFrameId(tip_frame)].parentJoint
        support = set(full.supports[parent])
        locked = [j for j in range(1, full.njoints) if j not in support]
        model = pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full
        for j in range(1, model.njoints):
            kind = model.joints[j].shortname()
            if kind not in _REVOLUTE or model.parents[j] != j - 1:
                raise ModelError(
                    self.urdf_path,
                    f"joint {model.names[j]!r} ({kind}) is not a serial revolute joint",
                )
        self.pin_model = model
        self._data = model.createData()
        self._tip_id = model.getFrameId(tip_frame)
        n = model.nq
        self.n_joints = n
        self.joint_names = tuple(model.names[1:])
        self.q_min = np.array(model.lowerPositionLimit, dtype=np.float64)
        self.q_max = np.array(model.upperPositionLimit, dtype=np.float64)
        self.v_max = np.array(model.velocityLimit, dtype=np.float64)
        if not (np.all(np.isfinite(self.q_min)) and np.all(self.q_min < self.q_max)):
            raise ModelError(self.urdf_path, "every joint needs finite limits lower < upper")
        self.chain = self._extract_chain()
        if q_home is None:
            q_home = self._default_home()
        self.q_home = self.clip(check_vector("q_home", q_home, n))

    @classmethod
    def pa10(cls) -> RobotModel:
        """The Mitsubishi PA10-6C shipped with telesdm (tip frame ``tool_tip``)."""
        path = Path(str(resources.files("telesdm.kinematics") / "data" / PA10_URDF))
        return cls(path, PA10_TIP_FRAME, q_home=PA10_Q_HOME)

    @classmethod
    def from_urdf(
        cls, path: str | Path, tip_frame: str, q_home: np.ndarray | None = None
    ) -> RobotModel:
        """Load any serial arm of revolute joints.

        Args:
            path: URDF file.
            tip_frame: Frame (link or fixed joint) whose pose FK returns.
            q_home: Start pose, array of shape (n,), rad; default: the middle of the joint
                range nudged away from zero (see :meth:`_default_home`).

        Raises:
            ModelError: missing file or frame, or a joint that is not revolute.
        """
        return cls(Path(path), tip_frame, q_home=q_home)

    # -- forward kinematics -------------------------------------------------------------------

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tip position (3,) in m and rotation (3, 3) in the base frame, through Pinocchio."""
        q = check_vector("q", q, self.n_joints)
        pin.forwardKinematics(self.pin_model, self._data, q)
        placement = pin.updateFramePlacement(self.pin_model, self._data, self._tip_id)
        return np.array(placement.translation), np.array(placement.rotation)

    def fk_pose(self, q: np.ndarray) -> np.ndarray:
        """Tip pose as a homogeneous transform, array of shape (4, 4)."""
        pos, rot = self.fk(q)
        pose = np.eye(4)
        pose[:3, :3] = rot
        pose[:3, 3] = pos
        return pose

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Tip-frame Jacobian, array of shape (6, n), LOCAL_WORLD_ALIGNED, rows [linear; angular]."""
        q = check_vector("q", q, self.n_joints)
        return np.array(
            pin.computeFrameJacobian(
                self.pin_model, self._data, q, self._tip_id, pin.LOCAL_WORLD_ALIGNED
            )
        )

    def fk_fast(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Tip position (3,), rotation (3, 3) and Jacobian (6, n) from the compiled chain."""
        q = check_vector("q", q, self.n_joints)
        pos, rot, jac = np.empty(3), np.empty((3, 3)), np.empty((6, self.n_joints))
        _chain.fk_jac_into(q, *self.chain, pos, rot, jac, True)
        return pos, rot, jac

    def fk_batch(self, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tip positions (m, 3) and rotations (m, 3, 3) of ``qs`` (m, n), compiled chain.

        Raises:
            InvalidInputError: ``qs`` not of shape (m, n) or not finite.
        """
        arr = np.ascontiguousarray(qs, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != self.n_joints:
            raise InvalidInputError("qs", arr.shape, (-1, self.n_joints), "wrong shape")
        if not np.all(np.isfinite(arr)):
            raise InvalidInputError("qs", arr.shape, (-1, self.n_joints), "not finite")
        return _chain.fk_batch(arr, *self.chain)  # type: ignore[no-any-return]

    # -- limits -------------------------------------------------------------------------------

    def clip(self, q: np.ndarray) -> np.ndarray:
        """``q`` clipped into the joint limits, array of shape (n,)."""
        return np.clip(np.asarray(q, dtype=np.float64), self.q_min, self.q_max)

    def within_limits(self, q: np.ndarray, atol: float = 0.0) -> bool:
        """True if every joint of ``q`` lies within its limits (with tolerance ``atol`` rad)."""
        q = np.asarray(q, dtype=np.float64)
        return bool(np.all(q >= self.q_min - atol) and np.all(q <= self.q_max + atol))

    def random_configurations(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """``size`` configurations drawn uniformly within the limits, array of shape (size, n)."""
        return rng.uniform(self.q_min, self.q_max, size=(size, self.n_joints))

    # -- internals ----------------------------------------------------------------------------

    def _extract_chain(self) -> _chain.Chain:
        """The chain arrays for :mod:`telesdm.kinematics._chain` (see its docstring)."""
        model, n = self.pin_model, self.n_joints
        rots = np.empty((n, 3, 3))
        trans = np.empty((n, 3))
        axes = np.empty((n, 3))
        data = model.createData()
        q0 = np.zeros(n)
        pin.computeJointJacobians(model, data, q0)
        for i in range(n):
            placement = model.jointPlacements[i + 1]
            rots[i] = placement.rotation
            trans[i] = placement.translation
            jac_local = pin.getJointJacobian(model, data, i + 1, pin.LOCAL)  # (6, n)
            axes[i] = jac_local[3:, i] / np.linalg.norm(jac_local[3:, i])
        tip = model.frames[self._tip_id].placement
        return _chain.Chain(
            np.ascontiguousarray(rots),
            np.ascontiguousarray(trans),
            np.ascontiguousarray(axes),
            np.ascontiguousarray(tip.rotation),
            np.ascontiguousarray(tip.translation),
        )

    def _default_home(self) -> np.ndarray:
        """Middle of each joint's range; joints whose middle is ~0 get a quarter of their range,
        so that a generic arm does not start in its (often singular) straight zero pose."""
        mid = 0.5 * (self.q_min + self.q_max)
        span = self.q_max - self.q_min
        nudge = np.where(np.arange(self.n_joints) % 2 == 0, 0.15, -0.2) * np.minimum(span, np.pi)
        return np.where(np.abs(mid) < 1e-3, mid + nudge, mid)

    def __repr__(self) -> str:
        return (
            f"RobotModel({self.urdf_path.name!r}, tip_frame={self.tip_frame!r}, "
            f"n_joints={self.n_joints})"
        )
