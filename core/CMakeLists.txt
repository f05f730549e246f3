# The bottom layer (docs/development.md "Layers"): the types every module
# shares (image, camera, mirror ball, frames, outline), and the utilities and
# files below every module: image and map I/O, atomic writes, JSON helpers,
# the parallel loop, timers, diagnostics, errors. Third-party types stay
# inside (OpenImageIO is private); nlohmann::json is public for the to_json /
# from_json of the types above it.
mb_add_library(mb_core
  SRCS camera.cc diagnostics.cc file_util.cc frames.cc image.cc image_io.cc json_util.cc
       large_pages.cc map_io.cc mirror_ball.cc outline.cc parallel.cc progress.cc reflectance.cc
       timer.cc xmp.cc
  PUBLIC_DEPS Eigen3::Eigen nlohmann_json::nlohmann_json
  PRIVATE_DEPS OpenImageIO::OpenImageIO exiv2lib Threads::Threads)

mb_add_test(core_test
  SRCS camera_test.cc image_test.cc mirror_ball_test.cc frames_test.cc outline_test.cc reflectance_test.cc
       file_util_test.cc image_io_test.cc parallel_test.cc diagnostics_test.cc
  DEPS mb_core ${OpenCV_LIBS} OpenImageIO::OpenImageIO OpenEXR::OpenEXR
  LABELS unit)
