mb_add_library(mb_core
  SRCS camera.cc file_util.cc frames.cc image.cc large_pages.cc mirror_ball.cc outline.cc progress.cc
       reflectance.cc
  PUBLIC_DEPS Eigen3::Eigen)

mb_add_test(core_test
  SRCS camera_test.cc image_test.cc mirror_ball_test.cc frames_test.cc outline_test.cc reflectance_test.cc
       file_util_test.cc
  DEPS mb_core ${OpenCV_LIBS}
  LABELS unit)
