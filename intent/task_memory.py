"""One task's memory: a thin adapter from the multi-SDM classifier to the SDM library.

The classifier keeps one :class:`TaskMemory` per task and modality block (the SDM manager of
Sect. 7.4.1). It stores keyframe sequences (see :mod:`telesdm.intent.features`) as
``z_t -> z_{t+1}`` transitions in an arithmetic-mode :class:`telesdm.memory.SequenceMemory`
(Euclidean activation, Eq. 5.3), with the last keyframe stored as ``z_end -> z_end`` so that
iterating the memory stops at the learnt end of the task (Algorithm 1). It also keeps each
learnt sequence in order (its episodes), which the aligned reading walks along.

Only this module talks to the SDM library; everything above it speaks scaled keyframes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from telesdm.memory.sequence import SequenceMemory

__all__ = ["TaskMemory"]


class TaskMemory:
    """The SDM of one task (and one modality block).

    Args:
        n_features: Width of the keyframes it stores.
        folds: Sequence folds k (Sect. 5.2): predictions use the last k keyframes, which
            disambiguates crossing sequences.
        k_active: Number of hard locations activated per read (``None``: the library default).
        max_locations: Capacity of the memory.
        seed: Seed of the memory's random choices.
    """

    def __init__(
        self,
        n_features: int,
        *,
        folds: int = 1,
        k_active: int | None = 4,
        max_locations: int = 20000,
        seed: int = 0,
        _memory: Any = None,
    ) -> None:
        self.n_features = int(n_features)
        self.folds = int(folds)
        self.k_active = k_active
        self.max_locations = int(max_locations)
        self.seed = int(seed)
        self.n_learnt = 0
        self.episodes: list[np.ndarray] = []  # every learnt keyframe sequence, in order
        self._mem = (
            _memory
            if _memory is not None
            else SequenceMemory(
                self.n_features,
                folds=self.folds,
                mode="arithmetic",
                k_active=k_active,
                max_locations=self.max_locations,
                seed=self.seed,
            )
        )

    def learn(self, keyframes: np.ndarray) -> None:
        """Store one keyframe sequence, array of shape (n_keyframes, n_features)."""
        kf = np.asarray(keyframes, dtype=float)
        self._mem.learn(kf)  # the last keyframe becomes a fixed point
        self.episodes.append(kf.copy())
        self.n_learnt += 1

    @property
    def k(self) -> int:
        """Hard locations a read activates."""
        return int(self._mem.sdm.k_active or 1)

    def locations(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The hard locations: addresses (n, n_features), the contents of the first fold
        (n, n_features) and how often each was written, shape (n,)."""
        sdm = self._mem.sdm
        store = sdm.stores[0]
        n = sdm.n_locations
        return (
            np.asarray(sdm.addresses, dtype=float),
            np.asarray(store.data[:n], dtype=float),
            np.asarray(store.writes[:n]),
        )

    def predict_ahead(self, history: np.ndarray, h: int) -> np.ndarray:
        """Iterate ``h`` predictions from the last rows of ``history`` (m, n_features);
        returns an array of shape (h, n_features)."""
        return np.asarray(self._mem.predict_many(history[-self.folds :], h), dtype=float)

    def nearest_distance(self, z: np.ndarray) -> float:
        """Distance from keyframe ``z`` (n_features,) to the closest hard location."""
        return float(self._mem.nearest_distance(z))

    def recovered_episodes(self) -> list[np.ndarray]:
        """The learnt sequences as far as the hard locations tell them (for memories saved
        before episodes were kept): locations are allocated one per new keyframe in learning
        order, and each sequence ends at one of the memory's learnt ends; what is left after
        the last end is one more sequence. Each has shape (n_i, n_features)."""
        rows = np.asarray(self._mem.sdm.addresses, dtype=float)
        out, start = [], 0
        for end in np.asarray(self._mem.ends_, dtype=float):
            hit = np.flatnonzero(np.all(rows[start:] == end, axis=1))
            if not len(hit):
                continue
            stop = start + int(hit[0]) + 1
            out.append(rows[start:stop])
            start = stop
        if start < len(rows):
            out.append(rows[start:])
        return [e for e in out if len(e)]

    def complete(self, history: np.ndarray, max_steps: int) -> np.ndarray:
        """Keyframes from the state after ``history`` to the learnt end, (n, n_features).

        Algorithm 1: the memory's predictions iterated from ``history``. Where they do not
        reach a learnt end within ``max_steps`` (from a state no learnt sequence passes
        through, e.g. one barely away from the start that every task shares, the read
        averages sequences and wanders), the rest of the learnt sequence that passes closest
        to the last keyframe is taken instead (:meth:`remembered_rest`): a completion ends
        where a demonstration of the task ended.
        """
        completion = self._mem.complete(history[-self.folds :], max_steps)
        if completion.stopped == "end" or not self.episodes:
            return np.asarray(completion.states, dtype=float)
        return self.remembered_rest(history[-1])

    def remembered_rest(self, z: np.ndarray) -> np.ndarray:
        """The keyframes after the point of a learnt sequence closest to ``z``, to its end,
        shape (n, n_features) (its last keyframe alone if that point is the end)."""
        z = np.asarray(z, dtype=float)
        dists = [np.linalg.norm(ep - z, axis=1) for ep in self.episodes]
        best = int(np.argmin([d.min() for d in dists]))
        ep, i = self.episodes[best], int(np.argmin(dists[best]))
        return ep[i + 1 :].copy() if i + 1 < len(ep) else ep[-1:].copy()

    def state_dict(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Arrays and JSON-able metadata that :meth:`from_state_dict` restores."""
        arrays, meta = self._mem.state_dict()
        arrays = dict(arrays)
        for i, ep in enumerate(self.episodes):
            arrays[f"episode_{i}"] = ep
        meta = dict(meta)
        meta["task_memory"] = {
            "n_features": self.n_features,
            "folds": self.folds,
            "k_active": self.k_active,
            "max_locations": self.max_locations,
            "seed": self.seed,
            "n_learnt": self.n_learnt,
            "n_episodes": len(self.episodes),
        }
        return dict(arrays), meta

    @classmethod
    def from_state_dict(cls, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> TaskMemory:
        """Rebuild a memory saved with :meth:`state_dict`."""
        info = dict(meta["task_memory"])
        inner_meta = {k: v for k, v in meta.items() if k != "task_memory"}
        n_episodes = int(info.get("n_episodes", 0))  # 0 in archives before episodes were kept
        episodes = [np.asarray(arrays[f"episode_{i}"]) for i in range(n_episodes)]
        inner = {k: v for k, v in arrays.items() if not k.startswith("episode_")}
        mem = SequenceMemory.from_state_dict(inner, inner_meta)
        out = cls(
            info["n_features"],
            folds=info["folds"],
            k_active=info["k_active"],
            max_locations=info["max_locations"],
            seed=info["seed"],
            _memory=mem,
        )
        out.n_learnt = int(info["n_learnt"])
        out.episodes = episodes
        return out
