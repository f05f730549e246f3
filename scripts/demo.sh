#!/usr/bin/env bash
# Sets up and builds (scripts/setup.sh), then runs the main job on a bundled
# sample and says where the results are.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
out=out/demo
mkdir -p "$out"
./build/mirrorball --version
./build/mirrorball convert samples/hdri/courtyard.exr --out "$out" \
  --latlong 1024 --cube 256 --angular 512 --spheremap 512 --preview
echo "demo: results are in $out/ (EXR maps and *_preview.png)"
