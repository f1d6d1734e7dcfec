"""rosbag2 recording and reading of sweeps, with rosbags.

Bags are rosbag2 version 8 (ROS 2 Humble reads it), mcap by default or sqlite3, with the
message definitions of every topic stored (so ``AnyReader`` decodes them with nothing
registered) and the offered QoS profiles recorded. Messages are stored as the CDR bytes
the middleware carries.

:func:`sweep_from_bag` rebuilds a recorded sweep: the drive on ``section_command`` (or
``command``), the measured displacement and the sweep's layout from ``sweep_status``, so
that the offline estimate is computed from exactly the samples the live one used.
"""

from __future__ import annotations

import json
import queue
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer

from ..arrays import Array
from ..errors import BagError, IdentificationError
from ..identification.excitation import Excitation
from ..identification.frf import FrequencyResponse
from ..identification.kinds import kind as excitation_kind
from ..runtime.definitions import PACKAGE
from ..runtime.interfaces import definitions, msg

__all__ = [
    "DEFAULT_TOPICS",
    "RECORDED_TYPES",
    "BagRecorder",
    "RecordedSweep",
    "bag_topics",
    "deserialize",
    "read_messages",
    "scan_from_bag",
    "sweep_from_bag",
]

SIGNAL = f"{PACKAGE}/msg/SignalBlock"
DEFAULT_TOPICS: Mapping[str, str] = {
    "section_command": SIGNAL,
    "command": SIGNAL,
    "section_voltages": SIGNAL,
    "measured_displacement": SIGNAL,
    "frequency_response": f"{PACKAGE}/msg/FrequencyResponse",
    "section_gains": f"{PACKAGE}/msg/SectionGains",
    "sweep_status": f"{PACKAGE}/msg/SweepStatus",
    "scan_line": f"{PACKAGE}/msg/ScanLine",
    "scan_status": f"{PACKAGE}/msg/ScanStatus",
}
# The message class of each type the suite records and plays back, by ROS type name.
RECORDED_TYPES: Mapping[str, Any] = {
    name: getattr(msg, name.rsplit("/", 1)[-1]) for name in sorted(set(DEFAULT_TOPICS.values()))
}
COMMIT_INTERVAL_S = 0.5
COMMIT_BYTES = 2 << 20
QUEUE_MESSAGES = 64  # messages serialised but not yet written; a fuller queue makes write wait
MISSING_KEY = "tube_modal_ros.missing_samples"  # custom_data of metadata.yaml
RESERVE_NAME = ".close_reserve"
RESERVE_BYTES = 4 << 20
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}


def _qos(latched: bool, depth: int) -> Qos:
    never = QosTime(2147483647, 4294967295)
    return Qos(
        QosHistory.KEEP_LAST,
        depth,
        QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
        never,
        never,
        QosLiveliness.AUTOMATIC,
        never,
        False,
    )


def serialize(message: Any) -> bytes:
    """CDR bytes of a message of either runtime."""
    if hasattr(message, "serialize"):
        return bytes(message.serialize(use_version_2=False))
    from rclpy.serialization import serialize_message  # pragma: no cover - ROS 2 only

    return bytes(serialize_message(message))  # pragma: no cover


