"""``bag_recorder`` node: records sweeps (or a whole session) into rosbag2 files.

Parameters: ``bag.path`` (a bag folder for a session, or the folder that receives one bag
per sweep named ``sweep_<id>``), ``bag.storage`` (mcap or sqlite3), ``bag.topics``,
``bag.per_sweep``. SIGINT and SIGTERM close the bag cleanly (metadata and index written).

Its signal readers keep everything (reliable, keep all) and the suite's signal writers wait
for them, so a recorder that falls behind slows the sweep instead of losing blocks. A gap in
the blocks of a sweep all the same (a recorder started mid-sweep) is counted in
``/diagnostics`` (``missing_samples.<topic>``) and written into the bag's metadata. A write
that fails (disk full) is reported at once (log, ``/diagnostics`` error); the recorder then
closes what it wrote as a readable bag and takes nothing more into it.
"""

from __future__ import annotations

import functools
import time
from pathlib import Path
from typing import Any

from ..errors import TubeModalError
from ..messages.bags import DEFAULT_TOPICS, RECORDED_TYPES, BagRecorder
from ..runtime import api
from .common import SuiteNode, declare, main_for

__all__ = ["BagRecorderNode", "main"]

_LATCHED = {"frequency_response", "section_gains"}


class BagRecorderNode(SuiteNode):
    """Recorder of the suite's topics."""

    def __init__(self, *, context: Any = None, namespace: str | None = None) -> None:
        super().__init__("bag_recorder", "bag_recorder", namespace=namespace, context=context)
        default = f"bags/session_{time.strftime('%Y%m%d_%H%M%S')}"
        self.path = Path(declare(self, "bag.path", default, "bag folder", read_only=True))
        self.storage = declare(self, "bag.storage", "mcap", "mcap or sqlite3", read_only=True)
        names = declare(
            self, "bag.topics", list(DEFAULT_TOPICS), "topics to record", read_only=True
        )
        self.per_sweep = declare(self, "bag.per_sweep", False, "one bag per sweep", read_only=True)
        unknown = sorted(set(names) - set(DEFAULT_TOPICS))
        if unknown:
            message = f"bag.topics: unknown topics {unknown}; known: {sorted(DEFAULT_TOPICS)}"
            raise TubeModalError(message)
        self.topics = {self.resolve_topic_name(name): DEFAULT_TOPICS[name] for name in names}
        self.latched = frozenset(self.resolve_topic_name(n) for n in names if n in _LATCHED)
        self.recorder: BagRecorder | None = None
        self.sweep = 0
        if not self.per_sweep:
            self.recorder = self._open(self.path)
        group = api.MutuallyExclusiveCallbackGroup()
        for name in names:
            topic = self.resolve_topic_name(name)
            # Keep everything a reliable writer delivers, however long a write takes.
            qos = (
                api.LATCHED
                if name in _LATCHED
                else api.QoSProfile(
                    history=api.HistoryPolicy.KEEP_ALL,
                    depth=1000,
                    reliability=api.ReliabilityPolicy.RELIABLE,
                )
            )
            self.create_subscription(
                RECORDED_TYPES[DEFAULT_TOPICS[name]],
                name,
                functools.partial(self.on_message, topic),
                qos,
                callback_group=group,
            )
        self.create_timer(1.0, self.publish_health)
        self.refuse_unknown("bag.")

    def _open(self, path: Path) -> BagRecorder:
        return BagRecorder(
            path, self.topics, storage=self.storage, latched=self.latched, on_error=self._failed
        )

    def _failed(self, error: TubeModalError) -> None:
        """A write failed: report it now, not at the next health tick."""
        self.health.count("write_failures")
        self.health.last_error = str(error)
        self.get_logger().error(str(error))
        self.publish_health()

    def on_message(self, topic: str, message: Any) -> None:
        """Write one message (opening the next per-sweep bag when a sweep starts)."""
        if (
            self.per_sweep
            and topic.endswith("sweep_status")
            and message.state == 1
            and message.sweep_id != self.sweep
        ):
            if self.recorder is not None:
                self.recorder.close()
            self.sweep = int(message.sweep_id)
            self.recorder = self._open(self.path / f"sweep_{self.sweep}")
        if self.recorder is None or self.recorder.failure is not None:
            self.health.count("skipped_messages")
            return
        try:
            self.recorder.write(topic, message)
        except TubeModalError as exc:
            self.health.reject(topic, exc)

    def publish_health(self) -> None:
        """Diagnostics: messages written and samples missing per topic, write failures."""
        recorder = self.recorder
        if recorder is not None:
            values: dict[str, Any] = {k.rsplit("/", 1)[-1]: v for k, v in recorder.counts.items()}
            for topic in recorder.missing:
                short = topic.rsplit("/", 1)[-1]
                values[f"missing_samples.{short}"] = recorder.missing_samples(topic)
            self.health.values = values
        self.health.publish()

    def destroy_node(self) -> None:
        """Write what was sent before the recorder was stopped, close the bag, then the node.

        The signal writers wait for this recorder's readers, which acknowledge what they hold
        before the node takes it: a recorder that fell behind holds a backlog, and a running
        sweep keeps adding to it. Everything written before now is recorded (however long
        the backlog takes); a sample written later ends that reader's drain, so each stream
        in the bag is a contiguous prefix of what was sent."""
        cutoff = time.time_ns()
        # the DDS runtime's readers, one batch of each in turn
        readers = [s for s in getattr(self, "subscriptions", []) if hasattr(s, "take")]
        while readers:
            for subscription in list(readers):
                samples = subscription.take()
                if not samples:
                    readers.remove(subscription)
                for sample in samples:
                    info = getattr(sample, "sample_info", None)
                    if info is not None and info.source_timestamp > cutoff:
                        readers.remove(subscription)
                        break
                    subscription.handle(sample)
        if self.recorder is not None:
            self.recorder.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """``ros2 run tube_modal_ros bag_recorder``."""
    return main_for(BagRecorderNode, args)
