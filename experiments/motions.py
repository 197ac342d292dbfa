"""Synthetic PA10-6C motions for the SDM experiments of ``telesdm eval memory``.

Minimum-jerk joint-space motions between waypoints inside the limits, sampled like the thesis'
6-10 Hz recordings, plus the two cross-sequences of Sect. 5.2.3 (a figure eight that crosses
itself, a beckoning wave that retraces itself); :func:`state_vectors` makes the state vector
``<J, P, O, E>`` of Eq. 5.1, 5.2 with the forward kinematics of :mod:`telesdm.kinematics`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from telesdm.kinematics import RobotModel
from telesdm.memory.encoders import Field

__all__ = [
    "STATE_NAMES",
    "beckoning",
    "figure_eight",
    "manipulation_sequence",
    "min_jerk_path",
    "pa10_model",
    "sense",
    "state_fields",
    "state_vectors",
    "task_motions",
]

STATE_NAMES = (
    "j1",
    "j2",
    "j3",
    "j4",
    "j5",
    "j6",
    "x",
    "y",
    "z",
    "roll",
    "pitch",
    "yaw",
    "seq_id",
    "i",
)
Q_HOME = np.array([0.0, 0.5236, 1.5708, 0.0, 1.0472, 0.0])  # rad, the model's neutral pose


def pa10_model() -> RobotModel:
    """The PA10-6C :class:`~telesdm.kinematics.RobotModel`."""
    return RobotModel.pa10()


def min_jerk_path(waypoints: NDArray[np.float64], samples: int | list[int]) -> NDArray[np.float64]:
    """Minimum-jerk interpolation through ``waypoints`` (m, n_joints).

    Args:
        waypoints: Array of shape (m, n_joints), rad.
        samples: Samples per segment (one int, or one per segment: slower segments get more).

    Returns:
        Array of shape (sum(samples) + 1, n_joints).
    """
    counts = [samples] * (len(waypoints) - 1) if isinstance(samples, int) else list(samples)
    parts = []
    for a, b, n in zip(waypoints[:-1], waypoints[1:], counts, strict=True):
        tau = np.arange(n)[:, None] / n
        s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        parts.append(a + (b - a) * s)
    parts.append(waypoints[-1:])
    return np.concatenate(parts)


def task_motions(seed: int = 0) -> dict[str, NDArray[np.float64]]:
    """The three test sequences of Sect. 5.2 as joint trajectories, shape (n, 6) rad each.

    A: place the hand above a table and push an object aside (a slow lateral segment);
    B: lift a wastebin from the floor and put it down again; C: draw a U in the air.
    Waypoints get a small seeded perturbation so different seeds give different motions.
    """
    rng = np.random.default_rng(seed)
    h = Q_HOME

    def wp(*offsets: list[float]) -> NDArray[np.float64]:
        pts = h + np.asarray(offsets)
        pts[1:-1] += rng.normal(0, 0.03, pts[1:-1].shape)
        return pts

    # none ends where it starts: a start equal to the end is a cross-sequence of its own
    push = wp(
        [0, 0, 0, 0, 0, 0],
        [0.3, 0.35, 0.25, 0, 0.3, 0],
        [0.3, 0.45, 0.3, 0, 0.25, 0],
        [-0.3, 0.45, 0.3, 0, 0.25, 0.2],
        [-0.3, 0.1, 0.1, 0, 0.4, 0.2],
    )
    lift = wp(
        [0, 0, 0, 0, 0, 0],
        [0.6, 0.7, 0.5, 0, 0.4, 0],
        [0.6, 0.1, -0.2, 0, 0.2, 0],
        [0.1, 0.0, 0.0, 0.3, 0.3, 0.5],
        [-0.4, 0.6, 0.5, 0, 0.4, 0.3],
    )
    u = wp(
        [0, 0, 0, 0, 0, 0],
        [-0.4, -0.1, -0.3, 0, 0, 0],
        [-0.4, 0.3, 0.2, 0, 0.2, 0],
        [0.4, 0.3, 0.2, 0, 0.2, 0],
        [0.4, -0.1, -0.3, 0, 0, 0],
    )
    return {
        "A_push": min_jerk_path(push, [30, 20, 60, 30]),  # slow pushing phase
        "B_lift": min_jerk_path(lift, [35, 35, 40, 40]),
        "C_u_shape": min_jerk_path(u, [30, 35, 40, 35]),
    }


def manipulation_sequence(seed: int = 0) -> NDArray[np.float64]:
    """The arm sequence of Sect. 6.3 (Fig. 6.3): reach, lower, slide, lift, retreat, (n, 6) rad.

    About 190 configurations that differ on the 0.5 deg grid (Sect. 6.4.2: 190).
    """
    rng = np.random.default_rng(seed + 6)
    pts = Q_HOME + np.array(
        [
            [0, 0, 0, 0, 0, 0],
            [0.5, 0.3, 0.2, 0.2, 0.2, -0.3],
            [0.5, 0.55, 0.35, 0.2, 0.1, -0.3],
            [-0.2, 0.55, 0.35, -0.1, 0.1, 0.2],
            [-0.2, 0.2, 0.1, -0.1, 0.4, 0.2],
            [-0.5, -0.1, -0.2, 0.0, 0.3, 0.4],
        ]
    )
    pts[1:-1] += rng.normal(0, 0.03, pts[1:-1].shape)
    return min_jerk_path(pts, [47, 45, 57, 42, 46])


def figure_eight(loops: int = 2, per_loop: int = 120) -> NDArray[np.float64]:
    """A joint-space figure eight (n, 6) rad: it passes its centre twice, in other directions."""
    u = np.array([1.0, 0, 0, 0.5, 0, 0.3])
    v = np.array([0, 1.0, -0.5, 0, 0.4, 0])
    s = np.linspace(0, 2 * np.pi * loops, per_loop * loops, endpoint=False)[:, None]
    return (
        Q_HOME
        + 0.5 * np.sin(s) * u / np.linalg.norm(u)
        + 0.3 * np.sin(2 * s) * v / np.linalg.norm(v)
    )


def beckoning(
    swings: int = 6, per_swing: int = 30, offset_rad: float = 0.004
) -> NDArray[np.float64]:
    """Beckoning (Fig. 5.7): the bent forearm waves left and right ``swings`` times, (n, 6) rad.

    The way back differs from the way there by at most ``offset_rad`` (a slight ellipse), so
    the states of both directions are "strikingly similar". The arm is raised from the home
    pose before and turned aside (j1) while lowered after, so the motion does not end where
    it starts.
    """
    s = np.linspace(0, np.pi * swings, per_swing * swings + 1)[:, None]
    wave = np.array([0.0, 0, 0, 0, 0.6, 0])  # the wrist/forearm swing
    side = np.array([0.0, 0, 0.3, 0, 0, 0.3]) / np.sqrt(0.18)
    lift = np.array([0.0, -0.2, 0.3, 0, 0, 0])  # arm raised before and lowered after
    env = np.clip(np.minimum(s, np.pi * swings - s) / 0.8, 0, 1)  # entry and exit
    turn = np.array([0.3, 0, 0, 0, 0, 0]) * (s > np.pi * swings / 2) * (1 - env)  # exit aside
    return Q_HOME + env * lift + turn + np.sin(s) * wave * env + offset_rad * np.cos(s) * side


def state_vectors(
    q: NDArray[np.float64], seq_id: int = 0, model: RobotModel | None = None
) -> NDArray[np.float64]:
    """Eq. 5.2: ``<j1..j6, x, y, z, roll, pitch, yaw, seq_id, i>`` for each row of ``q``.

    Args:
        q: Joint trajectory, array of shape (n, 6), rad.
        seq_id: The sequence id.
        model: A RobotModel (default: :func:`pa10_model`).

    Returns:
        Array of shape (n, 14): rad, m, rad (roll, pitch, yaw unwrapped along the
        trajectory), and the two integers.
    """
    model = pa10_model() if model is None else model
    out = np.empty((len(q), 14))
    for k, qk in enumerate(q):
        pos, rot = model.fk(qk)
        roll = np.arctan2(rot[2, 1], rot[2, 2])
        pitch = np.arcsin(np.clip(-rot[2, 0], -1.0, 1.0))
        yaw = np.arctan2(rot[1, 0], rot[0, 0])
        out[k] = [*qk, *pos, roll, pitch, yaw, seq_id, k]
    out[:, 9:12] = np.unwrap(out[:, 9:12], axis=0)  # continuous angles: no jump at +-pi
    return out


def sense(
    command: NDArray[np.float64],
    current: NDArray[np.float64],
    model: RobotModel,
    rng: np.random.Generator,
    noise_rad: float,
) -> NDArray[np.float64]:
    """The Eq. 5.2 state the arm reports after it was commanded to a predicted state.

    The robot in the loop of Sect. 5.2: the arm moves to the command's joints (a command with
    joints that are not finite or outside the limits is refused: the arm stays), its encoders
    read them with Gaussian noise of ``noise_rad`` per joint, and P and O follow by forward
    kinematics (the angles on the unwrapped branch nearest the command's). With no noise the
    arm reports the command itself. ``seq_id`` and ``i`` are the current state's: a read
    compares neither.

    Args:
        command: The predicted state, array of shape (14,).
        current: The state the arm is in, array of shape (14,).
        model: The PA10 :class:`~telesdm.kinematics.RobotModel`.
        rng: Generator of the sensor noise.
        noise_rad: Standard deviation of each joint's reading, rad (0: exact).

    Returns:
        Array of shape (14,).
    """
    q = command[:6]
    if not (np.all(np.isfinite(q)) and model.within_limits(q)):
        q = current[:6]
    elif noise_rad == 0:
        return np.concatenate([command[:12], current[12:]])  # a perfect arm and sensor
    if noise_rad > 0:
        q = model.clip(q + rng.normal(0.0, noise_rad, q.shape))
    out = state_vectors(np.asarray(q)[None, :], model=model)[0]
    near = command[9:12] if np.all(np.isfinite(command[9:12])) else current[9:12]
    out[9:12] = near + np.angle(np.exp(1j * (out[9:12] - near)))
    out[12:] = current[12:]
    return out


def state_fields(
    joint_step_deg: float = 0.5,
    pos_step_mm: float = 2.0,
    rot_step_deg: float = 1.0,
    max_index: int = 1023,
) -> list[Field]:
    """Fields of the Eq. 5.2 vector with the PA10's ranges and the given resolutions."""
    model = pa10_model()
    fields = []
    for k, name in enumerate(STATE_NAMES[:6]):
        lo, hi = float(model.q_min[k]), float(model.q_max[k])
        fields.append(
            Field(name, lo, hi, levels=int(np.ceil(np.degrees(hi - lo) / joint_step_deg)) + 1)
        )
    reach = 1.4  # m, the arm's operating range is 1.317 m
    for name, lo, hi in (("x", -reach, reach), ("y", -reach, reach), ("z", -0.8, reach + 0.35)):
        fields.append(Field(name, lo, hi, levels=int(np.ceil((hi - lo) * 1000 / pos_step_mm)) + 1))
    for name in ("roll", "pitch", "yaw"):  # unwrapped angles: two turns of range
        fields.append(
            Field(name, -2 * np.pi, 2 * np.pi, levels=int(np.ceil(720 / rot_step_deg)) + 1)
        )
    fields.append(Field("seq_id", 0, 63, levels=64, raw="uint32"))  # 4-byte integers (Eq. 5.2)
    fields.append(Field("i", 0, max_index, levels=max_index + 1, raw="uint32"))
    return fields