class BagRecorder:
    """Writes messages of named topics into one rosbag2, from any thread.

    The storage is used by one writer thread only (sqlite3 demands it); callers serialise
    the message and queue it (a full queue makes :meth:`write` wait, so memory stays
    bounded). :meth:`close` drains the queue, then writes the metadata.

    Every ``SignalBlock`` topic is checked for gaps: per sweep, each block must start where
    the one before ended, and the first one at sample 0. What is missing is counted in
    :attr:`missing` and written into the bag's metadata (``custom_data``, key
    ``tube_modal_ros.missing_samples``), so that an analysis of the bag can refuse it.

    A write that fails (disk full, storage removed) is reported through ``on_error`` at once;
    the recorder then takes nothing more and closes what it wrote as a readable bag.

    Parameters
    ----------
    path
        Bag folder to create (must not exist).
    topics
        Fully qualified topic name to ROS type name.
    storage
        ``mcap`` or ``sqlite3``.
    latched
        Topics recorded with transient-local QoS.
    on_error
        Called (from the writer thread) with the error of a failed write.
    """

    def __init__(
        self,
        path: str | Path,
        topics: Mapping[str, str],
        *,
        storage: str = "mcap",
        latched: frozenset[str] = frozenset(),
        on_error: Callable[[BagError], None] | None = None,
    ) -> None:
        if storage not in STORAGES:
            message = f"storage must be mcap or sqlite3, got {storage!r}"
            raise BagError(message)
        self.path = Path(path)
        self.topics = dict(topics)
        self.counts = dict.fromkeys(topics, 0)
        self.closed = False
        self.on_error = on_error
        # (topic, sweep id) -> next expected first_sample; topic -> [sweep, start, end) gaps
        self._next: dict[tuple[str, int], int] = {}
        self.missing: dict[str, list[tuple[int, int, int]]] = {}
        self._queue: queue.Queue[tuple[str, int, bytes] | None] = queue.Queue(QUEUE_MESSAGES)
        self._ready = threading.Event()
        self._error: Exception | None = None
        self.failure: BagError | None = None
        self._thread = threading.Thread(
            target=self._run, args=(storage, latched), name=f"bag {self.path.name}", daemon=True
        )
        self._thread.start()
        self._ready.wait()
        if self._error is not None:
            message = f"cannot create bag {self.path}: {self._error}"
            raise BagError(message) from self._error

    def _run(self, storage: str, latched: frozenset[str]) -> None:
        try:
            writer = Writer(self.path, version=8, storage_plugin=STORAGES[storage])
            writer.open()
            connections = {}
            for topic, typename in self.topics.items():
                depth = 1 if topic in latched else 50
                connections[topic] = writer.add_connection(
                    topic,
                    typename,
                    typestore=definitions.typestore,
                    offered_qos_profiles=[_qos(topic in latched, depth)],
                )
            # Room kept on the disk for closing: a full disk still ends in a readable bag.
            reserve = self.path / RESERVE_NAME
            reserve.write_bytes(bytes(RESERVE_BYTES))
        except Exception as exc:  # reported to the constructor
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        # sqlite3 keeps everything in one transaction until close; committing twice a second
        # and every few MB bounds what a killed recorder or a full disk loses
        # (``tube-modal reindex`` recovers the rest).
        commit = getattr(getattr(writer, "storage", None), "conn", None)
        if commit is not None:
            commit.commit()  # the topics and definitions, before any data can fill the disk
        last = time.monotonic()
        pending = 0
        while True:
            item = self._queue.get()
            if item is None:
                break
            if self.failure is not None:
                continue  # taken off the queue so that no producer waits on it
            topic, stamp, data = item
            try:
                writer.write(connections[topic], stamp, data)
                pending += len(data)
                if commit is not None and (
                    pending > COMMIT_BYTES or time.monotonic() - last > COMMIT_INTERVAL_S
                ):
                    commit.commit()
                    last = time.monotonic()
                    pending = 0
            except Exception as exc:
                self._fail(f"writing {topic} failed", exc)
                self._finish(writer, reserve)  # what was written is a readable bag now
        if self.failure is None:
            self._finish(writer, reserve)

    def _finish(self, writer: Writer, reserve: Path) -> None:
        if self.missing:
            writer.set_custom_data(MISSING_KEY, json.dumps(self.missing, sort_keys=True))
        reserve.unlink(missing_ok=True)  # the room that the index and metadata need
        try:
            writer.close()
        except Exception as exc:
            self._fail("closing the bag failed (tube-modal reindex recovers it)", exc)

    def _fail(self, what: str, exc: Exception) -> None:
        if self.failure is None:
            text = f"bag {self.path}: {what}: {type(exc).__name__}: {exc}; nothing more recorded"
            self.failure = BagError(text)
            if self.on_error is not None:
                self.on_error(self.failure)

    def _check_contiguous(self, topic: str, message: Any) -> None:
        """Note a gap in the blocks of one sweep (a restarted sweep may begin at 0 again)."""
        first = int(message.first_sample)
        key = (topic, int(message.sweep_id))
        expected = self._next.get(key, 0)
        end = first + len(message.data) // max(int(message.channels), 1)
        if first > expected:
            self.missing.setdefault(topic, []).append((key[1], expected, first))
        if first >= expected or first == 0:
            self._next[key] = end

    def missing_samples(self, topic: str) -> int:
        """Samples per channel missing from the blocks of ``topic`` so far."""
        return sum(end - start for _, start, end in self.missing.get(topic, []))

    def write(self, topic: str, message: Any, timestamp_ns: int | None = None) -> None:
        """Queue one message of ``topic`` for writing.

        Raises
        ------
        BagError
            The bag is closed, ``topic`` is not recorded, or an earlier write failed.
        """
        if self.failure is not None:
            raise self.failure
        if self.closed:
            text = f"bag {self.path} is closed"
            raise BagError(text)
        if topic not in self.counts:
            text = (
                f"topic {topic!r} is not recorded in {self.path}; recorded: {sorted(self.counts)}"
            )
            raise BagError(text)
        if self.topics[topic] == SIGNAL:
            self._check_contiguous(topic, message)
        stamp = time.time_ns() if timestamp_ns is None else timestamp_ns
        self._queue.put((topic, stamp, serialize(message)))
        self.counts[topic] += 1

    def close(self) -> None:
        """Write what is queued, then the metadata and index; safe to call twice."""
        if not self.closed:
            self.closed = True
            self._queue.put(None)
            self._thread.join()


