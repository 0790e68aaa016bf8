#!/usr/bin/env bash
# Installs what the demo's screenshot test needs to render without a display or a GPU:
# an X server in memory (Xvfb), Mesa's software Vulkan driver (lavapipe), and the X11
# libraries winit opens at run time.
# Best effort: it does nothing where the tools are already there, and only says what is
# missing where it cannot install (not root, or no apt); the test then skips with a message.
set -uo pipefail

PACKAGES="xvfb mesa-vulkan-drivers libvulkan1 libx11-xcb1 libxcursor1 libxrandr2 libxi6 libxkbcommon-x11-0"

ready() {
    command -v Xvfb >/dev/null 2>&1 &&
        ls /usr/share/vulkan/icd.d/*.json >/dev/null 2>&1 &&
        for lib in libvulkan.so.1 libxkbcommon-x11.so.0 libXcursor.so.1 libXrandr.so.2 libXi.so.6; do
            ldconfig -p | grep -q "$lib" || return 1
        done
}

if ready; then
    exit 0
fi
if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null 2>&1; then
    echo "ci/install-demo-deps.sh: Xvfb or a Vulkan driver is missing and cannot be installed here (needs root and apt-get); the demo screenshot test will skip" >&2
    exit 0
fi
export DEBIAN_FRONTEND=noninteractive
# shellcheck disable=SC2086
if ! apt-get install -y --no-install-recommends $PACKAGES >/dev/null 2>&1; then
    apt-get update >/dev/null && apt-get install -y --no-install-recommends $PACKAGES >/dev/null \
        || echo "ci/install-demo-deps.sh: apt-get could not install xvfb and mesa-vulkan-drivers; the demo screenshot test will skip" >&2
fi
exit 0
