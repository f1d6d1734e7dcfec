"""What several verbs share: the scanner of a parameter file, the domain of a client, a
sweep's progress bar, a node run with parameter overrides."""

from __future__ import annotations

import argparse
import os
import sys


def load_scanner(params_file: str | None):  # type: ignore[no-untyped-def]
    import warnings

    from ..config import default_config
    from ..physics.scanner import Scanner, ThinShellWarning

    path = params_file or str(default_config("pt130"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ThinShellWarning)
        scanner = Scanner.from_file(path)
    notes = [str(w.message) for w in caught if issubclass(w.category, ThinShellWarning)]
    return scanner, path, notes


def domain_of(args: argparse.Namespace) -> int:
    if args.domain_id is not None:
        return int(args.domain_id)
    return int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)


def show_progress(message: object) -> None:
    state = getattr(message, "state", 0)
    progress = float(getattr(message, "progress", 0.0))
    bar = "#" * int(30 * progress)
    end = "\n" if state in (2, 3, 4) else ""
    label = {1: "running", 2: "done", 3: "FAILED", 4: "aborted"}.get(state, "")
    sys.stderr.write(
        f"\rsweep {getattr(message, 'sweep_id', 0)} [{bar:<30}] {progress:6.1%} {label}{end}"
    )
    sys.stderr.flush()


def node_with(name: str, args: argparse.Namespace, parameters: dict[str, str]) -> int:
    """Run node ``name`` in the namespace and domain of ``args`` with ``-p`` overrides."""
    from ..suite import node_main, ros_arguments

    if args.domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    extra = [item for key, value in parameters.items() for item in ("-p", f"{key}:={value}")]
    return node_main(name)(ros_arguments(None, args.namespace) + extra)


def add_client_arguments(parser: argparse.ArgumentParser) -> None:
    """What the clients of a running suite (``sweep``, ``retune``) take."""
    parser.add_argument("--namespace", default="tube", help="suite namespace (tube)")
    parser.add_argument("--domain-id", type=int, help="DDS domain (default: ROS_DOMAIN_ID)")
    parser.add_argument("--duration", type=float, default=0.0, help="sweep length in s")
    parser.add_argument("--json", action="store_true", help="machine-readable output")
