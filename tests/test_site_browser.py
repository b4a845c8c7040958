"""Every page of the built site, loaded in headless Chromium from ``file://`` with the
network blocked: no request that would leave the machine (script-inserted ones included:
the browser's request log), no KaTeX
error (a parse error, or a command KaTeX does not know, which it shows as red source),
every image loaded, no table or equation wider than the content area unless it sits in a
scroll container, no site table of up to eight columns or code line of a page (not a
notebook) wider than the content area at 1400 px, and a lab's figures as wide as the content area allows. The lab pages
with saved widgets (the tuning panels of labs 03 and 04) show them: the shipped widget
manager draws the sliders and the panel's figure, or at least the static rendering shows.

The same checks run on a small site with deliberately broken pages, built here with the
project's hooks, styles and KaTeX setup, to show that each check catches its defect; and
the build-time checks of mkdocs_hooks.py (links to ``.ipynb`` sources, build-machine
paths) are shown failing a build.
"""
from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import labs_support
from chromium_pages import Chromium, external_requests
from conftest import require_tools

ROOT = labs_support.ROOT

#: Runs in each page after its load event; returns what is wrong with it.
PAGE_CHECKS_JS = r"""
(() => {
  const problems = [];
  const content = document.querySelector(".md-content__inner") || document.body;
  const box = content.getBoundingClientRect();
  // a scroll container may reach into the column's padding (Material's table wrapper does)
  const column = (document.querySelector(".md-content") || content).getBoundingClientRect();
  for (const el of document.querySelectorAll(".katex-error"))
    problems.push("KaTeX error: " + (el.getAttribute("title") || el.textContent).slice(0, 160));
  for (const el of document.querySelectorAll(".katex [style*='color']"))
    if (el.children.length === 0 && el.textContent.startsWith("\\"))
      problems.push("KaTeX does not know " + el.textContent);
  for (const el of document.querySelectorAll(".arithmatex"))
    if (!el.querySelector(".katex, .katex-error"))
      problems.push("math left as TeX source: " + el.textContent.trim().slice(0, 80));
  for (const img of document.images)
    if (!img.complete || img.naturalWidth === 0)
      problems.push("image did not load: " + (img.getAttribute("src") || "").slice(0, 160));
  const inScroller = (el) => {
    for (let a = el; a && a !== document.body; a = a.parentElement) {
      if (/auto|scroll/.test(getComputedStyle(a).overflowX)) {
        const r = a.getBoundingClientRect();
        if (r.left >= column.left - 1 && r.right <= column.right + 1) return true;
      }
      if (a === content) break;
    }
    return false;
  };
  // an equation's box is as wide as the column; its typeset pieces (.base) may run past it
  const extent = (el) => {
    if (el.tagName === "TABLE") return el.getBoundingClientRect();
    const r = {left: Infinity, right: -Infinity, width: 0, height: 0};
    for (const b of el.querySelectorAll(".base, .tag")) {
      const q = b.getBoundingClientRect();
      r.left = Math.min(r.left, q.left); r.right = Math.max(r.right, q.right);
    }
    if (r.right > r.left) { r.width = r.right - r.left; r.height = 1; }
    return r;
  };
  for (const el of content.querySelectorAll("table, .katex-display")) {
    const r = extent(el);
    if (r.width === 0 && r.height === 0) continue;      // not shown (a closed tab)
    if ((r.right > box.right + 1 || r.left < box.left - 1) && !inScroller(el))
      problems.push(`${el.tagName === "TABLE" ? "table" : "equation"} ` +
                    `${Math.round(r.width)} px wide in a ${Math.round(box.width)} px content ` +
                    `area, not in a scroll container: ` + el.textContent.trim().slice(0, 60));
  }
  // a command or code line of a page (not a notebook's cell, not a diagram marked
  // `{.text .pfpa-wide}`, which may scroll) is not cut at the right
  for (const pre of content.querySelectorAll("pre, pre > code"))
    if (!pre.closest(".jupyter-wrapper, .pfpa-wide") && pre.getBoundingClientRect().width > 0 &&
        pre.scrollWidth > pre.clientWidth + 1)
      problems.push("code line cut: " + pre.textContent.split("\n")
                    .reduce((a, b) => (b.length > a.length ? b : a), "").slice(0, 80));
  // the site's own tables of up to eight columns fit the content area: no scrolling (the
  // API pages' parameter tables, in .doc, may scroll: a default value can be long)
  for (const t of content.querySelectorAll("table:not([class])")) {
    if (t.closest(".doc")) continue;
    const r = t.getBoundingClientRect(), cols = t.rows.length ? t.rows[0].cells.length : 0;
    if (r.width > 0 && cols <= 8 && (r.right > box.right + 1 || r.left < box.left - 1))
      problems.push(`site table of ${cols} columns ${Math.round(r.width)} px wide in a ` +
                    `${Math.round(box.width)} px content area: ` + t.textContent.trim().slice(0, 60));
  }
  // (a saved widget's static rendering hides once the live view is drawn: WIDGETS_JS)
  for (const img of content.querySelectorAll(".jp-OutputArea-output img:not(.pfpa-widget-static img)")) {
    const want = Math.min(img.naturalWidth, box.width);
    const got = img.getBoundingClientRect().width;
    if (img.naturalWidth > 0 && got < 0.9 * want)
      problems.push(`figure shown ${Math.round(got)} px wide of ${Math.round(want)} px available`);
  }
  return {problems, title: document.title, katex: document.querySelectorAll(".katex").length};
})()
"""


