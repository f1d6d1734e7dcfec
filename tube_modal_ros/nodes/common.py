"""What every node shares: the base class, parameter declaration, health, main().

:class:`SuiteNode` is the base of every node under both runtimes. It wraps each
subscription, timer and service callback so that an exception never leaves the callback:
it is logged with the node's logger, counted in ``/diagnostics`` (``callback_errors``,
``last_error``) and, for a service, answered with ``success: false``; the node's
``/diagnostics`` level is WARN for ``WARN_HOLD_S`` after such an event, then OK again with
the counts and the last error kept. Logging uses the
node's logger with one message string, as rclpy's ``RcutilsLogger`` takes it.
"""

from __future__ import annotations

import dataclasses
import functools
import gc
import logging
import signal
import sys
import threading
import time
import traceback
import warnings
from collections.abc import Callable
from typing import Any

from ..config import unknown_key_message
from ..devices.device import Device
from ..errors import ParameterError, ServiceTimeoutError, TubeModalError
from ..messages.convert import MAX_BLOCK_SAMPLES, block_samples, diagnostics, signal_block
from ..physics.scanner import SCANNER_PARAMETER_DEFAULTS, Scanner, ThinShellWarning
from ..runtime import api
from ..runtime.interfaces import diagnostic_msgs
from ..runtime.memory import keep_freed_blocks

# How long a refused input or a fault keeps a node's /diagnostics level at WARN, in s.
WARN_HOLD_S = 60.0
# What a node's construction may raise for a bad parameter value: reported, exit status 2.
START_ERRORS: tuple[type[Exception], ...] = (TubeModalError, *api.PARAMETER_ERRORS)

__all__ = [
    "DeviceNode",
    "Health",
    "SuiteNode",
    "declare",
    "declare_block_limit",
    "extra_writers",
    "main_for",
    "now",
    "scanner_parameters",
    "setter",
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
    apply: Callable[[Any], Callable[[], None]] | None = None,
) -> Any:
    """Declare a parameter with a descriptor (and a range for numbers); return its value.

    A parameter is writable only with ``apply``: called with a new value (after the type and
    range checks), it raises :class:`TubeModalError` to refuse it or returns the function that
    puts it into effect. Without ``apply`` the parameter is read-only, so that a successful
    ``ros2 param set`` always changes what the node does.
    """
    writable = apply is not None and not read_only
    descriptor = api.ParameterDescriptor(description=description, read_only=not writable)
    api.widen_override(node, name, default)
    if low is not None and high is not None:
        if isinstance(default, int) and not isinstance(default, bool):
            descriptor.integer_range = [
                api.IntegerRange(from_value=int(low), to_value=int(high), step=1)
            ]
        else:
            descriptor.floating_point_range = [
                api.FloatingPointRange(from_value=float(low), to_value=float(high))
            ]
    value = node.declare_parameter(name, default, descriptor).value
    if value is None and isinstance(default, list):
        value = []  # rcl gives an empty YAML list as a parameter without a value
    if isinstance(value, (list, tuple)) or type(value).__name__ == "array":
        value = list(value)
    if writable:
        node.parameter_appliers[name] = apply
    return value


def setter(
    owner: Any, attribute: str, check: Callable[[Any], None] | None = None
) -> Callable[[Any], Callable[[], None]]:
    """An ``apply`` for :func:`declare` that sets ``owner.<attribute>`` (after ``check``)."""

    def apply(value: Any) -> Callable[[], None]:
        if check is not None:
            check(value)
        return lambda: setattr(owner, attribute, value)

    return apply


def declare_block_limit(node: Any) -> int:
    """Declare ``max_block_samples`` (writable, at once) and return it."""
    node.max_block_samples = declare(
        node,
        "max_block_samples",
        MAX_BLOCK_SAMPLES,
        "largest SignalBlock taken, in samples per channel; larger ones are refused",
        low=1,
        high=100_000_000,
        apply=setter(node, "max_block_samples"),
    )
    return int(node.max_block_samples)


