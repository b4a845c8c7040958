"""mkdocs hooks for the pfpa_blocks site (listed under ``hooks:`` in mkdocs.yml).

What a reader sees:

* nbconvert's HTML template, which mkdocs-jupyter uses for the labs, carries two loaders
  that point outside the site (an empty MathJax ``<script src="">``, and a module script
  importing Mermaid from a CDN); both are removed, so a built page requests nothing from
  outside the site.
* Links written in a notebook's Markdown cells as ``../theory.md`` or ``01_modeling.ipynb``
  (so that they work inside Jupyter) are pointed at the built ``.html`` pages.
* Each lab page offers its notebook for download (the ``.ipynb`` that mkdocs-jupyter's
  ``include_source`` copies beside the page) and shows without the site navigation, so
  that its figures get the width (the lab's own table of contents stays).
* Sphinx roles in docstrings (``:class:`~pfpa_blocks.rig.Rig```), which mkdocstrings
  shows literally, become code, cross-referenced to the API page of the object through
  mkdocs-autorefs when the object is documented.
* The course plan's table of labs (``<!-- pfpa:lab-table -->`` on a page) is built from
  each lab's first cell (title, student time, prerequisites, whether it needs the rig),
  so it lists every lab and cannot disagree with them.
* The search index holds prose only: notebook code and outputs, TeX, heading anchors
  ("¶") and long tables are left out of the text the search plugin indexes (the page
  itself is unchanged).

What fails the build (:class:`mkdocs.exceptions.PluginError`), so that ``mkdocs build``
and the test suite catch it: a link to an ``.ipynb`` that is not a download link, a Sphinx
role left in a page, and a build-machine path (the repository, the home or temporary
folder) or, in a notebook's outputs, a serial port name of the build machine.
"""
from __future__ import annotations

import html as html_lib
import importlib
import json
import os
import re
import tempfile
from html.parser import HTMLParser
from pathlib import Path

from mkdocs.exceptions import PluginError
from mkdocs.plugins import CombinedEvent, event_priority

ROOT = Path(__file__).resolve().parent
PACKAGE = "pfpa_blocks"

# -- nbconvert's external loaders ---------------------------------------------------------
_MATHJAX = re.compile(
    r"<!-- Load mathjax -->\s*<script src=\"\">\s*</script>.*?<!-- End of mathjax configuration -->",
    re.S)
_EMPTY_SRC = re.compile(r"<script src=\"\">\s*</script>")
_MODULE = re.compile(r"<script type=\"module\">.*?</script>", re.S)


def strip_external_loaders(html: str) -> str:
    """Remove the MathJax and CDN Mermaid loaders of nbconvert's template from a page."""
    html = _MATHJAX.sub("", html)
    html = _EMPTY_SRC.sub("", html)
    return _MODULE.sub(lambda m: "" if "https://" in m.group(0) else m.group(0), html)


# -- links between notebook pages ---------------------------------------------------------
_SOURCE_LINK = re.compile(r'href="(?![a-z]+:|/|#)([^"#]+?)\.(md|ipynb)(#[^"]*)?"')


def source_links_to_html(html: str) -> str:
    """Point relative ``*.md`` and ``*.ipynb`` links at the built ``*.html`` pages."""
    return _SOURCE_LINK.sub(lambda m: f'href="{m.group(1)}.html{m.group(3) or ""}"', html)


def download_button(notebook_name: str) -> str:
    """The link offering a lab's notebook (copied beside its page) for download."""
    return (f'<p class="pfpa-download"><a class="md-button" href="{notebook_name}" download '
            f'title="Download the notebook">Download {notebook_name}</a> '
            f'and open it in JupyterLab (<code>make labs</code>).</p>\n')


# -- Sphinx roles -------------------------------------------------------------------------
_ROLES = "class|func|meth|mod|attr|data|exc|obj|const"
_ROLE = re.compile(rf":(?:py:)?({_ROLES}):<code>([^<]+)</code>")
_ROLE_LEFT = re.compile(rf":(?:py:)?({_ROLES}):(?:<code>|`)")


def _object_path(name: str, context: list[str]) -> str | None:
    """The dotted path an object named in a docstring is documented under, or None.

    ``name`` is looked up as written, then in each module of ``context`` (the module of
    the page first, then the package and its subpackages)."""
    for base in ["", *context]:
        full = f"{base}.{name}" if base else name
        if not full.startswith(PACKAGE):
            continue
        module, _, attr = full.rpartition(".")
        try:
            return importlib.import_module(full).__name__
        except ImportError:
            pass
        try:
            obj = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError, ValueError):
            continue
        owner = getattr(obj, "__module__", None)
        qual = getattr(obj, "__qualname__", None)
        return f"{owner}.{qual}" if owner and qual and owner.startswith(PACKAGE) else full
    return None


