# Synthetic renders with known truth (docs/algorithms.md, validation). The
# renderer must stay independent of the pipeline it tests: it does not link
# mapgen or calibrate. The validators (validate/) compare the pipeline's
# outputs with the truth and may use them.
mb_add_library(mb_synth
  SRCS environment.cc render.cc scene.cc scene_json.cc sensor.cc
  PUBLIC_DEPS mb_core
  PRIVATE_DEPS nlohmann_json::nlohmann_json Threads::Threads)

mb_add_test(synth_test
  SRCS environment_test.cc render_test.cc scene_json_test.cc sensor_test.cc
  DEPS mb_synth mb_capture mb_calibrate nlohmann_json::nlohmann_json
  LABELS unit)
