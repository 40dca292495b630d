"""Check a built documentation site: it loads nothing from outside itself, and its math renders.

    python scripts/check_site.py SITE_DIR                 # static scan of every page
    python scripts/check_site.py SITE_DIR --browser       # and every equation, in Chromium
    python scripts/check_site.py SITE_DIR --browser --screenshots DIR

The static scan reads every HTML and CSS file of the site and fails on any resource from
another host: ``<script src>``, ``<link>`` (stylesheet, preload, preconnect, icon, ...),
``<img>``/``<iframe>``/``<source>``/``<object>`` sources, CSS ``@import`` and ``url(...)``,
and ``import(...)``/``importScripts(...)`` of a URL in an inline script. Links (``<a href>``)
are not loads and are allowed.

``--browser`` serves the site on 127.0.0.1 and opens every page that holds math in headless
Chromium (Debian's ``chromium``; ``--chromium PATH`` for another) with every other host
unreachable (a proxy on a closed loopback port). It fails when a page requests a file the site
does not have, when an equation is left as TeX (a ``\\(...\\)`` or ``$...$`` still in the text),
or when MathJax reports a TeX error. Exit status 0 when every check passes, 1 otherwise.
"""

from __future__ import annotations

import argparse
import functools
import re
import shutil
import subprocess
import sys
import threading
from html.parser import HTMLParser
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

_EXTERNAL = re.compile(r"^\s*(?:[a-zA-Z][a-zA-Z0-9+.-]*:)?//", re.I)
_CSS_URL = re.compile(r"""(?:@import\s+(?:url\()?|url\()\s*['"]?([^'")\s]+)""", re.I)
_JS_IMPORT = re.compile(r"""\b(?:import|importScripts)\s*\(\s*['"`]([^'"`]+)['"`]""")
_LOADING_RELS = {
    "stylesheet",
    "preload",
    "modulepreload",
    "prefetch",
    "preconnect",
    "dns-prefetch",
    "icon",
    "shortcut",
    "apple-touch-icon",
    "manifest",
}


def is_external(url: str) -> bool:
    """Whether ``url`` names another host (``https://...``, ``//host/...``); ``data:`` is not."""
    return bool(_EXTERNAL.match(url)) and not url.strip().lower().startswith("file:")


