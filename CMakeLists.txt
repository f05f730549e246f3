cmake_minimum_required(VERSION 3.22)
project(mirrorball VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

option(MB_BUILD_TESTS "Build the unit and integration tests" ON)
option(MB_BUILD_BENCHMARKS "Build the Google Benchmark programs in bench/" ON)
option(MB_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(MB_WERROR "Treat compiler warnings as errors" OFF)
option(MB_BUILD_FUZZERS "Build the libFuzzer harnesses in fuzz/ (clang; ASan + UBSan)" OFF)

list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")
include(MbHelpers)

if(MB_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer
                      -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
  # Tests that only gather statistics over many renders skip themselves
  # (their code paths are covered by cheaper tests).
  add_compile_definitions(MB_SANITIZED=1)
endif()
if(MB_BUILD_FUZZERS)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "MB_BUILD_FUZZERS needs clang (libFuzzer): -DCMAKE_CXX_COMPILER=clang++")
  endif()
  # Everything instrumented for coverage and the sanitizers; only the fuzz
  # executables link libFuzzer's main (fuzz/CMakeLists.txt).
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer
                      -fno-sanitize-recover=undefined
                      "-fsanitize-coverage-ignorelist=${PROJECT_SOURCE_DIR}/fuzz/coverage_ignorelist.txt")
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenCV REQUIRED COMPONENTS core imgproc photo calib3d video)
find_package(Ceres REQUIRED)
find_package(OpenImageIO REQUIRED)
find_package(exiv2 REQUIRED CONFIG)  # XMP (core/xmp.h)
find_package(OpenEXR REQUIRED)
find_package(Imath REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(Threads REQUIRED)
find_package(OpenSSL REQUIRED)  # SHA-256 of batch inputs (pipeline/batch.h)
find_package(yaml-cpp REQUIRED)  # ROS camera_info files (calibrate/camera_file.h)

if(MB_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
endif()
if(MB_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
endif()

# The version string every output records (EXR headers, reports, --version).
configure_file(core/version.h.in "${CMAKE_CURRENT_BINARY_DIR}/generated/mb/version.h" @ONLY)

# Test data is found through this path, never the current directory.
set(MB_TEST_DATA_DIR "${CMAKE_CURRENT_SOURCE_DIR}/tests/data")

# Modules, bottom to top (docs/development.md): core <- capture, calibrate, mapgen <- synth
# <- validate <- pipeline <- app.
add_subdirectory(core)
add_subdirectory(capture)
add_subdirectory(calibrate)
add_subdirectory(mapgen)
add_subdirectory(synth)
add_subdirectory(validate)
add_subdirectory(pipeline)
add_subdirectory(app)
add_subdirectory(fuzz)
if(MB_BUILD_TESTS)
  add_subdirectory(tests)
endif()

# Install: the binary, the module libraries with their headers, and a CMake
# package (find_package(mirrorball); docs/installation.md).
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/generated/mb/version.h"
  DESTINATION "${MB_INSTALL_INCLUDEDIR}/mb")
include(CMakePackageConfigHelpers)
set(MB_CMAKE_DIR "${CMAKE_INSTALL_LIBDIR}/cmake/mirrorball")
install(EXPORT mirrorballTargets NAMESPACE mirrorball:: DESTINATION "${MB_CMAKE_DIR}")
configure_package_config_file(cmake/mirrorballConfig.cmake.in
  "${CMAKE_CURRENT_BINARY_DIR}/mirrorballConfig.cmake" INSTALL_DESTINATION "${MB_CMAKE_DIR}")
write_basic_package_version_file("${CMAKE_CURRENT_BINARY_DIR}/mirrorballConfigVersion.cmake"
  COMPATIBILITY SameMinorVersion)
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/mirrorballConfig.cmake"
  "${CMAKE_CURRENT_BINARY_DIR}/mirrorballConfigVersion.cmake" DESTINATION "${MB_CMAKE_DIR}")
install(FILES LICENSE DESTINATION "${CMAKE_INSTALL_DATADIR}/doc/mirrorball")
if(MB_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
