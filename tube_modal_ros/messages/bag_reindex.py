"""Make a bag readable again after its recorder was killed (``tube-modal reindex BAG``).

A recorder that cannot close its bag (SIGKILL, power loss) leaves no ``metadata.yaml``; an
mcap file also lacks its summary and footer, and the record being written is cut short.
Like ``ros2 bag reindex``, this reads what the storage file holds: the complete records of
an mcap file (schemas, channels and messages, in chunks or not; a truncated last record is
dropped and reported), or the committed rows of a sqlite3 file (of a cut one, every row
whose page is still there). It writes them into a new
bag with the stored message definitions and index, then puts the new bag in the original's
place and keeps the original files in ``<BAG>.unindexed``.
"""

from __future__ import annotations

import shutil
import sqlite3
import struct
from dataclasses import dataclass
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import DECOMPRESSORS

from ..errors import BagError
from ..runtime.definitions import InterfaceDefinitions

__all__ = ["ReindexReport", "reindex"]

_MAGIC = b"\x89MCAP0\r\n"
_SCHEMA, _CHANNEL, _MESSAGE, _CHUNK = 0x03, 0x04, 0x05, 0x06


@dataclass(frozen=True)
class ReindexReport:
    """What a reindex recovered."""

    path: Path
    storage: str
    messages: int
    topics: dict[str, int]
    dropped_bytes: int
    original: Path


class _Reader:
    def __init__(self, data: bytes) -> None:
        self.data = data
        self.pos = 0

    def u16(self) -> int:
        (value,) = struct.unpack_from("<H", self.data, self.pos)
        self.pos += 2
        return int(value)

    def u32(self) -> int:
        (value,) = struct.unpack_from("<I", self.data, self.pos)
        self.pos += 4
        return int(value)

    def u64(self) -> int:
        (value,) = struct.unpack_from("<Q", self.data, self.pos)
        self.pos += 8
        return int(value)

    def text(self) -> str:
        size = self.u32()
        value = self.data[self.pos : self.pos + size].decode()
        self.pos += size
        return value

    def blob(self, size: int) -> bytes:
        value = self.data[self.pos : self.pos + size]
        self.pos += size
        return value


def _records(data: bytes, start: int = 0) -> tuple[list[tuple[int, bytes]], int]:
    """Complete ``(opcode, body)`` records from ``start``; and the bytes left over."""
    out = []
    pos = start
    while pos + 9 <= len(data):
        opcode = data[pos]
        (size,) = struct.unpack_from("<Q", data, pos + 1)
        if pos + 9 + size > len(data):
            break
        out.append((opcode, data[pos + 9 : pos + 9 + size]))
        pos += 9 + size
    return out, len(data) - pos


def _mcap_messages(
    path: Path,
) -> tuple[dict[int, str], dict[int, tuple[str, int]], list[tuple[int, int, bytes]], int]:
    data = path.read_bytes()
    if not data.startswith(_MAGIC):
        message = f"{path} is not an mcap file (no mcap magic at its start)"
        raise BagError(message)
    top, dropped = _records(data, len(_MAGIC))
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, int]] = {}
    messages: list[tuple[int, int, bytes]] = []

    def take(opcode: int, body: bytes) -> None:
        reader = _Reader(body)
        if opcode == _SCHEMA:
            schema_id = reader.u16()
            schemas[schema_id] = reader.text()
        elif opcode == _CHANNEL:
            channel_id = reader.u16()
            schema_id = reader.u16()
            channels[channel_id] = (reader.text(), schema_id)
        elif opcode == _MESSAGE:
            channel_id = reader.u16()
            reader.u32()  # sequence
            log_time = reader.u64()
            reader.u64()  # publish time
            messages.append((channel_id, log_time, body[reader.pos :]))

    for opcode, body in top:
        if opcode != _CHUNK:
            take(opcode, body)
            continue
        reader = _Reader(body)
        reader.u64()
        reader.u64()
        size = reader.u64()
        reader.u32()  # crc
        compression = reader.text()
        length = reader.u64()
        payload = reader.blob(length)
        if compression:
            if compression not in DECOMPRESSORS:
                message = f"{path}: chunk compression {compression!r} is not supported"
                raise BagError(message)
            payload = DECOMPRESSORS[compression](payload, size)
        inner, _ = _records(payload)
        for inner_opcode, inner_body in inner:
            take(inner_opcode, inner_body)
    return schemas, channels, messages, dropped


def _sqlite_messages(
    path: Path,
) -> tuple[dict[int, tuple[str, str]], list[tuple[int, int, bytes]]]:
    try:
        return _sqlite_rows(path)
    except BagError:
        cut = _whole_pages(path)
        if cut is None:
            raise
        try:
            return _sqlite_rows(cut)
        finally:
            cut.unlink(missing_ok=True)


