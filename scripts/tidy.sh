#!/usr/bin/env bash
# Runs clang-tidy (checks in .clang-tidy) over the project's sources, using the
# compile database of build/. Needs: bash scripts/setup.sh, and clang-tidy.
set -euo pipefail
cd "$(dirname "$0")/.."
[[ -f build/compile_commands.json ]] || bash scripts/setup.sh
mapfile -t files < <(git ls-files '*.cc')
clang-tidy -p build --quiet "$@" "${files[@]}"
