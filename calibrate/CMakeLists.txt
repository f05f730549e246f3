# calibrate/: Ceres fits of the ball's outline cone and (later) the camera,
# and model selection (DESIGN.md section 4).
mb_add_library(mb_calibrate
  SRCS cone_fit.cc
  PUBLIC_DEPS mb_core
  PRIVATE_DEPS Ceres::ceres)

mb_add_test(calibrate_test
  SRCS cone_fit_test.cc
  DEPS mb_calibrate
  LABELS unit)
