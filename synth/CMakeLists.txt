# Synthetic renders with known truth (DESIGN.md section 7). The renderer
# (mb_synth) must stay independent of the pipeline it tests: it does not link
# mapgen or calibrate. The validator (mb_validate) compares the pipeline's
# outputs with the truth and may use them.
mb_add_library(mb_synth
  SRCS environment.cc render.cc scene.cc scene_json.cc sensor.cc
  PUBLIC_DEPS mb_core
  PRIVATE_DEPS nlohmann_json::nlohmann_json Threads::Threads)

mb_add_library(mb_validate
  SRCS validate.cc
  PUBLIC_DEPS mb_synth mb_mapgen
  PRIVATE_DEPS mb_calibrate OpenImageIO::OpenImageIO nlohmann_json::nlohmann_json Threads::Threads)

mb_add_test(synth_test
  SRCS environment_test.cc render_test.cc scene_json_test.cc sensor_test.cc validate_test.cc
  DEPS mb_synth mb_validate mb_capture mb_calibrate nlohmann_json::nlohmann_json
  LABELS unit)
