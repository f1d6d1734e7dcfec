"""Layering: the numerical core never imports a middleware; both runtimes export one API."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "tube_modal_ros"
CORE = ("physics", "identification", "tuning", "devices", "zloop")
FORBIDDEN = {"rclpy", "cyclonedds", "rosbags", "rcl_interfaces"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
            elif (
                node.level >= 2
                and node.module
                and node.module.split(".")[0] in ("runtime", "nodes", "cli")
            ):
                found.add(f"tube_modal_ros.{node.module}")
    return found


@pytest.mark.parametrize("layer", CORE)
def test_core_layers_do_not_import_middleware(layer: str) -> None:
    files = sorted((PACKAGE / layer).rglob("*.py"))
    assert files, f"layer {layer} has no modules"
    for path in files:
        bad = {
            name
            for name in _imports(path)
            if name in FORBIDDEN or name.startswith("tube_modal_ros.")
        }
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_both_runtimes_export_the_same_names() -> None:
    def exported(name: str) -> list[str]:
        tree = ast.parse((PACKAGE / "runtime" / name).read_text())
        for node in tree.body:
            if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "__all__":
                return sorted(ast.literal_eval(node.value))
        raise AssertionError(f"{name} has no __all__")

    assert exported("rclpy_api.py") == exported("dds/__init__.py")


def test_forcing_rclpy_without_ros_gives_a_clear_error() -> None:
    env = {**os.environ, "TUBE_MODAL_RUNTIME": "rclpy", "PYTHONPATH": str(ROOT)}
    result = subprocess.run(
        [sys.executable, "-c", "import tube_modal_ros.runtime.api"],
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    if result.returncode == 0:
        pytest.skip("rclpy is installed here")
    assert "the rclpy runtime was selected but cannot be imported" in result.stderr


def test_unknown_runtime_is_refused() -> None:
    env = {**os.environ, "TUBE_MODAL_RUNTIME": "zenoh", "PYTHONPATH": str(ROOT)}
    result = subprocess.run(
        [sys.executable, "-c", "import tube_modal_ros.runtime.api"],
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    assert "TUBE_MODAL_RUNTIME='zenoh' is not one of dds, rclpy" in result.stderr


def _package_imports(path: Path) -> set[str]:
    """The tube_modal_ros subpackages a module imports (relative imports resolved)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    parts = path.relative_to(PACKAGE).with_suffix("").parts[:-1]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level > 0:
            base = list(parts[: len(parts) - (node.level - 1)]) if node.level > 1 else list(parts)
            target = [*base, *(node.module.split(".") if node.module else [])]
            if target:
                found.add(target[0])
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith(
            "tube_modal_ros."
        ):
            found.add(node.module.split(".")[1])  # type: ignore[union-attr]
    return found


def test_the_runtime_imports_nothing_of_the_core() -> None:
    allowed = {"runtime", "errors", "config"}
    for path in sorted((PACKAGE / "runtime").rglob("*.py")):
        bad = _package_imports(path) - allowed
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_messages_sit_between_the_nodes_and_the_core() -> None:
    for path in sorted((PACKAGE / "messages").rglob("*.py")):
        bad = _package_imports(path) & {"nodes", "suite", "cli"}
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"
    for layer in (*CORE, "runtime"):
        for path in sorted((PACKAGE / layer).rglob("*.py")):
            assert "messages" not in _package_imports(path), path.relative_to(ROOT)


def _module_imports(path: Path) -> set[str]:
    """Modules of the package a module imports, at load time or in a function (not under
    ``if TYPE_CHECKING``), as dotted names."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = list(path.relative_to(ROOT).with_suffix("").parts)[:-1]
    typing_only = {
        id(inner)
        for node in tree.body
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
        for inner in ast.walk(node)
    }
    found: set[str] = set()
    for node in ast.walk(tree):
        if not isinstance(node, ast.ImportFrom) or id(node) in typing_only:
            continue
        if node.level:
            base = package[: len(package) - (node.level - 1)] if node.level > 1 else package
            target = [*base, *(node.module.split(".") if node.module else [])]
        elif (node.module or "").startswith("tube_modal_ros"):
            target = node.module.split(".")  # type: ignore[union-attr]
        else:
            continue
        for alias in node.names:  # `from . import api` names a module
            candidate = ".".join([*target, alias.name])
            exists = (ROOT / Path(*target, alias.name)).with_suffix(".py").is_file()
            found.add(candidate if exists else ".".join(target))
    return found


def test_no_two_modules_import_each_other() -> None:
    graph: dict[str, set[str]] = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
        graph[name.removesuffix(".__init__")] = _module_imports(path)
    for module, targets in graph.items():
        for target in targets:
            back = graph.get(target, set())
            assert module not in back or module == target, f"{module} <-> {target}"


MAX_MODULE_LINES = 650
MAX_README_LINES = 250


def test_no_module_is_longer_than_650_lines() -> None:
    """Short modules, each with one job: a module past the bound is split, not grown."""
    long = {
        str(path.relative_to(ROOT)): n
        for path in sorted(PACKAGE.rglob("*.py"))
        if (n := len(path.read_text().splitlines())) > MAX_MODULE_LINES
    }
    assert not long, f"modules over {MAX_MODULE_LINES} lines: {long}"


def test_the_readme_is_a_front_page_of_at_most_250_lines() -> None:
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= MAX_README_LINES, len(lines)
    assert lines[2:6] == [
        "```bash",
        "bash tools/demo.sh    # installs into .venv, starts the five nodes, sweeps, retunes, "
        "writes demo_out/",
        "bash tools/test.sh    # installs (Debian packages, .venv) and runs the tests, with those "
        "under real ROS 2",
        "```",
    ]


def test_instruments_sit_below_the_runtime_and_the_nodes() -> None:
    """Drivers talk to devices with the vendors' clients; messages and middleware are the
    nodes' business."""
    for path in sorted((PACKAGE / "instruments").rglob("*.py")):
        bad = _package_imports(path) & {"runtime", "messages", "nodes", "suite", "cli"}
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"
        text = path.read_text()
        assert "import rclpy" not in text and "cyclonedds" not in text, path
