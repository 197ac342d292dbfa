"""Smoke run of `telesdm eval localisation --quick`: tables, the JSON line, the figures."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from telesdm.errors import ConfigError
from telesdm.experiments.eval_localisation import EvalLocalisationConfig, main


def test_quick_run_prints_the_tables_and_the_json_line(tmp_path: Path, capsys) -> None:
    pytest.importorskip("matplotlib")
    assert main(EvalLocalisationConfig(quick=True, out_dir=tmp_path)) == 0
    out = capsys.readouterr().out
    for heading in ("## Fig. 8.6", "## Modality weighting", "## Per room"):
        assert heading in out
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["n_rooms"] == 8
    for key in ("crossmodal_rooms", "laser_rooms", "vision_rooms", "nn_rooms"):
        assert 0 <= summary[key] <= summary["n_rooms"]
    assert summary["crossmodal_rooms"] > 2  # chance is one room of eight
    assert summary["combine"] in ("beliefs", "vector") and summary["locations_per_room"] >= 1
    assert sum(summary["per_day"]["sdm_crossmodal"]) == 2 * summary["crossmodal_rooms"]
    assert (tmp_path / "fig_8_6_beliefs.png").stat().st_size > 10_000
    assert (tmp_path / "floor_plan.png").stat().st_size > 10_000


def test_bad_settings_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="test_seeds"):
        EvalLocalisationConfig(test_seeds=0)
    with pytest.raises(ConfigError, match="radius"):
        EvalLocalisationConfig(radius=-1.0)
