"""The multi-SDM classifier: one sparse distributed memory per task (thesis Sect. 7.4).

One :class:`~telesdm.intent.task_memory.TaskMemory` per task and modality block stores each
demonstration's keyframe sequence; classifying lets every memory predict the next ``h``
keyframes (Algorithms 2 and 3, :mod:`telesdm.intent.tracker`) and reads the memories along the
unfolding motion (:mod:`telesdm.intent.reading`); the reading, the decision rule's weights and
the commit rule are cross-validated on the training data only. scikit-learn's conventions:
``__init__`` stores hyperparameters, fitted state ends in ``_``, ``fit`` resets and calls
``partial_fit``, ``predict`` is ``classes_[argmax(predict_proba)]``.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from telesdm.errors import NotFittedError
from telesdm.intent.calibration import DECISIONS, Calibration
from telesdm.intent.cross_validation import cross_validated_calibration, select_reading
from telesdm.intent.errors import IntentInputError, UnknownTaskError
from telesdm.intent.features import Blocks, Scaler, block_path_lengths, keyframes
from telesdm.intent.reading import MemoryIndex
from telesdm.intent.task_memory import TaskMemory
from telesdm.intent.tracker import Estimate, IntentTracker, Trace

__all__ = ["MultiSDMClassifier"]


class MultiSDMClassifier:
    """Early classification of trajectories by one SDM per task.

    Args:
        horizon: ``h`` of Algorithms 2 and 3, in keyframes: every ``h`` keyframes each SDM
            predicts the next ``h``.
        n_keyframes: Typical number of keyframes per demonstration; sets the keyframe step
            (median training path length / ``n_keyframes``), or by time the stride
            (median training length in samples / ``n_keyframes``, at least 1).
        smoothing: Length of the input low-pass filter as a share of the median training
            trajectory length in samples (0 = none).
        folds: Sequence folds k of every task memory (Sect. 5.2).
        k_active: Hard locations activated per read.
        blocks: Modality blocks, ``name -> columns`` (``None``: one block of every column);
            :data:`~telesdm.intent.arm.ARM_BLOCKS` is the arm's layout.
        weights: Block weights, ``name -> weight`` (default 1 each; Sect. 8.2.3).
        commit_precision: Precision the commit rule must reach on held-out training data
            (``None``: no precision asked, the threshold of best harmonic mean of accuracy
            and 1 - earliness, the early-classification literature's criterion).
        commit_keyframes: Consecutive keyframes above the threshold before committing.
        commit_min_keyframes: Keyframes that must have been seen before a commit may fire
            (minimum evidence; ``2 * horizon`` is the evidence the unknown decision needs).
            The default 0 commits as early as the calibrated threshold allows; larger values
            trade earliness for reliability with users the memory has not seen.
        commit_typicality: Quantile of the held-out training keyframes' own-task prediction
            error and nearest-location distance that bounds a commit (the novelty gate): the
            default 1.0 (their maximum) forbids committing while the motion is unlike every
            held-out training motion; lower values (e.g. 0.99) trade earliness for reliability
            with users the memory has not seen.
        cv_folds: Cross-validation folds used for the calibration.
        relevance: Weight features by their Fisher ratio between tasks (see
            :meth:`~telesdm.intent.features.Scaler.fit`).
        periodic: Columns that are angles in rad (revolute joints), compared on the circle:
            ``q`` and ``q + 2 pi`` are the same pose (see
            :class:`~telesdm.intent.features.Scaler`);
            :data:`~telesdm.intent.arm.ARM_PERIODIC` for the arm's layout.
        max_locations: Capacity of every task memory.
        seed: Seed of the memories and the cross-validation split.
        decision: The decision rule: ``"calibrated"`` (every piece of evidence: Eq. 7.1's
            errors, the nearest location and the aligned reading, weighted by
            cross-validated log loss), ``"theta"`` (the thesis' argmin of Eq. 7.1, Algorithms
            2 and 3 as written: probabilities ``~ Theta^-beta``) or ``"nearest"`` (the
            distance to each task's nearest hard location alone).
        keyframing: ``"path"`` (keyframes by arc length, indifferent to speed and pauses),
            ``"time"`` (every k-th sample: signals whose meaning is their rhythm) or
            ``"auto"`` (the one whose aligned reading classifies held-out training
            trajectories better).
        direction: Weight of the direction of motion in the aligned reading's addresses
            (``None``: 0 or 1, chosen with ``keyframing``).
        open_begin: Whether a motion may join a learnt sequence anywhere (a start away from
            the demonstrations' start, periodic activity) rather than at its beginning.
        warp: How the aligned reading may warp time: ``"dtw"`` (any speed ratio) or
            ``"slope"`` (at most twice as fast; see :class:`~telesdm.intent.reading.Alignment`).
        velocity: Weight of the motion columns (0 = none): every sample is followed by its
            motion over the time keyframe stride (:func:`~telesdm.intent.features.embed`), so
            that an SDM address tells where the motion goes next even where the states alone
            do not (a one-dimensional signal passes every level going up and going down, and
            Eq. 7.1's prediction from the level alone averages both).
        sample_hz: The rate the trajectories were sampled at, Hz, if known: whoever feeds
            a live motion to :meth:`tracker` samples it at this rate (the intention service
            does), so that a memory read by time sees it at the pace it learnt (``None``:
            unknown; every sample is taken as it comes). Not used by the fit.

    Example:
        >>> from telesdm.experiments.synthetic import make_tasks
        >>> X, y = make_tasks(n_per_task=6, seed=0)
        >>> clf = MultiSDMClassifier(seed=0).fit(X, y)
        >>> list(clf.classes_)[:2]
        ['task_0', 'task_1']
        >>> bool((clf.predict(X[:5]) == y[:5]).all())
        True
    """

    def __init__(
        self,
        *,
        horizon: int = 3,
        n_keyframes: int = 40,
        smoothing: float = 0.02,
        folds: int = 1,
        k_active: int | None = 4,
        blocks: Mapping[str, Sequence[int]] | None = None,
        weights: Mapping[str, float] | None = None,
        commit_precision: float | None = 0.99,
        commit_keyframes: int = 2,
        commit_min_keyframes: int = 0,
        commit_typicality: float = 1.0,
        cv_folds: int = 4,
        relevance: bool = True,
        periodic: Sequence[int] = (),
        max_locations: int = 20000,
        seed: int = 0,
        decision: str = "calibrated",
        keyframing: str = "auto",
        direction: float | None = None,
        open_begin: bool = True,
        warp: str = "dtw",
        velocity: float = 0.0,
        sample_hz: float | None = None,
    ) -> None:
        self.horizon = horizon
        self.n_keyframes = n_keyframes
        self.smoothing = smoothing
        self.folds = folds
        self.k_active = k_active
        self.blocks = blocks
        self.weights = weights
        self.commit_precision = commit_precision
        self.commit_keyframes = commit_keyframes
        self.commit_min_keyframes = commit_min_keyframes
        self.commit_typicality = commit_typicality
        self.cv_folds = cv_folds
        self.relevance = relevance
        self.periodic = periodic
        self.max_locations = max_locations
        self.seed = seed
        self.decision = decision
        self.keyframing = keyframing
        self.direction = direction
        self.open_begin = open_begin
        self.warp = warp
        self.velocity = velocity
        self.sample_hz = sample_hz

    # ------------------------------------------------------------------------------ fitting

    def fit(
        self, X: Sequence[np.ndarray], y: Sequence[Any], groups: Sequence[Any] | None = None
    ) -> MultiSDMClassifier:
        """Learn from demonstrations, forgetting anything learnt before.

        Args:
            X: Trajectories, each an array of shape (n_steps_i, n_features).
            y: Task label of each trajectory, length ``len(X)``.
            groups: Who demonstrated each trajectory (optional). With two or more groups the
                calibration is cross-validated leaving one group out, so that it is fitted for
                users the memory has not seen (as scikit-learn's ``LeaveOneGroupOut``).

        Returns:
            self
        """
        for name in [k for k in vars(self) if k.endswith("_") and not k.startswith("_")]:
            delattr(self, name)
        return self.partial_fit(X, y, groups)

    def partial_fit(
        self, X: Sequence[np.ndarray], y: Sequence[Any], groups: Sequence[Any] | None = None
    ) -> MultiSDMClassifier:
        """Learn more demonstrations, of known or new tasks, without retraining the rest.

        The first call learns the feature scales, the keyframe step and the calibration (by
        cross-validation on its data); later calls add to the task memories (a new label adds
        a new memory) and keep those fixed, so that the other tasks' memories are untouched.

        Args:
            X: Trajectories, each an array of shape (n_steps_i, n_features).
            y: Task label of each trajectory.
            groups: Who demonstrated each trajectory (used by the first call's calibration).

        Returns:
            self
        """
        trajs, labels = self._validate(X, y, first=not self._fitted)
        if not self._fitted:
            self._check_params()
            self._init_from(trajs, labels, groups)
            self.classes_ = np.array([], dtype=object)
            self.memories_: dict[str, list[TaskMemory]] = {}
            self.path_length_: dict[str, float] = {}
            self._lengths: dict[str, list[float]] = {}
            self.calibration_ = Calibration()
            self._learn(trajs, labels)
            self.calibration_ = cross_validated_calibration(self, trajs, labels, groups)
        else:
            self._learn(trajs, labels)
        return self

    def learn(self, trajectory: np.ndarray, label: Any) -> MultiSDMClassifier:
        """Learn one confirmed trajectory into its task's memory (Sect. 7.6)."""
        return self.partial_fit([trajectory], [label])

    @property
    def _fitted(self) -> bool:
        return hasattr(self, "classes_")

    def _check_fitted(self) -> None:
        if not self._fitted or len(self.classes_) == 0:
            raise NotFittedError("MultiSDMClassifier is not fitted; call fit(X, y) first")

    def _validate(
        self, X: Sequence[np.ndarray], y: Sequence[Any], first: bool
    ) -> tuple[list[np.ndarray], list[str]]:
        if isinstance(X, np.ndarray) and X.ndim == 2:
            raise IntentInputError("X", "expected a list of trajectories, got one 2-D array")
        trajs = [np.asarray(x, dtype=float) for x in X]
        labels = [str(v) for v in y]
        if len(trajs) != len(labels):
            raise IntentInputError("y", f"{len(labels)} labels for {len(trajs)} trajectories")
        if not trajs:
            raise IntentInputError("X", "no trajectories")
        n = trajs[0].shape[1] if trajs[0].ndim == 2 else -1
        if not first:
            n = self.n_features_in_
        for i, t in enumerate(trajs):
            if t.ndim != 2 or t.shape[1] != n or t.shape[0] < 2:
                raise IntentInputError(
                    f"X[{i}]", f"expected shape (n_steps >= 2, {n}), got {t.shape}"
                )
            if not np.isfinite(t).all():
                raise IntentInputError(f"X[{i}]", "holds NaN or inf")
        return trajs, labels

    def _check_params(self) -> None:
        if self.decision not in DECISIONS:
            raise IntentInputError("decision", f"{self.decision!r}; have {list(DECISIONS)}")
        if self.keyframing not in ("path", "time", "auto"):
            raise IntentInputError("keyframing", f"{self.keyframing!r}; have path, time, auto")
        if self.warp not in ("dtw", "slope"):
            raise IntentInputError("warp", f"{self.warp!r}; have dtw, slope")
        if self.direction is not None and not (np.isfinite(self.direction) and self.direction >= 0):
            raise IntentInputError("direction", f"{self.direction!r}: must be >= 0 or None")
        if not (np.isfinite(self.velocity) and self.velocity >= 0):
            raise IntentInputError("velocity", f"{self.velocity!r}: must be >= 0")

    def _init_from(
        self, trajs: list[np.ndarray], labels: list[str], groups: Sequence[Any] | None
    ) -> None:
        self.n_features_in_ = trajs[0].shape[1]
        median_len = float(np.median([len(t) for t in trajs]))
        self.time_stride_ = max(1, round(median_len / self.n_keyframes))
        lag = self.time_stride_ if self.velocity > 0 else 0
        self.blocks_ = Blocks.from_spec(self.blocks, self.weights, self.n_features_in_)
        if lag:
            self.blocks_ = self.blocks_.with_motion(self.n_features_in_)
        self.scaler_ = Scaler.fit(
            trajs,
            self.blocks_,
            labels if self.relevance else None,
            periodic=self.periodic,
            lag=lag,
            velocity=self.velocity,
        )
        window = self.smoothing * median_len
        self.alpha_ = float(2.0 / (window + 1.0)) if window > 1.0 else 1.0
        w = self.blocks_.feature_weights()
        cols = self.blocks_.columns
        paths = np.array([block_path_lengths(self.scaler_.transform(t), w, cols) for t in trajs])
        self.step_ = np.maximum(np.median(paths, axis=0) / self.n_keyframes, 1e-9)  # per block
        self.keyframing_, self.direction_, self.dir_scale_ = select_reading(
            self, trajs, labels, groups
        )
        self.stride_ = self.time_stride_ if self.keyframing_ == "time" else 0

    def _keyframes(self, traj: np.ndarray) -> np.ndarray:
        z = self.scaler_.transform(traj)
        return keyframes(
            z,
            self.step_,
            self.alpha_,
            self.blocks_.feature_weights(),
            self.blocks_.columns,
            stride=self.stride_,
        )

    def _new_memory(self, cols: tuple[int, ...], k: int) -> TaskMemory:
        return TaskMemory(
            len(cols),
            folds=self.folds,
            k_active=self.k_active,
            max_locations=self.max_locations,
            seed=self.seed + 7919 * k,
        )

    def _learn(
        self, trajs: list[np.ndarray], labels: list[str], kfs: list[np.ndarray] | None = None
    ) -> None:
        w = self.blocks_.feature_weights()
        self._index_cache: MemoryIndex | None = None
        for i, (traj, label) in enumerate(zip(trajs, labels, strict=True)):
            kf = kfs[i] if kfs is not None else self._keyframes(traj)
            if label not in self.memories_:
                k = len(self.classes_)
                self.memories_[label] = [self._new_memory(c, k) for c in self.blocks_.columns]
                self.classes_ = np.array([*self.classes_, label], dtype=object)
                self._lengths[label] = []
            for mem, cols in zip(self.memories_[label], self.blocks_.columns, strict=True):
                mem.learn(kf[:, list(cols)])
            self._lengths[label].append(_path_length(kf, w))
            self.path_length_[label] = float(np.median(self._lengths[label]))

    def _spawn(self) -> MultiSDMClassifier:
        """An empty classifier sharing this one's scales and keyframe step (for CV folds)."""
        sub = MultiSDMClassifier(**self.get_params())
        sub.n_features_in_ = self.n_features_in_
        sub.blocks_ = self.blocks_
        sub.scaler_ = self.scaler_
        sub.alpha_ = self.alpha_
        sub.step_ = self.step_
        sub.time_stride_ = self.time_stride_
        sub.stride_ = self.stride_
        sub.keyframing_ = self.keyframing_
        sub.direction_ = self.direction_
        sub.dir_scale_ = self.dir_scale_
        sub.classes_ = np.array([], dtype=object)
        sub.memories_ = {}
        sub.path_length_ = {}
        sub._lengths = {}
        sub.calibration_ = Calibration(commit_threshold=2.0)
        return sub

    # ---------------------------------------------------------------------------- predicting

    def _index(self) -> MemoryIndex:
        """The packed view of the task memories (rebuilt after learning)."""
        if getattr(self, "_index_cache", None) is None:
            self._index_cache = MemoryIndex(
                [self.memories_[c] for c in self.classes_],
                self.blocks_.columns,
                self.direction_,
                self.dir_scale_,
            )
        assert self._index_cache is not None
        return self._index_cache

    def tracker(self, mask: Sequence[str] | None = None) -> IntentTracker:
        """An online tracker for one new trajectory (see :mod:`telesdm.intent.tracker`).

        Args:
            mask: Names of the modality blocks that take part (``None``: all).
        """
        return IntentTracker(self, mask=mask)

    def trace(self, trajectory: np.ndarray, mask: Sequence[str] | None = None) -> Trace:
        """Track a whole trajectory and record the estimate after every sample."""
        tracker = self.tracker(mask)
        ests = [tracker.update(x) for x in np.asarray(trajectory, dtype=float)]
        return _trace(ests)

    def final_estimates(self, X: Sequence[np.ndarray]) -> list[Estimate]:
        """The estimate after the last sample of each (prefix of a) trajectory."""
        self._check_fitted()
        out = []
        for x in X:
            tracker = self.tracker()
            est = tracker.estimate
            for row in np.asarray(x, dtype=float):
                est = tracker.update(row)
            out.append(est)
        return out

    def predict_proba(self, X: Sequence[np.ndarray]) -> np.ndarray:
        """Class probabilities of trajectories or prefixes of any length.

        Args:
            X: Trajectories (or prefixes), each an array of shape (n_steps_i, n_features).

        Returns:
            Array of shape (len(X), n_classes); columns follow ``classes_``; rows sum to 1.
        """
        return np.array([e.proba for e in self.final_estimates(X)])

    def predict(self, X: Sequence[np.ndarray]) -> np.ndarray:
        """``classes_[argmax(predict_proba(X))]``, array of shape (len(X),)."""
        self._check_fitted()
        return np.asarray(self.classes_[np.argmax(self.predict_proba(X), axis=1)])

    def novelty(self, X: Sequence[np.ndarray]) -> np.ndarray:
        """Eq. 7.2 novelty after the last sample of each trajectory, shape (len(X),)."""
        return np.array([e.novelty for e in self.final_estimates(X)])

    def is_unknown(self, X: Sequence[np.ndarray]) -> np.ndarray:
        """Whether each trajectory is unlike every learnt task, bool array of shape (len(X),)."""
        return np.array([e.unknown for e in self.final_estimates(X)])

    def complete(
        self, prefix: np.ndarray, label: Any = None, max_steps: int | None = None
    ) -> np.ndarray:
        """Generate the rest of a task from a prefix by iterating its memory (Algorithm 1).

        Args:
            prefix: The trajectory so far, array of shape (n_steps, n_features).
            label: The task to complete (``None``: the predicted one).
            max_steps: Most keyframes to generate (default: 3 x ``n_keyframes``).

        Returns:
            The remainder as keyframes in the caller's units, array of shape
            (n_keyframes, n_features), ending at the learnt end of the task.
        """
        self._check_fitted()
        prefix = np.asarray(prefix, dtype=float)
        if label is None:
            label = self.predict([prefix])[0]
        label = str(label)
        if label not in self.memories_:
            raise UnknownTaskError(label, list(self.classes_))
        steps = max_steps if max_steps is not None else 3 * self.n_keyframes
        z = self.scaler_.transform(prefix)
        kf = keyframes(
            z,
            self.step_,
            self.alpha_,
            self.blocks_.feature_weights(),
            self.blocks_.columns,
            close=False,
            stride=self.stride_,
        )
        if np.any(kf[-1] != z[-1]):
            kf = np.concatenate([kf, z[-1:]], axis=0)  # start from the current state itself
        parts = [
            mem.complete(kf[:, list(cols)], steps)
            for mem, cols in zip(self.memories_[label], self.blocks_.columns, strict=True)
        ]
        n = max(len(p) for p in parts)
        out = np.zeros((n, z.shape[1]))  # the states and their motion columns, if any
        for p, cols in zip(parts, self.blocks_.columns, strict=True):
            padded = np.concatenate([p, np.repeat(p[-1:], n - len(p), axis=0)]) if len(p) < n else p
            out[:, list(cols)] = padded
        return self.scaler_.inverse(out, like=prefix[-1])

    # ------------------------------------------------------------------------- conventions

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """Hyperparameters, as scikit-learn's ``get_params``: the arguments of ``__init__``."""
        return {k: getattr(self, k) for k in _PARAM_NAMES}

    def set_params(self, **params: Any) -> MultiSDMClassifier:
        """Set hyperparameters, as scikit-learn's ``set_params``."""
        valid = self.get_params()
        for k, v in params.items():
            if k not in valid:
                raise IntentInputError(k, f"unknown hyperparameter; have {sorted(valid)}")
            setattr(self, k, v)
        return self

    def __repr__(self) -> str:
        fitted = f", classes={list(self.classes_)}" if self._fitted else ""
        return f"MultiSDMClassifier(horizon={self.horizon}, n_keyframes={self.n_keyframes}{fitted})"


_PARAM_NAMES = tuple(inspect.signature(MultiSDMClassifier.__init__).parameters)[1:]
"""The hyperparameters: ``__init__`` stores each under its own name (scikit-learn's rule)."""


def _path_length(z: np.ndarray, w: np.ndarray) -> float:
    """Weighted arc length of a scaled trajectory (n_steps, n_features)."""
    return float(np.sum(np.sqrt(np.sum((np.diff(z, axis=0) * w) ** 2, axis=1))))


def _trace(ests: list[Estimate]) -> Trace:
    return Trace(
        proba=np.array([e.proba for e in ests]),
        decided=np.array([e.decided for e in ests]),
        unknown=np.array([e.unknown for e in ests]),
        novelty=np.array([e.novelty for e in ests]),
        errors=np.array([e.errors for e in ests]),
    )
