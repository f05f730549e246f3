#!/usr/bin/env bash
# mirrorball unwrap vs pfstools' `pfspanoramic mirrorball+polar`, on the same
# ball at the same output size, in one run: times (median of several runs),
# their ratio, and both maps' errors measured with `mirrorball validate`.
#
#   bash bench/compare_pfspanoramic.sh [BUILD_DIR] [WORK_DIR] [RUNS]
#
# Defaults: build, a fresh folder under /tmp, 5 runs. The renders (about a
# minute) are kept in WORK_DIR and reused when it is given again. Needs pfstools (pfsin,
# pfsout, pfspanoramic), oiiotool (OpenImageIO tools) and python3 (JSON and
# medians only); scripts/setup.sh installs them.
#
# The scene: a 24-megapixel photo (6000 x 4000, f = 8333 px: a 50 mm lens on
# a full-frame sensor) of a ball on the optical axis at D/r = 10.2, 820 px in
# radius, rendered twice by `mirrorball render` (its own ray tracer): in a
# direction-coded environment (geometric error) and in a real HDRI
# (tests/data/hdri/courtyard.exr; radiometric error). Output: a 2048 x 1024
# lat-long.
#
# pfspanoramic gets what it expects: the ball cropped tightly (a square of
# 2 x 820 px around the outline circle), converted to PFS once (pfsin; not
# timed). Its time is the command reading the PFS crop and writing the PFS
# map. Ours is `mirrorball unwrap` with the true calibration: the resampling
# alone (report.json timings.resample_s) and the whole command (reading the
# 24 MP EXR, writing the map). Filters compared: our bilinear vs
# `pfspanoramic -i` (bilinear), our adaptive (the default) vs `-i -o 3` (3 x 3
# oversampling, its anti-aliased mode).
#
# Conventions (found with the direction-coded render, see docs/conventions.md): the
# polar output of pfspanoramic is the OpenEXR lat-long mirrored left to right
# (x = W/4 shows -X, not +X; the centre column +Z and the top row +Y agree)
# and texel-centred (lon = pi (1 - 2 (x + 1/2) / W)). The maps are aligned by
# the exact pixel permutation `oiiotool --flop`; the remaining difference of
# the anchoring (texel-centred vs edge-sampled, zero at the centre, half a
# texel = 0.09 deg at the seam) is left in pfspanoramic's error and is far
# below its orthographic error. Both maps are compared on the same
# directions: the validator's rim band is set to ours.
set -euo pipefail

BUILD=${1:-build}
WORK=${2:-$(mktemp -d /tmp/mb_pfs_XXXXXX)}
RUNS=${3:-5}
MB="$BUILD/mirrorball"
HERE=$(cd "$(dirname "$0")/.." && pwd)
ENV_FILE="$HERE/tests/data/hdri/courtyard.exr"
WIDTH=2048
for tool in pfsin pfsout pfspanoramic oiiotool python3; do
  command -v "$tool" >/dev/null || { echo "missing $tool (bash scripts/setup.sh)" >&2; exit 2; }
done
[ -x "$MB" ] || { echo "no $MB: build first" >&2; exit 2; }
mkdir -p "$WORK"
echo "work folder: $WORK ($RUNS runs each)"

