"""Measure a real NI-DAQmx device and what hangs on it (amplifier, tube, sensor), for the lab.

    python bench/hil_nidaqmx.py --device Dev1 [--address HOST:PORT] [--rate 100000]
                                [--amplitude 0.1] [--sensor-m-per-v 5e-6]

Never run in CI: it drives the outputs of the device it is pointed at. It measures, through
the instrument layer the nodes use (AO and AI on one clock):

- the AO-to-AI latency in samples: the onset of the impulse response (cross-correlation of a
  pseudo-random drive on section 1), the first lag above 20 % of its peak,
- the static gain of each section (a 100 Hz sine, m/V at the DAC through the sensor's
  calibration),
- a short multisine response of each section (1 kHz to rate / 10 in 1 kHz lines),

and prints them as YAML, in the terms of the virtual device's calibration (``latency_samples``,
``static_gain_m_per_v``, ``response``). The outputs stay within +-``--amplitude`` volts (at
most 1 V unless ``--force``) and are ramped to 0 V at the end, also on Ctrl-C or an error.
Without a device it can be tried on the virtual one: ``tube-modal emulate nidaqmx``, then
``--address`` the address it prints.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tube_modal_ros.instruments.nidaqmx_driver import NiDaqmxInstrument

SECTIONS = 5


def _play(device: NiDaqmxInstrument, drive: np.ndarray, block: int = 10_000) -> np.ndarray:
    """Play ``drive`` (n, sections) from a fresh start; the AI samples of the same instants."""
    device.start(drive[:block])
    measured = []
    for first in range(block, drive.shape[0] + block, block):
        if first < drive.shape[0]:
            device.write(first, drive[first : first + block])
        count = min(block, drive.shape[0] - (first - block))
        measured.append(device.read(count)[1][:, 0])
    device.stop()
    return np.concatenate(measured)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="Dev1")
    parser.add_argument("--address", default="", help="NI gRPC Device Server (or local driver)")
    parser.add_argument("--rate", type=float, default=100e3, help="sample rate, S/s")
    parser.add_argument("--amplitude", type=float, default=0.1, help="peak drive at the DAC, V")
    parser.add_argument("--sensor-m-per-v", type=float, default=5e-6)
    parser.add_argument("--force", action="store_true", help="allow --amplitude above 1 V")
    args = parser.parse_args()
    if not 0 < args.amplitude <= (10.0 if args.force else 1.0):
        parser.error(f"--amplitude {args.amplitude} V: allowed (0, 1] V (to 10 V with --force)")
    rate = float(args.rate)
    device = NiDaqmxInstrument(args.address, device=args.device, max_step_v=args.amplitude / 50)
    device.configure(rate, 1 << 20)
    try:
        rng = np.random.default_rng(0)
        # Latency: a pseudo-random +-amplitude drive on section 1.
        n = int(0.2 * rate)
        prbs = args.amplitude * np.sign(rng.standard_normal(n))
        drive = np.zeros((n, SECTIONS))
        drive[:, 0] = prbs
        ai = _play(device, drive)
        lags = np.arange(0, 200)
        # the impulse response's estimate; its onset (first lag above 20 % of its peak)
        impulse = np.array([np.dot(prbs[: n - lag], ai[lag:] - ai.mean()) for lag in lags])
        latency = int(lags[int(np.argmax(np.abs(impulse) >= 0.2 * np.abs(impulse).max()))])
        # Static gain and a short multisine response, section by section.
        t = np.arange(int(0.1 * rate)) / rate
        static, response = [], {}
        lines = np.arange(1e3, rate / 10 + 1, 1e3)
        period = round(rate / 1e3)
        phases = rng.uniform(0, 2 * np.pi, lines.size)
        k = np.arange(period * 200)
        multisine = np.sum(np.cos(2 * np.pi * np.outer(k, lines) / rate + phases), axis=1)
        multisine *= args.amplitude / np.abs(multisine).max()
        for section in range(SECTIONS):
            drive = np.zeros((t.size, SECTIONS))
            drive[:, section] = args.amplitude * np.sin(2 * np.pi * 100.0 * t)
            ai = _play(device, drive) * args.sensor_m_per_v
            static.append(
                float(np.dot(ai, drive[:, section]) / np.dot(drive[:, section], drive[:, section]))
            )
            drive = np.zeros((k.size, SECTIONS))
            drive[:, section] = multisine
            ai = _play(device, drive) * args.sensor_m_per_v
            steady = slice(period * 4, None)  # four periods of transient
            spectrum_in = np.fft.rfft(drive[steady, section])
            spectrum_out = np.fft.rfft(ai[steady])
            bins = np.round(lines * (k.size - period * 4) / rate).astype(int)
            response[section + 1] = spectrum_out[bins] / spectrum_in[bins]
    finally:
        device.close()  # outputs ramped to 0 V
    print(f"# {args.device} at {args.address or 'the local driver'}, {rate:g} S/s")
    print(f"latency_samples: {latency}")
    print("static_gain_m_per_v: [" + ", ".join(f"{g:.4e}" for g in static) + "]")
    print("response:")
    print("  frequency_hz: [" + ", ".join(f"{f:g}" for f in lines) + "]")
    for section, h in response.items():
        print(
            f"  section_{section}_db: ["
            + ", ".join(f"{20 * np.log10(abs(x)):.2f}" for x in h)
            + "]"
        )
        print(
            f"  section_{section}_deg: ["
            + ", ".join(f"{np.degrees(np.angle(x)):.1f}" for x in h)
            + "]"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
