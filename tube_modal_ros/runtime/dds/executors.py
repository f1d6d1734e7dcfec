"""Executors of the Cyclone DDS runtime: ``spin``, ``spin_once``, ``spin_until_future_complete``.

An executor waits on one DDS wait set holding a read condition per reader of its nodes and
the context's guard condition (set by futures, new endpoints and shutdown), with a timeout
at the next timer due. It takes what arrived and runs the callbacks: in the spinning thread
(:class:`SingleThreadedExecutor`) or in a thread pool (:class:`MultiThreadedExecutor`),
where callbacks of one mutually exclusive group run one at a time and in arrival order, and
callbacks of a reentrant group run in parallel. A callback that raises is logged with its
node's logger and spinning goes on.
"""

from __future__ import annotations

import collections
import functools
import os
import threading
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from cyclonedds.core import WaitSet

from ...errors import InterfaceError
from .callback_groups import CallbackGroup
from .context import Context, default_context
from .node import Node
from .task import Future
from .timer import Timer

__all__ = [
    "Executor",
    "MultiThreadedExecutor",
    "SingleThreadedExecutor",
    "spin",
    "spin_once",
    "spin_until_future_complete",
]

_IDLE_WAIT_S = 0.2
_MAX_PENDING = 1000


class Executor:
    """Base executor; runs callbacks in the spinning thread."""

    def __init__(self, *, context: Context | None = None) -> None:
        self._context = context if context is not None else default_context()
        self._nodes: list[Node] = []
        self._lock = threading.RLock()
        self._waitset: WaitSet | None = None
        self._generation = -1
        self._waitables: list[Any] = []
        self._timers: list[tuple[Timer, Node]] = []
        self._is_shutdown = False
        self.spin_lock = threading.Lock()
        self._context.register_executor(self)

    @property
    def context(self) -> Context:
        """The context of every node of this executor."""
        return self._context

    def add_node(self, node: Node) -> bool:
        """Spin ``node`` too; False if it was already added."""
        if node.context is not self._context:
            message = f"node {node.get_fully_qualified_name()} belongs to another context"
            raise InterfaceError(message)
        with self._lock:
            if node in self._nodes:
                return False
            self._nodes.append(node)
        self._context.changed()
        return True

    def remove_node(self, node: Node) -> None:
        """Stop spinning ``node``."""
        with self._lock:
            if node in self._nodes:
                self._nodes.remove(node)
        self._context.changed()

    def get_nodes(self) -> list[Node]:
        """Nodes of this executor."""
        with self._lock:
            return list(self._nodes)

    def _sync(self) -> None:
        if self._waitset is None:
            self._waitset = WaitSet(self._context.participant)
            self._waitset.attach(self._context.guard)
        if self._generation == self._context.generation:
            return
        self._generation = self._context.generation
        with self._lock:
            nodes = list(self._nodes)
        current = [w for node in nodes for w in node.waitables()]
        keep = {id(w) for w in current}
        for old in self._waitables:
            if id(old) not in keep:
                try:
                    self._waitset.detach(old.condition)
                except Exception:  # its condition was already deleted with the endpoint
                    pass
        known = {id(w) for w in self._waitables}
        for new in current:
            if id(new) not in known:
                self._waitset.attach(new.condition)
        self._waitables = current
        self._timers = [(t, node) for node in nodes for t in node.timers]

    def _next_timer_delay(self, now: float) -> float | None:
        delays = [t.next_due - now for t, _ in self._timers if not t.is_canceled()]
        return max(0.0, min(delays)) if delays else None

    def _run(self, node: Node, what: str, call: Callable[[], None]) -> None:
        try:
            call()
        except Exception as exc:
            logger = node.get_logger()
            logger.error(f"{what} raised {type(exc).__name__}: {exc}")
            logger.debug(traceback.format_exc())

    def _dispatch(
        self, group: CallbackGroup, node: Node, what: str, call: Callable[[], None]
    ) -> None:
        self._run(node, what, call)

    def _ready(self, group: CallbackGroup) -> bool:
        return True

    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Wait for work (at most ``timeout_sec`` s, ``None`` = until some arrives) and do it."""
        with self.spin_lock:
            self._spin_once(timeout_sec)

    def quiesce(self, timeout_sec: float) -> None:
        """Wait until no spin and no callback of this executor is running."""
        if self.spin_lock.acquire(timeout=timeout_sec):
            self.spin_lock.release()

    def _spin_once(self, timeout_sec: float | None) -> None:
        if not self._context.ok() or self._is_shutdown:
            return
        self._sync()
        assert self._waitset is not None
        now = time.monotonic()
        delay = self._next_timer_delay(now)
        wait = timeout_sec if timeout_sec is not None else _IDLE_WAIT_S
        if delay is not None:
            wait = min(wait, delay)
        self._waitset.wait(max(0, int(wait * 1e9)))
        if not self._context.ok():
            return
        self._context.guard.set(False)
        for waitable in self._waitables:
            if not waitable.condition.is_triggered() or not self._ready(waitable.callback_group):
                continue
            try:
                samples = waitable.take()
            except Exception as exc:
                waitable.node.get_logger().error(f"cannot take from {waitable.description}: {exc}")
                continue
            for sample in samples:
                self._dispatch(
                    waitable.callback_group,
                    waitable.node,
                    f"callback of {waitable.description}",
                    functools.partial(waitable.handle, sample),
                )
        now = time.monotonic()
        for timer, node in self._timers:
            if not timer.is_canceled() and timer.next_due <= now:
                timer.advance(now)
                self._dispatch(timer.callback_group, node, "timer callback", timer.callback)

    def spin(self) -> None:
        """Spin until the context shuts down or :meth:`shutdown` is called."""
        while self._context.ok() and not self._is_shutdown:
            self.spin_once(_IDLE_WAIT_S)

    def spin_until_future_complete(self, future: Future, timeout_sec: float | None = None) -> None:
        """Spin until ``future`` is done or ``timeout_sec`` seconds pass."""
        deadline = None if timeout_sec is None else time.monotonic() + timeout_sec
        while not future.done() and self._context.ok() and not self._is_shutdown:
            remaining = _IDLE_WAIT_S if deadline is None else deadline - time.monotonic()
            if remaining <= 0:
                return
            self.spin_once(min(remaining, _IDLE_WAIT_S))

    def spin_until(self, condition: Callable[[], bool], timeout_sec: float) -> bool:
        """Spin until ``condition()`` is true; False if ``timeout_sec`` passed first."""
        deadline = time.monotonic() + timeout_sec
        while not condition():
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not self._context.ok():
                return condition()
            self.spin_once(min(remaining, 0.05))
        return True

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        """Stop spinning and release the wait set."""
        self._is_shutdown = True
        self._context.wake()
        if self._context.ok():
            self.release()
        return True

    def release(self) -> None:
        """Delete the wait set (before the context deletes its participant)."""
        if not self.spin_lock.acquire(timeout=2.0):
            return  # still inside a wait: leave the wait set to the participant's deletion
        try:
            waitset, self._waitset = self._waitset, None
            self._waitables = []
            self._generation = -1
            if waitset is not None:
                waitset.__del__()
        finally:
            self.spin_lock.release()


class SingleThreadedExecutor(Executor):
    """Runs every callback in the thread that spins."""


class MultiThreadedExecutor(Executor):
    """Runs callbacks in ``num_threads`` worker threads, honouring callback groups."""

    def __init__(self, num_threads: int | None = None, *, context: Context | None = None) -> None:
        super().__init__(context=context)
        threads = num_threads or max(2, os.cpu_count() or 2)
        self._pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="tube_modal")
        self._group_lock = threading.Lock()
        self._busy: set[int] = set()
        self._queues: dict[int, collections.deque[tuple[Node, str, Callable[[], None]]]] = {}

    def _ready(self, group: CallbackGroup) -> bool:
        with self._group_lock:
            return len(self._queues.get(id(group), ())) < _MAX_PENDING

    def _dispatch(
        self, group: CallbackGroup, node: Node, what: str, call: Callable[[], None]
    ) -> None:
        if group.reentrant:
            self._pool.submit(self._run, node, what, call)
            return
        key = id(group)
        with self._group_lock:
            queue = self._queues.setdefault(key, collections.deque())
            queue.append((node, what, call))
            if key in self._busy:
                return
            self._busy.add(key)
        self._pool.submit(self._drain, key)

    def _drain(self, key: int) -> None:
        while True:
            with self._group_lock:
                queue = self._queues[key]
                if not queue:
                    self._busy.discard(key)
                    return
                node, what, call = queue.popleft()
            self._run(node, what, call)
            self._context.wake()

    def quiesce(self, timeout_sec: float) -> None:
        """Wait until no spin and no callback of this executor is running."""
        super().quiesce(timeout_sec)
        deadline = time.monotonic() + timeout_sec
        while time.monotonic() < deadline:
            with self._group_lock:
                if not self._busy:
                    return
            threading.Event().wait(0.005)

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        """Stop spinning, wait for running callbacks, then run in this thread the callbacks
        of mutually exclusive groups that were still queued: their samples were already
        taken from the readers, and dropping them would lose data."""
        super().shutdown(timeout_sec)
        self._pool.shutdown(wait=True, cancel_futures=True)
        while True:
            with self._group_lock:
                pending = [(key, q.popleft()) for key, q in self._queues.items() if q]
            if not pending:
                break
            for _key, (node, what, call) in pending:
                self._run(node, what, call)
        with self._group_lock:
            self._busy.clear()
        return True


def _executor_for(node: Node, executor: Executor | None) -> Executor:
    if executor is not None:
        executor.add_node(node)
        return executor
    created = SingleThreadedExecutor(context=node.context)
    created.add_node(node)
    return created


def spin_once(
    node: Node, *, executor: Executor | None = None, timeout_sec: float | None = None
) -> None:
    """Do one round of work for ``node``."""
    _executor_for(node, executor).spin_once(timeout_sec)


def spin(node: Node, executor: Executor | None = None) -> None:
    """Spin ``node`` until shutdown."""
    _executor_for(node, executor).spin()


def spin_until_future_complete(
    node: Node, future: Future, executor: Executor | None = None, timeout_sec: float | None = None
) -> None:
    """Spin ``node`` until ``future`` is done or ``timeout_sec`` passes."""
    _executor_for(node, executor).spin_until_future_complete(future, timeout_sec)
