// Development probe: the candidates the detector's first stages propose on a
// set made by tests/povray/make_set.py (or any folder with an index.json of
// {"image", "truth"}), each with its verification evidence and a label from
// the truth, as a TSV for inspection and for fitting the verification's
// score.
//
//   detect_probe SET_DIR [LABEL_PREFIX]
//   PROBE_RAW_ONLY=1 detect_probe SET_DIR   # the proposals only
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "capture/detect.h"
#include "capture/internal/proposals.h"
#include "capture/internal/pyramid.h"
#include "capture/internal/refine.h"
#include "capture/internal/verify.h"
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

// "match" within 2 % of a true ball (centre and radius), "near" within 10 %,
// "inner" / "outer" concentric (centre within 10 %) but smaller / larger,
// "other" for anything else.
std::string Label(const Ellipse& e, const std::vector<Ellipse>& truths, double* rel_err) {
  std::string best = "other";
  *rel_err = 1e9;
  for (const Ellipse& t : truths) {
    const double r = t.EquivalentRadius();
    const double dc = (e.center_px - t.center_px).norm() / r;
    const double dr = (e.EquivalentRadius() - r) / r;
    const double err = std::max(dc, std::abs(dr));
    if (err < *rel_err) *rel_err = err;
    if (err <= 0.02) return "match";
    if (err <= 0.10) {
      best = "near";
    } else if (dc <= 0.1 && best == "other") {
      best = dr < 0 ? "inner" : "outer";
    }
  }
  return best;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) return 2;
  const std::string dir = argv[1];
  const std::string prefix = argc > 2 ? argv[2] : "";
  const bool raw_only = std::getenv("PROBE_RAW_ONLY") != nullptr;
  nlohmann::json index;
  std::ifstream(dir + "/index.json") >> index;
  std::printf(
      "image\tlabel\terr\tsource\tr_px\tr_rel\tin_frame\tdominance\tconc_in\tconc_out\tagree\tstep"
      "\tdetail\ttexture\treflected\taxis_ratio\tsupport\touter_support\tinner_"
      "support\tchance\tmismatch\tspread\tgain\n");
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
    const Image& photo = li.image;
    DetectOptions opt;
    Pyramid pyr = BuildPyramid(photo, opt.coarse_size_px, 2);
    pyr.photo_noise = EstimateNoiseSigma(PhotoLuma(photo));
    pyr.clip_value = ClipValue(photo);
    const std::vector<Candidate> cands =
        FindCandidates(pyr, opt, std::max(photo.width, photo.height), 2);
    if (raw_only) {
      for (const Candidate& c : cands) {
        double err = 0.0;
        const std::string label = Label(CircleEllipse(c.center_px, c.radius_px), truths, &err);
        std::printf("%s%s\t%s\t%.3f\traw\t%.1f\n", prefix.c_str(), img.c_str(), label.c_str(),
                    std::min(err, 9.0), c.radius_px);
      }
      continue;
    }
    std::vector<std::pair<std::string, CoarseBall>> pool;
    DetectTimings tm;
    const bool old_stage = std::getenv("PROBE_OLD") != nullptr;
    std::vector<Candidate> groups;
    for (const Candidate& c : cands) {
      bool joined = false;
      for (const Candidate& g : groups) {
        joined = joined || ((c.center_px - g.center_px).norm() <= 0.15 * g.radius_px &&
                            c.radius_px >= 0.8 * g.radius_px && c.radius_px <= 1.25 * g.radius_px);
      }
      if (!joined || !std::getenv("PROBE_CLUSTER")) groups.push_back(c);
    }
    for (const Candidate& c : groups) {
      if (old_stage) {
        std::optional<CoarseBall> b = CoarseStage(pyr, c, opt, &tm);
        if (!b) continue;
        pool.emplace_back("cand", *b);
        Candidate enc = b->cand;
        enc.center_px = b->ellipse.center_px;
        enc.radius_px = b->ellipse.EquivalentRadius();
        enc.enclosing = true;
        std::optional<CoarseBall> o = CoarseStage(pyr, enc, opt, &tm);
        if (o) pool.emplace_back("enclosing", *o);
        continue;
      }
      for (CoarseBall& b : CoarseHypotheses(pyr, c, opt, false, &tm)) pool.emplace_back("hyp", b);
      if (std::getenv("PROBE_ENCLOSING")) {
        for (CoarseBall& b : CoarseHypotheses(pyr, c, opt, true, &tm)) {
          pool.emplace_back("enc", b);
        }
      }
    }
    std::fprintf(stderr, "%s: %zu candidates, %zu outlines, edges %.0f ms fit %.0f ms\n",
                 img.c_str(), cands.size(), pool.size(), tm.edges_ms, tm.fit_ms);
    const double diag = std::hypot(photo.width, photo.height);
    for (const auto& [src, b] : pool) {
      double err = 0.0;
      const std::string label = Label(b.ellipse, truths, &err);
      const OutlineEvidence ev = MeasureOutline(pyr, b.ellipse);
      std::printf(
          "%s%s\t%s\t%.3f\t%s\t%.1f\t%.3f\t%.2f\t%.3f\t%.3f\t%.3f\t%.3f\t%.3f\t%.3f\t%.3f"
          "\t%.4f\t%.3f\t%.3f\t%.3f\t%.3f\t%.3f\t%.3f\t%.3f\t%.3f\n",
          prefix.c_str(), img.c_str(), label.c_str(), std::min(err, 9.0), src.c_str(),
          b.ellipse.EquivalentRadius(), b.ellipse.EquivalentRadius() / diag, ev.in_frame,
          b.dominance, ev.concentric_in, ev.concentric_out, ev.agreement, ev.step, ev.detail_ratio,
          ev.texture_change, ReflectedDetail(pyr, b.ellipse),
          b.ellipse.semi_major_px / b.ellipse.semi_minor_px, ev.support, ev.outer_support,
          ev.inner_support, ev.chance_support, ev.rim_mismatch, ev.rim_spread, ev.rim_gain);
    }
    std::fflush(stdout);
  }
}
