# Scratch folders of every test (mb_add_test links it), removed when the test
# passes.
add_library(mb_test_scratch STATIC scratch_dir.cc)
target_include_directories(mb_test_scratch PUBLIC "${PROJECT_SOURCE_DIR}")
target_link_libraries(mb_test_scratch PUBLIC GTest::gtest)
target_compile_options(mb_test_scratch PRIVATE ${MB_WARNING_FLAGS})

# Integration tests: the `mirrorball` binary as a user runs it.
mb_add_test(cli_test
  SRCS cli_test.cc cli_runner.cc
  DEPS mb_core mb_capture OpenEXR::OpenEXR
  LABELS integration)
add_dependencies(cli_test mirrorball)

# `mirrorball merge`: brackets to HDR, and bad brackets.
mb_add_test(cli_merge_test
  SRCS cli_merge_test.cc cli_runner.cc
  DEPS mb_core mb_capture
  LABELS integration)
add_dependencies(cli_merge_test mirrorball)

# The whole geometry chain against independent renders with known truth.
mb_add_test(accuracy_test
  SRCS accuracy_test.cc
  DEPS mb_mapgen mb_synth
  LABELS integration)

# The file formats against their JSON Schemas in docs/formats/.
mb_add_test(schema_test
  SRCS schema_test.cc json_schema.cc
  DEPS mb_pipeline mb_synth
  LABELS integration)

# The main job end to end on small renders.
mb_add_test(unwrap_job_test
  SRCS unwrap_job_test.cc cli_runner.cc
  DEPS mb_pipeline mb_synth mb_capture OpenEXR::OpenEXR
  LABELS integration)
add_dependencies(unwrap_job_test mirrorball)

# The ball's reflectance divided out of a render of known reflectance.
mb_add_test(reflectance_test
  SRCS reflectance_correction_test.cc
  DEPS mb_mapgen mb_synth
  LABELS integration)

# Cross-checks with independent tools.
mb_add_test(peer_test
  SRCS exrenvmap_test.cc cli_runner.cc
  DEPS mb_pipeline
  LABELS integration)

# The cube layouts read as GL, Unity, three.js, cmft and OpenEXR read them.
mb_add_test(cube_tools_test
  SRCS cube_tools_test.cc
  DEPS mb_pipeline mb_synth mb_core OpenEXR::OpenEXR Imath::Imath
  LABELS integration)

# Batch processing: manifests, shards, idempotent re-runs (in process, with
# the CLI's own option parser), and the `batch` command.
mb_add_test(batch_test
  SRCS batch_test.cc cli_runner.cc
  DEPS mb_pipeline mb_app_flags mb_synth mb_core nlohmann_json::nlohmann_json
  LABELS integration)

mb_add_test(cli_batch_test
  SRCS cli_batch_test.cc cli_runner.cc
  DEPS mb_synth mb_core nlohmann_json::nlohmann_json
  LABELS integration)
add_dependencies(cli_batch_test mirrorball)

# `unwrap` on bad input: messages, exit statuses, nothing partial.
mb_add_test(cli_unwrap_test
  SRCS cli_unwrap_test.cc cli_runner.cc
  DEPS mb_core mb_pipeline OpenEXR::OpenEXR nlohmann_json::nlohmann_json
  LABELS integration)
add_dependencies(cli_unwrap_test mirrorball)

# Radiance of real environments (tests/data/hdri) through render -> unwrap.
mb_add_test(radiometric_test
  SRCS radiometric_test.cc
  DEPS mb_mapgen mb_synth mb_validate
  LABELS integration)

# Numerical stability on the hard cases (issue 8): extreme distances, tiny and
# huge balls, special directions, hard photos, far starts, bad photos,
# determinism.
mb_add_test(hard_cases_test
  SRCS hard_cases_test.cc cli_runner.cc
  DEPS mb_pipeline mb_mapgen mb_synth mb_capture mb_calibrate mb_core
       nlohmann_json::nlohmann_json
  LABELS integration)
add_dependencies(hard_cases_test mirrorball)

# The catalogue of bad input, interrupts and determinism (docs/robustness.md).
mb_add_test(bad_input_test
  SRCS bad_input_test.cc cli_runner.cc
  DEPS mb_synth mb_capture mb_core OpenImageIO::OpenImageIO nlohmann_json::nlohmann_json
  LABELS integration)
add_dependencies(bad_input_test mirrorball)

# Calibration (detection, cone fit, model choice) against renders with known truth.
mb_add_test(calibrate_accuracy_test
  SRCS calibrate_accuracy_test.cc
  DEPS mb_pipeline mb_synth
  LABELS integration)

# `mirrorball calibrate`: bad input, several photos, unwrap --calib.
mb_add_test(cli_calibrate_test
  SRCS cli_calibrate_test.cc cli_runner.cc
  DEPS mb_pipeline mb_synth mb_capture nlohmann_json::nlohmann_json
  LABELS integration)
add_dependencies(cli_calibrate_test mirrorball)

# The bundled samples do what samples/*/README.md say.
mb_add_test(samples_test
  SRCS samples_test.cc cli_runner.cc
  DEPS mb_core mb_capture nlohmann_json::nlohmann_json
  LABELS integration)
add_dependencies(samples_test mirrorball)

# Renders by an independent ray tracer (POV-Ray, tests/povray/): the scenes
# and their truth are written by a script that uses no code of the project,
# rendered once per build tree, and `mirrorball detect` is run on them as a
# user runs it (no options; the exit status and the JSON). The bounds guard
# against regressions at the level reached (17 of 37 found, 3 wrong: a
# plain backdrop, a blurred brick wall, a 2.5 % fit; docs/detect.md); the issue's target, no
# wrong ball and 95 % found, is not met. Not under the
# sanitizers: the detector's code paths are covered by the unit tests, and
# 37 photos under ASan would take most of the CI's time.
find_program(MB_POVRAY povray)
find_program(MB_OIIOTOOL oiiotool)
find_package(Python3 COMPONENTS Interpreter)
if(MB_POVRAY AND MB_OIIOTOOL AND Python3_Interpreter_FOUND AND NOT MB_SANITIZE)
  set(MB_POVRAY_CI_DIR "${CMAKE_BINARY_DIR}/povray/ci")
  add_test(NAME povray_render_ci
    COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/tests/povray/make_set.py --set ci
            --hdri-dir ${MB_TEST_DATA_DIR}/hdri --out ${MB_POVRAY_CI_DIR})
  set_tests_properties(povray_render_ci PROPERTIES FIXTURES_SETUP povray_ci LABELS integration
                       TIMEOUT 1200)
  add_test(NAME povray_detect_ci
    COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/tests/povray/evaluate.py
            --set ${MB_POVRAY_CI_DIR} --mirrorball $<TARGET_FILE:mirrorball>
            --max-wrong 3 --require-found 0.45
            --table ${CMAKE_BINARY_DIR}/povray/ci_table.md)
  set_tests_properties(povray_detect_ci PROPERTIES FIXTURES_REQUIRED povray_ci
                       LABELS integration TIMEOUT 1200)
elseif(NOT MB_SANITIZE)
  message(WARNING "povray, oiiotool or python3 not found: the POV-Ray tests are left out "
                  "(scripts/setup.sh installs them)")
endif()
