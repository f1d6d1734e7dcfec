"""Services over real Cyclone DDS: reply matching, concurrency, timeouts, bad callbacks."""

from __future__ import annotations

import threading

import pytest

from tube_modal_ros.errors import ServiceTimeoutError
from tube_modal_ros.runtime import api
from tube_modal_ros.runtime.interfaces import srv
from tube_modal_ros.runtime.testing import TestGraph


def _echo(request, response):
    response.success = True
    response.message = request.source
    response.gains = [2.0 * g for g in request.gains]
    return response


def test_two_clients_fifty_concurrent_calls_each_get_their_own_replies(graph_mt) -> None:
    server = graph_mt.node("server", "tube")
    server.create_service(
        srv.SetGains, "set_gains", _echo, callback_group=api.ReentrantCallbackGroup()
    )
    clients = [
        graph_mt.node(f"client_{i}", "tube").create_client(srv.SetGains, "set_gains")
        for i in range(2)
    ]
    # A third client in another participant (its own context) also receives every reply.
    other = TestGraph(domain_id=graph_mt.domain_id)
    stop = threading.Event()
    spinner = threading.Thread(target=other.spin_until, args=(stop.is_set, 30.0), daemon=True)
    try:
        clients.append(other.node("client_2", "tube").create_client(srv.SetGains, "set_gains"))
        spinner.start()
        for client in clients:
            assert client.wait_for_service(10.0)
        futures = {}
        for k in range(50):
            for i, client in enumerate(clients):
                request = srv.SetGains.Request(gains=[float(i), float(k)], source=f"{i}:{k}")
                futures[(i, k)] = client.call_async(request)
        assert graph_mt.spin_until(lambda: all(f.done() for f in futures.values()), 30)
        for (i, k), future in futures.items():
            assert future.result().message == f"{i}:{k}"
            assert list(future.result().gains) == [2.0 * i, 2.0 * k]
    finally:
        stop.set()
        spinner.join()
        other.close()


def test_call_to_absent_service_times_out_with_a_clear_error(graph) -> None:
    client = graph.node("lonely").create_client(srv.SetGains, "nobody_home")
    assert client.wait_for_service(0.2) is False
    with pytest.raises(
        ServiceTimeoutError,
        match=r"/nobody_home did not reply within 0.3 s"
        r" \(no server is matched\)",
    ):
        client.call(srv.SetGains.Request(gains=[1.0]), timeout_sec=0.3)


def test_blocking_call_while_another_thread_spins(graph) -> None:
    server = graph.node("server")
    server.create_service(srv.SetGains, "set_gains", _echo)
    client = graph.node("caller").create_client(srv.SetGains, "set_gains")
    done = threading.Event()
    spinner = threading.Thread(target=graph.spin_until, args=(done.is_set, 20.0))
    spinner.start()
    try:
        assert client.wait_for_service(10.0)
        reply = client.call(srv.SetGains.Request(gains=[1.5], source="x"), timeout_sec=10.0)
    finally:
        done.set()
        spinner.join()
    assert list(reply.gains) == [3.0]


def test_service_callback_that_raises_does_not_kill_the_server(graph, caplog) -> None:
    server = graph.node("server")

    def fragile(request, response):
        if request.source == "boom":
            raise RuntimeError("cannot do that")
        return _echo(request, response)

    server.create_service(srv.SetGains, "fragile", fragile)
    client = graph.node("caller").create_client(srv.SetGains, "fragile")
    assert client.wait_for_service(10.0)
    failed = client.call_async(srv.SetGains.Request(source="boom"))
    good = client.call_async(srv.SetGains.Request(gains=[1.0], source="fine"))
    graph.spin_until_future_complete(good, 10.0)
    assert list(good.result().gains) == [2.0]
    assert not failed.done()
    assert any("cannot do that" in r.getMessage() for r in caplog.records)


def test_long_service_does_not_block_other_callbacks(graph_mt) -> None:
    server = graph_mt.node("slow_server")
    release = threading.Event()

    def slow(request, response):
        release.wait(10.0)
        return _echo(request, response)

    group = api.ReentrantCallbackGroup()
    server.create_service(srv.SetGains, "slow", slow, callback_group=group)
    server.create_service(srv.SetGains, "fast", _echo, callback_group=group)
    caller = graph_mt.node("caller")
    slow_client = caller.create_client(srv.SetGains, "slow")
    fast_client = caller.create_client(srv.SetGains, "fast")
    assert slow_client.wait_for_service(10.0) and fast_client.wait_for_service(10.0)
    pending = slow_client.call_async(srv.SetGains.Request(gains=[1.0]))
    quick = fast_client.call_async(srv.SetGains.Request(gains=[4.0]))
    graph_mt.spin_until_future_complete(quick, 10.0)
    assert list(quick.result().gains) == [8.0] and not pending.done()
    release.set()
    graph_mt.spin_until_future_complete(pending, 10.0)
    assert list(pending.result().gains) == [2.0]


def test_sixteen_clients_all_get_replies(graph_mt) -> None:
    """Instance handles are random 64-bit values; about half have the top bit set, and a
    reply must reach those clients too (2^-16 chance that this test cannot tell)."""
    server = graph_mt.node("server", "tube")
    server.create_service(srv.SetGains, "set_gains", _echo)
    clients = [
        graph_mt.node(f"client_{i}", "tube").create_client(srv.SetGains, "set_gains")
        for i in range(16)
    ]
    for client in clients:
        assert client.wait_for_service(10.0)
    futures = [
        c.call_async(srv.SetGains.Request(gains=[float(i)], source=str(i)))
        for i, c in enumerate(clients)
    ]
    assert graph_mt.spin_until(lambda: all(f.done() for f in futures), 20)
    assert [f.result().message for f in futures] == [str(i) for i in range(16)]
