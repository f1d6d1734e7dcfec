"""NI's gRPC Device Server protocol over :class:`.virtual_nidaqmx.VirtualDaq`: the RPCs of
``nidaqmx_grpc.NiDAQmx`` it answers, with NI's own stubs (``nidaqmx._stubs``; every other RPC
is UNIMPLEMENTED, as from an older NI server), and :func:`serve`."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import grpc
import numpy as np
from nidaqmx._stubs import nidaqmx_pb2 as pb
from nidaqmx._stubs import nidaqmx_pb2_grpc as pb_grpc
from session_pb2 import Session

from .virtual_nidaqmx import DRIVER_VERSION, NOT_MODELLED, DaqmxError, VirtualDaq

__all__ = ["serve"]

_GROUP_BY_CHANNEL = pb.GROUP_BY_GROUP_BY_CHANNEL
_CONTINUOUS = pb.ACQUISITION_TYPE_CONT_SAMPS
_REGEN_OFF = 10158  # DAQmx_Val_DoNotAllowRegen (value_raw: NI sends enum values raw)
_VERSION = {
    pb.SYSTEM_ATTRIBUTE_NIDAQ_MAJOR_VERSION: DRIVER_VERSION[0],
    pb.SYSTEM_ATTRIBUTE_NIDAQ_MINOR_VERSION: DRIVER_VERSION[1],
    pb.SYSTEM_ATTRIBUTE_NIDAQ_UPDATE_VERSION: DRIVER_VERSION[2],
}


_COUNTERS = {  # UInt64 attribute -> VirtualDaq.counter's name
    pb.WRITE_ATTRIBUTE_CURR_WRITE_POS: "written",
    pb.WRITE_ATTRIBUTE_TOTAL_SAMP_PER_CHAN_GENERATED: "done",
    pb.READ_ATTRIBUTE_CURR_READ_POS: "done",  # AI is made as it is read: read = acquired
    pb.READ_ATTRIBUTE_TOTAL_SAMP_PER_CHAN_ACQUIRED: "done",
}


def _attribute(request: Any) -> int:
    return int(request.attribute_raw or request.attribute)


def _rpc(method: Callable[..., Any]) -> Callable[..., Any]:
    """Log the call; a :class:`DaqmxError` goes back as NI's server sends an error."""

    @functools.wraps(method)
    def handle(self: Any, request: Any, context: Any) -> Any:
        self.calls.append(method.__name__)
        try:
            return method(self, request, context)
        except DaqmxError as fault:
            metadata = [("ni-error", str(fault.code))]
            metadata += [(k.replace("_", "-"), str(v)) for k, v in fault.metadata.items()]
            context.set_trailing_metadata(
                tuple(
                    (f"ni-{key[3:]}" if key.startswith("ni-") else key, value)
                    for key, value in metadata
                )
            )
            context.abort(grpc.StatusCode.UNKNOWN, str(fault))

    return handle


