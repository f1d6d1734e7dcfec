"""What a ROS 2 install needs: rosdep keys where rosdep has them, one pip step for the rest."""

from __future__ import annotations

import re
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# pyproject's distribution name -> the rosdep key package.xml names for it (None: no key,
# or the distribution's package is older than the minimum: the pip step installs it)
ROSDEP = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "matplotlib": "python3-matplotlib",
    "PyYAML": "python3-yaml",
    "qpsolvers": "python3-qpsolvers-pip",
    "rosbags": "python3-rosbags-pip",
    "control": None,
    "scikit-fem": None,
    "numba": None,
    "gwyfile": None,
    "cyclonedds": None,
    "nidaqmx": None,
    "pyvisa": None,
    "pyvisa-py": None,
}


def _dependencies() -> list[str]:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]


def _name(requirement: str) -> str:
    found = re.match(r"[A-Za-z0-9_.-]+", requirement)
    assert found is not None, requirement
    return found[0]


def test_requirements_txt_is_pyprojects_dependency_list() -> None:
    lines = [
        line.strip()
        for line in (ROOT / "requirements.txt").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    assert lines == _dependencies()


def test_every_dependency_has_a_rosdep_key_or_the_pip_step_says_why_not() -> None:
    names = {_name(r) for r in _dependencies()}
    assert names == set(ROSDEP), names ^ set(ROSDEP)
    root = ET.parse(ROOT / "package.xml").getroot()
    depends = {e.text for e in root.iter() if e.tag in {"exec_depend", "depend"}}
    for name, key in ROSDEP.items():
        if key is not None:
            assert key in depends, (name, key)
    text = (ROOT / "package.xml").read_text()
    for name, key in ROSDEP.items():
        if key is None:
            assert name in text, f"package.xml does not say how {name} is installed"
    assert "python3 -m pip install -r requirements.txt" in text
    docs = (ROOT / "docs" / "runtimes.md").read_text()
    assert "python3 -m pip install -r requirements.txt" in docs
