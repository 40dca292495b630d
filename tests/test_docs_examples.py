"""Every ```python block of the documentation (docs/*.md and README.md) runs as written.

The blocks of one page run in order in one namespace (a later block may use an earlier one's
names), in a temporary working directory. Blocks that are not meant to run are fenced as
```text, ```bash or ```pycon instead. Many blocks end with ``assert``s on the numbers the page
quotes, so a page whose numbers go stale fails here.
"""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_OPEN = re.compile(r"^(?P<indent>[ \t]*)(?P<fence>`{3,}|~{3,})\s*(?P<lang>[\w+-]*)")


def python_blocks(text: str) -> list[tuple[int, str]]:
    """The ```python blocks of a Markdown text as (first line number, dedented source)."""
    blocks, lines, i = [], text.splitlines(), 0
    while i < len(lines):
        m = _OPEN.match(lines[i])
        if not m:
            i += 1
            continue
        fence, indent, lang = m["fence"], m["indent"], m["lang"].lower()
        start, body = i + 1, []
        i += 1
        while i < len(lines) and not (
            lines[i].strip().startswith(fence[0] * len(fence))
            and lines[i].strip().strip(fence[0]) == ""
        ):
            line = lines[i]
            body.append(line[len(indent) :] if line.startswith(indent) else line.lstrip())
            i += 1
        i += 1  # the closing fence
        if lang in ("python", "py"):
            blocks.append((start + 1, textwrap.dedent("\n".join(body)) + "\n"))
    return blocks


_ALL_PAGES = sorted((ROOT / "docs").rglob("*.md")) + [ROOT / "README.md"]
PAGES = [p for p in _ALL_PAGES if python_blocks(p.read_text())]


def test_block_extraction_finds_python_only():
    text = (
        "# t\n\n```python\nx = 1\n```\n\n```text\nnot python\n```\n\n"
        "- item\n\n    ```python\n    y = x + 1\n    ```\n\n```pycon\n>>> 1\n```\n"
    )
    assert python_blocks(text) == [(4, "x = 1\n"), (14, "y = x + 1\n")]


def test_the_docs_have_examples():
    counts = {p.name: len(python_blocks(p.read_text())) for p in _ALL_PAGES}
    assert counts.get("README.md", 0) >= 1 and sum(counts.values()) >= 5, counts


@pytest.mark.parametrize("page", PAGES, ids=[p.relative_to(ROOT).as_posix() for p in PAGES])
def test_page_examples_run(page: Path, tmp_path, monkeypatch):
    blocks = python_blocks(page.read_text())
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    namespace: dict = {"__name__": f"docs_example_{page.stem}"}
    for line, source in blocks:
        code = compile(source, f"{page.relative_to(ROOT)}:{line}", "exec")
        try:
            exec(code, namespace)
        except Exception as exc:
            raise AssertionError(
                f"the python block at {page.relative_to(ROOT)} line {line} failed: {exc!r}"
            ) from exc
