#!/usr/bin/env bash
# Install Debian packages for a test's system needs, quietly, as root or through sudo:
#   bash .ci/apt_install.sh "WHAT THEY ARE FOR" PACKAGE...
# Without root or sudo it says what to install and exits 0 (the test that needs them then says so too).
# Used by .ci/install_chromium.sh and .ci/install_ffmpeg.sh, which first check whether the packages are there.
set -euo pipefail
why=$1; shift
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    if ! command -v sudo >/dev/null 2>&1; then
        echo "missing and this is not root: apt-get install -y $* ($why)." >&2
        exit 0
    fi
    SUDO="sudo"
fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "$@" >/dev/null
