"""Launch-free test graph: nodes in one process on a private DDS domain, spun until a condition.

::

    with TestGraph() as graph:
        node = graph.add(MyNode(context=graph.context))
        assert graph.spin_until(lambda: node.done, timeout_sec=5.0)

No sleeps and no launch files: the graph spins its executor until the condition holds or the
timeout passes. It runs on either runtime (``TUBE_MODAL_RUNTIME=dds`` or ``rclpy``).
:func:`private_domain_id` picks a domain that other test processes on this machine are
unlikely to use.
"""

from __future__ import annotations

import functools
import gc
import os
import subprocess
import sys
import time
from collections.abc import Callable
from types import TracebackType
from typing import Any, TypeVar

from . import api

__all__ = ["TestGraph", "private_domain_id", "run_cli", "sweep_status"]

N = TypeVar("N")


def sweep_status(
    statuses: list[Any], sweep: int, *, progress: float = 2.0, timeout: float = 60.0
) -> Any:
    """From ``statuses`` (appended to as ``sweep_status`` messages come), the first of
    ``sweep`` that reached ``progress`` or ended (DONE, FAILED or ABORTED)."""
    from .interfaces import msg

    ended = (msg.SweepStatus.DONE, msg.SweepStatus.FAILED, msg.SweepStatus.ABORTED)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for status in list(statuses):
            if status.sweep_id == sweep and (status.state in ended or status.progress >= progress):
                return status
        time.sleep(0.01)
    raise AssertionError(f"sweep {sweep}: nothing within {timeout} s")


def run_cli(
    *args: str, timeout: float = 120.0, env: dict[str, str] | None = None, cwd: Any = None
) -> subprocess.CompletedProcess[str]:
    """``tube-modal ARGS`` in a child process of this interpreter; its exit status and text
    output (never raises on a non-zero status)."""
    return subprocess.run(
        [sys.executable, "-m", "tube_modal_ros.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=cwd,
        check=False,
    )


def private_domain_id() -> int:
    """The DDS domain this process leased for its test graphs (:mod:`.domains`): held by no
    other suite on the machine. ``TUBE_MODAL_TEST_DOMAIN_ID`` overrides it.
    """
    text = os.environ.get("TUBE_MODAL_TEST_DOMAIN_ID")
    if text:
        return int(text)
    return _process_lease().domain_id


@functools.cache
def _process_lease() -> Any:
    from .domains import lease_domain

    return lease_domain()


def fresh_domain_id() -> int:
    """Another leased domain of this process's own (held until the process ends)."""
    from .domains import lease_domain

    lease = lease_domain()
    _held.append(lease)
    return lease.domain_id


_held: list[Any] = []


class TestGraph:
    """A context, an executor and the nodes under test.

    Parameters
    ----------
    domain_id
        DDS domain; default :func:`private_domain_id`.
    args
        Command-line arguments for the context (``--ros-args ...``).
    threads
        0 for a single-threaded executor, else the worker count of a multi-threaded one.
    """

    __test__ = False  # not a pytest test class

    def __init__(
        self, domain_id: int | None = None, args: list[str] | None = None, threads: int = 0
    ) -> None:
        self.domain_id = private_domain_id() if domain_id is None else domain_id
        self.context = api.Context()
        self.context.init(args or [], domain_id=self.domain_id)
        if threads:
            self.executor: Any = api.MultiThreadedExecutor(threads, context=self.context)
        else:
            self.executor = api.SingleThreadedExecutor(context=self.context)
        self.nodes: list[Any] = []

    def add(self, node: N) -> N:
        """Spin ``node`` with the graph's executor and return it."""
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def node(self, name: str, namespace: str | None = None) -> Any:
        """A plain node on the graph's context, added to the executor."""
        return self.add(api.Node(name, namespace=namespace, context=self.context))

    def spin_until(self, condition: Callable[[], bool], timeout_sec: float = 10.0) -> bool:
        """Spin until ``condition()``; False if ``timeout_sec`` passed first."""
        deadline = time.monotonic() + timeout_sec
        while not condition():
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not self.context.ok():
                return bool(condition())
            self.executor.spin_once(timeout_sec=min(remaining, 0.05))
        return True

    def spin_until_future_complete(self, future: Any, timeout_sec: float = 10.0) -> Any:
        """Spin until ``future`` is done; returns its result (raises on timeout)."""
        self.executor.spin_until_future_complete(future, timeout_sec)
        if not future.done():
            message = f"future not done after {timeout_sec} s"
            raise TimeoutError(message)
        return future.result()

    def close(self) -> None:
        """Destroy the nodes, stop the executor and shut the context down."""
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()
        self.context.shutdown()
        # Drop what the graph leaves for the garbage collector (DDS entity wrappers) now,
        # not in the middle of the next graph's construction.
        gc.collect()

    def __enter__(self) -> TestGraph:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()
