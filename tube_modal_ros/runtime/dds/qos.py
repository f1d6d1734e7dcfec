"""Quality-of-service profiles of the Cyclone DDS runtime, named and valued as in rclpy.

:class:`QoSProfile` mirrors ``rclpy.qos.QoSProfile`` (history, depth, reliability,
durability) and :func:`to_cyclone` turns it into Cyclone DDS policies the way
rmw_cyclonedds_cpp does: reliable writers block for at most 100 ms, transient-local writers
keep their history for late joiners through the durability service, and every endpoint uses
XCDR1 (the ROS 2 wire format).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

from cyclonedds.core import Listener
from cyclonedds.qos import Policy, Qos
from cyclonedds.util import duration

from ...errors import InterfaceError

__all__ = [
    "DurabilityPolicy",
    "HistoryPolicy",
    "QoSProfile",
    "ReliabilityPolicy",
    "incompatible_qos_listener",
    "qos_profile_sensor_data",
    "qos_profile_services_default",
    "qos_profile_system_default",
    "to_cyclone",
]

# DDS QoS policy ids (DDS 1.4, 2.2.2.1.5) to the names rclpy gives rmw's policy kinds
_POLICY_NAMES = {2: "DURABILITY", 4: "DEADLINE", 8: "LIVELINESS", 11: "RELIABILITY", 13: "HISTORY"}
_POLICY_NAMES[21] = "LIFESPAN"


def incompatible_qos_listener(logger: Any, topic: str, *, writer: bool) -> Listener:
    """A listener that warns as rclpy's default incompatible-QoS callbacks do when an
    endpoint that cannot match is discovered on ``topic``."""

    def warn(_entity: Any, status: Any) -> None:
        policy = _POLICY_NAMES.get(int(getattr(status, "last_policy_id", 0)), "INVALID")
        if writer:
            text = (
                f"New subscription discovered on topic '{topic}', requesting incompatible QoS. "
                f"No messages will be sent to it. Last incompatible policy: {policy}"
            )
        else:
            text = (
                f"New publisher discovered on topic '{topic}', offering incompatible QoS. "
                f"No messages will be received from it. Last incompatible policy: {policy}"
            )
        logger.warning(text)

    if writer:
        return Listener(on_offered_incompatible_qos=warn)
    return Listener(on_requested_incompatible_qos=warn)


class ReliabilityPolicy(enum.IntEnum):
    """Reliability kind, numbered as rmw's ``rmw_qos_reliability_policy_e``."""

    SYSTEM_DEFAULT = 0
    RELIABLE = 1
    BEST_EFFORT = 2


class DurabilityPolicy(enum.IntEnum):
    """Durability kind, numbered as rmw's ``rmw_qos_durability_policy_e``."""

    SYSTEM_DEFAULT = 0
    TRANSIENT_LOCAL = 1
    VOLATILE = 2


class HistoryPolicy(enum.IntEnum):
    """History kind, numbered as rmw's ``rmw_qos_history_policy_e``."""

    SYSTEM_DEFAULT = 0
    KEEP_LAST = 1
    KEEP_ALL = 2


@dataclass(frozen=True)
class QoSProfile:
    """A QoS profile with the fields and defaults of ``rclpy.qos.QoSProfile``.

    Parameters
    ----------
    history
        Keep the last ``depth`` samples, or all of them.
    depth
        History depth for ``KEEP_LAST``, >= 1.
    reliability, durability
        As in ROS 2; system default means reliable and volatile.
    lifespan
        Seconds a written sample stays deliverable (0: for ever); rclpy takes a Duration.
    """

    history: HistoryPolicy = HistoryPolicy.KEEP_LAST
    depth: int = 10
    reliability: ReliabilityPolicy = ReliabilityPolicy.RELIABLE
    durability: DurabilityPolicy = DurabilityPolicy.VOLATILE
    lifespan: float = 0.0

    def __post_init__(self) -> None:
        if self.history != HistoryPolicy.KEEP_ALL and self.depth < 1:
            message = f"QoS depth must be >= 1 with KEEP_LAST history, got {self.depth}"
            raise InterfaceError(message)


qos_profile_system_default = QoSProfile()
qos_profile_services_default = QoSProfile()
qos_profile_sensor_data = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)


def as_profile(qos: QoSProfile | int) -> QoSProfile:
    """Accept a profile or, as rclpy does, a bare history depth."""
    if isinstance(qos, QoSProfile):
        return qos
    if isinstance(qos, int) and not isinstance(qos, bool):
        return QoSProfile(depth=qos)
    message = f"qos_profile must be a QoSProfile or a depth (int), got {qos!r}"
    raise InterfaceError(message)


def to_cyclone(profile: QoSProfile, *, user_data: bytes | None = None) -> Qos:
    """Cyclone DDS policies for ``profile``."""
    if profile.history == HistoryPolicy.KEEP_ALL:
        history = Policy.History.KeepAll
    else:
        history = Policy.History.KeepLast(profile.depth)
    if profile.reliability == ReliabilityPolicy.BEST_EFFORT:
        reliability = Policy.Reliability.BestEffort
    else:
        reliability = Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100))
    policies = [
        history,
        reliability,
        Policy.DataRepresentation(use_cdrv0_representation=True),
    ]
    if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL:
        policies.append(Policy.Durability.TransientLocal)
        policies.append(
            Policy.DurabilityService(
                cleanup_delay=duration(seconds=0),
                history=history,
                max_samples=-1,
                max_instances=-1,
                max_samples_per_instance=-1,
            )
        )
    else:
        policies.append(Policy.Durability.Volatile)
    if profile.lifespan > 0:
        policies.append(Policy.Lifespan(duration(seconds=profile.lifespan)))
    if user_data is not None:
        policies.append(Policy.Userdata(data=user_data))
    return Qos(*policies)
