#!/usr/bin/env bash
# Sets up and builds (scripts/setup.sh), then runs the main job on a bundled
# sample photo and says where the results are.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
out=out/demo
mkdir -p "$out"
./build/mirrorball --version
# The main job: find and fit the ball, unwrap into lat-long + cube (+ angular),
# previews, an overlay of the fit and report.json.
./build/mirrorball unwrap samples/photos/tokyo.jpg --out "$out" --angular 512
# A conversion between map types of a bundled HDR environment.
./build/mirrorball convert samples/hdri/courtyard.exr --out "$out" --cube 256 \
  --cube-layout vcross --preview
echo "demo: results are in $out/ (latlong.exr, cube.exr, angular.exr, *_preview.png,"
echo "      overlay.png with the fitted outline, report.json; cube_vcross.exr from convert)"
