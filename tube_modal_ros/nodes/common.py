"""What every node shares: parameter declaration, the scanner parameters, health, main()."""

from __future__ import annotations

import logging
import signal
import threading
import warnings
from collections.abc import Callable
from typing import Any

from ..errors import ParameterError, ServiceTimeoutError
from ..physics.scanner import SCANNER_PARAMETER_DEFAULTS, Scanner, ThinShellWarning
from ..runtime import api
from ..runtime.convert import diagnostics
from ..runtime.interfaces import diagnostic_msgs

__all__ = [
    "Health",
    "declare",
    "main_for",
    "safe_service",
    "scanner_parameters",
    "wait_for",
]


def declare(
    node: Any,
    name: str,
    default: Any,
    description: str,
    *,
    low: float | None = None,
    high: float | None = None,
    read_only: bool = False,
) -> Any:
    """Declare a parameter with a descriptor (and a range for numbers); return its value."""
    descriptor = api.ParameterDescriptor(description=description, read_only=read_only)
    if low is not None and high is not None:
        if isinstance(default, int) and not isinstance(default, bool):
            descriptor.integer_range = [
                api.IntegerRange(from_value=int(low), to_value=int(high), step=1)
            ]
        else:
            descriptor.floating_point_range = [
                api.FloatingPointRange(from_value=float(low), to_value=float(high))
            ]
    return node.declare_parameter(name, default, descriptor).value


def scanner_parameters(node: Any) -> Scanner:
    """Declare every ``scanner.*`` parameter and build the scanner they describe."""
    values = {}
    for name, default in SCANNER_PARAMETER_DEFAULTS.items():
        if isinstance(default, list):
            # Typed empty defaults: lists of numbers.
            typed = [0] if "channel" in name else [0.0]
            value = node.declare_parameter(
                name,
                default or typed,
                api.ParameterDescriptor(description=name, dynamic_typing=True),
            ).value
            values[name] = [] if value == typed and not default else value
        else:
            values[name] = declare(node, name, default, name)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ThinShellWarning)
        scanner = Scanner.from_parameters(values)
    for warning in caught:
        node.get_logger().warning("%s", warning.message)
    return scanner


class Health:
    """Counters of a node, published as ``diagnostic_msgs/DiagnosticArray`` on /diagnostics."""

    def __init__(self, node: Any, component: str) -> None:
        self.node = node
        self.component = component
        self.counts: dict[str, int] = {}
        self.values: dict[str, Any] = {}
        self.last_error = ""
        self._lock = threading.Lock()
        self.publisher = node.create_publisher(diagnostic_msgs.DiagnosticArray, "/diagnostics", 10)

    def count(self, key: str, amount: int = 1) -> None:
        """Add to a counter."""
        with self._lock:
            self.counts[key] = self.counts.get(key, 0) + amount

    def reject(self, what: str, error: Exception) -> None:
        """Count and log a refused input; the node goes on."""
        self.count("rejected_blocks")
        self.last_error = f"{what}: {error}"
        self.node.get_logger().warning("rejected %s: %s", what, error)

    def publish(self) -> None:
        """Publish the current status."""
        with self._lock:
            values = {**self.counts, **self.values, "last_error": self.last_error}
        level = 1 if self.counts.get("rejected_blocks") else 0
        text = self.last_error or "ok"
        self.publisher.publish(
            diagnostics(
                f"{self.node.get_name()}: {self.component}",
                self.node.get_fully_qualified_name(),
                level,
                text,
                values,
            )
        )


def safe_service(callback: Callable[[Any, Any], Any]) -> Callable[[Any, Any], Any]:
    """Wrap a service callback so that an unexpected error still answers (success false)."""

    def wrapped(request: Any, response: Any) -> Any:
        try:
            return callback(request, response)
        except Exception as exc:
            owner = getattr(callback, "__self__", None)
            logger = owner.get_logger() if owner is not None else logging.getLogger(__name__)
            logger.exception("service callback failed")
            response.success = False
            response.message = f"internal error: {type(exc).__name__}: {exc}"
            return response

    return wrapped


def wait_for(future: Any, timeout_sec: float, what: str) -> Any:
    """Block until ``future`` is done (an executor must spin other threads); its result."""
    event = threading.Event()
    future.add_done_callback(lambda _f: event.set())
    if not event.wait(timeout_sec):
        future.cancel()
        message = f"{what} did not complete within {timeout_sec} s"
        raise ServiceTimeoutError(message)
    return future.result()


def main_for(factory: Callable[..., Any], args: list[str] | None = None, threads: int = 4) -> int:
    """Run one node until SIGINT or SIGTERM (rclpy-style main with try/finally)."""
    logging.basicConfig(
        level=logging.INFO, format="[%(levelname)s] [%(asctime)s] [%(name)s]: %(message)s"
    )
    api.init(args=args)
    node = None
    executor = api.MultiThreadedExecutor(threads)
    stop = threading.Event()

    def on_signal(signum: int, _frame: Any) -> None:
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            node = factory()
        except ParameterError as exc:
            logging.getLogger("tube_modal").error("%s", exc)
            return 2
        executor.add_node(node)
        while not stop.is_set() and api.ok():
            executor.spin_once(timeout_sec=0.1)
        return 0
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        if api.ok():
            api.shutdown()
