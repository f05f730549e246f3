#pragma once
// The detector's stages in order (capture/detect.h DetectBalls), with an
// optional trace of what each outline was judged; internal.

#include <vector>

#include "capture/detect.h"
#include "capture/internal/score.h"

namespace mb::detect_internal {

// What the verification saw: every coarse outline and every refined one,
// with its features and probability.
struct DetectTrace {
  struct Entry {
    Ellipse ellipse;
    OutlineFeatures features;
    double score = 0.0;
    bool hinted = false;
  };
  std::vector<Entry> coarse;
  std::vector<Entry> refined;
};

DetectResult RunDetection(const Image& photo, const DetectOptions& options, DetectTrace* trace);

}  // namespace mb::detect_internal
