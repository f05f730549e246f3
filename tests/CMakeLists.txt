# Integration tests: the `mirrorball` binary as a user runs it.
mb_add_test(cli_test
  SRCS cli_test.cc cli_runner.cc
  DEPS mb_core mb_capture
  LABELS integration)
add_dependencies(cli_test mirrorball)

# The whole geometry chain against independent renders with known truth.
mb_add_test(accuracy_test
  SRCS accuracy_test.cc
  DEPS mb_mapgen mb_synth
  LABELS integration)

# Cross-checks with independent tools.
mb_add_test(peer_test
  SRCS exrenvmap_test.cc cli_runner.cc
  DEPS mb_mapgen mb_capture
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
