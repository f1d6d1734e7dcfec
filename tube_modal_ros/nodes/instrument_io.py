"""The device nodes on a real instrument: the amplifier's outputs and the sensor's input.

With ``instrument.kind`` ``nidaqmx`` the ``amplifier`` node owns the AO task of an NI-DAQmx
device (one channel per amplifier input) and the ``sensor`` node its AI task (the sensor's
output); AO takes AI's sample clock and start trigger, so sample k of both is one instant.
``plant_sim`` does not run: the tube is real.

- :class:`InstrumentOutput` (the amplifier): the section gains, the hard limits and the slew
  limit are applied before the DAC (:func:`dac_config`: the limits in DAC volts, within the
  DAC's range), so no value past them is ever written. A stream starts with a block at
  ``first_sample`` 0: the outputs are armed with it and the blocks published on
  ``section_voltages`` (the volts written, times ``gain_v_per_v``) only once
  ``instrument.prefill_samples`` are in the device's buffer, so that the input side, which
  starts the clock when it sees the first block, never finds the outputs short. A stream
  ends when its sweep's last sample is written (from ``sweep_status``), when its sweep ends,
  or after ``instrument.idle_s`` without a block: the outputs ramp to 0 V at the slew limit
  and stop.
- :class:`InstrumentInput` (the sensor): reads, for each ``section_voltages`` block, as many
  samples from the device and publishes them on ``measured_displacement`` at the index the
  device's read counter gives (a block whose index differs is a discontinuity).

A fault of the device (underrun, overrun, a lost connection, a refused setting) ends the
stream: the outputs go to 0 V, nothing padded is published, the node logs it and reports it
in ``/diagnostics`` at level ERROR with ``instrument_fault`` and the sweep it hit
(``instrument_fault_sweep``), which ``frf_identifier`` ends FAILED with that text.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..devices.amplifier import Amplifier, AmplifierConfig
from ..errors import ParameterError, TubeModalError
from ..instruments.base import DiscontinuityError
from ..messages.convert import signal_block
from .common import declare

__all__ = [
    "KINDS",
    "InstrumentInput",
    "InstrumentOutput",
    "InstrumentParameters",
    "dac_config",
    "dac_limiter",
    "declare_instrument",
]

KINDS = ("simulated", "nidaqmx", "redpitaya")


@dataclass(frozen=True)
class InstrumentParameters:
    """The ``instrument.*`` parameters of a device node."""

    kind: str
    address: str
    device: str
    channels: str
    range_v: float
    buffer_samples: int
    prefill_samples: int
    idle_s: float
    autostart: bool
    watchdog_s: float
    decimation: int = 125
    settle_s: float = 0.02
    output_gain_v_per_v: float = 10.0
    loopback_delay_samples: float = 0.0
    boards: int = 3

    @property
    def where(self) -> str:
        """The device as a user names it."""
        if self.kind == "redpitaya":
            return f"the Red Pitaya rack at {self.address}"
        return f"{self.device} on {self.address or 'the local NI-DAQmx driver'}"


def declare_instrument(node: Any, channels: str) -> InstrumentParameters | None:
    """Declare the ``instrument.*`` parameters (read-only); ``None`` for the simulated
    device, else what they say. ``channels`` is the node's default physical channels."""
    kind = declare(node, "instrument.kind", "simulated", " or ".join(KINDS), read_only=True)
    values = InstrumentParameters(
        kind=kind,
        address=declare(
            node,
            "instrument.address",
            "",
            "nidaqmx: host:port of NI's gRPC Device Server ('' for the local driver); "
            "redpitaya: host[:port] of each board, comma-separated",
            read_only=True,
        ),
        device=declare(node, "instrument.device", "Dev1", "device name", read_only=True),
        channels=declare(
            node, "instrument.channels", channels, "physical channels", read_only=True
        ),
        range_v=declare(
            node,
            "instrument.range_v",
            10.0,
            "channel range +- in V (the device refuses one it lacks)",
            low=0.01,
            high=100.0,
            read_only=True,
        ),
        buffer_samples=declare(
            node,
            "instrument.buffer_samples",
            1 << 20,
            "device buffer per channel, in samples",
            low=1024,
            high=1 << 26,
            read_only=True,
        ),
        prefill_samples=declare(
            node,
            "instrument.prefill_samples",
            100_000,
            "output samples in the device before the clock may start",
            low=0,
            high=1 << 26,
            read_only=True,
        ),
        idle_s=declare(
            node,
            "instrument.idle_s",
            5.0,
            "seconds without a block after which a stream ends (outputs ramped to 0 V)",
            low=0.05,
            high=60.0,
            read_only=True,
        ),
        watchdog_s=declare(
            node,
            "instrument.watchdog_s",
            1.0,
            "the device's watchdog timeout in s: outputs to 0 V if the node stops feeding it "
            "(0: not armed)",
            low=0.0,
            high=60.0,
            read_only=True,
        ),
        autostart=declare(
            node,
            "instrument.autostart",
            True,
            "configure and activate at start and after a fault (else wait for ros2 lifecycle)",
            read_only=True,
        ),
        decimation=declare(
            node,
            "instrument.decimation",
            125,
            "redpitaya: ADC decimation (125 MHz / decimation = sample_rate_hz)",
            low=1,
            high=65536,
            read_only=True,
        ),
        settle_s=declare(
            node,
            "instrument.settle_s",
            0.02,
            "redpitaya: settling skipped after each trigger before a frame, in s",
            low=0.0,
            high=10.0,
            read_only=True,
        ),
        output_gain_v_per_v=declare(
            node,
            "instrument.output_gain_v_per_v",
            10.0,
            "redpitaya: amplifier-input volts per volt of a board's output (the line driver)",
            low=0.01,
            high=100.0,
            read_only=True,
        ),
        boards=declare(
            node,
            "instrument.boards",
            3,
            "redpitaya: boards in the rack (instrument.address names each)",
            low=1,
            high=3,
            read_only=True,
        ),
        loopback_delay_samples=declare(
            node,
            "instrument.loopback_delay_samples",
            0.0,
            "redpitaya: the loopback's own delay, synchronised (bench/hil_redpitaya.py)",
            low=-100.0,
            high=100.0,
            read_only=True,
        ),
    )
    if kind not in KINDS:
        message = f"instrument.kind {kind!r} must be one of {', '.join(KINDS)}"
        raise ParameterError(message)
    return None if kind == "simulated" else values


