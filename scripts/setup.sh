#!/usr/bin/env bash
# Installs the Debian packages the build, the tests and the demo need (only
# those missing), then configures and builds. Idempotent: a second run only
# rebuilds what changed.
#
#   bash scripts/setup.sh              # release build in build/
#   bash scripts/setup.sh --sanitize   # ASan + UBSan build in build-asan/
#   bash scripts/setup.sh --fuzz       # + clang and libFuzzer: harnesses in build-fuzz/
#   bash scripts/setup.sh --deps-only  # packages only
#
# Run as root on a fresh Debian machine (or as a user with sudo).
set -euo pipefail
cd "$(dirname "$0")/.."

PACKAGES=(
  build-essential cmake ninja-build pkg-config
  libopencv-dev libceres-dev libopenimageio-dev openimageio-tools
  libopenexr-dev openexr libeigen3-dev libexiv2-dev
  pfstools python3  # bench/compare_pfspanoramic.sh
  povray  # tests/povray: renders by an independent ray tracer
  libcli11-dev nlohmann-json3-dev libssl-dev
  libyaml-cpp-dev  # ROS camera_info files (--camera)
  libgtest-dev libgmock-dev libbenchmark-dev
  clang-format ccache time
)
# Only for --fuzz (scripts/fuzz.sh): clang and its libFuzzer runtime.
FUZZ_PACKAGES=(clang libclang-rt-14-dev)

mode=release
for arg in "$@"; do
  case "$arg" in
    --sanitize) mode=sanitize ;;
    --fuzz) mode=fuzz ;;
    --deps-only) mode=deps ;;
    *) echo "setup.sh: unknown option '$arg'" >&2; exit 2 ;;
  esac
done

[[ $mode == fuzz ]] && PACKAGES+=("${FUZZ_PACKAGES[@]}")
missing=()
for pkg in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$pkg")
  fi
done
if ((${#missing[@]})); then
  echo "setup.sh: installing ${missing[*]}"
  SUDO=""
  if [[ $(id -u) -ne 0 ]]; then
    command -v sudo >/dev/null || { echo "setup.sh: run as root to install packages" >&2; exit 1; }
    SUDO=sudo
  fi
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
[[ $mode == deps ]] && exit 0

jobs=$(nproc 2>/dev/null || echo 2)
if [[ $mode == fuzz ]]; then
  build_dir=build-fuzz
  # Every module instrumented (MB_BUILD_FUZZERS); only the harnesses are built.
  cmake_args=(-DCMAKE_BUILD_TYPE=RelWithDebInfo "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1"
              -DCMAKE_CXX_COMPILER=clang++ -DMB_BUILD_FUZZERS=ON
              -DMB_BUILD_TESTS=OFF -DMB_BUILD_BENCHMARKS=OFF)
  if [[ ! -f $build_dir/build.ninja ]]; then
    cmake -S . -B "$build_dir" -G Ninja "${cmake_args[@]}"
  fi
  cmake --build "$build_dir" -j "$jobs" --target fuzz_image_detect fuzz_json fuzz_geometry
  echo "setup.sh: built the fuzz harnesses in $build_dir/fuzz/"
  exit 0
elif [[ $mode == sanitize ]]; then
  build_dir=build-asan
  # -O1 (as the sanitizers' authors recommend) keeps the suite fast enough to
  # run in CI.
  # -g1 (line tables) is enough for symbolised reports and compiles faster.
  cmake_args=(-DCMAKE_BUILD_TYPE=RelWithDebInfo "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1"
              -DMB_SANITIZE=ON -DMB_BUILD_BENCHMARKS=OFF)
else
  build_dir=build
  cmake_args=(-DCMAKE_BUILD_TYPE=Release)
fi
# ccache makes rebuilds after a fresh clone cheap; paths are hashed relative
# to the checkout, so clones in other folders share the cache.
if command -v ccache >/dev/null; then
  cmake_args+=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache)
  export CCACHE_BASEDIR="$PWD"
  # The debug builds (-g1) would otherwise hash the working directory too, and
  # miss the cache from every fresh clone.
  export CCACHE_NOHASHDIR=1
fi
if [[ ! -f $build_dir/build.ninja ]]; then
  cmake -S . -B "$build_dir" -G Ninja "${cmake_args[@]}"
fi
cmake --build "$build_dir" -j "$jobs"
echo "setup.sh: built $build_dir/mirrorball"