def _scanner_list(node: Any, name: str, default: list[Any]) -> list[Any]:
    """A ``scanner.*`` list: integers (channels) or doubles, read-only as every
    ``scanner.*`` parameter (the scanner is built once, at start).

    An empty list means "derive it from the rest" and is not declared: rclpy cannot give
    an empty list a type, and Humble's ``ros2 param load`` cannot load one that
    ``ros2 param dump`` wrote, so a declared empty list would break the round trip."""
    integer = "channel" in name
    given: Any = api.parameter_overrides(node).get(name, default)
    if given is None:
        given = []  # rcl gives an empty YAML list as a parameter without a value
    if type(given).__name__ == "array":  # rclpy hands arrays of numbers as array.array
        given = list(given)
    if not isinstance(given, (list, tuple)):
        message = f"parameter {name!r} must be a list of numbers, got {given!r}"
        raise ParameterError(message)
    try:
        value: list[Any] = [int(v) if integer else float(v) for v in given]
    except (TypeError, ValueError):
        message = f"parameter {name!r} must be a list of numbers, got {list(given)!r}"
        raise ParameterError(message) from None
    if not value:
        return []
    descriptor = api.ParameterDescriptor(description=name, read_only=True)
    return list(node.declare_parameter(name, value, descriptor, ignore_override=True).value)


def scanner_parameters(node: Any) -> Scanner:
    """Declare every ``scanner.*`` parameter and build the scanner they describe."""
    values = {}
    for name, default in SCANNER_PARAMETER_DEFAULTS.items():
        if isinstance(default, list):
            values[name] = _scanner_list(node, name, default)
        else:
            values[name] = declare(node, name, default, name)
    # Given but not declared: custom material fields, or typos that must not pass silently.
    extra = {
        key: value
        for key, value in api.parameter_overrides(node).items()
        if key.startswith("scanner.") and key not in values
    }
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ThinShellWarning)
        scanner = Scanner.from_parameters({**values, **extra})
    for warning in caught:
        node.get_logger().warning(str(warning.message))
    return scanner


class Health:
    """Counters of a node, published as ``diagnostic_msgs/DiagnosticArray`` on /diagnostics."""

    def __init__(self, node: Any, component: str) -> None:
        self.node = node
        self.component = component
        self.counts: dict[str, int] = {}
        self.values: dict[str, Any] = {}
        self.last_error = ""
        self.warned_at: float | None = None  # monotonic time of the last refusal or fault
        self.warn_hold_s = WARN_HOLD_S
        self.duplicate_warned = False
        self.errors: dict[str, Any] = {}  # a fault that holds (level ERROR) until cleared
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
        self.warned_at = time.monotonic()
        self.node.get_logger().warning(f"rejected {what}: {error}")

    def warn(self, what: str, text: str) -> None:
        """Log and report something that went wrong outside this node; nothing refused."""
        self.last_error = f"{what}: {text}"
        self.warned_at = time.monotonic()
        self.node.get_logger().warning(f"{what}: {text}")

    def fault(self, what: str, error: BaseException) -> None:
        """Count and log an unexpected error in a callback; the node goes on."""
        self.count("callback_errors")
        self.last_error = f"{what}: {type(error).__name__}: {error}"
        self.warned_at = time.monotonic()
        logger = self.node.get_logger()
        logger.error(f"{what} failed: {type(error).__name__}: {error}")
        logger.debug(traceback.format_exc())

    def error(self, what: str, text: str, **values: Any) -> None:
        """A fault that holds: logged, and ``/diagnostics`` at level ERROR with ``values``
        (published now, not at the next period) until :meth:`clear_error`."""
        self.count("faults")
        self.last_error = f"{what}: {text}"
        self.warned_at = time.monotonic()
        with self._lock:
            self.errors = dict(values)
        self.node.get_logger().error(f"{what}: {text}")
        self.publish()

    def clear_error(self) -> None:
        """The fault of :meth:`error` is over (the level follows the rest again)."""
        with self._lock:
            self.errors = {}

    def _duplicated(self) -> bool:
        """Whether another node on the domain has this node's name (warned once)."""
        me = (self.node.get_name(), self.node.get_namespace())
        try:
            twins = self.node.get_node_names_and_namespaces().count(me) - 1
        except Exception:  # the graph could not be read this time; next time it may
            return self.duplicate_warned
        if twins > 0 and not self.duplicate_warned:
            self.node.get_logger().warning(
                f"{twins} other node(s) named {self.node.get_fully_qualified_name()} on this "
                "domain: their topics and services mix with this node's; give each a name or "
                "namespace of its own"
            )
        self.duplicate_warned = twins > 0
        return twins > 0

    def publish(self) -> None:
        """Publish the current status."""
        with self._lock:
            values = {**self.counts, **self.values, **self.errors, "last_error": self.last_error}
            faulted = bool(self.errors)
        values["duplicate_name"] = self._duplicated()
        for writer in list(getattr(self.node, "signal_writers", [])):
            values.update(writer.report())  # waits for readers, readers lost mid-stream
        # A refusal or fault warns for warn_hold_s, then the level is OK again (the counts
        # and last_error stay); a failed write and a duplicate name warn while they last.
        since = None if self.warned_at is None else time.monotonic() - self.warned_at
        recent = since is not None and since < self.warn_hold_s
        if self.counts.get("write_failures") or faulted:
            level = 2
        elif recent or values["duplicate_name"]:
            level = 1
        else:
            level = 0
        text = self.last_error or "ok"
        if level == 0 and self.last_error and since is not None:
            text = f"ok; last error {since:.0f} s ago: {self.last_error}"
        self.publisher.publish(
            diagnostics(
                # the node's full name: two suites on one domain report apart
                f"{self.node.get_fully_qualified_name()}: {self.component}",
                self.node.get_fully_qualified_name(),
                level,
                text,
                values,
                stamp=now(self.node),
            )
        )


