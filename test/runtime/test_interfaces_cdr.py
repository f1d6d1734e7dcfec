"""The bytes the DDS runtime writes equal rosbags' CDR of the same content, for every interface.

Service requests and replies are compared after the 16-byte request header that
rmw_cyclonedds puts ahead of the body.
"""

from __future__ import annotations

import dataclasses
import random
import struct
from typing import Any

import numpy as np
import pytest
from rosbags.typesys.store import Nodetype

from tube_modal_ros.errors import InterfaceError
from tube_modal_ros.runtime.dds import type_support as dds_types
from tube_modal_ros.runtime.dds.type_support import SendBuffer
from tube_modal_ros.runtime.interfaces import dds_interfaces, definitions, msg, srv

RANGES = {
    "int8": (-(2**7), 2**7 - 1),
    "uint8": (0, 2**8 - 1),
    "byte": (0, 255),
    "char": (0, 255),
    "int16": (-(2**15), 2**15 - 1),
    "uint16": (0, 2**16 - 1),
    "int32": (-(2**31), 2**31 - 1),
    "uint32": (0, 2**32 - 1),
    "int64": (-(2**63), 2**63 - 1),
    "uint64": (0, 2**64 - 1),
}
WORDS = ["", "section_1", "m/V", "µm", "tube/plant_sim", "x" * 37]


def _value(node: tuple[Any, Any], rng: random.Random) -> Any:
    kind, detail = node
    if kind == Nodetype.BASE:
        name, _ = detail
        if name == "bool":
            return rng.random() < 0.5
        if name == "float32":
            return struct.unpack("f", struct.pack("f", rng.uniform(-1e6, 1e6)))[0]
        if name == "float64":
            return rng.choice([0.0, -1.5e-300, 1e300, rng.gauss(0.0, 1e3)])
        if name == "string":
            return rng.choice(WORDS)
        low, high = RANGES[name]
        return rng.randint(low, high)
    if kind == Nodetype.NAME:
        return _message(detail, rng)
    sub, length = detail
    count = length if kind == Nodetype.ARRAY else rng.randint(0, 7)
    return [_value(sub, rng) for _ in range(count)]


def _message(typename: str, rng: random.Random) -> Any:
    cls = dds_interfaces.message(typename)
    return cls(**{name: _value(node, rng) for name, node in definitions.fields(typename)})


def _rosbags_bytes(value: Any, typename: str) -> bytes:
    converted = dds_interfaces.to_rosbags(value, typename)
    return bytes(definitions.typestore.serialize_cdr(converted, typename))


@pytest.mark.parametrize("typename", definitions.messages)
@pytest.mark.parametrize("seed", range(5))
def test_message_bytes_equal_rosbags_cdr(typename: str, seed: int) -> None:
    sample = _message(typename, random.Random(seed))
    ours = bytes(sample.serialize(use_version_2=False))
    assert ours == _rosbags_bytes(sample, typename)
    back = type(sample).deserialize(ours)
    assert bytes(back.serialize(use_version_2=False)) == ours


@pytest.mark.parametrize("service", sorted(definitions.services))
@pytest.mark.parametrize("seed", range(5))
def test_service_bodies_equal_rosbags_cdr(service: str, seed: int) -> None:
    rng = random.Random(seed)
    kind = dds_interfaces.service(service)
    for body_name, wire in zip(
        definitions.services[service], (kind.request_wire, kind.response_wire), strict=True
    ):
        body = _message(body_name, rng)
        guid, seq = rng.randint(0, 2**64 - 1), rng.randint(0, 2**63 - 1)
        ours = bytes(wire(guid=guid, seq=seq, body=body).serialize(use_version_2=False))
        reference = _rosbags_bytes(body, body_name)
        assert ours[:4] == reference[:4] == b"\x00\x01\x00\x00"
        assert struct.unpack("<Qq", ours[4:20]) == (guid, seq)
        assert ours[20:] == reference[4:]


@pytest.mark.parametrize("typename", definitions.messages)
def test_every_field_has_a_default(typename: str) -> None:
    cls = dds_interfaces.message(typename)
    empty = cls()
    reference = definitions.typestore.deserialize_cdr(
        bytes(empty.serialize(use_version_2=False)), typename
    )
    fields = [name for name, _ in definitions.fields(typename)]
    skip = {"__msgtype__", *(name for name, _, _ in definitions.constants(typename))}
    assert fields == [f.name for f in dataclasses.fields(reference) if f.name not in skip]
    assert all(getattr(empty, name) is not None for name in fields)


def test_keyword_construction_and_constants() -> None:
    block = msg.SignalBlock(channels=2, sample_rate=1e6, data=[1.0, 2.0, 3.0, 4.0])
    assert block.first_sample == 0 and block.unit == "" and block.header.frame_id == ""
    assert msg.SweepStatus.RUNNING == 1 and msg.SweepStatus.ABORTED == 4
    assert srv.OptimizeGains.Request.SOURCE_MODEL == 1
    assert srv.SetGains.Request(gains=[1.0]).source == ""
    assert msg.SignalBlock().data is not msg.SignalBlock().data


