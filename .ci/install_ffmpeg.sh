#!/usr/bin/env bash
# Install Debian's FFmpeg shared libraries for the LeRobot round trip (tests/test_lerobot.py): torchcodec,
# lerobot's default video decoder, links to the system's libavcodec/libavformat/libavdevice/... (FFmpeg 4 to 9;
# Debian 12 has 5). Without them lerobot falls back to PyAV, which carries its own FFmpeg, and the torchcodec
# half of the round trip is skipped. The package `ffmpeg` names no version, so it brings whichever FFmpeg this
# Debian release has. Idempotent and quiet: does nothing when libavdevice is already installed.
set -euo pipefail
export PATH="$PATH:/sbin:/usr/sbin"  # ldconfig, for a user whose PATH lacks them
if ldconfig -p 2>/dev/null | grep 'libavdevice\.so\.' >/dev/null; then
    exit 0
fi
bash "$(dirname "$0")/apt_install.sh" "FFmpeg's libraries for torchcodec; PyAV decodes meanwhile" ffmpeg
ldconfig -p | grep -o 'libavcodec\.so\.[0-9]*' | head -1 || true
