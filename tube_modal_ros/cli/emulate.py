"""``tube-modal emulate nidaqmx``: a virtual NI device that is the bench, served over NI's
gRPC Device Server protocol until SIGINT or SIGTERM."""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from ..errors import ConfigError
from .verb import VerbExtension


class EmulateVerb(VerbExtension):
    """serve a virtual instrument that is the bench"""

    name = "emulate"
    help = "serve a virtual instrument that is the bench (nidaqmx)"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("kind", choices=["nidaqmx"], help="the instrument to emulate")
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
            help="virtual: time advances as AI is read; wall: real time",
        )

    def main(self, *, args: argparse.Namespace) -> int:
        return _emulate(args)


def _emulate(args: argparse.Namespace) -> int:
    from ..config import default_config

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
    stop = threading.Event()
    previous = {
        s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)
    }
    print(f"nidaqmx gRPC device server on {host}:{port}", flush=True)
    try:
        while not stop.wait(0.2):
            pass
    finally:
        server.stop(1.0).wait()
        for number, handler in previous.items():
            signal.signal(number, handler)
    sys.stdout.flush()
    return 0
