#include "core/diagnostics.h"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

#include "core/error.h"
#include "core/json_util.h"
#include "core/math_util.h"

namespace mb {
namespace {

TEST(DiagnosticsTest, WarningsArePrefixedNotesAreNot) {
  EXPECT_EQ(FormatDiagnostic({Severity::kWarning, "x.jpg: 3 pixels masked"}),
            "mirrorball: warning: x.jpg: 3 pixels masked");
  EXPECT_EQ(FormatDiagnostic({Severity::kNote, "wrote a.exr"}), "wrote a.exr");
}

TEST(DiagnosticsTest, RecordingKeepsTheOrder) {
  RecordingDiagnostics sink;
  sink.Warn("first");
  sink.Note("second");
  sink.Warn("third, first again");
  ASSERT_EQ(sink.messages().size(), 3u);
  EXPECT_EQ(sink.messages()[1].text, "second");
  EXPECT_EQ(sink.CountWarnings("first"), 2);
  EXPECT_EQ(&DiagnosticsOrDefault(&sink), &sink);
  EXPECT_EQ(&DiagnosticsOrDefault(nullptr), &DefaultDiagnostics());
}

TEST(ErrorTest, EachKindKeepsItsExitStatus) {
  EXPECT_EQ(InputError("x").exit_status(), kExitUsage);
  EXPECT_EQ(OutputError("x").exit_status(), kExitOutputError);
  EXPECT_EQ(OutcomeError("x").exit_status(), kExitFailure);
  EXPECT_EQ(OutcomeError("x", kExitNoBall).exit_status(), kExitNoBall);
  try {
    throw OutputError("out.exr: cannot write");
  } catch (const Error& e) {
    EXPECT_EQ(e.exit_status(), kExitOutputError);
  }
}

TEST(JsonUtilTest, FieldsNameTheFileAndTheField) {
  const Json j = ParseJson(R"({"a": 1.5, "v": [1, 2, 3], "s": "x", "inf": [1, 2]})", "f.json");
  EXPECT_EQ(JsonNumber(j, "a", "f.json"), 1.5);
  EXPECT_EQ(JsonVector3(j, "v", "f.json"), Eigen::Vector3d(1, 2, 3));
  EXPECT_EQ(JsonVector2(j, "inf", "f.json"), Eigen::Vector2d(1, 2));
  auto message = [&](auto&& f) {
    try {
      f();
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_EQ(message([&] { JsonNumber(j, "b", "f.json"); }), "f.json: missing field 'b'");
  EXPECT_EQ(message([&] { JsonNumber(j, "s", "f.json"); }), "f.json: field 's' must be a number");
  EXPECT_EQ(message([&] { JsonVector2(j, "v", "f.json"); }),
            "f.json: field 'v' must be an array of 2 numbers");
  EXPECT_NE(message([&] { ParseJson("{", "g.json"); }).find("g.json: not valid JSON"),
            std::string::npos);
  EXPECT_TRUE(FiniteOrNull(std::nan("")).is_null());
  EXPECT_EQ(ToJson(Eigen::Vector2d(1, 2)), Json::array({1.0, 2.0}));
}

// A file we write never holds a NaN or infinity (dumped as null): the field
// is named and nothing is written.
TEST(JsonUtilTest, NonFiniteNumbersAreFoundAndNeverWritten) {
  Json j = {{"balls", Json::array({{{"center_in_cam", {1.0, 2.0, 3.0}}}})}, {"n", 4}};
  EXPECT_EQ(NonFiniteField(j), "");
  EXPECT_EQ(FiniteJsonText(j, "r.json"), j.dump(2) + "\n");
  j["photo"] = Json();  // a declared null is not a number
  EXPECT_EQ(NonFiniteField(j), "");
  j["balls"][0]["center_in_cam"][2] = std::numeric_limits<double>::infinity();
  EXPECT_EQ(NonFiniteField(j), "/balls/0/center_in_cam/2");
  EXPECT_EQ(NonFiniteField(Json(std::nan(""))), "/");
  try {
    FiniteJsonText(j, "r.json");
    ADD_FAILURE() << "no error";
  } catch (const OutcomeError& e) {
    EXPECT_NE(std::string(e.what()).find("r.json: the value of /balls/0/center_in_cam/2"),
              std::string::npos)
        << e.what();
  }
}

TEST(MathUtilTest, MedianIsTheValueOfRankHalfTheCount) {
  EXPECT_EQ(Median({}), 0.0);
  EXPECT_EQ(Median({3.0}), 3.0);
  EXPECT_EQ(Median({4.0, 1.0, 3.0, 2.0}), 3.0);  // the upper middle value, not 2.5
  EXPECT_DOUBLE_EQ(90.0 * kDegToRad, M_PI / 2);
  EXPECT_DOUBLE_EQ(M_PI * kRadToDeg, 180.0);
}

}  // namespace
}  // namespace mb
