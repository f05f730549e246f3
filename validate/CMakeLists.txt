# validate/: what the pipeline produced (a map, a detection, a calibration)
# against the truth of a synthetic render (docs/algorithms.md, validation).
# The job that reads files and writes the report is pipeline/validate_job.h.
mb_add_library(mb_validate
  SRCS error_stats.cc map_validation.cc fit_validation.cc
  PUBLIC_DEPS mb_synth mb_mapgen mb_core
  PRIVATE_DEPS Threads::Threads)

mb_add_test(validate_test
  SRCS validate_test.cc
  DEPS mb_validate mb_pipeline mb_calibrate nlohmann_json::nlohmann_json
  LABELS unit)