class SuiteNode(api.Node):  # type: ignore[misc]
    """Base of the suite's nodes: callbacks that never raise, and a :class:`Health`.

    Parameters
    ----------
    name
        Node name.
    component
        What the node is, for ``/diagnostics``.
    context, namespace
        As for ``Node``.
    """

    def __init__(
        self, name: str, component: str, *, context: Any = None, namespace: str | None = None
    ) -> None:
        super().__init__(name, namespace=namespace, context=context)
        self.health = Health(self, component)
        # A node whose job is done (a bag played to its end) sets this; main() then returns.
        self.finished = False
        # Set when the node is asked to stop; long waits in callbacks end early on it.
        self.stopping = threading.Event()
        self.parameter_appliers: dict[str, Callable[[Any], Callable[[], None]]] = {}
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def _on_set_parameters(self, parameters: list[Any]) -> Any:
        """Validate every change first, then put all of them into effect."""
        actions = []
        for parameter in parameters:
            applier = self.parameter_appliers.get(parameter.name)
            if applier is None:
                continue  # declarations, and parameters rclpy itself owns (use_sim_time)
            value = parameter.value
            if isinstance(value, (list, tuple)) or type(value).__name__ == "array":
                value = list(value)
            try:
                actions.append(applier(value))
            except TubeModalError as exc:
                reason = f"{parameter.name} = {value!r} refused: {exc}"
                self.get_logger().warning(reason)
                return api.SetParametersResult(successful=False, reason=reason)
        for action in actions:
            action()
        for parameter in parameters:
            if parameter.name in self.parameter_appliers:
                self.get_logger().info(f"parameter {parameter.name} set to {parameter.value!r}")
        return api.SetParametersResult(successful=True, reason="")

    def refuse_unknown(self, *prefixes: str) -> None:
        """Refuse parameters given under this node's ``prefixes`` that it does not declare.

        Raises
        ------
        ParameterError
            Names the first unknown one and the closest declared name.
        """
        declared = set(self._parameters)  # name -> value (DDS runtime) or Parameter (rclpy)
        for key in sorted(api.parameter_overrides(self)):
            if key.startswith(prefixes) and key not in declared:
                own = [name for name in declared if name.startswith(prefixes)]
                raise ParameterError(unknown_key_message(key, own, f"{self.get_name()} parameter"))

    def stop(self) -> None:
        """Ask running operations to end now (before the executor and the node go down)."""
        self.stopping.set()
        self.on_stop()

    def on_stop(self) -> None:
        """What a node does when asked to stop (wake its waits, report running work)."""

    def destroy_node(self) -> Any:
        """Stop, then destroy as ``Node.destroy_node``."""
        if not self.stopping.is_set():
            self.stop()
        return super().destroy_node()

    def _fault(self, what: str, error: BaseException) -> None:
        health = getattr(self, "health", None)
        if health is not None:
            health.fault(what, error)
        else:
            self.get_logger().error(f"{what} failed: {type(error).__name__}: {error}")

    def create_subscription(
        self,
        msg_type: Any,
        topic: str,
        callback: Callable[[Any], None],
        qos_profile: Any,
        **kwargs: Any,
    ) -> Any:
        """As ``Node.create_subscription``; an exception in ``callback`` is contained."""
        what = f"subscription on {topic}"

        @functools.wraps(callback)
        def guarded(message: Any) -> None:
            try:
                callback(message)
            except Exception as exc:
                self._fault(what, exc)

        return super().create_subscription(msg_type, topic, guarded, qos_profile, **kwargs)

    def create_timer(
        self, timer_period_sec: float, callback: Callable[[], None], *args: Any, **kwargs: Any
    ) -> Any:
        """As ``Node.create_timer``; an exception in ``callback`` is contained."""

        @functools.wraps(callback)
        def guarded() -> None:
            try:
                callback()
            except Exception as exc:
                self._fault("timer", exc)

        return super().create_timer(timer_period_sec, guarded, *args, **kwargs)

    def create_service(
        self, srv_type: Any, srv_name: str, callback: Callable[[Any, Any], Any], **kwargs: Any
    ) -> Any:
        """As ``Node.create_service``; an exception in ``callback`` still answers, with
        ``success: false`` and the error in ``message`` where the response has them."""
        what = f"service {srv_name}"

        @functools.wraps(callback)
        def guarded(request: Any, response: Any) -> Any:
            try:
                result = callback(request, response)
            except Exception as exc:
                self._fault(what, exc)
                if hasattr(response, "success"):
                    response.success = False
                if hasattr(response, "message"):
                    response.message = f"internal error: {type(exc).__name__}: {exc}"
                return response
            if not isinstance(result, type(response)):
                error = TypeError(f"callback returned {type(result).__name__}")
                self._fault(what, error)
                return response
            return result

        return super().create_service(srv_type, srv_name, guarded, **kwargs)


