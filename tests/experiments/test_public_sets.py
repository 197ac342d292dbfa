"""The public human-motion sets are read from the wheels' own files, with the right shapes and
labels, and the reader copes with what the archive's text format allows."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from telesdm.errors import TelesdmError
from telesdm.experiments.public_sets import PUBLIC_SETS, load_public_set, read_ts, wheel_data_dir

pytestmark = pytest.mark.skipif(wheel_data_dir("aeon") is None, reason="needs telesdm[eval]")

SHAPES = {
    # name: (n_train, n_test, channels, classes, shortest, longest)
    "BasicMotions": (40, 40, 6, 4, 100, 100),
    "GunPoint": (50, 150, 1, 2, 150, 150),
    "PickupGestureWiimoteZ": (50, 50, 1, 10, 29, 361),
}


@pytest.mark.parametrize("name", sorted(PUBLIC_SETS))
def test_each_set_has_the_archives_shapes_and_labels(name: str) -> None:
    s = load_public_set(name)
    assert s is not None
    n_train, n_test, chans, classes, lo, hi = SHAPES[name]
    assert (len(s.X_train), len(s.y_train), len(s.X_test), len(s.y_test)) == (
        n_train,
        n_train,
        n_test,
        n_test,
    )
    lengths = [len(x) for x in s.X_train + s.X_test]
    assert min(lengths) == lo and max(lengths) == hi
    assert all(x.ndim == 2 and x.shape[1] == chans for x in s.X_train + s.X_test)
    assert all(np.isfinite(x).all() for x in s.X_train + s.X_test)
    assert len(set(s.y_train)) == classes and set(s.y_test) <= set(s.y_train)


def test_basic_motions_labels_are_the_activities() -> None:
    s = load_public_set("BasicMotions")
    assert s is not None
    assert sorted(set(s.y_train)) == ["Badminton", "Running", "Standing", "Walking"]


def test_read_ts_unequal_lengths_missing_tails_and_errors(tmp_path: Path) -> None:
    f = tmp_path / "x.ts"
    f.write_text("# comment\n@problemName x\n@data\n1,2,3:4,5,6:a\n1,2,?:3,4,NaN:b\n")
    X, y = read_ts(f)
    assert y == ["a", "b"]
    assert X[0].shape == (3, 2) and X[1].shape == (2, 2)
    assert X[0][:, 1].tolist() == [4.0, 5.0, 6.0]
    (tmp_path / "none.ts").write_text("@problemName x\n1,2:a\n")
    with pytest.raises(TelesdmError, match="no @data"):
        read_ts(tmp_path / "none.ts")
    with pytest.raises(TelesdmError, match="unknown public set 'Nope'"):
        load_public_set("Nope")
