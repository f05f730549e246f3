# Fuzzing (docs/robustness.md). The targets (fuzz_targets.cc) are a normal
# library, so that the test suite replays the kept corpus and every crash found
# so far (fuzz_replay_test). With MB_BUILD_FUZZERS (clang), each target also
# becomes a libFuzzer executable fuzz_<name>; scripts/fuzz.sh builds and runs
# them.
mb_add_library(mb_fuzz_targets NO_INSTALL
  SRCS fuzz_targets.cc
  PUBLIC_DEPS mb_core
  PRIVATE_DEPS mb_capture mb_calibrate mb_synth)

mb_add_test(fuzz_replay_test
  SRCS fuzz_replay_test.cc
  DEPS mb_fuzz_targets
  LABELS unit)
if(TARGET fuzz_replay_test)
  target_compile_definitions(fuzz_replay_test PRIVATE
    MB_FUZZ_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
endif()

if(MB_BUILD_FUZZERS)
  foreach(pair "image_detect;FuzzImageDetect" "json;FuzzJson" "geometry;FuzzGeometry")
    list(GET pair 0 name)
    list(GET pair 1 function)
    add_executable(fuzz_${name} fuzz_main.cc)
    target_compile_definitions(fuzz_${name} PRIVATE MB_FUZZ_TARGET=${function})
    target_include_directories(fuzz_${name} PRIVATE "${PROJECT_SOURCE_DIR}")
    target_link_libraries(fuzz_${name} PRIVATE mb_fuzz_targets)
    target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  endforeach()
endif()