def _open(path: Path) -> AnyReader:
    if not path.exists():
        message = f"bag {path} does not exist"
        raise BagError(message)
    try:
        reader = AnyReader([path])
        reader.open()
    except Exception as exc:
        message = f"bag {path} cannot be read: {type(exc).__name__}: {exc}"
        raise BagError(message) from exc
    return reader


def deserialize(raw: bytes, message_type: Any) -> Any:
    """A message of either runtime from its CDR bytes."""
    if hasattr(message_type, "deserialize"):
        return message_type.deserialize(bytes(raw))
    from rclpy.serialization import deserialize_message  # pragma: no cover - ROS 2 only

    return deserialize_message(bytes(raw), message_type)  # pragma: no cover


def read_messages(path: str | Path) -> list[tuple[str, str, int, Any]]:
    """Every message of a bag as (topic, type name, timestamp ns, message), in time order.

    Raises
    ------
    BagError
        The bag cannot be read or holds a type this package does not know.
    """
    reader = _open(Path(path))
    out = []
    counts: dict[str, int] = {}
    try:
        for connection, stamp, raw in reader.messages():
            name = connection.msgtype
            short = name.rsplit("/", 1)[-1]
            if not name.startswith(f"{PACKAGE}/msg/") or not hasattr(msg, short):
                message = f"bag {path}: topic {connection.topic} has unknown type {name}"
                raise BagError(message)
            index = counts.get(connection.topic, 0)
            counts[connection.topic] = index + 1
            try:
                value = deserialize(raw, getattr(msg, short))
            except Exception as exc:
                message = f"bag {path}: " + _corrupt(connection.topic, index, int(stamp), exc)
                raise BagError(message) from exc
            out.append((connection.topic, name, int(stamp), value))
    except BagError:
        raise
    except Exception as exc:
        message = f"bag {path} cannot be read: {type(exc).__name__}: {exc}"
        raise BagError(message) from exc
    finally:
        reader.close()
    return out


def bag_topics(path: str | Path) -> dict[str, tuple[str, int]]:
    """Topic -> (type name, message count) of a bag."""
    reader = _open(Path(path))
    try:
        return {
            topic: (info.msgtype or "", info.msgcount) for topic, info in reader.topics.items()
        }
    finally:
        reader.close()


@dataclass(frozen=True)
class RecordedSweep:
    """One sweep read back from a bag."""

    sweep_id: int
    excitation: Excitation
    measured: Array
    inputs: tuple[str, ...]
    live_response: FrequencyResponse | None


