"""Same data and seed, same memory: in another process too (Python's string hashing, and so the
order of a set of labels, changes from process to process)."""

from __future__ import annotations

import os
import subprocess
import sys

SCRIPT = """
import json
import numpy as np
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.experiments.synthetic import make_tasks
X, y = make_tasks(5, seed=0)
clf = MultiSDMClassifier(seed=0).fit(X, y)
cal = {k: v for k, v in vars(clf.calibration_).items() if isinstance(v, float)}
Xt, _ = make_tasks(2, seed=1, skill=1.3)
proba = clf.predict_proba([x[: len(x) // 3] for x in Xt])
print(json.dumps({"cal": cal, "proba": np.round(proba, 12).tolist()}))
"""


def _fit_in_process(hash_seed: str) -> str:
    env = {**os.environ, "PYTHONHASHSEED": hash_seed}
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=300
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.strip().splitlines()[-1]


def test_classifier_fit_does_not_depend_on_the_process() -> None:
    first, *others = (_fit_in_process(seed) for seed in ("1", "2", "3", "4"))
    assert all(o == first for o in others)
