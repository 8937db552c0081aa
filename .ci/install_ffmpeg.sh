#!/usr/bin/env bash
# Install Debian's FFmpeg shared libraries for the LeRobot round trip (tests/test_lerobot.py): torchcodec,
# lerobot's default video decoder, links to the system's libavcodec/libavformat/libavdevice/... (FFmpeg 4 to 9;
# Debian 12 has 5). Without them lerobot falls back to PyAV, which carries its own FFmpeg, and the torchcodec
# half of the round trip is skipped. The package `ffmpeg` names no version, so it brings whichever FFmpeg this
# Debian release has. Idempotent and quiet: does nothing when libavdevice is already installed.
set -euo pipefail
if ldconfig -p 2>/dev/null | grep -q 'libavdevice\.so\.'; then
    exit 0
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    if ! command -v sudo >/dev/null 2>&1; then
        echo "FFmpeg's shared libraries are missing and this is not root: install Debian's ffmpeg (apt-get install -y ffmpeg) for torchcodec; PyAV decodes meanwhile." >&2
        exit 0
    fi
    SUDO="sudo"
fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends ffmpeg >/dev/null
ldconfig -p | grep -o 'libavcodec\.so\.[0-9]*' | head -1