def _messages(reader: AnyReader, topic: str) -> list[Any]:
    connections = [c for c in reader.connections if c.topic == topic]
    out = []
    for index, (connection, stamp, raw) in enumerate(reader.messages(connections=connections)):
        try:
            out.append(reader.deserialize(raw, connection.msgtype))
        except Exception as exc:  # rosbags raises what its decoder meets on bad bytes
            raise BagError(_corrupt(topic, index, stamp, exc)) from exc
    return out


def _corrupt(topic: str, index: int, stamp: int, exc: Exception) -> str:
    return (
        f"record {index} of {topic} (time stamp {stamp} ns) cannot be decoded: "
        f"{type(exc).__name__}: {exc}"
    )


def _find(topics: Mapping[str, Any], name: str) -> str | None:
    for topic in topics:
        if topic == name or topic.endswith("/" + name):
            return topic
    return None


def sweep_from_bag(path: str | Path, sweep_id: int | None = None) -> RecordedSweep:
    """The last complete sweep (or ``sweep_id``) recorded in a bag.

    Raises
    ------
    BagError
        The bag cannot be read, lacks a topic the analysis needs (the message lists the
        topics present), or holds no complete sweep.
    """
    bag = Path(path)
    try:
        return _sweep_from_bag(bag, sweep_id)
    except BagError as exc:
        text = str(exc)
        raise BagError(text if text.startswith(f"bag {bag}") else f"bag {bag}: {text}") from exc
    except Exception as exc:  # inconsistent records (sizes, indices) in a damaged bag
        message = f"bag {bag} cannot be analysed: {type(exc).__name__}: {exc}"
        raise BagError(message) from exc


def _sweep_from_bag(bag: Path, sweep_id: int | None) -> RecordedSweep:
    reader = _open(bag)
    try:
        present = sorted(reader.topics)
        status_topic = _find(reader.topics, "sweep_status")
        measured_topic = _find(reader.topics, "measured_displacement")
        for name, topic in (
            ("sweep_status", status_topic),
            ("measured_displacement", measured_topic),
        ):
            if topic is None:
                message = f"bag {bag} has no {name} topic; topics present: {present}"
                raise BagError(message)
        assert status_topic is not None and measured_topic is not None
        statuses = _messages(reader, status_topic)
        done = [
            s for s in statuses if s.state == 2 and (sweep_id is None or s.sweep_id == sweep_id)
        ]
        if not done:
            message = f"bag {bag} holds no complete sweep" + (
                f" with id {sweep_id}" if sweep_id is not None else ""
            )
            raise BagError(message)
        layout = done[-1]
        chosen = int(layout.sweep_id)
        drive_name = "section_command" if layout.channels > 1 else "command"
        drive_topic = _find(reader.topics, drive_name)
        if layout.channels == 1 and drive_topic is not None:
            blocks = [b for b in _messages(reader, drive_topic) if b.sweep_id == chosen]
            if not blocks:
                drive_topic = _find(reader.topics, "section_command")
        if drive_topic is None:
            message = f"bag {bag} has no {drive_name} topic; topics present: {present}"
            raise BagError(message)
        total = int(layout.total_samples)
        drive = np.zeros((int(layout.channels), total))
        measured = np.zeros(total)
        covered: dict[str, list[tuple[int, int]]] = {drive_topic: [], measured_topic: []}
        names: tuple[str, ...] = ()
        rate = 0.0
        for block in _messages(reader, drive_topic):
            if block.sweep_id != chosen:
                continue
            data = np.asarray(block.data, dtype=float).reshape(-1, block.channels)
            drive[:, block.first_sample : block.first_sample + data.shape[0]] = data.T
            covered[drive_topic].append((block.first_sample, block.first_sample + data.shape[0]))
            names = tuple(block.channel_names)
            rate = float(block.sample_rate)
        for block in _messages(reader, measured_topic):
            if block.sweep_id != chosen:
                continue
            values = np.asarray(block.data, dtype=float)
            measured[block.first_sample : block.first_sample + values.size] = values
            covered[measured_topic].append((block.first_sample, block.first_sample + values.size))
        gaps = {topic: _missing_ranges(spans, total) for topic, spans in covered.items()}
        if any(gaps.values()):
            raise BagError(_missing_message(bag, chosen, total, gaps, _recorded_missing(reader)))
        live = None
        response_topic = _find(reader.topics, "frequency_response")
        if response_topic is not None:
            from .convert import frequency_response_from_msg

            for item in _messages(reader, response_topic):
                if item.sweep_id == chosen:
                    live = frequency_response_from_msg(item)
    finally:
        reader.close()
    excitation = _excitation(layout, drive, rate)
    return RecordedSweep(chosen, excitation, measured, names, live)


