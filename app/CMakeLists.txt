# The one CLI binary; subcommands are thin layers over the libraries.

# The flags shared by several commands and by the batch manifest's options
# (a library so that tests can parse options exactly as the binary does).
mb_add_library(mb_app_flags NO_INSTALL
  SRCS common_options.cc unwrap_flags.cc
  PUBLIC_DEPS mb_pipeline CLI11::CLI11)

add_executable(mirrorball
  mirrorball.cc
  commands.cc
  cmd_batch.cc
  cmd_convert.cc
  cmd_unwrap.cc
  cmd_calibrate.cc
  cmd_detect.cc
  cmd_merge.cc
  cmd_render.cc
  cmd_validate.cc)
target_link_libraries(mirrorball PRIVATE mb_core mb_capture mb_mapgen mb_pipeline mb_app_flags mb_synth mb_validate CLI11::CLI11)
target_include_directories(mirrorball PRIVATE "${PROJECT_SOURCE_DIR}" "${PROJECT_BINARY_DIR}/generated")
target_compile_options(mirrorball PRIVATE ${MB_WARNING_FLAGS})
# build/mirrorball, where the README says it is.
set_target_properties(mirrorball PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${PROJECT_BINARY_DIR}")
install(TARGETS mirrorball RUNTIME DESTINATION "${CMAKE_INSTALL_BINDIR}")
