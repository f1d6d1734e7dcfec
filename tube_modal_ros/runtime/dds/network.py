"""The one network interface the suite's DDS traffic uses when it leaves the host.

By default the DDS runtime stays on loopback (:data:`.context.LOOPBACK_CONFIG`). To reach
nodes on another machine it is told an interface, by name (``eth0``) or by one of its
addresses (``10.0.0.2``): ``TUBE_MODAL_DDS_INTERFACE`` (``tube-modal run --interface``) for
this runtime, and the file ``tube-modal dds-config --interface`` writes for rmw_cyclonedds
(``CYCLONEDDS_URI``) and the ``ros2`` tools. Both are the same Cyclone DDS configuration:
that interface only, multicast on for discovery and data. An interface this host does not
have is an error naming it and the interfaces there are, never a silent fall back to
loopback or to whichever interface Cyclone would pick.
"""

from __future__ import annotations

import ipaddress
import socket
from collections.abc import Mapping
from xml.sax.saxutils import quoteattr

from ...errors import ConfigError

__all__ = ["INTERFACE_ENV", "interface_config", "local_interfaces", "resolve_interface"]

INTERFACE_ENV = "TUBE_MODAL_DDS_INTERFACE"

_CONFIG = """<?xml version="1.0" encoding="UTF-8" ?>
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces><NetworkInterface {attribute}={value} multicast="true"/></Interfaces>
      <AllowMulticast>true</AllowMulticast>
      <MaxMessageSize>65000B</MaxMessageSize>
      <FragmentSize>63000B</FragmentSize>
    </General>
    <Discovery>
      <ParticipantIndex>none</ParticipantIndex>
    </Discovery>
    <Internal>
      <SocketReceiveBufferSize min="default" max="4MiB"/>
      <Watermarks><WhcHigh>{whc_high}</WhcHigh></Watermarks>
    </Internal>
  </Domain>
</CycloneDDS>
"""


def local_interfaces() -> list[str]:
    """Names of this host's network interfaces (of this network namespace)."""
    return sorted(name for _, name in socket.if_nameindex())


def _is_local_address(address: str) -> bool:
    family = socket.AF_INET6 if ":" in address else socket.AF_INET
    with socket.socket(family, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind((address, 0))
        except OSError:
            return False
    return True


def resolve_interface(value: str) -> tuple[str, str]:
    """``("name", NAME)`` or ``("address", ADDRESS)`` of an interface of this host.

    :raises ConfigError: ``value`` is neither the name of an interface here nor an address
        one of them has.
    """
    text = value.strip()
    names = local_interfaces()
    if text in names:
        return "name", text
    try:
        address = str(ipaddress.ip_address(text))
    except ValueError:
        address = ""
    if address and _is_local_address(address):
        return "address", address
    what = "address" if address else "interface"
    message = (
        f"network {what} {value!r} is not on this host; its interfaces: {', '.join(names)} "
        f"(give one of them, or an address one of them has, to --interface or {INTERFACE_ENV})"
    )
    raise ConfigError(message)


def interface_config(value: str, environ: Mapping[str, str] | None = None) -> str:
    """The Cyclone DDS configuration of interface ``value`` (checked: :func:`resolve_interface`).

    ``TUBE_MODAL_WHC_HIGH`` of ``environ`` sets the writers' high-water mark as on loopback.
    """
    attribute, resolved = resolve_interface(value)
    whc_high = (environ or {}).get("TUBE_MODAL_WHC_HIGH", "8MB")
    return _CONFIG.format(attribute=attribute, value=quoteattr(resolved), whc_high=whc_high)
