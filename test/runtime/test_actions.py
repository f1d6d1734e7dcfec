"""The DDS runtime's action server under a flood of goals: ended goals are forgotten on time
whether or not anyone asks for their result, at most MAX_ENDED_GOALS are kept, the status
topic carries the live goals and the last few ended ones, and no thread is kept per goal.

Goals are sent with the action's own ``send_goal`` service over real DDS (what rcl_action's
clients call); the latency of goal 3000 against goal 1 is in ``bench/bench_actions.py``.
"""

from __future__ import annotations

import uuid

import pytest

from tube_modal_ros.runtime import api
from tube_modal_ros.runtime.interfaces import action, dds_interfaces
from tube_modal_ros.runtime.testing import TestGraph

pytestmark = pytest.mark.skipif(api.RUNTIME != "dds", reason="the DDS runtime's action server")


def _server(node, name: str, result_timeout: float):
    from tube_modal_ros.runtime.dds.action import ActionServer

    def done(handle):
        handle.succeed()
        return action.Scan.Result(success=True, message="done")

    return ActionServer(node, action.Scan, name, done, result_timeout=result_timeout)


def _goal() -> object:
    request = action.Scan.SendGoal.Request(goal=action.Scan.Goal(pixels=32, lines=4))
    request.goal_id.uuid = list(uuid.uuid4().bytes)
    return request


def _status_sizes(graph, client, name: str) -> list[int]:
    from tube_modal_ros.runtime.dds.action import STATUS_QOS

    sizes: list[int] = []
    kind = dds_interfaces.message("action_msgs/msg/GoalStatusArray")
    client.create_subscription(
        kind, f"{name}/_action/status", lambda m: sizes.append(len(m.status_list)), STATUS_QOS
    )
    return sizes


@pytest.mark.slow
def test_thousands_of_ended_goals_keep_memory_and_status_flat() -> None:
    from tube_modal_ros.runtime.dds.action import MAX_ENDED_GOALS, STATUS_ENDED_GOALS

    with TestGraph(threads=4) as graph:
        server = _server(graph.node("server", "acts"), "flood", result_timeout=900.0)
        client = graph.node("client", "acts")
        sizes = _status_sizes(graph, client, "flood")
        send = client.create_client(action.Scan.SendGoal, "flood/_action/send_goal")
        assert graph.spin_until(send.service_is_ready, 10.0)
        first = None
        for k in range(3000):
            request = _goal()
            first = first or request
            reply = graph.spin_until_future_complete(send.call_async(request), 10.0)
            assert reply is not None and reply.accepted, k
        assert graph.spin_until(lambda: all(h.ended_at for h in server._goals.values()), 10.0)
        assert len(server._goals) == MAX_ENDED_GOALS
        assert len(server._threads) <= 8  # threads of ended goals are not kept
        assert sizes and max(sizes) <= STATUS_ENDED_GOALS + 4
        # the first goals' results were forgotten first; the last ones are there
        get = client.create_client(action.Scan.GetResult, "flood/_action/get_result")
        assert graph.spin_until(get.service_is_ready, 10.0)
        old = graph.spin_until_future_complete(
            get.call_async(action.Scan.GetResult.Request(goal_id=first.goal_id)), 10.0
        )
        assert old is not None and old.status == 0  # STATUS_UNKNOWN
        new = graph.spin_until_future_complete(
            get.call_async(action.Scan.GetResult.Request(goal_id=request.goal_id)), 10.0
        )
        assert new is not None and new.status == 4 and new.result.message == "done"


def test_ended_goals_expire_whether_or_not_anyone_asks() -> None:
    with TestGraph(threads=4) as graph:
        server = _server(graph.node("server", "acts"), "short", result_timeout=0.5)
        client = graph.node("client", "acts")
        sizes = _status_sizes(graph, client, "short")
        send = client.create_client(action.Scan.SendGoal, "short/_action/send_goal")
        assert graph.spin_until(send.service_is_ready, 10.0)
        for _ in range(20):
            reply = graph.spin_until_future_complete(send.call_async(_goal()), 10.0)
            assert reply is not None and reply.accepted
        assert graph.spin_until(lambda: not server._goals, 5.0), len(server._goals)
        assert graph.spin_until(lambda: bool(sizes) and sizes[-1] == 0, 5.0), sizes[-3:]
