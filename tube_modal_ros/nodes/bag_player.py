"""``bag_player`` node: publishes a recorded bag back onto its topics.

Two modes (``play.mode``):

``timed``
    Every message of the bag (within ``play.start_s`` .. ``play.end_s`` seconds from the
    bag's start) is published on its topic, renamed by ``play.remap`` rules ``from:=to``, at
    ``play.rate`` times the recorded pace (0: as fast as possible).
``respond``
    The player stands in for the bench: it answers every ``section_command`` / ``command``
    block with the recorded measured displacement of the same samples, so a live
    ``frf_identifier`` sweep with the recorded settings runs against the recording, with
    the same flow control as a live sweep.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import BagError, TubeModalError
from ..messages.bags import RECORDED_TYPES, read_messages, sweep_from_bag
from ..messages.convert import block_samples, signal_block
from ..runtime import api
from ..runtime.interfaces import msg
from .common import SuiteNode, declare, declare_block_limit, main_for

__all__ = ["BagPlayerNode", "main"]


class BagPlayerNode(SuiteNode):
    """Replays a bag, on a clock or in answer to sweep blocks."""

    def __init__(self, *, context: Any = None, namespace: str | None = None) -> None:
        super().__init__("bag_player", "bag_player", namespace=namespace, context=context)
        self.bag = Path(declare(self, "play.bag", "", "bag folder to play", read_only=True))
        self.mode = declare(self, "play.mode", "timed", "timed or respond", read_only=True)
        self.rate = declare(
            self, "play.rate", 1.0, "pace factor, 0 = as fast as possible", low=0.0, high=1e6
        )
        self.start_s = declare(
            self, "play.start_s", 0.0, "start, s from the bag's start", low=0.0, high=1e9
        )
        self.end_s = declare(
            self, "play.end_s", 0.0, "end, s from the start; 0 = to the end", low=0.0, high=1e9
        )
        rules = declare(self, "play.remap", [""], "topic rules from:=to")
        self.wait_s = declare(
            self,
            "play.wait_for_subscribers_s",
            2.0,
            "wait this long for every topic to have a subscriber",
            low=0.0,
            high=3600.0,
        )
        self.remap = dict(rule.split(":=", 1) for rule in rules if ":=" in rule)
        declare_block_limit(self)
        self.done = False
        if self.mode == "respond":
            sweep = sweep_from_bag(self.bag)
            self.measured = sweep.measured
            self.sample_rate_hz = sweep.excitation.sample_rate_hz
            self.channels = sweep.excitation.channels
            self.output = self.create_publisher(
                msg.SignalBlock, "measured_displacement", api.SIGNAL
            )
            for topic in ("section_command", "command"):
                self.create_subscription(msg.SignalBlock, topic, self.on_drive, api.SIGNAL)
        elif self.mode == "timed":
            self.messages = read_messages(self.bag)
            self.publishers_by_topic: dict[str, Any] = {}
            for topic, typename, _, _ in self.messages:
                target = self.remap.get(topic, topic)
                if target not in self.publishers_by_topic:
                    qos = (
                        api.LATCHED
                        if topic.endswith(("frequency_response", "section_gains"))
                        else api.SIGNAL
                    )
                    self.publishers_by_topic[target] = self.create_publisher(
                        RECORDED_TYPES[typename], target, qos
                    )
            self._thread = threading.Thread(target=self._play, daemon=True)
            self.create_timer(0.2, self._start_once)
            self._started = False
        else:
            message = f"play.mode must be timed or respond, got {self.mode!r}"
            raise BagError(message)
        self.create_timer(1.0, self.health.publish)
        self.refuse_unknown("play.")

    def _start_once(self) -> None:
        if not self._started:
            self._started = True
            self._thread.start()

    def _play(self) -> None:
        if not self.messages:
            self.done = True
            self.finished = True
            return
        deadline = time.monotonic() + self.wait_s
        while time.monotonic() < deadline and not all(
            p.get_subscription_count() for p in self.publishers_by_topic.values()
        ):
            threading.Event().wait(0.01)
        first = self.messages[0][2]
        begin = first + int(self.start_s * 1e9)
        end = first + int(self.end_s * 1e9) if self.end_s > 0 else None
        wall0 = time.monotonic()
        for topic, _, stamp, message in self.messages:
            if stamp < begin or (end is not None and stamp > end):
                continue
            if self.rate > 0:
                due = wall0 + (stamp - begin) / 1e9 / self.rate
                pause = due - time.monotonic()
                if pause > 0:
                    threading.Event().wait(pause)
            try:
                self.publishers_by_topic[self.remap.get(topic, topic)].publish(message)
            except TubeModalError as exc:
                self.health.reject(topic, exc)
            self.health.count("published")
        for publisher in self.publishers_by_topic.values():  # hand everything over first
            api.wait_for_acknowledgments(publisher, 5.0)
        self.done = True
        self.finished = True  # main() ends the process: playback is over

    def on_drive(self, block: Any) -> None:
        """Answer a drive block with the recorded measurement of the same samples."""
        try:
            data = block_samples(
                block, block.channels, self.sample_rate_hz, self.max_block_samples
            )
            first, count = int(block.first_sample), data.shape[0]
            if first + count > self.measured.size:
                message = (
                    f"block reaches sample {first + count}, the recording has {self.measured.size}"
                )
                raise BagError(message)
        except TubeModalError as exc:
            self.health.reject("drive", exc)
            return
        values = np.asarray(self.measured[first : first + count])
        self.output.publish(
            signal_block(
                first,
                values,
                self.sample_rate_hz,
                unit="m",
                names=("measured_displacement",),
                sweep_id=block.sweep_id,
                frame_id=self.get_name(),
            )
        )
        self.health.count("answered_blocks")


def main(args: list[str] | None = None) -> int:
    """``ros2 run tube_modal_ros bag_player``."""
    return main_for(BagPlayerNode, args)
