#include "capture/internal/reconcile.h"

#include <algorithm>
#include <iomanip>
#include <sstream>

#include "capture/internal/outlines.h"

namespace mb::detect_internal {
namespace {

// The two paths found one outline when centre and radius agree within this
// fraction of the radius: well inside the 5 % between a rim and the rings
// reflected inside it, well outside the paths' differences in refinement.
constexpr double kAgreement = 0.03;
// Alternatives listed for hints.
constexpr size_t kMaxAlternatives = 5;
// With a hint, of two outlines of one ball in conflict, the one whose radius
// is at most this fraction as far from the hinted radius is taken (as each
// path does among its own: a hint on a dome's rim selects the rim, not the
// flange around it).
constexpr double kHintPreference = 1.0 / 3.0;

// The outline of the two that the hint selects, or nullptr.
const DetectedBall* HintChoice(const DetectOptions& opt, const DetectedBall& a,
                               const DetectedBall& b) {
  if (!opt.hint) return nullptr;
  const double da = std::abs(a.equivalent_radius_px - opt.hint->radius_px);
  const double db = std::abs(b.equivalent_radius_px - opt.hint->radius_px);
  if (da <= kHintPreference * db) return &a;
  if (db <= kHintPreference * da) return &b;
  return nullptr;
}

void AddTimings(const DetectTimings& t, DetectTimings* sum) {
  sum->pyramid_ms += t.pyramid_ms;
  sum->candidates_ms += t.candidates_ms;
  sum->coarse_ms += t.coarse_ms;
  sum->fine_ms += t.fine_ms;
  sum->edges_ms += t.edges_ms;
  sum->fit_ms += t.fit_ms;
  sum->rank_ms += t.rank_ms;
  sum->total_ms += t.total_ms;
}

bool Overlap(const Ellipse& a, const Ellipse& b) {
  const double d = (a.center_px - b.center_px).norm();
  return d < 0.8 * (a.EquivalentRadius() + b.EquivalentRadius());
}

enum class Tier { kAgreed = 0, kVerifiedOnly = 1, kClassicOnly = 2 };

struct Ranked {
  DetectedBall ball;
  Tier tier;
};

void AddAlternative(const DetectedBall& b, std::vector<DetectedBall>* out) {
  for (const DetectedBall& a : *out) {
    if (SameOutline(a.ellipse, b.ellipse, kAgreement)) return;
  }
  out->push_back(b);
}

DetectedBall Labelled(const DetectedBall& b, const char* found_by, double rim_probability) {
  DetectedBall out = b;
  out.found_by = found_by;
  out.rim_probability = rim_probability;
  return out;
}

std::string WallEdgeNote(const DetectedBall& b) {
  std::ostringstream os;
  os << std::fixed << std::setprecision(0) << "the outline at " << b.ellipse.center_px.x() << ","
     << b.ellipse.center_px.y() << "," << b.equivalent_radius_px
     << " has featureless surroundings and texture just inside: it looks like the edge of a "
        "plain wall's reflection inside a ball, whose rim, further out, is seamless against "
        "the wall; if it is the rim, give it as --hint";
  return os.str();
}

}  // namespace

DetectResult Reconcile(const DetectResult& classic, const std::vector<double>& classic_probability,
                       const DetectResult& verified, const DetectOptions& opt) {
  DetectResult out = classic;
  out.balls.clear();
  out.alternatives.clear();
  std::vector<Ranked> ranked;
  std::vector<DetectedBall> conflicts;
  std::vector<bool> verified_used(verified.balls.size(), false);
  for (size_t ci = 0; ci < classic.balls.size(); ++ci) {
    const DetectedBall& c = classic.balls[ci];
    // hinted: a verified outline of the same ball that the hint passes over
    // for this one (a dome's flange around its rim): the ball is verified,
    // the hint chooses the rim.
    bool agreed = false, conflict = false, hinted = false;
    for (size_t k = 0; k < verified.balls.size(); ++k) {
      const DetectedBall& v = verified.balls[k];
      if (SameOutline(c.ellipse, v.ellipse, kAgreement)) {
        agreed = true;
        verified_used[k] = true;
      } else if (Overlap(c.ellipse, v.ellipse)) {
        verified_used[k] = true;
        const DetectedBall* chosen = HintChoice(opt, c, v);
        if (chosen == &v) {
          ranked.push_back({Labelled(v, "verification", v.confidence), Tier::kVerifiedOnly});
          conflicts.push_back(c);
          conflict = true;
        } else if (chosen != &c) {
          conflict = true;
          conflicts.push_back(v);
        } else {
          hinted = true;
          conflicts.push_back(v);
        }
      }
    }
    if (agreed && !conflict) {
      // The classic refinement's outline (its edge model is the tested one),
      // with the verified path's probability when that is higher.
      DetectedBall b = Labelled(c, "both", 0.0);
      for (const DetectedBall& v : verified.balls) {
        if (SameOutline(c.ellipse, v.ellipse, kAgreement)) {
          b.confidence = std::max(b.confidence, v.confidence);
          b.rim_probability = std::max(*b.rim_probability, v.confidence);
        }
      }
      ranked.push_back({b, Tier::kAgreed});
    } else if (conflict || (!hinted && classic_probability[ci] < kClassicMinProbability)) {
      conflicts.push_back(c);
    } else {
      ranked.push_back({Labelled(c, "classic", classic_probability[ci]), Tier::kClassicOnly});
    }
  }
  for (size_t k = 0; k < verified.balls.size(); ++k) {
    if (!verified_used[k]) {
      const DetectedBall& v = verified.balls[k];
      ranked.push_back({Labelled(v, "verification", v.confidence), Tier::kVerifiedOnly});
    }
  }
  std::stable_sort(ranked.begin(), ranked.end(), [](const Ranked& a, const Ranked& b) {
    if (a.ball.is_chrome != b.ball.is_chrome) return a.ball.is_chrome;
    if (a.tier != b.tier) return a.tier < b.tier;
    return a.ball.confidence > b.ball.confidence;
  });
  // A hint vouches for a smooth ball (a chrome ball in a featureless room
  // looks like a grey disc, which nothing in the photo tells apart).
  const bool any_chrome =
      opt.hint.has_value() ||
      std::any_of(ranked.begin(), ranked.end(), [](const Ranked& r) { return r.ball.is_chrome; });
  for (const Ranked& r : ranked) {
    if (r.tier == Tier::kClassicOnly && r.ball.wall_reflection_edge && !opt.hint) {
      conflicts.push_back(r.ball);
      out.notes.push_back(WallEdgeNote(r.ball));
    } else if (!any_chrome) {
      conflicts.push_back(r.ball);
    } else if (static_cast<int>(out.balls.size()) < opt.max_balls) {
      out.balls.push_back(r.ball);
    }
  }
  std::vector<DetectedBall> alternatives;
  for (const DetectedBall& b : conflicts) AddAlternative(b, &alternatives);
  for (const DetectedBall& b : verified.alternatives) AddAlternative(b, &alternatives);
  for (const DetectedBall& b : classic.alternatives) AddAlternative(b, &alternatives);
  if (alternatives.size() > kMaxAlternatives) alternatives.resize(kMaxAlternatives);
  out.alternatives = std::move(alternatives);
  out.timings = DetectTimings{};
  AddTimings(classic.timings, &out.timings);
  AddTimings(verified.timings, &out.timings);
  out.num_candidates = classic.num_candidates + verified.num_candidates;
  out.num_blur_estimates = classic.num_blur_estimates + verified.num_blur_estimates;
  return out;
}

}  // namespace mb::detect_internal
