"""The node table is the one place a node is added: everything that starts nodes follows it."""

from __future__ import annotations

import importlib
import re
import tomllib
from pathlib import Path

from tube_modal_ros.nodes import GRAPH, REGISTRY
from tube_modal_ros.suite import NODES, RUNNABLE

ROOT = Path(__file__).resolve().parent.parent


def test_every_registered_node_has_its_class_and_main() -> None:
    for name, entry in REGISTRY.items():
        module = importlib.import_module(entry.path)
        node_class = getattr(module, entry.cls)
        assert callable(module.main), name
        assert entry.cls in module.__all__ and "main" in module.__all__, name
        assert node_class.__init__.__kwdefaults__ is not None, name  # context=, namespace=


def test_console_scripts_follow_the_registry() -> None:
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    nodes = {key: value for key, value in scripts.items() if key != "tube-modal"}
    assert nodes == {
        f"tube-modal-{name.replace('_', '-')}": f"{entry.path}:main"
        for name, entry in REGISTRY.items()
    }


def test_ros2_run_executables_follow_the_registry() -> None:
    folder = ROOT / "scripts"
    assert sorted(p.name for p in folder.iterdir()) == sorted(REGISTRY)
    for name, entry in REGISTRY.items():
        text = (folder / name).read_text()
        assert text.startswith("#!/usr/bin/env python3\n"), name
        assert re.search(rf"^from {re.escape(entry.path)} import main$", text, re.M), name
        assert (folder / name).stat().st_mode & 0o111, f"scripts/{name} is not executable"


def test_the_suite_and_tube_modal_run_follow_the_registry() -> None:
    assert set(RUNNABLE) == set(REGISTRY)
    assert (
        tuple(NODES)
        == GRAPH
        == (
            "amplifier",
            "plant_sim",
            "sensor",
            "frf_identifier",
            "gain_optimizer",
        )
    )


def test_the_launch_file_starts_the_registry_graph() -> None:
    import ast

    tree = ast.parse((ROOT / "launch" / "suite.launch.py").read_text())
    nodes = next(
        ast.literal_eval(node.value)
        for node in tree.body
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "NODES"
    )
    assert tuple(nodes) == tuple(GRAPH)
