"""Private domains: suites started at the same moment on one machine never share one.

The tests take whatever domains are free: another suite (a demo, a second test run) may hold
some while they run, which is the case the allocator exists for.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from tube_modal_ros.errors import ConfigError
from tube_modal_ros.runtime.domains import domain_holder, lease_domain, participants_on
from tube_modal_ros.runtime.testing import run_cli

LEASE = """
import time
from tube_modal_ros.runtime.domains import lease_domain
lease = lease_domain()
print(lease.domain_id, flush=True)
time.sleep(3)
"""


def test_processes_leasing_at_the_same_moment_get_different_domains() -> None:
    children = [
        subprocess.Popen([sys.executable, "-c", LEASE], stdout=subprocess.PIPE, text=True)
        for _ in range(6)
    ]
    got = [int(child.communicate(timeout=60)[0]) for child in children]
    assert len(set(got)) == len(got), got


def test_a_held_domain_is_skipped_and_freed_on_release() -> None:
    with lease_domain() as first:
        assert domain_holder(first.domain_id) == os.getpid()
        with pytest.raises(ConfigError, match=r"every DDS domain in \[\d+, \d+\] is held"):
            lease_domain(first.domain_id, first.domain_id)
        with lease_domain() as second:
            assert second.domain_id != first.domain_id
    assert domain_holder(first.domain_id) is None


def test_a_domain_with_participants_is_not_leased() -> None:
    with lease_domain() as free:
        domain = free.domain_id
    child = subprocess.Popen(
        [sys.executable, "-m", "tube_modal_ros.cli", "run", "sensor", "--domain-id", str(domain)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 30
        while not participants_on(domain):
            assert time.monotonic() < deadline, "the sensor never showed up"
        with pytest.raises(ConfigError, match="held by another suite or in use"):
            lease_domain(domain, domain)
    finally:
        child.terminate()
        child.wait(timeout=30)


def test_a_demo_on_a_domain_another_suite_holds_is_refused_in_one_line() -> None:
    with lease_domain() as held:
        done = run_cli("demo", "--domain-id", str(held.domain_id), timeout=60)
    assert done.returncode == 2, done.stdout + done.stderr
    line = done.stderr.strip()
    assert "\n" not in line
    assert f"DDS domain {held.domain_id} is held by another tube_modal_ros suite" in line, line
