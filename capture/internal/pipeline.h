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
  std::vector<Entry> judged;  // the outlines given to RunDetection to judge
};

// The verified path. The outlines in `to_judge` (another path's, photo px)
// are judged too: their probabilities in `judged`, and whether their
// surroundings are plain in `judged_wall_edge`, in order.
DetectResult RunDetection(const Image& photo, const DetectOptions& options, DetectTrace* trace,
                          const std::vector<DetectedBall>& to_judge = {},
                          std::vector<double>* judged = nullptr,
                          std::vector<bool>* judged_wall_edge = nullptr);

// The verification alone: the probability of each outline (photo px), and
// its features in `features` if given.
std::vector<double> JudgeOutlines(const Image& photo, const DetectOptions& options,
                                  const std::vector<DetectedBall>& balls,
                                  std::vector<OutlineFeatures>* features = nullptr);

}  // namespace mb::detect_internal
