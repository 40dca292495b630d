"""Every ```python block of the documentation (docs/*.md and README.md) runs as written.

The blocks of one page run in order in one namespace (a later block may use an earlier one's
names), in a temporary working directory. Blocks that are not meant to run are fenced as
```text, ```bash or ```pycon instead. Many blocks end with ``assert``s on the numbers the page
quotes, so a page whose numbers go stale fails here; the numbers that the examples of README,
index, concepts and learning quote in their comments are checked by ``QUOTED`` below, each
within a stated tolerance.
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


def _close(value, target, tol):
    assert abs(float(value) - target) <= tol, (float(value), target, tol)
    return True


def _hand_errors_mm(ns):
    return ns["task"].final_error_mm(ns["p"], ns["targets"]).detach()


def _circle_radii_m(ns):
    import torch

    start = ns["task"].start_hand(dtype=torch.float64)
    return (ns["targets"].double() - start).norm(dim=-1)


def _plant(ns, tendon: str, integrator: str) -> bool:
    arm = ns["arm"]
    return (
        type(arm.tendon).__name__ == tendon
        and type(arm.integrator).__name__ == integrator
        and _close(arm.dt, 1e-3, 1e-15)
    )


QUOTED = {
    "README.md": [
        ("# 0.3 s at dt = 1 ms", lambda ns: _close(ns["traj"].time_s[-1], 0.3, 1e-12)),
        ("# (time, batch, muscles)", lambda ns: ns["u"].shape == (300, 1, 9)),
    ],
    "docs/index.md": [
        (
            "# semi-implicit Euler at dt = 1 ms",
            lambda ns: _plant(ns, "CompliantTendon", "SemiImplicitEuler"),
        ),
        ("# 0.2 s", lambda ns: _close(ns["traj"].time_s[-1], 0.2, 1e-12)),
    ],
    "docs/concepts.md": [
        (
            "# rigid tendons, semi-implicit Euler, dt = 1 ms",
            lambda ns: _plant(ns, "RigidTendon", "SemiImplicitEuler"),
        ),
        (
            "targets A-H on a 14 cm circle",
            lambda ns: (
                ns["task"].target_names == tuple("ABCDEFGH")
                and bool(((_circle_radii_m(ns) - 0.14).abs() < 1e-6).all())
            ),
        ),
        ("# (8, 200): the initial states", lambda ns: ns["x_e0"].shape == (8, 200)),
        # measured: 90.3 to 318.8 mm over A-H (PreparationRNN() takes PreparationInit.default())
        (
            "# untrained: 90 to 320 mm",
            lambda ns: (
                _close(float(_hand_errors_mm(ns).min()), 90, 2)
                and _close(float(_hand_errors_mm(ns).max()), 320, 5)
            ),
        ),
    ],
    "docs/learning.md": [
        # measured: 298.5 mm (seed 0; seeds 1 and 2 give 251 and 144 mm)
        (
            "# untrained: a few hundred mm",
            lambda ns: _close(ns["noise_free_evaluation"](ns["setup"])["mean_error_mm"], 300, 30),
        ),
    ],
}
"""Per page: a phrase its examples quote, and a check of it on the page's namespace after its
blocks ran. A page that stops quoting the phrase fails until its entry is removed."""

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
    text, name = page.read_text(), page.relative_to(ROOT).as_posix()
    for quote, check in QUOTED.get(name, []):
        assert quote in text, f"{name} no longer quotes {quote!r}: remove it from QUOTED"
        assert check(namespace), f"{name} quotes {quote!r}, the example gives otherwise"


def test_quoted_pages_have_examples():
    names = {p.relative_to(ROOT).as_posix() for p in PAGES}
    assert set(QUOTED) <= names, set(QUOTED) - names
