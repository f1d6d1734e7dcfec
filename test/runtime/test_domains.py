"""Private domains: suites started at the same moment on one machine never share one."""

from __future__ import annotations

import subprocess
import sys
import time

from tube_modal_ros.runtime.domains import domain_holder, lease_domain, participants_on
from tube_modal_ros.runtime.testing import run_cli

LEASE = """
import sys, time
from tube_modal_ros.runtime.domains import lease_domain
lease = lease_domain(int(sys.argv[1]), int(sys.argv[2]))
print(lease.domain_id, flush=True)
time.sleep(3)
"""


def test_processes_leasing_at_the_same_moment_get_different_domains() -> None:
    children = [
        subprocess.Popen(
            [sys.executable, "-c", LEASE, "200", "203"], stdout=subprocess.PIPE, text=True
        )
        for _ in range(4)
    ]
    got = sorted(int(child.communicate(timeout=60)[0]) for child in children)
    assert got == [200, 201, 202, 203]


def test_a_held_domain_is_skipped_and_freed_on_release() -> None:
    with lease_domain(210, 212) as first:
        assert domain_holder(first.domain_id) is not None
        with lease_domain(210, 212) as second:
            assert second.domain_id != first.domain_id
    assert domain_holder(first.domain_id) is None


def test_a_domain_with_participants_is_not_leased() -> None:
    with lease_domain(213, 213, probe=False) as held:
        env_domain = held.domain_id
    child = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tube_modal_ros.cli",
            "run",
            "sensor",
            "--domain-id",
            str(env_domain),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 30
        while not participants_on(env_domain):
            assert time.monotonic() < deadline, "the sensor never showed up"
        with lease_domain(213, 214) as lease:
            assert lease.domain_id == 214
    finally:
        child.terminate()
        child.wait(timeout=30)


def test_a_demo_on_a_domain_another_suite_holds_is_refused_in_one_line() -> None:
    with lease_domain(215, 220) as held:
        done = run_cli("demo", "--domain-id", str(held.domain_id), timeout=60)
    assert done.returncode == 2, done.stdout + done.stderr
    line = done.stderr.strip()
    assert "\n" not in line
    assert f"DDS domain {held.domain_id} is held by another tube_modal_ros suite" in line, line
