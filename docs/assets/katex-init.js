// Render the math of every page (Markdown pages via pymdownx.arithmatex in generic mode,
// and the notebooks' Markdown cells) with the KaTeX copy shipped in docs/assets/katex:
// no request leaves the site. Material's instant navigation re-runs this on each page.
function pfpaRenderMath() {
  if (typeof renderMathInElement !== "function") { return; }
  renderMathInElement(document.body, {
    delimiters: [
      {left: "$$", right: "$$", display: true},
      {left: "\\[", right: "\\]", display: true},
      {left: "\\(", right: "\\)", display: false},
      {left: "$", right: "$", display: false}
    ],
    ignoredClasses: ["highlight", "jp-OutputArea"],
    throwOnError: false
  });
}
if (typeof document$ !== "undefined") {
  document$.subscribe(pfpaRenderMath);
} else {
  document.addEventListener("DOMContentLoaded", pfpaRenderMath);
}
