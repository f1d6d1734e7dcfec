"""A node's writer of a signal stream, and what it reports of its readers.

The signal topics are reliable and keep all: a writer waits for every reliable reader to
take a block, so a slow reader slows the stream and loses nothing. Two things fall outside
that, and a :class:`SignalWriter` reports both in the node's ``/diagnostics``:

- how long the writer waited for its readers (``waited_for_readers_s.<topic>``): on the DDS
  runtime the publisher's own count of the time it was throttled; under rclpy, where the
  wait happens inside rmw_cyclonedds_cpp, the time spent in writes that took longer than
  :data:`SLOW_WRITE_S`;
- a reader that went away in the middle of a stream (``readers_lost.<topic>``, and a warning
  with the topic and the block): it misses every block from there. That is what a reader
  stalled for longer than its participant's lease (Cyclone's default, 10 s: a process
  stopped, a machine swapping) looks like from the writer, which then stops waiting for it.
  "Nothing lost" covers readers that keep up at least that often.
"""

from __future__ import annotations

import time
from typing import Any

from ..runtime import api

__all__ = ["SLOW_WRITE_S", "SignalWriter"]

SLOW_WRITE_S = 0.01
"""A write taking longer waited for a reader (a block's own write takes about 1 ms)."""


class SignalWriter:
    """``node``'s publisher of ``SignalBlock`` on ``topic`` (the signal QoS), watching its
    readers; :meth:`publish` as a publisher's."""

    def __init__(self, node: Any, msg_type: Any, topic: str) -> None:
        self.node = node
        self.publisher = node.create_publisher(msg_type, topic, api.SIGNAL)
        self.topic_name = self.publisher.topic_name
        self.short = self.topic_name.rsplit("/", 1)[-1]
        self.slow_s = 0.0
        self.readers = 0  # matched readers at the last block of the stream
        self.lost = 0
        node.signal_writers = [*getattr(node, "signal_writers", []), self]

    def publish(self, message: Any) -> None:
        """Write one block; a reader gone since the last block of this stream is reported."""
        readers = self.publisher.get_subscription_count()
        if int(message.first_sample) != 0 and readers < self.readers:
            self.lost += self.readers - readers
            self.node.health.warn(
                self.short,
                f"{self.readers - readers} reader(s) of {self.topic_name} went away before "
                f"block {int(message.first_sample)} (a reader stalled past its lease, or "
                "left): it misses the rest of the stream",
            )
        self.readers = readers
        start = time.monotonic()
        self.publisher.publish(message)
        took = time.monotonic() - start
        if took > SLOW_WRITE_S:
            self.slow_s += took

    def get_subscription_count(self) -> int:
        """Matched readers now."""
        return int(self.publisher.get_subscription_count())

    def report(self) -> dict[str, Any]:
        """What ``/diagnostics`` carries of this writer (only what happened)."""
        waited = float(getattr(self.publisher, "blocked_s", self.slow_s))
        values: dict[str, Any] = {}
        if waited:
            values[f"waited_for_readers_s.{self.short}"] = round(waited, 3)
        if self.lost:
            values[f"readers_lost.{self.short}"] = self.lost
        return values
