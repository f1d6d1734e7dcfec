"""Private DDS domains for suites on one machine: a demo, a test graph, a benchmark.

Two suites on one domain (and namespace) see each other's blocks and services, which ends
in interleaved sweeps and refused retunes. :func:`lease_domain` gives a suite a domain that
no other suite on this machine holds and on which no DDS participant answers: it takes an
exclusive lock on ``<tmp>/tube_modal_ros-domains/<id>.lock`` (held until the lease is
released or the process ends, whatever ends it) and then probes the domain for participants
(someone else's ROS 2 nodes). The lock makes two suites started at the same moment pick two
domains; the probe keeps a suite off a domain that something outside the suite uses.
Leases are taken from domains 1 to 101, whose ports lie below the ephemeral port range.
"""

from __future__ import annotations

import contextlib
import fcntl
import itertools
import os
import tempfile
import time
from pathlib import Path
from typing import IO, Any

from ..errors import ConfigError
from .dds.context import MAX_DOMAIN_ID, _domain

__all__ = [
    "DomainLease",
    "domain_holder",
    "domain_in_use",
    "domain_occupants",
    "lease_domain",
    "participants_on",
]

LOW, HIGH = 1, 101
"""Leased domains: 0 is left to users' own default, and above 101 a domain's DDS ports
(7400 + 250 x id + ...) fall into Linux's ephemeral port range (32768-60999), where any
process's outgoing socket can take a port the domain needs; ROS 2 recommends 0-101 for that
reason. Humble's rmw_cyclonedds then fails with "Failed to find a free participant index"."""
PROBE_S = 0.3
OCCUPANTS_PROBE_S = 1.5
"""How long :func:`domain_occupants` listens: long enough for a node's ``ros_discovery_info``
(transient local) to arrive after its participant is discovered."""
_LEASES = itertools.count()


def _lock_dir() -> Path:
    path = Path(os.environ.get("TUBE_MODAL_DOMAIN_LOCKS") or tempfile.gettempdir())
    path = path / "tube_modal_ros-domains"
    path.mkdir(mode=0o777, parents=True, exist_ok=True)
    return path


class DomainLease:
    """A domain held by this process until :meth:`release` (or the process's end)."""

    def __init__(self, domain_id: int, lock: IO[str]) -> None:
        self.domain_id = domain_id
        self._lock: IO[str] | None = lock

    def release(self) -> None:
        """Let another suite have the domain."""
        lock, self._lock = self._lock, None
        if lock is not None:
            lock.close()

    def __enter__(self) -> DomainLease:
        return self

    def __exit__(self, *_: object) -> None:
        self.release()

    def __repr__(self) -> str:
        return f"DomainLease({self.domain_id})"


def _try_lock(domain_id: int) -> IO[str] | None:
    path = _lock_dir() / f"{domain_id}.lock"
    handle = path.open("a+")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        return None
    handle.seek(0)
    handle.truncate()
    handle.write(f"{os.getpid()}\n")
    handle.flush()
    return handle


def domain_holder(domain_id: int) -> int | None:
    """Process id of the suite that holds ``domain_id`` on this machine, None if free."""
    lock = _try_lock(domain_id)
    if lock is not None:
        lock.close()
        return None
    with contextlib.suppress(OSError, ValueError):
        return int((_lock_dir() / f"{domain_id}.lock").read_text().split()[0])
    return -1


def participants_on(domain_id: int, probe_s: float = PROBE_S) -> int:
    """How many DDS participants other than the probe answer on ``domain_id`` within
    ``probe_s`` (with the runtime's discovery settings: loopback unless configured)."""
    from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsParticipant
    from cyclonedds.domain import DomainParticipant

    _domain(domain_id)  # the runtime's configuration for this domain
    probe = DomainParticipant(domain_id)
    reader: Any = BuiltinDataReader(probe, BuiltinTopicDcpsParticipant)
    try:
        seen: set[Any] = set()
        deadline = time.monotonic() + probe_s
        while time.monotonic() < deadline:
            seen.update(s.key for s in reader.take(N=64) if hasattr(s, "key"))
            time.sleep(0.02)
        seen.discard(probe.guid)
        return len(seen)
    finally:
        reader.__del__()
        probe.__del__()


def domain_occupants(domain_id: int, probe_s: float = OCCUPANTS_PROBE_S) -> tuple[int, list[str]]:
    """Who answers on ``domain_id``: the number of DDS participants other than the probe, and
    the full names of the ROS 2 nodes they announce (sorted; a name twice is two nodes)."""
    from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsParticipant

    from .dds.context import Context

    context = Context()
    context.init([], domain_id=domain_id)
    try:
        probe = context.participant
        reader: Any = BuiltinDataReader(probe, BuiltinTopicDcpsParticipant)
        seen: set[Any] = set()
        names: list[str] = []
        deadline = time.monotonic() + probe_s
        while time.monotonic() < deadline:
            seen.update(s.key for s in reader.take(N=64) if hasattr(s, "key"))
            names = sorted(
                f"{namespace.rstrip('/')}/{name}"
                for namespace, name, _, _ in context.graph_nodes()
            )
            time.sleep(0.05)
        seen.discard(probe.guid)
        reader.__del__()
        return len(seen), names
    finally:
        context.shutdown()


def domain_in_use(domain_id: int) -> str:
    """ "" when nothing holds or answers on ``domain_id``, else one sentence that says what does
    (a suite's lease on this machine, the nodes that answer, or bare DDS participants)."""
    holder = domain_holder(domain_id)
    if holder is not None:
        return f"DDS domain {domain_id} is held by another tube_modal_ros suite (process {holder})"
    count, names = domain_occupants(domain_id)
    if not count and not names:
        return ""
    shown = ", ".join(names[:8]) + (f" and {len(names) - 8} more" if len(names) > 8 else "")
    nodes = f"nodes {shown}" if names else "no ROS 2 nodes"
    return f"DDS domain {domain_id} is in use: {count} participant(s) answer there ({nodes})"


def lease_domain(
    low: int = LOW, high: int = HIGH, *, probe_s: float = PROBE_S, probe: bool = True
) -> DomainLease:
    """A domain in [low, high] held by no other suite here and with no participant on it.

    Raises
    ------
    ConfigError
        Every domain of the range is taken.
    """
    if not 0 <= low <= high <= MAX_DOMAIN_ID:
        message = f"domain range [{low}, {high}] is outside [0, {MAX_DOMAIN_ID}]"
        raise ConfigError(message)
    count = high - low + 1
    # Each lease of a process starts further on, so that a domain just released (whose
    # processes may still be leaving) is not the next one taken.
    start = (os.getpid() + 7 * next(_LEASES)) % count
    for step in range(count):
        domain_id = low + (start + step) % count
        lock = _try_lock(domain_id)
        if lock is None:
            continue
        if probe and participants_on(domain_id, probe_s):
            lock.close()
            continue
        return DomainLease(domain_id, lock)
    message = f"every DDS domain in [{low}, {high}] is held by another suite or in use"
    raise ConfigError(message)
