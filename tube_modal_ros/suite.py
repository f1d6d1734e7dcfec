"""Starting the node suite and talking to it: in one process, or one process per node.

:class:`Suite` runs the five nodes (``amplifier``, ``plant_sim``, ``sensor``,
``frf_identifier``, ``gain_optimizer``) either in this process on a multi-threaded executor
spinning in a background thread, or as ``tube-modal run NODE`` child processes on the same
DDS domain. :class:`SuiteClient` is a small client node with the calls a user makes: a
sweep with progress, a retune, an optimisation.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .errors import InterfaceError
from .identification.frf import FrequencyResponse
from .messages.convert import frequency_response_from_msg
from .nodes import GRAPH, REGISTRY
from .runtime import api
from .runtime.interfaces import msg, srv

__all__ = ["NODES", "RUNNABLE", "Suite", "SuiteClient", "node_main"]

NODES = {name: (REGISTRY[name].path, REGISTRY[name].cls) for name in GRAPH}
RUNNABLE = {name: (entry.path, entry.cls) for name, entry in REGISTRY.items()}


def node_main(name: str) -> Callable[[list[str] | None], int]:
    """The ``main(args)`` of node ``name``."""
    if name not in RUNNABLE:
        message = f"unknown node {name!r}; nodes: {', '.join(RUNNABLE)}"
        raise InterfaceError(message)
    module = importlib.import_module(RUNNABLE[name][0])
    return module.main  # type: ignore[no-any-return]


def ros_arguments(params_file: str | Path | None, namespace: str | None) -> list[str]:
    """``--ros-args`` for a parameter file and a namespace."""
    args = ["--ros-args"]
    if params_file:
        args += ["--params-file", str(params_file)]
    if namespace:
        args += ["-r", f"__ns:={namespace}"]
    return args


def run_command(name: str, params_file: str | Path, namespace: str, *ros_args: str) -> list[str]:
    """The ``tube-modal run`` command line of node ``name`` (with ``--ros-args`` if given)."""
    command = [
        sys.executable,
        "-m",
        "tube_modal_ros.cli",
        "run",
        name,
        "--params-file",
        str(params_file),
        "--namespace",
        namespace,
    ]
    return [*command, "--ros-args", *ros_args] if ros_args else command


class _Spinner:
    """An executor spinning in a background thread until closed."""

    def __init__(self, context: Any, threads: int = 4) -> None:
        self.executor = api.MultiThreadedExecutor(threads, context=context)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="suite-spin")

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.executor.shutdown()


class Suite:
    """The five nodes, in this process or in child processes.

    Parameters
    ----------
    params_file
        ROS 2 parameter file for every node.
    namespace
        Namespace of every node.
    domain_id
        DDS domain.
    processes
        One ``tube-modal run`` child process per node instead of this process.
    record
        Also run a ``bag_recorder`` writing one bag per sweep into this folder.
    zloop
        Also run the ``z_controller`` (its bench from the same parameter file).
    scan_root
        The folder the ``z_controller`` may write scan images under (``scan.out_root``;
        default its working directory).
    instrument, instrument_address
        ``simulated`` (the default), or a real instrument (``nidaqmx``) at that address
        for the ``amplifier`` and the ``sensor``; ``plant_sim`` then does not run.
    """

    def __init__(
        self,
        params_file: str | Path,
        *,
        namespace: str = "tube",
        domain_id: int = 0,
        processes: bool = False,
        record: str | Path | None = None,
        zloop: bool = False,
        scan_root: str | Path | None = None,
        instrument: str = "simulated",
        instrument_address: str = "",
    ) -> None:
        self.instrument = instrument
        self.instrument_address = instrument_address
        self.params_file = str(params_file)
        self.zloop = zloop
        self.scan_root = None if scan_root is None else Path(scan_root).resolve()
        self.namespace = namespace
        self.domain_id = domain_id
        self.processes = processes
        self.record = None if record is None else Path(record)
        self.children: list[subprocess.Popen[bytes]] = []
        self.nodes: dict[str, Any] = {}
        self.context: Any = None
        self._spinner: _Spinner | None = None

    def _recording(self) -> list[str]:
        if self.record is None:
            return []
        return ["-p", f"bag.path:={self.record}", "-p", "bag.per_sweep:=true"]

    def _bench(self) -> list[str]:
        if not self.zloop:
            return []
        root = [] if self.scan_root is None else ["-p", f"scan.out_root:={self.scan_root}"]
        return ["-p", f"bench.params_file:={self.params_file}", *root]

    def _instrument(self) -> list[str]:
        if self.instrument == "simulated":
            return []
        return [
            "-p",
            f"instrument.kind:={self.instrument}",
            "-p",
            f"instrument.address:={self.instrument_address}",
        ]

    def start(self) -> Suite:
        """Start every node."""
        chosen = dict(NODES)
        if self.instrument != "simulated":
            del chosen["plant_sim"]  # the tube is real
        if self.record is not None:
            chosen["bag_recorder"] = RUNNABLE["bag_recorder"]
        if self.zloop:
            chosen["z_controller"] = RUNNABLE["z_controller"]
        if self.processes:
            env = {"OPENBLAS_NUM_THREADS": "1", **os.environ, "ROS_DOMAIN_ID": str(self.domain_id)}
            for name in chosen:
                extra = self._recording() if name == "bag_recorder" else []
                extra = self._bench() if name == "z_controller" else extra
                extra = self._instrument() if name in ("amplifier", "sensor") else extra
                command = run_command(name, self.params_file, self.namespace, *extra)
                self.children.append(subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL))
            return self
        self.context = api.Context()
        self.context.init(
            ros_arguments(self.params_file, None)
            + self._recording()
            + self._bench()
            + self._instrument(),
            domain_id=self.domain_id,
        )
        for name, (module, cls) in chosen.items():
            node_class = getattr(importlib.import_module(module), cls)
            self.nodes[name] = node_class(context=self.context, namespace=self.namespace)
        self._spinner = _Spinner(self.context)
        for node in self.nodes.values():
            self._spinner.executor.add_node(node)
        self._spinner.start()
        return self

    def close(self) -> None:
        """Stop every node (children get SIGTERM, then SIGKILL after 10 s)."""
        if self._spinner is not None:
            self._spinner.close()
        for node in self.nodes.values():
            node.destroy_node()
        if self.context is not None:
            self.context.shutdown()
        for child in self.children:
            child.terminate()
        for child in self.children:
            try:
                child.wait(timeout=10)
            except subprocess.TimeoutExpired:
                child.kill()

    def __enter__(self) -> Suite:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


class SuiteClient:
    """A client node for sweeps, retunes and optimisations, spinning in the background."""

    def __init__(
        self, *, namespace: str = "tube", domain_id: int = 0, context: Any = None
    ) -> None:
        self._own = context is None
        if context is None:
            context = api.Context()
            context.init([], domain_id=domain_id)
        self.context = context
        self.node = api.Node("tube_modal_client", namespace=namespace, context=context)
        self._lock = threading.Condition()
        self.responses: dict[int, Any] = {}
        self.statuses: dict[int, Any] = {}
        self.gains: list[Any] = []  # every section_gains message, the latest last
        self.on_progress: Callable[[Any], None] | None = None
        group = api.ReentrantCallbackGroup()
        self.node.create_subscription(
            msg.FrequencyResponse,
            "frequency_response",
            self._response,
            api.LATCHED,
            callback_group=group,
        )
        self.node.create_subscription(
            msg.SweepStatus, "sweep_status", self._status, 50, callback_group=group
        )
        self.node.create_subscription(
            msg.SectionGains, "section_gains", self.gains.append, api.LATCHED, callback_group=group
        )
        self.clients = {
            "run_sweep": self.node.create_client(srv.RunSweep, "run_sweep", callback_group=group),
            "retune": self.node.create_client(srv.Retune, "retune", callback_group=group),
            "optimize_gains": self.node.create_client(
                srv.OptimizeGains, "optimize_gains", callback_group=group
            ),
            "set_gains": self.node.create_client(srv.SetGains, "set_gains", callback_group=group),
            "design_z_loop": self.node.create_client(
                srv.DesignZLoop, "design_z_loop", callback_group=group
            ),
            "run_scan": self.node.create_client(srv.RunScan, "run_scan", callback_group=group),
            "abort_scan": self.node.create_client(
                srv.AbortScan, "abort_scan", callback_group=group
            ),
        }
        self.scans: dict[int, Any] = {}
        self.node.create_subscription(
            msg.ScanStatus, "scan_status", self._scan_status, 50, callback_group=group
        )
        self._spinner = _Spinner(context, threads=2)
        self._spinner.executor.add_node(self.node)
        self._spinner.start()

    def _response(self, message: Any) -> None:
        with self._lock:
            self.responses[message.sweep_id] = message
            self._lock.notify_all()

    def _scan_status(self, message: Any) -> None:
        with self._lock:
            self.scans[message.scan_id] = message
            self._lock.notify_all()

    def scan(self, request: Any, timeout_sec: float = 600.0) -> Any:
        """Start a scan and wait for its last status (DONE, FAILED or CANCELLED)."""
        reply = self.call("run_scan", request, 30.0)
        if not reply.success:
            message = f"run_scan refused: {reply.message}"
            raise InterfaceError(message)
        deadline = time.monotonic() + timeout_sec
        with self._lock:
            while True:
                status = self.scans.get(reply.scan_id)
                if status is not None and status.state in (2, 3, 4):
                    return status
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    message = f"scan {reply.scan_id} did not end within {timeout_sec} s"
                    raise InterfaceError(message)
                self._lock.wait(min(remaining, 0.5))

    def _status(self, message: Any) -> None:
        with self._lock:
            self.statuses[message.sweep_id] = message
            self._lock.notify_all()
        if self.on_progress is not None:
            self.on_progress(message)

    def call(self, name: str, request: Any, timeout_sec: float) -> Any:
        """Call one of the suite's services, waiting for it to appear first."""
        client = self.clients[name]
        if not client.wait_for_service(timeout_sec=min(timeout_sec, 30.0)):
            message = f"service {client.srv_name} is not available"
            raise InterfaceError(message)
        from .nodes.common import wait_for

        return wait_for(client.call_async(request), timeout_sec, name)

    def sweep(
        self, *, per_section: bool = True, duration_s: float = 0.0, timeout_sec: float = 300.0
    ) -> tuple[int, FrequencyResponse]:
        """Run a sweep and wait for its estimate."""
        reply = self.call(
            "run_sweep", srv.RunSweep.Request(per_section=per_section, duration_s=duration_s), 30.0
        )
        if not reply.success:
            message = f"run_sweep refused: {reply.message}"
            raise InterfaceError(message)
        sweep = reply.sweep_id
        deadline = time.monotonic() + timeout_sec
        with self._lock:
            while sweep not in self.responses:
                state = self.statuses.get(sweep)
                if state is not None and state.state in (
                    msg.SweepStatus.FAILED,
                    msg.SweepStatus.ABORTED,
                ):
                    message = f"sweep {sweep} failed: {state.message}"
                    raise InterfaceError(message)
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    message = f"sweep {sweep} gave no result within {timeout_sec} s"
                    raise InterfaceError(message)
                self._lock.wait(min(remaining, 0.5))
            return sweep, frequency_response_from_msg(self.responses[sweep])

    def close(self) -> None:
        """Stop the client (and its context if it made one)."""
        self._spinner.close()
        self.node.destroy_node()
        if self._own:
            self.context.shutdown()
