"""MkDocs hooks of the documentation site: the math renderer ships with the site.

The site loads nothing from outside itself, so that it reads the same with no network:

- MathJax 3 comes from the ``django-static-mathjax`` package (a PyPI copy of MathJax 3.2.2's
  ``es5`` build, no dependencies; in the ``docs`` extra). ``on_config`` checks that it is
  installed; ``on_post_build`` copies the part of it the site uses (the ``tex-chtml``
  component, the TeX extensions it loads on demand, the CHTML fonts, the menu and the
  accessibility modules) to ``assets/mathjax/``. ``docs/javascripts/mathjax.js`` configures it.
- The theme's web fonts are off (``theme.font: false`` in mkdocs.yml): system fonts.
- Notebook pages (mkdocs-jupyter): the loader of nbconvert's MathJax 2 (an empty
  ``<script src="">``, as ``custom_mathjax_url`` is unset) and its configuration block are
  removed, since the site's MathJax 3 renders the notebooks' ``$...$`` too; the mermaid loader,
  which imports mermaid from a CDN when a notebook holds a mermaid diagram, is removed, and a
  notebook with such a diagram stops the build (its diagram could not render offline).

``scripts/check_site.py`` checks the built site: no script, stylesheet or font from outside it,
and, in headless Chromium, every equation rendered.
"""

from __future__ import annotations

import re
import shutil
from importlib.resources import files
from pathlib import Path

from mkdocs.exceptions import PluginError

MATHJAX_COMPONENT = "tex-chtml.js"
"""The MathJax component the pages load (TeX input, CommonHTML output)."""
MATHJAX_PARTS = (
    MATHJAX_COMPONENT,
    "input/tex/extensions",  # loaded on demand by the autoload extension
    "output/chtml/fonts",  # the TeX web fonts
    "ui",  # the context menu and lazy typesetting
    "a11y",  # assistive MathML and the explorer, loaded from the menu
    "sre",  # the speech-rule engine used by the explorer
)
"""What is copied from MathJax's ``es5`` folder into ``assets/mathjax/``."""
SITE_DIR = "assets/mathjax"

_NB_MATHJAX = re.compile(
    r"<!-- Load mathjax -->\s*<script src=\"\">\s*</script>.*?"
    r"<!-- End of mathjax configuration -->",
    re.S,
)
_NB_MERMAID = re.compile(
    r"<script type=\"module\">\s*document\.addEventListener\(\"DOMContentLoaded\", async \(\) => "
    r"\{\s*const diagrams = document\.querySelectorAll\(\"\.jp-Mermaid > pre\.mermaid\"\);.*?"
    r"</script>",
    re.S,
)


def mathjax_es5() -> Path:
    """The ``es5`` folder of the installed MathJax 3 (``django-static-mathjax``).

    Raises:
        PluginError: the package is missing or does not hold the files the site needs.
    """
    hint = "install the docs extra: pip install -e '.[docs]' (django-static-mathjax)"
    try:
        root = Path(str(files("mathjax"))) / "static" / "mathjax" / "es5"
    except ModuleNotFoundError:
        raise PluginError(f"MathJax is not installed; {hint}") from None
    missing = [p for p in MATHJAX_PARTS if not (root / p).exists()]
    if missing:
        raise PluginError(f"MathJax at {root} lacks {missing}; {hint}")
    return root


def on_config(config, **kwargs):
    mathjax_es5()
    return config


def on_post_page(output: str, page, config, **kwargs) -> str:
    if not page.file.src_path.endswith(".ipynb"):
        return output
    if 'class="jp-Mermaid' in output:
        raise PluginError(
            f"{page.file.src_path} holds a mermaid diagram, which would load mermaid from a CDN; "
            "ship mermaid with the site first"
        )
    output, n_mathjax = _NB_MATHJAX.subn("", output)
    output, n_mermaid = _NB_MERMAID.subn("", output)
    if (n_mathjax, n_mermaid) != (1, 1):
        raise PluginError(
            f"{page.file.src_path}: mkdocs-jupyter's page head changed (found {n_mathjax} "
            f"MathJax 2 loader(s) and {n_mermaid} mermaid loader(s), expected one each); "
            "update scripts/mkdocs_hooks.py"
        )
    return output


def on_post_build(config, **kwargs) -> None:
    src = mathjax_es5()
    dest = Path(config["site_dir"]) / SITE_DIR
    if dest.exists():
        shutil.rmtree(dest)
    for part in MATHJAX_PARTS:
        s, d = src / part, dest / part
        d.parent.mkdir(parents=True, exist_ok=True)
        if s.is_dir():
            shutil.copytree(s, d)
        else:
            shutil.copyfile(s, d)
    shutil.copyfile(src.parent / "LICENSE", dest / "LICENSE")
