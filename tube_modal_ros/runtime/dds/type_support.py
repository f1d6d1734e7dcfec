"""Cyclone DDS classes for ROS 2 interfaces, built at import from their definitions.

Each ROS type ``pkg/msg/Name`` becomes a :class:`cyclonedds.idl.IdlStruct` dataclass whose
DDS type name is ``pkg::msg::dds_::Name_``, as rmw_cyclonedds_cpp names it. Structs are
``final`` and written as XCDR1 little endian, so the payload is the ROS 2 CDR that rosbags'
``serialize_cdr`` produces. Every field has a default (zero, empty string, empty sequence,
default nested message), so classes construct from keywords like rosidl classes do.

Received ``float64[]`` fields are read-only numpy arrays over the received bytes (sent ones
may be lists or arrays); the bytes are those of the plain CDR either way. A message is read in
place, without cyclonedds' copy of the whole message into a ``bytearray`` first, and a
publisher serialises into a buffer it keeps and hands that to the writer as it is
(:class:`SendBuffer`), so a block costs one copy on the Python side of each end. At import a
check writes a few values with both the numpy machine and cyclonedds' own; if they differ (a
cyclonedds release changed its internals), the stock machine is kept and a ``RuntimeWarning``
says so. ``SignalBlock``, the message of every stream, is written and read as a whole with
:mod:`struct` (XCDR1 little endian) instead of member by member; its codec too is checked
against cyclonedds' machines when the class is built, and left out with a warning if they
differ.

A service ``pkg/srv/Name`` has user classes ``Request`` and ``Response`` and two wire types,
``pkg::srv::dds_::Name_Request_`` and ``..._Response_``, that prefix the body with the 16-byte
request header of rmw_cyclonedds (``uint64 guid``, ``int64 seq``).
"""

from __future__ import annotations

import dataclasses
import struct
import sys
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from cyclonedds.idl import IdlStruct, make_idl_struct
from cyclonedds.idl import types as _idl_types
from cyclonedds.idl._machinery import PlainCdrV2SequenceOfPrimitiveMachine, StructMachine
from cyclonedds.idl._support import Buffer, Endianness
from rosbags.typesys.store import Nodetype

from ...errors import InterfaceError
from ..definitions import InterfaceDefinitions

__all__ = ["FAST_PATH", "DdsInterfaces", "SendBuffer", "ServiceType", "dds_typename"]

idl: Any = _idl_types

_BASE: dict[str, Any] = {
    "bool": bool,
    "byte": idl.byte,
    "char": idl.uint8,
    "int8": idl.int8,
    "uint8": idl.uint8,
    "int16": idl.int16,
    "uint16": idl.uint16,
    "int32": idl.int32,
    "uint32": idl.uint32,
    "int64": idl.int64,
    "uint64": idl.uint64,
    "float32": idl.float32,
    "float64": idl.float64,
}

_NUMPY: dict[str, Any] = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}


def _write_float64(buffer: Buffer, offset: int, values: Any, endian: str = "<") -> None:
    """Copy ``values`` into the buffer's memory at ``offset`` (room already ensured): numpy
    writes there directly, where a bytearray slice assignment would copy the values into a
    temporary bytearray first."""
    target = np.frombuffer(buffer._bytes, dtype=endian + "f8", count=values.size, offset=offset)
    target[...] = values
    del target  # the buffer may be replaced (grown) only without live views


def _pad(out: bytearray, alignment: int) -> None:
    """Zero bytes up to ``alignment``, counted from the payload after the encapsulation."""
    out += bytes(-(len(out) - 4) % alignment)


def _aligned(at: int, alignment: int) -> int:
    """Offset ``at`` moved up to ``alignment``, counted from the payload."""
    return at + (-(at - 4) % alignment)


