#pragma once
// One verdict from the detector's two paths (capture/detect.h); internal.
//
// The classic path (internal/classic.h) ranks outlines by the refinement's
// own evidence: accurate where the rim is a brightness edge, but it takes a
// ring inside the ball or a circle beside it for the rim often enough to be
// trusted alone. The verified path (internal/pipeline.h) judges outlines by
// a model of physical evidence fitted to renders with known truth: rarely
// wrong, but it refuses more. A ball is reported where the two agree, or
// where one finds it and the other finds nothing there; where they find
// different outlines of one ball, nothing is reported there and both are
// given as hints.

#include "capture/detect.h"

namespace mb::detect_internal {

// The verified path's threshold on its probability, and the probability it
// must give an outline that the classic path alone finds (docs/detect.md
// gives the tables they were chosen from). A higher one (0.2 or 0.5: on the
// training renders 18 and 9 of the 20 right outlines the classic path alone
// finds kept, 10 and 2 of its 19 wrong ones) refuses balls of the project's
// own renders that the verification, fitted on POV-Ray's, judges poorly: a
// clean 20 px ball (0.09), a merged JPEG bracket before a clipped wall.
constexpr double kVerifiedThreshold = 0.7;
constexpr double kClassicMinProbability = 0.05;

// The balls of both results, reconciled as above: agreed ones first, then
// the verified path's alone, then the classic's alone if the verification
// gives them at least kClassicMinProbability (`classic_probability`, one
// per classic ball), chrome before smooth within each, at most
// opt.max_balls. Smooth outlines (no reflected detail: a grey disc) are
// reported only behind a chrome one, or with a hint; outlines of the classic
// path alone that look like the edge of a plain wall's reflection
// (DetectedBall::wall_reflection_edge) only with a hint, with a
// note in the result saying why. The alternatives of both and the
// outlines in conflict or refused here are the alternatives.
DetectResult Reconcile(const DetectResult& classic, const std::vector<double>& classic_probability,
                       const DetectResult& verified, const DetectOptions& opt);

}  // namespace mb::detect_internal
