// Development probe: runs the detector with its trace on a set made by
// tests/povray/make_set.py (or any folder with an index.json of {"image",
// "truth"}) and prints every outline it judged, coarse and refined, with its
// features, probability and the label from the truth (err: the larger of
// the centre and the radius error over the true radius), as a TSV for
// fitting the verification (tests/povray/fit_score.py).
//
//   detect_trace SET_DIR [NAME_PREFIX]
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "capture/internal/classic.h"
#include "capture/internal/pipeline.h"
#include "core/image_io.h"

using namespace mb;
using namespace mb::detect_internal;

namespace {

Ellipse FromJson(const nlohmann::json& el) {
  Ellipse e;
  e.center_px = {el["center_px"][0].get<double>(), el["center_px"][1].get<double>()};
  e.semi_major_px = el["semi_major_px"];
  e.semi_minor_px = el["semi_minor_px"];
  e.angle_deg = el["angle_deg"];
  return e;
}

double RelativeError(const Ellipse& e, const std::vector<Ellipse>& truths) {
  double best = 9.0;
  for (const Ellipse& t : truths) {
    const double r = t.EquivalentRadius();
    const double dc = (e.center_px - t.center_px).norm() / r;
    const double dr = std::abs(e.EquivalentRadius() - r) / r;
    best = std::min(best, std::max(dc, dr));
  }
  return best;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) return 2;
  const std::string dir = argv[1];
  const std::string prefix = argc > 2 ? argv[2] : "";
  nlohmann::json index;
  std::ifstream(dir + "/index.json") >> index;
  std::printf("image\tstage\terr\tscore\treported\thinted");
  for (const char* n : kFeatureNames) std::printf("\t%s", n);
  std::printf("\n");
  for (const auto& item : index) {
    const std::string img = item["image"];
    nlohmann::json truth;
    std::ifstream(dir + "/" + item["truth"].get<std::string>()) >> truth;
    std::vector<Ellipse> truths;
    if (truth.contains("balls")) {
      for (const auto& b : truth["balls"]) truths.push_back(FromJson(b["outline_ellipse"]));
    } else {
      truths.push_back(FromJson(truth["ball"]["outline_ellipse"]));
    }
    const LoadedImage li = ReadPhoto(dir + "/" + img);
    DetectTrace trace;
    const DetectResult classic = RunClassicDetection(li.image, DetectOptions{});
    DetectResult r;
    if (std::getenv("TRACE_CLASSIC_ONLY")) {
      std::vector<OutlineFeatures> f;
      const std::vector<double> p = JudgeOutlines(li.image, DetectOptions{}, classic.balls, &f);
      for (size_t k = 0; k < p.size(); ++k) {
        trace.judged.push_back({classic.balls[k].ellipse, f[k], p[k], false});
      }
    } else {
      r = RunDetection(li.image, DetectOptions{}, &trace, classic.balls);
    }
    auto print = [&](const char* stage, const DetectTrace::Entry& e) {
      bool reported = false;
      for (const DetectedBall& b : r.balls) {
        reported = reported || (b.ellipse.center_px - e.ellipse.center_px).norm() < 1e-9;
      }
      std::printf("%s%s\t%s\t%.4f\t%.4f\t%d\t%d\t%s\n", prefix.c_str(), img.c_str(), stage,
                  RelativeError(e.ellipse, truths), e.score, reported, e.hinted,
                  FeaturesToString(e.features).c_str());
    };
    for (const auto& e : trace.coarse) print("coarse", e);
    for (const auto& e : trace.refined) print("refined", e);
    for (size_t k = 0; k < trace.judged.size(); ++k) {
      // The classic path's balls, with its own confidence in "reported".
      const DetectTrace::Entry& e = trace.judged[k];
      std::printf("%s%s\tclassic\t%.4f\t%.4f\t%.4f\t0\t%s\n", prefix.c_str(), img.c_str(),
                  RelativeError(e.ellipse, truths), e.score, classic.balls[k].confidence,
                  FeaturesToString(e.features).c_str());
    }
    std::fprintf(stderr, "%s: %zu coarse, %zu refined, %.0f ms\n", img.c_str(), trace.coarse.size(),
                 trace.refined.size(), r.timings.total_ms);
    std::fflush(stdout);
  }
}
