"""A real ROS 2 (rclpy, rmw_cyclonedds_cpp, ros2cli) for the tests of this folder: helpers.

The ``ros2`` fixture (``conftest.py``) finds or extracts the ROS 2 tree and builds this
package against it (``tools/ros2_tree.py``), once per distribution and session.
``TUBE_MODAL_ROS2_DISTROS`` names the distributions (comma separated; default
``humble,jazzy``).
Where no tree is available the tests skip with the reason; ``TUBE_MODAL_REQUIRE_ROS2=1``
(set by CI) makes that a failure instead.

Every process of a test (``ros2`` tools, rclpy nodes, DDS-runtime nodes) gets the one
discovery setting the README names, and no ``CYCLONEDDS_URI``.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))

from ros2_tree import Ros2Tree, Ros2UnavailableError, ros2_tree  # noqa: E402

DISTROS = [d.strip() for d in os.environ.get("TUBE_MODAL_ROS2_DISTROS", "humble,jazzy").split(",")]
DISCOVERY = {"humble": {"ROS_LOCALHOST_ONLY": "1"}}
_trees: dict[str, Ros2Tree | str] = {}


def discovery_env(distro: str) -> dict[str, str]:
    """The one discovery setting both sides need, as the README gives it."""
    return DISCOVERY.get(distro, {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})


def tree(distro: str) -> Ros2Tree:
    if distro not in _trees:
        try:
            _trees[distro] = ros2_tree(distro)
        except Ros2UnavailableError as exc:
            _trees[distro] = str(exc)
    found = _trees[distro]
    if isinstance(found, str):
        if os.environ.get("TUBE_MODAL_REQUIRE_ROS2") == "1":
            pytest.fail(f"ROS 2 {distro} required (TUBE_MODAL_REQUIRE_ROS2=1): {found}")
        pytest.skip(f"no ROS 2 {distro}: {found}")
    return found


class Ros2Session:
    """Processes of one test on one private domain, all with the tree's environment."""

    def __init__(self, tree: Ros2Tree, domain_id: int) -> None:
        self.tree = tree
        self.distro = tree.distro
        self.domain_id = domain_id
        self.env = {
            **tree.env,
            **discovery_env(tree.distro),
            "ROS_DOMAIN_ID": str(domain_id),
            "OPENBLAS_NUM_THREADS": "1",
        }
        self.children: list[tuple[list[str], subprocess.Popen[str]]] = []
        self.outputs: list[str] = []

    def environment(self, runtime: str = "rclpy", **extra: str) -> dict[str, str]:
        """The environment for a process on ``runtime`` (``rclpy`` or ``dds``)."""
        return {**self.env, "TUBE_MODAL_RUNTIME": runtime, **extra}

    def spawn(self, command: str | list[str], runtime: str = "rclpy", **extra: str) -> Any:
        """Start a long-running command (a node, ``ros2 topic echo``) in the background."""
        argv = ["bash", "-c", command] if isinstance(command, str) else command
        child = subprocess.Popen(
            argv,
            cwd=ROOT,
            env=self.environment(runtime, **extra),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        self.children.append((argv, child))
        return child

    def run(
        self, command: str, timeout: float = 60.0, runtime: str = "rclpy"
    ) -> subprocess.CompletedProcess[str]:
        """Run a shell command to its end; output (stdout and stderr) in ``stdout``.

        Every output is kept in :attr:`outputs`, so a test can check what the tools printed.
        """
        done = subprocess.run(
            ["bash", "-c", command],
            cwd=ROOT,
            env=self.environment(runtime),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            timeout=timeout,
            check=False,
        )
        self.outputs.append(done.stdout)
        return done

    def until(self, command: str, pattern: str, timeout: float = 60.0) -> str:
        """Run ``command`` until its output matches ``pattern`` (discovery takes a moment)."""
        deadline = time.monotonic() + timeout
        out = ""
        while time.monotonic() < deadline:
            done = self.run(command, timeout=max(5.0, deadline - time.monotonic()))
            out = done.stdout
            if done.returncode == 0 and re.search(pattern, out, re.MULTILINE):
                return out
            self.check_alive()
            time.sleep(0.5)
        message = f"{command!r} never matched {pattern!r} in {timeout} s; last output:\n{out}"
        raise AssertionError(message)

    def check_alive(self) -> None:
        """Fail if a spawned node exited."""
        for argv, child in self.children:
            if child.poll() is not None and "echo" not in " ".join(argv):
                out = child.stdout.read() if child.stdout else ""
                message = f"{' '.join(argv)} exited with {child.returncode}:\n{out[-3000:]}"
                raise AssertionError(message)

    @staticmethod
    def stop(child: subprocess.Popen[str], timeout: float = 15.0) -> str:
        """SIGINT ``child`` (its process group), wait, return its output."""
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGINT)
        try:
            out, _ = child.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(child.pid, signal.SIGKILL)
            out, _ = child.communicate()
        return out or ""

    def close(self) -> None:
        for _, child in self.children:
            if child.poll() is None:
                os.killpg(child.pid, signal.SIGINT)
        for _, child in self.children:
            try:
                child.communicate(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(child.pid, signal.SIGKILL)
                child.communicate()
        self.run("ros2 daemon stop", timeout=30)
