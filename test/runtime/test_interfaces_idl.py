"""Every .msg and .srv file goes through the real ROS 2 IDL tool chain.

rosidl_adapter converts the file to IDL and rosidl_parser parses the IDL, as a colcon build
would. They come from Debian's python3-rosidl (with python3-empy), so they run in the system
interpreter.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SYSTEM_PYTHON = "/usr/bin/python3"

SCRIPT = r"""
import json, pathlib, sys, tempfile
from rosidl_adapter.msg import convert_msg_to_idl
from rosidl_adapter.srv import convert_srv_to_idl
from rosidl_parser.definition import IdlLocator, Message, Service
from rosidl_parser.parser import parse_idl_file

root = pathlib.Path(sys.argv[1])
out = {}
with tempfile.TemporaryDirectory() as tmp:
    for rel in sys.argv[2:]:
        rel = pathlib.Path(rel)
        target = pathlib.Path(tmp) / rel.parent.name
        target.mkdir(exist_ok=True)
        convert = convert_msg_to_idl if rel.suffix == ".msg" else convert_srv_to_idl
        idl = convert(root, "tube_modal_ros", rel, target)
        content = parse_idl_file(IdlLocator(pathlib.Path(tmp), idl.relative_to(tmp))).content
        names = []
        for element in content.elements:
            if isinstance(element, Message):
                names.append([m.name for m in element.structure.members])
            elif isinstance(element, Service):
                names.append([m.name for m in element.request_message.structure.members])
                names.append([m.name for m in element.response_message.structure.members])
        out[str(rel)] = names
print(json.dumps(out))
"""


def _files() -> list[str]:
    return sorted(
        str(p.relative_to(ROOT)) for p in [*ROOT.glob("msg/*.msg"), *ROOT.glob("srv/*.srv")]
    )


def test_rosidl_tool_chain_is_installed() -> None:
    probe = subprocess.run(
        [SYSTEM_PYTHON, "-c", "import rosidl_adapter, rosidl_parser, em"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert probe.returncode == 0, (
        "Debian's python3-rosidl and python3-empy are needed: "
        f"apt-get install python3-rosidl python3-empy ({probe.stderr.strip()})"
    )


def test_every_interface_file_converts_and_parses() -> None:
    files = _files()
    assert len(files) == 16
    result = subprocess.run(
        [SYSTEM_PYTHON, "-c", SCRIPT, str(ROOT), *files],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    parsed = json.loads(result.stdout.strip().splitlines()[-1])
    assert sorted(parsed) == files
    signal_block = parsed["msg/SignalBlock.msg"][0]
    assert signal_block == [
        "header",
        "sweep_id",
        "first_sample",
        "sample_rate",
        "channels",
        "channel_names",
        "unit",
        "data",
    ]
    request, response = parsed["srv/SetGains.srv"]
    assert request == ["gains", "source", "trial_s", "trial_token"]
    assert response[:2] == ["success", "message"]


@pytest.mark.parametrize("path", _files())
def test_every_field_has_a_comment(path: str) -> None:
    for line in (ROOT / path).read_text().splitlines():
        text = line.strip()
        if not text or text.startswith("#") or text == "---":
            continue
        assert "#" in text, f"{path}: field without a comment: {text!r}"
