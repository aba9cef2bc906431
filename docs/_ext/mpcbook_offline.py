"""A Sphinx extension of the mpcbook book: pages that load nothing from the network.

Jupyter Book 1.x always loads sphinx-thebe, whose pages carry a script that would fetch
thebe from a CDN (and, with sphinx-book-theme, declare it twice: a console error). Thebe needs
a Binder server on the web, which a book read offline never has, so its scripts are dropped
from every page. The book's MathJax is bundled by sphinx-mathjax-offline (docs/design.md).
"""

from __future__ import annotations


def _is_thebe(script) -> bool:
    name = str(getattr(script, "filename", script) or "")
    body = str(getattr(script, "attributes", {}).get("body", "")) if hasattr(script, "attributes") else ""
    return "thebe" in name or "THEBE_JS_URL" in body or "thebe" in body.lower()


def _drop_thebe(app, pagename, templatename, context, doctree) -> None:
    if "script_files" in context:
        context["script_files"] = [s for s in context["script_files"] if not _is_thebe(s)]


def setup(app):
    app.connect("html-page-context", _drop_thebe)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
