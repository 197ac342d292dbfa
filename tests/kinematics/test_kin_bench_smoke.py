"""One tiny run of benchmarks/bench_ik.py: it prints the table and a JSON line with the keys."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_ik.py"


@pytest.mark.skipif(not SCRIPT.is_file(), reason="benchmarks/ not in this checkout")
def test_bench_ik_smoke() -> None:
    pytest.importorskip("pink")
    out = subprocess.run(
        [sys.executable, str(SCRIPT), "--n", "40", "--n-pink-cold", "5"],
        check=True,
        capture_output=True,
        text=True,
        timeout=120,
    ).stdout
    lines = out.strip().splitlines()
    assert any(line.startswith("GD tracking") for line in lines)
    figures = json.loads(lines[-1])
    for key in (
        "gd_tracking_success",
        "gd_tracking_median_ms",
        "pink_tracking_median_ms",
        "gd_cold_success",
        "gd_cold_p99_ms",
        "gd_literal_cold_success",
        "gd_literal_tracking_success",
        "n_targets",
    ):
        assert key in figures
    assert figures["n_targets"] == 40
    assert figures["gd_tracking_success"] == 1.0
