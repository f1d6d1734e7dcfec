"""``tube-modal emulate nidaqmx|redpitaya``: a virtual instrument that is the bench, served
until SIGINT or SIGTERM: an NI device over NI's gRPC Device Server protocol, or a rack of Red
Pitaya boards over their SCPI server's protocol (one port per board)."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Callable

from ..errors import ConfigError
from .verb import VerbExtension


class EmulateVerb(VerbExtension):
    """serve a virtual instrument that is the bench"""

    name = "emulate"
    help = "serve a virtual instrument that is the bench (nidaqmx, redpitaya)"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument(
            "kind", choices=["nidaqmx", "redpitaya"], help="the instrument to emulate"
        )
        parser.add_argument(
            "--params-file", help="parameter file whose bench it is (default: pt130)"
        )
        parser.add_argument(
            "--address", default="127.0.0.1:0", help="host:port to bind (127.0.0.1:0)"
        )
        parser.add_argument(
            "--clock",
            choices=["virtual", "wall"],
            default="virtual",
            help="nidaqmx: virtual (time advances as AI is read) or wall (real time)",
        )
        parser.add_argument(
            "--boards",
            type=int,
            choices=[1, 2, 3],
            default=3,
            help="redpitaya: boards in the rack (3: five sections and the loopback)",
        )

    def main(self, *, args: argparse.Namespace) -> int:
        return _emulate(args)


def _emulate(args: argparse.Namespace) -> int:
    from ..config import default_config

    if args.kind == "redpitaya":
        return _emulate_redpitaya(args, args.params_file or str(default_config("pt130")))

    try:
        from ..instruments.nidaqmx_server import serve
        from ..instruments.virtual_nidaqmx import VirtualDaq
    except ImportError as exc:
        message = f"the virtual NI device needs nidaqmx[grpc] ({exc}): pip install 'nidaqmx[grpc]'"
        raise ConfigError(message) from None
    path = args.params_file or str(default_config("pt130"))
    daq = VirtualDaq.for_parameters(path, clock=args.clock)
    host = args.address.rpartition(":")[0] or "127.0.0.1"
    try:
        server, port, _ = serve(daq, args.address)
    except (OSError, RuntimeError) as exc:
        message = f"cannot serve on {args.address!r}: {exc}"
        raise ConfigError(message) from None
    print(f"nidaqmx gRPC device server on {host}:{port}", flush=True)
    _serve_until_signal(lambda: server.stop(1.0).wait())
    return 0


def _serve_until_signal(close: Callable[[], None]) -> None:
    """Wait for SIGINT or SIGTERM, then ``close``."""
    stop = threading.Event()
    previous = {
        s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        while not stop.wait(0.2):
            pass
    finally:
        close()
        for number, handler in previous.items():
            signal.signal(number, signal.SIG_DFL if handler is None else handler)
    sys.stdout.flush()


def _emulate_redpitaya(args: argparse.Namespace, path: str) -> int:
    from ..instruments.redpitaya_scpi import serve_rack

    try:
        server = serve_rack(path, boards=args.boards, address=args.address)
    except (OSError, ValueError) as exc:
        message = f"cannot serve the virtual Red Pitaya rack on {args.address!r}: {exc}"
        raise ConfigError(message) from None
    print(f"Red Pitaya SCPI on {', '.join(server.addresses)}", flush=True)
    _serve_until_signal(server.close)
    return 0
