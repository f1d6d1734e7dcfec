"""The docs: every bench script has its section in docs/benchmarks.md and writes it there,
the index lists every page, and every page and path the README and the docs link exists."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"


def test_every_bench_script_has_a_section_it_writes(tmp_path: Path) -> None:
    sys.path.insert(0, str(ROOT / "bench"))
    import docs_section

    text = (DOCS / "benchmarks.md").read_text()
    for script in sorted((ROOT / "bench").glob("bench_*.py")):
        assert f"<!-- begin {script.name} -->" in text, script.name
        assert f"<!-- end {script.name} -->" in text, script.name
        assert "docs_section.run(main, __file__)" in script.read_text(), script.name
    copy = tmp_path / "benchmarks.md"
    copy.write_text(text)
    docs_section.write_section("bench_models.py", "first 20 modes: 1.0 x", copy)
    written = copy.read_text()
    assert "```text\nfirst 20 modes: 1.0 x\n```\n<!-- end bench_models.py -->" in written
    assert written.count("<!-- begin bench_models.py -->") == 1
    assert "<!-- begin bench_devices.py -->" in written  # other sections untouched


def test_a_bench_script_writes_its_own_output_into_the_docs(tmp_path: Path) -> None:
    script = tmp_path / "bench_echo.py"
    script.write_text(
        "import docs_section\n\ndef main():\n    print('ratio 2.5 x')\n\n"
        "docs_section.run(main, __file__)\n"
    )
    (tmp_path / "docs_section.py").write_text(
        (ROOT / "bench" / "docs_section.py")
        .read_text()
        .replace(
            'DOCS = Path(__file__).resolve().parent.parent / "docs" / "benchmarks.md"',
            f"DOCS = Path({str(tmp_path / 'benchmarks.md')!r})",
        )
    )
    (tmp_path / "benchmarks.md").write_text(
        "<!-- begin bench_echo.py -->\n<!-- end bench_echo.py -->\n"
    )
    done = subprocess.run(
        [sys.executable, str(script), "--write-docs"], capture_output=True, text=True, check=True
    )
    assert done.stdout == "ratio 2.5 x\n"
    assert "```text\nratio 2.5 x\n```" in (tmp_path / "benchmarks.md").read_text()


def test_the_docs_index_lists_every_page_and_links_resolve() -> None:
    index = (DOCS / "README.md").read_text()
    for page in sorted(DOCS.glob("*.md")):
        if page.name != "README.md":
            assert f"({page.name})" in index, f"docs/README.md does not list {page.name}"
    for document in [ROOT / "README.md", *DOCS.glob("*.md")]:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", document.read_text()):
            if "://" in target:
                continue
            assert (document.parent / target).exists(), f"{document.name} links {target}"
