# nlohmann_json is public: MergedBracket::ToJson (bracket.h) returns a json.
mb_add_library(mb_capture
  SRCS bracket.cc bracket_align.cc bracket_response.cc bracket_merge.cc
       detect.cc detect_candidates.cc detect_edges.cc detect_ellipse_fit.cc
       internal/arcs.cc internal/classic.cc internal/concentric.cc internal/outline_search.cc internal/outlines.cc
       internal/pipeline.cc internal/proposals.cc internal/pyramid.cc internal/reconcile.cc internal/refine.cc
       internal/score.cc internal/verify.cc
  PUBLIC_DEPS mb_core nlohmann_json::nlohmann_json
  PRIVATE_DEPS ${OpenCV_LIBS} Threads::Threads)

# Ball detection against synthetic renders (mb_synth; OpenCV blurs them) and
# annotated photos.
mb_add_test(detect_test
  SRCS detect_test.cc internal/stages_test.cc
  DEPS mb_capture mb_synth mb_mapgen mb_core nlohmann_json::nlohmann_json ${OpenCV_LIBS}
  LABELS unit)

# Exposure-bracket merging: properties, and rendered 8-bit brackets (mb_synth).
mb_add_test(bracket_test
  SRCS bracket_test.cc
  DEPS mb_capture mb_synth mb_core OpenImageIO::OpenImageIO ${OpenCV_LIBS}
  LABELS unit)

# The `mirrorball detect` command: options, JSON fields, exit status.
mb_add_test(detect_cli_test
  SRCS detect_cli_test.cc ${PROJECT_SOURCE_DIR}/tests/cli_runner.cc
  DEPS mb_core mb_capture nlohmann_json::nlohmann_json
  LABELS integration)
if(TARGET detect_cli_test)
  add_dependencies(detect_cli_test mirrorball)
endif()
