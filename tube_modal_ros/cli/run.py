"""``tube-modal run NODE``: one node, as ``ros2 run tube_modal_ros NODE``."""

from __future__ import annotations

import argparse
import os

from .verb import VerbExtension


class RunVerb(VerbExtension):
    """run one node (as ros2 run tube_modal_ros NODE)"""

    name = "run"
    help = "run one node (as ros2 run tube_modal_ros NODE)"
    epilog = "Anything from --ros-args on is passed to the node as ROS 2 arguments."

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("node", choices=list(RUNNABLE_NODES))
        parser.add_argument("--params-file", help="ROS 2 parameter file (default: pt130)")
        parser.add_argument("--namespace", default="tube", help="node namespace (default: tube)")
        parser.add_argument("--domain-id", type=int, help="DDS domain (default: ROS_DOMAIN_ID)")
        parser.add_argument(
            "--interface",
            help="network interface (name or address) to reach other hosts on, multicast on "
            "(default: TUBE_MODAL_DDS_INTERFACE, else loopback only)",
        )

    def main(self, *, args: argparse.Namespace) -> int:
        return _run(args)


RUNNABLE_NODES = (
    "amplifier",
    "plant_sim",
    "sensor",
    "frf_identifier",
    "gain_optimizer",
    "bag_recorder",
    "z_controller",
)


def _run(args: argparse.Namespace) -> int:
    from ..config import default_config
    from ..suite import node_main, ros_arguments

    main_of = node_main(args.node)
    if args.domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    if args.interface:
        from ..runtime.dds.network import INTERFACE_ENV, resolve_interface

        resolve_interface(args.interface)
        os.environ[INTERFACE_ENV] = args.interface
    params = args.params_file or str(default_config("pt130"))
    return main_of(ros_arguments(params, args.namespace) + list(args.ros_args or []))
