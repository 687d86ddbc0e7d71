#!/usr/bin/env bash
# The Debian packages the workspace needs to build, installed if missing: the profiler's
# GigE Vision driver links Debian's aravis 0.8 (libaravis-dev; its pkg-config file also
# needs libusb-1.0-0-dev, which bookworm's libaravis-dev does not pull in). Debian 12 or
# later; run as root (or with sudo). Idempotent: nothing is fetched when all are present.
set -euo pipefail
packages=(pkg-config libaravis-dev libusb-1.0-0-dev)
missing=()
for p in "${packages[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if ((${#missing[@]})); then
    sudo=()
    [[ $(id -u) == 0 ]] || sudo=(sudo)
    export DEBIAN_FRONTEND=noninteractive
    "${sudo[@]}" apt-get update -qq
    "${sudo[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
