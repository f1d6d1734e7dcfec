"""The README's z-loop lines, verbatim, as a user types them (in a scratch folder)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tube_modal_ros.zloop.export import read_export

ROOT = Path(__file__).resolve().parent.parent.parent


def _lines() -> list[str]:
    text = (ROOT / "README.md").read_text()
    block = text.split("## The z loop", 1)[1].split("```bash\n", 1)[1].split("```", 1)[0]
    return [line for line in block.splitlines() if line.strip()]


def _run(line: str, cwd: Path, timeout: float) -> subprocess.CompletedProcess[str]:
    scripts = str(Path(sys.executable).parent)
    env = {**os.environ, "PATH": scripts + os.pathsep + os.environ.get("PATH", "")}
    return subprocess.run(
        ["bash", "-c", line],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def test_the_readme_z_loop_lines_are_these() -> None:
    assert _lines() == [
        "tube-modal loop --structure IRC --drive stroke --export irc.yaml --bits 18",
        "tube-modal scan --sample grating --pixels 64 --lines 8 --line-rate 10 --out scan_out",
        "tube-modal loop-report --out docs",
    ]


@pytest.mark.slow
def test_loop_and_scan_lines_run(tmp_path: Path) -> None:
    loop, scan, _ = _lines()
    done = _run(loop, tmp_path, 600)
    assert done.returncode == 0, done.stderr
    assert "measured: crossover" in done.stdout and "GM" in done.stdout
    assert "exported to irc.yaml (18-bit fixed point" in done.stdout
    exported = read_export(tmp_path / "irc.yaml")
    assert exported["structure"] == "IRC" and exported["quantisation"]["bits"] == 18
    assert exported["margins"]["worst"]["modulus_margin"] >= 0.5
    for drive in ("uniform", "stroke"):
        done = _run(f"tube-modal loop --structure IRC --drive {drive} --json", tmp_path, 600)
        assert done.returncode == 0, done.stderr
        figures = json.loads(done.stdout)
        m, w = figures["measured"], figures["measured_worst"]
        assert set(w) == set(m)
        assert m["crossover_hz"] >= 3.8e3 and m["peaking_db"] <= 3.0
        assert m["gain_margin_db"] >= 6 and m["phase_margin_deg"] >= 45
        assert m["modulus_margin"] >= 0.5
        u = figures["measured_worst_uncertainty"]
        assert w["gain_margin_db"] >= 6 - u["gain_margin_db"]
        assert w["phase_margin_deg"] >= 45 - u["phase_margin_deg"]
        assert w["modulus_margin"] >= 0.5 - u["modulus_margin"]
        assert len(figures["measured_worst_benches"]) == 4
        assert figures["binding"]["margin"] in ("gain margin", "phase margin", "modulus margin")
    done = _run(scan, tmp_path, 600)
    assert done.returncode == 0, done.stderr
    assert "step height in the image" in done.stdout
    assert (tmp_path / "scan_out" / "scan.png").is_file()
    assert (tmp_path / "scan_out" / "scan.gwy").is_file()
    bad = _run("tube-modal loop --bits 18", tmp_path, 120)
    assert bad.returncode == 2 and "--bits 18 needs --export FILE" in bad.stderr
    bad = _run("tube-modal scan --sample grating:depth=2", tmp_path, 120)
    assert bad.returncode == 2 and "grating has no setting 'depth'" in bad.stderr
    assert "Traceback" not in bad.stderr


@pytest.mark.slow
def test_the_loop_report_line_writes_the_page_and_its_images(tmp_path: Path) -> None:
    *_, report = _lines()
    done = _run(report, tmp_path, 1200)
    assert done.returncode == 0, done.stderr
    page = (tmp_path / "docs" / "zloop.md").read_text()
    assert page.startswith("# The z loop, closed on the bench")
    for heading in (
        "## Bandwidth and robustness",
        "## Tracking a grating against line rate",
        "## Images",
    ):
        assert heading in page
    images = sorted(p.name for p in (tmp_path / "docs" / "zloop").glob("*.png"))
    assert len(images) == 4
    for name in images:
        assert f"(zloop/{name})" in page
    shutil.rmtree(tmp_path / "docs")