class _Float64Sequence(PlainCdrV2SequenceOfPrimitiveMachine):
    """``float64[]`` written from and read into numpy arrays in one copy (same CDR bytes).

    Cyclone's own machine packs and unpacks the values one by one into Python floats; for
    blocks of thousands of samples that dominates the cost of a message.
    """

    def serialize(self, buffer: Any, value: Any, *args: Any, **kwargs: Any) -> None:
        array = np.asarray(value, dtype=float).reshape(-1)
        buffer.align(4)
        buffer.write("I", 4, array.size)
        if array.size:
            buffer.align(8)
            size = 8 * array.size
            buffer.ensure_size(size)  # grow once, then copy the values straight in
            _write_float64(buffer, buffer._pos, array, buffer._endian)
            buffer._pos += size

    def deserialize(self, buffer: Any, *args: Any, **kwargs: Any) -> Any:
        buffer.align(4)
        count = buffer.read("I", 4)
        if not count:
            return np.zeros(0)
        buffer.align(8)
        array = np.frombuffer(
            buffer._bytes, dtype=buffer._endian + "f8", count=count, offset=buffer._pos
        )
        buffer._pos += 8 * count
        if not array.dtype.isnative:
            return array.astype(float)
        return array  # a view of the message's bytes


class _OneCopyBuffer(Buffer):
    """Cyclone's serialisation buffer, handing its bytes out in one copy rather than two."""

    def asbytes(self) -> bytes:
        return bytes(memoryview(self._bytes)[: self._pos])


class SendBuffer(Buffer):
    """A serialisation buffer that a publisher keeps: grown once, never zeroed as a whole.

    cyclonedds allocates and zeroes a fresh buffer for every message; this one keeps its
    memory and zeroes only the alignment padding it skips, so the bytes are those of a fresh
    buffer. :meth:`message` serialises a sample and returns a view of its bytes, padded to a
    multiple of 4 as DDS writes them, valid until the next call. A buffer grown past
    :attr:`KEEP_BYTES` by one large message is let go once a message needs less than a quarter
    of it, so that one outsized block does not hold its memory for good.
    """

    KEEP_BYTES = 8 * 1024 * 1024
    _last = 0

    def zero_out(self) -> None:
        pass  # every byte up to _pos is written, padding included

    def align(self, alignment: int) -> Buffer:
        start = self._pos
        super().align(alignment)
        if self._pos > start:
            end, self._pos = self._pos, start
            self.ensure_size(end - start)
            self._bytes[start:end] = bytes(end - start)
            self._pos = end
        return self

    def message(self, sample: Any, use_version_2: bool | None) -> memoryview:
        if self._size > self.KEEP_BYTES and 4 * self._last < self._size:
            self._bytes = bytearray(512)
            self._size = 512
        codec = _CODECS.get(type(sample)) if not use_version_2 else None
        if codec is not None:
            codec.encode(sample, self)
        else:
            sample.__idl__.serialize(sample, buffer=self, use_version_2=use_version_2)
        padding = -self._pos % 4
        if padding:
            self.ensure_size(padding)
            self._bytes[self._pos : self._pos + padding] = bytes(padding)
            self._pos += padding
        self._last = self._pos
        return memoryview(self._bytes)[: self._pos]

    def asbytes(self) -> bytes:
        return b""  # the bytes are read through message()


class _ViewBuffer(Buffer):
    """A received message read where it lies (cyclonedds' Buffer copies it first)."""

    def __init__(self, data: bytes, align_offset: int = 0) -> None:
        self._bytes = data  # type: ignore[assignment]
        self._pos = 0
        self._size = len(data)
        self._align_offset = align_offset
        self._align_max = 8
        self.set_endianness(Endianness.native())


def _in_place_deserialize(
    cls: Any, data: Any, has_header: bool = True, use_version_2: bool | None = None
) -> Any:
    """``deserialize`` of the message classes, reading ``data`` without copying it."""
    if not isinstance(data, Buffer):
        if not isinstance(data, bytes):
            data = bytes(data)  # received arrays are views: of bytes that cannot change
        codec = _CODECS.get(cls)
        if codec is not None and has_header and data[:4] == _XCDR1_LE:
            return codec.decode(data)
        data = _ViewBuffer(data, align_offset=4 if has_header else 0)
    return cls.__idl__.deserialize(data, has_header=has_header, use_version_2=use_version_2)


_XCDR1_LE = b"\x00\x01\x00\x00"  # encapsulation of a final struct, XCDR1 little endian
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iII")  # builtin_interfaces/Time, then the length of frame_id
_BLOCK = struct.Struct("<QdII")  # first_sample, sample_rate, channels, len(channel_names)


