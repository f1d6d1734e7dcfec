"""What a stranger on the domain tried against the amplifier's gains, and what holds it off.

Each test reproduces an attack over real DDS against the real node (in one process) and
shows that it is refused with a reason naming the value, that nothing changed, and that the
node goes on.
"""

from __future__ import annotations

import functools
import warnings

import numpy as np
import pytest
from suite_nodes import call_service

from tube_modal_ros.nodes.amplifier import MAX_TRIAL_S, MIN_COMMAND_RANGE_V, AmplifierNode
from tube_modal_ros.physics.scanner import ThinShellWarning
from tube_modal_ros.runtime import api
from tube_modal_ros.runtime.interfaces import msg, srv
from tube_modal_ros.runtime.testing import TestGraph

warnings.simplefilter("ignore", ThinShellWarning)
NS = "tube"
_call = functools.partial(call_service, timeout=60.0)


@pytest.fixture
def amplifier():
    with TestGraph(threads=4) as graph:
        node = graph.add(AmplifierNode(context=graph.context, namespace=NS))
        client = graph.node("stranger", NS)
        owner = graph.node("owner", NS)
        yield graph, node, client, owner


def _set(graph, client, **fields):
    return _call(graph, client, srv.SetGains, "set_gains", srv.SetGains.Request(**fields))


def test_the_limit_check_cannot_be_switched_off_with_command_range_v(amplifier) -> None:
    graph, node, client, _ = amplifier
    before = node.device.gains.copy()
    for low in (0.0, 0.5):
        result = node.set_parameters([api.Parameter("command_range_v", value=low)])[0]
        assert not result.successful, low
    assert node.command_range_v >= MIN_COMMAND_RANGE_V
    for huge in ([1e6] * 5, [1e300] * 5, [-1e6] * 5):
        reply = _set(graph, client, gains=huge)
        assert not reply.success and "past the hard limits [-30.0, 130.0] V" in reply.message
    # the parameter is the same path as the service
    result = node.set_parameters([api.Parameter("gains", value=[1e6] * 5)])[0]
    assert not result.successful and "past the hard limits" in result.reason
    assert np.array_equal(node.device.gains, before)
    # a range the gains in force would break is refused too (10 x 13 V reaches 130 V)
    result = node.set_parameters([api.Parameter("command_range_v", value=200.0)])[0]
    assert not result.successful and "past the hard limits" in result.reason


def test_hard_limits_past_the_rails_do_not_start() -> None:
    for name, value in (("limit_high_v", 1e6), ("limit_low_v", -1e6)):
        args = ["--ros-args", "-p", f"{name}:={value}"]
        with TestGraph(args=args) as graph, pytest.raises(Exception, match=name):
            AmplifierNode(context=graph.context, namespace=NS)


def test_a_trial_has_one_owner_and_a_bounded_length(amplifier) -> None:
    graph, node, stranger, owner = amplifier
    confirmed = node.device.gains.copy()
    reply = _set(graph, stranger, gains=[0.5] * 5, trial_s=3600.0)
    assert not reply.success and f"trial_s must be within [0, {MAX_TRIAL_S:g}] s" in reply.message
    trial = _set(graph, owner, gains=[0.5] * 5, source="retune", trial_s=30.0)
    assert trial.success and trial.trial_token, trial
    # the stranger can neither renew, change nor confirm it, nor go round it by the parameter
    for fields in (
        {"gains": [0.5] * 5, "trial_s": 30.0},
        {"gains": [0.7] * 5, "trial_s": 30.0},
        {"gains": [0.5] * 5},
        {"gains": [0.5] * 5, "trial_token": "0" * 32},
    ):
        reply = _set(graph, stranger, **fields)
        assert not reply.success, fields
        assert "only the caller that started the trial" in reply.message
        assert list(reply.gains) == [0.5] * 5
    result = node.set_parameters([api.Parameter("gains", value=[0.9] * 5)])[0]
    assert not result.successful and "on trial" in result.reason
    assert node.trial_ends is not None and np.array_equal(node.confirmed[0], confirmed)
    # the owner confirms it; then anyone may set gains again
    reply = _set(graph, owner, gains=[0.5] * 5, source="retune", trial_token=trial.trial_token)
    assert reply.success and not reply.trial_token and node.trial_ends is None
    result = node.set_parameters([api.Parameter("gains", value=[0.9] * 5)])[0]
    assert result.successful and np.array_equal(node.confirmed[0], [0.9] * 5)
    assert node.confirmed[1] == "parameter"


