// MathJax 3 configuration of the site, read before assets/mathjax/tex-chtml.js loads (both are
// at the end of the page body). MathJax ships with the site (scripts/mkdocs_hooks.py copies it
// at build time): nothing is loaded from outside it.
//
// Markdown pages: only the math that pymdownx.arithmatex marked (class "arithmatex", written
// \( ... \) and \[ ... \]) is typeset. Notebook pages (mkdocs-jupyter): the Markdown cells
// (class "jp-RenderedMarkdown") write $ ... $ and $$ ... $$; code and outputs are left alone.
(function () {
  const notebook = document.querySelector(".jupyter-wrapper") !== null;
  window.MathJax = {
    tex: {
      inlineMath: notebook ? [["$", "$"], ["\\(", "\\)"]] : [["\\(", "\\)"]],
      displayMath: notebook ? [["$$", "$$"], ["\\[", "\\]"]] : [["\\[", "\\]"]],
      processEscapes: true,
      processEnvironments: true,
    },
    options: notebook
      ? { ignoreHtmlClass: "jupyter-wrapper", processHtmlClass: "jp-RenderedMarkdown" }
      : { ignoreHtmlClass: ".*|", processHtmlClass: "arithmatex" },
  };
})();
