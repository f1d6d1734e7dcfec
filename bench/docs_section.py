"""Run a bench script's ``main`` and, with ``--write-docs``, write what it printed into its
section of ``docs/benchmarks.md`` (between ``<!-- begin NAME -->`` and ``<!-- end NAME -->``),
with the date and the machine. The figures in the docs are then the script's own output.

    python bench/bench_models.py --write-docs
"""

from __future__ import annotations

import datetime
import io
import os
import platform
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

DOCS = Path(__file__).resolve().parent.parent / "docs" / "benchmarks.md"


class _Tee(io.TextIOBase):
    def __init__(self, stream: Any) -> None:
        self.stream = stream
        self.kept = io.StringIO()

    def write(self, text: str) -> int:
        self.stream.write(text)
        self.stream.flush()
        return self.kept.write(text)


def write_section(name: str, output: str, docs: Path = DOCS) -> None:
    """Replace the section of ``name`` in ``docs`` by ``output`` (a text block)."""
    text = docs.read_text()
    begin, end = f"<!-- begin {name} -->", f"<!-- end {name} -->"
    if begin not in text or end not in text:
        message = f"{docs} has no section for {name} ({begin} ... {end})"
        raise SystemExit(message)
    machine = (
        f"{datetime.date.today().isoformat()}, {platform.system()} {platform.machine()}, "
        f"{os.cpu_count()} CPUs, Python {platform.python_version()}"
    )
    block = f"{begin}\nOutput of `python bench/{name} --write-docs` ({machine}):\n\n"
    block += "```text\n" + output.rstrip() + "\n```\n" + end
    pattern = re.compile(re.escape(begin) + ".*?" + re.escape(end), re.S)
    docs.write_text(pattern.sub(lambda _m: block, text, count=1))


def run(main: Callable[[], Any], script: str) -> Any:
    """Call ``main``; with ``--write-docs`` on the command line also write its output."""
    write = "--write-docs" in sys.argv
    if not write:
        return main()
    sys.argv.remove("--write-docs")
    tee = _Tee(sys.stdout)
    sys.stdout = tee
    try:
        result = main()
    finally:
        sys.stdout = tee.stream
    write_section(Path(script).name, tee.kept.getvalue())
    return result
