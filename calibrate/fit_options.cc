#include "calibrate/fit_options.h"

namespace mb {

std::string OutlineFitOptions::ValidationError() const {
  if (!(loss_scale_px > 0)) return "the loss scale must be positive";
  if (!(outlier_sigmas > 0)) return "the outlier threshold must be positive";
  if (max_iterations < 1) return "max_iterations must be >= 1";
  if (!(rim_band_deg >= 0)) return "the rim band must be >= 0 degrees";
  return "";
}

}  // namespace mb