def _whole_pages(path: Path) -> Path | None:
    """A copy of a cut sqlite3 file that says how many pages it has (None if it is not
    cut): its header still counts the pages that the cut removed, so nothing reads."""
    data = bytearray(path.read_bytes())
    if len(data) < 100 or not data.startswith(b"SQLite format 3\0"):
        return None
    (page_size,) = struct.unpack_from(">H", data, 16)
    page_size = 65536 if page_size == 1 else page_size
    (counted,) = struct.unpack_from(">I", data, 28)
    pages = len(data) // page_size
    if pages == 0 or counted <= pages:
        return None
    del data[pages * page_size :]
    struct.pack_into(">I", data, 28, pages)
    copy = path.with_name(path.name + ".whole-pages")
    copy.write_bytes(bytes(data))
    return copy


def _sqlite_rows(
    path: Path,
) -> tuple[dict[int, tuple[str, str]], list[tuple[int, int, bytes]]]:
    try:
        with sqlite3.connect(path) as db:  # a hot journal is rolled back here
            topics = {
                int(row[0]): (str(row[1]), str(row[2]))
                for row in db.execute("SELECT id, name, type FROM topics")
            }
            try:
                rows = db.execute(
                    "SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp"
                ).fetchall()
            except sqlite3.DatabaseError:  # a cut file: take the rows whose pages are there
                rows = _salvage(db)
    except sqlite3.DatabaseError as exc:
        message = f"{path} is not a readable sqlite3 bag: {exc}"
        raise BagError(message) from exc
    return topics, [(int(t), int(s), bytes(d)) for t, s, d in rows]


_SALVAGE_GAP = 4096  # ids probed past the last readable row before the scan stops


def _salvage(db: sqlite3.Connection) -> list[tuple[int, int, bytes]]:
    """Every message row that can still be read, looked up one id at a time (a row on a
    page that the cut removed fails alone, not the whole scan)."""
    rows = []
    misses = 0
    rowid = 0
    while misses < _SALVAGE_GAP:
        rowid += 1
        try:
            row = db.execute(
                "SELECT topic_id, timestamp, data FROM messages WHERE id = ?", (rowid,)
            ).fetchone()
        except sqlite3.DatabaseError:
            row = None
        if row is None:
            misses += 1
            continue
        misses = 0
        rows.append((int(row[0]), int(row[1]), bytes(row[2])))
    return rows


def reindex(path: str | Path, definitions: InterfaceDefinitions) -> ReindexReport:
    """Rebuild the bag folder ``path`` from its storage file (see the module text).

    Raises
    ------
    BagError
        No storage file, an unreadable one, or a type this package does not know.
    """
    bag = Path(path)
    files = sorted([*bag.glob("*.mcap"), *bag.glob("*.db3")]) if bag.is_dir() else []
    if len(files) != 1:
        message = f"{bag} must be a bag folder with one .mcap or .db3 file, found {len(files)}"
        raise BagError(message)
    source = files[0]
    dropped = 0
    if source.suffix == ".mcap":
        storage = "mcap"
        schemas, channels, rows, dropped = _mcap_messages(source)
        topics = {cid: (topic, schemas.get(sid, "")) for cid, (topic, sid) in channels.items()}
    else:
        storage = "sqlite3"
        topics, rows = _sqlite_messages(source)
    known = definitions.typestore.fielddefs
    for topic, typename in topics.values():
        if typename not in known:
            message = (
                f"{bag}: topic {topic} has type {typename!r}, which this package does not know"
            )
            raise BagError(message)
    original = bag.with_name(bag.name + ".unindexed")
    if original.exists():
        message = f"{original} exists already; move it away first"
        raise BagError(message)
    # The new bag is written under the original's name (rosbags names the storage file after
    # its folder, and metadata.yaml names that file), in a folder of its own beside it.
    work = bag.with_name(f".{bag.name}.reindexing")
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir()
    fresh = work / bag.name
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    counts: dict[str, int] = {}
    with Writer(fresh, version=8, storage_plugin=plugin) as writer:
        connections = {
            key: writer.add_connection(topic, typename, typestore=definitions.typestore)
            for key, (topic, typename) in topics.items()
        }
        for key, stamp, data in sorted(rows, key=lambda row: row[1]):
            if key in connections:
                writer.write(connections[key], stamp, data)
                topic = topics[key][0]
                counts[topic] = counts.get(topic, 0) + 1
    bag.rename(original)
    fresh.rename(bag)
    work.rmdir()
    return ReindexReport(bag, storage, sum(counts.values()), counts, dropped, original)
