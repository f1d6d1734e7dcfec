"""Publish/subscribe over real Cyclone DDS on loopback: in one process and across two."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import textwrap
from pathlib import Path

import pytest

from tube_modal_ros.errors import InterfaceError
from tube_modal_ros.runtime import api
from tube_modal_ros.runtime.interfaces import msg

ROOT = Path(__file__).resolve().parents[2]


def _block(k: int) -> object:
    return msg.SignalBlock(
        sweep_id=1,
        first_sample=k * 4,
        sample_rate=1e6,
        channels=2,
        channel_names=["a", "b"],
        unit="V",
        data=[float(k), 1.0, 2.0, 3.0] * 2,
    )


def test_publish_subscribe_in_one_process(graph) -> None:
    talker, listener = graph.node("talker", "tube"), graph.node("listener", "tube")
    received: list[object] = []
    pub = talker.create_publisher(msg.SignalBlock, "blocks", api.SIGNAL)
    sub = listener.create_subscription(msg.SignalBlock, "blocks", received.append, api.SIGNAL)
    assert pub.topic_name == sub.topic_name == "/tube/blocks"
    assert graph.spin_until(lambda: pub.get_subscription_count() == 1, 10)
    for k in range(20):
        pub.publish(_block(k))
    assert graph.spin_until(lambda: len(received) == 20, 10)
    assert [b.first_sample for b in received] == [4 * k for k in range(20)]
    assert bytes(received[3].serialize()) == bytes(_block(3).serialize())


def test_latched_topic_reaches_a_late_subscriber(graph) -> None:
    source = graph.node("source")
    pub = source.create_publisher(msg.SectionGains, "section_gains", api.LATCHED)
    pub.publish(msg.SectionGains(gains=[0.5, 1.0], source="old"))
    pub.publish(msg.SectionGains(gains=[1.0, 1.0], source="default"))
    late = graph.node("late")
    got: list[object] = []
    late.create_subscription(msg.SectionGains, "section_gains", got.append, api.LATCHED)
    assert graph.spin_until(lambda: len(got) >= 1, 10)
    assert [g.source for g in got] == ["default"]


def test_volatile_subscriber_does_not_get_old_samples(graph) -> None:
    source = graph.node("source")
    pub = source.create_publisher(msg.SectionGains, "gains_volatile", 10)
    pub.publish(msg.SectionGains(source="before"))
    late = graph.node("late")
    got: list[object] = []
    late.create_subscription(msg.SectionGains, "gains_volatile", got.append, 10)
    assert graph.spin_until(lambda: pub.get_subscription_count() == 1, 10)
    pub.publish(msg.SectionGains(source="after"))
    assert graph.spin_until(lambda: len(got) == 1, 10)
    assert got[0].source == "after"


def test_raising_callback_is_logged_and_spin_goes_on(graph, caplog) -> None:
    node = graph.node("fragile")
    calls: list[int] = []

    def callback(block: object) -> None:
        calls.append(block.first_sample)
        if block.first_sample == 4:
            raise ValueError("bad block 4")

    pub = node.create_publisher(msg.SignalBlock, "fragile", api.SIGNAL)
    node.create_subscription(msg.SignalBlock, "fragile", callback, api.SIGNAL)
    assert graph.spin_until(lambda: pub.get_subscription_count() == 1, 10)
    with caplog.at_level(logging.ERROR):
        for k in range(5):
            pub.publish(_block(k))
        assert graph.spin_until(lambda: len(calls) == 5, 10)
    assert calls == [0, 4, 8, 12, 16]
    assert any("bad block 4" in r.getMessage() for r in caplog.records)


def test_wrong_message_type_is_refused(graph) -> None:
    pub = graph.node("typed").create_publisher(msg.SignalBlock, "typed", 10)
    with pytest.raises(InterfaceError, match="takes SignalBlock, got SectionGains"):
        pub.publish(msg.SectionGains())


def test_one_topic_name_with_two_types_is_refused(graph) -> None:
    node = graph.node("clash")
    node.create_publisher(msg.SignalBlock, "clash", 10)
    with pytest.raises(InterfaceError, match="already has type"):
        node.create_publisher(msg.SectionGains, "clash", 10)


def test_timer_fires_repeatedly(graph) -> None:
    node = graph.node("ticker")
    ticks: list[int] = []
    timer = node.create_timer(0.01, lambda: ticks.append(1))
    assert graph.spin_until(lambda: len(ticks) >= 5, 10)
    timer.cancel()


CHILD = textwrap.dedent(
    """
    import sys
    from tube_modal_ros.runtime import api
    from tube_modal_ros.runtime.interfaces import msg
    context = api.Context()
    context.init([], domain_id=int(sys.argv[1]))
    node = api.Node("remote_talker", namespace="tube", context=context)
    pub = node.create_publisher(msg.SignalBlock, "remote", api.SIGNAL)
    executor = api.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    if not executor.spin_until(lambda: pub.get_subscription_count() > 0, 20.0):
        sys.exit(3)
    for k in range(50):
        pub.publish(msg.SignalBlock(first_sample=k, channels=1, data=[float(k)] * 100))
    pub.wait_for_acknowledgments(10.0)
    context.shutdown()
    """
)


def test_publish_subscribe_across_two_processes(graph, python, caplog) -> None:
    listener = graph.node("remote_listener", "tube")
    got: list[object] = []
    listener.create_subscription(msg.SignalBlock, "remote", got.append, api.SIGNAL)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen(
        [python, "-c", CHILD, str(graph.domain_id)], env=env, stderr=subprocess.PIPE, text=True
    )
    try:
        assert graph.spin_until(lambda: len(got) == 50, 30), json.dumps(len(got))
    finally:
        _, err = child.communicate(timeout=30)
    assert child.returncode == 0, err
    # The writer leaving is an instance-state change, not a message for the callback.
    graph.spin_until(lambda: False, 0.3)
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert [b.first_sample for b in got] == list(range(50))
    assert list(got[7].data) == [7.0] * 100
