#!/usr/bin/env bash
# Refresh docs/assets/widgets/ from the npm package @jupyter-widgets/html-manager: the
# script that renders a lab's saved widget state (the tuning panels of labs 03 and 04)
# on the site, shipped with the site so that a page loaded from file:// or offline asks
# no CDN for it (mkdocs_hooks.py points nbconvert's loader here).
#
# Needs npm and the npm registry (only when refreshing; the files are committed). The
# tarball is checked against the registry's published sha512 pinned below, so a refresh
# gives the same files or fails.
set -euo pipefail
VERSION=1.0.15        # the html-manager of ipywidgets 8.1 (widget protocol 2)
INTEGRITY="sha512-5thBIV6ymNgmPVOHvzx+gGy8ZSKmSazhtGw4/c4xJDVzRhG9PTeQsRjF3FUTopvFi//SABeNz1yp47bCrJ3CQA=="
DEST="$(cd "$(dirname "$0")/.." && pwd)/docs/assets/widgets"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
(cd "$tmp" && npm pack --silent "@jupyter-widgets/html-manager@$VERSION" >/dev/null)
tgz="$tmp/jupyter-widgets-html-manager-$VERSION.tgz"
got="sha512-$(openssl dgst -sha512 -binary "$tgz" | base64 -w0)"
if [ "$got" != "$INTEGRITY" ]; then
    echo "html-manager $VERSION: tarball sha512 $got, expected $INTEGRITY" >&2
    exit 1
fi
tar -xzf "$tgz" -C "$tmp"
rm -rf "$DEST"
mkdir -p "$DEST"
# embed.js: the standalone bundle (no require.js); it renders every widget-view script of
# the page on the window's load event. Its Font Awesome fonts are loaded beside it
# (webpack's automatic public path); woff2 is the first format its CSS offers.
cp "$tmp/package/dist/embed.js" "$tmp/package/dist/embed.js.LICENSE.txt" "$tmp"/package/dist/*.woff2 "$DEST/"
cp "$tmp/package/LICENSE" "$DEST/LICENSE" 2>/dev/null || \
    printf 'BSD-3-Clause (package.json of @jupyter-widgets/html-manager %s)\n' "$VERSION" > "$DEST/LICENSE"
printf '@jupyter-widgets/html-manager %s from the npm registry (%s), by scripts/fetch-widget-manager.sh\n' \
    "$VERSION" "$INTEGRITY" > "$DEST/SOURCE.txt"
ls -l "$DEST"
