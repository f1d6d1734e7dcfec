"""Measure a rack of Red Pitaya boards through the loopback, for the lab.

    python bench/hil_redpitaya.py HOST[,HOST,...] [--sections 5] [--frames 8]

Never run in CI: it drives the outputs of the boards it is pointed at. Through the frame
driver the nodes use, with every section at 0 V, it plays the loopback's reference on the
spare output (the last of the last board, wired into input 2 of board 0) and prints, as
YAML:

- each board's ``*IDN?``,
- the loopback's gain and its delay in samples and in microseconds (the output-to-input
  latency: the DAC's, the cable's and the ADC's), averaged over ``--frames`` frames, with
  the spread between frames and the phase's residual about a pure delay,

in the terms the virtual rack's calibration takes (``loopback_gain``,
``loopback_delay_samples``; ``loopback_delay_samples`` is also the driver's and the nodes'
``instrument.loopback_delay_samples``). Outputs are switched off at the end, also on Ctrl-C
or an error. Without boards it can be tried on the virtual rack: ``tube-modal emulate
redpitaya``, then the addresses it prints.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tube_modal_ros.instruments.redpitaya_driver import RedPitayaRack

PERIOD = 2048


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("hosts", help="host[:port] of each board, comma-separated")
    parser.add_argument("--sections", type=int, default=5, help="outputs the sections use")
    parser.add_argument("--frames", type=int, default=8, help="frames averaged")
    parser.add_argument("--decimation", type=int, default=125, help="125 MHz / this: the rate")
    args = parser.parse_args()
    if not 1 <= args.frames <= 1000:
        parser.error(f"--frames {args.frames}: allowed 1..1000")
    rack = RedPitayaRack(
        args.hosts.replace(" ", ","),
        sections=args.sections,
        decimation=args.decimation,
        max_skew_samples=math.inf,
    )
    try:
        identities = rack.open()
        if rack.spare < 0:
            parser.error(
                f"{args.sections} sections on {len(identities)} boards leave no output for "
                "the loopback's reference"
            )
        rack.load(np.zeros((args.sections, PERIOD)))  # the sections at 0 V
        measured = [rack.loopback(rack.capture().loopback_v) for _ in range(args.frames)]
    finally:
        rack.close()
    gains, delays, residuals = (np.array(column) for column in zip(*measured, strict=True))
    delay = float(delays.mean())
    print(f"# {len(identities)} boards, {rack.rate_hz:g} S/s, {args.frames} frames")
    print("boards:")
    for identity in identities:
        print(f"  - {identity!r}")
    print(f"loopback_gain: {float(gains.mean()):.5f}")
    print(f"loopback_delay_samples: {delay:.4f}")
    print(f"loopback_latency_us: {delay / rack.rate_hz * 1e6:.4f}")
    print(f"loopback_delay_spread_samples: {float(delays.std()):.4f}")
    print(f"phase_residual_rad: {float(residuals.max()):.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
