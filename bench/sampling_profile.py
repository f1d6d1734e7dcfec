"""Run one node (``tube-modal run ...``) under a sampling profiler of all its threads.

    python bench/sampling_profile.py OUT.json run NODE [tube-modal run arguments]

A background thread samples every Python thread's stack every 2 ms together with that
thread's CPU clock, and files the CPU time the thread used since the last sample under the
category of the innermost frame it recognises (for a thread found waiting again, the
category it was last seen working in) (device compute, estimation, message
conversion, DDS serialisation and transport, executor, node logic); a waiting thread uses no
CPU and so counts nothing. CPU used by threads without a Python frame (Cyclone DDS's own
receive and event threads) is the process's CPU time less that of the Python threads. SIGUSR1
clears the counts (after a warm-up), SIGUSR2 writes them, in CPU seconds, to OUT.json; they
are also written at exit. Used by
``bench_graph.py``; not part of the package.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

# A thread found in one of these has finished what it ran since the last sample and waits:
# the CPU it used goes to what it was last seen doing.
WAITING = {"_worker", "wait", "_wait", "select", "sleep", "get", "acquire"}
CATEGORIES = (
    # (category, path fragment of the frame's file)
    ("device compute", "tube_modal_ros/devices/"),
    ("estimation", "tube_modal_ros/identification/"),
    ("message conversion", "tube_modal_ros/messages/convert.py"),
    ("DDS serialisation and transport", "cyclonedds/"),
    ("DDS serialisation and transport", "tube_modal_ros/runtime/dds/type_support.py"),
    ("DDS serialisation and transport", "rclpy/"),
    ("executor", "tube_modal_ros/runtime/dds/executors.py"),
    ("executor", "tube_modal_ros/runtime/dds/node.py"),
    ("node logic", "tube_modal_ros/nodes/"),
    ("node logic", "tube_modal_ros/runtime/"),
)


def category(frame) -> str:  # type: ignore[no-untyped-def]
    """Category of a stack (innermost frame first)."""
    while frame is not None:
        path = frame.f_code.co_filename.replace(os.sep, "/")
        for name, fragment in CATEGORIES:
            if fragment in path:
                return name
        frame = frame.f_back
    return "other"


class Sampler:
    def __init__(self, out: Path, interval_s: float = 0.002) -> None:
        self.out = out
        self.interval = interval_s
        self.counts: Counter[str] = Counter()
        self.innermost: Counter[str] = Counter()  # by innermost frame, for a closer look
        self.lock = threading.Lock()
        self.last: dict[int, float] = {}
        self.seen: dict[int, str] = {}  # last category a thread was seen working in
        self.started = time.monotonic()
        self.process_start = time.process_time()
        self.thread = threading.Thread(target=self._run, daemon=True, name="sampler")

    @staticmethod
    def _thread_cpu(ident: int) -> float | None:
        try:
            return time.clock_gettime(time.pthread_getcpuclockid(ident))
        except (OSError, OverflowError):
            return None  # the thread ended

    def _run(self) -> None:
        me = threading.get_ident()
        while True:
            time.sleep(self.interval)
            frames = sys._current_frames()
            with self.lock:
                for ident, frame in frames.items():
                    cpu = self._thread_cpu(ident)
                    if cpu is None:
                        continue
                    used = cpu - self.last.get(ident, cpu)
                    self.last[ident] = cpu
                    waiting = frame.f_code.co_name in WAITING
                    if not waiting:
                        self.seen[ident] = category(frame)
                    if ident != me and used > 0:
                        name = self.seen.get(ident, "other") if waiting else category(frame)
                        self.counts[name] += used
                        code = frame.f_code
                        where = f"{name}: {Path(code.co_filename).name}:{code.co_name}"
                        self.innermost[where] += used
                    elif ident == me:
                        self.counts["profiler"] += used

    def reset(self, *_: object) -> None:
        with self.lock:
            self.counts.clear()
            self.innermost.clear()
            self.started = time.monotonic()
            self.process_start = time.process_time()

    def write(self, *_: object) -> None:
        with self.lock:
            counts = dict(self.counts)
            process = time.process_time() - self.process_start
            counts["DDS threads (C)"] = max(0.0, process - sum(counts.values()))
            data = {
                "counts": counts,
                "innermost": dict(self.innermost.most_common(12)),
                "seconds": time.monotonic() - self.started,
            }
        partial = self.out.with_name(self.out.name + ".partial")
        partial.write_text(json.dumps(data))
        os.replace(partial, self.out)


def main() -> int:
    out = Path(sys.argv[1])
    sampler = Sampler(out)
    signal.signal(signal.SIGUSR1, sampler.reset)
    signal.signal(signal.SIGUSR2, sampler.write)
    sampler.thread.start()
    from tube_modal_ros.cli import main as cli

    try:
        return cli(sys.argv[2:])
    finally:
        if not out.exists():  # keep a snapshot that SIGUSR2 asked for
            sampler.write()


if __name__ == "__main__":
    raise SystemExit(main())