class _Service(pb_grpc.NiDAQmxServicer):  # type: ignore[misc]
    def __init__(self, daq: VirtualDaq, calls: list[str]) -> None:
        self.daq = daq
        self.calls = calls

    @_rpc
    def GetSystemInfoAttributeUInt32(self, request: Any, context: Any) -> Any:
        value = _VERSION.get(_attribute(request))
        if value is None:
            raise DaqmxError(NOT_MODELLED, f"system attribute {_attribute(request):#x}")
        return pb.GetSystemInfoAttributeUInt32Response(status=0, value=value)

    @_rpc
    def CreateTask(self, request: Any, context: Any) -> Any:
        name = request.session_name
        new = name not in self.daq.tasks
        self.daq.create(name)
        return pb.CreateTaskResponse(
            status=0, task=Session(name=name), new_session_initialized=new
        )

    @_rpc
    def GetTaskAttributeString(self, request: Any, context: Any) -> Any:
        task = self.daq.task(request.task.name)
        if _attribute(request) == pb.TASK_ATTRIBUTE_CHANNELS:
            return pb.GetTaskAttributeStringResponse(status=0, value=", ".join(task.channels))
        if _attribute(request) == pb.TASK_ATTRIBUTE_NAME:
            return pb.GetTaskAttributeStringResponse(status=0, value=task.name)
        raise DaqmxError(NOT_MODELLED, f"task attribute {_attribute(request):#x}")

    @_rpc
    def CreateAOVoltageChan(self, request: Any, context: Any) -> Any:
        self.daq.add_channels(
            request.task.name, request.physical_channel, request.min_val, request.max_val
        )
        return pb.CreateAOVoltageChanResponse(status=0)

    @_rpc
    def CreateAIVoltageChan(self, request: Any, context: Any) -> Any:
        self.daq.add_channels(
            request.task.name, request.physical_channel, request.min_val, request.max_val
        )
        return pb.CreateAIVoltageChanResponse(status=0)

    @_rpc
    def CfgSampClkTiming(self, request: Any, context: Any) -> Any:
        mode = int(request.sample_mode_raw or request.sample_mode)
        self.daq.timing(
            request.task.name,
            request.source,
            request.rate,
            mode == _CONTINUOUS,
            int(request.samps_per_chan),
        )
        return pb.CfgSampClkTimingResponse(status=0)

    @_rpc
    def GetTimingAttributeDouble(self, request: Any, context: Any) -> Any:
        if _attribute(request) != pb.TIMING_ATTRIBUTE_SAMP_CLK_RATE:
            raise DaqmxError(NOT_MODELLED, f"timing attribute {_attribute(request):#x}")
        rate = self.daq.task(request.task.name).rate_hz
        return pb.GetTimingAttributeDoubleResponse(status=0, value=rate)

    @_rpc
    def CfgDigEdgeStartTrig(self, request: Any, context: Any) -> Any:
        source = request.trigger_source
        if source not in ("/Dev1/ai/StartTrigger", "/Dev1/ao/StartTrigger"):
            raise DaqmxError(-200265, f"trigger source {source!r} is not a terminal of Dev1")
        self.daq.task(request.task.name).trigger = source
        return pb.CfgDigEdgeStartTrigResponse(status=0)

    @_rpc
    def SetWriteAttributeInt32(self, request: Any, context: Any) -> Any:
        if _attribute(request) != pb.WRITE_ATTRIBUTE_REGEN_MODE:
            raise DaqmxError(NOT_MODELLED, f"write attribute {_attribute(request):#x}")
        value = int(request.value_raw or request.value)
        self.daq.task(request.task.name).regenerate = value != _REGEN_OFF
        return pb.SetWriteAttributeInt32Response(status=0)

    @_rpc
    def GetWriteAttributeUInt32(self, request: Any, context: Any) -> Any:
        task = self.daq.task(request.task.name)
        if _attribute(request) == pb.WRITE_ATTRIBUTE_NUM_CHANS:
            return pb.GetWriteAttributeUInt32Response(status=0, value=len(task.channels))
        raise DaqmxError(NOT_MODELLED, f"write attribute {_attribute(request):#x}")

    @_rpc
    def GetReadAttributeUInt32(self, request: Any, context: Any) -> Any:
        task = self.daq.task(request.task.name)
        if _attribute(request) == pb.READ_ATTRIBUTE_NUM_CHANS:
            return pb.GetReadAttributeUInt32Response(status=0, value=len(task.channels))
        raise DaqmxError(NOT_MODELLED, f"read attribute {_attribute(request):#x}")

    def _counter(self, request: Any, what: str) -> int:
        """A sample counter of the task (the UInt64 read and write attributes)."""
        which = _COUNTERS.get(_attribute(request))
        if which is None:
            raise DaqmxError(NOT_MODELLED, f"{what} attribute {_attribute(request):#x}")
        return self.daq.counter(request.task.name, which)

    @_rpc
    def GetWriteAttributeUInt64(self, request: Any, context: Any) -> Any:
        value = self._counter(request, "write")
        return pb.GetWriteAttributeUInt64Response(status=0, value=value)

    @_rpc
    def GetReadAttributeUInt64(self, request: Any, context: Any) -> Any:
        value = self._counter(request, "read")
        return pb.GetReadAttributeUInt64Response(status=0, value=value)

    @_rpc
    def WriteAnalogF64(self, request: Any, context: Any) -> Any:
        task = self.daq.task(request.task.name)
        n = int(request.num_samps_per_chan)
        values = np.asarray(request.write_array, dtype=float)
        channels = max(len(task.channels), 1)
        if values.size != n * channels:
            message = f"{values.size} values for {n} samples of {channels} channels"
            raise DaqmxError(-200524, message, samps_per_chan_written=0)
        layout = int(request.data_layout_raw or request.data_layout)
        data = (
            values.reshape(channels, n).T
            if layout == _GROUP_BY_CHANNEL
            else values.reshape(n, channels)
        )
        written = self.daq.write(request.task.name, data)
        if request.auto_start and task.state == "created":
            self.daq.start(request.task.name)
        return pb.WriteAnalogF64Response(status=0, samps_per_chan_written=written)

    @_rpc
    def ReadAnalogF64(self, request: Any, context: Any) -> Any:
        n = int(request.num_samps_per_chan)
        timeout = float(request.timeout) if request.timeout >= 0 else 3600.0
        data = self.daq.read(request.task.name, n, timeout)
        return pb.ReadAnalogF64Response(
            status=0, read_array=data.T.reshape(-1).tolist(), samps_per_chan_read=n
        )

    @_rpc
    def StartTask(self, request: Any, context: Any) -> Any:
        self.daq.start(request.task.name)
        return pb.StartTaskResponse(status=0)

    @_rpc
    def StopTask(self, request: Any, context: Any) -> Any:
        self.daq.stop(request.task.name)
        return pb.StopTaskResponse(status=0)

    @_rpc
    def ClearTask(self, request: Any, context: Any) -> Any:
        self.daq.clear(request.task.name)
        return pb.ClearTaskResponse(status=0)

    @_rpc
    def CreateWatchdogTimerTaskEx(self, request: Any, context: Any) -> Any:
        name = request.session_name
        new = name not in self.daq.tasks
        self.daq.create_watchdog(name, request.device_name, float(request.timeout))
        return pb.CreateWatchdogTimerTaskExResponse(
            status=0, task=Session(name=name), new_session_initialized=new
        )

    @_rpc
    def CfgWatchdogAOExpirStates(self, request: Any, context: Any) -> Any:
        self.daq.watchdog_states(
            request.task.name, request.channel_names, np.asarray(request.expir_state_array)
        )
        return pb.CfgWatchdogAOExpirStatesResponse(status=0)

    @_rpc
    def ControlWatchdogTask(self, request: Any, context: Any) -> Any:
        action = int(request.action_raw or request.action)
        if action != pb.WATCHDOG_CONTROL_ACTION_RESET_TIMER:
            raise DaqmxError(NOT_MODELLED, f"watchdog action {action}")
        self.daq.feed_watchdog(request.task.name)
        return pb.ControlWatchdogTaskResponse(status=0)

    @_rpc
    def IsTaskDone(self, request: Any, context: Any) -> Any:
        done = self.daq.is_done(request.task.name)
        return pb.IsTaskDoneResponse(status=0, is_task_done=done)


def serve(daq: VirtualDaq, address: str = "127.0.0.1:0") -> tuple[Any, int, list[str]]:
    """Serve ``daq`` over gRPC at ``address`` (loopback unless told otherwise): the server,
    the port it bound, and the list the name of every RPC it answers is appended to."""
    import concurrent.futures

    calls: list[str] = []
    server = grpc.server(concurrent.futures.ThreadPoolExecutor(max_workers=4))
    pb_grpc.add_NiDAQmxServicer_to_server(_Service(daq, calls), server)
    port = server.add_insecure_port(address)
    if not port:
        message = f"cannot bind the virtual NI device to {address!r}"
        raise OSError(message)
    server.start()
    return server, port, calls