#: What a page's saved widgets show, once the manager has had its chance to draw them.
WIDGETS_JS = r"""
(() => {
  const shown = (el) => { const r = el.getBoundingClientRect();
                          return r.width > 0 && r.height > 0 && getComputedStyle(el).visibility !== "hidden"; };
  const loaded = (img) => img.complete && img.naturalWidth > 0 && shown(img);
  const views = document.querySelectorAll('script[type="application/vnd.jupyter.widget-view+json"]');
  const live = document.querySelectorAll(".widget-subarea");
  return {
    views: views.length, live: live.length,
    sliders: document.querySelectorAll(".widget-subarea .widget-slider").length,
    live_figures: [...document.querySelectorAll(".widget-subarea img")].filter(loaded).length,
    static_figures: [...document.querySelectorAll(".pfpa-widget-static img")].filter(loaded).length,
  };
})()
"""
#: True once every saved view is drawn (or the page has none).
_WIDGETS_DRAWN = ("document.querySelectorAll('.widget-subarea').length >= "
                  "document.querySelectorAll('script[type=\"application/vnd.jupyter.widget-view+json\"]').length")


def check_pages(site: Path, pages: list[str], width: int = 1400) -> dict[str, dict]:
    """Load each page (relative to ``site``) with the network blocked and run
    :data:`PAGE_CHECKS_JS` in it; ``external`` holds the requests that would have left
    the machine, ``widgets`` what :data:`WIDGETS_JS` found (after waiting up to 20 s for
    the widget manager to draw the page's saved widgets)."""
    results = {}
    with Chromium("chromium", width=width, height=900) as browser:
        for page in pages:
            browser.open((site / page).as_uri())
            browser.wait_for(_WIDGETS_DRAWN, timeout_s=20.0)
            results[page] = browser.evaluate(PAGE_CHECKS_JS)
            results[page]["widgets"] = browser.evaluate(WIDGETS_JS)
            browser.evaluate("new Promise(done => setTimeout(done, 200))")  # late requests
            results[page]["external"] = external_requests(browser.requests)
    return results


def _pages(site: Path) -> list[str]:
    return sorted(str(p.relative_to(site)) for p in site.rglob("*.html") if p.name != "404.html")


@pytest.fixture(scope="module")
def site() -> Path:
    build = labs_support.built_site()
    assert build.returncode == 0, f"mkdocs build --strict failed:\n{build.log[-5000:]}"
    return build.root


