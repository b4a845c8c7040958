"""mkdocs hooks for the pfpa_blocks site (listed under ``hooks:`` in mkdocs.yml).

nbconvert's HTML template, which mkdocs-jupyter uses for the labs, carries two loaders
that point outside the site: a MathJax ``<script src="">`` (empty: math is rendered by
the KaTeX copy in docs/assets/katex instead) and a module script that imports Mermaid
from a CDN when a notebook contains a Mermaid diagram (ours contain none). Both are
removed from every page so that a built page requests nothing from outside the site.

Links between pages written in a notebook's Markdown cells as ``../theory.md`` (so they
also work inside Jupyter) are not rewritten by mkdocs; on notebook pages they are turned
into the built ``.html`` pages here.
"""
from __future__ import annotations

import re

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


_MD_LINK = re.compile(r'href="(?![a-z]+:|/|#)([^"#]+?)\.md(#[^"]*)?"')


def md_links_to_html(html: str) -> str:
    """Point relative ``*.md`` links at the built ``*.html`` pages."""
    return _MD_LINK.sub(lambda m: f'href="{m.group(1)}.html{m.group(2) or ""}"', html)


def on_post_page(output: str, page, config) -> str:  # mkdocs event hook
    output = strip_external_loaders(output)
    if page.file.src_uri.endswith(".ipynb"):
        output = md_links_to_html(output)
    return output
