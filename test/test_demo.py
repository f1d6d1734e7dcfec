"""The README's main job: ``tube-modal demo`` (what ``tools/demo.sh`` runs after installing).

The simulated bench is the axisymmetric truth of ``config/pt130.yaml``; the demo's numbers are
checked against that truth's own exact solution, not against the demo's estimates.
"""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path
from typing import Any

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


def _close(want: str, got: str) -> bool:
    """The same numbers, up to the last digit shown (other BLAS, other rounding)."""
    return all(
        float(b) == pytest.approx(float(a), rel=0.02, abs=0.15)
        for a, b in zip(NUMBER.findall(want), NUMBER.findall(got), strict=True)
    )


def test_demo_prints_what_the_readme_shows(tmp_path) -> None:
    readme = (ROOT / "README.md").read_text()
    start = readme.index("```text\nidentified")
    shown = readme[start + len("```text\n") : readme.index("```", start + 8)].strip().splitlines()
    done = run_cli("demo", "--out", str(tmp_path), timeout=600, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-2000:]
    printed = done.stdout.splitlines()
    for line in shown:
        skeleton = NUMBER.sub("#", line)
        alike = [got for got in printed if NUMBER.sub("#", got) == skeleton]
        assert alike, f"the demo no longer prints a line like: {line}"
        assert any(_close(line, got) for got in alike), (line, alike)


def test_the_demo_refuses_a_domain_where_a_suite_answers(tmp_path) -> None:
    """Nodes started one by one (tube-modal run) hold no lease; the demo given their domain
    probes it, refuses in one line naming the domain and the nodes, and starts nothing: the
    running suite's next sweep is DONE."""
    import os

    from tube_modal_ros.runtime.testing import fresh_domain_id
    from tube_modal_ros.suite import Suite, SuiteClient

    domain = fresh_domain_id()  # held by this process: the demo below looks elsewhere for locks
    env = {**os.environ, "TUBE_MODAL_DOMAIN_LOCKS": str(tmp_path / "locks")}
    with Suite(default_config("pt130"), domain_id=domain, processes=True):
        client = SuiteClient(domain_id=domain)
        try:
            client.sweep(per_section=False, duration_s=0.05, timeout_sec=120)  # the suite is up
            done = run_cli(
                "demo", "--domain-id", str(domain), "--out", str(tmp_path / "out"), env=env
            )
            assert done.returncode == 2, done.stderr
            assert done.stdout == ""  # nothing started: not even the line that says so
            lines = done.stderr.strip().splitlines()
            assert len(lines) == 1, lines
            assert lines[0].startswith(f"tube-modal demo: error: DDS domain {domain} is in use")
            assert "/tube/amplifier" in lines[0] and "/tube/frf_identifier" in lines[0]
            assert "--force" in lines[0]
            assert not (tmp_path / "out").exists()
            sweep, response = client.sweep(per_section=False, duration_s=0.05, timeout_sec=120)
            assert sweep > 0 and response.h.size
            names = client.node.get_node_names_and_namespaces()
            assert names.count(("amplifier", "/tube")) == 1
        finally:
            client.close()


def _readme_instrument_lines() -> list[str]:
    text = (ROOT / "README.md").read_text()
    block = text.split("## On an NI-DAQmx device, or Red Pitaya boards", 1)[1]
    block = block.split("```bash\n", 1)[1]
    return [line for line in block.split("```", 1)[0].splitlines() if line.strip()]


