"""Network exposure of a node on the default configuration, as the README's Security section
states it: every socket Cyclone DDS lets us place is on 127.0.0.1, no multicast port is
open, and only the receiving unicast ports of the domain are bound to all addresses."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time

import pytest

from tube_modal_ros.config import default_config
from tube_modal_ros.runtime.testing import private_domain_id

# DDSI-RTPS port mapping (PB, DG, PG, d0, d1; d2 and d3 are d0 + 1 and d1 + 1).
PB, DG, PG, D0, D1 = 7400, 250, 2, 0, 10
DISCOVERY_ENV = ("ROS_LOCALHOST_ONLY", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS")


def _sockets(pid: int) -> list[tuple[str, int]]:
    """(address, port) of every UDP and TCP socket of process ``pid``, from ``ss``."""
    out = subprocess.run(["ss", "-uantpH"], capture_output=True, text=True, check=True).stdout
    found = []
    for line in out.splitlines():
        if f"pid={pid}," not in line:
            continue
        local = line.split()[4]  # netid, state, recv-q, send-q, local address:port
        address, _, port = local.rpartition(":")
        found.append((address.strip("[]"), int(port)))
    return found


@pytest.mark.skipif(shutil.which("ss") is None, reason="needs ss (iproute2)")
def test_default_configuration_places_every_socket_on_loopback_or_the_unicast_ports() -> None:
    domain = private_domain_id()
    params = default_config("pt130")
    env = {k: v for k, v in os.environ.items() if k not in DISCOVERY_ENV and k != "CYCLONEDDS_URI"}
    env |= {"ROS_DOMAIN_ID": str(domain), "TUBE_MODAL_RUNTIME": "dds"}
    command = [sys.executable, "-m", "tube_modal_ros.cli", "run", "amplifier"]
    process = subprocess.Popen(
        [*command, "--params-file", str(params)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        deadline = time.monotonic() + 30
        sockets: list[tuple[str, int]] = []
        while time.monotonic() < deadline and process.poll() is None:
            sockets = _sockets(process.pid)
            if len(sockets) >= 3:
                time.sleep(1.0)  # let every socket of the participant open
                sockets = _sockets(process.pid)
                break
            time.sleep(0.2)
        assert process.poll() is None, process.communicate()[0]
    finally:
        process.terminate()
        process.wait(10)
    base = PB + DG * domain
    multicast_ports = {base + D0, base + D0 + 1}
    unicast_ports = range(base + D1, base + DG)
    assert sockets, "no socket found"
    for address, port in sockets:
        assert port not in multicast_ports, (address, port)
        if address in ("0.0.0.0", "*"):
            assert port in unicast_ports, (address, port)
        else:
            assert re.fullmatch(r"127\.\d+\.\d+\.\d+", address), (address, port)
    receiving = [p for a, p in sockets if a in ("0.0.0.0", "*")]
    # One discovery and one data port of the participant, nothing else open to other hosts.
    assert len(receiving) == 2, sockets
