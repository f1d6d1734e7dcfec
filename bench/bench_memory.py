"""Peak memory of each signal node's block callback against the size of the block it takes.

Each node runs on the DDS runtime; one block of N samples (the input's channel count, random
values within the limits) goes through the node's own subscription callback (input check,
device, output message and publish). The baseline, measured in the same run, is the larger
of the block's own sample bytes and those of the block the node publishes for it (N x
channels x 8; the amplifier turns one command channel into five); the ratio printed is the
Python-side peak allocation (tracemalloc, which numpy reports to) during the callback over
that baseline. The input limit
itself is the ``max_block_samples`` parameter (default 1 000 000).

    python bench/bench_memory.py [--samples 10000,100000,1000000]
"""

from __future__ import annotations

import argparse
import gc
import sys
import tracemalloc
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import docs_section

from tube_modal_ros.messages.convert import signal_block
from tube_modal_ros.nodes.amplifier import AmplifierNode
from tube_modal_ros.nodes.plant_sim import PlantSimNode
from tube_modal_ros.nodes.sensor import SensorNode
from tube_modal_ros.physics.scanner import ThinShellWarning
from tube_modal_ros.runtime.testing import TestGraph

FS = 1e6
INPUTS = {
    # name: (node class, callback, channels in, channels out, amplitude of the random input)
    "amplifier command": (AmplifierNode, "on_command", 1, 5, 1.0),
    "amplifier section_command": (AmplifierNode, "on_section_command", 5, 5, 1.0),
    "plant_sim section_voltages": (PlantSimNode, "on_voltages", 5, 1, 10.0),
    "sensor displacement": (SensorNode, "on_displacement", 1, 1, 1e-8),
}


def peak_bytes(node, callback: str, block) -> int:
    handler = getattr(node, callback)
    gc.collect()
    tracemalloc.start()
    tracemalloc.reset_peak()
    before = tracemalloc.get_traced_memory()[0]
    handler(block)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak - before


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", default="10000,100000,1000000")
    args = parser.parse_args()
    sizes = [int(float(s)) for s in args.samples.split(",")]
    warnings.simplefilter("ignore", ThinShellWarning)
    rng = np.random.default_rng(0)
    print(f"{'input':30s} {'samples':>9s} {'block MB':>9s} {'peak MB':>9s} {'ratio':>6s}")
    worst = 0.0
    with TestGraph(args=["--ros-args", "-p", "max_block_samples:=10000000"]) as graph:
        nodes = {}
        for name, (cls, callback, channels, out_channels, amplitude) in INPUTS.items():
            if cls not in nodes:
                nodes[cls] = graph.add(cls(context=graph.context, namespace="mem"))
            node = nodes[cls]
            for n in sizes:
                data = amplitude * rng.standard_normal((n, channels)) / 4
                block = signal_block(0, data, FS)
                baseline = n * max(channels, out_channels) * 8
                del data
                peak = peak_bytes(node, callback, block)
                ratio = peak / baseline
                worst = max(worst, ratio)
                print(f"{name:30s} {n:9d} {baseline / 1e6:9.2f} {peak / 1e6:9.2f} {ratio:6.1f}")
    print(f"worst peak / block ratio: {worst:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(docs_section.run(main, __file__))
