"""mkdocs hooks for the pfpa_blocks site (listed under ``hooks:`` in mkdocs.yml).

What a reader sees:

* nbconvert's HTML template, which mkdocs-jupyter uses for the labs, carries three loaders
  that point outside the site (an empty MathJax ``<script src="">``, a module script
  importing Mermaid from a CDN, and a script that inserts the widget manager
  ``@jupyter-widgets/html-manager`` from unpkg.com); the first two are removed and the
  third is replaced by the manager shipped in ``docs/assets/widgets/``
  (``scripts/fetch-widget-manager.sh``), so a built page requests nothing from outside
  the site and a lab's saved widgets (the tuning panels) render from ``file://``.
* ``404.html`` (a static template the theme renders with the site's root as ``/``) gets
  relative links, so that it is styled when opened from disk like every other page.
* Each saved widget view also gets a static rendering beside it: the pictures its state
  holds (the panel's figure as the notebook left it), shown until, or unless, the widget
  manager renders the live view.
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
* Measured numbers are never typed into a page: ``{{ measured NAME KEY FORMAT }}`` is
  replaced by the value ``KEY`` of the measurement file ``benchmarks/data/NAME.json``
  (written by a test, a benchmark or a script: ``benchmarks/measurements.py``),
  ``{{ measured-at NAME }}`` by when, on what machine and by what command it was
  measured, ``<!-- pfpa:notebook-times -->`` by the table of the labs' run times and
  ``<!-- pfpa:compare-table NAME -->`` by the RMS / max errors of a ``pfpa compare
  --realistic --json`` measurement, one row per controller and frequency.
  A missing file or key fails the build.
* The search index holds prose only: notebook code and outputs, TeX, heading anchors
  ("¶") and long tables are left out of the text the search plugin indexes (the page
  itself is unchanged).

* The tooltips mkdocs-autorefs puts on links to API objects (the object's heading, tags
  stripped) are HTML-escaped: autorefs 1.4 leaves a quote in them raw, so a constant's
  value holding one ended the ``title`` attribute and the rest spilled into the page as
  text (``api/rig/protocol``, ``api/rig/serial_rig``).

What fails the build (:class:`mkdocs.exceptions.PluginError`), so that ``mkdocs build``
and the test suite catch it: a link to an ``.ipynb`` that is not a download link, a Sphinx
role left in a page, a tag whose attribute list is broken (text spilled out of an
attribute), and a build-machine path (the repository, the home or temporary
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
from mkdocs.utils import get_relative_url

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


# -- saved widgets: the shipped manager and a static rendering ------------------------------
#: The widget manager shipped with the site, relative to the site's root.
WIDGET_MANAGER = "assets/widgets/embed.js"
_WIDGET_LOADER = re.compile(
    r"<script>\s*\(function\(\) \{\s*function addWidgetsRenderer\(\).*?\}\(\)\);\s*</script>", re.S)
_WIDGET_STATE = re.compile(
    r'<script type="application/vnd\.jupyter\.widget-state\+json">\s*(.*?)\s*</script>', re.S)
_WIDGET_VIEW = re.compile(
    r'(<script type="application/vnd\.jupyter\.widget-view\+json">\s*(.*?)\s*</script>)', re.S)
_MODEL_REF = "IPY_MODEL_"


def local_widget_manager(html: str, manager_url: str) -> str:
    """Replace nbconvert's loader of the CDN widget manager by a deferred script tag for
    the shipped one at ``manager_url`` (relative to the page). ``embed.js`` renders every
    saved widget view on the window's load event."""
    tag = f'<script src="{manager_url}" defer></script>'
    return _WIDGET_LOADER.sub(lambda m: tag, html)


def _widget_pictures(model_id: str, models: dict, seen: set) -> list[tuple[str, str]]:
    """(MIME type, base64 data) of the pictures a widget and its children hold, in order:
    an Image widget's value, an Output widget's image outputs."""
    if model_id in seen or model_id not in models:
        return []
    seen.add(model_id)
    model = models[model_id]
    state = model.get("state", {})
    pictures = []
    if model.get("model_name") == "ImageModel":
        for buf in model.get("buffers", []):
            if buf.get("path") == ["value"] and buf.get("encoding") == "base64":
                pictures.append((f"image/{state.get('format', 'png')}", buf["data"]))
    for out in state.get("outputs", []) if model.get("model_name") == "OutputModel" else []:
        for mime in ("image/png", "image/jpeg"):
            if mime in out.get("data", {}):
                pictures.append((mime, "".join(out["data"][mime]).replace("\n", "")))
                break
    for value in state.values():   # children, and any other reference to a widget
        refs = value if isinstance(value, list) else [value]
        for ref in refs:
            if isinstance(ref, str) and ref.startswith(_MODEL_REF):
                pictures += _widget_pictures(ref[len(_MODEL_REF):], models, seen)
    return pictures


