"""Node processes keep freed blocks for the next one instead of mapping fresh pages."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

PROBE = """
import json, resource, sys
from tube_modal_ros.runtime.memory import keep_freed_blocks
tuned = keep_freed_blocks() if sys.argv[1] == "tuned" else False
import numpy as np
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for k in range(100):  # a block of 800 kB in, a few intermediates, 160 kB out, all freed
    raw = bytes(800_000)
    data = np.frombuffer(raw).reshape(-1, 5)
    steps = [data * 2.0, data + 1.0, np.cumsum(data, axis=0), data[:, ::-1].copy()]
    out = steps[2][:, 0] + steps[3][:, 1]
    del raw, data, steps, out
faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
print(json.dumps({"tuned": tuned, "faults": faults}))
"""


def _probe(mode: str, **env: str) -> dict[str, object]:
    clean = {k: v for k, v in os.environ.items() if not k.startswith(("MALLOC_", "GLIBC_"))}
    done = subprocess.run(
        [sys.executable, "-c", PROBE, mode],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
        env={**clean, **env},
    )
    return json.loads(done.stdout)  # type: ignore[no-any-return]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc settings")
def test_a_block_stream_reuses_freed_memory() -> None:
    default = _probe("default")
    tuned = _probe("tuned")
    assert tuned["tuned"] is True
    # 100 blocks of about 1200 pages each: the default gives the freed pages back and
    # faults them in again for the next block; kept, only the first block faults
    assert default["faults"] > 50_000  # type: ignore[operator]
    assert tuned["faults"] < 5_000  # type: ignore[operator]


def test_the_users_malloc_settings_are_kept() -> None:
    assert _probe("tuned", MALLOC_TRIM_THRESHOLD_="1000000")["tuned"] is False