def open_nidaqmx(params: InstrumentParameters, *, outputs: int, max_step_v: float = 0.005) -> Any:
    """The node's part of an NI-DAQmx device: the AO channels (``outputs`` > 0) or the AI
    channel; refused in one line without the client."""
    try:
        from ..instruments.nidaqmx_driver import NiDaqmxInstrument
    except ImportError as exc:  # pragma: no cover - nidaqmx is a dependency
        message = (
            f"instrument.kind nidaqmx needs the nidaqmx package ({exc}): "
            "pip install 'nidaqmx[grpc]'"
        )
        raise ParameterError(message) from None
    return NiDaqmxInstrument(
        params.address,
        device=params.device,
        ao=params.channels if outputs else "",
        ai="" if outputs else params.channels,
        outputs=outputs or 5,
        range_v=params.range_v,
        max_step_v=max_step_v,
    )


def dac_config(config: AmplifierConfig, range_v: float) -> AmplifierConfig:
    """The amplifier's limits as seen from its input, the DAC: hard limits divided by its
    gain and kept within the DAC's +-``range_v``, the slew limit likewise; no dynamics of
    its own (the real amplifier has them)."""
    gain = config.gain_v_per_v
    return dataclasses.replace(
        config,
        gain_v_per_v=1.0,
        limit_low_v=max(config.limit_low_v / gain, -range_v),
        limit_high_v=min(config.limit_high_v / gain, range_v),
        slew_rate_v_per_us=config.slew_rate_v_per_us / gain,
    )


