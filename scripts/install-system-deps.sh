#!/usr/bin/env bash
# Install the Debian packages the firmware and docs tests need (host compiler for the
# firmware's host build and the simavr harnesses, AVR toolchain, Arduino core, simavr,
# headless Chromium). Runs only as root with apt-get; on a
# laptop without root it prints what to install and leaves the tests to skip.
set -euo pipefail
pkgs="gcc g++ make gcc-avr binutils-avr avr-libc arduino-core-avr simavr libsimavr-dev libelf-dev pkg-config chromium"
need=""
for p in $pkgs; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || need="$need $p"
done
if [ -z "$need" ]; then
    exit 0
fi
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
    echo "installing system packages:$need"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends $need >/dev/null
else
    echo "note: missing system packages:$need" >&2
    echo "      (sudo apt-get install$need) -- the tests that need them will skip" >&2
fi