def test_the_readme_demo_through_the_virtual_nidaqmx_device_prints_the_simulated_demo(
    tmp_path,
) -> None:
    """The README's line verbatim (in a scratch folder): the demo through the virtual NI
    device prints every line the simulated demo prints, with the same numbers."""
    pytest.importorskip("nidaqmx")
    (line,) = [
        x for x in _readme_instrument_lines() if x == "tube-modal demo --instrument nidaqmx"
    ]
    args = line.split()[1:]
    done = run_cli(*args, timeout=600, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    printed = done.stdout.splitlines()
    assert printed[0].startswith("the tube is a virtual NI device on 127.0.0.1:"), printed[0]
    assert "plant_sim does not run" in printed[0]
    result = json.loads((tmp_path / "demo_out" / "demo.json").read_text())
    assert result["instrument"]["kind"] == "nidaqmx"
    assert result["instrument"]["address"].startswith("127.0.0.1:")
    assert result["retune_success"], result["retune_message"]
    assert result["frf_max_error"] <= 0.01 and result["frf_max_phase_error_deg"] <= 1.0
    assert result["zloop"]["design_success"], result["zloop"]
    readme = (ROOT / "README.md").read_text()
    start = readme.index("```text\nidentified")
    shown = readme[start + len("```text\n") : readme.index("```", start + 8)].strip().splitlines()
    for want in shown:  # what the simulated demo prints, number for number
        skeleton = NUMBER.sub("#", want)
        alike = [got for got in printed if NUMBER.sub("#", got) == skeleton]
        assert alike, f"the demo on the device does not print a line like: {want}"
        assert any(_close(want, got) for got in alike), (want, alike)


def test_the_readme_demo_through_the_virtual_red_pitaya_rack(tmp_path) -> None:
    """The README's line verbatim (in a scratch folder): the demo through a virtual rack of
    three Red Pitaya boards, in frames; every section within 1 % median and 5 % maximum of
    the bench's exact response, the retune verified on the bench, the z loop designed."""
    pytest.importorskip("pyvisa")
    (line,) = [x for x in _readme_instrument_lines() if x.endswith("--instrument redpitaya")]
    done = run_cli(*line.split()[1:], timeout=600, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    first = done.stdout.splitlines()[0]
    assert first.startswith("the tube is a virtual rack of 3 Red Pitaya boards on 127.0.0.1:")
    assert "plant_sim does not run" in first
    check_redpitaya_demo(json.loads((tmp_path / "demo_out" / "demo.json").read_text()))


def _seeded_params(tmp_path: Path, seed: int) -> Path:
    """pt130 with the sensor's noise of ``seed`` (the virtual rack's bench reads it)."""
    import yaml

    base = yaml.safe_load(Path(default_config("pt130")).read_text())
    entry = base.setdefault("/**/sensor", {"ros__parameters": {}})["ros__parameters"]
    entry.setdefault("sensor", {})["seed"] = seed
    path = tmp_path / f"seed{seed}.yaml"
    path.write_text(yaml.safe_dump(base))
    return path


@pytest.mark.slow
def test_the_red_pitaya_demo_on_a_second_noise_seed(tmp_path: Path) -> None:
    """The README's line runs on the sensor's seed of pt130; here another seed of the
    sensor's noise (the rack's bench reads it from the parameter file)."""
    params = _seeded_params(tmp_path, 7)
    done = run_cli(
        "demo", "--instrument", "redpitaya", "--json", "--params-file", str(params),
        "--out", str(tmp_path / "out"), timeout=600, cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    check_redpitaya_demo(json.loads(done.stdout))


def check_redpitaya_demo(result: dict[str, Any]) -> None:
    """What the issue asks of ``tube-modal demo --instrument redpitaya --json``."""
    instrument = result["instrument"]
    assert instrument["kind"] == "redpitaya" and instrument["boards"] == 3
    assert len(instrument["address"].split(",")) == 3
    assert instrument["violations"] == [], instrument["violations"]
    assert instrument["captures"] >= 30  # a frame per 16384 samples of the sweep
    for k, section in enumerate(result["frf_sections"]):
        assert section["lines"] >= 30, (k, section)
        assert section["median_error"] < 0.01 and section["max_error"] < 0.05, (k, section)
    assert result["retune_success"], result["retune_message"]
    before, after = result["truth"]["mode_2_peak_db"]
    assert after < before - 15, (before, after)  # verified on the bench, not the fit
    assert result["zloop"]["design_success"], result["zloop"]
