"""Start, wait for and abort frf_identifier's sweeps from another node.

A :class:`SweepClient` holds what a node needs to run a sweep and get its estimate: the
``run_sweep`` and ``abort_sweep`` clients and the ``frequency_response`` and ``sweep_status``
subscriptions, whose messages it keeps by sweep id with the time they arrived (a sweep's
answer counts only if it arrived after the request, so that a restarted frf_identifier that
reuses an id is never mistaken for the one asked). A sweep is refused as unusable when its
estimate came with a second writer on ``frequency_response`` or its drive was distorted.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from ..errors import CancelledError, InterfaceError, TubeModalError
from ..identification.frf import FrequencyResponse
from ..messages.convert import frequency_response_from_msg
from ..runtime import api
from ..runtime.interfaces import msg, srv
from .common import extra_writers, wait_for

__all__ = ["SweepClient"]

_DONE = (msg.SweepStatus.DONE, msg.SweepStatus.FAILED, msg.SweepStatus.ABORTED)


class SweepClient:
    """Sweeps of frf_identifier for ``node``, its callbacks in ``group``.

    The node provides ``sweep_timeout`` and ``service_timeout`` (s), ``stopping`` (an event
    that ends every wait) and ``health``. ``on_response(response)`` is called (holding
    :attr:`lock`) with every estimate received.
    """

    def __init__(
        self,
        node: Any,
        group: Any,
        on_response: Callable[[FrequencyResponse], None] | None = None,
        keep: int = 64,
    ) -> None:
        self.node = node
        self.lock = threading.Condition()
        self.responses: dict[int, tuple[float, FrequencyResponse]] = {}
        self.states: dict[int, tuple[float, Any]] = {}
        self.keep = keep
        self.on_response = on_response
        node.create_subscription(
            msg.FrequencyResponse,
            "frequency_response",
            self._response,
            api.LATCHED,
            callback_group=group,
        )
        node.create_subscription(
            msg.SweepStatus, "sweep_status", self._status, 50, callback_group=group
        )
        self.run_sweep = node.create_client(srv.RunSweep, "run_sweep", callback_group=group)
        self.abort_sweep = node.create_client(srv.AbortSweep, "abort_sweep", callback_group=group)

    def _response(self, message: Any) -> None:
        try:
            response = frequency_response_from_msg(message)
        except TubeModalError as exc:
            self.node.health.reject("frequency_response", exc)
            return
        with self.lock:
            self.responses[message.sweep_id] = (time.monotonic(), response)
            if self.on_response is not None:
                self.on_response(response)
            self._forget_old()
            self.lock.notify_all()

    def _status(self, message: Any) -> None:
        with self.lock:
            self.states[message.sweep_id] = (time.monotonic(), message)
            self._forget_old()
            self.lock.notify_all()

    def _forget_old(self) -> None:
        for table in (self.responses, self.states):
            while len(table) > self.keep:
                del table[min(table, key=lambda k: table[k][0])]

    def wake(self) -> None:
        """End the waits now (the node is stopping)."""
        with self.lock:
            self.lock.notify_all()

    def sweep(
        self, per_section: bool, duration_s: float = 0.0, progress: Any = None
    ) -> tuple[int, FrequencyResponse]:
        """Run a sweep and return its id and estimate; ``progress`` (a retune action's) gets
        the sweep's start and progress, and a cancel there aborts the sweep.

        :raises InterfaceError: refused, timed out, ended without a result or not usable.
        :raises CancelledError: ``progress`` asked for a cancel.
        """
        node = self.node
        request = srv.RunSweep.Request(per_section=per_section, duration_s=float(duration_s))
        if not self.run_sweep.wait_for_service(timeout_sec=node.service_timeout):
            message = "run_sweep is not available"
            raise InterfaceError(message)
        asked = time.monotonic()
        reply = wait_for(
            self.run_sweep.call_async(request), node.service_timeout, "run_sweep", node.stopping
        )
        if not reply.success:
            message = f"run_sweep refused: {reply.message}"
            raise InterfaceError(message)
        sweep = reply.sweep_id

        def fresh(table: dict[int, tuple[float, Any]]) -> Any:
            entry = table.get(sweep)
            return entry[1] if entry is not None and entry[0] >= asked else None

        def ended() -> bool:
            state = fresh(self.states)
            return (
                fresh(self.responses) is not None
                or (state is not None and state.state in _DONE)
                or node.stopping.is_set()
            )

        if progress is not None:
            progress.sweep_started(per_section, sweep)
        with self.lock:
            finished = self._wait(sweep, ended, fresh, progress)
            if node.stopping.is_set():
                message = f"sweep {sweep} abandoned: the node is shutting down"
                raise InterfaceError(message)
            if not finished:
                message = f"sweep {sweep} did not finish within {node.sweep_timeout} s"
                raise InterfaceError(message)
            if fresh(self.responses) is None:
                self.lock.wait_for(lambda: fresh(self.responses) is not None, timeout=1.0)
            result = fresh(self.responses)
            if result is None:
                message = f"sweep {sweep} ended without a result: {fresh(self.states).message}"
                raise InterfaceError(message)
            mixed = extra_writers(node, "frequency_response")
            if mixed:
                message = f"sweep {sweep} is not usable: {mixed}"
                raise InterfaceError(message)
            state = fresh(self.states)
            if state is not None and "drive distorted" in state.message:
                message = f"sweep {sweep} is not usable: {state.message}"
                raise InterfaceError(message)
            return sweep, result

    def _wait(
        self,
        sweep: int,
        ended: Callable[[], bool],
        fresh: Callable[[dict[int, tuple[float, Any]]], Any],
        progress: Any,
    ) -> bool:
        """Wait (holding :attr:`lock`) until ``ended()`` or the node's ``sweep_timeout``;
        with ``progress``, its feedback meanwhile, and a cancel aborts the sweep."""
        deadline = time.monotonic() + self.node.sweep_timeout
        finished = False
        while not finished and time.monotonic() < deadline:
            finished = self.lock.wait_for(
                ended, timeout=min(0.25, max(deadline - time.monotonic(), 0.0))
            )
            if progress is None:
                continue
            if not finished:
                state = fresh(self.states)
                progress.sweep_progress(0.0 if state is None else float(state.progress))
            if progress.cancel_requested():
                if not finished:
                    self.lock.release()
                    try:
                        self.abort(sweep)
                    finally:
                        self.lock.acquire()
                message = f"cancelled during sweep {sweep}"
                raise CancelledError(message)
        return finished

    def abort(self, sweep: int) -> None:
        """Abort ``sweep`` at frf_identifier."""
        node = self.node
        if self.abort_sweep.wait_for_service(timeout_sec=node.service_timeout):
            wait_for(
                self.abort_sweep.call_async(srv.AbortSweep.Request(sweep_id=sweep)),
                node.service_timeout,
                "abort_sweep",
                node.stopping,
            )
