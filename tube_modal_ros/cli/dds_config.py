"""``tube-modal dds-config --interface IF``: the Cyclone DDS configuration for another host's
reach, for rmw_cyclonedds (``CYCLONEDDS_URI``), the ``ros2`` tools and this runtime alike."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .verb import VerbExtension


class DdsConfigVerb(VerbExtension):
    """write the Cyclone DDS configuration of one network interface"""

    name = "dds-config"
    help = "write the Cyclone DDS configuration of one network interface (CYCLONEDDS_URI)"
    epilog = (
        "Then: export CYCLONEDDS_URI=file://$PWD/FILE on every process of this host (rclpy "
        "nodes, ros2 tools, tube-modal). The interface must be on this host."
    )

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument(
            "--interface",
            required=True,
            help="network interface name (eth0) or one of its addresses (10.0.0.2)",
        )
        parser.add_argument("--output", "-o", help="file to write (default: standard output)")

    def main(self, *, args: argparse.Namespace) -> int:
        from ..runtime.dds.network import interface_config

        text = interface_config(args.interface, os.environ)
        if not args.output:
            sys.stdout.write(text)
            return 0
        path = Path(args.output)
        temporary = path.with_name(path.name + ".tmp")
        temporary.write_text(text)
        temporary.replace(path)
        print(f"export CYCLONEDDS_URI=file://{path.resolve()}")
        return 0
