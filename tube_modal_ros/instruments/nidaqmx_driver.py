"""NI-DAQmx through the real ``nidaqmx`` client: continuous hardware-timed AO with
regeneration off and continuous AI on one sample clock with a shared start trigger.

The same code runs on the local driver (NI-DAQmx installed on this PC; ``address`` empty)
and on NI's gRPC Device Server (``address`` ``host:port``): only the session options differ.
AO takes its sample clock from AI's and starts on ``/<device>/ai/StartTrigger``, so sample k
of AO and of AI are the same instant. Blocks go through the stream writer and reader (two
RPCs per block on gRPC). The index of every block comes from the device's counters: the
write position for AO, the read position for AI. NI's errors become the typed errors of
:mod:`.base` with NI's code: -200290 (output underrun), -200279 (input overrun), -200170
(no such channel); a lost gRPC connection is :class:`~.base.DeviceLostError`.

One object may own both sides, or one side each (``ai=""``: the outputs only, as the
amplifier node owns them; ``ao=""``: the input only, as the sensor node owns it): the AO
task still takes AI's sample clock and start trigger, so two processes, each with its task
on the same device, stream on one clock. A part with outputs only is armed by :meth:`start`
and runs once the input side starts.
"""

from __future__ import annotations

import math
import time
import uuid
from typing import Any

import numpy as np

from ..arrays import Array
from .base import (
    Capabilities,
    DeviceLostError,
    DiscontinuityError,
    Instrument,
    InstrumentError,
    OverrunError,
    SettingRefusedError,
    Settings,
    UnderrunError,
    check_block,
)

__all__ = ["NiDaqmxInstrument"]

UNDERRUN_CODES = (-200290, -200621, -200018)
OVERRUN_CODES = (-200279, -200010, -200141)
REFUSED_CODES = (-200170, -200077, -200265, -200431, -200432, -200561)


def _typed(error: Exception, what: str, sample: int | None = None) -> InstrumentError:
    """NI's error as one of ours, with NI's code and message."""
    import nidaqmx.errors

    code = int(getattr(error, "error_code", 0) or 0)
    said = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
    text = f"{what}: NI-DAQmx error {code}: {said}" if code else f"{what}: {said}"
    if isinstance(error, nidaqmx.errors.DaqNotFoundError):
        message = (
            "NI-DAQmx is not installed on this machine: install NI's driver here, or set "
            "instrument.address to host:port of an NI gRPC Device Server"
        )
        return SettingRefusedError(message)
    if isinstance(error, nidaqmx.errors.RpcError):
        message = (
            f"{what}: the device is lost ({said}); nothing reaches its outputs, check them "
            "at the amplifier"
        )
        return DeviceLostError(message, code, sample)
    kind: type[InstrumentError] = InstrumentError
    if code in UNDERRUN_CODES:
        kind = UnderrunError
    elif code in OVERRUN_CODES:
        kind = OverrunError
    elif code in REFUSED_CODES:
        kind = SettingRefusedError
    return kind(text, code, sample)


def _why_not(error: Exception) -> str:
    """Why a watchdog could not be armed, in a few words."""
    code = getattr(error, "error_code", 0)
    said = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
    return f"NI-DAQmx error {code}: {said}" if code else said


def _channel_numbers(channels: str) -> list[int]:
    """The channel numbers of ``Dev1/ao0:4`` (or ``Dev1/ao3``)."""
    tail = channels.rpartition("/")[2].lstrip("aoi")
    first, _, last = tail.partition(":")
    return list(range(int(first), int(last or first) + 1))


