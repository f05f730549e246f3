#include "capture/detect.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <iomanip>
#include <limits>
#include <numeric>
#include <sstream>
#include <thread>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "capture/detect_candidates.h"
#include "capture/detect_edges.h"
#include "capture/detect_ellipse_fit.h"
#include "capture/internal/classic.h"
#include "capture/internal/pipeline.h"
#include "capture/internal/proposals.h"
#include "capture/internal/pyramid.h"
#include "capture/internal/reconcile.h"
#include "capture/internal/refine.h"
#include "core/check.h"
#include "core/error.h"

namespace mb {

using detect_internal::AgreesWithHint;
using detect_internal::Candidate;
using detect_internal::ClipValue;
using detect_internal::CoarseBall;
using detect_internal::EdgeHit;
using detect_internal::EllipseFitOptions;
using detect_internal::EllipseFitResult;
using detect_internal::InsideRegion;
using detect_internal::kChromeHalfDetail;
using detect_internal::kChromeThreshold;
using detect_internal::kHintConfidenceFactor;
using detect_internal::LevelForRadius;
using detect_internal::LumaPlane;
using detect_internal::LumaSampler;
using detect_internal::MsSince;
using detect_internal::PhotoLuma;
using detect_internal::ProfileSearch;
using detect_internal::Pyramid;
using detect_internal::ReflectedDetail;
using detect_internal::ToLevel;
using detect_internal::ToPhoto;

std::string DetectOptions::ValidationError() const {
  std::ostringstream os;
  if (hint) {
    if (!(hint->radius_px > 0.0) || !std::isfinite(hint->radius_px) ||
        !hint->center_px.allFinite()) {
      os << "hint: the radius must be > 0 px and the centre finite (got radius " << hint->radius_px
         << ")";
      return os.str();
    }
  }
  if (region && (region->width <= 0 || region->height <= 0)) {
    os << "region: width and height must be > 0 (got " << region->width << " x " << region->height
       << ")";
    return os.str();
  }
  if (max_balls < 1) return "max_balls must be >= 1 (got " + std::to_string(max_balls) + ")";
  if (!(min_radius_px >= 4.0)) {
    os << "min_radius_px must be >= 4 (got " << min_radius_px << ")";
    return os.str();
  }
  if (!(max_radius_px == 0.0 || max_radius_px > min_radius_px)) {
    os << "max_radius_px must be 0 (no limit) or > min_radius_px (got " << max_radius_px << ")";
    return os.str();
  }
  if (!(min_confidence >= 0.0 && min_confidence <= 1.0)) {
    os << "min_confidence must be in [0, 1] (got " << min_confidence << ")";
    return os.str();
  }
  if (coarse_size_px < 64 || coarse_size_px > 4096) {
    return "coarse_size_px must be in [64, 4096] (got " + std::to_string(coarse_size_px) + ")";
  }
  if (max_normals < 64 || max_normals > 20000) {
    return "max_normals must be in [64, 20000] (got " + std::to_string(max_normals) + ")";
  }
  if (!(edge_sigma_px >= 0.3 && edge_sigma_px <= 8.0)) {
    os << "edge_sigma_px must be in [0.3, 8] (got " << edge_sigma_px << ")";
    return os.str();
  }
  if (!(edge_psf_sigma_px == 0.0 || (edge_psf_sigma_px >= 0.2 && edge_psf_sigma_px <= 10.0))) {
    os << "edge_psf_sigma_px must be 0 (estimate) or in [0.2, 10] (got " << edge_psf_sigma_px
       << ")";
    return os.str();
  }
  if (refine_iterations < 1 || refine_iterations > 10) {
    return "refine_iterations must be in [1, 10] (got " + std::to_string(refine_iterations) + ")";
  }
  if (!(min_arc_for_ellipse >= 0.0 && min_arc_for_ellipse <= 1.0)) {
    os << "min_arc_for_ellipse must be in [0, 1] (got " << min_arc_for_ellipse << ")";
    return os.str();
  }
  if (threads < 0) return "threads must be >= 0 (got " + std::to_string(threads) + ")";
  return "";
}

namespace {

// True if the photo has no colour: one channel, or equal channels in every
// pixel (a greyscale file is read as RGB).
bool IsGreyscale(const Image& photo) {
  if (photo.channels < 3) return true;
  for (size_t i = 0; i + 2 < photo.pixels.size(); i += photo.channels) {
    if (photo.pixels[i] != photo.pixels[i + 1] || photo.pixels[i] != photo.pixels[i + 2]) {
      return false;
    }
  }
  return true;
}

}  // namespace

namespace {

// Moves the balls below options.min_confidence to the front of the
// alternatives. The stages let a hinted outline through at a fraction of
// the threshold (so that refinement gets to see it), but what is reported
// is held to the threshold the user chose, hint or not.
DetectResult EnforceMinConfidence(DetectResult result, const DetectOptions& options) {
  std::vector<DetectedBall> kept, below;
  for (DetectedBall& b : result.balls) {
    (b.confidence >= options.min_confidence ? kept : below).push_back(std::move(b));
  }
  result.balls = std::move(kept);
  result.alternatives.insert(result.alternatives.begin(), below.begin(), below.end());
  return result;
}

}  // namespace

DetectResult DetectBalls(const Image& photo, const DetectOptions& options) {
  const std::string problem = options.ValidationError();
  if (!problem.empty()) throw InputError("detect: " + problem);
  if (photo.empty() || photo.width < 8 || photo.height < 8) {
    throw InputError("detect: the photo is empty or smaller than 8 x 8 pixels");
  }
  if (options.region) {
    const PixelRegion& r = *options.region;
    if (r.x >= photo.width || r.y >= photo.height || r.x + r.width <= 0 || r.y + r.height <= 0) {
      throw InputError("detect: region does not overlap the photo");
    }
  }
  // Both paths, then one verdict (internal/reconcile.h).
  DetectResult classic = detect_internal::RunClassicDetection(photo, options);
  DetectOptions strict = options;
  strict.min_confidence = std::max(detect_internal::kVerifiedThreshold, options.min_confidence);
  std::vector<double> classic_probability;
  std::vector<bool> classic_wall_edge;
  const DetectResult verified = detect_internal::RunDetection(
      photo, strict, nullptr, classic.balls, &classic_probability, &classic_wall_edge);
  for (size_t i = 0; i < classic.balls.size(); ++i) {
    classic.balls[i].wall_reflection_edge = classic_wall_edge[i];
  }
  if (IsGreyscale(photo)) {
    // The verification's model needs colour (a mirror shows the colours
    // around it, an orange one hue); on a greyscale photo it cannot judge the
    // classic path's outlines, which stand on their own evidence there.
    classic_probability.assign(classic.balls.size(), 1.0);
  }
  DetectResult result = detect_internal::Reconcile(classic, classic_probability, verified, options);
  if (IsGreyscale(photo)) {
    for (DetectedBall& b : result.balls) {
      if (b.found_by == "classic") b.rim_probability.reset();  // not judged
    }
  }
  return EnforceMinConfidence(std::move(result), options);
}

std::string DetectResultToJson(const DetectResult& result, const DetectJsonOptions& options) {
  using nlohmann::json;
  json j;
  if (!options.photo_path.empty()) j["photo"] = options.photo_path;
  j["image"] = {{"width", result.image_width}, {"height", result.image_height}};
  j["conventions"] =
      "pixels: OpenCV (centre of pixel (0,0) at (0,0), x right, y down); ellipse angle: "
      "major axis from +x towards +y in degrees, [0, 180)";
  json balls = json::array();
  for (const DetectedBall& b : result.balls) {
    json jb;
    jb["ellipse"] = {{"center", {b.ellipse.center_px.x(), b.ellipse.center_px.y()}},
                     {"axes", {b.ellipse.semi_major_px, b.ellipse.semi_minor_px}},
                     {"angle_deg", b.ellipse.angle_deg}};
    jb["circle"] = {{"center", {b.ellipse.center_px.x(), b.ellipse.center_px.y()}},
                    {"radius", b.equivalent_radius_px}};
    jb["model"] = b.model;
    jb["rms_px"] = b.rms_px;
    jb["residual_scale_px"] = b.residual_scale_px;
    jb["edge_blur_px"] = b.edge_blur_px;
    jb["center_sigma_px"] = b.center_sigma_px;
    jb["radius_sigma_px"] = b.radius_sigma_px;
    jb["visible_fraction"] = b.visible_fraction;
    jb["in_frame_fraction"] = b.in_frame_fraction;
    jb["confidence"] = b.confidence;
    jb["chrome_score"] = b.chrome_score;
    jb["is_chrome"] = b.is_chrome;
    jb["found_by"] = b.found_by;
    jb["rim_probability"] = b.rim_probability ? json(*b.rim_probability) : json(nullptr);
    jb["num_normals"] = b.num_normals;
    jb["num_edge_points"] = b.edge_points_px.size();
    jb["num_rejected_points"] = b.rejected_points_px.size();
    if (options.include_points) {
      json pts = json::array(), rej = json::array();
      for (const Eigen::Vector2d& p : b.edge_points_px) pts.push_back({p.x(), p.y()});
      for (const Eigen::Vector2d& p : b.rejected_points_px) rej.push_back({p.x(), p.y()});
      jb["edge_points_px"] = std::move(pts);
      jb["rejected_points_px"] = std::move(rej);
    }
    balls.push_back(std::move(jb));
  }
  j["balls"] = std::move(balls);
  j["num_candidates"] = result.num_candidates;
  j["num_blur_estimates"] = result.num_blur_estimates;
  j["noise_sigma"] = result.noise_sigma;
  const DetectTimings& t = result.timings;
  j["timings_ms"] = {{"pyramid", t.pyramid_ms}, {"candidates", t.candidates_ms},
                     {"coarse", t.coarse_ms},   {"fine", t.fine_ms},
                     {"edges", t.edges_ms},     {"fit", t.fit_ms},
                     {"rank", t.rank_ms},       {"total", t.total_ms}};
  return j.dump(1) + "\n";
}

std::string NoBallAdvice(const DetectOptions& options, int width, int height) {
  std::ostringstream os;
  os.precision(6);
  if (options.hint) {
    const CircleHint& h = *options.hint;
    os << "none near the hint (centre " << h.center_px.x() << ", " << h.center_px.y() << ", radius "
       << h.radius_px << " px";
    const double r = h.radius_px;
    const Eigen::Vector2d& c = h.center_px;
    if (c.x() + r < 0 || c.y() + r < 0 || c.x() - r > width || c.y() - r > height) {
      os << ": a circle wholly outside the " << width << " x " << height << " photo";
    }
    os << "); check it (photo pixels, the ball's centre and radius) or lower --min-confidence";
  } else if (options.region) {
    const PixelRegion& g = *options.region;
    os << "none centred in the region (" << g.x << ", " << g.y << ", " << g.width << " x "
       << g.height << " px); check it or lower --min-confidence";
  } else {
    os << "try --hint X,Y,R (the ball's approximate centre and radius in pixels), --region "
          "X,Y,W,H or --min-confidence";
  }
  return os.str();
}

std::string NoBallAdvice(const DetectOptions& options, const DetectResult& result) {
  std::ostringstream os;
  os << NoBallAdvice(options, result.image_width, result.image_height);
  for (const std::string& note : result.notes) os << "; " << note;
  if (!result.alternatives.empty()) {
    os << "; the outlines that came closest, as hints to check against the photo (the overlay "
          "draws them):";
    os << std::fixed << std::setprecision(0);
    for (const DetectedBall& b : result.alternatives) {
      os << "\n  --hint " << b.ellipse.center_px.x() << "," << b.ellipse.center_px.y() << ","
         << b.equivalent_radius_px << std::setprecision(2) << "   (confidence " << b.confidence
         << ")" << std::setprecision(0);
    }
  }
  return os.str();
}

Image DrawDetectOverlay(const Image& photo, const DetectResult& result) {
  Image out(photo.width, photo.height, 3, Encoding::kLinear);
  const PhotoLuma luma(photo);
  // Linear RGB copy of the photo.
  std::vector<float> lum;
  lum.reserve(static_cast<size_t>(photo.width) * photo.height / 16 + 1);
  for (int y = 0; y < photo.height; ++y) {
    for (int x = 0; x < photo.width; ++x) {
      const float* p = photo.pixels.data() + photo.index(x, y);
      float* q = &out.at(x, y);
      for (int c = 0; c < 3; ++c) {
        float v = photo.channels >= 3 ? p[c] : p[0];
        if (photo.encoding == Encoding::kSrgb) v = SrgbToLinear(v);
        q[c] = v;
      }
      if ((x & 3) == 0 && (y & 3) == 0) lum.push_back(luma.At(x, y));
    }
  }
  if (photo.encoding == Encoding::kLinear && !lum.empty()) {
    const size_t k = std::min(lum.size() - 1, static_cast<size_t>(0.99 * lum.size()));
    std::nth_element(lum.begin(), lum.begin() + k, lum.end());
    if (lum[k] > 1.0f) {
      const float s = 0.9f / lum[k];
      for (float& v : out.pixels) v *= s;
    }
  }
  cv::Mat img(out.height, out.width, CV_32FC3, out.pixels.data());
  const int thick =
      std::max(1, static_cast<int>(std::lround(std::min(out.width, out.height) / 700.0)));
  constexpr int kShift = 4;  // sub-pixel bits of the polygon vertices
  auto pt = [](const Eigen::Vector2d& p) {
    return cv::Point(static_cast<int>(std::lround(p.x() * (1 << kShift))),
                     static_cast<int>(std::lround(p.y() * (1 << kShift))));
  };
  for (size_t bi = 0; bi < result.balls.size(); ++bi) {
    const DetectedBall& b = result.balls[bi];
    const cv::Scalar outline = bi == 0 ? cv::Scalar(0.0, 1.0, 0.0) : cv::Scalar(0.0, 1.0, 1.0);
    const int n =
        std::clamp(static_cast<int>(detect_internal::EllipsePerimeter(b.ellipse) / 2), 64, 4000);
    std::vector<cv::Point> poly(n);
    for (int i = 0; i < n; ++i) {
      Eigen::Vector2d p, nrm;
      detect_internal::EllipsePointAndNormal(b.ellipse, 2.0 * M_PI * i / n, &p, &nrm);
      poly[i] = pt(p);
    }
    cv::polylines(img, poly, true, outline, thick, cv::LINE_8, kShift);
    const double arm = std::max(4.0, 0.05 * b.equivalent_radius_px);
    const Eigen::Vector2d c = b.ellipse.center_px;
    cv::line(img, pt(c - Eigen::Vector2d(arm, 0)), pt(c + Eigen::Vector2d(arm, 0)), outline, thick,
             cv::LINE_8, kShift);
    cv::line(img, pt(c - Eigen::Vector2d(0, arm)), pt(c + Eigen::Vector2d(0, arm)), outline, thick,
             cv::LINE_8, kShift);
    const int dot = std::max(1, thick);
    const size_t every = std::max<size_t>(1, b.edge_points_px.size() / 200);
    for (size_t i = 0; i < b.edge_points_px.size(); i += every) {
      cv::circle(img, pt(b.edge_points_px[i]), dot << kShift, cv::Scalar(1.0, 1.0, 0.0), -1,
                 cv::LINE_8, kShift);
    }
    for (const Eigen::Vector2d& p : b.rejected_points_px) {
      cv::circle(img, pt(p), (dot + 1) << kShift, cv::Scalar(1.0, 0.0, 0.0), -1, cv::LINE_8,
                 kShift);
    }
  }
  // The alternatives (not reported): dashed magenta, labelled with their
  // confidence, for the user to compare with the hints printed.
  const cv::Scalar alt_colour(1.0, 0.0, 1.0);
  for (const DetectedBall& b : result.alternatives) {
    const int n =
        std::clamp(static_cast<int>(detect_internal::EllipsePerimeter(b.ellipse) / 6), 32, 1000);
    for (int i = 0; i < n; i += 2) {
      Eigen::Vector2d p0, p1, nrm;
      detect_internal::EllipsePointAndNormal(b.ellipse, 2.0 * M_PI * i / n, &p0, &nrm);
      detect_internal::EllipsePointAndNormal(b.ellipse, 2.0 * M_PI * (i + 1) / n, &p1, &nrm);
      cv::line(img, pt(p0), pt(p1), alt_colour, thick, cv::LINE_8, kShift);
    }
    std::ostringstream label;
    label << std::fixed << std::setprecision(2) << b.confidence;
    const Eigen::Vector2d at = b.ellipse.center_px + Eigen::Vector2d(0, -b.ellipse.semi_minor_px);
    cv::putText(img, label.str(), cv::Point(static_cast<int>(at.x()), static_cast<int>(at.y())),
                cv::FONT_HERSHEY_SIMPLEX, 0.4 * thick, alt_colour, thick);
  }
  return out;
}

}  // namespace mb
