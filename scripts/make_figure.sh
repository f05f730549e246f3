#!/usr/bin/env bash
# Makes the README's picture from a bundled sample: the photo, the overlay of
# the fitted outline and the lat-long preview, side by side, in
# docs/images/tokyo.jpg. Needs the build (bash scripts/setup.sh) and oiiotool
# (openimageio-tools, which setup.sh installs).
set -euo pipefail
cd "$(dirname "$0")/.."
work=out/figure
height=300  # px of each panel
./build/mirrorball unwrap samples/photos/tokyo.jpg --out "$work" --quiet
mkdir -p docs/images
oiiotool samples/photos/tokyo.jpg --resize "0x$height" \
  "$work/overlay.png" --resize "0x$height" --mosaic:pad=6 2x1 \
  "$work/latlong_preview.png" --resize "0x$height" --mosaic:pad=6 2x1 \
  --attrib Compression jpeg:85 -o docs/images/tokyo.jpg
echo "make_figure: wrote docs/images/tokyo.jpg (photo, fitted outline, lat-long preview)"