def dac_limiter(config: AmplifierConfig, range_v: float) -> Amplifier:
    """The gains and limits of :func:`dac_config` as a device: what the DAC is given."""
    limiter = Amplifier(dac_config(config, range_v), gains=np.ones(config.channels))
    limiter.filters = [[] for _ in range(config.channels)]  # the amplifier's own: hardware
    return limiter


def _configure(instrument: Any, rate_hz: float, params: InstrumentParameters) -> None:
    """Configure ``instrument`` at ``rate_hz``; refused if the device runs at another rate."""
    settings = instrument.configure(rate_hz, params.buffer_samples)
    if abs(settings.rate_hz - rate_hz) > 1e-9 * rate_hz:
        instrument.close()
        message = (
            f"{params.where} runs its sample clock at {settings.rate_hz:g} S/s, not the "
            f"sample_rate_hz {rate_hz:g} asked for: choose a rate the device has"
        )
        raise ParameterError(message)


class _Part:
    """What the output and the input side share: the device, its stream, its faults."""

    def __init__(self, node: Any, params: InstrumentParameters, instrument: Any) -> None:
        self.node = node
        self.params = params
        self.instrument = instrument
        self.active = False
        self.sweep_id: int | None = None  # the stream running, by its sweep
        self.failed_sweep: int | None = None  # a stream that faulted: its blocks are ignored
        self.last_block = 0.0
        self.faults = 0
        self.idle_ended: int | None = None  # a stream ended for idleness, by its sweep

    def configure(self) -> None:
        """Open and configure the device, its outputs at 0 V."""
        if not self.instrument.configured:
            _configure(self.instrument, self.node.sample_rate_hz, self.params)

    def activate(self) -> None:
        """Accept streams."""
        self.configure()
        self.active = True

    def end(self, why: str) -> None:
        """End the stream running (outputs ramped to 0 V), if any."""
        if self.sweep_id is None:
            return
        self.instrument.stop()
        self.node.get_logger().info(f"stream of sweep {self.sweep_id} ended ({why})")
        self.sweep_id = None

    def deactivate(self) -> None:
        """End the stream, outputs at 0 V; refuse streams until activated."""
        self.end("deactivated")
        self.instrument.stop()
        self.active = False

    def cleanup(self) -> None:
        """Stop and release the device."""
        self.active = False
        self.sweep_id = None
        self.instrument.close()

    def fault(self, error: TubeModalError, sweep_id: int, sample: int) -> None:
        """A fault of the device: outputs to 0 V, the stream ended, reported."""
        self.faults += 1
        self.failed_sweep = sweep_id
        self.sweep_id = None
        self.instrument.stop()
        self.instrument.close()  # a task in error is cleared; the next stream configures anew
        code = getattr(error, "code", 0)
        text = f"{error}" + ("" if code else f" (at sample {sample})")
        self.node.health.error(
            "instrument",
            text,
            instrument_fault=text,
            instrument_fault_sweep=sweep_id,
            instrument_fault_sample=sample,
            instrument_fault_code=code,
        )
        recover = getattr(self.node, "device_fault", None)
        if recover is not None:
            recover()  # the lifecycle: errorprocessing, then up again with autostart

    def usable(self, block: Any) -> bool:
        """Whether a block may go to the device (active, and not of a faulted stream)."""
        sweep = int(block.sweep_id)
        if not self.active:
            self.node.health.count("blocks_while_inactive")
            return False
        if int(block.first_sample) != 0 and sweep == self.failed_sweep:
            self.node.health.count("blocks_after_fault")
            return False
        if int(block.first_sample) != 0 and self.sweep_id is None and not self.waiting(sweep):
            self.node.health.count("blocks_outside_a_stream")
            if sweep == self.idle_ended:  # the stream was ended for idleness, and goes on
                self.idle_ended = None
                message = (
                    f"the block at sample {int(block.first_sample)} of sweep {sweep} came after "
                    f"its stream was ended for {self.params.idle_s:g} s without a block (the "
                    "host stalled, or the source paused): the stream cannot go on"
                )
                first = int(block.first_sample)
                self.fault(DiscontinuityError(message, 0, first), sweep, first)
            return False
        return True

    def waiting(self, sweep: int) -> bool:
        """Whether blocks of ``sweep`` wait to start its stream (none do here)."""
        return False

    def end_idle(self) -> None:
        """End a stream that had no block for ``idle_s``; a later block of it is a fault."""
        self.idle_ended = self.sweep_id
        self.end(f"no block for {self.params.idle_s:g} s")


