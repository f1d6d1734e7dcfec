"""Nodes of the Cyclone DDS runtime, with the subset of ``rclpy.node.Node`` the suite uses.

Names on the wire follow ROS 2: topic ``/ns/name`` is DDS topic ``rt/ns/name``; service
``/ns/name`` is ``rq/ns/nameRequest`` and ``rr/ns/nameReply``. A service request carries the
client's request-writer instance handle and a sequence number ahead of the body (16 bytes,
as rmw_cyclonedds_cpp); the server copies them into the reply and each client keeps the
replies that carry its own handle. Client and service endpoints carry rmw_cyclonedds_cpp's
``clientid``/``serviceid`` user data (:mod:`.graph`), so a server answers as soon as the
reply reader of the requesting client is matched, whichever implementation wrote it.

A node is a ROS node for the ROS 2 tools: it is listed in its context's
``ros_discovery_info`` with all its readers and writers, offers the ``rcl_interfaces``
parameter services (:mod:`.parameter_service`) and logs to ``/rosout``
(:mod:`.logging`). Topic and service names are remapped as rcl does: each ``from:=to``
rule (optionally ``node:from:=to``) has both sides expanded in the node's namespace, and the
first rule whose ``from`` equals the expanded name wins.

The implemented API: ``create_publisher``, ``create_subscription``, ``create_service``,
``create_client`` (``call_async``, ``call``, ``wait_for_service``), ``create_timer``,
``destroy_publisher``,
``declare_parameter``, ``get_parameter``, ``set_parameters``, ``has_parameter``,
``resolve_topic_name``, ``resolve_service_name``,
``add_on_set_parameters_callback``, ``get_logger``, ``get_clock``, ``get_name``,
``get_namespace``, ``get_fully_qualified_name``, ``count_subscribers``,
``count_publishers``, ``describe_parameter``, ``set_parameters_atomically``,
``destroy_node``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ...errors import ConfigError, InterfaceError, ParameterError
from ..parameters import (
    Parameter,
    ParameterDescriptor,
    SetParametersResult,
    check_value,
)
from .callback_groups import CallbackGroup, MutuallyExclusiveCallbackGroup
from .client import Client
from .clock import _Clock
from .context import (
    Context,
    default_context,
    expand_topic_name,
    normalize_namespace,
    validate_node_name,
)
from .graph import matched
from .logging import LoggingSeverity, RcutilsLogger
from .publisher import Publisher
from .qos import (
    DurabilityPolicy,
    QoSProfile,
    ReliabilityPolicy,
    as_profile,
    qos_profile_services_default,
)
from .service import Service
from .subscription import Subscription
from .timer import Timer
from .topic_endpoint_info import TopicEndpointInfo
from .type_support import ServiceType
from .waitable import _Waitable

__all__ = ["Node"]

# rcl's rcl_qos_profile_rosout_default: a late joiner gets the last 10 s of the log
_ROSOUT_QOS = QoSProfile(depth=1000, durability=DurabilityPolicy.TRANSIENT_LOCAL, lifespan=10.0)


class Node:
    """A ROS 2 node on the Cyclone DDS runtime.

    Parameters
    ----------
    node_name
        ROS 2 name; ``-r __node:=name`` in the context's arguments overrides it.
    namespace
        Namespace; ``-r __ns:=/ns`` overrides it.
    context
        Context to use; the default context if none.
    parameter_overrides
        Values that win over parameter files and ``-p`` arguments.
    enable_rosout
        Publish the node's log on ``/rosout``.
    start_parameter_services
        Offer the ``rcl_interfaces`` parameter services and publish ``/parameter_events``.
    """

    def __init__(
        self,
        node_name: str,
        *,
        namespace: str | None = None,
        context: Context | None = None,
        parameter_overrides: list[Parameter] | None = None,
        enable_rosout: bool = True,
        start_parameter_services: bool = True,
    ) -> None:
        self.context = context if context is not None else default_context()
        arguments = self.context.ros_arguments
        _check_supported(arguments)
        name, chosen_namespace = arguments.node_identity(node_name, namespace)
        self._name = validate_node_name(name)
        self._namespace = normalize_namespace(chosen_namespace)
        self._remaps = arguments.remap_rules(node_name)
        self._logger = RcutilsLogger(self.get_fully_qualified_name().lstrip("/").replace("/", "."))
        self._logger.console = arguments.stdout_logs
        level = arguments.log_level(self._logger.name)
        if level is not None:
            self._logger.set_level(LoggingSeverity[level.upper()])
        enable_rosout = enable_rosout and arguments.rosout_logs
        self._parameters: dict[str, Any] = {}
        self._descriptors: dict[str, ParameterDescriptor] = {}
        self._overrides = arguments.parameters(self.get_fully_qualified_name())
        for parameter in parameter_overrides or []:
            self._overrides[parameter.name] = parameter.value
        self._set_callbacks: list[Callable[[list[Parameter]], SetParametersResult]] = []
        self.default_callback_group = MutuallyExclusiveCallbackGroup()
        self.publishers: list[Publisher] = []
        self.subscriptions: list[Subscription] = []
        self.services: list[Service] = []
        self.clients: list[Client] = []
        self.timers: list[Timer] = []
        self._destroyed = False
        _ = self.context.participant
        self.parameter_callback_group = MutuallyExclusiveCallbackGroup()
        self._parameter_service: Any = None
        self._type_service: Any = None
        self._used_types: set[str] = set()
        self._rosout: Publisher | None = None
        self.context.register_node(self)
        if enable_rosout:
            from ..interfaces import dds_interfaces

            self._log_type = dds_interfaces.message("rcl_interfaces/msg/Log")
            self._rosout = self.create_publisher(self._log_type, "/rosout", _ROSOUT_QOS)
            self._logger.set_sink(self._to_rosout)
        # rclpy's TimeSource declares use_sim_time on every node; true follows /clock.
        from ..interfaces import builtin_interfaces

        self._clock = _Clock(builtin_interfaces.Time)
        self._clock_subscription: Subscription | None = None
        sim = self.declare_parameter("use_sim_time", False).value
        self._use_sim_time(bool(sim))
        self._set_callbacks.append(self._on_use_sim_time)
        if start_parameter_services:
            from .parameter_service import ParameterService

            self._parameter_service = ParameterService(self)
        if self.context.distro != "humble":
            from .type_description_service import TypeDescriptionService

            self._type_service = TypeDescriptionService(self)
            self._type_service.types.update(self._used_types)
        self.context.publish_graph()

    def _to_rosout(self, level: int, name: str, text: str, function: str, line: int) -> None:
        rosout = self._rosout
        if rosout is None or self._destroyed:
            return
        rosout.publish(
            self._log_type(
                stamp=self.get_clock().now().to_msg(),
                level=level,
                name=name,
                msg=text,
                file="",
                function=function,
                line=line,
            )
        )

    def _uses(self, typename: str | None) -> None:
        """Note a type an endpoint uses, for ``~/get_type_description``."""
        if typename:
            self._used_types.add(typename)
            if self._type_service is not None:
                self._type_service.types.add(typename)

    def graph_entry(self) -> tuple[str, str, list[Any], list[Any]] | None:
        """``(namespace, name, reader guids, writer guids)`` for ``ros_discovery_info``."""
        if self._destroyed:
            return None
        readers: list[Any] = []
        writers: list[Any] = []
        endpoints: list[Any] = [*self.publishers, *self.subscriptions, *self.services]
        for endpoint in [*endpoints, *self.clients]:
            r, w = endpoint.guids()
            readers.extend(r)
            writers.extend(w)
        return self._namespace, self._name, readers, writers

    # names ------------------------------------------------------------------------------
    def get_name(self) -> str:
        """Node name."""
        return self._name

    def get_namespace(self) -> str:
        """Node namespace, ``/`` for the root."""
        return self._namespace

    def get_fully_qualified_name(self) -> str:
        """``/ns/name``."""
        return self._namespace.rstrip("/") + "/" + self._name

    def resolve_name(self, name: str) -> str:
        """Fully qualified name of a topic or service as seen by this node (remaps applied)."""
        resolved = expand_topic_name(name, self._name, self._namespace)
        for match, replacement in self._remaps:
            if expand_topic_name(match, self._name, self._namespace) == resolved:
                return expand_topic_name(replacement, self._name, self._namespace)
        return resolved

    def resolve_topic_name(self, topic: str, *, only_expand: bool = False) -> str:
        """As ``rclpy.node.Node.resolve_topic_name``."""
        if only_expand:
            return expand_topic_name(topic, self._name, self._namespace)
        return self.resolve_name(topic)

    def resolve_service_name(self, service: str, *, only_expand: bool = False) -> str:
        """As ``rclpy.node.Node.resolve_service_name``."""
        return self.resolve_topic_name(service, only_expand=only_expand)

    def get_logger(self) -> RcutilsLogger:
        """Logger named after the node, called as rclpy's (one message string)."""
        return self._logger

    def get_clock(self) -> _Clock:
        """The node clock (:mod:`.clock`): ``now().to_msg()`` gives ``builtin_interfaces/Time``."""
        return self._clock

    def _use_sim_time(self, on: bool) -> None:
        """Follow ``/clock`` (best effort, depth 1, as rclpy's TimeSource) or system time."""
        if on and self._clock_subscription is None:
            from ..interfaces import dds_interfaces

            self._clock.sim_ns = 0
            self._clock_subscription = self.create_subscription(
                dds_interfaces.message("rosgraph_msgs/msg/Clock"),
                "/clock",
                self._on_clock,
                QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT),
            )
        elif not on and self._clock_subscription is not None:
            subscription, self._clock_subscription = self._clock_subscription, None
            self.destroy_subscription(subscription)
            self._clock.sim_ns = None

    def _on_clock(self, message: Any) -> None:
        if self._clock_subscription is not None:
            self._clock.sim_ns = message.clock.sec * 1_000_000_000 + message.clock.nanosec

    def _on_use_sim_time(self, parameters: list[Parameter]) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name == "use_sim_time":
                if not isinstance(parameter.value, bool):
                    reason = f"use_sim_time = {parameter.value!r}: must be true or false"
                    return SetParametersResult(successful=False, reason=reason)
                self._use_sim_time(parameter.value)
        return SetParametersResult(successful=True, reason="")

    # endpoints --------------------------------------------------------------------------
    def _check_alive(self) -> None:
        if self._destroyed:
            message = f"node {self.get_fully_qualified_name()} was destroyed"
            raise InterfaceError(message)

    def create_publisher(
        self,
        msg_type: type,
        topic: str,
        qos_profile: QoSProfile | int,
        *,
        callback_group: CallbackGroup | None = None,
    ) -> Publisher:
        """Publisher of ``msg_type`` on ``topic`` (relative names resolve in the namespace)."""
        self._check_alive()
        publisher = Publisher(self, msg_type, self.resolve_name(topic), as_profile(qos_profile))
        self.publishers.append(publisher)
        self._uses(getattr(msg_type, "__ros_typename__", None))
        self.context.publish_graph()
        return publisher

    def create_subscription(
        self,
        msg_type: type,
        topic: str,
        callback: Callable[[Any], None],
        qos_profile: QoSProfile | int,
        *,
        callback_group: CallbackGroup | None = None,
    ) -> Subscription:
        """Subscription calling ``callback(msg)`` in an executor."""
        self._check_alive()
        subscription = Subscription(
            self,
            msg_type,
            self.resolve_name(topic),
            callback,
            as_profile(qos_profile),
            callback_group or self.default_callback_group,
        )
        self.subscriptions.append(subscription)
        self._uses(getattr(msg_type, "__ros_typename__", None))
        self.context.changed()
        self.context.publish_graph()
        return subscription

    def create_service(
        self,
        srv_type: ServiceType,
        srv_name: str,
        callback: Callable[[Any, Any], Any],
        *,
        qos_profile: QoSProfile = qos_profile_services_default,
        callback_group: CallbackGroup | None = None,
    ) -> Service:
        """Service server; ``callback(request, response)`` returns the response."""
        self._check_alive()
        service = Service(
            self,
            srv_type,
            self.resolve_name(srv_name),
            callback,
            qos_profile,
            callback_group or self.default_callback_group,
        )
        self.services.append(service)
        self._uses(srv_type.name)
        self.context.changed()
        self.context.publish_graph()
        return service

    def create_client(
        self,
        srv_type: ServiceType,
        srv_name: str,
        *,
        qos_profile: QoSProfile = qos_profile_services_default,
        callback_group: CallbackGroup | None = None,
    ) -> Client:
        """Service client."""
        self._check_alive()
        client = Client(
            self,
            srv_type,
            self.resolve_name(srv_name),
            qos_profile,
            callback_group or self.default_callback_group,
        )
        self.clients.append(client)
        self._uses(srv_type.name)
        self.context.changed()
        self.context.publish_graph()
        return client

    def create_timer(
        self,
        timer_period_sec: float,
        callback: Callable[[], None],
        callback_group: CallbackGroup | None = None,
    ) -> Timer:
        """Timer calling ``callback()`` every ``timer_period_sec`` seconds."""
        self._check_alive()
        timer = Timer(timer_period_sec, callback, callback_group or self.default_callback_group)
        self.timers.append(timer)
        self.context.changed()
        return timer

    def destroy_publisher(self, publisher: Publisher) -> bool:
        """Delete ``publisher`` (its readers see the writer leave); False if not this node's."""
        if publisher not in self.publishers:
            return False
        self.publishers.remove(publisher)
        publisher.destroy()
        self.context.publish_graph()
        return True

    def destroy_subscription(self, subscription: Subscription) -> bool:
        """Delete ``subscription``; False if not this node's."""
        if subscription not in self.subscriptions:
            return False
        self.subscriptions.remove(subscription)
        subscription.destroy()
        self.context.changed()
        self.context.publish_graph()
        return True

    def destroy_service(self, service: Service) -> bool:
        """Delete ``service``; False if not this node's."""
        if service not in self.services:
            return False
        self.services.remove(service)
        service.destroy()
        self.context.changed()
        self.context.publish_graph()
        return True

    def destroy_timer(self, timer: Timer) -> None:
        """Stop and forget ``timer``."""
        timer.cancel()
        if timer in self.timers:
            self.timers.remove(timer)
        self.context.changed()

    def count_subscribers(self, topic: str) -> int:
        """Matched subscriptions of this node's publishers on ``topic``."""
        name = self.resolve_name(topic)
        return sum(p.get_subscription_count() for p in self.publishers if p.topic_name == name)

    def count_publishers(self, topic: str) -> int:
        """Matched publishers of this node's subscriptions on ``topic``."""
        name = self.resolve_name(topic)
        return sum(s.get_publisher_count() for s in self.subscriptions if s.topic_name == name)

    def get_node_names_and_namespaces(self) -> list[tuple[str, str]]:
        """``(name, namespace)`` of every node on the domain, this one included (a name
        listed twice is two nodes of that name, as ``ros2 node list`` warns)."""
        return [(name, namespace) for namespace, name, _, _ in self.context.graph_nodes()]

    def get_publishers_info_by_topic(self, topic: str) -> list[TopicEndpointInfo]:
        """The writers on ``topic``, by node, as far as a subscription of this node on it
        sees them (rclpy's call reads the whole graph; the suite asks only about its own
        inputs). A writer that no node announces is listed with an empty node name."""
        name = self.resolve_topic_name(topic)
        gids = {  # a Gid is the GUID (16 bytes), zero padded to 24 on Humble
            gid[:16]: (namespace, node)
            for namespace, node, _, writers in self.context.graph_nodes()
            for gid in writers
        }
        found = []
        for subscription in self.subscriptions:
            if subscription.topic_name != name:
                continue
            for handle in matched(subscription.reader):
                data = subscription.reader.get_matched_publication_data(handle)
                if data is None:
                    continue
                namespace, node = gids.get(data.key.bytes, ("", ""))
                found.append(TopicEndpointInfo(node, namespace, name, str(data.key)))
            break
        return found

    def waitables(self) -> list[_Waitable]:
        """Subscriptions, services and clients, for executors."""
        if self._destroyed:
            return []
        return [*self.subscriptions, *self.services, *self.clients]

    # parameters -------------------------------------------------------------------------
    def declare_parameter(
        self,
        name: str,
        value: Any = None,
        descriptor: ParameterDescriptor | None = None,
        ignore_override: bool = False,
    ) -> Parameter:
        """Declare ``name`` with default ``value``; an override from files or arguments wins.

        Raises
        ------
        ParameterError
            Already declared, or the (overridden) value has the wrong type or is out of range.
        """
        if name in self._parameters:
            message = (
                f"parameter {name!r} of {self.get_fully_qualified_name()} is already declared"
            )
            raise ParameterError(message)
        descriptor = descriptor or ParameterDescriptor()
        chosen = value
        if not ignore_override and name in self._overrides:
            chosen = self._overrides[name]
        if chosen is None:
            message = f"parameter {name!r} of {self.get_fully_qualified_name()} has no value"
            raise ParameterError(message)
        stored = check_value(name, chosen, descriptor, value if value is not None else chosen)
        self._parameters[name] = stored
        self._descriptors[name] = descriptor
        if self._parameter_service is not None:
            self._parameter_service.publish_event([Parameter(name, stored)], [])
        return Parameter(name, stored)

    def parameter_names(self) -> list[str]:
        """Names of the declared parameters, in declaration order."""
        return list(self._parameters)

    def describe_parameter(self, name: str) -> ParameterDescriptor:
        """The descriptor of the declared parameter ``name``."""
        if name not in self._descriptors:
            message = f"parameter {name!r} of {self.get_fully_qualified_name()} is not declared"
            raise ParameterError(message)
        return self._descriptors[name]

    def has_parameter(self, name: str) -> bool:
        """True if ``name`` is declared."""
        return name in self._parameters

    def get_parameter(self, name: str) -> Parameter:
        """The declared parameter ``name``."""
        if name not in self._parameters:
            message = f"parameter {name!r} of {self.get_fully_qualified_name()} is not declared"
            raise ParameterError(message)
        return Parameter(name, self._parameters[name])

    def get_parameters(self, names: list[str]) -> list[Parameter]:
        """Several declared parameters."""
        return [self.get_parameter(name) for name in names]

    def add_on_set_parameters_callback(
        self, callback: Callable[[list[Parameter]], SetParametersResult]
    ) -> None:
        """Let ``callback`` accept or refuse every later :meth:`set_parameters` call."""
        self._set_callbacks.append(callback)

    def set_parameters(self, parameters: list[Parameter]) -> list[SetParametersResult]:
        """Set declared parameters one by one; a refused one keeps its old value."""
        return [self.set_parameters_atomically([parameter]) for parameter in parameters]

    def set_parameters_atomically(self, parameters: list[Parameter]) -> SetParametersResult:
        """Set all of ``parameters`` or, if any is refused, none of them."""
        checked = []
        for parameter in parameters:
            name = parameter.name
            if name not in self._parameters:
                return SetParametersResult(False, f"parameter {name!r} is not declared")
            descriptor = self._descriptors[name]
            if descriptor.read_only:
                return SetParametersResult(False, f"parameter {name!r} is read-only")
            try:
                value = check_value(name, parameter.value, descriptor, self._parameters[name])
            except ParameterError as exc:
                return SetParametersResult(False, str(exc))
            checked.append(Parameter(name, value))
        for callback in self._set_callbacks:
            result = callback(checked)
            if not result.successful:
                return result
        for parameter in checked:
            self._parameters[parameter.name] = parameter.value
        if self._parameter_service is not None:
            self._parameter_service.publish_event([], checked)
        return SetParametersResult(True, "")

    # life cycle -------------------------------------------------------------------------
    def destroy_node(self) -> None:
        """Delete every endpoint of the node."""
        if self._destroyed:
            return
        self._destroyed = True
        for timer in self.timers:
            timer.cancel()
        endpoints: list[Any] = [*self.subscriptions, *self.services, *self.clients]
        for endpoint in [*endpoints, *self.publishers]:
            try:
                endpoint.destroy()
            except Exception as exc:  # a context shut down first already deleted them
                self._logger.debug(f"destroying {endpoint}: {exc!r}")
        self.subscriptions.clear()
        self.services.clear()
        self.clients.clear()
        self.publishers.clear()
        self.timers.clear()
        self._rosout = None
        self.context.changed()
        self.context.publish_graph()


def _check_supported(arguments: Any) -> None:
    """Refuse, in one line, the rcl arguments this runtime cannot honour."""
    if arguments.enclave not in (None, "/"):
        message = (
            f"--enclave {arguments.enclave}: the DDS runtime has no security enclaves (only /); "
            "run the node under rclpy with sros2 for one"
        )
        raise ConfigError(message)
    path = arguments.log_config_file
    if path is not None and not path.is_file():
        message = f"--log-config-file {str(path)!r} does not exist"
        raise ConfigError(message)
