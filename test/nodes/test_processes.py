"""Each node in its own ``tube-modal run`` process: a sweep and a retune succeed."""

from __future__ import annotations

import os

import pytest

from tube_modal_ros.config import default_config
from tube_modal_ros.devices.bench import BenchTruth
from tube_modal_ros.physics.scanner import Scanner
from tube_modal_ros.runtime.interfaces import srv
from tube_modal_ros.runtime.testing import fresh_domain_id, run_cli
from tube_modal_ros.suite import Suite, SuiteClient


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


def test_sweep_and_retune_commands_against_running_nodes(tmp_path) -> None:
    import json

    domain = fresh_domain_id()
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain)}
    with Suite(default_config("pt130"), domain_id=domain, processes=True):
        sweep = run_cli("sweep", "--json", env=env, timeout=180)
        assert sweep.returncode == 0, sweep.stderr
        report = json.loads(sweep.stdout)
        # The nodes simulate the truth of the configuration (the axisymmetric solid).
        truth = BenchTruth(method="axisymmetric", piezo_spread=0.03).model(Scanner.pt130())
        assert report["natural_frequency_hz"][0] == pytest.approx(
            truth.natural_frequency_hz[0], rel=1e-3
        )
        command = run_cli("sweep", "--command", "--json", env=env, timeout=180)
        assert command.returncode == 0, command.stderr
        assert json.loads(command.stdout)["inputs"] == ["command"]
        retune = run_cli("retune", "--json", env=env, timeout=300)
        assert retune.returncode == 0, retune.stderr
        assert json.loads(retune.stdout)["peak_change_db"][1] < -20
