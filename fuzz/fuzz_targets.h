#pragma once
// The fuzz targets: one function per harness, taking the fuzzer's bytes.
// libFuzzer calls them through fuzz_main.cc (MB_BUILD_FUZZERS, scripts/
// fuzz.sh); the normal test suite replays the kept corpus and every crash
// found so far through the same functions (fuzz_replay_test.cc).
//
// Bad input must end in mb::InputError (what the CLI turns into exit status
// 2); anything else that escapes (another exception, a failed CHECK, a
// sanitizer report, a violated property) is a finding.

#include <cstddef>
#include <cstdint>

namespace mb::fuzz {

// Image bytes -> ReadPhoto (every OIIO reader, by content) -> DetectBalls.
int FuzzImageDetect(const std::uint8_t* data, std::size_t size);

// Text -> CalibrationFromJson and SceneFromJsonText -> validation, the
// derived truth, and the JSON round trips each promises.
int FuzzJson(const std::uint8_t* data, std::size_t size);

// Random camera, ball and directions -> the backward and forward maps
// (core/mirror_ball.h, core/camera.h): finite results, and round trips where
// both directions are defined.
int FuzzGeometry(const std::uint8_t* data, std::size_t size);

}  // namespace mb::fuzz
