"""The memory archive: save -> load is the identity; bad files are refused, old ones kept."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from telesdm.memory import (
    CorruptMemoryFile,
    Encoder,
    Field,
    MemoryInputError,
    SequenceMemory,
    load_archive,
    save_archive,
)
from telesdm.memory.persistence import FORMAT_VERSION, MAGIC

dtypes = st.sampled_from([np.uint8, np.int8, np.int64, np.uint64, np.float32, np.float64, np.bool_])
arrays = st.dictionaries(
    st.text("abcdefgh_", min_size=1, max_size=8),
    dtypes.flatmap(lambda dt: hnp.arrays(dt, hnp.array_shapes(min_dims=0, max_dims=3, max_side=5))),
    max_size=4,
)
metas = st.dictionaries(
    st.text(max_size=5),
    st.one_of(st.integers(), st.text(max_size=5), st.booleans(), st.none()),
    max_size=4,
)


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(arrays, metas)
def test_save_load_is_the_identity(
    tmp_path: Path, arrs: dict[str, np.ndarray], meta: dict[str, object]
) -> None:
    path = tmp_path / "m.tsdm"
    save_archive(path, arrs, meta)
    got, got_meta = load_archive(path)
    assert got_meta == meta
    assert got.keys() == arrs.keys()
    for k, v in arrs.items():
        assert got[k].dtype == v.dtype and got[k].shape == v.shape
        np.testing.assert_array_equal(got[k], v)


def trained(mode: str = "arithmetic") -> SequenceMemory:
    t = np.linspace(0, 1, 40)[:, None]
    traj = np.hstack([np.sin(3 * t), np.cos(2 * t), t]) * 0.9
    enc = Encoder([Field(f"f{i}", -1, 1, levels=64) for i in range(3)], code="gray")
    kw = {"encoder": enc, "storage": "counter"} if mode == "binary" else {}
    mem = SequenceMemory(
        3, folds=2, mode=mode, radius=0.2 if mode == "arithmetic" else 6, min_active=3, seed=4, **kw
    )  # type: ignore[arg-type]
    mem.learn(traj)
    return mem


@pytest.mark.parametrize("mode", ["arithmetic", "binary"])
def test_sequence_memory_round_trip(tmp_path: Path, mode: str) -> None:
    mem = trained(mode)
    arrays_, meta = mem.state_dict()
    save_archive(tmp_path / "s.tsdm", arrays_, meta)
    back = SequenceMemory.from_state_dict(*load_archive(tmp_path / "s.tsdm"))
    a2, m2 = back.state_dict()
    assert m2 == meta and a2.keys() == arrays_.keys()
    for k in arrays_:
        np.testing.assert_array_equal(a2[k], arrays_[k])
    cue = np.array([[0.1, 0.8, 0.2], [0.12, 0.79, 0.22]])
    np.testing.assert_array_equal(back.predict(cue), mem.predict(cue))
    # the random generator travels too: both go on learning identically
    extra = np.random.default_rng(0).uniform(-0.9, 0.9, (10, 3))
    mem.learn(extra)
    back.learn(extra)
    np.testing.assert_array_equal(back.sdm.rows, mem.sdm.rows)


def test_truncated_or_corrupted_files_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "m.tsdm"
    arrays_, meta = trained().state_dict()
    save_archive(path, arrays_, meta)
    blob = path.read_bytes()
    cases = {
        "truncated": blob[: len(blob) // 2],
        "tiny": blob[:10],
        "flipped": blob[:100] + bytes([blob[100] ^ 1]) + blob[101:],
        "magic": b"NOTSDM\x00\x00" + blob[8:],
        "version": MAGIC + (FORMAT_VERSION + 1).to_bytes(4, "little") + blob[12:],
    }
    words = {
        "truncated": "checksum",
        "tiny": "truncated",
        "flipped": "checksum",
        "magic": "magic",
        "version": "version",
    }
    for name, data in cases.items():
        bad = tmp_path / f"{name}.tsdm"
        bad.write_bytes(data)
        with pytest.raises(CorruptMemoryFile, match=words[name]) as info:
            load_archive(bad)
        assert info.value.path == str(bad)
    with pytest.raises(CorruptMemoryFile, match="cannot read"):
        load_archive(tmp_path / "missing.tsdm")


def test_a_failed_save_leaves_the_previous_file_intact(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "m.tsdm"
    save_archive(path, {"a": np.arange(5)}, {"v": 1})
    before = path.read_bytes()
    with pytest.raises(MemoryInputError, match="meta"):
        save_archive(path, {"a": np.arange(6)}, {"v": object()})
    with pytest.raises(MemoryInputError, match="b"):
        save_archive(path, {"b": np.array(["text"])}, {})

    def disk_full(fd: int) -> None:  # the disk fails while the new file is written
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", disk_full)
    with pytest.raises(OSError, match="space"):
        save_archive(path, {"a": np.arange(7)}, {"v": 2})
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.tsdm"]  # no temporary left over
    arrays_, meta = load_archive(path)
    assert meta == {"v": 1} and arrays_["a"].tolist() == [0, 1, 2, 3, 4]


def test_archives_get_the_usual_file_mode(tmp_path: Path) -> None:
    """A new archive gets 0o666 less the umask (mkstemp alone gives 0o600); a replaced one
    keeps the mode it had."""
    mask = os.umask(0o022)
    try:
        path = tmp_path / "m.tsdm"
        save_archive(path, {"a": np.arange(3)}, {})
        assert path.stat().st_mode & 0o777 == 0o644
        path.chmod(0o640)
        save_archive(path, {"a": np.arange(4)}, {})
        assert path.stat().st_mode & 0o777 == 0o640
    finally:
        os.umask(mask)


def test_loaded_arrays_are_writable_and_aligned(tmp_path: Path) -> None:
    """Arrays come back as views of one buffer where they can, writable, and aligned (the
    numba kernels need it) even when an odd-sized array comes before them."""
    arrays = {"odd": np.arange(3, dtype=np.uint8), "rows": np.arange(12, dtype=np.uint64)}
    save_archive(tmp_path / "m.tsdm", arrays, {"k": 1})
    back, meta = load_archive(tmp_path / "m.tsdm")
    assert meta == {"k": 1}
    for name, arr in arrays.items():
        np.testing.assert_array_equal(back[name], arr)
        assert back[name].flags.writeable and back[name].flags.aligned
    back["rows"][0] = 7  # memories are written after loading
