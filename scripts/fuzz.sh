#!/usr/bin/env bash
# Builds the libFuzzer harnesses (clang, ASan + UBSan, in build-fuzz/) and runs
# each for SECONDS (default 60), starting from the corpus kept in
# fuzz/corpus/<harness>/ (new interesting inputs go to build-fuzz/corpus/).
#
#   bash scripts/fuzz.sh           # 60 s per harness
#   bash scripts/fuzz.sh 20        # the CI run
#
# A crash, a hang (> 30 s per input; the instrumented build runs the detector
# ~40 times slower than a release build), a sanitizer report or a violated
# property stops the harness and leaves the input in build-fuzz/artifacts/;
# the script then exits non-zero. Keep such an input, once fixed, in
# fuzz/regressions/<harness>/: the test suite replays it (fuzz_replay_test).
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-60}
[[ $seconds =~ ^[0-9]+$ ]] || { echo "fuzz.sh: SECONDS must be a whole number" >&2; exit 2; }

bash scripts/setup.sh --fuzz
mkdir -p build-fuzz/artifacts
# The image harness writes each input to a file: in memory when possible.
[[ -d /dev/shm && -w /dev/shm ]] && export TMPDIR=/dev/shm
export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
status=0
for harness in image_detect json geometry; do
  mkdir -p "build-fuzz/corpus/$harness"
  echo "fuzz.sh: $harness for $seconds s"
  # A fixed seed (FUZZ_SEED, default 1): a run explores the same inputs in the
  # same order, so a CI run only fails on what a run of its length finds.
  if ! build-fuzz/fuzz/fuzz_$harness -seed="${FUZZ_SEED:-1}" -max_total_time="$seconds" \
      -timeout=30 -rss_limit_mb=2560 \
      -max_len=65536 -print_final_stats=1 -artifact_prefix="build-fuzz/artifacts/$harness-" \
      "build-fuzz/corpus/$harness" "fuzz/corpus/$harness" 2> "build-fuzz/$harness.log"; then
    echo "fuzz.sh: $harness FOUND A PROBLEM (build-fuzz/$harness.log, build-fuzz/artifacts/):" >&2
    grep -E "ERROR|SUMMARY|check failed|Test unit written" "build-fuzz/$harness.log" | head -20 >&2
    status=1
  else
    grep -E "stat::number_of_executed_units|stat::peak_rss_mb" "build-fuzz/$harness.log" |
      sed "s/^/fuzz.sh: $harness /"
  fi
done
exit $status