def wait_for(
    future: Any, timeout_sec: float, what: str, stopping: threading.Event | None = None
) -> Any:
    """Block until ``future`` is done (an executor must spin other threads); its result.

    Raises
    ------
    ServiceTimeoutError
        Not done within ``timeout_sec``, or ``stopping`` was set (the node shuts down).
    """
    event = threading.Event()
    future.add_done_callback(lambda _f: event.set())
    deadline = time.monotonic() + timeout_sec
    while not event.wait(min(0.05, max(0.0, deadline - time.monotonic()))):
        if stopping is not None and stopping.is_set():
            future.cancel()
            message = f"{what} abandoned: the node is shutting down"
            raise ServiceTimeoutError(message)
        if time.monotonic() >= deadline:
            future.cancel()
            message = f"{what} did not complete within {timeout_sec} s"
            raise ServiceTimeoutError(message)
    return future.result()


class DeviceNode(SuiteNode):
    """Base of the signal nodes: one :class:`~..devices.device.Device` between SignalBlock
    topics. It declares the stream's ``sample_rate_hz`` and ``max_block_samples``; a block
    with ``first_sample`` 0 starts a new stream (:meth:`start_stream`); a refused block is
    counted and reported under its topic, and changes nothing."""

    device: Device

    def __init__(
        self, name: str, component: str, *, context: Any = None, namespace: str | None = None
    ) -> None:
        super().__init__(name, component, namespace=namespace, context=context)
        self.sample_rate_hz = float(
            declare(self, "sample_rate_hz", 1e6, "sample rate in Hz", low=1e3, high=1e8)
        )
        declare_block_limit(self)

    def start_stream(self) -> None:
        """A block with ``first_sample`` 0 arrived: put the device at rest."""
        self.device.reset()

    def check_block(self, samples: Any) -> None:
        """Refuse (raise a :class:`TubeModalError`) a block the device must not take."""

    def stream(
        self,
        block: Any,
        topic: str,
        columns: int,
        inputs: Callable[[Any, int], Any] | None = None,
    ) -> Any:
        """The device's output for one block of ``columns`` columns (``inputs`` maps them
        to the device's inputs), or ``None`` if the block was refused."""
        try:
            data = block_samples(block, columns, self.sample_rate_hz, self.max_block_samples)
            self.check_block(data)
            if block.first_sample == 0:
                self.start_stream()
            if inputs is not None:
                data = inputs(data, block.first_sample)
            return self.device.process(block.first_sample, data)
        except TubeModalError as exc:
            self.health.reject(topic, exc)
            return None

    def signal_block(self, block: Any, samples: Any, unit: str) -> Any:
        """The output block that answers ``block``: same first sample and sweep."""
        return signal_block(
            block.first_sample,
            samples,
            self.sample_rate_hz,
            names=self.device.output_names,
            unit=unit,
            sweep_id=block.sweep_id,
            frame_id=self.get_name(),
        )


def now(node: Any) -> Any:
    """The node clock's time as ``builtin_interfaces/Time``, for a header's stamp."""
    return node.get_clock().now().to_msg()


