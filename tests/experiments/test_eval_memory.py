"""Smoke runs of `telesdm eval memory` and of the memory benchmark at tiny sizes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from telesdm.experiments.eval_memory import EvalMemoryConfig, main

ROOT = Path(__file__).resolve().parents[2]


def test_eval_memory_writes_the_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(EvalMemoryConfig(out_dir=tmp_path, quick=True, plots=False)) == 0
    report = (tmp_path / "report.md").read_text()
    for heading in ("Memory damage (Table 5.2", "Operation modes (Table 5.3", "Cross-sequences"):
        assert heading in report
    rows = [line for line in report.splitlines() if line.startswith("| 0% |")]
    assert rows and rows[0].count("100.00%") >= 2  # undamaged r = 0 SDM and RAM reproduce it all
    assert "bitwise (IEEE-754)" in report and "bitwise (levels)" in report  # both variants
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    undamaged = summary["table_5_2"][0]
    assert undamaged["erased_pct"] == 0 and undamaged["sdm_r0"] == undamaged["ram"] == 100.0
    modes = {(r["mode"], r["vector_bits"]) for r in summary["table_5_3"]}
    assert ("bitwise", 832) in modes and ("bitwise_levels", 136) in modes  # Eq. 5.2: 832 bits
    assert {"arithmetic", "sum"} <= {m for m, _ in modes}
    assert summary["max_locations"] == 10_000  # Sect. 5.3.5
    assert set(summary["cross_sequences"]) == {"figure eight", "beckoning"}


def test_bench_memory_prints_table_and_json() -> None:
    script = ROOT / "benchmarks" / "bench_memory.py"
    args = [
        "--sizes",
        "3000",
        "--arith-n",
        "3000",
        "--repeats",
        "3",
        "--bandwidth-mb",
        "8",
        "--batch",
        "8",
    ]
    res = subprocess.run(
        [sys.executable, str(script), *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    figures = json.loads(res.stdout.strip().splitlines()[-1])
    for key in (
        "bin_read_ms_3k",
        "scan_gbps_3k",
        "mem_read_gbps",
        "scan_to_mem_ratio_3k",
        "arith_batch_read_ms_per_query",
    ):
        assert figures[key] > 0
    assert figures["arith_batch_equals_single"] is True