class NiDaqmxInstrument(Instrument):
    """The five amplifier inputs on ``ao`` and the sensor on ``ai`` of ``device``.

    Parameters
    ----------
    address
        ``host:port`` of NI's gRPC Device Server, or ``""`` for the local driver.
    device, ao, ai
        Device name and physical channels (``Dev1``, ``ao0:4``, ``ai0``).
    range_v
        Output and input range, +- volts.
    max_step_v
        Largest output change per sample (the slew limit in DAC volts): :meth:`stop` ramps the
        outputs to 0 V no faster.
    """

    def __init__(
        self,
        address: str = "",
        *,
        device: str = "Dev1",
        ao: str = "ao0:4",
        ai: str = "ai0",
        outputs: int = 5,
        range_v: float = 10.0,
        max_step_v: float = 0.005,
    ) -> None:
        if not ao and not ai:
            message = "an NI-DAQmx instrument needs AO or AI channels, or both"
            raise SettingRefusedError(message)
        self.address = address
        self.device = device
        self.ao_channels = f"{device}/{ao}" if ao else ""
        self.ai_channels = f"{device}/{ai}" if ai else ""
        self.outputs = int(outputs) if ao else 0
        self.max_step_v = float(max_step_v)
        self.range_v = float(range_v)
        self._channel: Any = None
        self._ao: Any = None
        self._ai: Any = None
        self._writer: Any = None
        self._reader: Any = None
        self._settings: Settings | None = None
        self._running = False
        self._last: Array | None = None  # the last output sample written
        self._written = 0  # output samples written since the start
        self._rate = 0.0
        self._watchdog: Any = None

    @property
    def capabilities(self) -> Capabilities:
        return Capabilities(
            outputs=tuple(f"{self.ao_channels}[{k}]" for k in range(self.outputs)),
            inputs=(self.ai_channels,) if self.ai_channels else (),
            output_range_v=(-self.range_v, self.range_v),
            input_range_v=(-self.range_v, self.range_v),
            max_rate_hz=2e6,
            streaming=True,
        )

    def _task(self, kind: str) -> Any:
        import nidaqmx

        name = f"tube_modal_{kind}_{uuid.uuid4().hex[:12]}"  # unique: AUTO would attach
        if not self.address:
            return nidaqmx.Task(name)
        import grpc

        if self._channel is None:
            self._channel = grpc.insecure_channel(
                self.address, options=[("grpc.enable_http_proxy", 0)]
            )
        return nidaqmx.Task(name, grpc_options=nidaqmx.GrpcSessionOptions(self._channel, ""))

    def configure(self, rate_hz: float, buffer_samples: int) -> Settings:
        from nidaqmx.constants import AcquisitionType, RegenerationMode
        from nidaqmx.stream_readers import AnalogSingleChannelReader
        from nidaqmx.stream_writers import AnalogMultiChannelWriter

        self.close()
        continuous = AcquisitionType.CONTINUOUS
        try:
            if self.ao_channels:
                self._ao = self._task("ao")
                self._ao.ao_channels.add_ao_voltage_chan(
                    self.ao_channels, min_val=-self.range_v, max_val=self.range_v
                )
                count = len(self._ao.ao_channels.channel_names)
                if count != self.outputs:
                    message = f"{self.ao_channels} has {count} channels, {self.outputs} are needed"
                    raise SettingRefusedError(message)
            if self.ai_channels:
                self._ai = self._task("ai")
                self._ai.ai_channels.add_ai_voltage_chan(
                    self.ai_channels, min_val=-self.range_v, max_val=self.range_v
                )
                self._ai.timing.cfg_samp_clk_timing(
                    rate_hz, sample_mode=continuous, samps_per_chan=int(buffer_samples)
                )
            if self._ao is not None:
                self._ao.timing.cfg_samp_clk_timing(
                    rate_hz,
                    source=f"/{self.device}/ai/SampleClock",
                    sample_mode=continuous,
                    samps_per_chan=int(buffer_samples),
                )
                self._ao.triggers.start_trigger.cfg_dig_edge_start_trig(
                    f"/{self.device}/ai/StartTrigger"
                )
                self._ao.out_stream.regen_mode = RegenerationMode.DONT_ALLOW_REGENERATION
                self._writer = AnalogMultiChannelWriter(self._ao.out_stream, auto_start=False)
            if self._ai is not None:
                self._reader = AnalogSingleChannelReader(self._ai.in_stream)
            rate = float((self._ai or self._ao).timing.samp_clk_rate)
        except InstrumentError:
            self.close()
            raise
        except Exception as exc:
            self.close()
            raise _typed(exc, "configuring the device") from None
        self._rate = rate
        self._settings = Settings(
            rate_hz=rate,
            outputs=self.capabilities.outputs,
            inputs=self.capabilities.inputs,
            output_range_v=(-self.range_v, self.range_v) if self.outputs else (0.0, 0.0),
            input_range_v=(-self.range_v, self.range_v),
            buffer_samples=int(buffer_samples),
        )
        return self._settings

    def _check(self, block: Array) -> Array:
        return check_block(block, self.outputs, (-self.range_v, self.range_v))

    def start(self, first_block: Array | None = None) -> None:
        """Outputs from ``first_block`` (armed until the input side starts), then the
        input; a part with the input only takes no block."""
        if self._settings is None:
            message = "configure the instrument before starting it"
            raise SettingRefusedError(message)
        data = None if self._ao is None or first_block is None else self._check(first_block)
        try:
            if self._ao is not None and data is not None:
                self._writer.write_many_sample(np.ascontiguousarray(data.T))
                self._last, self._written = data[-1].copy(), data.shape[0]
                self._ao.start()  # armed: it starts with AI's start trigger
            if self._ai is not None:
                self._ai.start()
        except Exception as exc:
            self.stop()
            raise _typed(exc, "starting the device", 0) from None
        self._running = True

    @property
    def configured(self) -> bool:
        """Configured, and not closed or cleared by a fault since."""
        return self._settings is not None

    @property
    def running(self) -> bool:
        """Started and not stopped since."""
        return self._running

    def write(self, first_sample: int, block: Array) -> None:
        if self._ao is None:
            message = "this instrument has no outputs"
            raise SettingRefusedError(message)
        data = self._check(block)
        try:
            position = int(self._ao.out_stream.curr_write_pos)
        except Exception as exc:
            raise _typed(exc, "reading the AO write position", first_sample) from None
        if position != first_sample:
            message = (
                f"an output block for sample {first_sample}, but the device's write position "
                f"is {position}"
            )
            raise DiscontinuityError(message, 0, first_sample)
        try:
            self._writer.write_many_sample(np.ascontiguousarray(data.T))
        except Exception as exc:
            raise _typed(
                exc, f"writing the block at sample {first_sample}", first_sample
            ) from None
        self._last, self._written = data[-1].copy(), first_sample + data.shape[0]

    def read(self, count: int) -> tuple[int, Array]:
        if self._ai is None:
            message = "this instrument has no input"
            raise SettingRefusedError(message)
        buffer = np.empty(int(count))
        try:
            first = int(self._ai.in_stream.curr_read_pos)
            self._reader.read_many_sample(buffer, int(count), timeout=10.0)
        except Exception as exc:
            raise _typed(exc, f"reading {count} input samples") from None
        return first, buffer.reshape(-1, 1)

    def arm_watchdog(self, timeout_s: float) -> str:
        """Arm the device's watchdog timer with 0 V as every output's expiration state
        (:meth:`feed` resets it); ``""`` when armed, else why the device has none."""
        from nidaqmx.constants import WatchdogAOExpirState
        from nidaqmx.system.watchdog import WatchdogTask
        from nidaqmx.types import AOExpirationState

        self.disarm_watchdog()
        name = f"tube_modal_watchdog_{uuid.uuid4().hex[:12]}"
        options: Any = None
        if self.address:
            import nidaqmx

            options = nidaqmx.GrpcSessionOptions(self._channel, name)
        try:
            watchdog = WatchdogTask(self.device, name, timeout=timeout_s, grpc_options=options)
        except Exception as exc:
            return _why_not(exc)
        try:
            states = [
                AOExpirationState(f"{self.ao_channels.rpartition('/')[0]}/ao{k}", 0.0, kind)
                for k, kind in zip(
                    _channel_numbers(self.ao_channels),
                    [WatchdogAOExpirState.VOLTAGE] * self.outputs,
                    strict=False,
                )
            ]
            watchdog.cfg_watchdog_ao_expir_states(states)
            watchdog.start()
        except Exception as exc:
            try:
                watchdog.close()
            except Exception:
                pass
            return _why_not(exc)
        self._watchdog = watchdog
        return ""

    def check(self) -> None:
        """Ask the outputs how they are (an underrun between writes surfaces here, not only
        at the next write).

        :raises UnderrunError: the outputs ran dry.
        """
        if self._ao is None or not self._running:
            return
        try:
            self._ao.is_task_done()
        except Exception as exc:
            end = self._written
            raise _typed(exc, f"checking the outputs, written up to sample {end}", end) from None

    def feed(self) -> None:
        """Reset the watchdog timer (nothing without one)."""
        if self._watchdog is not None:
            try:
                self._watchdog.reset_timer()
            except Exception as exc:
                raise _typed(exc, "feeding the watchdog") from None

    def disarm_watchdog(self) -> None:
        """Stop and clear the watchdog task (never raises)."""
        watchdog, self._watchdog = self._watchdog, None
        if watchdog is not None:
            try:
                watchdog.stop()
                watchdog.close()
            except Exception:
                pass

    def ramp_to_zero(self) -> int:
        """Append a ramp from the last output to 0 V at :attr:`max_step_v` per sample and
        a short run of 0 V; the write position after it (the end of the stream)."""
        last = self._last if self._last is not None else np.zeros(self.outputs)
        steps = max(2, math.ceil(float(np.abs(last).max(initial=0.0)) / self.max_step_v) + 1)
        ramp = np.linspace(1.0, 0.0, steps)[:, None] * last[None, :]
        tail = np.zeros((max(64, steps // 4), self.outputs))
        self._writer.write_many_sample(np.ascontiguousarray(np.vstack([ramp, tail]).T))
        self._last = np.zeros(self.outputs)
        return int(self._ao.out_stream.curr_write_pos)

    def _play_out(self, target: int) -> bool:
        """Let the device generate up to sample ``target``: read the input where this
        object owns it, else wait while the device's clock runs (it stops when the input
        side, whose clock the outputs take, stopped). Whether it got there."""
        counter = self._ao.out_stream
        if self._ai is not None:
            for _ in range(64):  # the device plays what was written as input is read
                done = int(counter.total_samp_per_chan_generated)
                if done >= target:
                    return True
                count = min(target - done, 1 << 16)
                self._reader.read_many_sample(np.empty(count), count, timeout=2.0)
            return int(counter.total_samp_per_chan_generated) >= target
        generated = int(counter.total_samp_per_chan_generated)
        moved_at = time.monotonic()
        while generated < target and time.monotonic() - moved_at < 0.2:
            time.sleep(0.01)
            now = int(counter.total_samp_per_chan_generated)
            if now > generated:
                generated, moved_at = now, time.monotonic()
        return generated >= target

    def stop(self) -> None:
        """Outputs to 0 V, then stop the tasks (never raises: it is the way out). Running
        outputs are ramped from their last value to 0 V at :attr:`max_step_v` per sample
        and played out (a stopped AO channel holds its last value) before the tasks stop;
        where the ramp could not be written or did not play (an underrun, a stopped clock),
        the streaming task is cleared and 0 V written on demand."""
        held = False  # the outputs may hold a value other than 0 V
        if self._running and self._ao is not None:
            try:
                # not played out: the clock stopped (the input side went) or an underrun
                held = not self._play_out(self.ramp_to_zero())
            except Exception:  # an underrun or a lost device: the outputs hold a value
                held = True
        for task in (self._ao, self._ai):
            if task is None:
                continue
            try:
                task.stop()
            except Exception:  # a lost connection: nothing more can reach the device
                continue
        self._running = False
        self._last = None
        if held:
            self._zero_on_demand()

    def _zero_on_demand(self) -> None:
        """0 V on every output through a task of its own, written at once (the streaming
        task, which holds its last value after an underrun, is cleared first)."""
        from nidaqmx.stream_writers import AnalogMultiChannelWriter

        try:
            self._ao.close()
        except Exception:
            pass
        self._ao = self._writer = None
        self._settings = None  # configure again before the next start
        try:
            with self._task("zero") as task:
                task.ao_channels.add_ao_voltage_chan(
                    self.ao_channels, min_val=-self.range_v, max_val=self.range_v
                )
                writer = AnalogMultiChannelWriter(task.out_stream, auto_start=True)
                writer.write_many_sample(np.zeros((self.outputs, 1)))
        except Exception:  # the device is gone: nothing reaches it
            pass

    def close(self) -> None:
        self.stop()
        self.disarm_watchdog()
        for task in (self._ao, self._ai):
            if task is not None:
                try:
                    task.close()
                except Exception:
                    pass
        self._ao = self._ai = self._writer = self._reader = None
        self._settings = None
        if self._channel is not None:
            self._channel.close()
            self._channel = None