def static_widget_views(html: str) -> str:
    """Put a static rendering after each saved widget view: the pictures of its state, in
    a ``div.pfpa-widget-static`` (extra.css hides it once the manager has drawn the live
    view before it)."""
    m = _WIDGET_STATE.search(html)
    if not m:
        return html
    models = json.loads(m.group(1)).get("state", {})   # script text: not HTML-escaped

    def one(view: re.Match) -> str:
        try:
            model_id = json.loads(view.group(2))["model_id"]
        except (ValueError, KeyError, TypeError):
            return view.group(1)
        pictures = _widget_pictures(model_id, models, set())
        if not pictures:
            return view.group(1)
        imgs = "".join(f'<img src="data:{mime};base64,{data}" alt="the panel as the notebook '
                       f'left it">' for mime, data in pictures)
        return (view.group(1) + f'<div class="pfpa-widget-static">{imgs}<p>The panel as '
                'the notebook left it; open the notebook to move its sliders.</p></div>')
    return _WIDGET_VIEW.sub(one, html)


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
        # a closure's qualified name (``rk4_integrator.<locals>.tick``) names no page:
        # link the name the text used, where its module documents it
        if not (owner and qual and owner.startswith(PACKAGE)) or "<" in qual:
            return full
        return f"{owner}.{qual}"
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


# -- link tooltips ------------------------------------------------------------------------
def escape_autorefs_tooltips() -> bool:
    """Make mkdocs-autorefs escape the tooltip it builds from a heading after stripping the
    heading's tags (its stripper returns plain text, quotes and ``&`` raw, and autorefs
    puts that between double quotes). Returns whether autorefs had that stripper to wrap
    (if a later version drops it, :func:`broken_attributes` still fails the page)."""
    try:
        from mkdocs_autorefs._internal import references
    except ImportError:
        return False
    stripper = getattr(references, "_html_tag_stripper", None)
    if stripper is None or getattr(stripper, "pfpa_escapes", False):
        return stripper is not None
    strip = stripper.strip
    stripper.strip = lambda html: html_lib.escape(strip(html), quote=True)
    stripper.pfpa_escapes = True
    return True


escape_autorefs_tooltips()


class _Attributes(HTMLParser):
    """Attribute names of every tag of a page that are words but not names: text that
    spilled out of an attribute whose value was ended early by a raw quote. (A lone
    punctuation mark is not text: mkdocs-jupyter's template writes a stray comma into its
    copy buttons, harmless.)"""

    NAME = re.compile(r"^[a-zA-Z_:@][-a-zA-Z0-9_:.@]*$")

    def __init__(self, html: str):
        super().__init__(convert_charrefs=True)
        self.bad: list[str] = []
        self.feed(html)

    def handle_starttag(self, tag, attrs):
        for name, _ in attrs:
            if re.search(r"\w", name) and not self.NAME.match(name):
                self.bad.append(f"<{tag}> attribute {name[:60]!r}")


def broken_attributes(html: str) -> list[str]:
    """Attribute names of a page's tags that are text spilled out of an attribute."""
    return _Attributes(html).bad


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
    """Raise PluginError on an ``.ipynb`` link, a Sphinx role, a broken attribute list or
    a build-machine leak."""
    problems = [f"link to a notebook source (use the lab's page): {a}" for a in ipynb_links(html)]
    problems += [f"Sphinx role shown literally: {m.group(0)}" for m in _ROLE_LEFT.finditer(html)]
    problems += [f"text spilled out of an attribute: {b}" for b in broken_attributes(html)]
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


# -- measured numbers ---------------------------------------------------------------------
MEASUREMENTS_DIR = ROOT / "benchmarks" / "data"
_MEASURED = re.compile(r"\{\{\s*measured(-at)?\s+([\w-]+)(?:\s+([\w.\-]+))?(?:\s+([^\s}]+))?\s*\}\}")
NOTEBOOK_TIMES_MARK = "<!-- pfpa:notebook-times -->"


