#!/usr/bin/env bash
# Install Debian's Chromium and its chromedriver for the headless browser tests:
# the meshcat render test of bcz_lib.viewer (tests/test_viewer.py) and the episode
# browser driven through selenium (tests/test_browse.py, `bcz browse --screenshots`).
# Idempotent and quiet: does nothing when chromium and chromedriver are on PATH.
# Needs root (or sudo) and apt. The rendering-relevant "Recommends" (Mesa, fonts)
# are named explicitly; the rest (printer tools, udev, upower) are skipped.
# chromium-driver comes from the same Debian source as chromium, so the versions match.
set -euo pipefail
if command -v chromium >/dev/null 2>&1 && command -v chromedriver >/dev/null 2>&1; then
    exit 0
fi
bash "$(dirname "$0")/apt_install.sh" "the browser tests" chromium chromium-driver fonts-liberation libgl1-mesa-dri
command -v chromium >/dev/null 2>&1 || exit 0  # not root: apt_install.sh said what to install
chromium --version
chromedriver --version
