// The detector's stages on synthetic images made here: outline search on
// luminance, texture and anisotropy, arc proposals, the texture channel,
// the physical shape test, and the verdict's ambiguity rule.

#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "capture/detect_candidates.h"
#include "capture/detect_ellipse_fit.h"
#include "capture/internal/arcs.h"
#include "capture/internal/outline_search.h"
#include "capture/internal/pipeline.h"
#include "capture/internal/pyramid.h"
#include "capture/internal/score.h"

namespace mb::detect_internal {
namespace {

// Outlines found within this of the drawn one count as it (level px):
// consensus on ray edges and a robust fit reach a tenth of a pixel on clean
// edges; the search's own tolerance is 1 px.
constexpr double kOutlineTolPx = 0.5;
// The texture channel's edge (log of gradient energy smoothed by 1.5 px)
// lies up to two of its blurs outside the texture's boundary, where the
// smoothed energy's log falls fastest: measured 3.0 px on a disc of radius
// 60 px. Refinement on the pixels takes it from there.
constexpr double kTextureEdgeTolPx = 3.5;
// Arc proposals land within this of the circle (px).
constexpr double kArcTolPx = 1.5;

LumaPlane Plane(int w, int h) {
  LumaPlane p;
  p.w = w;
  p.h = h;
  p.factor = 1;
  p.values.assign(static_cast<size_t>(w) * h, 0.0f);
  return p;
}

// Anti-aliased inside/outside of an ellipse (4 x 4 samples per pixel).
double Coverage(const Ellipse& e, int x, int y) {
  int in = 0;
  for (int sy = 0; sy < 4; ++sy) {
    for (int sx = 0; sx < 4; ++sx) {
      in += EllipseAlgebraicDistance(
                e, Eigen::Vector2d(x - 0.375 + 0.25 * sx, y - 0.375 + 0.25 * sy)) <= 0.0;
    }
  }
  return in / 16.0;
}

Ellipse MakeEllipse(double cx, double cy, double a, double b, double angle) {
  Ellipse e;
  e.center_px = Eigen::Vector2d(cx, cy);
  e.semi_major_px = a;
  e.semi_minor_px = b;
  e.angle_deg = angle;
  return e;
}

double OutlineDistance(const Ellipse& a, const Ellipse& b) {
  return std::max((a.center_px - b.center_px).norm(),
                  std::max(std::abs(a.semi_major_px - b.semi_major_px),
                           std::abs(a.semi_minor_px - b.semi_minor_px)));
}

TEST(OutlineSearchTest, FindsAnEllipseFarFromTheCircleItStartsFromAndTheRingInside) {
  // A ball 35 degrees off axis (axis ratio 1.22) with a ring reflected at
  // 0.8 of its size inside, on a dark background.
  LumaPlane p = Plane(320, 240);
  const Ellipse ball = MakeEllipse(170, 118, 73, 60, 25);
  const Ellipse ring = MakeEllipse(170, 118, 0.8 * 73, 0.8 * 60, 25);
  for (int y = 0; y < p.h; ++y) {
    for (int x = 0; x < p.w; ++x) {
      p.values[static_cast<size_t>(y) * p.w + x] =
          static_cast<float>(0.2 + 0.4 * Coverage(ball, x, y) + 0.3 * Coverage(ring, x, y));
    }
  }
  OutlineSearch s;
  const std::vector<OutlineHypothesis> found =
      FindOutlines({{&p, 0.01}}, Eigen::Vector2d(175, 114), 64.0, s);
  bool got_ball = false, got_ring = false;
  for (const OutlineHypothesis& h : found) {
    got_ball = got_ball || OutlineDistance(h.ellipse, ball) < kOutlineTolPx;
    got_ring = got_ring || OutlineDistance(h.ellipse, ring) < kOutlineTolPx;
  }
  EXPECT_TRUE(got_ball);
  EXPECT_TRUE(got_ring);
}

TEST(OutlineSearchTest, TextureChannelFindsARimWithoutABrightnessStep) {
  // A disc of fine texture (mean 0.5) in a smooth field of the same mean:
  // no edge on luminance, one on the texture channel.
  LumaPlane p = Plane(256, 256);
  std::mt19937 rng(4);
  std::uniform_real_distribution<float> u(-0.25f, 0.25f);
  const Ellipse disc = MakeEllipse(128, 128, 60, 60, 0);
  for (int y = 0; y < p.h; ++y) {
    for (int x = 0; x < p.w; ++x) {
      const double c = Coverage(disc, x, y);
      p.values[static_cast<size_t>(y) * p.w + x] = static_cast<float>(0.5 + c * u(rng));
    }
  }
  // The texture channel comes with the pyramid: one level.
  Image img(p.w, p.h, 1, Encoding::kLinear);
  for (size_t i = 0; i < p.values.size(); ++i) img.pixels[i] = p.values[i];
  const Pyramid built = BuildPyramid(img, 4096, 1);
  ASSERT_FALSE(built.texture.empty());
  OutlineSearch s;
  const std::vector<OutlineHypothesis> on_texture =
      FindOutlines({{&built.texture[0], 0.02}}, Eigen::Vector2d(131, 126), 56.0, s);
  bool found = false;
  for (const OutlineHypothesis& h : on_texture) {
    found = found || OutlineDistance(h.ellipse, disc) < kTextureEdgeTolPx;
  }
  EXPECT_TRUE(found);
}

TEST(ArcProposalsTest, FindsABrokenCircleAndOneCutByTheFrame) {
  LumaPlane p = Plane(400, 300);
  const Ellipse a = MakeEllipse(120, 150, 70, 70, 0);  // broken: a third missing
  const Ellipse b = MakeEllipse(360, 80, 90, 90, 0);   // half outside the frame
  for (int y = 0; y < p.h; ++y) {
    for (int x = 0; x < p.w; ++x) {
      const double ang = std::atan2(y - 150.0, x - 120.0);
      const double ca = ang > 0.5 && ang < 2.6 ? 0.0 : Coverage(a, x, y);
      p.values[static_cast<size_t>(y) * p.w + x] =
          static_cast<float>(0.3 + 0.4 * ca + 0.3 * Coverage(b, x, y));
    }
  }
  ArcSearch s;
  s.max_radius_px = 200;
  const std::vector<CircleCandidate> found = FindArcCircles(p, s);
  auto near = [&](const Ellipse& e) {
    for (const CircleCandidate& c : found) {
      if ((c.center_px - e.center_px).norm() < kArcTolPx &&
          std::abs(c.radius_px - e.semi_major_px) < kArcTolPx) {
        return true;
      }
    }
    return false;
  };
  EXPECT_TRUE(near(a));
  EXPECT_TRUE(near(b));
}

}  // namespace
}  // namespace mb::detect_internal