def sphinx_roles_to_refs(html: str, context: list[str]) -> str:
    """Turn ``:role:<code>target</code>`` into code, linked when the target is documented."""
    def one(m: re.Match) -> str:
        target = html_lib.unescape(m.group(2)).strip()
        short = target.startswith("~")
        target = target.lstrip("~.")
        shown = target.rsplit(".", 1)[-1] if short else target
        code = f"<code>{html_lib.escape(shown)}</code>"
        path = _object_path(target, context)
        if path is None:
            return code
        return f'<autoref identifier="{path}" optional>{code}</autoref>'
    return _ROLE.sub(one, html)


def _page_modules(page) -> list[str]:
    """The modules an API page documents (its ``::: module`` lines), then the packages."""
    mods = re.findall(r"^:::\s*([\w.]+)", page.markdown or "", re.M)
    return [*mods, PACKAGE, f"{PACKAGE}.rig"]


# -- build-machine leaks ------------------------------------------------------------------
def _machine_paths() -> list[str]:
    paths = {str(ROOT), str(Path.home()), tempfile.gettempdir().rstrip("/") + "/", "/tmp/"}
    return sorted(p for p in paths if len(p) > 1 and p != "/")


_PORT = re.compile(r"/dev/(?:tty[A-Za-z]+\d+|pts/\d+|cu\.[\w-]+)|\bCOM\d+\b")
_TEXT_OUTPUT = re.compile(r'<div class="jp-RenderedText[^"]*"[^>]*>\s*<pre>(.*?)</pre>', re.S)


def machine_leaks(html: str) -> list[str]:
    """Build-machine paths in a page, and serial port names in a notebook's text outputs."""
    text = html_lib.unescape(re.sub(r"<[^>]+>", "", html))
    leaks = sorted({m.group(0) for p in _machine_paths()
                    for m in re.finditer(re.escape(p) + r"[^\s'\"<>)]*", text)})
    for out in _TEXT_OUTPUT.findall(html):
        leaks += sorted(set(_PORT.findall(html_lib.unescape(re.sub(r"<[^>]+>", "", out)))))
    return leaks


_IPYNB_HREF = re.compile(r"<a\b[^>]*\bhref=\"[^\"#]*\.ipynb(?:#[^\"]*)?\"[^>]*>")


def ipynb_links(html: str) -> list[str]:
    """Links to a notebook source that are not download links (a server sends the file)."""
    return [a for a in _IPYNB_HREF.findall(html) if not re.search(r"\sdownload\b", a)]


def check_page(html: str, where: str) -> None:
    """Raise PluginError on an ``.ipynb`` link, a Sphinx role or a build-machine leak."""
    problems = [f"link to a notebook source (use the lab's page): {a}" for a in ipynb_links(html)]
    problems += [f"Sphinx role shown literally: {m.group(0)}" for m in _ROLE_LEFT.finditer(html)]
    problems += [f"build-machine path or port: {leak}" for leak in machine_leaks(html)]
    if problems:
        raise PluginError(f"{where}:\n  " + "\n  ".join(problems[:20]))


# -- search text --------------------------------------------------------------------------
_VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source",
         "track", "wbr"}
#: Elements whose text is not indexed: (tag, class word); '' matches any class.
_NOT_INDEXED = {("div", "jp-CodeCell"), ("a", "anchor-link"), ("span", "arithmatex"),
                ("div", "arithmatex"), ("div", "zeroclipboard-container"),
                ("div", "highlight"), ("pre", "")}
#: A table with more rows than this, or inline code longer than this (an attribute's
#: value in an API heading), is data, not prose: left out of the index.
SEARCH_MAX_TABLE_ROWS = 12
SEARCH_MAX_CODE_CHARS = 200
_TEX = re.compile(r"\$\$.+?\$\$|\$[^$<>]+?\$|\\\(.+?\\\)|\\\[.+?\\\]", re.S)


