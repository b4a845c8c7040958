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
    // KaTeX 0.16.4 lacks \dddot (MathJax, which Jupyter uses, has it): three dots over
    // the argument, as the paper and the labs write the third derivative.
    macros: {"\\dddot": "\\overset{\\cdot\\cdot\\cdot}{#1}"},
    throwOnError: false
  });
}
if (typeof document$ !== "undefined") {
  document$.subscribe(pfpaRenderMath);
} else {
  document.addEventListener("DOMContentLoaded", pfpaRenderMath);
}
