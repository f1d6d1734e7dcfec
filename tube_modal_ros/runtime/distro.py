"""Which ROS 2 distribution's wire conventions the Cyclone DDS runtime follows.

``TUBE_MODAL_ROS_DISTRO`` chooses (``humble``, ``iron``, ``jazzy``, ``kilted``, ``rolling``);
without it the distribution that ``ROS_DISTRO`` names, else Humble. The choice fixes the
``Gid`` layout of ``ros_discovery_info`` (24 bytes on Humble, 16 from Iron on) and which
discovery variables rmw_cyclonedds_cpp reads (``ROS_LOCALHOST_ONLY`` on Humble;
``ROS_AUTOMATIC_DISCOVERY_RANGE`` and ``ROS_STATIC_PEERS`` from Iron on).
"""

from __future__ import annotations

import os

from ..errors import ConfigError

__all__ = ["DISTROS", "gid_size", "ros_distro"]

DISTROS = ("humble", "iron", "jazzy", "kilted", "rolling")


def ros_distro() -> str:
    """The distribution name in force (see the module text)."""
    for variable in ("TUBE_MODAL_ROS_DISTRO", "ROS_DISTRO"):
        text = os.environ.get(variable, "").strip().lower()
        if not text:
            continue
        if text not in DISTROS:
            if variable == "ROS_DISTRO":
                continue  # an unknown distribution of the user's own tree: keep the default
            message = f"{variable}={text!r} is not one of {', '.join(DISTROS)}"
            raise ConfigError(message)
        return text
    return "humble"


def gid_size(distro: str | None = None) -> int:
    """Bytes in ``rmw_dds_common/msg/Gid.data`` for ``distro``."""
    return 24 if (distro or ros_distro()) == "humble" else 16
