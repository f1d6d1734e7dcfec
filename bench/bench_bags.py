"""Bag recording and reading speed against the data rate of a live 1 MHz five-section sweep.

A live sweep at real time carries, per second, 1e6 samples on section_command (5 channels),
section_voltages (5 channels) and measured_displacement (1 channel): 11e6 float64 values,
88 MB/s. The bench writes one simulated second of those blocks (5000 samples per block, as
the frf_identifier sends them) with the recorder (serialise + queue + write in its writer
thread), then reads them back with rosbags' AnyReader, for mcap and sqlite3 in the same run.
The ratio is recorded data rate over the sweep's data rate at real time.

    python bench/bench_bags.py
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import docs_section
from rosbags.highlevel import AnyReader

from tube_modal_ros.messages.bags import BagRecorder
from tube_modal_ros.messages.convert import signal_block

BLOCK = 5000
SIGNAL = "tube_modal_ros/msg/SignalBlock"
TOPICS = {
    "/tube/section_command": 5,
    "/tube/section_voltages": 5,
    "/tube/measured_displacement": 1,
}
SWEEP_BYTES_PER_S = 1e6 * sum(TOPICS.values()) * 8


def messages() -> list[tuple[str, object]]:
    rng = np.random.default_rng(0)
    out = []
    for first in range(0, 1_000_000, BLOCK):
        for topic, channels in TOPICS.items():
            data = rng.standard_normal((BLOCK, channels))
            out.append((topic, signal_block(first, data, 1e6, sweep_id=1)))
    return out


def main() -> None:
    items = messages()
    payload = sum(len(m.data) * 8 for _, m in items)  # type: ignore[attr-defined]
    print(
        f"one simulated second of a 5-section sweep: {len(items)} messages, "
        f"{payload / 1e6:.0f} MB of samples (real-time rate {SWEEP_BYTES_PER_S / 1e6:.0f} MB/s)"
    )
    folder = Path(tempfile.mkdtemp())
    try:
        for storage in ("mcap", "sqlite3"):
            path = folder / storage
            start = time.perf_counter()
            recorder = BagRecorder(path, dict.fromkeys(TOPICS, SIGNAL), storage=storage)
            for topic, message in items:
                recorder.write(topic, message)
            recorder.close()
            write_s = time.perf_counter() - start
            start = time.perf_counter()
            count = 0
            with AnyReader([path]) as reader:
                for _connection, _stamp, raw in reader.messages():
                    count += len(raw) > 0
            read_s = time.perf_counter() - start
            assert count == len(items)
            print(
                f"  {storage:<8} write {payload / write_s / 1e6:8.1f} MB/s "
                f"({payload / write_s / SWEEP_BYTES_PER_S:5.1f} x the sweep)   read "
                f"{payload / read_s / 1e6:8.1f} MB/s ({payload / read_s / SWEEP_BYTES_PER_S:5.1f}"
                " x)"
            )
    finally:
        shutil.rmtree(folder)
    print("target: recording at >= 5 x the sweep's data rate")


if __name__ == "__main__":
    docs_section.run(main, __file__)