def test_an_expired_trial_returns_to_the_confirmed_gains_not_to_a_parameter(amplifier) -> None:
    graph, node, _, owner = amplifier
    result = node.set_parameters([api.Parameter("gains", value=[0.8] * 5)])[0]
    assert result.successful
    trial = _set(graph, owner, gains=[0.5] * 5, trial_s=0.3)
    assert trial.success
    assert graph.spin_until(lambda: node.trial_ends is None, 10.0)
    assert np.array_equal(node.device.gains, [0.8] * 5)
    assert list(node.get_parameter("gains").value) == [0.8] * 5


def _voltages(graph, client, blocks: list) -> np.ndarray:
    """Publish ``blocks`` on ``command``; the section voltages the amplifier wrote."""
    from tube_modal_ros.messages.convert import block_samples

    got: list = []
    client.create_subscription(msg.SignalBlock, "section_voltages", got.append, api.SIGNAL)
    pub = client.create_publisher(msg.SignalBlock, "command", api.SIGNAL)
    assert graph.spin_until(lambda: pub.get_subscription_count() > 0, 10)
    for block in blocks:
        pub.publish(block)
    rate = blocks[0].sample_rate
    total = sum(len(b.data) for b in blocks)
    assert graph.spin_until(lambda: sum(len(g.data) for g in got) >= 5 * total, 30)
    return np.vstack([block_samples(g, 5, rate) for g in got])


def test_the_limits_and_the_slew_hold_for_the_extremes_of_every_request(amplifier) -> None:
    """The largest gains any call may set, under commands of +-1e300 V that flip every
    sample: every volt written stays in [-30, 130] V and no step exceeds the slew limit;
    then a set_gains that the command in force would drive past a limit is refused naming
    it, and nothing changed."""
    from tube_modal_ros.messages.convert import signal_block

    graph, node, client, _ = amplifier
    cfg = node.device.config
    edge = cfg.limit_low_v / -node.command_range_v  # 3.0: -10 V x 3 = -30 V
    reply = _set(graph, client, gains=[edge, -edge, edge, 0.0, -edge])
    assert reply.success, reply.message
    n = 4000
    flip = np.where(np.arange(n) % 2 == 0, 1e300, -1e300)[:, None]
    blocks = [signal_block(0, flip, cfg.sample_rate_hz)]
    blocks.append(signal_block(n, np.full((n, 1), -1e300), cfg.sample_rate_hz))
    blocks.append(signal_block(2 * n, np.full((n, 1), 12.0), cfg.sample_rate_hz))  # held
    volts = _voltages(graph, client, blocks)
    assert volts.min() >= cfg.limit_low_v and volts.max() <= cfg.limit_high_v
    steps = np.abs(np.diff(np.vstack([np.zeros((1, 5)), volts]), axis=0))
    assert steps.max() <= cfg.max_step_v * (1 + 1e-12), steps.max()
    assert node.device.clipped_samples.sum() > 0 and node.device.slew_limited_samples.sum() > 0
    # in force now: a command of 12 V, past command_range_v; 12 V x -3 = -36 V < -30 V
    before = node.device.gains.copy()
    reply = _set(graph, client, gains=[1.0, -edge, 1.0, 1.0, 1.0])
    assert not reply.success
    assert "at the command in force, 12 V, past the hard limits [-30.0, 130.0] V" in reply.message
    assert np.array_equal(node.device.gains, before)
    result = node.set_parameters([api.Parameter("gains", value=[1.0, -edge, 1.0, 1.0, 1.0])])[0]
    assert not result.successful and "command in force" in result.reason
    assert _set(graph, client, gains=[1.0] * 5).success  # 12 V x 1 is inside
