#!/usr/bin/env bash
# Installs what the demo's screenshot test needs to render without a display or a GPU:
# an X server in memory (Xvfb) and Mesa's software Vulkan driver (lavapipe).
# Best effort: it does nothing where the tools are already there, and only says what is
# missing where it cannot install (not root, or no apt); the test then skips with a message.
set -uo pipefail

have_vulkan() {
    ls /usr/share/vulkan/icd.d/*.json >/dev/null 2>&1 && ldconfig -p | grep -q libvulkan.so.1
}

if command -v Xvfb >/dev/null 2>&1 && have_vulkan; then
    exit 0
fi
if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null 2>&1; then
    echo "ci/install-demo-deps.sh: Xvfb or a Vulkan driver is missing and cannot be installed here (needs root and apt-get); the demo screenshot test will skip" >&2
    exit 0
fi
export DEBIAN_FRONTEND=noninteractive
if ! apt-get install -y --no-install-recommends xvfb mesa-vulkan-drivers libvulkan1 xauth >/dev/null; then
    apt-get update >/dev/null && apt-get install -y --no-install-recommends xvfb mesa-vulkan-drivers libvulkan1 xauth >/dev/null \
        || echo "ci/install-demo-deps.sh: apt-get could not install xvfb and mesa-vulkan-drivers; the demo screenshot test will skip" >&2
fi
exit 0
