"""Reading every task's SDM in one pass: packed hard locations and the aligned reading.

The classifier keeps one SDM per task (:class:`~telesdm.intent.task_memory.TaskMemory`); a
:class:`MemoryIndex` packs their hard locations, contents and learnt keyframe sequences into
arrays, so one numpy pass serves all tasks: the SDM read of Algorithm 1 (Eq. 7.1's predictions),
the distance to each task's nearest location, and the aligned reading (:class:`Alignment`), an
open-end alignment of the keyframes so far through each task's learnt sequences.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from telesdm.intent.task_memory import TaskMemory

try:  # numba is a declared dependency; without it the dtw warp runs as slow Python
    import numba
except ImportError:  # pragma: no cover - exercised only where numba is missing
    numba = None  # type: ignore[assignment]

__all__ = ["Alignment", "Episodes", "MemoryIndex", "MemoryUnion", "addresses"]

_FAR = 1e300  # squared norm of a padding location: never among the k nearest


def addresses(kf: np.ndarray, direction: float, dir_scale: float) -> np.ndarray:
    """Alignment addresses of keyframes: the state and its direction of motion.

    Args:
        kf: Scaled keyframes, array of shape (n, n_features).
        direction: Weight of the motion part (0 = states only).
        dir_scale: Typical distance between consecutive keyframes (scaled units).

    Returns:
        Array of shape (n, 2 * n_features): ``[z_t, direction * (z_t - z_{t-1}) / dir_scale]``
        (the first keyframe has no motion yet: zeros).
    """
    kf = np.asarray(kf, dtype=float)
    d = np.diff(kf, axis=0, prepend=kf[:1]) * (direction / max(dir_scale, 1e-12))
    return np.concatenate([kf, d], axis=1)


class MemoryUnion:
    """Several memories of one task and block read as one: their hard locations and learnt
    sequences together (cross-validation reads the memories of the other folds so, without
    learning them again; each write's neighbours were those of its own fold's memory).

    Args:
        parts: The memories, all first-order (``folds == 1``).
    """

    def __init__(self, parts: Sequence[TaskMemory]) -> None:
        self.parts = list(parts)
        self.folds = 1
        self.k = self.parts[0].k
        self.episodes = [e for m in self.parts for e in m.episodes]

    def locations(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """As :meth:`TaskMemory.locations`, every part's in turn."""
        a, v, w = zip(*(m.locations() for m in self.parts), strict=True)
        return np.concatenate(a), np.concatenate(v), np.concatenate(w)