def test_every_page_renders_cleanly_in_chromium(site):
    require_tools("chromium")
    pages = _pages(site)
    labs = [p for p in pages if p.startswith("labs/")]
    assert len(labs) == len(labs_support.notebooks()) and len(pages) > len(labs) + 10
    results = check_pages(site, pages)
    external = {page: r["external"] for page, r in results.items() if r["external"]}
    assert not external, f"pages ask for something outside the site: {external}"
    bad = {page: r["problems"] for page, r in results.items() if r["problems"]}
    report = "\n".join(f"{page}:\n    " + "\n    ".join(p[:8]) for page, p in bad.items())
    assert not bad, f"{len(bad)} of {len(pages)} pages have rendering defects:\n{report}"
    assert all(results[p]["katex"] > 0 for p in labs), "a lab page shows no typeset math"
    for lab in ("labs/03_sliding_mode.html", "labs/04_pidsmc_tuning.html"):
        w = results[lab]["widgets"]
        assert w["views"] >= 1, f"{lab} holds no saved widget view (the tuning panel): {w}"
        assert w["live_figures"] + w["static_figures"] >= 1, f"{lab} shows no panel figure: {w}"
        assert w["live"] == w["views"] and w["sliders"] >= 3, \
            f"{lab}: the shipped widget manager did not draw the panel offline: {w}"


def test_without_scripts_the_lab_03_page_shows_the_panel_as_a_picture(site):
    """The static rendering (mkdocs_hooks.static_widget_views) for a reader whose browser
    runs no scripts: the panel's figure as the notebook left it, and nothing asked for
    outside the site."""
    require_tools("chromium")
    with Chromium("chromium", width=1400, height=900) as browser:
        browser.call("Emulation.setScriptExecutionDisabled", {"value": True})
        browser.open((site / "labs/03_sliding_mode.html").as_uri())
        w = browser.evaluate(WIDGETS_JS)
        external = external_requests(browser.requests)
    assert w["views"] >= 1 and w["live"] == 0, w
    assert w["static_figures"] >= 1, f"no static rendering of the panel: {w}"
    assert not external, external


def test_the_404_page_is_styled_from_disk(site):
    """404.html is rendered by the theme with the site's root as ``/``; from disk it needs
    relative links (mkdocs_hooks.on_post_template) to find its styles."""
    require_tools("chromium")
    assert 'href="/assets' not in (site / "404.html").read_text(encoding="utf-8")
    with Chromium("chromium", width=1400, height=900) as browser:
        browser.open((site / "404.html").as_uri())
        # Material's stylesheet makes the header sticky; unstyled, it is static
        position = browser.evaluate("getComputedStyle(document.querySelector('.md-header')).position")
        external = external_requests(browser.requests)
    assert position == "sticky" and not external, (position, external)


def test_the_network_block_and_request_log_catch_a_script_inserted_request(tmp_path):
    """A page whose script inserts an external script and image, loaded the way the site
    test loads pages: the request log holds both, and neither loaded."""
    require_tools("chromium")
    page = tmp_path / "leaky.html"
    page.write_text('<html><body><p>leaky</p><script>'
                    'const s = document.createElement("script");'
                    's.src = "https://cdn.example.org/lib.js"; document.body.appendChild(s);'
                    'const i = new Image(); i.src = "http://192.0.2.1/pixel.png";'
                    'document.body.appendChild(i);'
                    '</script></body></html>')
    with Chromium("chromium") as browser:
        browser.open(page.as_uri())
        browser.evaluate("new Promise(done => setTimeout(done, 300))")
        found = external_requests(browser.requests)
        loaded = browser.evaluate("document.images[0].naturalWidth")
    assert "https://cdn.example.org/lib.js" in found, found
    assert "http://192.0.2.1/pixel.png" in found, found
    assert loaded == 0


