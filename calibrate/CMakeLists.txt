# calibrate/: Ceres fits of the ball's outline cone and (later) the camera,
# model selection, and the calibration file (docs/algorithms.md, fitting).
mb_add_library(mb_calibrate
  SRCS calibration.cc camera_file.cc camera_fit.cc cone_fit.cc fit_options.cc model_selection.cc
  PUBLIC_DEPS mb_core
  PRIVATE_DEPS Ceres::ceres ${OpenCV_LIBS} yaml-cpp)

mb_add_test(calibrate_test
  SRCS calibration_test.cc camera_file_test.cc camera_fit_test.cc cone_fit_test.cc model_selection_test.cc
  DEPS mb_calibrate Ceres::ceres ${OpenCV_LIBS}
  LABELS unit)
