#!/usr/bin/env bash
# Sets up (packages + build) and runs the whole test suite with CTest.
#
#   bash scripts/test.sh              # release build, all tests
#   bash scripts/test.sh --sanitize   # ASan + UBSan build, all tests
#   bash scripts/test.sh --ci         # format check, release tests, then sanitizer tests
#
# Exits non-zero when any test (or the format check) fails.
set -euo pipefail
cd "$(dirname "$0")/.."

run_suite() {  # $1 = setup.sh flag (empty for release), $2 = build dir
  bash scripts/setup.sh $1
  local jobs
  jobs=$(nproc 2>/dev/null || echo 2)
  (cd "$2" && ctest --output-on-failure -j "$jobs" --timeout 600)
}

case "${1:-}" in
  "") run_suite "" build ;;
  --sanitize)
    export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1
    export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
    run_suite --sanitize build-asan ;;
  --ci)
    bash scripts/setup.sh --deps-only
    bash scripts/check_format.sh
    run_suite "" build
    ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 \
    UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
      run_suite --sanitize build-asan ;;
  *) echo "test.sh: unknown option '$1'" >&2; exit 2 ;;
esac
