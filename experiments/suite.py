"""The benchmarks of ``telesdm eval intention`` beyond Table 7.1, built with their folds.

``populations``: each operator kind's set, leave one subject out. ``cross_population``
(experiment F): train on one kind, test on every other; and leave one kind out: train on all
the others, test on it. ``public``: the public human-motion sets
of the wheels, on their own train/test split. ``many_tasks``: the recorded 23-task scene, leave
one operator (of four kinds) out. ``scale``: synthetic 5 / 30 / 100 tasks sharing first halves.
Every fit sees its training fold only; docs/intention.md's Benchmarks section has the tables.
"""

from __future__ import annotations

from collections.abc import Sequence

from telesdm.experiments.benchmark_data import MANY_TASKS, POPULATION_SETS, recorded_demos
from telesdm.experiments.benchmarks import Benchmark, Fit, Run
from telesdm.experiments.public_sets import PUBLIC_SETS, load_public_set
from telesdm.experiments.synthetic import scale_demos
from telesdm.intent.arm import Demo, arm_classifier
from telesdm.intent.classifier import MultiSDMClassifier

__all__ = [
    "GROUPS",
    "PUBLIC_KEYFRAMES",
    "arm_fit",
    "cross_population",
    "kind_of",
    "leave_one_kind_out",
    "leave_one_operator_out",
    "many_tasks",
    "population_sets",
    "populations",
    "public",
    "public_fit",
    "scale",
    "split_by_kind",
]

GROUPS = ("populations", "cross_population", "public", "many_tasks", "scale", "unknown")
"""The benchmark groups ``--benchmarks`` chooses from (``unknown``: the novelty AUROC of
:mod:`telesdm.experiments.novelty`, each task left out in turn)."""

PUBLIC_KEYFRAMES = (40, 160, 400, 1000)
"""Keyframe densities a public set's fit chooses from by cross-validated log loss."""

PUBLIC_VELOCITY = (0.0, 1.0)
"""Weights of the motion columns (``MultiSDMClassifier(velocity=...)``) a public set's fit
chooses from with the density: its signals may be one-dimensional, where a level alone does not
tell where the signal goes next."""


def arm_fit(modalities: Sequence[str], seed: int, read: Sequence[str] | None = None) -> Fit:
    """Fit the arm's classifier (:func:`~telesdm.intent.arm.arm_classifier`, reading the state
    fields ``read``; ``None``: every modality) with its defaults, calibrated leaving one
    operator of the training fold out."""

    def fit(train: list[Demo]) -> MultiSDMClassifier:
        return arm_classifier(modalities, seed, read).fit(
            [d.x for d in train], [d.task for d in train], groups=[d.operator for d in train]
        )

    return fit


def public_fit(
    seed: int,
    keyframes: Sequence[int] = PUBLIC_KEYFRAMES,
    velocity: Sequence[float] = PUBLIC_VELOCITY,
) -> Fit:
    """Fit a default :class:`MultiSDMClassifier` for each keyframe density and motion weight
    and keep the one with the lowest cross-validated log loss on the training fold."""

    def fit(train: list[Demo]) -> MultiSDMClassifier:
        X, y = [d.x for d in train], [d.task for d in train]
        fits = [
            MultiSDMClassifier(seed=seed, n_keyframes=n, velocity=v).fit(X, y)
            for n in keyframes
            for v in velocity
        ]
        return min(fits, key=lambda c: c.calibration_.cv_log_loss)

    return fit


def leave_one_operator_out(demos: list[Demo]) -> list[tuple[list[Demo], list[Demo]]]:
    """One fold per operator: train on the others, test on that one's runs."""
    ops = sorted({d.operator for d in demos})
    return [
        ([d for d in demos if d.operator != o], [d for d in demos if d.operator == o]) for o in ops
    ]


def population_sets(
    quick: bool, modalities: Sequence[str], names: Sequence[str] = POPULATION_SETS
) -> dict[str, list[Demo]]:
    """Each operator kind's recorded set (recorded into the cache first if missing)."""
    return {name: recorded_demos(name, quick, modalities) for name in names}