def _missing_ranges(spans: list[tuple[int, int]], total: int) -> list[tuple[int, int]]:
    """The ranges of [0, total) that no span covers."""
    missing = []
    reached = 0
    for start, end in sorted(spans):
        if start > reached:
            missing.append((reached, min(start, total)))
        reached = max(reached, end)
        if reached >= total:
            break
    if reached < total:
        missing.append((reached, total))
    return [(a, b) for a, b in missing if b > a]


def _recorded_missing(reader: AnyReader) -> str:
    """What the recorder noted as missing while it recorded (metadata custom_data)."""
    notes = []
    for one in getattr(reader, "readers", []):
        custom = getattr(getattr(one, "metadata", None), "custom", None) or {}
        if MISSING_KEY in custom:
            notes.append(str(custom[MISSING_KEY]))
    return "; ".join(notes)


def _missing_message(
    bag: Path,
    sweep: int,
    total: int,
    gaps: Mapping[str, list[tuple[int, int]]],
    recorded: str,
) -> str:
    parts = []
    for topic, ranges in gaps.items():
        if ranges:
            count = sum(b - a for a, b in ranges)
            shown = ", ".join(f"[{a}, {b})" for a, b in ranges[:8])
            more = f" and {len(ranges) - 8} more" if len(ranges) > 8 else ""
            parts.append(f"{topic} lacks {count} of {total} samples: {shown}{more}")
    text = f"bag {bag}: sweep {sweep} is incomplete, nothing is filled in: " + "; ".join(parts)
    if recorded:
        text += f" (the recorder noted gaps: {recorded})"
    return text


def _excitation(layout: Any, drive: Array, sample_rate_hz: float) -> Excitation:
    """The excitation of a recorded drive, rebuilt by its entry of the excitation table."""
    name = str(layout.excitation)
    try:
        rebuild = excitation_kind(name, offline=True).rebuild
    except IdentificationError as exc:
        raise BagError(str(exc)) from exc
    assert rebuild is not None  # an offline kind has a rebuild
    return rebuild(
        int(layout.cycle_samples), int(layout.transient_periods), drive, sample_rate_hz, name
    )


@dataclass(frozen=True)
class RecordedScan:
    """A raster scan as recorded: its lines stacked into images (NaN where no line came)."""

    scan_id: int
    height_trace: Any
    height_retrace: Any
    error_trace: Any
    error_retrace: Any
    lines_recorded: int
    status: Any  # the last ScanStatus of the scan, or None


def scan_from_bag(path: str | Path, scan_id: int | None = None) -> RecordedScan:
    """The images of the last scan (or ``scan_id``) recorded in a bag.

    Raises
    ------
    BagError
        The bag holds no line of that scan.
    """
    lines = [m for topic, _, _, m in read_messages(path) if topic.endswith("/scan_line")]
    statuses = [m for topic, _, _, m in read_messages(path) if topic.endswith("/scan_status")]
    chosen = scan_id if scan_id is not None else max((int(m.scan_id) for m in lines), default=0)
    mine = [m for m in lines if int(m.scan_id) == chosen]
    if not mine:
        which = f" {scan_id}" if scan_id is not None else ""
        message = f"bag {path} holds no line of scan{which}"
        raise BagError(message)
    rows, cols = int(mine[0].lines), len(mine[0].height_trace)
    images = {
        name: np.full((rows, cols), np.nan)
        for name in ("height_trace", "height_retrace", "error_trace", "error_retrace")
    }
    for m in mine:
        for name, image in images.items():
            image[int(m.line)] = np.asarray(getattr(m, name), dtype=float)
    status = next((s for s in reversed(statuses) if int(s.scan_id) == chosen), None)
    return RecordedScan(chosen, **images, lines_recorded=len(mine), status=status)