def field_names(message: Any) -> list[str]:
    """The fields of a message, service or action part, under either runtime."""
    described = getattr(type(message), "get_fields_and_field_types", None)
    if described is not None:  # rosidl
        return list(described())
    return [f.name for f in dataclasses.fields(message)]


def copy_fields(source: Any, target: Any) -> Any:
    """``target`` with every field it shares by name with ``source`` set from it."""
    have = set(field_names(source))
    for name in field_names(target):
        if name in have:
            setattr(target, name, getattr(source, name))
    return target


def serve_action(
    node: Any,
    kind: Any,
    name: str,
    execute: Callable[[Any], Any],
    group: Any,
    goal_callback: Callable[[Any], Any] | None = None,
) -> Any:
    """An action server of the suite: goals accepted (unless ``goal_callback`` says
    otherwise), cancels accepted, callbacks in ``group``."""
    return api.ActionServer(
        node,
        kind,
        name,
        execute,
        goal_callback=goal_callback or (lambda _goal: api.GoalResponse.ACCEPT),
        cancel_callback=lambda _handle: api.CancelResponse.ACCEPT,
        callback_group=group,
    )


def end_goal(handle: Any, result: Any, *, cancelled: bool) -> Any:
    """End an action goal by its ``result``: succeeded, canceled (a cancel was asked for
    and the work ended ``cancelled``) or aborted; returns ``result``."""
    if result.success:
        handle.succeed()
    elif cancelled and handle.is_cancel_requested:
        handle.canceled()
    else:
        handle.abort()
    return result


def extra_writers(node: Any, topic: str) -> str:
    """ "" when ``topic`` has at most one writer (as the suite's graph has), else a reason
    that names the writers: a second sensor or a forged stream is never merged silently."""
    if node.count_publishers(topic) <= 1:
        return ""
    names = []
    for info in node.get_publishers_info_by_topic(topic):
        ns = info.node_namespace.rstrip("/")
        names.append(f"{ns}/{info.node_name}" if info.node_name else "an unnamed writer")
    resolved = node.resolve_topic_name(topic)
    listed = ", ".join(sorted(names)) or "unknown"
    return f"{resolved} has {max(len(names), 2)} writers ({listed}); the suite's graph has one"


def main_for(factory: Callable[..., Any], args: list[str] | None = None, threads: int = 4) -> int:
    """Run one node until SIGINT or SIGTERM (rclpy-style main with try/finally).

    A node class whose ``spin_threads`` is 1 (its callbacks never wait for another
    callback) spins in this thread alone; others in a pool of ``threads``."""
    keep_freed_blocks()  # the node owns this process: blocks reuse freed heap memory
    if api.RUNTIME == "dds":
        from ..runtime.dds.logging import console_handler

        logging.basicConfig(level=logging.INFO, handlers=[console_handler()])
    try:
        api.init(args=args)
    except START_ERRORS as exc:  # a bad --ros-args section: one line, not a traceback
        print(f"[ERROR] {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        return 2
    node = None
    threads = getattr(factory, "spin_threads", threads)
    executor = api.SingleThreadedExecutor() if threads == 1 else api.MultiThreadedExecutor(threads)
    stop = threading.Event()

    def on_signal(signum: int, _frame: Any) -> None:
        stop.set()
        interrupt = getattr(api, "default_context", None)
        if interrupt is not None and hasattr(interrupt(), "interrupt"):
            interrupt().interrupt()  # a write waiting for a slow reader gives up now

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            node = factory()
        except START_ERRORS as exc:
            print(f"[ERROR] {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
            return 2
        executor.add_node(node)
        logger = node.get_logger()
        stop_node = getattr(node, "stop", None)
        while not stop.is_set() and api.ok() and not getattr(node, "finished", False):
            try:
                executor.spin_once(timeout_sec=0.1)
            except Exception as exc:  # the executor itself failed: report, keep serving
                logger.error(f"executor: {type(exc).__name__}: {exc}")
        if stop_node is not None:
            stop_node()  # running operations end now, so that the shutdown below is quick
        return 0
    finally:
        # A second SIGINT is common (Ctrl-C reaches every process of the terminal's group,
        # and ros2 launch forwards one more): the handlers stay until the node is down.
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        if api.ok():
            api.shutdown()
        for number, handler in previous.items():
            signal.signal(number, signal.SIG_DFL if handler is None else handler)
        # The process ends next: with what exists now frozen, the interpreter's teardown
        # skips its collection passes over scipy's and the middleware's objects (about
        # 0.3 s of an exit otherwise).
        gc.freeze()
