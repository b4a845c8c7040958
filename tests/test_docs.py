"""The documentation site: ``mkdocs build --strict`` passes, no page links or loads
anything outside the site (except cited references), headless Chromium renders the
home page and a lab page (title, figure, math) offline, each lab page offers its
notebook for download, the solutions stay off the site, the course plan lists every lab
and the search index holds prose only. tests/test_site_browser.py checks every page in
Chromium.

The labs are rendered from the copies that tests/test_labs.py executed
(:mod:`labs_support`), written into a temporary copy of docs/ and built with
``PFPA_DOCS_EXECUTE=false``, so each notebook runs once per session.
"""
from __future__ import annotations

import base64
import re
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import pytest

import labs_support
from chromium_pages import Chromium
from conftest import require_tools

ROOT = labs_support.ROOT
#: External addresses a page may link to: cited references only (none at present).
ALLOWED_EXTERNAL: tuple[str, ...] = ()
LAB_PAGE = "labs/01_modeling.html"


@pytest.fixture(scope="module")
def site():
    build = labs_support.built_site()
    return build.root, build


def test_mkdocs_build_strict(site):
    _, proc = site
    log = proc.log
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{log[-5000:]}"
    warnings = [ln for ln in log.splitlines() if "WARNING" in ln and "IPKernelApp" not in ln]
    assert not warnings, "\n".join(warnings)


class _Refs(HTMLParser):
    def __init__(self):
        super().__init__()
        self.refs = []

    def handle_starttag(self, tag, attrs):
        for key, value in attrs:
            if key in ("href", "src", "srcset", "data", "action") and value:
                self.refs.append((tag, key, value))


def test_no_page_links_outside_the_site(site):
    root, proc = site
    assert proc.returncode == 0
    bad = []
    for page in root.rglob("*.html"):
        parser = _Refs()
        parser.feed(page.read_text(encoding="utf-8"))
        for tag, key, value in parser.refs:
            if re.match(r"^(https?:)?//", value) and not value.startswith(ALLOWED_EXTERNAL or "\0"):
                bad.append(f"{page.relative_to(root)}: <{tag} {key}={value!r}>")
    for css in root.rglob("*.css"):
        for url in re.findall(r"url\((['\"]?)(https?:)?//", css.read_text(encoding="utf-8",
                                                                           errors="replace")):
            bad.append(f"{css.relative_to(root)}: url() outside the site")
    assert not bad, "pages reference addresses outside the site:\n" + "\n".join(bad[:30])


def test_internal_links_resolve(site):
    root, proc = site
    assert proc.returncode == 0
    from urllib.parse import unquote, urlsplit
    broken = []
    for page in root.rglob("*.html"):
        if page.name == "404.html":   # served from the site root: absolute links
            continue
        parser = _Refs()
        parser.feed(page.read_text(encoding="utf-8"))
        for tag, key, value in parser.refs:
            if key not in ("href", "src") or re.match(r"^([a-z]+:|/|#)", value):
                continue
            target = unquote(urlsplit(value).path)
            if target and not (page.parent / target).exists():
                broken.append(f"{page.relative_to(root)}: <{tag} {key}={value!r}>")
    assert not broken, "links to missing files:\n" + "\n".join(broken[:30])


def test_every_public_module_has_an_api_page(site):
    root, proc = site
    assert proc.returncode == 0
    import pfpa_blocks
    pkg = Path(pfpa_blocks.__file__).parent
    modules = sorted(str(p.relative_to(pkg).with_suffix("")) for p in pkg.rglob("*.py")
                     if not p.stem.startswith("_"))
    modules += sorted(str(p.parent.relative_to(pkg)) + "/index" for p in pkg.rglob("__init__.py")
                      if p.parent != pkg)
    missing = [m for m in modules if not (ROOT / "docs" / "api" / f"{m}.md").exists()]
    assert not missing, f"public modules without an API page in docs/api/: {missing}"


#: Public names left off the API pages on purpose, with the reason shown on the page.
API_EXCLUDED: set = set()


def test_api_reference_covers_every_public_function_and_class(site):
    root, proc = site
    assert proc.returncode == 0
    import importlib
    import inspect
    import pkgutil

    import pfpa_blocks
    names = []
    for info in pkgutil.walk_packages(pfpa_blocks.__path__, "pfpa_blocks."):
        if any(part.startswith("_") for part in info.name.split(".")):
            continue
        mod = importlib.import_module(info.name)
        for name, obj in vars(mod).items():
            if (not name.startswith("_") and (inspect.isfunction(obj) or inspect.isclass(obj))
                    and getattr(obj, "__module__", None) == info.name):
                names.append(f"{info.name}.{name}")
    html = "\n".join(p.read_text(encoding="utf-8") for p in (root / "api").rglob("*.html"))
    missing = [n for n in names if f'id="{n}"' not in html and n not in API_EXCLUDED]
    assert not missing, f"public names missing from the API reference: {missing}"