def test_wire_type_names_follow_rmw_cyclonedds() -> None:
    assert msg.SignalBlock.__idl_typename__ == "tube_modal_ros.msg.dds_.SignalBlock_"
    wire = srv.SetGains.request_wire.__idl_typename__
    assert wire == "tube_modal_ros.srv.dds_.SetGains_Request_"


def test_unknown_service_names_the_known_ones() -> None:
    with pytest.raises(InterfaceError, match="SetGains"):
        dds_interfaces.service("tube_modal_ros/srv/Nope")


def test_kept_send_buffer_writes_rosbags_cdr_after_longer_messages() -> None:
    """A publisher's buffer is reused without zeroing: what a longer message left there must
    not show through the padding of a shorter one."""
    buffer = SendBuffer()
    rng = random.Random(7)
    for typename in [*definitions.messages, *definitions.messages[::-1]]:
        for _ in range(3):
            sample = _message(typename, rng)
            expected = _rosbags_bytes(sample, typename)
            sent = bytes(buffer.message(sample, False))
            assert sent == expected.ljust(-(-len(expected) // 4) * 4, b"\0")
    long_block = msg.SignalBlock(channels=5, data=np.full(5 * 2000, np.nan), unit="x" * 33)
    buffer.message(long_block, False)
    short = msg.SignalBlock(channels=1, data=np.arange(3.0), unit="V")
    expected = _rosbags_bytes(short, "tube_modal_ros/msg/SignalBlock")
    assert bytes(buffer.message(short, False)) == expected.ljust(-(-len(expected) // 4) * 4, b"\0")


def test_a_kept_send_buffer_lets_an_outsized_block_go() -> None:
    buffer = SendBuffer()
    big = msg.SignalBlock(channels=5, data=np.zeros(5 * 400_000))  # 16 MB
    buffer.message(big, False).release()
    assert len(buffer._bytes) > 16_000_000
    small = msg.SignalBlock(channels=5, data=np.arange(5 * 20_000, dtype=float))
    expected = _rosbags_bytes(small, "tube_modal_ros/msg/SignalBlock")
    assert bytes(buffer.message(small, False)) == expected  # the large buffer still serves
    assert bytes(buffer.message(small, False)) == expected  # now a fitting one
    assert len(buffer._bytes) < 4 * len(expected)


def test_received_float64_arrays_are_read_in_place() -> None:
    block = msg.SignalBlock(channels=2, data=np.arange(6.0))
    raw = bytes(block.serialize(use_version_2=False))
    back = msg.SignalBlock.deserialize(raw)
    assert np.array_equal(back.data, np.arange(6.0))
    assert back.data.base is not None and not back.data.flags.writeable  # a view of raw
    with pytest.raises(ValueError, match="read-only"):
        back.data[0] = 1.0
    from_bytearray = msg.SignalBlock.deserialize(bytearray(raw))
    assert np.array_equal(from_bytearray.data, np.arange(6.0))


def _random_block(rng: random.Random) -> Any:
    letters = "abcxyz_/0123456789µüß€"
    word = lambda: "".join(rng.choice(letters) for _ in range(rng.randint(0, 9)))  # noqa: E731
    channels = rng.randint(1, 6)
    return msg.SignalBlock(
        header=dds_interfaces.message("std_msgs/msg/Header")(
            stamp=dds_interfaces.message("builtin_interfaces/msg/Time")(
                sec=rng.randint(-(2**31), 2**31 - 1), nanosec=rng.randint(0, 2**32 - 1)
            ),
            frame_id=word(),
        ),
        sweep_id=rng.randint(0, 2**32 - 1),
        first_sample=rng.randint(0, 2**64 - 1),
        sample_rate=rng.uniform(1e3, 1e8),
        channels=channels,
        channel_names=[word() for _ in range(rng.choice([0, channels]))],
        unit=word(),
        data=np.array([rng.gauss(0.0, 1.0) for _ in range(channels * rng.randint(0, 4))]),
    )


def test_signal_blocks_are_written_and_read_whole_as_rosbags_cdr() -> None:
    """SignalBlock has its own codec (struct over the whole message): every string length,
    so every alignment, and empty sequences give rosbags' bytes, and read back the fields."""
    assert msg.SignalBlock in dds_types._CODECS  # the codec is the path under test
    buffer = SendBuffer()
    rng = random.Random(11)
    for _ in range(400):
        block = _random_block(rng)
        expected = _rosbags_bytes(block, "tube_modal_ros/msg/SignalBlock")
        sent = bytes(buffer.message(block, False))
        assert sent == expected.ljust(-(-len(expected) // 4) * 4, b"\0")
        back = msg.SignalBlock.deserialize(expected)
        assert np.array_equal(back.data, block.data)
        assert not (back.data.size and back.data.flags.writeable)  # views of the received bytes
        assert dataclasses.replace(back, data=[]) == dataclasses.replace(block, data=[])


def test_a_truncated_signal_block_is_refused() -> None:
    block = msg.SignalBlock(channels=2, channel_names=["a", "b"], unit="V", data=np.ones(4))
    raw = bytes(block.serialize(use_version_2=False))
    for cut in (len(raw) - 8, 40, 21):
        with pytest.raises((InterfaceError, struct.error, ValueError)):
            msg.SignalBlock.deserialize(raw[:cut])