class _SignalBlockCodec:
    """``SignalBlock`` in XCDR1 little endian, written and read with :mod:`struct` as a
    whole rather than member by member (the same bytes as cyclonedds' machines: checked
    when the codec is made, and by the tests against rosbags' CDR).

    Offsets are aligned relative to the payload, which follows the 4-byte encapsulation.
    """

    def __init__(self, cls: Any) -> None:
        self.cls = cls
        template = cls()
        self.header_cls = type(template.header)
        self.time_cls = type(template.header.stamp)

    def encode(self, sample: Any, buffer: SendBuffer) -> None:
        """Serialise ``sample`` into ``buffer`` from its start (as ``IDL.serialize`` does)."""
        header = sample.header
        frame = header.frame_id.encode()
        out = bytearray(_XCDR1_LE)
        out += _STAMP.pack(header.stamp.sec, header.stamp.nanosec, len(frame) + 1)
        out += frame
        out += b"\0"
        _pad(out, 4)
        out += _U32.pack(sample.sweep_id)
        _pad(out, 8)
        names = sample.channel_names
        out += _BLOCK.pack(sample.first_sample, sample.sample_rate, sample.channels, len(names))
        for text in (*names, sample.unit):
            encoded = text.encode()
            _pad(out, 4)
            out += _U32.pack(len(encoded) + 1)
            out += encoded
            out += b"\0"
        _pad(out, 4)
        values = np.asarray(sample.data, dtype=float).reshape(-1)
        out += _U32.pack(values.size)
        if values.size:
            _pad(out, 8)
        start = len(out)
        end = start + 8 * values.size
        buffer.seek(0)
        buffer.ensure_size(end)
        buffer._bytes[:start] = out
        if values.size:
            _write_float64(buffer, start, values)
        buffer.seek(end)

    @staticmethod
    def _string(data: bytes, at: int) -> tuple[str, int]:
        """The string whose length field is at ``at`` (4-aligned), and the offset past it."""
        (length,) = _U32.unpack_from(data, at)
        end = at + 4 + length
        if length < 1 or end > len(data):
            message = f"string of {length} bytes at offset {at} runs past the message"
            raise InterfaceError(message)
        return data[at + 4 : end - 1].decode(), end

    def decode(self, data: bytes) -> Any:
        """The message of an XCDR1 little-endian payload (``data`` with its encapsulation)."""
        sec, nanosec = struct.unpack_from("<iI", data, 4)
        frame, at = self._string(data, 12)
        at = _aligned(at, 4)
        (sweep_id,) = _U32.unpack_from(data, at)
        at = _aligned(at + 4, 8)
        first_sample, sample_rate, channels, count = _BLOCK.unpack_from(data, at)
        at += _BLOCK.size
        texts = []
        for _ in range(count + 1):  # the channel names, then the unit
            text, at = self._string(data, _aligned(at, 4))
            texts.append(text)
        at = _aligned(at, 4)
        (size,) = _U32.unpack_from(data, at)
        at += 4
        if size:
            at = _aligned(at, 8)
            values = np.frombuffer(data, dtype="<f8", count=size, offset=at)
        else:
            values = np.zeros(0)
        return self.cls(
            header=self.header_cls(stamp=self.time_cls(sec=sec, nanosec=nanosec), frame_id=frame),
            sweep_id=sweep_id,
            first_sample=first_sample,
            sample_rate=sample_rate,
            channels=channels,
            channel_names=texts[:-1],
            unit=texts[-1],
            data=values,
        )


_CODECS: dict[type, _SignalBlockCodec] = {}
_CODEC_TYPES = ("tube_modal_ros/msg/SignalBlock",)


