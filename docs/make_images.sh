#!/usr/bin/env bash
# Regenerates the README's images in docs/images from the paper's scenario (seed 0).
# Needs the package with its viz and browser extras, and Chromium (Debian: chromium).
set -euo pipefail
cd "$(dirname "$0")/.."
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for s in sw dec cen; do ism-robot run --strategy "$s" --engine fast --out "$work/$s.npz" --no-progress; done
ism-robot figures --out docs/images --formats png --runs "$work/sw.npz" "$work/dec.npz" "$work/cen.npz"
ism-robot replay "$work/sw.npz" --html "$work/replay.html" --screenshot docs/images/replay.png --at 7
