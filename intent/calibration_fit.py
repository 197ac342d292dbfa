"""Fitting the calibration from held-out runs, on training data only.

:func:`fit_calibration` fits the constants of
:class:`~telesdm.intent.calibration.Calibration` from per-keyframe records of held-out training
trajectories (:class:`~telesdm.intent.calibration.KeyframeRecord`, made by
:mod:`telesdm.intent.cross_validation`): the reference scales, the weights of the evidence in
the logits (a conditional-logit regression by Newton's method), the novelty gate, reach
margin, threshold and reach gate of the commit rule, and the unknown-task threshold.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from telesdm.intent.calibration import (
    _SLOTS,
    Calibration,
    KeyframeRecord,
    _combine,
    _commit_levels,
    _softmax,
)

__all__ = ["MARGIN_FLOOR", "MARGIN_GRID", "REACH_GRID", "fit_calibration", "uncalibrated"]


def _fit_weights(
    feats: np.ndarray, labels: np.ndarray, weight: np.ndarray, use: np.ndarray
) -> tuple[np.ndarray, float]:
    """Non-negative weights of the evidence by Newton's method on the weighted log loss of a
    conditional logit; ``feats`` has shape (5, rows, classes), ``use`` (5,) says which take
    part. Returns (weights (5,), loss)."""
    F = feats[use]  # (k, rows, classes)
    F = F - F.max(axis=2, keepdims=True)  # invariant shift per row keeps exp in range
    idx = np.arange(len(labels))
    wsum = weight.sum()

    def loss_grad(b: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        z = _combine(b, F)
        z -= z.max(axis=1, keepdims=True)
        p = np.exp(z)
        p /= p.sum(axis=1, keepdims=True)
        nll = float(np.sum(weight * -np.log(np.maximum(p[idx, labels], 1e-300))) / wsum)
        mean_f = np.sum(F * p[None], axis=2)  # (k, rows)
        g = -np.sum(weight * (F[:, idx, labels] - mean_f), axis=1) / wsum
        return nll, g, p, mean_f

    b = np.ones(F.shape[0])
    loss, g, p, mean_f = loss_grad(b)
    root_w = np.sqrt(weight / wsum)[None, :, None]
    for _ in range(15):
        G = (F - mean_f[:, :, None]) * np.sqrt(p)[None] * root_w  # (k, rows, classes)
        G = G.reshape(len(b), -1)
        H = G @ G.T
        step = np.linalg.solve(H + 1e-6 * np.eye(len(b)), g)
        t, moved = 1.0, False
        while t > 1e-4:
            cand = np.maximum(b - t * step, 0.0)
            c_loss, c_g, c_p, c_mean = loss_grad(cand)
            if c_loss <= loss:
                moved = True
                break
            t /= 2
        if not moved:
            break
        gain = loss - c_loss
        b, loss, g, p, mean_f = cand, c_loss, c_g, c_p, c_mean
        if gain < 1e-7:
            break
    out = np.zeros(len(use))
    out[use] = b
    return out, loss


def fit_calibration(
    records: list[KeyframeRecord],
    *,
    commit_precision: float | None,
    commit_keyframes: int,
    min_keyframes: int,
    commit_floor: float = 0.5,
    typicality: float = 1.0,
    commit_min_keyframes: int = 0,
    decision: str = "calibrated",
) -> Calibration:
    """Fit the :class:`Calibration` from cross-validation records (see its attributes)."""
    usable = [r for r in records if len(r.errors)]
    if not usable:
        return uncalibrated(max(commit_floor, MARGIN_FLOOR))
    base = _reference_scales(usable)
    pooled_nov = np.concatenate([r.novelty for r in usable]) / base.nearest_ref
    base = replace(base, novelty_typical=_positive(float(np.quantile(pooled_nov, 0.95))))
    cal, loss = _fit_logits(base, usable, (0.0, 0.5))
    E = np.concatenate([r.errors for r in usable])
    N = np.concatenate([r.nearest for r in usable])
    labels = np.concatenate([np.full(len(r.errors), r.label) for r in usable])
    idx = np.arange(len(labels))
    # Novelty gate: the ``typicality`` quantile of the true task's error (where predictions
    # were compared) and of its nearest-location distance over the held-out keyframes.
    true_e, true_n = E[idx, labels], N[idx, labels]
    err_max = float(np.quantile(true_e[true_e > 0], typicality)) if (true_e > 0).any() else math.inf
    cal = replace(
        cal, commit_error_max=err_max, commit_nearest_max=float(np.quantile(true_n, typicality))
    )
    probas = [_proba(cal, r, decision) for r in usable]
    if decision != "calibrated":
        loss = float(
            np.mean(
                [
                    -np.mean(np.log(np.maximum(p[:, r.label], 1e-300)))
                    for p, r in zip(probas, usable, strict=True)
                ]
            )
        )
    held = probas  # the threshold is chosen on probabilities whose weights did not see them
    if decision == "calibrated" and len(usable) >= 4:
        held = list(probas)
        for part in (0, 1):
            other = [r for i, r in enumerate(usable) if i % 2 != part]
            sub, _ = _fit_logits(replace(cal), other, (cal.gamma,), single=False)
            for i in range(part, len(usable), 2):
                held[i] = _proba(sub, usable[i], decision)
    brier = float(
        np.mean(
            [
                np.mean(np.sum((p - np.eye(p.shape[1])[r.label]) ** 2, axis=1))
                for p, r in zip(probas, usable, strict=True)
            ]
        )
    )
    tops = [np.argmax(p, axis=1) for p in held]
    gates = [cal.typical(r.errors, r.nearest, t) for r, t in zip(usable, tops, strict=True)]
    floor = max(commit_floor, MARGIN_FLOOR)  # where a threshold with margins starts
    margins = _commit_margins(
        usable, held, gates, commit_precision, commit_keyframes, commit_min_keyframes, floor
    )
    margin = min(margins, default=math.inf)
    cal = replace(cal, commit_margin=margin, commit_margins=margins)
    if math.isfinite(margin):
        gates = [g & _reached(cal, r, t) for g, r, t in zip(gates, usable, tops, strict=True)]
    threshold, precision, decided, mode = _commit_threshold(
        usable,
        held,
        gates,
        commit_precision,
        commit_keyframes,
        commit_min_keyframes,
        floor if math.isfinite(margin) else commit_floor,
        from_floor=math.isfinite(margin),
    )
    reach = math.inf  # with a margin there is no reach gate: it holds commits at home already
    if not math.isfinite(margin):
        reach, precision, decided = _commit_reach(
            usable,
            held,
            gates,
            threshold,
            commit_keyframes,
            commit_min_keyframes,
            (precision, decided),
        )
    # Unknown-task threshold xi of Eq. 7.2.
    values = [
        r.novelty[min_keyframes:] / cal.nearest_ref
        for r in usable
        if len(r.novelty) > min_keyframes
    ]
    pooled = np.concatenate(values) if values else np.empty(0)
    xi = 3.0 * float(np.quantile(pooled, 0.95)) if pooled.size else math.inf
    return replace(
        cal,
        commit_threshold=threshold,
        commit_reach=reach,
        novelty_threshold=xi,
        cv_brier=brier,
        cv_log_loss=float(loss),
        cv_commit_precision=precision,
        cv_decided=decided,
        commit_mode=mode,
        n_trajectories=len(usable),
    )


_ARRAYS = ("errors", "motion", "nearest", "aligned", "bag")


def _reference_scales(records: list[KeyframeRecord]) -> Calibration:
    """A calibration holding the medians of the true task's evidence (the references) and the
    floors of the logarithms derived from them."""
    cat = {k: np.concatenate([getattr(r, k) for r in records]) for k in _ARRAYS}
    labels = np.concatenate([np.full(len(r.errors), r.label) for r in records])
    idx = np.arange(len(labels))
    on = cat["errors"].sum(axis=1) > 0
    truth = {k: cat[k][idx, labels] for k in _ARRAYS}
    rows = {k: on if k in ("errors", "motion") and on.any() else idx for k in _ARRAYS}
    refs = {k: _positive(float(np.median(truth[k][rows[k]]))) for k in _ARRAYS}
    return Calibration(
        eps=1e-6 * refs["errors"],
        eps_motion=1e-6 * refs["motion"],
        eps_nearest=1e-3 * refs["nearest"],
        error_ref=refs["errors"],
        motion_ref=refs["motion"],
        aligned_ref=refs["aligned"],
        nearest_ref=refs["nearest"],
        bag_ref=refs["bag"],
    )


def _fit_logits(
    base: Calibration,
    records: list[KeyframeRecord],
    gammas: tuple[float, ...],
    single: bool = True,
) -> tuple[Calibration, float]:
    """``base`` with the evidence weights, ``gamma`` and (``single``) the single-rule
    temperatures of least log loss on ``records`` (every trajectory weighs the same, at most
    3000 keyframes in all, evenly spaced in each); returns it and its loss."""
    cap = max(8, 3000 // len(records))  # keyframes per trajectory in the fit (evenly spaced)
    rows = [
        np.unique(np.linspace(0, len(r.errors) - 1, min(cap, len(r.errors))).round().astype(int))
        for r in records
    ]
    cat = {
        k: np.concatenate([getattr(r, k)[i] for r, i in zip(records, rows, strict=True)])
        for k in _ARRAYS
    }
    labels = np.concatenate([np.full(len(i), r.label) for r, i in zip(records, rows, strict=True)])
    n_kf = np.concatenate([i + 1 for i in rows])
    weight = np.concatenate([np.full(len(i), 1.0 / len(i)) for i in rows])
    nov = np.concatenate([r.novelty[i] for r, i in zip(records, rows, strict=True)])
    temper = base.temper(nov / base.nearest_ref)[None, :, None]  # (1, rows, 1)
    best: tuple[float, Calibration] | None = None
    for gamma in gammas:
        cal = replace(base, gamma=gamma)
        feats = cal.evidence(
            cat["errors"], cat["motion"], cat["nearest"], cat["aligned"], cat["bag"], n_kf
        )
        w, loss = _fit_weights(feats * temper, labels, weight, np.ones(len(_SLOTS), bool))
        if best is None or loss < best[0]:
            b = [float(v) for v in w]
            best = (loss, replace(cal, beta=b[0], beta_motion=b[1], beta_nearest=b[2]))
            best = (loss, replace(best[1], beta_aligned=b[3], beta_bag=b[4]))
    assert best is not None
    loss, cal = best
    if single:
        theta = float(_fit_weights(feats, labels, weight, _SLOTS_OF["theta_beta"])[0][0])
        near = float(_fit_weights(feats, labels, weight, _SLOTS_OF["nearest_beta"])[0][2])
        cal = replace(cal, theta_beta=max(1e-3, theta), nearest_beta=max(1e-3, near))
    if not cal.weights().any():
        cal = replace(cal, beta_aligned=1e-3)  # no evidence helped: still a strict argmin
    return cal, loss


def _proba(cal: Calibration, r: KeyframeRecord, decision: str) -> np.ndarray:
    """The probabilities ``cal`` gives at every keyframe of ``r``, (n_keyframes, n_classes)."""
    n = np.arange(1, len(r.errors) + 1)
    nov = r.novelty / cal.nearest_ref
    return _softmax(cal.logits(r.errors, r.motion, r.nearest, r.aligned, r.bag, n, decision, nov))


_SLOTS_OF = {
    "theta_beta": np.array([True, False, False, False, False]),
    "nearest_beta": np.array([False, False, True, False, False]),
}


def _commit_threshold(
    records: list[KeyframeRecord],
    probas: list[np.ndarray],
    gates: list[np.ndarray],
    precision: float | None,
    n_stable: int,
    min_kf: int,
    floor: float,
    from_floor: bool = False,
) -> tuple[float, float, float, str]:
    """The commit threshold on held-out trajectories, ``(threshold, precision of its commits,
    share of trajectories committed, mode)``; ``gates`` say per record and keyframe whether
    the gates of the commit rule let it fire.

    ``"precision"``: the smallest threshold from ``max(floor, precision)`` (``from_floor``:
    from ``floor``) from which on every higher threshold's commits reach ``precision`` (a
    lucky low threshold alone is not enough); 0.999 if none does. ``precision=None``,
    ``"harmonic mean"``: the threshold of highest harmonic mean of the commit's accuracy and
    1 - earliness (a trajectory never committed counts its last label, at earliness 1).
    """
    grid = np.linspace(floor, 0.999, 120)
    first = np.full((len(records), len(grid)), -1)
    right = np.zeros((len(records), len(grid)), bool)
    final = np.zeros(len(records), bool)
    length = np.array([len(p) for p in probas], dtype=float)
    for i, (p, r, gate) in enumerate(zip(probas, records, gates, strict=True)):
        level = np.maximum.accumulate(_commit_levels(p, n_stable, gate, min_kf))
        j = np.searchsorted(level, grid, side="left")  # first keyframe reaching each level
        hit = j < len(level)
        first[i, hit] = j[hit]
        right[i, hit] = np.argmax(p[j[hit]], axis=1) == r.label
        final[i] = int(np.argmax(p[-1])) == r.label
    decided = first >= 0
    n_dec = decided.sum(axis=0)
    prec = np.where(n_dec > 0, right.sum(axis=0) / np.maximum(n_dec, 1), 0.0)
    if precision is not None:
        start = floor if from_floor else precision
        good = (n_dec == 0) | (prec >= precision) | (grid < start)
        bad = np.flatnonzero(~good)
        k = max(int(bad[-1]) + 1 if len(bad) else 0, int(np.searchsorted(grid, start)))
        if k >= len(grid) or n_dec[k] == 0:  # none is enough: the highest, as precise as it is
            return 0.999, float(prec[-1]), float(n_dec[-1] / len(records)), "precision"
        return float(grid[k]), float(prec[k]), float(n_dec[k] / len(records)), "precision"
    acc = np.where(decided, right, final[:, None]).mean(axis=0)
    earl = np.where(decided, (first + 1) / length[:, None], 1.0).mean(axis=0)
    hm = np.where(acc + 1 - earl > 0, 2 * acc * (1 - earl) / np.maximum(acc + 1 - earl, 1e-12), 0)
    k = int(len(grid) - 1 - np.argmax(hm[::-1]))  # the highest of the best
    return float(grid[k]), float(prec[k]), float(n_dec[k] / len(records)), "harmonic mean"


REACH_GRID = tuple(np.round(np.arange(0.1, 1.0001, 0.05), 2))
"""The reach gates :func:`_commit_reach` chooses from (beside no gate)."""


def _commit_reach(
    records: list[KeyframeRecord],
    probas: list[np.ndarray],
    gates: list[np.ndarray],
    threshold: float,
    n_stable: int,
    min_kf: int,
    ungated: tuple[float, float],
) -> tuple[float, float, float]:
    """The reach gate (:attr:`Calibration.commit_reach`) on held-out trajectories at the
    commit ``threshold``: ``(reach, precision of its commits, share committed)``; ``ungated``
    is the precision and share without the gate (returned with ``inf`` when none qualifies)."""
    if any(r.remaining is None for r in records) or not records:
        return math.inf, *ungated

    n = max(1, int(n_stable))
    fire, far = [], []  # per record: where the gateless rule fires; the window's farthest reach
    for p, r, gate in zip(probas, records, gates, strict=True):
        top = np.argmax(p, axis=1)
        assert r.remaining is not None
        level = _commit_levels(p, n, gate, min_kf)
        rem = r.remaining[np.arange(len(top)), top]
        wmax = np.full(len(top), np.inf)
        if len(top) >= n:
            wmax[n - 1 :] = np.lib.stride_tricks.sliding_window_view(rem, n).max(axis=1)
        fire.append(level >= threshold)
        far.append(wmax)

    def commits(reach: float) -> tuple[float, float, float]:
        n_dec, n_right, early = 0, 0, []
        for p, r, f, w in zip(probas, records, fire, far, strict=True):
            hit = np.flatnonzero(f & (w <= reach)) if math.isfinite(reach) else np.flatnonzero(f)
            if len(hit):
                j = int(hit[0])
                n_dec += 1
                n_right += int(np.argmax(p[j]) == r.label)
                early.append((j + 1) / len(p))
        prec = n_right / n_dec if n_dec else 0.0
        return prec, n_dec / len(records), float(np.median(early)) if early else 1.0

    prec0, dec0, early0 = commits(math.inf)
    for reach in REACH_GRID:
        prec, dec, early = commits(float(reach))
        if dec > 0 and dec >= 0.95 * dec0 and early <= max(0.4, early0) and prec >= prec0:
            return float(reach), prec, dec
    return math.inf, prec0, dec0


MARGIN_GRID = tuple(np.round(np.arange(0.1, 0.5001, 0.05), 2))
"""The reach margins :func:`_commit_margins` chooses from. At most 0.5 -- twice as near to
the label's learnt ends (over the start) as to any other task's, not merely nearer: held-out
operators vouch for a margin only against motions like their own, and an operator of another
kind may head for one object and turn to a neighbouring one (a cap of the design: with a cap
of 0.8, Experiment F's quick sets decided 77 of 120 runs of other kinds, 18 of them wrongly,
against 67 and 4 at 0.5)."""


MARGIN_FLOOR = 0.8
"""The least commit threshold with reach margins: the label four times as likely as every
other task together. The margins hold back what a high threshold held back before, so the
threshold can be lower for operators the memory never saw (their probabilities are tempered by
their novelty), but not as low as 0.5: on the way to one task a motion may pass by another's
learnt end, where a probability near 0.5 and the margin are both met (the live fault test's
memory offered ``middle_object_2`` at p = 0.55 on the way to ``bottom_object`` in 1 of 3 runs
at 0.5, in none of 8 at 0.8; Experiment F's quick sets decided 67 of 120 runs of other kinds,
4 wrongly, at 0.5 and 62, 4 wrongly, at 0.8)."""


def uncalibrated(floor: float = MARGIN_FLOOR) -> Calibration:
    """The calibration when there is nothing to cross-validate: the default weights, the
    largest reach margin of :data:`MARGIN_GRID` and the commit threshold at ``floor``: the
    margin, not the uncalibrated probability, holds a commit back."""
    return Calibration(commit_threshold=floor, commit_margin=MARGIN_GRID[-1])


def _commit_margins(
    records: list[KeyframeRecord],
    probas: list[np.ndarray],
    gates: list[np.ndarray],
    precision: float | None,
    n_stable: int,
    min_kf: int,
    floor: float,
) -> tuple[float, ...]:
    """The reach margin of each task (:attr:`Calibration.commit_margins`) on held-out
    trajectories: the largest of :data:`MARGIN_GRID` whose commits to that task at the
    ``floor`` threshold, and those of every smaller margin, are right with at least
    ``precision`` (the smallest of the grid if none is; a task never committed to keeps the
    largest). ``()`` -- no margin -- when the margins would keep fewer than half of the right
    commits made there without one (they are to hold the wrong ones back, not the right ones:
    where the motions do not end nearer their own task's learnt ends than the others', as in
    gestures, they hold nearly all), when ``precision`` is ``None`` or a record has no
    ``remaining``."""
    if precision is None or not records or any(r.remaining is None for r in records):
        return ()
    need, ever = _margins_needed(records, probas, gates, n_stable, min_kf, floor)
    labels = np.array([r.label for r in records])
    margins, kept, loose = [], 0, 0
    for k in range(need.shape[1]):
        best, right = float(MARGIN_GRID[0]), 0
        for m in MARGIN_GRID:
            dec = need[:, k] <= m
            n_dec, n_right = int(dec.sum()), int((dec & (labels == k)).sum())
            if m == MARGIN_GRID[0]:
                right = n_right
            if n_dec and n_right < precision * n_dec:
                break
            best, right = float(m), n_right
        margins.append(best)
        kept += right
        loose += int((ever[:, k] & (labels == k)).sum())
    return tuple(margins) if kept >= 0.5 * loose else ()


def _margins_needed(
    records: list[KeyframeRecord],
    probas: list[np.ndarray],
    gates: list[np.ndarray],
    n_stable: int,
    min_kf: int,
    floor: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Per held-out record and task, the least reach margin with which the commit rule at the
    ``floor`` threshold commits the record to that task (``inf``: none does), and whether it
    commits there without a margin; both of shape (n_records, n_classes).

    The rule fires at keyframe ``j`` for task ``k`` when the ``n_stable`` keyframes up to
    ``j`` all have ``k`` on top, at least ``floor`` likely, past the gates and the minimum
    evidence; a margin ``m`` lets it when each of them is within ``m`` of the least share of
    the other tasks, so the margin it needs there is the window's largest share ratio.
    """
    n_classes = records[0].errors.shape[1]
    n = max(1, int(n_stable))
    need = np.full((len(records), n_classes), np.inf)
    ever = np.zeros((len(records), n_classes), bool)
    for i, (p, r, g) in enumerate(zip(probas, records, gates, strict=True)):
        assert r.remaining is not None
        if len(p) < n:
            continue
        top = np.argmax(p, axis=1)
        rows = np.arange(len(top))
        own = r.remaining[rows, top]
        least = np.where(np.arange(n_classes) == top[:, None], np.inf, r.remaining).min(axis=1)
        ratio = np.divide(own, least, out=np.where(own > 0, np.inf, 0.0), where=least > 0)
        ok = np.asarray(g, bool) & (p[rows, top] >= floor)
        ok[: max(0, min_kf - 1)] = False  # keyframe j is the (j + 1)-th one seen
        win = np.lib.stride_tricks.sliding_window_view
        fires = win(ok, n).all(axis=1) & (win(top, n) == top[n - 1 :, None]).all(axis=1)
        task = top[n - 1 :][fires]
        np.minimum.at(need[i], task, win(ratio, n).max(axis=1)[fires])
        ever[i, task] = True
    return need, ever


def _reached(cal: Calibration, r: KeyframeRecord, top: np.ndarray) -> np.ndarray:
    """:meth:`Calibration.reached` on a record's ``remaining`` (all keyframes pass without)."""
    return np.ones(len(top), bool) if r.remaining is None else cal.reached(r.remaining, top)


def _positive(v: float) -> float:
    return v if v > 0 and math.isfinite(v) else 1.0
