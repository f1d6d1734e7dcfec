"""The ``tube-modal`` command: one verb per module, registered in :data:`VERBS`.

Laid out as ros2cli lays out its verbs: ``cli/NAME.py`` holds one
:class:`~.verb.VerbExtension` with ``add_arguments`` and ``main``; this module only builds the
parser from the table and dispatches. Verbs: ``demo`` (the main job: start the nodes, sweep,
retune, the z loop, report), ``run NODE`` (one node, as ``ros2 run``), ``sweep`` and
``retune`` (clients of a running suite), ``record``, ``play``, ``analyze`` and ``reindex``
(bags), ``model``, ``optimize`` and ``report`` (the models, no nodes), ``interfaces``, and
the z loop's ``loop``, ``scan`` and ``loop-report``, ``emulate`` (a virtual instrument), and
``dds-config`` (the DDS configuration of one network interface, to reach other hosts) and
``security init`` (SROS2 enclaves and permissions for the suite).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from ..errors import TubeModalError
from .verb import VerbExtension

__all__ = ["VERBS", "main"]

VERBS = {
    "model": "model:ModelVerb",
    "optimize": "optimize:OptimizeVerb",
    "report": "report:ReportVerb",
    "demo": "demo:DemoVerb",
    "run": "run:RunVerb",
    "sweep": "sweep:SweepVerb",
    "retune": "retune:RetuneVerb",
    "record": "record:RecordVerb",
    "play": "play:PlayVerb",
    "analyze": "analyze:AnalyzeVerb",
    "reindex": "reindex:ReindexVerb",
    "interfaces": "interfaces:InterfacesVerb",
    "loop": "loop:LoopVerb",
    "scan": "scan:ScanVerb",
    "loop-report": "loop_report:LoopReportVerb",
    "emulate": "emulate:EmulateVerb",
    "dds-config": "dds_config:DdsConfigVerb",
    "security": "security:SecurityVerb",
}
"""Verb name -> ``module:class`` in this package, in the order ``--help`` lists them."""


def verb(name: str) -> VerbExtension:
    """The verb ``name`` of :data:`VERBS`."""
    module, _, cls = VERBS[name].partition(":")
    instance: VerbExtension = getattr(importlib.import_module(f"{__name__}.{module}"), cls)()
    return instance


def _parser() -> tuple[argparse.ArgumentParser, dict[str, VerbExtension]]:
    parser = argparse.ArgumentParser(
        prog="tube-modal",
        description="Model, simulate, identify and tune a sectioned piezoelectric tube scanner.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    verbs = {}
    for name in VERBS:
        extension = verbs[name] = verb(name)
        sub = commands.add_parser(name, help=extension.help)
        extension.add_arguments(sub)
        if extension.epilog:
            sub.epilog = extension.epilog
    return parser, verbs


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``tube-modal``; returns the process exit code."""
    import warnings

    # Many small matrix products in node callbacks: one BLAS thread each is faster than a
    # pool contending with the other nodes for the cores. Set before numpy loads.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from ..physics.scanner import ThinShellWarning
    from ..runtime.memory import keep_freed_blocks

    keep_freed_blocks()  # the command owns its process: streamed blocks reuse freed memory

    warnings.filterwarnings("ignore", category=ThinShellWarning)  # reported as a note
    parser, verbs = _parser()
    items = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--ros-args" in items:
        cut = items.index("--ros-args")
        items, extra = items[:cut], items[cut:]
    args = parser.parse_args(items)
    args.ros_args = extra
    try:
        return verbs[args.command].main(args=args)
    except TubeModalError as exc:
        print(f"tube-modal {args.command}: error: {exc}", file=sys.stderr)
        return 2
