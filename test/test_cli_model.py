"""``tube-modal model``: the table and the JSON a script reads."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tube_modal_ros.cli import main


def test_model_json_has_the_documented_keys(capsys) -> None:
    assert main(["model", "--json", "--modes", "6"]) == 0
    report = json.loads(capsys.readouterr().out)
    for key in (
        "natural_frequency_hz",
        "character",
        "modal_mass_kg",
        "static_gain_m_per_v",
        "load_mass_kg",
    ):
        assert key in report
    assert len(report["natural_frequency_hz"]) == 6
    assert len(report["static_gain_m_per_v"]) == 5
    assert report["load_mass_kg"] == pytest.approx(0.670e-3, rel=1e-3)
    assert 19e3 < report["natural_frequency_hz"][0] < 20e3


@pytest.mark.parametrize("method", ["fe", "ritz", "rod", "radial"])
def test_model_table_for_every_method(method: str, capsys) -> None:
    assert main(["model", "--method", method, "--modes", "4"]) == 0
    out = capsys.readouterr().out
    assert "static gain per section" in out and "kHz" in out


def test_bad_requests_exit_2_with_a_message(tmp_path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "/**:\n  ros__parameters:\n    scanner:\n      tube:\n        outer_diameter_mm: 8.0\n"
    )
    result = subprocess.run(
        [sys.executable, "-m", "tube_modal_ros.cli", "model", "--params-file", str(bad)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 2
    assert "scanner.tube.outer_diameter_mm" in result.stderr
