// Development probe: the verification evidence (capture/internal/verify.h)
// of true outlines and of wrong ones (scaled, shifted, random) on a set made
// by tests/povray/make_set.py, as a TSV for inspection.
#include <cmath>
#include <cstdio>
#include <fstream>
#include <random>
#include <string>

#include <nlohmann/json.hpp>

#include "capture/detect.h"
#include "capture/image_io.h"
#include "capture/internal/pyramid.h"
#include "capture/internal/verify.h"

using namespace mb;
using namespace mb::detect_internal;

static Ellipse FromJson(const nlohmann::json& el) {
  Ellipse e;
  e.center_px = {el["center_px"][0].get<double>(), el["center_px"][1].get<double>()};
  e.semi_major_px = el["semi_major_px"];
  e.semi_minor_px = el["semi_minor_px"];
  e.angle_deg = el["angle_deg"];
  return e;
}

static void Print(const std::string& img, const std::string& label, const Pyramid& pyr,
                  const Ellipse& e) {
  const OutlineEvidence ev = MeasureOutline(pyr, e);
  std::printf("%s\t%s\t%.1f\t%.2f\t%.3f\t%.3f\t%.3f\t%.3f\t%.3f\n", img.c_str(), label.c_str(),
              e.EquivalentRadius(), ev.in_frame, ev.concentric_in, ev.concentric_out, ev.agreement,
              ev.step, ev.detail_ratio);
}

int main(int argc, char** argv) {
  if (argc < 2) return 2;
  const std::string dir = argv[1];
  nlohmann::json index;
  std::ifstream(dir + "/index.json") >> index;
  std::mt19937 rng(5);
  std::printf("image\tlabel\tr\tin_frame\tconc_in\tconc_out\tagree\tstep\tdetail\n");
  for (const auto& item : index) {
    const std::string img = item["image"];
    nlohmann::json truth;
    std::ifstream(dir + "/" + item["truth"].get<std::string>()) >> truth;
    const LoadedImage li = ReadPhoto(dir + "/" + img);
    Pyramid pyr = BuildPyramid(li.image, 128, 2);
    const Ellipse t = FromJson(truth["ball"]["outline_ellipse"]);
    Print(img, "true", pyr, t);
    for (double s : {0.7, 0.85, 0.93, 1.07, 1.15, 1.3}) {
      Ellipse e = t;
      e.semi_major_px *= s;
      e.semi_minor_px *= s;
      Print(img, "scale" + std::to_string(s).substr(0, 4), pyr, e);
    }
    for (int k = 0; k < 6; ++k) {
      std::uniform_real_distribution<double> ux(0, li.image.width), uy(0, li.image.height),
          ur(20, 0.4 * std::min(li.image.width, li.image.height));
      Print(img, "random", pyr, CircleEllipse({ux(rng), uy(rng)}, ur(rng)));
    }
    DetectOptions o;
    const DetectResult r = DetectBalls(li.image, o);
    if (!r.balls.empty()) Print(img, "detected", pyr, r.balls[0].ellipse);
  }
}
