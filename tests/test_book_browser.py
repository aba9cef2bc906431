"""The built book, read in a real browser: headless Chromium opens every page, and searches.

The book is built with warnings as errors from the chapters' quick runs (the same runs
``tests/test_chapters.py`` checks; ``conftest.chapter_runs``), then every HTML page is opened
in Debian's Chromium through Playwright's Python client (which downloads no browser). On every
page: no console error or uncaught exception, no request to anything but a local file, every
image loaded, every math element typeset by the bundled MathJax and no raw ``$$`` left. One
screenshot per chapter lands in ``build/book-screenshots/``. Without Chromium the test is
skipped and says why; ``.ci/run`` installs it.
"""

from __future__ import annotations

import re
import shutil
import time
from pathlib import Path

import pytest

from mpcbook.book import ROOT, build_html, find_chapters, stage_book, write_notebook

CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if Path("/usr/bin/chromium").exists() else None)
#: The flags the closed network needs (no background traffic that would be refused and logged).
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
SCREENSHOTS = ROOT / "build" / "book-screenshots"

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (apt-get install chromium; "
                                                ".ci/run installs it)"),
]


@pytest.fixture(scope="module")
def book(chapter_runs, tmp_path_factory):
    """The built book: ``(html folder, seconds to build)``."""
    executed = tmp_path_factory.mktemp("executed")
    notebooks = {path.stem: write_notebook(chapter_runs.get(path), executed, quick=True) for path in find_chapters()}
    out = tmp_path_factory.mktemp("book")
    start = time.perf_counter()
    index = build_html(stage_book(notebooks, out / "source"), out)
    return index.parent, time.perf_counter() - start


def _pages(html: Path) -> list[Path]:
    return sorted(p for p in html.rglob("*.html") if "_static" not in p.parts and "_sources" not in p.parts)


# what the page itself reports once it has loaded and MathJax has finished
_INSPECT = """async () => {
    if (window.MathJax && MathJax.startup && MathJax.startup.promise) { await MathJax.startup.promise; }
    const images = Array.from(document.images);
    const math = Array.from(document.querySelectorAll('.math'));
    return {
        mathjax: !!(window.MathJax && MathJax.version),
        math: math.length,
        typeset: math.filter(e => e.querySelector('mjx-container')).length,
        containers: document.querySelectorAll('mjx-container').length,
        rawDollars: document.body.innerText.includes('$$'),
        rawInline: math.filter(e => !e.querySelector('mjx-container') && /\\\\[(\\[]/.test(e.textContent)).length,
        images: images.length,
        broken: images.filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.getAttribute('src')),
        title: document.title,
    };
}"""


def test_every_page_renders_offline_with_typeset_math(book):
    playwright = pytest.importorskip("playwright.sync_api", reason="playwright (the test extra) is not installed")
    html, build_seconds = book
    pages = _pages(html)
    chapters = [p for p in pages if p.parent.name == "chapters"]
    assert len(chapters) == len(find_chapters()) and (html / "index.html") in pages and (html / "search.html") in pages
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    report, problems = [], []
    with playwright.sync_playwright() as pw:
        profile = Path(str(html.parent.parent)) / "chromium-profile"  # a fresh --user-data-dir per run
        context = pw.chromium.launch_persistent_context(str(profile), executable_path=CHROMIUM, headless=True,
                                                        args=FLAGS, viewport={"width": 1280, "height": 1400})
        try:
            for path in pages:
                page = context.new_page()
                errors: list[str] = []
                outside: list[str] = []
                page.on("console", lambda msg, errors=errors: errors.append(msg.text) if msg.type == "error" else None)
                page.on("pageerror", lambda exc, errors=errors: errors.append(str(exc)))
                page.on("request", lambda req, outside=outside: outside.append(req.url)
                        if not req.url.startswith(("file://", "data:", "blob:")) else None)
                page.goto(path.as_uri(), wait_until="load")
                seen = page.evaluate(_INSPECT)
                name = path.relative_to(html).as_posix()
                report.append(f"{name}: {seen['math']} math elements ({seen['containers']} MathJax), "
                              f"{seen['images']} images")
                if errors:
                    problems.append(f"{name}: console errors {errors}")
                if outside:
                    problems.append(f"{name}: requests leaving the machine {outside}")
                if seen["broken"]:
                    problems.append(f"{name}: images that did not load {seen['broken']}")
                if seen["typeset"] != seen["math"] or seen["rawDollars"] or seen["rawInline"]:
                    problems.append(f"{name}: {seen['math'] - seen['typeset']} of {seen['math']} math elements not "
                                    f"typeset, raw $$ left: {seen['rawDollars']}")
                if seen["math"] and not seen["mathjax"]:
                    problems.append(f"{name}: math on the page but no MathJax")
                if path.parent.name == "chapters":
                    source = (ROOT / "chapters" / f"{path.stem}.md").read_text(encoding="utf-8")
                    displays = len(re.findall(r"^\$\$", source, flags=re.MULTILINE)) // 2
                    if seen["containers"] < displays:
                        problems.append(f"{name}: {seen['containers']} typeset formulas, the source has {displays} "
                                        "display equations")
                    if not seen["images"]:
                        problems.append(f"{name}: a chapter without figures ({seen})")
                    first = page.locator("mjx-container").first
                    if first.count():
                        first.scroll_into_view_if_needed()
                    page.screenshot(path=str(SCREENSHOTS / f"{path.stem}.png"))
                page.close()
            page = context.new_page()  # the search works offline: a symbol finds its API entry
            page.goto((html / "search.html").as_uri() + "?q=kinematic_reference", wait_until="load")
            page.wait_for_selector("#search-results li a", timeout=30_000)
            hits = page.eval_on_selector_all("#search-results li a", "links => links.map(a => a.href)")
            report.append(f"search.html?q=kinematic_reference: {len(hits)} results")
            if not any("api.html" in h for h in hits):
                problems.append(f"search for kinematic_reference does not find the API reference: {hits}")
            page.close()
        finally:
            context.close()
    print(f"book built in {build_seconds:.0f} s; {len(pages)} pages opened:\n  " + "\n  ".join(report))
    assert not problems, "\n".join(problems)


def test_the_book_has_its_parts(book):
    """Search, the API reference from the docstrings, numbered equations, folded solutions, offline MathJax."""
    html, _ = book
    assert (html / "_static" / "mathjax" / "tex-chtml.js").is_file() and (html / "searchindex.js").is_file()
    chapter1 = (html / "chapters" / "01_bicycle_model.html").read_text(encoding="utf-8")
    assert "mathjax/tex-chtml.js" in chapter1 and "cdn.jsdelivr" not in chapter1 and "https://cdn" not in chapter1
    assert 'id="equation-bicycle-model"' in chapter1 and "(1.1)" in chapter1  # numbered by chapter
    assert chapter1.count('class="solution dropdown') == 3 and chapter1.count("exercise admonition") == 3
    api = (html / "api.html").read_text(encoding="utf-8")
    for name in ("mpcbook.simulate.simulate", "mpcbook.scenario.load_scenario", "mpcbook.model.dynamics",
                 "mpcbook.lpv.continuous_matrices", "mpcbook.plots.paths"):
        assert f'id="{name}"' in api, name
    notes = (html / "paper-notes.html").read_text(encoding="utf-8")
    assert 'href="paper-notes.html#euler-low-speed"' in chapter1 or 'paper-notes.html#euler-low-speed' in chapter1
    assert 'id="euler-low-speed"' in notes