# -- the checks catch the defects: a small site with broken pages --------------------------
_BROKEN = """\
    # Broken

    Unknown command: $\\dddotnotamacro x$, a parse error: $x^1^2$, and TeX the
    renderer cannot delimit: $\\frac{1}{$.

    <img src="missing.png" alt="an image that is not there">

    <table class="wide" style="min-width: 2400px"><tr><td>a table wider than the page</td></tr></table>

    | a | b | c | d | e | f | g | h |
    |---|---|---|---|---|---|---|---|
    | """ + " | ".join(["unbreakable_cell_text_of_some_length"] * 8) + """ |

    <div class="no-scroll" markdown>
    $$x = a_1 + a_2 + a_3 + a_4 + a_5 + a_6 + a_7 + a_8 + a_9 + a_{10} + a_{11} + a_{12} + a_{13} + a_{14} + a_{15} + a_{16} + a_{17} + a_{18} + a_{19} + a_{20} + a_{21} + a_{22} + a_{23} + a_{24} + a_{25}$$
    </div>
"""
_GOOD = """\
    # Good

    The third derivative $\\dddot x = f + g A_v$, a picture:

    ![diagram](assets/block-diagram.svg)

    | a | b |
    |---|---|
    | """ + " ".join(["wide"] * 300) + """ | b |

    $$x = a_1 + a_2 + a_3 + a_4 + a_5 + a_6 + a_7 + a_8 + a_9 + a_{10} + a_{11} + a_{12} + a_{13} + a_{14} + a_{15} + a_{16} + a_{17} + a_{18} + a_{19} + a_{20} + a_{21} + a_{22} + a_{23} + a_{24} + a_{25}$$
"""
#: What the broken page stands for: the scroll rules (extra.css, Material's) taken away.
_NO_SCROLL_CSS = ".no-scroll .katex-display, .no-scroll .arithmatex { overflow: visible !important; }\n"


def _mini_site(tmp: Path, pages: dict[str, str]) -> tuple[subprocess.CompletedProcess, Path]:
    """Build ``pages`` with the project's theme settings, hooks, styles and KaTeX."""
    docs = tmp / "docs"
    shutil.copytree(ROOT / "docs" / "assets", docs / "assets")
    (docs / "assets" / "broken.css").write_text(_NO_SCROLL_CSS)
    for name, text in pages.items():
        (docs / name).write_text(textwrap.dedent(text), encoding="utf-8")
    (tmp / "mkdocs.yml").write_text(textwrap.dedent(f"""\
        site_name: broken
        site_url: ""
        use_directory_urls: false
        theme: {{name: material, font: false}}
        hooks: ["{ROOT / 'mkdocs_hooks.py'}"]
        extra_css: [assets/katex/katex.min.css, assets/extra.css, assets/broken.css]
        extra_javascript: [assets/katex/katex.min.js, assets/katex/contrib/auto-render.js,
                           assets/katex-init.js]
        markdown_extensions: [tables, attr_list, md_in_html, {{pymdownx.arithmatex: {{generic: true}}}}]
        plugins: [search]
        """))
    site = tmp / "site"
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "-f", str(tmp / "mkdocs.yml"),
                           "-d", str(site)], cwd=tmp, capture_output=True, text=True, timeout=300)
    return proc, site


def test_page_checks_catch_each_defect(tmp_path):
    require_tools("chromium")
    proc, site = _mini_site(tmp_path, {"index.md": _GOOD, "broken.md": _BROKEN})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    results = check_pages(site, ["index.html", "broken.html"])
    assert results["index.html"]["problems"] == [], results["index.html"]
    found = "\n".join(results["broken.html"]["problems"])
    for defect in ("KaTeX does not know \\dddotnotamacro", "KaTeX error", "math left as TeX",
                   "image did not load", "table 2400 px wide", "equation",
                   "site table of 8 columns"):
        assert defect in found, f"the page checks missed {defect!r}; they found:\n{found}"


@pytest.mark.parametrize("text, message", [
    ("See [lab 01](labs/01_modeling.ipynb).", "link to a notebook source"),
    ("Written to /tmp/pfpa-run-abc123/run.csv.", "build-machine path"),
    (f"Built in {ROOT}.", "build-machine path"),
    ("Roles: :class:`~pfpa_blocks.nosuch.Thing`.", None),   # rendered as code, not an error
])
def test_build_fails_on_notebook_links_and_machine_paths(tmp_path, text, message):
    (tmp_path / "docs" / "labs").mkdir(parents=True)
    (tmp_path / "docs" / "labs" / "01_modeling.ipynb").write_text("{}")
    proc, site = _mini_site(tmp_path, {"index.md": "# Page\n\n" + text + "\n"})
    log = proc.stdout + proc.stderr
    if message is None:
        assert proc.returncode == 0, log
        html = (site / "index.html").read_text(encoding="utf-8")
        assert "<code>Thing</code>" in html and ":class:" not in html
    else:
        assert proc.returncode != 0 and message in log, log