class MemoryIndex:
    """Packed read-only view of the task memories of a classifier.

    Args:
        memories: Per class (in ``classes_`` order) its memories, one per modality block.
        columns: The columns of every block.
        direction: Weight of the motion part of the alignment addresses.
        dir_scale: Typical distance between consecutive keyframes.
    """

    def __init__(
        self,
        memories: Sequence[Sequence[TaskMemory | MemoryUnion]],
        columns: Sequence[Sequence[int]],
        direction: float,
        dir_scale: float,
    ) -> None:
        self.n_classes = len(memories)
        self.columns = [list(c) for c in columns]
        self.n_features = sum(len(c) for c in columns)
        self.packed = all(m.folds == 1 for mems in memories for m in mems)
        self.loc: list[np.ndarray] = []  # per block (n_classes, max_loc, width)
        self.loc_sq: list[np.ndarray] = []  # per block (n_classes, max_loc): squared norms
        self.content: list[np.ndarray] = []
        self.live: list[np.ndarray] = []  # (n_classes, max_loc) written and real
        self.kmax: list[int] = []
        for b, cols in enumerate(self.columns):
            parts = [mems[b].locations() for mems in memories]
            n = max(len(p[0]) for p in parts)
            loc = np.zeros((self.n_classes, n, len(cols)))
            sq = np.full((self.n_classes, n), _FAR)
            con = np.zeros((self.n_classes, n, len(cols)))
            live = np.zeros((self.n_classes, n), bool)
            for c, (a, v, w) in enumerate(parts):
                loc[c, : len(a)], con[c, : len(a)], live[c, : len(a)] = a, v, w > 0
                sq[c, : len(a)] = np.sum(a * a, axis=1)
            self.loc.append(loc)
            self.loc_sq.append(sq)
            self.content.append(con)
            self.live.append(live)
            self.kmax.append(min(n, memories[0][b].k))  # one k_active for all
        self.memories = memories
        seqs, cls = [], []
        for c, mems in enumerate(memories):
            for i in range(len(mems[0].episodes)):
                ep = np.zeros((len(mems[0].episodes[i]), self.n_features))
                for m, cols in zip(mems, self.columns, strict=True):
                    ep[:, cols] = m.episodes[i]
                seqs.append(addresses(ep, direction, dir_scale))
                cls.append(c)
        self.episodes = Episodes(seqs, cls, self.n_classes)

    def predict(self, states: np.ndarray, block_w: np.ndarray) -> np.ndarray:
        """One SDM read of every task memory at its own state (Algorithm 1).

        Args:
            states: One address per class, array of shape (n_classes, n_features), scaled.
            block_w: Block weights; blocks of weight 0 are not read (their columns keep
                ``states``).

        Returns:
            The contents read, array of shape (n_classes, n_features).
        """
        out = states.copy()
        rows = np.arange(self.n_classes)[:, None]
        for b, cols in enumerate(self.columns):
            if block_w[b] <= 0:
                continue
            q = states[:, cols]
            if numba is not None:
                read = np.empty_like(q)
                _read_knn(
                    self.loc[b],
                    self.loc_sq[b],
                    self.content[b],
                    self.live[b],
                    np.ascontiguousarray(q),
                    self.kmax[b],
                    read,
                )
                out[:, cols] = read
                continue
            d = self.loc_sq[b] - 2.0 * np.matmul(self.loc[b], q[:, :, None])[:, :, 0]
            k = self.kmax[b]  # d: squared distances up to |q|^2 (n_classes, max_loc)
            if k < d.shape[1]:
                idx = np.argpartition(d, k - 1, axis=1)[:, :k]
            else:
                idx = np.broadcast_to(np.arange(d.shape[1]), d.shape)
            live = self.live[b][rows, idx]
            cnt = live.sum(axis=1)
            total = np.sum(self.content[b][rows, idx] * live[..., None], axis=1)
            ok = cnt > 0  # no written location active: the state itself, as the SDM returns
            q = q.copy()
            q[ok] = total[ok] / cnt[ok, None]
            out[:, cols] = q
        return out

    def predict_ahead(self, history: np.ndarray, h: int, block_w: np.ndarray) -> np.ndarray:
        """Iterate :meth:`predict` ``h`` steps from the last keyframe (Algorithm 2, lines 7-17).

        Args:
            history: Keyframes so far, array of shape (m, n_features), scaled.
            h: The horizon.
            block_w: Block weights (see :meth:`predict`).

        Returns:
            Array of shape (n_classes, h, n_features).
        """
        if not self.packed:  # folded memories read their own last k keyframes
            return self._predict_slow(history, h, block_w)
        out = np.zeros((self.n_classes, h, self.n_features))
        state = np.repeat(history[-1:], self.n_classes, axis=0)
        for i in range(h):
            state = self.predict(state, block_w)
            out[:, i] = state
        return out

    def _predict_slow(self, history: np.ndarray, h: int, block_w: np.ndarray) -> np.ndarray:
        out = np.zeros((self.n_classes, h, self.n_features))
        for c, mems in enumerate(self.memories):
            for mem, cols, w in zip(mems, self.columns, block_w, strict=True):
                assert isinstance(mem, TaskMemory)  # unions are first-order: never here
                if w > 0:
                    out[c][:, cols] = mem.predict_ahead(history[:, cols], h)
                else:
                    out[c][:, cols] = history[-1, cols]
        return out

    def nearest(self, key: np.ndarray, block_w: np.ndarray) -> np.ndarray:
        """Weighted squared distance of ``key`` (n_features,) to each task's closest location:
        ``sum_b (w_b d_b)^2`` over the blocks, array of shape (n_classes,)."""
        out = np.zeros(self.n_classes)
        for b, cols in enumerate(self.columns):
            if block_w[b] > 0:
                q = np.ascontiguousarray(key[cols])
                if numba is not None:
                    least = np.empty(self.n_classes)
                    _nearest_sq(self.loc[b], self.loc_sq[b], q, least)
                else:
                    least = (self.loc_sq[b] - 2.0 * (self.loc[b] @ q)).min(axis=1)
                out += block_w[b] ** 2 * np.maximum(least + q @ q, 0.0)
        return out


