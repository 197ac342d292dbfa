"""Smoke run of `telesdm eval navigation --quick`: route following, Tables 6.1/6.2, figure."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from telesdm.errors import ConfigError
from telesdm.experiments.eval_navigation import EvalNavigationConfig, main


def test_quick_run_prints_the_tables_and_the_json_line(tmp_path: Path, capsys) -> None:
    pytest.importorskip("matplotlib")
    assert main(EvalNavigationConfig(quick=True, out_dir=tmp_path)) == 0
    out = capsys.readouterr().out
    for heading in ("## Table 6.1", "## Table 6.2", "## Route following"):
        assert heading in out
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["n_runs"] == 4 and summary["n_images"] == 55
    assert summary["route_success"] >= 0.75
    assert 0 <= summary["route_deviation_m"] < 0.1
    for table in ("table_6_1", "table_6_2"):
        for mode in ("arithmetic", "bitwise", "sum"):
            row = summary[table][mode]
            assert row["closest"] <= row["second"] and row["closest"] < row["average"]
    assert summary["table_6_1"]["sum"]["vector_bits"] == 82024
    for table in ("table_6_1_manipulation", "table_6_2_manipulation"):  # the arm sequence
        rows = summary[table]
        assert set(rows) == {"arithmetic", "bitwise", "bitwise_levels", "sum"}
        assert rows["bitwise"]["vector_bits"] == rows["arithmetic"]["vector_bits"] == 832
        for row in rows.values():
            assert row["closest"] <= row["second"] <= row["mean"] and row["errors"] >= 0
    assert "manipulation domain (access radius: 10" in out
    assert (tmp_path / "fig_6_2_routes.png").stat().st_size > 10_000


def test_bad_settings_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="runs"):
        EvalNavigationConfig(runs=0)
