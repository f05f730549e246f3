// Development probe: the pixel-level rim fit (capture/internal/rim_fit.h)
// from the true outline perturbed by about a pixel, on a set with truth:
// errors of the centre and the axes, and in units of the reported sigmas.
//
//   rim_fit_probe SET_DIR [PERTURB_PX]
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <random>
#include <string>

#include <nlohmann/json.hpp>

#include "capture/internal/pyramid.h"
#include "capture/internal/rim_fit.h"
#include "core/image_io.h"

using namespace mb;
using namespace mb::detect_internal;

int main(int argc, char** argv) {
  if (argc < 2) return 2;
  const std::string dir = argv[1];
  const double perturb = argc > 2 ? std::atof(argv[2]) : 1.0;
  const double blur = std::getenv("BLUR") ? std::atof(std::getenv("BLUR")) : 0.7;
  nlohmann::json index;
  std::ifstream(dir + "/index.json") >> index;
  std::mt19937 rng(3);
  std::normal_distribution<double> n01(0.0, 1.0);
  std::printf("image\tr\tcentre_err\taxes_err\tcentre_sig\tradius_sig\tblur\tsectors\tclear\tms\n");
  for (const auto& item : index) {
    const std::string img = item["image"];
    nlohmann::json truth;
    std::ifstream(dir + "/" + item["truth"].get<std::string>()) >> truth;
    const auto& el = truth["ball"]["outline_ellipse"];
    Ellipse t;
    t.center_px = {el["center_px"][0].get<double>(), el["center_px"][1].get<double>()};
    t.semi_major_px = el["semi_major_px"];
    t.semi_minor_px = el["semi_minor_px"];
    t.angle_deg = el["angle_deg"];
    if (t.EquivalentRadius() < 100 || truth["ball"]["in_frame_fraction"].get<double>() < 0.5)
      continue;
    const LoadedImage li = ReadPhoto(dir + "/" + img);
    const PhotoLuma luma(li.image);
    Ellipse init = t;
    init.center_px += perturb * Eigen::Vector2d(n01(rng), n01(rng));
    const double dr = perturb * n01(rng);
    init.semi_major_px += dr;
    init.semi_minor_px += dr;
    RimFitOptions o;
    o.blur_px = blur;
    if (std::getenv("INNER")) o.inner_px = std::atof(std::getenv("INNER"));
    if (std::getenv("OUTER")) o.outer_px = std::atof(std::getenv("OUTER"));
    o.clip_value = ClipValue(li.image);
    const double noise = EstimateNoiseSigma(luma);
    const auto t0 = std::chrono::steady_clock::now();
    const RimFitResult r = FitRimToPixels(luma, li.image, init, noise, o);
    const double ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    if (!r.ok) {
      std::printf("%s\t%.0f\tfailed\n", img.c_str(), t.EquivalentRadius());
      continue;
    }
    const double ce = (r.ellipse.center_px - t.center_px).norm();
    const double ae = std::max(std::abs(r.ellipse.semi_major_px - t.semi_major_px),
                               std::abs(r.ellipse.semi_minor_px - t.semi_minor_px));
    std::printf("%s\t%.0f\t%.4f\t%.4f\t%.4f\t%.4f\t%.3f\t%d\t%zu\t%.0f\n", img.c_str(),
                t.EquivalentRadius(), ce, ae, r.center_sigma_px, r.radius_sigma_px, r.blur_px,
                r.sectors, r.sector_points_px.size(), ms);
    std::fflush(stdout);
  }
}
