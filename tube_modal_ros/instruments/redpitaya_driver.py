"""Red Pitaya boards in frame mode through ``pyvisa`` (``pyvisa-py``), over the stock SCPI
server: each output plays one period of a periodic signal, the sensor's input captures
:data:`FRAME`-sample frames.

A rack of 1 to 3 boards: section ``j`` on board ``j // 2``, output ``j % 2 + 1``; the sensor on
input 1 of board 0; the output left over (output 2 of the last board, with 5 sections on 3
boards) plays a reference that is wired back into input 2 of board 0, so every capture
measures the last board's timing against board 0 and a capture with skew, or without the
reference (a trigger or clock that did not arrive), is refused. Board 0 is the master: its
generators start on ``SOUR:TRig:INT`` and pass the trigger down the daisy chain; the other
boards take its clock and trigger (``DAISY:SYNC:CLK``, ``DAISY:SYNC:TRig``), their generators
on ``EXT_PE``.

A capture: arm board 0's acquisition on the generator's trigger with a delay of the whole
periods that last at least ``settle_s``, put a query on every board (writes are not
acknowledged: the barrier makes sure each board has parsed everything sent before the
trigger), trigger,
wait until the buffer is full, read both inputs as big-endian float32 volts. Every frame
starts a whole number of periods after its trigger, and the time since the previous frame
is reported with it (:attr:`Frame.gap_s`), never hidden. After every configuration step the
status byte is checked and the error queue drained: a refusal names the board and the step.
Values past the board's range and periods longer than a frame are refused before anything is
sent; outputs are switched off on :meth:`RedPitayaRack.off`, on every fault and on close.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..arrays import Array
from .base import DeviceLostError, InstrumentError, SettingRefusedError
from .redpitaya_frames import (
    ADC_HZ,
    DECIMATION_FACTORS,
    FRAME,
    Frame,
    SynchronisationError,
    TriggerTimeoutError,
    dac_grid,
    frame_phase,
    parse_addresses,
    reference_bins,
    reference_period,
)

__all__ = [
    "ADC_HZ",
    "FRAME",
    "Frame",
    "RedPitayaRack",
    "SynchronisationError",
    "TriggerTimeoutError",
    "dac_grid",
    "frame_phase",
    "parse_addresses",
]


class RedPitayaRack:
    """The boards at ``addresses`` (``host[:port]`` each; see the module documentation).

    Parameters
    ----------
    sections
        Outputs used, in order (at most 2 per board).
    decimation
        ADC decimation (``ACQ:DEC:F``): the rate is 125 MHz / decimation (125: 1 MS/s).
    settle_s
        Time skipped after each trigger before the frame starts (rounded up to whole
        periods), for the tube to settle: the outputs start from rest at every trigger.
    limits_v
        Lowest and highest output value accepted, volts (within the boards' +-1 V).
    max_step_v
        Largest change from one output sample to the next (the slew limit), or None.
    max_skew_samples
        Largest delay of the last board against board 0 a capture may show.
    loopback_delay_samples
        The loopback's own delay with the boards synchronised (the DAC's and the ADC's,
        measured by ``bench/hil_redpitaya.py``), taken off before the skew is judged.
    """

    def __init__(
        self,
        addresses: str | Sequence[str],
        *,
        sections: int = 5,
        decimation: int = 125,
        settle_s: float = 0.02,
        timeout_s: float = 5.0,
        limits_v: tuple[float, float] = (-1.0, 1.0),
        max_step_v: float | None = None,
        max_skew_samples: float = 0.05,
        loopback_delay_samples: float = 0.0,
        outputs: bool = True,
        inputs: bool = True,
    ) -> None:
        if not outputs and not inputs:
            message = "a Red Pitaya rack needs its outputs or its inputs, or both"
            raise SettingRefusedError(message)
        self.owns_outputs = bool(outputs)
        self.owns_inputs = bool(inputs)
        self.addresses = parse_addresses(addresses)
        boards = len(self.addresses)
        if not 1 <= sections <= 2 * boards:
            message = f"{sections} sections need {math.ceil(sections / 2)} boards, got {boards}"
            raise SettingRefusedError(message)
        if decimation not in DECIMATION_FACTORS:
            message = f"decimation {decimation} is not 1, 2, 4, 8 or 16..65536"
            raise SettingRefusedError(message)
        low, high = (float(v) for v in limits_v)
        if not -1.0 <= low < high <= 1.0:
            message = f"limits_v {limits_v} must lie in [-1, 1] V (the boards' fast outputs)"
            raise SettingRefusedError(message)
        if not 0 <= settle_s <= 10.0:
            message = f"settle_s must be in [0, 10] s, got {settle_s}"
            raise SettingRefusedError(message)
        self.sections = int(sections)
        self.decimation = int(decimation)
        self.settle_s = float(settle_s)
        self.timeout_s = float(timeout_s)
        self.limits_v = (low, high)
        self.max_step_v = None if max_step_v is None else float(max_step_v)
        self._phase = 0
        self.max_skew_samples = float(max_skew_samples)
        self.loopback_delay_samples = float(loopback_delay_samples)
        self.spare = 2 * boards - 1 if 2 * boards - 1 >= self.sections and boards > 1 else -1
        self.identities: list[str] = []
        self._visa: Any = None
        self._boards: list[Any] = []
        self._period_samples = 0
        self._reference: Array | None = None
        self._captures = 0
        self._last_trigger = math.nan
        self._on = False

    @property
    def configured(self) -> bool:
        """Connected to its boards (opened, and not closed since)."""
        return bool(self._boards)

    @property
    def expecting(self) -> bool:
        """A period to capture frames of is known (loaded, or said by :meth:`expect`)."""
        return bool(self._period_samples)

    def check(self) -> None:
        """Ask every board for its status (a board that went away is found between
        captures, not only at the next one).

        :raises DeviceLostError: a board does not answer.
        """
        for board in range(len(self._boards)):
            self._check(board, "a status poll")

    def stop(self) -> None:
        """Outputs off (where this object owns them) and the period forgotten: the next
        stream loads or says its own (never raises)."""
        self.off()
        self._period_samples = 0

    @property
    def settle_periods(self) -> int:
        """Whole periods skipped after each trigger (at least :attr:`settle_s`)."""
        if not self._period_samples:
            return 0
        return math.ceil(self.settle_s * self.rate_hz / self._period_samples - 1e-9)

    @property
    def rate_hz(self) -> float:
        return ADC_HZ / self.decimation

    @property
    def where(self) -> str:
        return ", ".join(f"{h}:{p}" for h, p in self.addresses)

    # connection ----------------------------------------------------------------------------
    def _name(self, board: int) -> str:
        host, port = self.addresses[board]
        return f"board {board} ({host}:{port})"

    def _lost(self, board: int, exc: Exception, doing: str) -> DeviceLostError:
        message = (
            f"{self._name(board)} went away while {doing} ({type(exc).__name__}: {exc}); "
            "its outputs may play on: check them at the amplifier"
        )
        return DeviceLostError(message)

    def _write(self, board: int, command: str) -> None:
        try:
            self._boards[board].write(command)
        except Exception as exc:
            raise self._lost(board, exc, f"sending {command[:40]!r}") from None

    def _query(self, board: int, command: str) -> str:
        import pyvisa

        try:
            return str(self._boards[board].query(command)).strip()
        except pyvisa.errors.VisaIOError as exc:
            if exc.error_code != pyvisa.constants.StatusCode.error_timeout:
                raise self._lost(board, exc, f"asking {command!r}") from None
            timeout = exc
        except Exception as exc:
            raise self._lost(board, exc, f"asking {command!r}") from None
        # No reply: a query that failed (the server sends nothing then), or a board gone.
        # A status byte always comes back from a board that is there.
        if command != "*STB?":
            try:
                str(self._boards[board].query("*STB?"))
            except Exception:
                pass
            else:
                errors = self._drain(board)
                message = f"{self._name(board)} did not answer {command!r}" + (
                    f": {'; '.join(errors)}" if errors else ""
                )
                raise InstrumentError(message) from None
        raise self._lost(board, timeout, f"asking {command!r} (no reply)") from None

    def _drain(self, board: int) -> list[str]:
        """Every entry of the board's error queue (emptied)."""
        errors = []
        for _ in range(32):
            try:
                entry = str(self._boards[board].query("SYST:ERR:NEXT?")).strip()
            except Exception:
                break
            if not entry or entry.startswith("0,"):
                break
            errors.append(entry)
        return errors

    def _check(self, board: int, step: str) -> None:
        """The status byte after ``step``; the error queue drained into the refusal."""
        status = self._query(board, "*STB?")
        try:
            byte = int(float(status))
        except ValueError:
            message = f"{self._name(board)} answered *STB? with {status!r}"
            raise InstrumentError(message) from None
        if byte & 0x4:
            errors = self._drain(board)
            message = f"{self._name(board)} refused {step}: {'; '.join(errors) or 'an error'}"
            raise SettingRefusedError(message)

    def open(self) -> list[str]:
        """Connect to every board, check it is a Red Pitaya, reset it and set the daisy
        chain and the acquisition up; the boards' ``*IDN?``."""
        import pyvisa

        self.close()
        try:
            self._visa = pyvisa.ResourceManager("@py")
        except Exception as exc:
            message = f"pyvisa-py is not usable here ({exc}): pip install pyvisa pyvisa-py"
            raise SettingRefusedError(message) from None
        wanted = self.addresses if self.owns_outputs else self.addresses[:1]
        for board, (host, port) in enumerate(wanted):
            try:
                resource = self._visa.open_resource(
                    f"TCPIP::{host}::{port}::SOCKET",
                    read_termination="\r\n",
                    write_termination="\r\n",
                    timeout=int(self.timeout_s * 1000),
                )
            except Exception as exc:
                self.close()
                message = f"cannot reach {self._name(board)}: {type(exc).__name__}: {exc}"
                raise DeviceLostError(message) from None
            self._boards.append(resource)
        try:
            self.identities = [self._query(b, "*IDN?") for b in range(len(self._boards))]
            for board, identity in enumerate(self.identities):
                if not identity.upper().startswith("REDPITAYA"):
                    message = f"{self._name(board)} is not a Red Pitaya: *IDN? {identity!r}"
                    raise SettingRefusedError(message)
            for board in range(len(self._boards)):
                self._setup(board)
        except InstrumentError:
            self.close()
            raise
        return list(self.identities)

    def _setup(self, board: int) -> None:
        resets = ["*CLS"]
        resets += ["GEN:RST"] if self.owns_outputs else []
        resets += ["ACQ:RST"] if self.owns_inputs and board == 0 else []
        for command in resets:
            self._write(board, command)
        self._check(board, "the reset (" + "; ".join(resets) + ")")
        if self.owns_outputs:
            if board == 0:
                daisy = ["DAISY:TRig:Out:ENable ON", "DAISY:TRig:Out:SOUR DAC"]
            else:
                daisy = ["DAISY:SYNC:CLK ON", "DAISY:SYNC:TRig ON", "DAISY:TRig:Out:ENable ON"]
                daisy.append("DAISY:TRig:Out:SOUR DAC")
            for command in daisy:
                self._write(board, command)
            self._check(board, "the daisy chain (" + "; ".join(daisy) + ")")
        if self.owns_inputs and board == 0:
            acquisition = [
                f"ACQ:DEC:F {self.decimation}",
                "ACQ:DATA:UNITS VOLTS",
                "ACQ:DATA:FORMAT BIN",
                "ACQ:SOUR1:GAIN LV",
                "ACQ:SOUR2:GAIN LV",
            ]
            for command in acquisition:
                self._write(board, command)
            self._check(board, "the acquisition (" + "; ".join(acquisition) + ")")

    # generation ----------------------------------------------------------------------------
    def frequency_hz(self, period_samples: int) -> float:
        """The generator frequency that plays ``period_samples`` ADC samples per period."""
        return ADC_HZ / (self.decimation * period_samples)

    def load(self, period_v: Array) -> Array:
        """Load one period per section (sections, N) in volts and switch the outputs on
        (each trigger plays a burst of whole periods from 0 V back to 0 V); what the boards
        play of it, in the period's own sample order (on the DAC grid).

        The outputs must start and end at 0 V without a step: the boards start the period at
        the sample ``r`` where every section is nearest 0 V (:func:`frame_phase`) and play it
        shifted by its value there (the DC line is not one the identification uses), so the
        burst leaves 0 V and comes back to it as smoothly as the period moves.

        :raises SettingRefusedError: N is not a power of two up to :data:`FRAME`, a value
            (once shifted) is past ``limits_v`` or not finite, a step is larger than
            ``max_step_v``, or the frequency is not exact in a C float.
        """
        if not self.owns_outputs:
            message = "this rack object owns the inputs only: the outputs are loaded elsewhere"
            raise SettingRefusedError(message)
        period = np.asarray(period_v, dtype=float)
        if period.ndim != 2 or period.shape[0] != self.sections:
            message = f"a period must be ({self.sections}, samples), got {period.shape}"
            raise SettingRefusedError(message)
        samples = period.shape[1]
        if samples > FRAME or samples < 2 or FRAME % samples:
            message = (
                f"a period of {samples} samples: a board plays a period that divides its "
                f"{FRAME}-sample buffer (a power of two up to {FRAME}); nothing was sent"
            )
            raise SettingRefusedError(message)
        if not np.isfinite(period).all():
            message = "a period holds values that are not finite; nothing was sent"
            raise SettingRefusedError(message)
        phase = frame_phase(period)
        shifted = period - period[:, phase : phase + 1]
        self._check_values(shifted, phase)
        played = dac_grid(shifted)
        frequency = self.frequency_hz(samples)
        if float(np.float32(frequency)) != frequency:
            message = (
                f"{frequency!r} Hz for {samples} samples at decimation {self.decimation} is "
                "not exact in a C float (the server parses SOUR:FREQ:FIX as one): choose "
                "another decimation"
            )
            raise SettingRefusedError(message)
        self.expect(samples, phase)
        channels = [(j, played[j]) for j in range(self.sections)]
        if self._reference is not None:
            channels.append((self.spare, self._reference))
        self.off()
        try:
            for j, wave in channels:
                self._load_output(j, np.roll(wave, -phase), frequency)
            self._on = True
        except InstrumentError:
            self.off()
            raise
        return played

    def _check_values(self, played: Array, phase: int) -> None:
        """Refuse a period past the limits, or with a step past ``max_step_v`` (the burst
        leaves 0 V at sample ``phase`` and comes back to it after the sample before)."""
        low, high = self.limits_v
        if played.min() < low or played.max() > high:
            message = (
                f"a period reaches [{played.min():.4g}, {played.max():.4g}] V once it starts "
                f"at 0 V, past the outputs' limits [{low:g}, {high:g}] V (a board would clip "
                "it silently); nothing was sent"
            )
            raise SettingRefusedError(message)
        if self.max_step_v is None:
            return
        steps = np.abs(np.diff(played, axis=1, append=played[:, :1]))
        largest = max(float(steps.max()), float(np.abs(played[:, phase - 1]).max()))
        if largest > self.max_step_v:
            message = (
                f"a period steps {largest:.4g} V from one sample to the next, past the slew "
                f"limit of {self.max_step_v:g} V per sample; nothing was sent"
            )
            raise SettingRefusedError(message)

    def expect(self, period_samples: int, phase: int = 0) -> None:
        """Capture frames of periods of ``period_samples`` that the boards start at sample
        ``phase`` (set by :meth:`load`; an object that owns the inputs only is told by its
        caller, from :func:`frame_phase` of what the outputs play)."""
        if period_samples < 2 or FRAME % period_samples:
            message = f"a period of {period_samples} samples does not divide a {FRAME} frame"
            raise SettingRefusedError(message)
        if not 0 <= phase < period_samples:
            message = f"phase {phase} must be in [0, {period_samples})"
            raise SettingRefusedError(message)
        self._period_samples = int(period_samples)
        self._phase = int(phase)
        reference = reference_period(period_samples) if self.spare >= 0 else None
        if reference is not None:
            reference = dac_grid(reference - reference[phase])
        self._reference = reference
        self._captures = 0
        self._last_trigger = math.nan

    @property
    def frame_start(self) -> int:
        """ADC samples from a trigger to the first sample of its frame: the settling periods
        and the rest of the period the burst starts in (the frame starts at sample 0)."""
        n = self._period_samples
        return self.settle_periods * n + (n - self._phase) % n

    @property
    def burst_periods(self) -> int:
        """Whole periods a burst plays: to the end of the frame and one more."""
        n = self._period_samples
        return math.ceil((self.frame_start + FRAME) / n) + 1

    def _load_output(self, output: int, wave: Array, frequency: float) -> None:
        board, channel = divmod(output, 2)
        channel += 1
        stretched = np.repeat(wave, FRAME // wave.size)  # one buffer value per ADC sample
        data = ",".join(repr(float(v)) for v in stretched)
        source = "INT" if board == 0 else "EXT_PE"
        commands = [
            f"SOUR{channel}:FUNC ARBITRARY",
            f"SOUR{channel}:TRAC:DATA:DATA {data}",
            f"SOUR{channel}:FREQ:FIX {frequency!r}",
            f"SOUR{channel}:VOLT 1",
            f"SOUR{channel}:BURS:STAT BURST",
            f"SOUR{channel}:BURS:NCYC {self.burst_periods}",
            f"SOUR{channel}:BURS:NOR 1",
            f"SOUR{channel}:INITValue 0",
            f"SOUR{channel}:BURS:LASTValue 0",
            f"SOUR{channel}:TRig:SOUR {source}",
            f"OUTPUT{channel}:STATE ON",
        ]
        for command in commands:
            self._write(board, command)
        self._check(board, f"the waveform of output {channel} ({FRAME} values at {frequency} Hz)")

    def off(self) -> bool:
        """Every output off (0 V) on every board, confirmed by a query on each (writes are
        not acknowledged); whether every board confirmed. Never raises: it is the way out.
        Nothing for an object that owns the inputs only."""
        if not self.owns_outputs:
            return True
        confirmed = True
        for board in range(len(self._boards)):
            try:
                for command in ("OUTPUT1:STATE OFF", "OUTPUT2:STATE OFF", "GEN:RST"):
                    self._boards[board].write(command)
                confirmed &= str(self._boards[board].query("*OPC?")).strip() == "1"
            except Exception:  # a board that went away: nothing more reaches it
                confirmed = False
        self._on = False
        return confirmed

    # capture -------------------------------------------------------------------------------
    def capture(self) -> Frame:
        """One frame of the loaded periods (see the module documentation).

        :raises TriggerTimeoutError: the trigger never fired or the buffer never filled
            (the outputs are switched off).
        :raises SynchronisationError: the reference shows the last board off board 0's
            clock or trigger.
        """
        if not self.owns_inputs:
            message = "this rack object owns the outputs only: frames are captured elsewhere"
            raise SettingRefusedError(message)
        if not self._period_samples or (self.owns_outputs and not self._on):
            message = "load the periods (or say which to expect) before capturing"
            raise SettingRefusedError(message)
        delay = FRAME // 2 + self.frame_start
        try:
            for command in (f"ACQ:TRig:DLY {delay}", "ACQ:START", "ACQ:TRig AWG_PE"):
                self._write(0, command)
            for board in range(len(self._boards)):  # the barrier: all parsed before the trigger
                self._check(board, "arming the capture")  # (outputs elsewhere: checked there)
            self._write(0, "SOUR:TRig:INT")
            triggered = time.monotonic()
            self._wait_full(triggered)
            sensor = self._data(1)
            loopback = self._data(2)
        except InstrumentError:
            self.off()
            raise
        skew = self._skew(loopback)
        gap = triggered - self._last_trigger
        self._last_trigger = triggered
        frame = Frame(
            index=self._captures,
            first_period=self.settle_periods,
            trigger_to_frame=self.frame_start,
            sensor_v=sensor,
            loopback_v=loopback if self._reference is not None else np.zeros(FRAME),
            triggered_s=triggered,
            gap_s=gap,
            skew_samples=skew,
        )
        self._captures += 1
        return frame

    def _wait_full(self, triggered: float) -> None:
        state = fill = ""
        while time.monotonic() - triggered < self.timeout_s:
            state = self._query(0, "ACQ:TRig:STAT?")
            if state == "TD":
                fill = self._query(0, "ACQ:TRig:FILL?")
                if fill == "1":
                    return
            time.sleep(0.005)
        message = (
            f"{self._name(0)}: the capture's trigger "
            + ("fired but the buffer did not fill" if state == "TD" else "never fired")
            + f" within {self.timeout_s:g} s; the outputs are off"
        )
        raise TriggerTimeoutError(message)

    def _data(self, channel: int) -> Array:
        import pyvisa

        command = f"ACQ:SOUR{channel}:DATA?"
        try:
            values = self._boards[0].query_binary_values(
                command, datatype="f", is_big_endian=True, container=np.array
            )
        except pyvisa.errors.VisaIOError as exc:
            raise self._lost(0, exc, f"reading {command}") from None
        except Exception as exc:
            raise self._lost(0, exc, f"reading {command}") from None
        data = np.asarray(values, dtype=float)
        if data.shape != (FRAME,):
            message = f"{self._name(0)} sent {data.size} samples for {command}, not {FRAME}"
            raise InstrumentError(message)
        return data

    def loopback(self, loopback: Array) -> tuple[float, float, float]:
        """What input 2 shows of the reference: (gain, delay in samples, the phase's rms
        residual about that delay in rad); NaNs without a reference."""
        if self._reference is None:
            return math.nan, math.nan, math.nan
        n = self._period_samples
        expected = np.fft.rfft(self._reference)
        periods = loopback.reshape(FRAME // n, n)
        got = np.fft.rfft(periods, axis=1).mean(axis=0)
        bins = reference_bins(n)
        ratio = got[bins] / expected[bins]
        gain = float(np.median(np.abs(ratio)))
        weights = np.abs(expected[bins]) ** 2
        phase = np.angle(ratio)
        omega = 2 * math.pi * bins / n
        delay = float(-(weights * omega * phase).sum() / (weights * omega**2).sum())
        residual = float(np.sqrt(np.average((phase + omega * delay) ** 2, weights=weights)))
        return gain, delay, residual

    def _skew(self, loopback: Array) -> float:
        """The last board's delay against board 0 in samples, from the reference it plays
        into input 2, less the loopback's own (:attr:`loopback_delay_samples`); NaN without
        a reference; refused past :attr:`max_skew_samples`."""
        if self._reference is None:
            return math.nan
        gain, delay, residual = self.loopback(loopback)
        skew = delay - self.loopback_delay_samples
        board = self.spare // 2
        if not 0.5 < gain < 2.0:
            message = (
                f"{self._name(board)} did not play its reference (loopback gain {gain:.3f}): "
                "the trigger or the clock of the daisy chain does not reach it; frame refused"
            )
            self.off()
            raise SynchronisationError(message)
        if abs(skew) > self.max_skew_samples or residual > 0.05:
            message = (
                f"{self._name(board)} is {skew:+.3f} samples off board 0 (phase residual "
                f"{residual:.3f} rad; at most {self.max_skew_samples:g} allowed): its clock "
                "is not board 0's (DAISY:SYNC:CLK); frame refused"
            )
            self.off()
            raise SynchronisationError(message)
        return skew

    def close(self) -> None:
        """Outputs off and every connection closed (safe to repeat)."""
        self.off()
        for resource in self._boards:
            try:
                resource.close()
            except Exception:
                pass
        self._boards = []
        if self._visa is not None:
            try:
                self._visa.close()
            except Exception:
                pass
            self._visa = None
        self._period_samples = 0

    def __enter__(self) -> RedPitayaRack:
        self.open()
        return self

    def __exit__(self, *_: object) -> None:
        self.close()