def _codec_problem(cls: Any, codec: _SignalBlockCodec) -> str | None:
    """Why ``codec`` does not write and read the bytes of cyclonedds' machines, or None."""
    try:
        full = cls(
            header=codec.header_cls(stamp=codec.time_cls(sec=-3, nanosec=999), frame_id="amp"),
            sweep_id=2**32 - 1,
            first_sample=2**40 + 3,
            sample_rate=1e6,
            channels=3,
            channel_names=["", "section_2", "\u00fc\u00df"],
            unit="m",
            data=np.array([0.5, -1e300, 2.0**-1074, 3.0, 4.0, 5.0]),
        )
        for sample in (full, cls()):
            expected = bytes(sample.__idl__.serialize(sample, use_version_2=False))
            send = SendBuffer()
            send.message(full, False)  # stale bytes left behind by a longer message
            codec.encode(sample, send)
            if bytes(memoryview(send._bytes)[: send._pos]) != expected:
                return "bytes differ"
            back = codec.decode(expected)
            stock = sample.__idl__.deserialize(expected)
            if list(back.data) != list(stock.data) or dataclasses.replace(
                back, data=[]
            ) != dataclasses.replace(stock, data=[]):
                return "read back differs"
    except Exception as exc:  # any change of cyclonedds' internals
        return f"{type(exc).__name__}: {exc}"
    return None


def _register_codec(typename: str, cls: Any) -> None:
    """Give ``cls`` its whole-message codec if it has one that matches cyclonedds."""
    if typename not in _CODEC_TYPES or not FAST_PATH or sys.byteorder != "little":
        return
    codec = _SignalBlockCodec(cls)
    problem = _codec_problem(cls, codec)
    if problem is not None:
        warnings.warn(
            f"tube_modal_ros: the {typename} codec does not match this cyclonedds ({problem}); "
            "using cyclonedds' machines (slower, same bytes)",
            RuntimeWarning,
            stacklevel=2,
        )
        return
    _CODECS[cls] = codec


def _one_copy_serialize(
    self: Any, buffer: Any = None, endianness: Any = None, use_version_2: Any = None
) -> bytes:
    """``serialize`` of the message classes, into a :class:`_OneCopyBuffer` (DataWriter.write
    asks ``sample.serialize`` without a buffer)."""
    return self.__idl__.serialize(  # type: ignore[no-any-return]
        self,
        buffer=buffer if buffer is not None else _OneCopyBuffer(),
        endianness=endianness,
        use_version_2=use_version_2,
    )


def _replace_sequences(cls: type[IdlStruct]) -> None:
    idl_info = cls.__idl__  # type: ignore[attr-defined]
    idl_info.populate()
    for machine in (idl_info.v1_machine, idl_info.v2_machine):
        if not isinstance(machine, StructMachine):
            continue
        for name, member in list(machine.members_machines.items()):
            if isinstance(member, PlainCdrV2SequenceOfPrimitiveMachine) and member.code == "d":
                replacement = _Float64Sequence.__new__(_Float64Sequence)
                replacement.__dict__.update(member.__dict__)
                machine.members_machines[name] = replacement


