#!/usr/bin/env bash
# Peak memory (maximum resident set size) of `mirrorball unwrap` on photos of
# several sizes, to lat-long 2048 + cube 512 (the issue's target: < 1.5 GB at
# 24 megapixels). Renders each photo once (8-bit JPEG, a centred chrome ball at
# 10 radii), then runs the whole job (detection + fit + maps + previews) and
# the job with a given calibration (--calib: no detection), each under
# /usr/bin/time -v. Prints a table; the work folder is removed at the end.
#
#   bash bench/peak_memory.sh                 # 6, 12 and 24 megapixels
#   bash bench/peak_memory.sh 3000x2000 ...   # other sizes
set -euo pipefail
cd "$(dirname "$0")/.."
bin=build/mirrorball
[[ -x $bin ]] || bash scripts/setup.sh
[[ -x /usr/bin/time ]] || { echo "peak_memory.sh: needs /usr/bin/time (package 'time')" >&2; exit 1; }
sizes=("$@")
((${#sizes[@]})) || sizes=(3000x2000 4243x2828 6000x4000)
work=$(mktemp -d "${TMPDIR:-/tmp}/mb_peak_memory.XXXXXX")
trap 'rm -rf "$work"' EXIT

peak_mb() {  # command... -> peak RSS in MB
  /usr/bin/time -v "$@" 2> "$work/time.txt" > /dev/null ||
    { cat "$work/time.txt" >&2; return 1; }
  awk -F: '/Maximum resident set size/ {printf "%.0f", $2 / 1024}' "$work/time.txt"
}

printf "%-10s %6s %14s %14s %14s %10s\n" size MP "render MB" "unwrap MB" "+calib MB" "B/pixel"
for size in "${sizes[@]}"; do
  w=${size%x*}
  h=${size#*x}
  photo="$work/photo_$size.jpg"
  render_mb=$(peak_mb "$bin" render --out "$photo" --size "$size" --supersample 1 \
    --env-generator sky --background constant:0.05 --ball-pixel "$((w / 2)),$((h / 2))" \
    --distance-ratio 10 --reflectance fresnel:1.5,3)
  full_mb=$(peak_mb "$bin" unwrap "$photo" --out "$work/maps_$size" --latlong 2048 --cube 512 \
    --quiet)
  calib_mb=$(peak_mb "$bin" unwrap "$photo" --calib "${photo%.jpg}.json" \
    --out "$work/maps_calib_$size" --latlong 2048 --cube 512 --quiet)
  mp=$(awk -v w="$w" -v h="$h" 'BEGIN {printf "%.1f", w * h / 1e6}')
  per_px=$(awk -v m="$full_mb" -v w="$w" -v h="$h" 'BEGIN {printf "%.1f", m * 1048576 / (w * h)}')
  printf "%-10s %6s %14s %14s %14s %10s\n" "$size" "$mp" "$render_mb" "$full_mb" "$calib_mb" \
    "$per_px"
  rm -rf "$work/maps_$size" "$work/maps_calib_$size" "$photo"
done
echo "(peak RSS of the whole process; B/pixel = unwrap peak / photo pixels)"