def _dtw_row(prev: np.ndarray, c: np.ndarray, first: np.ndarray, out: np.ndarray) -> None:
    """One query keyframe of open-end DTW over packed sequences: ``out[j] = c[j] + min(prev[j],
    prev[j-1], out[j-1])`` (the learnt sequence waits, both advance, the learnt sequence
    advances alone), never across the start of a sequence (``first``)."""
    for j in range(len(c)):
        best = prev[j]
        if not first[j]:
            if prev[j - 1] < best:
                best = prev[j - 1]
            if out[j - 1] < best:
                best = out[j - 1]
        out[j] = c[j] + best


def _dtw_first(c: np.ndarray, first: np.ndarray, out: np.ndarray) -> None:
    """The first query keyframe anchored at the sequences' starts: ``out[j] = c[j] +
    out[j-1]`` along each sequence."""
    for j in range(len(c)):
        out[j] = c[j] if first[j] else c[j] + out[j - 1]


def _read_knn(
    loc: np.ndarray,
    loc_sq: np.ndarray,
    content: np.ndarray,
    live: np.ndarray,
    q: np.ndarray,
    k: int,
    out: np.ndarray,
) -> None:
    """Algorithm 1 in every task's memory at once: ``out[c]`` is the mean content of the
    written ones among the ``k`` locations of task ``c`` nearest to ``q[c]`` (ties: the lower
    index first, as the SDM library), or ``q[c]`` if none is written.

    Args:
        loc: Addresses (n_classes, max_loc, width); loc_sq: their squared norms (padding: huge).
        content: Contents, same shape as ``loc``; live: written, (n_classes, max_loc).
        q: One address per class, (n_classes, width); out: the reads, same shape.
    """
    n_classes, n_loc, width = loc.shape
    best_d = np.empty(k)
    best_i = np.empty(k, np.int64)
    for c in range(n_classes):
        best_d[:] = np.inf
        best_i[:] = -1
        for m in range(n_loc):
            d = loc_sq[c, m]
            for w in range(width):
                d -= 2.0 * loc[c, m, w] * q[c, w]
            if d < best_d[k - 1]:
                j = k - 1
                while j > 0 and best_d[j - 1] > d:
                    best_d[j] = best_d[j - 1]
                    best_i[j] = best_i[j - 1]
                    j -= 1
                best_d[j] = d
                best_i[j] = m
        cnt = 0
        for w in range(width):
            out[c, w] = 0.0
        for j in range(k):
            m = best_i[j]
            if m >= 0 and live[c, m]:
                cnt += 1
                for w in range(width):
                    out[c, w] += content[c, m, w]
        for w in range(width):
            out[c, w] = out[c, w] / cnt if cnt else q[c, w]


def _nearest_sq(loc: np.ndarray, loc_sq: np.ndarray, q: np.ndarray, out: np.ndarray) -> None:
    """``out[c]`` = the least ``|loc[c, m]|^2 - 2 loc[c, m] . q`` over m (add ``|q|^2`` for the
    squared distance to task c's nearest location)."""
    n_classes, n_loc, width = loc.shape
    for c in range(n_classes):
        best = np.inf
        for m in range(n_loc):
            d = loc_sq[c, m]
            for w in range(width):
                d -= 2.0 * loc[c, m, w] * q[w]
            if d < best:
                best = d
        out[c] = best


if numba is not None:
    _dtw_row = numba.njit(cache=True)(_dtw_row)
    _dtw_first = numba.njit(cache=True)(_dtw_first)
    _read_knn = numba.njit(cache=True)(_read_knn)
    _nearest_sq = numba.njit(cache=True)(_nearest_sq)


