# The one CLI binary; subcommands are thin layers over the libraries.
add_executable(mirrorball
  mirrorball.cc
  commands.cc
  cmd_convert.cc
  cmd_unwrap.cc
  cmd_calibrate.cc
  cmd_detect.cc
  cmd_merge.cc
  cmd_render.cc
  cmd_validate.cc
  common_options.cc)
target_link_libraries(mirrorball PRIVATE mb_core mb_capture mb_mapgen mb_pipeline mb_synth mb_validate CLI11::CLI11)
target_include_directories(mirrorball PRIVATE "${PROJECT_SOURCE_DIR}" "${PROJECT_BINARY_DIR}/generated")
target_compile_options(mirrorball PRIVATE ${MB_WARNING_FLAGS})
# build/mirrorball, where the README says it is.
set_target_properties(mirrorball PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${PROJECT_BINARY_DIR}")
