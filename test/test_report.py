"""``tube-modal report`` and ``tube-modal optimize``: files, sizes, JSON keys."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from PIL import Image

from tube_modal_ros.cli import main


@pytest.mark.slow
def test_report_writes_the_figures_and_summary(tmp_path: Path, capsys) -> None:
    assert main(["report", "--out", str(tmp_path), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    names = sorted(Path(p).name for p in result["figures"])
    assert names == [
        "fig3_load_balancing.png",
        "fig7_sections.png",
        "fig8_modal_actuation.png",
        "fig9_frequencies.png",
    ]
    for path in result["figures"]:
        size = Path(path).stat().st_size
        assert 20_000 < size < 2_000_000, path
        with Image.open(path) as image:
            assert image.size[0] >= 600 and image.size[1] >= 400
    summary = (tmp_path / "summary.md").read_text()
    for heading in ("## Modes", "## Modal actuation", "## Load balancing", "## Figures of merit"):
        assert heading in summary
    bandwidth = result["bandwidth_hz"]
    assert bandwidth["modal actuation (case 3)"] > bandwidth["uniform drive"]


@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_optimize_json(case: int, capsys) -> None:
    assert main(["optimize", "--case", str(case), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    for key in ("gains", "residual", "peak_change_db"):
        assert key in report
    assert len(report["gains"]) == 5
    assert report["peak_change_db"][1] < -20 or case == 1
