"""The README's main job: ``tube-modal demo`` (what ``tools/demo.sh`` runs after installing).

The simulated bench is the axisymmetric truth of ``config/pt130.yaml``; the demo's numbers are
checked against that truth's own exact solution, not against the demo's estimates.
"""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path

import pytest

from tube_modal_ros.config import default_config
from tube_modal_ros.devices.bench import BenchTruth
from tube_modal_ros.physics.scanner import Scanner, ThinShellWarning
from tube_modal_ros.runtime.testing import run_cli

ROOT = Path(__file__).resolve().parents[1]
warnings.simplefilter("ignore", ThinShellWarning)


def _demo(out: Path, *extra: str):
    # no --domain-id: the demo leases a free domain of its own, as for a user
    return run_cli("demo", "--json", "--out", str(out), *extra, timeout=600, cwd=ROOT)


def test_demo_sh_runs_the_demo() -> None:
    lines = (ROOT / "tools" / "demo.sh").read_text().splitlines()
    assert lines[-1] == 'exec .venv/bin/tube-modal demo "$@"'


def test_demo_identifies_and_retunes_the_bench_that_is_not_the_model(tmp_path) -> None:
    done = _demo(tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout)
    truth = BenchTruth(method="axisymmetric", piezo_spread=0.03).model(Scanner.pt130())
    assert result["retune_success"], result["retune_message"]
    assert result["frf_max_error"] <= 0.01 and result["frf_max_phase_error_deg"] <= 1.0
    assert result["natural_frequency_hz"] == pytest.approx(
        truth.natural_frequency_hz[:2], rel=2e-3
    )
    # The nominal model differs: its mode 2 is the 1D tube's, not the flexible disk's.
    assert result["model_natural_frequency_hz"][1] > 1.2 * result["natural_frequency_hz"][1]
    before, after = result["truth"]["mode_2_peak_db"]
    assert before - after >= 20.0
    assert all(g >= 0 for g in result["gains"])
    assert len(result["bags"]) == 4
    # The paper's point: positive gains suppress the thin disk's disk-dominated mode 2 less.
    thin, thick = result["disk_comparison"]
    assert thin["mode_2_character"] == "disk" and thick["mode_2_character"] == "axial"
    assert thin["case_2"]["mode_2_change_db"] > thick["case_2"]["mode_2_change_db"] + 5
    assert thin["case_2"]["residual"] > 5 * thick["case_2"]["residual"]
    assert "positive gains do worse" in (tmp_path / "summary.md").read_text()


def test_demo_exits_1_when_the_retune_fails_its_verification(tmp_path) -> None:
    params = tmp_path / "strict.yaml"
    params.write_text(
        Path(default_config("pt130")).read_text()
        + "/**/gain_optimizer:\n  ros__parameters:\n    retune:\n      max_mode1_shift: 0.0\n"
    )
    done = _demo(tmp_path / "out", "--params-file", str(params))
    assert done.returncode == 1, done.stderr[-2000:]
    result = json.loads(done.stdout)
    assert not result["retune_success"]
    assert result["retune_message"].startswith("verification failed: mode 1 moved")
    assert "previous gains are restored" in result["retune_message"]


NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?")


def test_demo_prints_what_the_readme_shows(tmp_path) -> None:
    readme = (ROOT / "README.md").read_text()
    start = readme.index("```text\nidentified")
    shown = readme[start + len("```text\n") : readme.index("```", start + 8)].strip().splitlines()
    done = run_cli("demo", "--out", str(tmp_path), timeout=600, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-2000:]
    printed = done.stdout.splitlines()

    def close(want: str, got: str) -> bool:
        # the same numbers, up to the last digit shown (other BLAS, other rounding)
        return all(
            float(b) == pytest.approx(float(a), rel=0.02, abs=0.15)
            for a, b in zip(NUMBER.findall(want), NUMBER.findall(got), strict=True)
        )

    for line in shown:
        skeleton = NUMBER.sub("#", line)
        alike = [got for got in printed if NUMBER.sub("#", got) == skeleton]
        assert alike, f"the demo no longer prints a line like: {line}"
        assert any(close(line, got) for got in alike), (line, alike)
