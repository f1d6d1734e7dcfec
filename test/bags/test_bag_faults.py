"""Bags say what they hold: gaps are noted and refused, write failures end in a readable bag.

The full disk and the read-only directory are real tmpfs mounts (the tests run as root, as
CI does); without the right to mount they skip with the reason.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from test_bags import _record_sweep  # type: ignore[import-not-found]

from tube_modal_ros.errors import BagError
from tube_modal_ros.messages.bags import MISSING_KEY, BagRecorder, read_messages
from tube_modal_ros.messages.convert import signal_block
from tube_modal_ros.runtime.interfaces import definitions
from tube_modal_ros.runtime.testing import run_cli

SIGNAL = "tube_modal_ros/msg/SignalBlock"
TOPIC = "/tube/measured_displacement"
BLOCK = 20000


@contextlib.contextmanager
def _tmpfs(path: Path, *options: str) -> Iterator[Path]:
    path.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", ",".join(options), "tmpfs", str(path)],
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def _block(index: int, sweep: int = 7) -> object:
    rng = np.random.default_rng(index)  # incompressible, as measured samples are
    return signal_block(index * BLOCK, rng.standard_normal(BLOCK), 1e6, unit="m", sweep_id=sweep)


def _first_samples(bag: Path) -> list[int]:
    return sorted(m.first_sample for t, _, _, m in read_messages(bag) if t == TOPIC)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_full_disk_is_reported_at_once_and_leaves_a_readable_bag(
    storage: str, tmp_path: Path
) -> None:
    errors: list[BagError] = []
    with _tmpfs(tmp_path / "disk", "size=16m") as disk:
        bag = disk / "bag"
        recorder = BagRecorder(bag, {TOPIC: SIGNAL}, storage=storage, on_error=errors.append)
        written = 0
        with pytest.raises(BagError, match=r"No space left on device|disk is full") as refused:
            for index in range(200):  # 32 MB of blocks for 16 MB of disk
                recorder.write(TOPIC, _block(index))
                written += 1
        recorder.close()
        assert len(errors) == 1, errors
        assert str(errors[0]) == str(refused.value)
        assert "nothing more recorded" in str(errors[0])
        assert (bag / "metadata.yaml").is_file()
        blocks = _first_samples(bag)
    assert blocks, "nothing readable was kept"
    assert blocks == [k * BLOCK for k in range(len(blocks))], "the kept blocks have a hole"
    assert len(blocks) <= written
    print(f"{storage}: full after {written} blocks, {len(blocks)} readable, error: {errors[0]}")


def test_a_read_only_directory_and_an_existing_path_are_refused_in_one_line(
    tmp_path: Path,
) -> None:
    with _tmpfs(tmp_path / "ro", "size=1m", "ro") as readonly:
        with pytest.raises(BagError, match=r"cannot create bag .*Read-only file system"):
            BagRecorder(readonly / "bag", {TOPIC: SIGNAL})
    existing = tmp_path / "existing"
    existing.mkdir()
    with pytest.raises(BagError, match=r"cannot create bag .*existing.*exists") as refused:
        BagRecorder(existing, {TOPIC: SIGNAL})
    assert "\n" not in str(refused.value)


def test_a_gap_in_the_blocks_is_counted_and_written_into_the_metadata(tmp_path: Path) -> None:
    bag = tmp_path / "gap"
    recorder = BagRecorder(bag, {TOPIC: SIGNAL})
    for index in (0, 1, 3, 4, 7):
        recorder.write(TOPIC, _block(index))
    recorder.write(TOPIC, _block(0, sweep=8))  # a new sweep starts at 0: no gap
    recorder.close()
    assert recorder.missing_samples(TOPIC) == 3 * BLOCK
    custom = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"][
        "custom_data"
    ]
    noted = json.loads(custom[MISSING_KEY])
    assert noted == {TOPIC: [[7, 2 * BLOCK, 3 * BLOCK], [7, 5 * BLOCK, 7 * BLOCK]]}


def _without_one_block(source: Path, target: Path, drop: int) -> int:
    """Copy a bag leaving out measured block number ``drop``; its first sample."""
    with AnyReader([source]) as reader:
        with Writer(target, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
            out = {
                c.id: writer.add_connection(
                    c.topic,
                    c.msgtype,
                    typestore=definitions.typestore,
                    offered_qos_profiles=c.ext.offered_qos_profiles,
                )
                for c in reader.connections
            }
            seen = 0
            first = -1
            for connection, stamp, raw in reader.messages():
                if connection.topic == TOPIC:
                    seen += 1
                    if seen == drop + 1:
                        first = reader.deserialize(raw, connection.msgtype).first_sample
                        continue
                writer.write(out[connection.id], stamp, raw)
    return int(first)


@pytest.mark.slow
def test_analyze_refuses_a_bag_with_a_deleted_block_naming_the_samples(tmp_path: Path) -> None:
    bag, _ = _record_sweep(tmp_path, "mcap")
    assert run_cli("analyze", str(bag), timeout=120).returncode == 0
    holed = tmp_path / "holed"
    first = _without_one_block(bag, holed, drop=3)
    done = run_cli("analyze", str(holed), timeout=120)
    assert done.returncode == 2, done.stdout + done.stderr
    assert f"/tube/measured_displacement lacks {BLOCK} of" in done.stderr, done.stderr
    assert f"[{first}, {first + BLOCK})" in done.stderr, done.stderr
    assert "gains" not in done.stdout
    shutil.rmtree(holed)


def test_reindex_recovers_what_a_cut_sqlite3_bag_still_holds(tmp_path: Path) -> None:
    bag = tmp_path / "cut"
    recorder = BagRecorder(bag, {TOPIC: SIGNAL}, storage="sqlite3")
    for index in range(60):
        recorder.write(TOPIC, _block(index))
    recorder.close()
    db = next(bag.glob("*.db3"))
    db.write_bytes(db.read_bytes()[: db.stat().st_size // 2])
    (bag / "metadata.yaml").unlink()
    done = run_cli("reindex", str(bag), timeout=120)
    assert done.returncode == 0, done.stderr
    recovered = {m.first_sample: m for t, _, _, m in read_messages(bag) if t == TOPIC}
    assert len(recovered) >= 20, sorted(recovered)
    for first, block in recovered.items():  # what comes back is what was written
        assert np.array_equal(np.asarray(block.data), np.asarray(_block(first // BLOCK).data))
