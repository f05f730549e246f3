mb_add_library(mb_mapgen
  SRCS projection.cc cube_layout.cc env_resample.cc forward_map.cc unwrap.cc
       reflectance_correction.cc
  PUBLIC_DEPS mb_core
  PRIVATE_DEPS Threads::Threads)

# OpenEXR is linked only here: the tests compare with Imf::LatLongMap and
# Imf::CubeMap, while the library's headers stay free of OpenEXR types.
mb_add_test(mapgen_test
  SRCS projection_test.cc cube_layout_test.cc forward_map_test.cc unwrap_test.cc
       env_resample_test.cc
  DEPS mb_mapgen OpenEXR::OpenEXR Imath::Imath
  LABELS unit)