def _check_png(path: Path) -> None:
    import matplotlib.image as mpimg
    import numpy as np

    assert path.exists() and path.stat().st_size > 5000, f"no screenshot at {path}"
    img = mpimg.imread(path)
    assert img.shape[0] >= 800 and img.shape[1] >= 1200
    rgb = img[..., :3]
    assert float(rgb.std()) > 0.05, "screenshot is (nearly) uniform: the page did not render"
    assert float((rgb.mean(axis=2) < 0.5).mean()) > 0.01, "screenshot has almost no ink"


@pytest.mark.parametrize("page, title, figure", [
    ("index.html", "pfpa_blocks", r'<img[^>]+src="assets/block-diagram\.svg"'),
    (LAB_PAGE, "Modeling", r'<img[^>]+src="data:image/png;base64,'),
])
def test_chromium_renders_page(site, tmp_path, page, title, figure):
    require_tools("chromium")
    root, proc = site
    assert proc.returncode == 0
    # tall enough for the lab page's first figures to be in the picture
    height = 900 if page == "index.html" else 2600
    shot = tmp_path / (Path(page).stem + ".png")
    with Chromium("chromium", width=1280, height=height) as browser:
        browser.open((root / page).as_uri())
        html = browser.evaluate("document.documentElement.outerHTML")
        browser.screenshot(shot)
    m = re.search(r"<title>(.*?)</title>", html, re.S)
    assert m and title in m.group(1), f"title of {page}: {m and m.group(1)!r}"
    assert re.search(r"<h1[^>]*>", html), f"{page} has no heading"
    figs = re.findall(figure, html)
    assert figs, f"{page} shows no figure"
    if page == LAB_PAGE:
        b64 = re.search(r'src="data:image/png;base64,([^"]+)"', html).group(1)
        assert base64.b64decode(b64)[:8] == b"\x89PNG\r\n\x1a\n"
    else:
        assert (root / "assets" / "block-diagram.svg").exists()
    # The math was typeset by the KaTeX copy shipped with the site (scripts ran offline).
    if page == LAB_PAGE:
        assert 'class="katex"' in html, "KaTeX did not typeset the lab page's math"
    _check_png(shot)


@pytest.mark.parametrize("lab", labs_support.notebooks(), ids=lambda p: p.name)
def test_each_lab_page_offers_its_notebook_for_download(site, lab):
    root, proc = site
    assert proc.returncode == 0
    html = (root / "labs" / f"{lab.stem}.html").read_text(encoding="utf-8")
    assert re.search(rf'<a [^>]*href="{re.escape(lab.name)}" download', html), \
        f"labs/{lab.stem}.html has no download link for {lab.name}"
    assert (root / "labs" / lab.name).is_file(), "the notebook is not beside its page"


def test_solutions_stay_off_the_site(site):
    root, proc = site
    assert proc.returncode == 0
    assert labs_support.solutions(), "no solution notebooks to keep off the site"
    leaked = [str(p.relative_to(root)) for p in root.rglob("*") if "solution" in p.name.lower()]
    assert not leaked, f"solutions published: {leaked}"
    index = (root / "search" / "search_index.json").read_text(encoding="utf-8")
    assert "Instructor's pack; not for students" not in index


def test_course_plan_lists_every_lab(site):
    root, proc = site
    assert proc.returncode == 0
    html = (root / "course-plan.html").read_text(encoding="utf-8")
    missing = [p.name for p in labs_support.notebooks() if f'href="labs/{p.stem}.html"' not in html]
    assert not missing, f"the course plan misses {missing}"
    assert "(not stated)" not in html, "a lab's first cell lacks a field the course plan shows"


def test_search_index_holds_prose_only(site):
    import json

    root, proc = site
    assert proc.returncode == 0
    docs = json.loads((root / "search" / "search_index.json").read_text(encoding="utf-8"))["docs"]
    text = "\n".join(d["title"] + "\n" + d["text"] for d in docs)
    for junk, why in (("¶", "heading anchors"), ("Copied!", "copy buttons"),
                      ("\\frac", "TeX"), ("\\dot", "TeX"), ("import numpy", "notebook code"),
                      ("plt.subplots", "notebook code"), (":class:", "Sphinx roles"),
                      ("Field('controller'", "an attribute's long value")):
        assert junk not in text, f"the search index holds {why} ({junk!r})"
    longest = max(len(d["text"]) for d in docs)
    assert longest < 20000, f"a search entry of {longest} characters (a long table?)"
    labs = [d for d in docs if d["location"].startswith("labs/") and d["text"].strip()]
    assert labs, "the lab pages' prose is not in the search index"


def test_readme_names_make_labs_beside_demo_and_test():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = re.search(r"```bash\n(.*?)```", readme, re.S).group(1)
    assert all(f"make {t}" in block for t in ("demo", "test", "labs")), block
    dry = subprocess.run(["make", "-n", "-B", "labs"], cwd=ROOT, capture_output=True, text=True)
    assert dry.returncode == 0, dry.stderr
    assert ".[labs]" in dry.stdout and "jupyter lab" in dry.stdout, dry.stdout