class InstrumentOutput(_Part):
    """The amplifier's outputs on the device (see the module documentation)."""

    def __init__(self, node: Any, params: InstrumentParameters, max_step_v: float) -> None:
        super().__init__(
            node, params, open_nidaqmx(params, outputs=node.device.n_inputs, max_step_v=max_step_v)
        )
        self.held: list[Any] = []  # blocks written, published once the device is prefilled
        self.totals: dict[int, int] = {}  # sweep id -> its samples, from sweep_status
        self.written = 0  # samples of the stream in the device
        self.watchdog = "not armed (instrument.watchdog_s 0)"
        self._said_no_watchdog = False
        self._feeder: threading.Thread | None = None
        self._feeding = threading.Event()
        self.watchdog_error: TubeModalError | None = None  # from the feeder, reported by tick

    def configure(self) -> None:
        """Configure the device and arm its watchdog timer (0 V on expiry), or say once
        that it has none."""
        if self.instrument.configured:
            return
        self._stop_feeder()  # configuring clears the old watchdog first
        super().configure()
        timeout = self.params.watchdog_s
        if timeout <= 0:
            return
        why = self.instrument.arm_watchdog(timeout)
        if not why:
            self.watchdog = f"armed: {timeout:g} s, outputs to 0 V on expiry"
            self._start_feeder(timeout)
            return
        self.watchdog = f"none ({why}): a killed node leaves the last value on the outputs"
        if not self._said_no_watchdog:
            self._said_no_watchdog = True
            self.node.get_logger().warning(
                f"{self.params.where} has no watchdog timer: " + self.watchdog
            )

    def _start_feeder(self, timeout: float) -> None:
        """Feed the watchdog from a thread of its own, four times per timeout: the node's
        executor may be held up for longer by other callbacks (nodes sharing a process), and
        what the watchdog guards against is the process, the host or the connection dying."""
        self._stop_feeder()
        self._feeding.set()
        period = min(timeout / 4, 0.25)

        def feed() -> None:
            while self._feeding.is_set():
                try:
                    self.instrument.feed()
                except TubeModalError as exc:
                    self.watchdog_error = exc
                    return
                time.sleep(period)

        self._feeder = threading.Thread(target=feed, name="watchdog feeder", daemon=True)
        self._feeder.start()

    def _stop_feeder(self) -> None:
        self._feeding.clear()
        feeder, self._feeder = self._feeder, None
        if feeder is not None and feeder is not threading.current_thread():
            feeder.join(timeout=2.0)

    def cleanup(self) -> None:
        """Stop feeding the watchdog, then stop and release the device."""
        self._stop_feeder()
        super().cleanup()

    def fault(self, error: TubeModalError, sweep_id: int, sample: int) -> None:
        """As for every part, the feeder stopped first (the device is released)."""
        self._stop_feeder()
        super().fault(error, sweep_id, sample)

    def report_watchdog(self) -> None:
        """A watchdog that expired (the feeder saw it): a fault of the stream."""
        error, self.watchdog_error = self.watchdog_error, None
        if error is not None:
            self._stop_feeder()
            self.fault(error, self.sweep_id or 0, self.written)

    def take(self, block: Any, dac_v: np.ndarray, gain_v_per_v: float) -> list[Any]:
        """Write one block of DAC volts; the ``section_voltages`` blocks to publish now."""
        first, sweep = int(block.first_sample), int(block.sweep_id)
        try:
            if first == 0:
                self.end("a new stream starts")
                self.configure()
                self.held = []
                self.instrument.start(dac_v)
                self.sweep_id, self.failed_sweep = sweep, None
                self.node.health.clear_error()
            else:
                self.instrument.write(first, dac_v)
        except TubeModalError as exc:
            self.fault(exc, sweep, first)
            self.held = []
            return []
        self.last_block = time.monotonic()
        self.written = first + dac_v.shape[0]
        self.held.append(
            signal_block(
                first,
                dac_v * gain_v_per_v,
                self.node.sample_rate_hz,
                names=self.node.device.output_names,
                unit="V",
                sweep_id=sweep,
                frame_id=self.node.get_name(),
            )
        )
        total = self.totals.get(sweep)
        ending = total is not None and self.written >= total
        if self.written < self.params.prefill_samples and not ending:
            return []
        out, self.held = self.held, []
        return out

    def finish_if_done(self) -> None:
        """End the stream once its sweep's last sample is written (call after publishing)."""
        total = None if self.sweep_id is None else self.totals.get(self.sweep_id)
        if total is not None and self.written >= total:
            self.end(f"its {total} samples written")

    def on_sweep_status(self, status: Any, running: int, ended: tuple[int, ...]) -> None:
        """Learn a sweep's length; end its stream when it ends."""
        sweep = int(status.sweep_id)
        if int(status.state) == running and int(status.total_samples):
            self.totals[sweep] = int(status.total_samples)
            for old in sorted(self.totals)[:-16]:
                self.totals.pop(old)
        elif int(status.state) in ended and sweep == self.sweep_id:
            self.held = []
            self.end(f"the sweep ended: {status.message or 'done'}")

    def tick(self) -> list[Any]:
        """Report an expired watchdog; held blocks to publish once the source paused for
        0.2 s short of the prefill; end an idle stream."""
        self.report_watchdog()
        if self.sweep_id is None:
            return []
        try:  # outputs that ran dry while no block came: reported now, not at the next one
            self.instrument.check()
        except TubeModalError as exc:
            self.fault(exc, self.sweep_id, self.written)
            return []
        now = time.monotonic()
        if now - self.last_block > self.params.idle_s:
            self.held = []
            self.end_idle()
            return []
        # Held blocks go out before the prefill only when the source has stopped sending
        # (it waits for measurements): blocks still coming, however slowly, are held, so
        # that the input side never starts the clock on a short buffer.
        if self.held and now - self.last_block > 0.2:
            out, self.held = self.held, []
            return out
        return []


