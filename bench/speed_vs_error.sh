#!/usr/bin/env bash
# Speed against error of mirror-ball unwrapping, with peers (issue 8).
#
#   bash bench/speed_vs_error.sh            # full grid, writes bench/results/speed_vs_error.*
#   bash bench/speed_vs_error.sh --quick    # small grid, one run each, writes build/speed_vs_error_quick/
#   bash bench/speed_vs_error.sh --help     # all options
#
# Needs a release build (build/mirrorball) and python3 (standard library only).
# Peers are used where installed: pfstools (pfsin, pfspanoramic, pfsoutexr),
# OpenEXR's exrenvmap, and OpenImageIO's oiiotool (to align pfspanoramic's
# lat-long with OpenEXR's before measuring). What is measured and how:
# bench/speed_vs_error.py.
set -euo pipefail
exec python3 "$(dirname "$0")/speed_vs_error.py" "$@"