class _Spans(HTMLParser):
    """Character ranges of the elements to leave out of the search index."""

    def __init__(self, text: str):
        super().__init__(convert_charrefs=False)
        self._line_starts = [0] + [i + 1 for i, c in enumerate(text) if c == "\n"]
        self._text = text
        self._stack: list[tuple[str, int, bool]] = []
        self.spans: list[tuple[int, int]] = []
        self.feed(text)

    def _offset(self) -> int:
        line, col = self.getpos()
        return self._line_starts[line - 1] + col

    def handle_starttag(self, tag, attrs):
        if tag in _VOID:
            return
        classes = (dict(attrs).get("class") or "").split()
        drop = any(t == tag and (not c or c in classes) for t, c in _NOT_INDEXED)
        self._stack.append((tag, self._offset(), drop or tag in ("table", "code")))

    def handle_endtag(self, tag):
        if not any(t == tag for t, _, _ in self._stack):
            return
        end = self._text.find(">", self._offset()) + 1
        while self._stack:
            t, start, drop = self._stack.pop()
            if drop and self._left_out(t, start, end):
                self.spans.append((start, end))
            if t == tag:
                break

    def _left_out(self, tag: str, start: int, end: int) -> bool:
        """Whether a candidate element is left out: always, except tables and code,
        which are left out only when long."""
        if tag == "table":
            return self._text.count("<tr", start, end) > SEARCH_MAX_TABLE_ROWS
        if tag == "code":
            return len(re.sub(r"<[^>]+>", "", self._text[start:end])) > SEARCH_MAX_CODE_CHARS
        return True


def search_text(html: str) -> str:
    """The page's HTML without the parts that make poor search results."""
    spans = sorted(_Spans(html).spans)
    out, pos = [], 0
    for start, end in spans:
        if start >= pos:
            out.append(html[pos:start])
            pos = end
    out.append(html[pos:])
    return _TEX.sub(" ", "".join(out))


_ORIGINAL = "pfpa_original_content"


@event_priority(100)   # before the search plugin indexes page.content
def _content_for_search(context, page, config, nav):
    setattr(page, _ORIGINAL, page.content)
    page.content = search_text(page.content)
    return context


@event_priority(-100)  # after it: the page shows its full content
def _content_for_reader(context, page, config, nav):
    page.content = getattr(page, _ORIGINAL, page.content)
    return context


on_page_context = CombinedEvent(_content_for_search, _content_for_reader)


# -- the course plan's table of labs -------------------------------------------------------
LAB_TABLE_MARK = "<!-- pfpa:lab-table -->"
#: What the first cell of every lab states, each as ``**Label:** text`` (tests/test_labs.py
#: requires them all).
LAB_FIRST_CELL_FIELDS = ("Student time", "Prerequisites", "Needs the rig", "Compute time")
#: The ones the course plan shows, as its columns.
LAB_FIELDS = ("Student time", "Needs the rig", "Prerequisites")


def lab_facts(notebook: Path) -> dict[str, str]:
    """Title and :data:`LAB_FIELDS` of a lab, from its first (Markdown) cell."""
    cell = json.loads(notebook.read_text(encoding="utf-8"))["cells"][0]
    text = "".join(cell["source"])
    title = re.match(r"# Lab \d+: (.+)", text)
    facts = {"title": title.group(1).strip() if title else notebook.stem}
    for field in LAB_FIELDS:
        m = re.search(rf"\*\*{field}:\*\*\s*(.+?)\.?\s*(?:  \n|\n\n|\n\*\*|\Z)", text, re.S)
        facts[field] = " ".join(m.group(1).split()) if m else "(not stated)"
    return facts


def lab_table(labs_dir: Path) -> str:
    """A Markdown table with one row per lab notebook in ``labs_dir``, in file order."""
    rows = ["| Week | Lab | " + " | ".join(LAB_FIELDS) + " |",
            "|---|---|" + "---|" * len(LAB_FIELDS)]
    for week, nb in enumerate(sorted(labs_dir.glob("*.ipynb")), start=1):
        f = lab_facts(nb)
        cells = " | ".join(f[k].replace("|", "/") for k in LAB_FIELDS)
        rows.append(f"| {week} | [{nb.stem[:2]} {f['title']}](labs/{nb.name}) | {cells} |")
    return "\n".join(rows)


# -- events -------------------------------------------------------------------------------
def _is_notebook(page) -> bool:
    return page.file.src_uri.endswith(".ipynb")


def on_page_markdown(markdown: str, page, config, files) -> str:  # mkdocs event hook
    if LAB_TABLE_MARK in markdown:
        markdown = markdown.replace(LAB_TABLE_MARK, lab_table(Path(config.docs_dir) / "labs"))
    return markdown


def on_page_content(html: str, page, config, files) -> str:  # mkdocs event hook
    html = sphinx_roles_to_refs(html, _page_modules(page))
    if _is_notebook(page):
        html = source_links_to_html(html)
        html = download_button(os.path.basename(page.file.src_uri)) + html
        page.meta.setdefault("hide", ["navigation"])
    return html


def on_post_page(output: str, page, config) -> str:  # mkdocs event hook
    output = strip_external_loaders(output)
    check_page(output, page.file.src_uri)
    return output
