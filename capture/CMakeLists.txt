mb_add_library(mb_capture
  SRCS image_io.cc
  PUBLIC_DEPS mb_core
  PRIVATE_DEPS OpenImageIO::OpenImageIO)

mb_add_test(capture_test
  SRCS image_io_test.cc
  DEPS mb_capture OpenImageIO::OpenImageIO OpenEXR::OpenEXR
  LABELS unit)