class InstrumentInput(_Part):
    """The sensor's input on the device (see the module documentation)."""

    def __init__(self, node: Any, params: InstrumentParameters, m_per_v: float) -> None:
        super().__init__(node, params, open_nidaqmx(params, outputs=0))
        self.m_per_v = m_per_v

    def take(self, block: Any) -> Any:
        """The measurement of one ``section_voltages`` block, or ``None`` after a fault."""
        first, sweep = int(block.first_sample), int(block.sweep_id)
        count = len(block.data) // max(int(block.channels), 1)
        try:
            if first == 0:
                self.end("a new stream starts")
                self.configure()
                self.instrument.start()
                self.sweep_id, self.failed_sweep = sweep, None
                self.node.health.clear_error()
            index, volts = self.instrument.read(count)
            if index != first:
                message = (
                    f"the device's read position is {index}, the block starts at {first}: "
                    "samples were lost or doubled"
                )
                raise DiscontinuityError(message, 0, first)
        except TubeModalError as exc:
            self.fault(exc, sweep, first)
            return None
        self.last_block = time.monotonic()
        return signal_block(
            index,
            volts * self.m_per_v,
            self.node.sample_rate_hz,
            names=("measured_displacement",),
            unit="m",
            sweep_id=sweep,
            frame_id=self.node.get_name(),
        )

    def tick(self) -> None:
        """Stop an idle input (it would overrun unread)."""
        if self.sweep_id is not None and time.monotonic() - self.last_block > self.params.idle_s:
            self.end_idle()
