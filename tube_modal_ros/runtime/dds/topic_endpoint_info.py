"""A writer or reader of a topic, as ``rclpy.topic_endpoint_info.TopicEndpointInfo``."""

from __future__ import annotations

import dataclasses

__all__ = ["TopicEndpointInfo"]


@dataclasses.dataclass(frozen=True)
class TopicEndpointInfo:
    """One writer of a topic (the fields of rclpy's ``TopicEndpointInfo`` the suite reads)."""

    node_name: str
    node_namespace: str
    topic_name: str
    endpoint_gid: str