def _fast_path_check() -> str | None:
    """Why the numpy ``float64[]`` machine cannot be used with this cyclonedds, or None.

    It must write exactly the bytes of cyclonedds' own machine, also through a
    :class:`SendBuffer` that held a longer message before (padding zeroed, padded to 4 as
    the writer pads), and read them back in place.
    """
    try:
        fields = {"n": idl.uint32, "data": idl.sequence[idl.float64], "tail": idl.uint8}
        stock: Any = make_idl_struct("FastPathStock", "tube_modal_ros.check.Stock", fields)
        fast: Any = make_idl_struct("FastPathNumpy", "tube_modal_ros.check.Numpy", fields)
        _replace_sequences(fast)
        values = [0.0, -1.5, 1e300, 2.0**-1074, 3.141592653589793]
        send = SendBuffer()
        send.message(fast(n=9, data=np.full(300, np.nan), tail=255), None)  # stale bytes
        for use_version_2 in (False, True):
            expected = stock(n=3, data=values, tail=7).serialize(use_version_2=use_version_2)
            got = fast(n=3, data=np.array(values), tail=7).serialize(use_version_2=use_version_2)
            if bytes(got) != bytes(expected):
                return f"bytes differ (XCDR{2 if use_version_2 else 1})"
            sent = send.message(fast(n=3, data=np.array(values), tail=7), use_version_2)
            if bytes(sent) != expected.ljust(-(-len(expected) // 4) * 4, b"\0"):
                return f"bytes differ through the send buffer (XCDR{2 if use_version_2 else 1})"
            back = _in_place_deserialize(fast, expected)
            if list(np.asarray(back.data)) != values or back.tail != 7:
                return "round trip differs"
    except Exception as exc:  # any change of cyclonedds' internals
        return f"{type(exc).__name__}: {exc}"
    return None


_FAST_PATH_PROBLEM = _fast_path_check()
if _FAST_PATH_PROBLEM is not None:
    warnings.warn(
        "tube_modal_ros: the numpy float64[] serializer does not match this cyclonedds "
        f"({_FAST_PATH_PROBLEM}); using cyclonedds' own serializer (slower, same bytes)",
        RuntimeWarning,
        stacklevel=1,
    )


FAST_PATH = _FAST_PATH_PROBLEM is None
"""Whether messages are written from and read into numpy arrays and kept buffers."""


def _numpy_sequences(cls: type[IdlStruct]) -> None:
    """Give every ``float64[]`` member of ``cls`` the numpy machine (XCDR1 and XCDR2), if the
    import-time check found it to write cyclonedds' own bytes."""
    if _FAST_PATH_PROBLEM is None:
        _replace_sequences(cls)


def dds_typename(ros_typename: str, suffix: str = "_") -> str:
    """DDS type name of a ROS type: ``pkg/msg/Name`` -> ``pkg::msg::dds_::Name_``."""
    package, kind, name = ros_typename.split("/")
    return f"{package}::{kind}::dds_::{name}{suffix}"


@dataclass(frozen=True)
class ServiceType:
    """A ROS 2 service type for the DDS runtime.

    Attributes
    ----------
    name
        ROS name, ``pkg/srv/Name``.
    Request, Response
        Body classes that user code constructs and receives.
    request_wire, response_wire
        Wire classes with fields ``guid``, ``seq`` and ``body``.
    """

    name: str
    Request: type[Any]
    Response: type[Any]
    request_wire: type[Any]
    response_wire: type[Any]


@dataclass(frozen=True)
class ActionType:
    """A ROS 2 action type for the DDS runtime: ``Goal``, ``Result`` and ``Feedback`` as
    rclpy's action classes have them, and the services and feedback message that carry
    them (rcl_action's protocol)."""

    name: str
    Goal: type[Any]
    Result: type[Any]
    Feedback: type[Any]
    FeedbackMessage: type[Any]
    SendGoal: ServiceType
    GetResult: ServiceType


class DdsInterfaces:
    """IdlStruct classes for every type the package's interfaces use.

    Parameters
    ----------
    definitions
        Parsed interfaces with a type store that also knows the standard packages.
    """

    def __init__(self, definitions: InterfaceDefinitions) -> None:
        self.definitions = definitions
        self._classes: dict[str, type[IdlStruct]] = {}
        self._header: type[IdlStruct] | None = None
        self.messages = {name: self.message(name) for name in definitions.messages}
        self.services = {name: self._service(name) for name in definitions.services}
        self.actions = {name: self._action(name) for name in definitions.actions}

    def message(self, typename: str) -> type[IdlStruct]:
        """Class of the ROS type ``typename`` (built on first use, then reused)."""
        if typename not in self._classes:
            self._classes[typename] = self._build(typename, dds_typename(typename))
        return self._classes[typename]

    def service(self, name: str) -> ServiceType:
        """Service type ``pkg/srv/Name`` (the package's or a standard one)."""
        if name in self.services:
            return self.services[name]
        if name in self.definitions.standard_services:
            self.services[name] = self._service(name)
            return self.services[name]
        known = ", ".join(sorted({*self.services, *self.definitions.standard_services}))
        message = f"unknown service type {name!r}; known: {known}"
        raise InterfaceError(message)

    def _action(self, name: str) -> ActionType:
        parts = self.definitions.actions[name]
        return ActionType(
            name=name,
            Goal=self.message(parts.goal),
            Result=self.message(parts.result),
            Feedback=self.message(parts.feedback),
            FeedbackMessage=self.message(parts.feedback_message),
            SendGoal=self._service(parts.send_goal),
            GetResult=self._service(parts.get_result),
        )

    def _service(self, name: str) -> ServiceType:
        table = {
            **self.definitions.services,
            **self.definitions.standard_services,
            **self.definitions.action_services,
        }
        request_name, response_name = table[name]
        request = self._build(request_name, request_name.replace("/", "::"))
        response = self._build(response_name, response_name.replace("/", "::"))
        self._classes[request_name] = request
        self._classes[response_name] = response
        return ServiceType(
            name=name,
            Request=request,
            Response=response,
            request_wire=self._wire(request_name, request),
            response_wire=self._wire(response_name, response),
        )

    def _wire(self, typename: str, body: type[IdlStruct]) -> type[IdlStruct]:
        cls = make_idl_struct(
            typename.rsplit("/", 1)[1] + "_",
            dds_typename(typename).replace("::", "."),
            {"guid": idl.uint64, "seq": idl.int64, "body": body},
            dataclassify=False,
        )
        cls.guid = 0  # type: ignore[attr-defined]
        cls.seq = 0  # type: ignore[attr-defined]
        cls.body = dataclasses.field(default_factory=body)  # type: ignore[attr-defined]
        return dataclasses.dataclass(cls)

    def _field_type(self, node: tuple[Any, Any]) -> tuple[Any, Any]:
        """Return the IDL annotation of a field and a zero-argument default factory."""
        kind, detail = node
        if kind == Nodetype.BASE:
            name, bound = detail
            if name == "string":
                return (idl.bounded_str[bound] if bound else str), str
            if name not in _BASE:
                message = f"unsupported base type {name!r}"
                raise InterfaceError(message)
            zero = False if name == "bool" else (0.0 if name.startswith("float") else 0)
            return _BASE[name], (lambda zero=zero: zero)
        if kind == Nodetype.NAME:
            cls = self.message(detail)
            return cls, cls
        if kind == Nodetype.ARRAY:
            sub, length = detail
            sub_type, sub_default = self._field_type(sub)
            return idl.array[sub_type, length], (
                lambda f=sub_default, n=length: [f() for _ in range(n)]
            )
        if kind == Nodetype.SEQUENCE:
            sub, bound = detail
            sub_type, _ = self._field_type(sub)
            annotation = idl.sequence[sub_type, bound] if bound else idl.sequence[sub_type]
            return annotation, list
        message = f"unsupported field kind {kind!r}"
        raise InterfaceError(message)

    def _build(self, typename: str, wire_name: str) -> type[IdlStruct]:
        fields = self.definitions.fields(typename)
        annotations: dict[str, Any] = {}
        defaults: dict[str, Any] = {}
        for field_name, node in fields:
            annotations[field_name], defaults[field_name] = self._field_type(node)
        if not fields:
            # ROS gives an empty message one uint8 member of this name.
            annotations["structure_needs_at_least_one_member"] = idl.uint8
            defaults["structure_needs_at_least_one_member"] = int
        cls = make_idl_struct(
            typename.rsplit("/", 1)[1],
            wire_name.replace("::", "."),
            annotations,
            dataclassify=False,
        )
        for field_name, factory in defaults.items():
            setattr(cls, field_name, dataclasses.field(default_factory=factory))
        cls = dataclasses.dataclass(cls)
        cls.serialize = _one_copy_serialize  # type: ignore[method-assign]
        if FAST_PATH:
            cls.deserialize = classmethod(_in_place_deserialize)  # type: ignore[assignment]
        for const_name, _, value in self.definitions.constants(typename):
            setattr(cls, const_name, value)
        cls.__ros_typename__ = typename  # type: ignore[attr-defined]
        _numpy_sequences(cls)
        _register_codec(typename, cls)
        return cls

    def to_rosbags(self, value: Any, typename: str) -> Any:
        """Convert an instance of one of these classes to rosbags' message object."""
        store = self.definitions.typestore
        target = store.types[typename]
        kwargs = {}
        for field_name, node in self.definitions.fields(typename):
            kwargs[field_name] = self._convert(getattr(value, field_name), node)
        return target(**kwargs)

    def _convert(self, item: Any, node: tuple[Any, Any]) -> Any:
        kind, detail = node
        if kind == Nodetype.BASE:
            return item
        if kind == Nodetype.NAME:
            return self.to_rosbags(item, detail)
        sub, _ = detail
        if sub[0] == Nodetype.BASE and sub[1][0] in _NUMPY:
            return np.asarray(item, dtype=_NUMPY[sub[1][0]])
        return [self._convert(element, sub) for element in item]