def populations(sets: dict[str, list[Demo]], fit: Fit) -> list[Benchmark]:
    """Each kind on its own: leave one subject out."""
    return [
        Benchmark(f"population:{name}", leave_one_operator_out(demos), fit, f"{name}, LOSO")
        for name, demos in sets.items()
    ]


def cross_population(sets: dict[str, list[Demo]], fit: Fit) -> list[Benchmark]:
    """Experiment F: per kind, one fold training on all its runs and testing on every other
    kind's (split the runs by :func:`kind_of` to get the cells)."""
    return [
        Benchmark(
            f"F:{name}",
            [(demos, [d for other, ds in sets.items() if other != name for d in ds])],
            fit,
            f"train {name}, test the others",
        )
        for name, demos in sets.items()
    ]


def leave_one_kind_out(sets: dict[str, list[Demo]], fit: Fit) -> list[Benchmark]:
    """Experiment F, leave one kind out: per kind, one fold training on every other kind's
    runs together and testing on its own -- operators of a kind no training run came from,
    after training on as varied operators as there are (how the shipped memory is trained)."""
    return [
        Benchmark(
            f"F:rest->{name}",
            [([d for other, ds in sets.items() if other != name for d in ds], demos)],
            fit,
            f"train every other kind, test {name}",
        )
        for name, demos in sets.items()
    ]


def kind_of(sets: dict[str, list[Demo]]) -> dict[str, str]:
    """Operator name -> the kind (population set) it belongs to."""
    return {d.operator: name for name, demos in sets.items() for d in demos}


QUICK_TEST = 20
"""With ``--quick`` a public set is tested on every k-th of its test series, at most this many,
and fitted with the default 40 keyframes only."""


def public(seed: int, quick: bool) -> list[Benchmark]:
    """The public human-motion sets on their own train/test split (skipped if not installed)."""
    out = []
    keyframes = (40,) if quick else PUBLIC_KEYFRAMES
    for name in PUBLIC_SETS:
        s = load_public_set(name)
        if s is None:
            continue
        train = [Demo(x, y, "train", False) for x, y in zip(s.X_train, s.y_train, strict=True)]
        test = [Demo(x, y, "test", False) for x, y in zip(s.X_test, s.y_test, strict=True)]
        if quick:  # every k-th test series, at most QUICK_TEST of them
            test = test[:: -(-len(test) // QUICK_TEST)]
        out.append(
            Benchmark(f"public:{name}", [(train, test)], public_fit(seed, keyframes), s.description)
        )
    return out


def many_tasks(modalities: Sequence[str], fit: Fit) -> list[Benchmark]:
    """The recorded 23-task scene (skilled, unskilled, sub-movement and hesitant operators),
    leave one operator out: every fold tests an operator of a kind the memory has not seen."""
    demos = recorded_demos(MANY_TASKS, False, modalities)
    return [Benchmark("many_tasks", leave_one_operator_out(demos), fit, "23 tasks, LOOO")]


def scale(seed: int, sizes: Sequence[int]) -> list[Benchmark]:
    """The synthetic scale series: train operators A-C (6 runs per task), test D and E."""
    out = []
    for n in sizes:
        demos = scale_demos(n, seed)
        train = [d for d in demos if d.operator in "ABC"]
        test = [d for d in demos if d.operator in "DE"]
        fit = _synthetic_fit(seed)
        out.append(Benchmark(f"scale:{n}", [(train, test)], fit, f"{n} synthetic tasks"))
    return out


def _synthetic_fit(seed: int) -> Fit:
    def fit(train: list[Demo]) -> MultiSDMClassifier:
        return MultiSDMClassifier(seed=seed).fit(
            [d.x for d in train], [d.task for d in train], groups=[d.operator for d in train]
        )

    return fit


def split_by_kind(runs: list[Run], kinds: dict[str, str]) -> dict[str, list[Run]]:
    """Runs grouped by the kind of their operator (experiment F's cells)."""
    out: dict[str, list[Run]] = {}
    for r in runs:
        out.setdefault(kinds.get(r.operator, "?"), []).append(r)
    return dict(sorted(out.items()))
