# Integration tests: the `mirrorball` binary as a user runs it.
mb_add_test(cli_test
  SRCS cli_test.cc cli_runner.cc
  DEPS mb_core mb_capture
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

# Cross-checks with independent tools.
mb_add_test(peer_test
  SRCS exrenvmap_test.cc cli_runner.cc
  DEPS mb_mapgen mb_capture
  LABELS integration)
