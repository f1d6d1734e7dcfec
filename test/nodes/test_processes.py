"""Each node in its own ``tube-modal run`` process: a sweep and a retune succeed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tube_modal_ros.config import default_config
from tube_modal_ros.devices.bench import BenchTruth
from tube_modal_ros.physics.scanner import Scanner
from tube_modal_ros.runtime.interfaces import srv
from tube_modal_ros.runtime.testing import fresh_domain_id
from tube_modal_ros.suite import Suite, SuiteClient

ROOT = Path(__file__).resolve().parents[2]


def test_sweep_and_retune_across_processes() -> None:
    domain = fresh_domain_id()
    with Suite(default_config("pt130"), domain_id=domain, processes=True) as suite:
        assert len(suite.children) == 5
        client = SuiteClient(domain_id=domain)
        try:
            sweep, response = client.sweep(per_section=True, timeout_sec=120)
            assert sweep > 0 and len(response.inputs) == 5
            reply = client.call(
                "retune", srv.Retune.Request(suppress_modes=[2], positive=True), 300.0
            )
        finally:
            client.close()
        assert all(child.poll() is None for child in suite.children)  # nobody died
    assert reply.success, reply.message
    assert reply.peak_before_db[1] - reply.peak_after_db[1] >= 20


def _readme_dds_block() -> list[str]:
    text = (ROOT / "README.md").read_text()
    block = text.split("Here (Cyclone DDS runtime)", 1)[1].split("```bash\n", 1)[1]
    return [line for line in block.split("```", 1)[0].splitlines() if line.strip()]


def test_the_readme_lines_start_the_suite_and_sweep_and_retune_it() -> None:
    """The README's "Running the nodes" lines, verbatim but for the domain (a leased one
    instead of 42), as a user types them: five ``tube-modal run`` processes, then
    ``tube-modal sweep`` (per section and common command) and ``tube-modal retune --json``."""
    lines = _readme_dds_block()
    export, runs, last = lines[0], lines[1:-1], lines[-1]
    assert export == "export ROS_DOMAIN_ID=42", export
    assert len(runs) == 5 and all(line.startswith("tube-modal run ") for line in runs)
    assert last.startswith("tube-modal retune --json")
    domain = fresh_domain_id()
    scripts = str(Path(sys.executable).parent)  # where the tube-modal console script is
    env = {**os.environ, "PATH": scripts + os.pathsep + os.environ.get("PATH", "")}
    prefix = export.replace("42", str(domain)) + "; "
    nodes = [
        subprocess.Popen(
            ["bash", "-c", prefix + "exec " + line],
            cwd=ROOT,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for line in runs
    ]

    def shell(line: str, timeout: float) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            ["bash", "-c", prefix + line],
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )

    try:
        sweep = shell("tube-modal sweep --json", 180)
        assert sweep.returncode == 0, sweep.stderr
        report = json.loads(sweep.stdout)
        # The nodes simulate the truth of the configuration (the axisymmetric solid).
        truth = BenchTruth(method="axisymmetric", piezo_spread=0.03).model(Scanner.pt130())
        assert report["natural_frequency_hz"][0] == pytest.approx(
            truth.natural_frequency_hz[0], rel=1e-3
        )
        command = shell("tube-modal sweep --command --json", 180)
        assert command.returncode == 0, command.stderr
        assert json.loads(command.stdout)["inputs"] == ["command"]
        retune = shell(last, 300)
        assert retune.returncode == 0, retune.stderr
        assert json.loads(retune.stdout)["peak_change_db"][1] < -20
        assert all(node.poll() is None for node in nodes)  # nobody died
    finally:
        for node in nodes:
            node.send_signal(signal.SIGINT)
        for node in nodes:
            try:
                node.wait(timeout=20)
            except subprocess.TimeoutExpired:
                node.kill()
                node.wait()
    assert [node.returncode for node in nodes] == [0] * 5
