#!/usr/bin/env bash
# Install Debian's Chromium for the headless render test of bcz_lib.viewer
# (tests/test_viewer.py::test_static_html_renders_in_headless_chromium).
# Idempotent and quiet: does nothing when chromium is already on PATH.
# Needs root (or sudo) and apt. The rendering-relevant "Recommends" (Mesa, fonts)
# are named explicitly; the rest (printer tools, udev, upower) are skipped.
set -euo pipefail
if command -v chromium >/dev/null 2>&1; then
    exit 0
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    if ! command -v sudo >/dev/null 2>&1; then
        echo "chromium is missing and this is not root: install Debian's chromium (apt-get install -y chromium) for the viewer test." >&2
        exit 0
    fi
    SUDO="sudo"
fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends \
    chromium fonts-liberation libgl1-mesa-dri >/dev/null
chromium --version
