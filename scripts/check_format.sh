#!/usr/bin/env bash
# Checks that every C++ file is formatted with the repository's .clang-format.
#   bash scripts/check_format.sh         # report, exit 1 if any file differs
#   bash scripts/check_format.sh --fix   # reformat in place
set -euo pipefail
cd "$(dirname "$0")/.."
mapfile -t files < <(git ls-files '*.h' '*.cc' '*.cpp' 2>/dev/null || find . -name '*.h' -o -name '*.cc')
((${#files[@]})) || exit 0
if [[ "${1:-}" == --fix ]]; then
  clang-format -i "${files[@]}"
  exit 0
fi
bad=0
for f in "${files[@]}"; do
  if ! clang-format --dry-run --Werror "$f" >/dev/null 2>&1; then
    echo "not formatted: $f (run: bash scripts/check_format.sh --fix)"
    bad=1
  fi
done
exit $bad
