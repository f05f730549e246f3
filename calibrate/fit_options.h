#pragma once
// The options of every outline fit: the cone alone (calibrate/cone_fit.h),
// the camera and several balls (calibrate/camera_fit.h), and the model
// selection around them (calibrate/model_selection.h). One struct, so that a
// value set by the user reaches each fit unchanged.

#include <string>

namespace mb {

struct OutlineFitOptions {
  // Scale of the Cauchy loss, px. Default 1; > 0.
  double loss_scale_px = 1.0;
  // Points whose final residual exceeds this many robust standard deviations
  // (and at least 1 px) are outliers. Default 3; > 0.
  double outlier_sigmas = 3.0;
  // Ceres iterations. Default 100; >= 1.
  int max_iterations = 100;
  // Rim band (degrees) left out when predicting the map's direction error.
  // Default 2; >= 0.
  double rim_band_deg = 2.0;
  // Empty if usable, otherwise what is wrong.
  std::string ValidationError() const;
};

}  // namespace mb
