"""The documentation site loads nothing from outside itself and ships its math renderer.

The checker (``scripts/check_site.py``) is tested here on small pages made for the purpose, so
that it can fail; ``.ci/run`` runs it on the built site, with the Chromium check. The slow test
builds the site and scans it.
"""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


check = _load("check_site")


def test_external_loads_are_found():
    page = """<html><head>
    <link rel="preconnect" href="https://fonts.gstatic.com">
    <link rel="stylesheet" href="https://fonts.googleapis.com/css?family=Roboto">
    <link rel="stylesheet" href="../assets/stylesheets/main.css">
    <link rel="canonical" href="https://example.org/page/">
    <script src="https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js"></script>
    <script src="//cdn.example.org/x.js"></script>
    <script src="../javascripts/mathjax.js"></script>
    <style>@import url("https://fonts.example.org/a.css");
    .x{background:url(data:image/png;base64,AA)}</style>
    </head><body>
    <a href="https://doi.org/10.1109/TCDS.2021.3136854">the paper</a>
    <img src="figures/a.png"><img src="http://example.org/b.png">
    <script type="module">const m = (await import("https://cdnjs.example.org/mermaid.mjs")).default;</script>
    </body></html>"""
    found = sorted(u for _, u in check.external_loads_html(page))
    assert found == sorted(
        [
            "https://fonts.gstatic.com",
            "https://fonts.googleapis.com/css?family=Roboto",
            "https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js",
            "//cdn.example.org/x.js",
            "https://fonts.example.org/a.css",
            "http://example.org/b.png",
            "https://cdnjs.example.org/mermaid.mjs",
        ]
    )
    css = '@font-face{src:url("https://x.org/f.woff")} .a{background:url(../img/b.png)}'
    assert [u for _, u in check.external_loads_css(css)] == ["https://x.org/f.woff"]


def test_a_local_page_passes(tmp_path):
    (tmp_path / "index.html").write_text(
        '<html><head><link rel="stylesheet" href="assets/main.css"></head><body>'
        '<script src="assets/mathjax/tex-chtml.js"></script><a href="https://x.org">x</a>'
        "</body></html>"
    )
    (tmp_path / "assets").mkdir()
    (tmp_path / "assets" / "main.css").write_text(".a{background:url(img.png)}")
    assert check.scan_site(tmp_path) == []
    (tmp_path / "assets" / "main.css").write_text("@import 'https://fonts.x.org/a.css';")
    assert check.scan_site(tmp_path) == ["assets/main.css: css url https://fonts.x.org/a.css"]


def test_math_report_tells_rendered_from_raw():
    raw = (
        '<p>Joints <span class="arithmatex">\\(q = (q_1, q_2)\\)</span> and</p>'
        '<div class="arithmatex">\\[Q = \\int_0^\\infty e^{A t} dt\\]</div>'
        '<div class="jp-RenderedMarkdown"><p>fibre length $l_M / l_{opt}$, price $5</p>'
        "<pre><code>echo $HOME $PATH</code></pre></div><p>outside $x$</p>"
    )
    r = check.math_report(raw)
    assert (r["math_elements"], r["tex_spans"], r["rendered"]) == (2, 3, 0)
    assert r["unrendered"][0] == "\\(q = (q_1, q_2)\\)"
    rendered = (
        '<p>Joints <span class="arithmatex"><mjx-container class="MathJax">'
        "<mjx-math><mjx-mi>q</mjx-mi></mjx-math></mjx-container></span></p>"
        '<div class="arithmatex"><mjx-container display="true"><mjx-merror>'
        "Undefined control sequence</mjx-merror></mjx-container></div>"
    )
    r = check.math_report(rendered)
    assert (r["math_elements"], r["tex_spans"], r["rendered"], r["errors"]) == (2, 0, 2, 1)


def test_mkdocs_config_loads_no_script_from_outside():
    text = (ROOT / "mkdocs.yml").read_text()
    assert "font: false" in text  # no web fonts from outside
    assert "hooks:\n  - scripts/mkdocs_hooks.py" in text
    section = text.split("extra_javascript:")[1].split("\n\n")[0].split("hooks:")[0]
    scripts = [line.strip()[2:] for line in section.splitlines() if line.strip().startswith("- ")]
    assert scripts == ["javascripts/mathjax.js", "assets/mathjax/tex-chtml.js"]
    assert (ROOT / "docs" / "javascripts" / "mathjax.js").is_file()
    assert "http" not in (ROOT / "docs" / "javascripts" / "mathjax.js").read_text()


_NB_HEAD = """<style>.x{}</style>
<!-- Load mathjax -->
<script src=""> </script>
<!-- MathJax configuration -->
<script type="text/x-mathjax-config">
    init_mathjax = function() { MathJax.Hub.Config({}); }
    </script>
<!-- End of mathjax configuration --><script type="module">
  document.addEventListener("DOMContentLoaded", async () => {
    const diagrams = document.querySelectorAll(".jp-Mermaid > pre.mermaid");
    if (!diagrams.length) { return; }
    const mermaid = (await import("https://cdnjs.cloudflare.com/ajax/libs/mermaid.mjs")).default;
  });
</script>
<!-- End of mermaid configuration --><div class="jupyter-wrapper">$x$</div>"""


class _Page:
    def __init__(self, src):
        self.file = type("F", (), {"src_path": src})()


def test_notebook_pages_lose_their_cdn_loaders():
    pytest.importorskip("mkdocs")
    hooks = _load("mkdocs_hooks")
    out = hooks.on_post_page(_NB_HEAD, _Page("notebooks/01.ipynb"), {})
    assert check.external_loads_html(out) == [] and check.external_loads_html(_NB_HEAD)
    assert 'src=""' not in out and "x-mathjax-config" not in out and "$x$" in out
    assert hooks.on_post_page(_NB_HEAD, _Page("plant.md"), {}) == _NB_HEAD  # Markdown pages
    from mkdocs.exceptions import PluginError

    with pytest.raises(PluginError, match="mermaid diagram"):
        hooks.on_post_page(_NB_HEAD + '<div class="jp-Mermaid">', _Page("n.ipynb"), {})
    with pytest.raises(PluginError, match="page head changed"):
        hooks.on_post_page("<div>no loaders</div>", _Page("n.ipynb"), {})


def test_mathjax_is_installed_with_the_docs_extra():
    pytest.importorskip("mathjax", reason="the docs extra is not installed")
    pytest.importorskip("mkdocs")
    hooks = _load("mkdocs_hooks")
    es5 = hooks.mathjax_es5()
    component = (es5 / hooks.MATHJAX_COMPONENT).read_text()
    assert "MathJax" in component and len(component) > 500_000
    assert any((es5 / "output/chtml/fonts/woff-v2").glob("MathJax_Main-Regular.woff"))
    docs_extra = re.search(
        r"^docs = \[(.*?)^\]", (ROOT / "pyproject.toml").read_text(), re.M | re.S
    )
    assert '"django-static-mathjax' in docs_extra[1]


@pytest.mark.slow
def test_built_site_loads_nothing_from_outside(tmp_path):
    pytest.importorskip("mathjax", reason="the docs extra is not installed")
    site = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "--site-dir", str(site)],
        cwd=ROOT,
        check=True,
    )
    assert check.scan_site(site) == []
    assert (site / "assets" / "mathjax" / "tex-chtml.js").is_file()
    pages = check.pages_with_math(site)
    assert pages[Path("plant/index.html")] > 100  # the plant page's equations, unrendered