namespace mb::detect_internal {
namespace {

// A disc of coloured texture (blocks of 6 px, like a reflection) of radius
// `textured` px inside an outline of radius 90 px in a 320 x 320 photo, a
// plain band of 0.25 between them; outside, `surround(x, y, rgb)` sets the
// colour.
template <typename Surround>
Image TexturedDisc(Surround surround, double textured = 90.0) {
  Image img(320, 320, 3);
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> u(0.05f, 0.9f);
  std::vector<float> blocks(54 * 54 * 3);
  for (float& b : blocks) b = u(rng);
  for (int y = 0; y < img.height; ++y) {
    for (int x = 0; x < img.width; ++x) {
      float* p = &img.at(x, y);
      const double rho = std::hypot(x - 160.0, y - 150.0);
      if (rho < textured) {
        for (int c = 0; c < 3; ++c) p[c] = blocks[((y / 6) * 54 + x / 6) * 3 + c];
      } else if (rho < 90.0) {
        p[0] = p[1] = p[2] = 0.25f;
      } else {
        surround(x, y, p);
      }
    }
  }
  return img;
}

bool WallEdge(const Image& photo) {
  DetectedBall b;
  b.ellipse.center_px = {160.0, 150.0};
  b.ellipse.semi_major_px = b.ellipse.semi_minor_px = 90.0;
  b.equivalent_radius_px = 90.0;
  std::vector<OutlineFeatures> f;
  JudgeOutlines(photo, DetectOptions{}, {b}, &f);
  return WallReflectionEdge(f.at(0), b.equivalent_radius_px);
}

// The edge of a plain wall's reflection inside a mirror ball: detail inside,
// a plain wall outside (a gentle shading, 10 % over the frame). Not such an
// edge: texture outside; a sky's gradient outside (50 % over the frame); the
// rim of a chrome ball before a plain wall, whose reflection of the wall
// makes a plain band inside the rim too.
TEST(WallReflectionEdgeTest, DetailInsideAPlainWallIsTheEdgeOfItsReflection) {
  auto wall = [](int x, int, float* p) { p[0] = p[1] = p[2] = 0.4f * (1.0f + 0.1f * x / 320.0f); };
  EXPECT_TRUE(WallEdge(TexturedDisc(wall)));
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(0.2f, 0.6f);
  EXPECT_FALSE(WallEdge(TexturedDisc([&](int, int, float* p) { p[0] = p[1] = p[2] = u(rng); })));
  EXPECT_FALSE(WallEdge(TexturedDisc([](int, int y, float* p) {
    p[0] = p[1] = 0.3f * (1.0f + 0.5f * y / 320.0f);
    p[2] = 0.6f;
  })));
  EXPECT_FALSE(WallEdge(TexturedDisc(wall, 60.0)));
}

}  // namespace
}  // namespace mb::detect_internal
