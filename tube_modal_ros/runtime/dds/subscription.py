"""Subscriptions, as ``rclpy.subscription.Subscription``."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from cyclonedds.core import ReadCondition
from cyclonedds.sub import DataReader

from .callback_groups import CallbackGroup
from .graph import matched
from .qos import (
    QoSProfile,
    incompatible_qos_listener,
    to_cyclone,
)
from .waitable import _ANY_NEW, _type_tag, _Waitable

if TYPE_CHECKING:
    from .node import Node

__all__ = ["Subscription"]


class Subscription(_Waitable):
    """Calls ``callback(msg)`` for every message received on one topic."""

    def __init__(
        self,
        node: Node,
        msg_type: type,
        topic: str,
        callback: Callable[[Any], None],
        qos: QoSProfile,
        callback_group: CallbackGroup,
    ) -> None:
        self.node = node
        self.msg_type = msg_type
        self.topic_name = topic
        self.callback = callback
        self.callback_group = callback_group
        self.qos_profile = qos
        self.description = f"subscription on {topic}"
        dds_topic = node.context.topic("rt" + topic, msg_type)
        tag = _type_tag(node.context, msg_type)
        self.reader = DataReader(
            node.context.participant,
            dds_topic,
            to_cyclone(qos, user_data=tag),
            listener=incompatible_qos_listener(node.get_logger(), topic, writer=False),
        )
        self.condition = ReadCondition(self.reader, _ANY_NEW)

    def handle(self, sample: Any) -> None:
        self.callback(sample)

    def guids(self) -> tuple[list[Any], list[Any]]:
        """GUIDs of the endpoint's (readers, writers), for ``ros_discovery_info``."""
        return [self.reader.guid], []

    def get_publisher_count(self) -> int:
        """Number of matched publishers (from DDS discovery)."""
        return len(matched(self.reader))

    def destroy(self) -> None:
        """Delete the DDS reader."""
        self.condition.__del__()
        self.reader.__del__()