class Episodes:
    """The learnt keyframe sequences of every task as alignment addresses, packed.

    Args:
        seqs: Address sequences (:func:`addresses`), each of shape (n_i, width).
        classes: The class index of each, grouped (all of class 0 first, then 1, ...).
        n_classes: Number of classes.
    """

    def __init__(self, seqs: Sequence[np.ndarray], classes: Sequence[int], n_classes: int) -> None:
        self.n_classes = n_classes
        self.refs = np.concatenate(seqs)  # (n_refs, width)
        lens = np.array([len(s) for s in seqs])
        self.ref_class = np.repeat(np.asarray(classes), lens)
        self.ref_episode = np.repeat(np.arange(len(seqs)), lens)
        pos = np.concatenate([np.arange(n) for n in lens])
        self.no_step1 = pos[1:] == 0  # a path may not enter a sequence from the one before
        self.no_step2 = pos[2:] <= 1
        self.starts = np.searchsorted(self.ref_class, np.arange(n_classes))
        self.first = pos == 0


class Alignment:
    """The aligned reading of one unfolding trajectory through every task's sequences.

    Each task memory keeps the keyframe sequences it learnt (its episodes). A new keyframe's
    address is compared with every learnt keyframe, and a cumulative cost is carried along
    each sequence as in dynamic time warping with the steps (stay, +1, +2) -- one cost per
    keyframe seen, so the cost divided by the keyframes seen is a mean. The start is open
    (the motion may join a sequence anywhere: activity, a start away from home) or anchored
    at the sequences' beginnings; the end is always open (a prefix is read).

    Args:
        index: The packed sequences (:attr:`MemoryIndex.episodes`).
        weights: Squared per-column weights of the addresses, shape (2 n_features,).
        open_begin: Whether the motion may join a learnt sequence anywhere.
        exclude: Episodes not to read (held out in cross-validation), or ``None``.
        warp: ``"dtw"`` (the symmetric steps: the learnt sequence waits, both advance, the
            learnt sequence advances alone -- any speed ratio) or ``"slope"`` (wait, +1 or +2:
            the motion at most twice as fast as the learnt one, one cost per keyframe).
    """

    def __init__(
        self,
        index: Episodes,
        weights: np.ndarray,
        open_begin: bool = True,
        exclude: np.ndarray | None = None,
        warp: str = "dtw",
    ) -> None:
        self.index = index
        self.warp = warp
        self.w2 = np.asarray(weights, dtype=float)
        self._ref_sq = (index.refs * index.refs) @ self.w2  # (n_refs,)
        self.open_begin = open_begin
        self.blocked = None if exclude is None else np.isin(index.ref_episode, exclude)
        self.cost: np.ndarray | None = None  # cumulative cost per learnt keyframe
        self.n = 0
        self.bag = np.zeros(index.n_classes)

    def push(self, address: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Read one keyframe address (2 n_features,).

        Returns:
            ``(aligned, bag)``, each of shape (n_classes,): the mean cost of the best
            alignment through each task's sequences, and the mean over the keyframes seen of
            the cost of each task's nearest learnt keyframe (the same reading without order).
        """
        ix = self.index
        wa = self.w2 * address
        c = np.maximum(self._ref_sq - 2.0 * (ix.refs @ wa) + float(address @ wa), 0.0)
        if self.blocked is not None:
            c[self.blocked] = np.inf
        if self.warp == "dtw":
            out = np.empty_like(c)
            if self.cost is None:
                if self.open_begin:
                    out[:] = c
                else:
                    _dtw_first(c, ix.first, out)
            else:
                _dtw_row(self.cost, c, ix.first, out)
            self.cost = out
        elif self.cost is None:
            self.cost = c.copy() if self.open_begin else np.where(ix.first, c, np.inf)
        else:
            prev = self.cost
            m = prev.copy()
            m[1:] = np.minimum(m[1:], np.where(ix.no_step1, np.inf, prev[:-1]))
            m[2:] = np.minimum(m[2:], np.where(ix.no_step2, np.inf, prev[:-2]))
            self.cost = c + m
        self.n += 1
        self.bag += np.minimum.reduceat(c, ix.starts)
        return np.minimum.reduceat(self.cost, ix.starts) / self.n, self.bag / self.n
