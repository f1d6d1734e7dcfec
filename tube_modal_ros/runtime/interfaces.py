"""Message and service classes of tube_modal_ros and the standard packages it uses.

Under ROS 2 (rclpy runtime) these are the rosidl-generated classes. Otherwise they are
Cyclone DDS classes built at import from the package's ``msg/`` and ``srv/`` files
(:mod:`tube_modal_ros.runtime.dds.type_support`), with ``std_msgs``, ``builtin_interfaces`` and
``diagnostic_msgs`` from rosbags' definitions. ``sensor_msgs`` (``Image``) is ``None`` under
a ROS 2 without that package. Both construct from keywords with defaults::

    from tube_modal_ros.runtime.interfaces import msg, srv
    block = msg.SignalBlock(channels=5, sample_rate=1e6, data=[...])
    request = srv.SetGains.Request(gains=[1.0] * 5)
    goal = action.Retune.Goal(suppress_modes=[2])
"""

from __future__ import annotations

import importlib
from types import SimpleNamespace
from typing import Any

from .definitions import PACKAGE, load_definitions
from .selection import runtime_name
from .type_description import TypeDescriptions

__all__ = [
    "RUNTIME",
    "action",
    "builtin_interfaces",
    "dds_interfaces",
    "definitions",
    "diagnostic_msgs",
    "lifecycle_msgs",
    "msg",
    "sensor_msgs",
    "srv",
    "std_msgs",
    "type_descriptions",
]

RUNTIME = runtime_name()
definitions = load_definitions()
type_descriptions = TypeDescriptions(definitions)

_STANDARD = {
    "std_msgs": ["Header", "String", "Float64", "Float64MultiArray", "Empty"],
    "builtin_interfaces": ["Time", "Duration"],
    "diagnostic_msgs": ["DiagnosticArray", "DiagnosticStatus", "KeyValue"],
}


def _namespace(items: dict[str, Any]) -> SimpleNamespace:
    return SimpleNamespace(**items)


if RUNTIME == "rclpy":  # pragma: no cover - needs a ROS 2 installation
    dds_interfaces: Any = None
    _msg = importlib.import_module(f"{PACKAGE}.msg")
    _srv = importlib.import_module(f"{PACKAGE}.srv")
    msg = _namespace(
        {n.rsplit("/", 1)[1]: getattr(_msg, n.rsplit("/", 1)[1]) for n in definitions.messages}
    )
    srv = _namespace(
        {n.rsplit("/", 1)[1]: getattr(_srv, n.rsplit("/", 1)[1]) for n in definitions.services}
    )
    _action = importlib.import_module(f"{PACKAGE}.action")
    action = _namespace(
        {n.rsplit("/", 1)[1]: getattr(_action, n.rsplit("/", 1)[1]) for n in definitions.actions}
    )
    std_msgs, builtin_interfaces, diagnostic_msgs = (
        _namespace({name: getattr(importlib.import_module(f"{pkg}.msg"), name) for name in names})
        for pkg, names in _STANDARD.items()
    )
    lifecycle_msgs = _namespace(
        {
            "TransitionEvent": importlib.import_module("lifecycle_msgs.msg").TransitionEvent,
            "GetState": importlib.import_module("lifecycle_msgs.srv").GetState,
        }
    )
    try:
        sensor_msgs: Any = _namespace({"Image": importlib.import_module("sensor_msgs.msg").Image})
    except ImportError:
        sensor_msgs = None
else:
    from .dds.type_support import DdsInterfaces

    dds_interfaces = DdsInterfaces(definitions)
    msg = _namespace({n.rsplit("/", 1)[1]: c for n, c in dds_interfaces.messages.items()})
    srv = _namespace({n.rsplit("/", 1)[1]: s for n, s in dds_interfaces.services.items()})
    action = _namespace({n.rsplit("/", 1)[1]: a for n, a in dds_interfaces.actions.items()})
    std_msgs, builtin_interfaces, diagnostic_msgs = (
        _namespace({name: dds_interfaces.message(f"{pkg}/msg/{name}") for name in names})
        for pkg, names in _STANDARD.items()
    )
    sensor_msgs = _namespace({"Image": dds_interfaces.message("sensor_msgs/msg/Image")})
    lifecycle_msgs = _namespace(
        {
            "TransitionEvent": dds_interfaces.message("lifecycle_msgs/msg/TransitionEvent"),
            "GetState": dds_interfaces.service("lifecycle_msgs/srv/GetState"),
        }
    )
