# Integration tests: the `mirrorball` binary as a user runs it.
mb_add_test(cli_test
  SRCS cli_test.cc cli_runner.cc
  DEPS mb_core mb_capture
  LABELS integration)
add_dependencies(cli_test mirrorball)