def _measurements():
    """benchmarks/measurements.py as a module (benchmarks/ is not a package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("pfpa_measurements",
                                                  ROOT / "benchmarks" / "measurements.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def measured_numbers(markdown: str, where: str, data_dir: Path = MEASUREMENTS_DIR) -> str:
    """Replace the ``{{ measured ... }}`` marks of a page (see the module's docstring)."""
    m_mod = _measurements()

    def one(m: re.Match) -> str:
        at, name, key, fmt = m.groups()
        try:
            record = m_mod.read(name, data_dir)
            if at:
                return m_mod.when_and_where(record)
            if key is None:
                raise KeyError(f"{name}: a key is needed")
            value = m_mod.value(record, key)
            return format(value, fmt) if fmt else str(value)
        except (OSError, KeyError, ValueError, IndexError) as exc:
            raise PluginError(f"{where}: {m.group(0)}: {exc}") from exc
    return _MEASURED.sub(one, markdown)


def notebook_times_table(data_dir: Path = MEASUREMENTS_DIR) -> str:
    """The labs' run times (measurement ``notebook_times``, written by
    tests/test_labs.py with ``PFPA_RECORD_MEASUREMENTS=1``) as a Markdown table: each lab,
    its solution, and the totals."""
    m_mod = _measurements()
    record = m_mod.read("notebook_times", data_dir)
    runs = record["values"]["notebooks"]
    rows = ["| Notebook | lab [s] | its solution [s] |", "|---|---:|---:|"]
    labs = sorted(n for n in runs if "/" not in n)
    for lab in labs:
        sol = runs.get(f"solutions/{lab[:-6]}_solutions.ipynb")
        rows.append(f"| {lab[:-6].replace('_', ' ', 1)} | {runs[lab]:.0f} | "
                    f"{'' if sol is None else format(sol, '.0f')} |")
    lab_sum = sum(runs[n] for n in labs)
    sol_sum = sum(v for n, v in runs.items() if "/" in n)
    rows.append(f"| **all {len(labs)} labs** | **{lab_sum:.0f}** | **{sol_sum:.0f}** |")
    v = record["values"]
    return ("\n".join(rows) + f"\n\nMeasured {m_mod.when_and_where(record)}: each notebook "
            f"top to bottom in a fresh kernel, {v['parallel']} at a time; all "
            f"{len(runs)} took {v['wall_s']:.0f} s of wall time together.\n")


_COMPARE_MARK = re.compile(r"<!-- pfpa:compare-table ([\w-]+) -->")


def compare_table(name: str, data_dir: Path = MEASUREMENTS_DIR) -> str:
    """RMS / max tracking error [mm] per controller and frequency (rows) and setting
    (columns) of the ``pfpa compare`` rows in measurement ``name``, with its date."""
    m_mod = _measurements()
    record = m_mod.read(name, data_dir)
    rows = record["values"]["rows"]
    settings = [s for s in ("ideal", "sampled", "realistic") if any(r["setting"] == s for r in rows)]
    cells: dict = {}
    for r in rows:
        cells.setdefault((r["controller"], r["freq_hz"]), {})[r["setting"]] = r
    out = ["| Controller | " + " | ".join(f"{s} RMS / max" for s in settings) + " |",
           "|---|" + "---|" * len(settings)]
    for (controller, freq), by in cells.items():
        vals = [f"{by[s]['rms_mm']:.3g} / {by[s]['max_mm']:.3g}" if s in by else "--"
                for s in settings]
        out.append(f"| {controller.upper()} {freq:.1f} Hz | " + " | ".join(vals) + " |")
    return "\n".join(out) + f"\n\nMeasured {m_mod.when_and_where(record)}.\n"


# -- events -------------------------------------------------------------------------------
def _is_notebook(page) -> bool:
    return page.file.src_uri.endswith(".ipynb")


def on_page_markdown(markdown: str, page, config, files) -> str:  # mkdocs event hook
    if LAB_TABLE_MARK in markdown:
        markdown = markdown.replace(LAB_TABLE_MARK, lab_table(Path(config.docs_dir) / "labs"))
    if NOTEBOOK_TIMES_MARK in markdown:
        markdown = markdown.replace(NOTEBOOK_TIMES_MARK, notebook_times_table())
    markdown = _COMPARE_MARK.sub(lambda m: compare_table(m.group(1)), markdown)
    return measured_numbers(markdown, page.file.src_uri)


def on_page_content(html: str, page, config, files) -> str:  # mkdocs event hook
    html = sphinx_roles_to_refs(html, _page_modules(page))
    if _is_notebook(page):
        html = source_links_to_html(html)
        html = download_button(os.path.basename(page.file.src_uri)) + html
        page.meta.setdefault("hide", ["navigation"])
    return html


_ROOT_LINK = re.compile(r'\b(href|src)="/(?!/)')


def root_links_relative(html: str) -> str:
    """``href="/x"`` and ``src="/x"`` as ``"x"``: for a page at the site's root."""
    return _ROOT_LINK.sub(lambda m: f'{m.group(1)}="', html)


def on_post_template(output: str, template_name: str, config) -> str:  # mkdocs event hook
    if template_name == "404.html":
        output = root_links_relative(output)
    return output


def on_post_page(output: str, page, config) -> str:  # mkdocs event hook
    output = strip_external_loaders(output)
    if "{{ measured" in output:   # a mark in an included snippet: never substituted
        raise PluginError(f"{page.file.src_uri}: a {{{{ measured ... }}}} mark was left in the "
                          "page (marks work in the page's own Markdown, not in snippets)")
    if _is_notebook(page):
        output = local_widget_manager(output, get_relative_url(WIDGET_MANAGER, page.url))
        output = static_widget_views(output)
    check_page(output, page.file.src_uri)
    return output