class _Loads(HTMLParser):
    """Collects every URL a page loads (not the ones it links to)."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.loads: list[tuple[str, str]] = []  # (what, url)
        self._in = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "script" and a.get("src") is not None:
            self.loads.append(("<script src>", a["src"]))
        if tag == "link" and a.get("href"):
            rels = set((a.get("rel") or "").lower().split())
            if rels & _LOADING_RELS:
                self.loads.append((f"<link rel={a.get('rel')}>", a["href"]))
        if tag in ("img", "iframe", "source", "embed", "audio", "video", "track", "input"):
            if a.get("src"):
                self.loads.append((f"<{tag} src>", a["src"]))
        if tag == "object" and a.get("data"):
            self.loads.append(("<object data>", a["data"]))
        if a.get("style"):
            self.loads += [("style attribute", u) for u in _CSS_URL.findall(a["style"])]
        self._in = tag if tag in ("script", "style") else None

    def handle_endtag(self, tag):
        self._in = None

    def handle_data(self, data):
        if self._in == "style":
            self.loads += [("<style>", u) for u in _CSS_URL.findall(data)]
        elif self._in == "script":
            self.loads += [("inline script import", u) for u in _JS_IMPORT.findall(data)]


def external_loads_html(html: str) -> list[tuple[str, str]]:
    """The loads of an HTML text that go to another host: [(what, url), ...]."""
    p = _Loads()
    p.feed(html)
    return [(w, u) for w, u in p.loads if is_external(u)]


def external_loads_css(css: str) -> list[tuple[str, str]]:
    """The ``@import``/``url(...)`` of a stylesheet that go to another host."""
    return [("css url", u) for u in _CSS_URL.findall(css) if is_external(u)]


def scan_site(site: Path) -> list[str]:
    """Every load from outside ``site``, as ``"page: what url"`` lines (empty: none)."""
    problems = []
    for f in sorted(site.rglob("*")):
        if f.suffix == ".html":
            found = external_loads_html(f.read_text(errors="replace"))
        elif f.suffix == ".css":
            found = external_loads_css(f.read_text(errors="replace"))
        else:
            continue
        problems += [f"{f.relative_to(site)}: {w} {u}" for w, u in found]
    return problems


# ---------------------------------------------------------------------------- math
class _Math(HTMLParser):
    """Counts math elements and finds TeX left unrendered in a (rendered) DOM."""

    _VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source"}

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[tuple[str, bool, bool]] = []  # (tag, in math source, in rendered math)
        self.math_elements = 0  # arithmatex spans/divs and notebook Markdown cells
        self.rendered = 0  # mjx-container elements
        self.errors = 0  # mjx-merror elements (TeX errors)
        self.raw: list[str] = []  # text in math sources outside rendered math

    def handle_starttag(self, tag, attrs):
        cls = (dict(attrs).get("class") or "").split()
        src, rendered = self.stack[-1][1:] if self.stack else (False, False)
        if "arithmatex" in cls or "jp-RenderedMarkdown" in cls:
            self.math_elements += "arithmatex" in cls
            src = True
        if tag == "mjx-container":
            self.rendered += 1
            rendered = True
        if tag == "mjx-merror":
            self.errors += 1
        if tag in ("code", "pre", "script", "style"):
            src = False  # MathJax skips these, and so does the check
        if tag not in self._VOID:
            self.stack.append((tag, src, rendered))

    def handle_endtag(self, tag):
        for i in range(len(self.stack) - 1, -1, -1):
            if self.stack[i][0] == tag:
                del self.stack[i:]
                break

    def handle_data(self, data):
        if self.stack and self.stack[-1][1] and not self.stack[-1][2]:
            self.raw.append(data)


_TEX_LEFT = re.compile(r"\\\(.*?\\\)|\\\[.*?\\\]|\$\$.+?\$\$|\$[^$\s][^$]*?\$", re.S)


def math_report(dom: str) -> dict:
    """Math of a page's HTML or rendered DOM.

    Returns:
        ``math_elements`` (arithmatex spans and divs), ``tex_spans`` (TeX written as text in
        math sources, outside rendered math: the notebooks' ``$...$`` before rendering, and
        any equation MathJax left), ``rendered`` (``mjx-container`` elements), ``errors``
        (``mjx-merror``: TeX errors) and ``unrendered`` (the first few TeX spans).
    """
    p = _Math()
    p.feed(dom)
    tex = _TEX_LEFT.findall("".join(p.raw))
    return {
        "math_elements": p.math_elements,
        "tex_spans": len(tex),
        "rendered": p.rendered,
        "errors": p.errors,
        "unrendered": tex[:5],
    }


def pages_with_math(site: Path) -> dict[Path, int]:
    """Pages holding math (site-relative) -> how many equations they hold as built."""
    out = {}
    for f in sorted(site.rglob("*.html")):
        r = math_report(f.read_text(errors="replace"))
        if r["math_elements"] or r["tex_spans"]:
            out[f.relative_to(site)] = max(r["math_elements"], r["tex_spans"])
    return out


class _Handler(SimpleHTTPRequestHandler):
    log: list[tuple[str, int]] = []

    def log_request(self, code="-", size="-"):
        self.log.append((self.path, int(code) if str(code).isdigit() else 0))

    def log_message(self, *args):
        pass


def find_chromium(given: str | None = None) -> str | None:
    """The Chromium executable: ``given``, else ``chromium``/``chromium-browser`` on PATH."""
    if given:
        return given
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    return None


def render(chromium: str, url: str, screenshot: Path | None = None, budget_ms: int = 8000):
    """The DOM of ``url`` after its scripts ran, in headless Chromium with no outside network."""
    base = [
        chromium,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--proxy-server=http://127.0.0.1:9",  # every other host: a closed port
        f"--virtual-time-budget={budget_ms}",
    ]
    if screenshot is not None:
        subprocess.run(
            [*base, "--window-size=1200,2400", f"--screenshot={screenshot}", url],
            capture_output=True,
            timeout=120,
            check=False,
        )
    out = subprocess.run(
        [*base, "--dump-dom", url], capture_output=True, text=True, timeout=120, check=False
    )
    return out.stdout


def check_in_browser(site: Path, chromium: str, screenshots: Path | None = None) -> list[str]:
    """Open every page with math in Chromium; the problems found (empty: none)."""
    handler = functools.partial(_Handler, directory=str(site))
    _Handler.log = []
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    problems = []
    try:
        pages = pages_with_math(site)
        if not pages:
            return ["no page with math found: nothing was checked"]
        for page, expected in pages.items():
            url = f"http://127.0.0.1:{server.server_port}/{page.as_posix()}"
            shot = None
            if screenshots is not None:
                screenshots.mkdir(parents=True, exist_ok=True)
                shot = screenshots / (page.as_posix().replace("/", "_") + ".png")
            dom = render(chromium, url, shot)
            r = math_report(dom)
            print(
                f"{page}: {expected} equations, {r['rendered']} rendered, {r['errors']} TeX errors"
            )
            if not dom.strip():
                problems.append(f"{page}: Chromium returned no DOM")
            elif r["rendered"] < expected:
                problems.append(f"{page}: only {r['rendered']} of {expected} equations rendered")
            if r["unrendered"]:
                problems.append(f"{page}: TeX left as text, e.g. {r['unrendered']}")
            if r["errors"]:
                problems.append(f"{page}: {r['errors']} TeX errors")
    finally:
        server.shutdown()
    problems += [f"request for a missing file: {p} ({c})" for p, c in _Handler.log if c >= 400]
    return problems


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("site", type=Path, help="the built site (mkdocs build --site-dir)")
    ap.add_argument("--browser", action="store_true", help="render the math in Chromium")
    ap.add_argument("--chromium", help="the Chromium executable (default: chromium on PATH)")
    ap.add_argument("--screenshots", type=Path, help="save a screenshot of each page here")
    args = ap.parse_args(argv)
    if not (args.site / "index.html").is_file():
        print(f"check_site: {args.site} holds no index.html (build the site first)")
        return 1
    problems = scan_site(args.site)
    n = sum(1 for _ in args.site.rglob("*.html"))
    print(f"static scan: {n} pages, {len(problems)} loads from outside the site")
    if args.browser:
        chromium = find_chromium(args.chromium)
        if chromium is None:
            print("check_site: no Chromium found (apt-get install chromium, or --chromium PATH)")
            return 1
        problems += check_in_browser(args.site, chromium, args.screenshots)
    for p in problems:
        print("  " + p)
    print("site check: " + ("ok" if not problems else f"{len(problems)} problem(s)"))
    return 0 if not problems else 1


if __name__ == "__main__":
    sys.exit(main())
