#pragma once
// The classic detector (capture/detect.h, the edge-dominance path): circle
// voting on luminance, consensus outlines and refinement passes, ranked by
// the refinement's own confidence (edge dominance, residual, frame). It is
// accurate on balls whose rim is a brightness edge; the pipeline
// (internal/pipeline.h) runs it beside the verified path and reports an
// outline only where the two do not contradict each other; internal.

#include "capture/detect.h"

namespace mb::detect_internal {

// The balls the classic path finds, best first, with its confidence.
DetectResult RunClassicDetection(const Image& photo, const DetectOptions& options);

}  // namespace mb::detect_internal
