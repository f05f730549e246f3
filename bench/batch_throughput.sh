#!/usr/bin/env bash
# Throughput of `mirrorball batch`: captures per minute with --jobs 1 and
# --jobs 2 on this machine, the median of several runs, and their ratio.
#
#   bash bench/batch_throughput.sh                 # 4 single 6-MP photos, 3 runs each
#   N=8 RUNS=5 bash bench/batch_throughput.sh
#   FRAMES=5 bash bench/batch_throughput.sh        # 5-frame brackets (needs bracket support)
#   CALIB=1 bash bench/batch_throughput.sh         # with the render's truth as calibration
#
# Each capture is a 3000 x 2000 render (`mirrorball render`: sky with a sun,
# ball radius about 590 px, shot noise) with its own ball position and
# environment rotation. Without CALIB the job detects and fits the ball, as
# for a single photo without a rig calibration. Every run writes into a fresh
# folder (nothing is skipped). Renders are cached in $WORK between calls.
set -euo pipefail
cd "$(dirname "$0")/.."

N=${N:-4}
RUNS=${RUNS:-3}
FRAMES=${FRAMES:-1}
CALIB=${CALIB:-0}
BIN=${BIN:-build/mirrorball}
WORK=${WORK:-/tmp/mb_batch_throughput}
[[ -x $BIN ]] || { echo "batch_throughput.sh: build $BIN first" >&2; exit 2; }

inputs=$WORK/inputs_f$FRAMES
mkdir -p "$inputs"
if ((FRAMES > 1)); then
  # Exposure times one stop apart from 1/8 s (5 frames: 1/8 ... 2 s).
  times=$(awk -v n="$FRAMES" 'BEGIN { for (i = 0; i < n; i++) printf "%s%g", (i ? "," : ""), 0.125 * 2 ^ i }')
fi
for ((i = 0; i < N; i++)); do
  name=$inputs/cap$i.jpg
  exposure=(--exposure 0.5)
  ((FRAMES > 1)) && exposure=(--bracket "$times")
  if [[ ! -f $inputs/cap$i.json ]]; then
    "$BIN" render --out "$name" --env-generator sky --size 3000x2000 --focal-px 3500 \
      --ball-pixel $((1300 + 40 * i)),$((950 + 30 * i)) --distance-ratio 6 \
      --env-rotate $((37 * i)),0,0 --background constant:0.1 --noise 20000,0.001 --seed "$i" \
      --supersample 2 "${exposure[@]}" >/dev/null
  fi
done

manifest=$WORK/manifest_f${FRAMES}_c$CALIB.jsonl
: >"$manifest"
for ((i = 0; i < N; i++)); do
  if ((FRAMES > 1)); then
    photos=""
    for ((f = 0; f < FRAMES; f++)); do photos+="${photos:+, }\"inputs_f$FRAMES/cap${i}_$f.jpg\""; done
  else
    photos="\"inputs_f$FRAMES/cap$i.jpg\""
  fi
  calib=""
  ((CALIB)) && calib=", \"calib\": \"inputs_f$FRAMES/cap$i.json\""
  echo "{\"id\": \"cap$i\", \"photos\": [$photos]$calib}" >>"$manifest"
done

megapixels=$(awk -v f="$FRAMES" 'BEGIN { print 6 * f }')
echo "batch_throughput: $N captures of $FRAMES x 6 MP ($megapixels MP each), calib=$CALIB," \
  "$RUNS runs per setting, $(nproc) cores, load average $(cut -d' ' -f1-3 /proc/loadavg)"
printf "%-8s %10s %10s %10s %16s\n" jobs median_s min_s max_s captures_per_min

declare -A median
for jobs in 1 2; do
  secs=()
  for ((r = 0; r < RUNS; r++)); do
    out=$WORK/out_j${jobs}_r$r
    rm -rf "$out"
    start=$(date +%s.%N)
    "$BIN" batch "$manifest" --out "$out" --jobs "$jobs" --quiet
    end=$(date +%s.%N)
    secs+=("$(awk -v a="$start" -v b="$end" 'BEGIN { printf "%.3f", b - a }')")
    rm -rf "$out"
  done
  sorted=($(printf '%s\n' "${secs[@]}" | sort -g))
  med=${sorted[$((RUNS / 2))]}
  median[$jobs]=$med
  printf "%-8s %10s %10s %10s %16.2f\n" "$jobs" "$med" "${sorted[0]}" "${sorted[$((RUNS - 1))]}" \
    "$(awk -v n="$N" -v s="$med" 'BEGIN { print 60 * n / s }')"
done
awk -v a="${median[1]}" -v b="${median[2]}" \
  'BEGIN { printf "speed-up of --jobs 2 over --jobs 1 (ratio of medians): %.2f\n", a / b }'