now() { date +%s.%N; }
median() { python3 -c 'import sys,statistics; print("%.4f" % statistics.median(float(a) for a in sys.argv[1:]))' "$@"; }
json() { python3 -c 'import json,sys; d=json.load(open(sys.argv[1]))
for k in sys.argv[2].split("."): d=d[int(k)] if k.isdigit() else d[k]
print(d)' "$1" "$2"; }

render() {  # NAME ENV_ARGS... (kept from an earlier run in the same WORK_DIR)
  local name=$1; shift
  [ -f "$WORK/$name.exr" ] && [ -f "$WORK/$name.json" ] && return
  "$MB" render --out "$WORK/$name.exr" "$@" --size 6000x4000 --focal-px 8333 \
    --ball-center 0,0,10.2 --background constant:0.05 --supersample 2 >/dev/null
}
echo "rendering the two 24 MP photos..."
render dir --env-generator direction
render hdri --env "$ENV_FILE"

# The tight square crop around the outline circle, from the truth.
read -r CX CY R < <(python3 -c 'import json,sys; e=json.load(open(sys.argv[1]))["ball"]["outline_ellipse"]
print(e["center_px"][0], e["center_px"][1], e["semi_major_px"])' "$WORK/dir.json")
read -r X0 Y0 SIDE < <(python3 -c 'import sys; cx,cy,r=map(float,sys.argv[1:])
print(round(cx-r+0.5), round(cy-r+0.5), round(2*r))' "$CX" "$CY" "$R")
R=$(printf '%.1f' "$R")
echo "ball: centre ($CX, $CY) px, radius $R px; crop ${SIDE}x${SIDE}+${X0}+${Y0}"

declare -A OURS_RS OURS_WALL PFS_WALL GEO RAD
for scene in dir hdri; do
  oiiotool "$WORK/$scene.exr" --cut "${SIDE}x${SIDE}+${X0}+${Y0}" -o "$WORK/${scene}_crop.exr"
  pfsin "$WORK/${scene}_crop.exr" 2>/dev/null >"$WORK/${scene}_crop.pfs"
done

for filter in bilinear adaptive; do
  if [ "$filter" = bilinear ]; then pfs_opts="-i"; else pfs_opts="-i -o 3"; fi
  for scene in dir hdri; do
    rs=(); wall=(); pw=()
    for ((i = 0; i < RUNS; i++)); do
      out="$WORK/ours_${filter}_$scene"
      t0=$(now)
      "$MB" unwrap "$WORK/$scene.exr" --calib "$WORK/$scene.json" --out "$out" \
        --latlong $WIDTH --no-cube --no-preview --format exr-float --filter $filter --quiet
      t1=$(now)
      rs+=("$(json "$out/report.json" timings.resample_s)")
      wall+=("$(python3 -c "print($t1 - $t0)")")
      t0=$(now)
      # shellcheck disable=SC2086
      pfspanoramic mirrorball+polar -w $WIDTH $pfs_opts <"$WORK/${scene}_crop.pfs" \
        >"$WORK/pfs_${filter}_$scene.pfs"
      t1=$(now)
      pw+=("$(python3 -c "print($t1 - $t0)")")
    done
    OURS_RS[$filter,$scene]=$(median "${rs[@]}")
    OURS_WALL[$filter,$scene]=$(median "${wall[@]}")
    PFS_WALL[$filter,$scene]=$(median "${pw[@]}")

    # pfspanoramic's map in the OpenEXR convention (mirrored left to right).
    pfsout "$WORK/pfs_${filter}_$scene.exr" <"$WORK/pfs_${filter}_$scene.pfs"
    oiiotool "$WORK/pfs_${filter}_$scene.exr" --flop -d float -o "$WORK/pfs_${filter}_${scene}_exr.exr"
    rim=$(printf '%.2f' "$(json "$out/report.json" resampling.rim_band_deg)")
    for who in ours pfs; do
      if [ $who = ours ]; then map="$out/latlong.exr"; else map="$WORK/pfs_${filter}_${scene}_exr.exr"; fi
      "$MB" validate --truth "$WORK/$scene.json" --map "$map" --projection latlong \
        --rim-band-deg "$rim" --json "$WORK/val_${who}_${filter}_$scene.json" >/dev/null
      if [ $scene = dir ]; then
        GEO[$who,$filter]=$(json "$WORK/val_${who}_${filter}_$scene.json" map.geometric.error_deg.weighted_median)
        GEO[$who,$filter,p95]=$(json "$WORK/val_${who}_${filter}_$scene.json" map.geometric.error_deg.weighted_p95)
      else
        RAD[$who,$filter]=$(json "$WORK/val_${who}_${filter}_$scene.json" map.radiometric.relative_error.weighted_median)
        RAD[$who,$filter,p95]=$(json "$WORK/val_${who}_${filter}_$scene.json" map.radiometric.relative_error.weighted_p95)
      fi
    done
  done
done

echo
echo "24 MP photo (ball radius $R px) -> ${WIDTH} x $((WIDTH / 2)) lat-long; medians of $RUNS runs;"
echo "errors: weighted medians (p95) over the directions the ball shows outside the rim band ($rim deg)"
printf '%-9s %-22s %10s %10s %8s %18s %18s\n' filter tool "resample" "command" "ratio" "geometric deg" "radiometric"
for filter in bilinear adaptive; do
  if [ "$filter" = bilinear ]; then pfs_name="pfspanoramic -i"; else pfs_name="pfspanoramic -i -o 3"; fi
  ours=${OURS_RS[$filter,hdri]}
  pfs=${PFS_WALL[$filter,hdri]}
  ratio=$(python3 -c "print('%.1f' % ($pfs / $ours))")
  printf '%-9s %-22s %9ss %9ss %8s %18s %18s\n' "$filter" "mirrorball unwrap" "$ours" \
    "${OURS_WALL[$filter,hdri]}" "1" \
    "$(printf '%.4f (%.4f)' "${GEO[ours,$filter]}" "${GEO[ours,$filter,p95]}")" \
    "$(printf '%.2f%% (%.1f%%)' "$(python3 -c "print(100*${RAD[ours,$filter]})")" "$(python3 -c "print(100*${RAD[ours,$filter,p95]})")")"
  printf '%-9s %-22s %10s %9ss %7sx %18s %18s\n' "" "$pfs_name" "-" "$pfs" "$ratio" \
    "$(printf '%.3f (%.3f)' "${GEO[pfs,$filter]}" "${GEO[pfs,$filter,p95]}")" \
    "$(printf '%.2f%% (%.1f%%)' "$(python3 -c "print(100*${RAD[pfs,$filter]})")" "$(python3 -c "print(100*${RAD[pfs,$filter,p95]})")")"
done
echo "resample: report.json timings.resample_s; command: wall time of the whole command (ours reads"
echo "the 24 MP EXR, pfspanoramic the PFS crop); ratio: pfspanoramic's command / our resample"
echo "(courtyard photo); load average: $(cut -d' ' -f1-3 /proc/loadavg)"
